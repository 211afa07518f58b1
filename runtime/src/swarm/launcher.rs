//! `covey run`: starts the oracle, discovery and N robot processes, waits until all are connected,
//! runs, gathers the results and tears everything down — every child reaped, every iceoryx2
//! resource of the run removed, also on Ctrl-C and SIGTERM.

use super::clock::monotonic_ns;
use super::gather::{self, GatherError, RunOutcome};
use super::{Mode, RunSpec};
use crate::scenario::Scenario;
use crate::transport::{sweep_stale_runs, RunPrefix};
use std::fmt;
use std::fs::File;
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

/// One child process.
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub status: Option<ExitStatus>,
}

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn poll(&mut self) -> bool {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status.is_some()
    }

    fn terminate(&mut self) {
        if self.status.is_none() {
            // Only processes this launcher started, by their PID.
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(self.pid() as i32),
                nix::sys::signal::SIGTERM,
            );
        }
    }

    fn kill(&mut self) {
        if self.status.is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }
}

/// Every process of a run; dropping it stops and reaps whatever still runs.
#[derive(Debug, Default)]
pub struct Processes {
    pub all: Vec<Proc>,
}

impl Processes {
    fn spawn(&mut self, spec: &RunSpec, exe: &Path, name: &str, args: &[String]) -> Result<(), LaunchError> {
        let log = File::create(spec.dir.join(format!("{name}.log")))
            .map_err(io(format!("create the log of {name}")))?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(io(format!("start {name} ({})", exe.display())))?;
        self.all.push(Proc { name: name.to_string(), child, status: None });
        Ok(())
    }

    /// Stops everything still running: SIGTERM, a grace period, then SIGKILL; all reaped.
    pub fn shutdown(&mut self, grace: Duration) {
        for p in &mut self.all {
            p.terminate();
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

/// Runs `scenario` as a swarm of processes and writes the outputs into `opts.out`.
///
/// # Errors
/// A process could not start or get ready, or the results could not be gathered and written.
pub fn run(scenario: &Scenario, opts: &RunOptions) -> Result<RunOutcome, LaunchError> {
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
        settings: Default::default(),
        watchdog_overruns: 10,
        connect_timeout_s: 20.0,
        resume: false,
    };
    let spec_path = spec.save().map_err(io("write the run spec"))?;
    // The scenario the processes run (realtime: dt is the loop period).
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
        procs.spawn(&spec, &opts.exe, "oracle", &["oracle".into(), "--spec".into(), spec_arg.clone()])?;
        procs.spawn(
            &spec,
            &opts.exe,
            "discovery",
            &["discovery".into(), "--spec".into(), spec_arg.clone()],
        )?;
        wait_ready(
            &spec,
            &mut procs,
            &["oracle".to_string(), "discovery".to_string()],
            Duration::from_secs(20),
            &stop,
        )?;
        let robot_names: Vec<String> = (0..n).map(|i| format!("robot-{i}")).collect();
        for (i, name) in robot_names.iter().enumerate() {
            if opts.external_robots.contains(&(i as u32)) {
                continue;
            }
            procs.spawn(
                &spec,
                &opts.exe,
                name,
                &["robot".into(), "--spec".into(), spec_arg.clone(), "--id".into(), i.to_string()],
            )?;
        }
        let limit = Duration::from_secs(20) + Duration::from_millis(200 * n as u64);
        wait_ready(&spec, &mut procs, &robot_names, limit, &stop)?;
        let connected_s = started.elapsed().as_secs_f64();
        say(format!(
            "{n} robots, the oracle and discovery connected in {connected_s:.2} s ({:?} mode)",
            opts.mode
        ));
        // A common start slightly ahead, so every realtime loop begins on the same deadline.
        let start_ns = monotonic_ns() + 50_000_000;
        for p in &mut procs.all {
            if let Some(mut stdin) = p.child.stdin.take() {
                let _ = writeln!(stdin, "go {start_ns}");
            }
        }
        Ok(connected_s)
    })();
    let connected_s = match result {
        Ok(s) => s,
        Err(e) => {
            procs.shutdown(Duration::from_secs(2));
            prefix.remove_resources();
            return Err(e);
        }
    };
    let run_started = Instant::now();
    supervise(&mut procs, &run_scenario, &spec, &stop, opts.quiet);
    let wall_s = run_started.elapsed().as_secs_f64();
    procs.shutdown(Duration::from_secs(5));
    let removed = prefix.remove_resources();
    let leftover: Vec<String> = prefix.resources().iter().map(|p| p.display().to_string()).collect();
    let exits: Vec<(String, u32, Option<i32>, Option<i32>)> = procs
        .all
        .iter()
        .map(|p| {
            use std::os::unix::process::ExitStatusExt;
            let s = p.status;
            (p.name.clone(), p.pid(), s.and_then(|s| s.code()), s.and_then(|s| s.signal()))
        })
        .collect();
    let facts = gather::RunFacts {
        mode: opts.mode,
        rate_hz,
        prefix: prefix.as_str().to_string(),
        connected_s,
        wall_s,
        exits,
        resources_removed: removed,
        leftover_resources: leftover,
        interrupted: stop.load(Ordering::Relaxed),
    };
    gather::gather(&run_scenario, &spec, &opts.out, opts.figures, facts).map_err(LaunchError::Gather)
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

/// Reaps children as they exit (a killed robot must be reaped for iceoryx2 to see it dead) until
/// every robot is done; on a stop request passes SIGTERM on to every child.
fn supervise(procs: &mut Processes, scenario: &Scenario, spec: &RunSpec, stop: &AtomicBool, quiet: bool) {
    let expected = match spec.mode {
        Mode::Lockstep => Duration::from_secs(3600 * 24),
        Mode::Realtime => Duration::from_secs_f64(scenario.steps as f64 / spec.rate_hz + 30.0),
    };
    let started = Instant::now();
    let mut progress = crate::progress::Progress::new("covey run", scenario.steps, quiet);
    let mut forwarded = false;
    let mut last_progress = Instant::now();
    loop {
        let mut robots_running = 0;
        for p in &mut procs.all {
            let done = p.poll();
            if !done && p.name.starts_with("robot-") {
                robots_running += 1;
            }
        }
        if robots_running == 0 {
            break;
        }
        if stop.load(Ordering::Relaxed) && !forwarded {
            forwarded = true;
            for p in &mut procs.all {
                p.terminate();
            }
        }
        if started.elapsed() > expected {
            // A realtime run far past its duration: stop it rather than hang.
            for p in &mut procs.all {
                p.terminate();
            }
        }
        if last_progress.elapsed() > Duration::from_millis(200) {
            last_progress = Instant::now();
            progress.set(gather::progress_of(spec, 0));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    progress.finish();
}
