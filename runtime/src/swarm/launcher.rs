//! `covey run`: starts the oracle, discovery and N robot processes, waits until all are connected,
//! runs, gathers the results and tears everything down — every child reaped, every iceoryx2
//! resource of the run removed, also on Ctrl-C and SIGTERM.

use super::gather::{self, GatherError, RunOutcome};
use super::supervisor::{Supervisor, SupervisorOptions};
use covey_node::clock::monotonic_ns;
use covey_node::scenario::Scenario;
use covey_node::spec::RoleSettings;
use covey_node::transport::{sweep_stale_runs, RunPrefix};
use covey_node::{Mode, RunSpec};
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How to run a swarm.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub mode: Mode,
    /// Realtime loop rate (default: 1 / the scenario's dt).
    pub rate_hz: Option<f64>,
    pub out: PathBuf,
    pub figures: bool,
    pub quiet: bool,
    /// The executable whose `robot`, `oracle` and `discovery` subcommands are the processes.
    pub exe: PathBuf,
    /// Robots the launcher does not start: they join from outside (real hardware, a test
    /// harness) by opening their own ports and writing their ready file in the run folder.
    pub external_robots: Vec<u32>,
}

/// Why a run failed.
#[derive(Debug)]
pub enum LaunchError {
    Io {
        what: String,
        source: std::io::Error,
    },
    /// A process did not get ready in time, or exited during start-up.
    Startup(String),
    /// Interrupted during start-up (nothing to gather).
    Interrupted,
    Gather(GatherError),
    BadRate(f64),
}

impl fmt::Display for LaunchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LaunchError::Io { what, source } => write!(f, "cannot {what}: {source}"),
            LaunchError::Startup(e) => write!(f, "the swarm did not start: {e}"),
            LaunchError::Interrupted => write!(f, "interrupted during start-up; every process was stopped"),
            LaunchError::Gather(e) => e.fmt(f),
            LaunchError::BadRate(r) => write!(f, "--rate-hz must be positive and finite, got {r}"),
        }
    }
}

impl std::error::Error for LaunchError {}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LaunchError {
    let what = what.into();
    move |source| LaunchError::Io { what, source }
}

/// How a process ended.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ExitRecord {
    pub name: String,
    pub pid: u32,
    pub incarnation: u32,
    pub code: Option<i32>,
    pub signal: Option<i32>,
}

/// One child process (its current incarnation; earlier ones are in `history`).
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    /// The arguments it was started with (a restart adds `--incarnation <n>`).
    pub args: Vec<String>,
    pub child: Child,
    pub status: Option<ExitStatus>,
    /// 0 for the first start, n after n restarts.
    pub incarnation: u32,
    /// How its earlier incarnations ended.
    pub history: Vec<ExitRecord>,
}

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has exited (reaping it if so).
    pub fn poll(&mut self) -> bool {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status.is_some()
    }

    /// `robot-3` -> `Some(3)`.
    pub fn robot_id(&self) -> Option<u32> {
        self.name.strip_prefix("robot-").and_then(|i| i.parse().ok())
    }

    /// Sends `signal` if it still runs. Only processes this launcher started, by their PID.
    pub fn signal(&mut self, signal: nix::sys::signal::Signal) -> bool {
        !self.poll() && nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid() as i32), signal).is_ok()
    }

    fn terminate(&mut self) {
        self.signal(nix::sys::signal::SIGTERM);
    }

    fn kill(&mut self) {
        if self.status.is_none() {
            // A stopped process must be continued to act on anything but SIGKILL; SIGKILL works.
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// How the current incarnation ended (`None` while it runs).
    pub fn exit_record(&self) -> Option<ExitRecord> {
        use std::os::unix::process::ExitStatusExt;
        let s = self.status?;
        Some(ExitRecord {
            name: self.name.clone(),
            pid: self.pid(),
            incarnation: self.incarnation,
            code: s.code(),
            signal: s.signal(),
        })
    }
}

/// Every process of a run; dropping it stops and reaps whatever still runs.
#[derive(Debug, Default)]
pub struct Processes {
    pub all: Vec<Proc>,
}

impl Processes {
    fn start(spec: &RunSpec, exe: &Path, name: &str, args: &[String]) -> Result<Child, LaunchError> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(spec.dir.join(format!("{name}.log")))
            .map_err(io(format!("open the log of {name}")))?;
        Command::new(exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(io(format!("start {name} ({})", exe.display())))
    }

    fn spawn(&mut self, spec: &RunSpec, exe: &Path, name: &str, args: &[String]) -> Result<(), LaunchError> {
        let child = Self::start(spec, exe, name, args)?;
        self.all.push(Proc {
            name: name.to_string(),
            args: args.to_vec(),
            child,
            status: None,
            incarnation: 0,
            history: Vec::new(),
        });
        Ok(())
    }

    /// Starts the next incarnation of the exited process `index`; its ready file is removed
    /// first, so readiness means the new one is ready.
    ///
    /// # Errors
    /// The process cannot be started.
    pub fn respawn(&mut self, index: usize, spec: &RunSpec, exe: &Path) -> Result<(), LaunchError> {
        let p = &mut self.all[index];
        debug_assert!(p.status.is_some(), "only an exited process is restarted");
        if let Some(record) = p.exit_record() {
            p.history.push(record);
        }
        let _ = std::fs::remove_file(spec.ready_path(&p.name));
        let incarnation = p.incarnation + 1;
        let mut args = p.args.clone();
        // The oracle keeps no state worth telling it about.
        if p.name != "oracle" {
            args.extend(["--incarnation".to_string(), incarnation.to_string()]);
        }
        p.child = Self::start(spec, exe, &p.name, &args)?;
        p.status = None;
        p.incarnation = incarnation;
        Ok(())
    }

    /// Sends `go <start_ns>` to process `index` (once; its stdin is closed after).
    pub fn go(&mut self, index: usize, start_ns: u64) {
        if let Some(mut stdin) = self.all[index].child.stdin.take() {
            let _ = writeln!(stdin, "go {start_ns}");
        }
    }

    /// Every incarnation of every process, in start order.
    pub fn exits(&self) -> Vec<ExitRecord> {
        let mut out = Vec::new();
        for p in &self.all {
            out.extend(p.history.iter().cloned());
            out.push(p.exit_record().unwrap_or(ExitRecord {
                name: p.name.clone(),
                pid: p.pid(),
                incarnation: p.incarnation,
                code: None,
                signal: None,
            }));
        }
        out
    }

    /// Stops everything still running: SIGTERM (and SIGCONT for a stopped one), a grace period,
    /// then SIGKILL; all reaped.
    pub fn shutdown(&mut self, grace: Duration) {
        for p in &mut self.all {
            p.terminate();
            p.signal(nix::sys::signal::SIGCONT);
        }
        let until = Instant::now() + grace;
        while Instant::now() < until && !self.all.iter_mut().all(Proc::poll) {
            std::thread::sleep(Duration::from_millis(10));
        }
        for p in &mut self.all {
            p.kill();
        }
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(2));
    }
}

/// A swarm that has been brought up: every process ready and told to go.
#[derive(Debug)]
pub struct Swarm {
    pub spec: RunSpec,
    /// The scenario the processes run (realtime: dt is the loop period).
    pub scenario: Scenario,
    pub prefix: RunPrefix,
    pub procs: Processes,
    /// The common start (CLOCK_MONOTONIC, ns) every loop counts its deadlines from.
    pub start_ns: u64,
    /// Seconds from the first spawn until every process was ready.
    pub connected_s: f64,
    /// Seconds from the first spawn until each start-up step was ready.
    pub ready_after: Vec<(Part, f64)>,
    /// A SIGTERM or SIGINT arrived.
    pub stop: Arc<AtomicBool>,
    pub exe: PathBuf,
    pub quiet: bool,
}

impl Swarm {
    /// The planned end of a realtime run (CLOCK_MONOTONIC, ns).
    pub fn end_ns(&self) -> u64 {
        let period_ns = 1e9 / self.spec.rate_hz;
        self.start_ns + (self.scenario.steps as f64 * period_ns) as u64
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Index of the process called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.procs.all.iter().position(|p| p.name == name)
    }

    /// Stops what still runs, removes the run's iceoryx2 resources and gathers the outputs.
    ///
    /// # Errors
    /// The results cannot be gathered or written.
    pub fn finish(mut self, wall_s: f64, out: &Path, figures: bool) -> Result<RunOutcome, LaunchError> {
        self.procs.shutdown(Duration::from_secs(5));
        let removed = self.prefix.remove_resources();
        let leftover: Vec<String> = self.prefix.resources().iter().map(|p| p.display().to_string()).collect();
        let facts = gather::RunFacts {
            mode: self.spec.mode,
            rate_hz: self.spec.rate_hz,
            prefix: self.prefix.as_str().to_string(),
            connected_s: self.connected_s,
            wall_s,
            exits: self.procs.exits(),
            resources_removed: removed,
            leftover_resources: leftover,
            interrupted: self.stopped(),
        };
        gather::gather(&self.scenario, &self.spec, out, figures, facts).map_err(LaunchError::Gather)
    }
}

/// What a launch may change beyond [`RunOptions`] (`covey soak` and `covey rehearse` set these).
#[derive(Clone, Debug)]
pub struct LaunchSettings {
    pub settings: RoleSettings,
    pub watchdog_overruns: u64,
    pub connect_timeout_s: f64,
    pub resume: bool,
    /// The start-up: each part in this order, each ready within its limit before the next
    /// starts.
    pub startup: Vec<StartStep>,
}

/// A part of the swarm that is started as one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Part {
    Oracle,
    Discovery,
    Robots,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Oracle => "oracle",
            Part::Discovery => "discovery",
            Part::Robots => "robots",
        }
    }
}

/// One step of the start-up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartStep {
    pub part: Part,
    /// How long the part may take to get ready (robots default: 20 s + 200 ms per robot).
    pub timeout: Option<Duration>,
}

/// The default start-up: the oracle, discovery, then the robots.
pub fn default_startup() -> Vec<StartStep> {
    [Part::Oracle, Part::Discovery, Part::Robots].map(|part| StartStep { part, timeout: None }).to_vec()
}

impl Default for LaunchSettings {
    fn default() -> Self {
        LaunchSettings {
            settings: RoleSettings::default(),
            watchdog_overruns: 10,
            connect_timeout_s: 20.0,
            resume: true,
            startup: default_startup(),
        }
    }
}

/// Runs `scenario` as a swarm of processes and writes the outputs into `opts.out`.
///
/// # Errors
/// A process could not start or get ready, or the results could not be gathered and written.
pub fn run(scenario: &Scenario, opts: &RunOptions) -> Result<RunOutcome, LaunchError> {
    let mut swarm = launch(scenario, opts, &LaunchSettings::default())?;
    let run_started = Instant::now();
    let mut supervisor = Supervisor::new(SupervisorOptions::default(), &swarm);
    supervisor.supervise(&mut swarm, &mut ());
    swarm.finish(run_started.elapsed().as_secs_f64(), &opts.out, opts.figures)
}

/// Brings a swarm up: the oracle and discovery first, then the robots, each ready within its
/// time limit, then tells every process the common start.
///
/// # Errors
/// A process could not start or get ready in time, or a stop was requested meanwhile (every
/// process started so far is stopped and the run's resources are removed).
pub fn launch(scenario: &Scenario, opts: &RunOptions, extra: &LaunchSettings) -> Result<Swarm, LaunchError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(io("install the signal handlers"))?;
    }
    let rate_hz = opts.rate_hz.unwrap_or(1.0 / scenario.params.dt);
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(LaunchError::BadRate(rate_hz));
    }
    let swept = sweep_stale_runs();
    let prefix = RunPrefix::generate();
    let dir = opts.out.join("processes");
    std::fs::create_dir_all(&dir).map_err(io(format!("create {}", dir.display())))?;
    let spec = RunSpec {
        scenario: scenario.file.clone(),
        mode: opts.mode,
        rate_hz,
        discovery_rate_hz: rate_hz,
        prefix: prefix.as_str().to_string(),
        dir: dir.clone(),
        settings: extra.settings.clone(),
        watchdog_overruns: extra.watchdog_overruns,
        connect_timeout_s: extra.connect_timeout_s,
        resume: extra.resume,
    };
    let spec_path = spec.save().map_err(io("write the run spec"))?;
    let run_scenario = spec.scenario().map_err(|e| LaunchError::Startup(e.to_string()))?;
    let n = run_scenario.robots();
    let spec_arg = spec_path.display().to_string();
    let mut procs = Processes::default();
    let started = Instant::now();
    let result = (|| {
        let say = |msg: String| {
            if !opts.quiet {
                eprintln!("{msg}");
            }
        };
        if swept > 0 {
            say(format!("removed {swept} iceoryx2 resources left by earlier crashed runs"));
        }
        let robot_names: Vec<String> = (0..n).map(|i| format!("robot-{i}")).collect();
        let mut ready_after = Vec::new();
        for step in &extra.startup {
            let names = match step.part {
                Part::Oracle | Part::Discovery => {
                    let name = step.part.name();
                    procs.spawn(&spec, &opts.exe, name, &[name.into(), "--spec".into(), spec_arg.clone()])?;
                    vec![name.to_string()]
                }
                Part::Robots => {
                    for (i, name) in robot_names.iter().enumerate() {
                        if opts.external_robots.contains(&(i as u32)) {
                            continue;
                        }
                        procs.spawn(
                            &spec,
                            &opts.exe,
                            name,
                            &[
                                "robot".into(),
                                "--spec".into(),
                                spec_arg.clone(),
                                "--id".into(),
                                i.to_string(),
                            ],
                        )?;
                    }
                    robot_names.clone()
                }
            };
            let limit = step.timeout.unwrap_or(match step.part {
                Part::Robots => Duration::from_secs(20) + Duration::from_millis(200 * n as u64),
                _ => Duration::from_secs(20),
            });
            wait_ready(&spec, &mut procs, &names, limit, &stop)?;
            ready_after.push((step.part, started.elapsed().as_secs_f64()));
        }
        let connected_s = started.elapsed().as_secs_f64();
        say(format!(
            "{n} robots, the oracle and discovery connected in {connected_s:.2} s ({:?} mode)",
            opts.mode
        ));
        // A common start slightly ahead, so every realtime loop begins on the same deadline.
        let start_ns = monotonic_ns() + 50_000_000;
        for i in 0..procs.all.len() {
            procs.go(i, start_ns);
        }
        std::fs::write(dir.join("start_ns"), format!("{start_ns}\n")).map_err(io("write the start time"))?;
        Ok((connected_s, start_ns, ready_after))
    })();
    match result {
        Ok((connected_s, start_ns, ready_after)) => Ok(Swarm {
            ready_after,
            spec,
            scenario: run_scenario,
            prefix,
            procs,
            start_ns,
            connected_s,
            stop,
            exe: opts.exe.clone(),
            quiet: opts.quiet,
        }),
        Err(e) => {
            procs.shutdown(Duration::from_secs(2));
            prefix.remove_resources();
            Err(e)
        }
    }
}

/// Waits until every process in `names` has written its ready file.
fn wait_ready(
    spec: &RunSpec,
    procs: &mut Processes,
    names: &[String],
    limit: Duration,
    stop: &AtomicBool,
) -> Result<(), LaunchError> {
    let until = Instant::now() + limit;
    loop {
        let waiting: Vec<&String> = names.iter().filter(|n| !spec.ready_path(n).exists()).collect();
        if waiting.is_empty() {
            return Ok(());
        }
        if stop.load(Ordering::Relaxed) {
            return Err(LaunchError::Interrupted);
        }
        if let Some(p) =
            procs.all.iter_mut().filter(|p| names.contains(&p.name)).find_map(|p| p.poll().then_some(p))
        {
            let log = std::fs::read_to_string(spec.dir.join(format!("{}.log", p.name))).unwrap_or_default();
            let last = log.lines().last().unwrap_or("no output").to_string();
            return Err(LaunchError::Startup(format!(
                "{} exited during start-up ({:?}): {last}",
                p.name, p.status
            )));
        }
        if Instant::now() > until {
            return Err(LaunchError::Startup(format!(
                "{} of {} processes were not ready after {:.0} s (first: {})",
                waiting.len(),
                names.len(),
                limit.as_secs_f64(),
                waiting[0]
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
