//! `covey run`: starts the oracle, discovery and N robot processes, waits until all are connected,
//! runs, gathers the results and tears everything down — every child reaped, every iceoryx2
//! resource of the run removed, also on Ctrl-C and SIGTERM.

use super::gather::{GatherError, RunOutcome};
use super::processes::{ProcessGroup, Processes, SpawnError};
use super::running::Swarm;
use super::supervisor::{Supervisor, SupervisorOptions};
use covey_node::clock::monotonic_ns;
use covey_node::hosts::HostPlan;
use covey_node::scenario::Scenario;
use covey_node::spec::{Period, RateError, RoleSettings};
use covey_node::transport::{sweep_stale_runs, RunPrefix};
use covey_node::{Mode, RunSpec};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How to run a swarm.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub mode: Mode,
    /// Realtime loop period (default: the scenario's dt).
    pub rate: Option<Period>,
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
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("cannot {what}: {source}")]
    Io { what: String, source: std::io::Error },
    /// A process did not get ready in time, or exited during start-up.
    #[error("the swarm did not start: {0}")]
    Startup(String),
    /// Interrupted during start-up (nothing to gather).
    #[error("interrupted during start-up; every process was stopped")]
    Interrupted,
    #[error(transparent)]
    Gather(GatherError),
    /// The run's rate (given, or 1 / the scenario's dt) is not a loop rate.
    #[error(transparent)]
    BadRate(RateError),
}

impl From<SpawnError> for LaunchError {
    fn from(SpawnError { what, source }: SpawnError) -> Self {
        LaunchError::Io { what, source }
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LaunchError {
    let what = what.into();
    move |source| LaunchError::Io { what, source }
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
    /// `--record` / `--foxglove`: a recorder process, started just before the robots.
    pub recording: Option<RecordOptions>,
}

/// Where the recorder (`covey recorder`, crate covey-recorder) writes: an MCAP file, a live
/// Foxglove server, or both (docs/RECORDING.md).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordOptions {
    pub file: Option<PathBuf>,
    pub foxglove: Option<String>,
    /// The scene's display rate, Hz (None: the recorder's default).
    pub display_hz: Option<f64>,
}

impl RecordOptions {
    /// The recorder's command line.
    fn args(&self, spec_arg: &str) -> Vec<String> {
        let mut args = vec!["recorder".to_string(), "--spec".into(), spec_arg.to_string()];
        if let Some(f) = &self.file {
            args.extend(["--record".to_string(), f.display().to_string()]);
        }
        if let Some(a) = &self.foxglove {
            args.extend(["--foxglove".to_string(), a.clone()]);
        }
        if let Some(hz) = self.display_hz {
            args.extend(["--display-hz".to_string(), hz.to_string()]);
        }
        args
    }
}

/// One step of the start-up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartStep {
    pub part: ProcessGroup,
    /// How long the part may take to get ready (robots default: 20 s + 200 ms per robot).
    pub timeout: Option<Duration>,
}

/// The default start-up: the oracle, discovery, then the robots.
pub fn default_startup() -> Vec<StartStep> {
    [ProcessGroup::Oracle, ProcessGroup::Discovery, ProcessGroup::Robots]
        .map(|part| StartStep { part, timeout: None })
        .to_vec()
}

impl Default for LaunchSettings {
    fn default() -> Self {
        LaunchSettings {
            settings: RoleSettings::default(),
            watchdog_overruns: 10,
            connect_timeout_s: 20.0,
            resume: true,
            startup: default_startup(),
            recording: None,
        }
    }
}

/// Runs `scenario` as a swarm of processes to its end (supervised with the default policy) and
/// gathers the outputs into `opts.out`.
///
/// # Errors
/// A process could not start or get ready, or the results could not be gathered and written.
pub fn run_and_gather(scenario: &Scenario, opts: &RunOptions) -> Result<RunOutcome, LaunchError> {
    run_and_gather_with(scenario, opts, &LaunchSettings::default())
}

/// As [`run_and_gather`], with `extra` launch settings (e.g. a recorder).
///
/// # Errors
/// As [`run_and_gather`].
pub fn run_and_gather_with(
    scenario: &Scenario,
    opts: &RunOptions,
    extra: &LaunchSettings,
) -> Result<RunOutcome, LaunchError> {
    let mut swarm = launch(scenario, opts, extra)?;
    let run_started = Instant::now();
    let mut supervisor = Supervisor::new(SupervisorOptions::default(), &swarm);
    supervisor.supervise(&mut swarm, &mut ());
    swarm.finish(run_started.elapsed().as_secs_f64(), &opts.out, opts.figures).map_err(LaunchError::Gather)
}

/// Brings a swarm up: the oracle and discovery first, then the robots, each ready within its
/// time limit, then tells every process the common start.
///
/// # Errors
/// A process could not start or get ready in time, or a stop was requested meanwhile (every
/// process started so far is stopped and the run's resources are removed).
pub fn launch(scenario: &Scenario, opts: &RunOptions, extra: &LaunchSettings) -> Result<Swarm, LaunchError> {
    launch_part(scenario, opts, extra, None)
}

/// One host's part of a run across hosts (`covey host`): the host's prefix and robots come from
/// the plan, and its bridge starts after discovery, before the robots.
#[derive(Clone, Debug)]
pub struct HostPart {
    pub plan: HostPlan,
    pub host: u32,
    /// More arguments of `covey bridge` (certificates, link faults).
    pub bridge_args: Vec<String>,
}

impl HostPart {
    /// The bridge's process name (and ready file, counters, beat): `bridge-<h>`.
    pub fn bridge_name(&self) -> String {
        format!("bridge-{}", self.host)
    }
}

/// [`launch`], or with `part` one host's part of a run across hosts.
///
/// # Errors
/// As [`launch`]; also a host or prefix the plan does not have.
pub fn launch_part(
    scenario: &Scenario,
    opts: &RunOptions,
    extra: &LaunchSettings,
    part: Option<&HostPart>,
) -> Result<Swarm, LaunchError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(io("install the signal handlers"))?;
    }
    let rate = match opts.rate {
        Some(rate) => rate,
        None => Period::from_hz(1.0 / scenario.params.dt).map_err(LaunchError::BadRate)?,
    };
    let swept = sweep_stale_runs();
    let prefix = match part {
        Some(p) => {
            let host = p.plan.host(p.host).map_err(|e| LaunchError::Startup(e.to_string()))?;
            RunPrefix::parse(&host.prefix).map_err(LaunchError::Startup)?
        }
        None => RunPrefix::generate(),
    };
    let dir = opts.out.join("processes");
    std::fs::create_dir_all(&dir).map_err(io(format!("create {}", dir.display())))?;
    let spec = RunSpec {
        scenario: scenario.file.clone(),
        mode: opts.mode,
        rate,
        prefix: prefix.as_str().to_string(),
        dir: dir.clone(),
        settings: extra.settings.clone(),
        watchdog_overruns: extra.watchdog_overruns,
        connect_timeout_s: extra.connect_timeout_s,
        resume: extra.resume,
        hosts: part.map(|p| p.plan.clone()),
        host: part.map(|p| p.host),
    };
    let spec_path = spec.save().map_err(io("write the run spec"))?;
    let run_scenario = spec.scenario().map_err(|e| LaunchError::Startup(e.to_string()))?;
    let n = run_scenario.robots();
    // `iox2 service list` and `iox2 node list` run in the folder see the run (README).
    prefix.write_config(n, &dir).map_err(io("write the iceoryx2 config"))?;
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
        // Across hosts, only this host's robots (its bridge mirrors the others).
        let robot_ids: Vec<u32> = (0..n as u32).filter(|&i| spec.is_local(i)).collect();
        let robot_names: Vec<String> = robot_ids.iter().map(|i| format!("robot-{i}")).collect();
        let mut ready_after = Vec::new();
        for step in &extra.startup {
            let names = match step.part {
                ProcessGroup::Oracle | ProcessGroup::Discovery => {
                    let name = step.part.name();
                    procs.spawn(&spec, &opts.exe, name, &[name.into(), "--spec".into(), spec_arg.clone()])?;
                    vec![name.to_string()]
                }
                ProcessGroup::Robots => {
                    // The recorder subscribes before the first robot publishes, so it hears every
                    // sample; it is in no wake-up chain, so nothing waits for it.
                    if let Some(p) = part {
                        let name = p.bridge_name();
                        let mut args = vec!["bridge".into(), "--spec".into(), spec_arg.clone()];
                        args.extend(["--host".into(), p.host.to_string()]);
                        args.extend(p.bridge_args.iter().cloned());
                        procs.spawn(&spec, &opts.exe, &name, &args)?;
                        wait_ready(&spec, &mut procs, &[name], Duration::from_secs(20), &stop)?;
                    }
                    if let Some(r) = &extra.recording {
                        procs.spawn(&spec, &opts.exe, "recorder", &r.args(&spec_arg))?;
                        let names = ["recorder".to_string()];
                        wait_ready(&spec, &mut procs, &names, Duration::from_secs(20), &stop)?;
                    }
                    for (&i, name) in robot_ids.iter().zip(&robot_names) {
                        if opts.external_robots.contains(&i) {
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
                ProcessGroup::Robots => Duration::from_secs(20) + Duration::from_millis(200 * n as u64),
                _ => Duration::from_secs(20),
            });
            wait_ready(&spec, &mut procs, &names, limit, &stop)?;
            ready_after.push((step.part, started.elapsed().as_secs_f64()));
        }
        let connected_s = started.elapsed().as_secs_f64();
        say(format!(
            "{} robots, the oracle and discovery connected in {connected_s:.2} s ({:?} mode)",
            robot_names.len(),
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
