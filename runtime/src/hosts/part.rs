//! One host's part of a run across hosts (`covey host`; the emulated run starts one per host,
//! so both take this path): its oracle, its discovery, its bridge and the robots the plan gives
//! it, under its own prefix, supervised to the end; then every process stopped, the host's
//! iceoryx2 resources removed and `host.json` written. The records stay in the host's folder for
//! [`super::merge`].

use super::{HostFacts, HostRun};
use crate::swarm::launcher::{launch_part, HostPart, LaunchError, LaunchSettings, RunOptions};
use crate::swarm::supervisor::{Supervisor, SupervisorOptions};
use covey_node::scenario::{Overrides, Scenario};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How to run one host's part.
#[derive(Clone, Debug)]
pub struct PartOptions {
    pub host: u32,
    /// The host's folder (its processes in `<dir>/processes`, `<dir>/host.json`).
    pub dir: PathBuf,
    pub exe: PathBuf,
    pub quiet: bool,
    /// More arguments of its bridge (certificates, link faults).
    pub bridge_args: Vec<String>,
}

/// Why a host's part failed.
#[derive(Debug, thiserror::Error)]
pub enum PartError {
    #[error("invalid host run: {0}")]
    Invalid(String),
    #[error("host {host}: {source}")]
    Launch { host: u32, source: LaunchError },
    #[error("cannot write {}: {source}", .path.display())]
    Write { path: PathBuf, source: std::io::Error },
}

/// Runs host `opts.host`'s part of `run` to its end and writes its `host.json`.
///
/// # Errors
/// The run's plan or scenario is invalid, the part cannot start, or host.json cannot be written.
pub fn run_part(run: &HostRun, opts: &PartOptions) -> Result<HostFacts, PartError> {
    let scenario = Scenario::new(run.scenario.clone(), Overrides::default())
        .map_err(|e| PartError::Invalid(e.to_string()))?;
    run.plan.validate(scenario.robots()).map_err(|e| PartError::Invalid(e.to_string()))?;
    let host = run.plan.host(opts.host).map_err(|e| PartError::Invalid(e.to_string()))?.clone();
    let run_opts = RunOptions {
        mode: run.mode,
        rate: run.rate,
        out: opts.dir.clone(),
        figures: false,
        quiet: opts.quiet,
        exe: opts.exe.clone(),
        external_robots: Vec::new(),
    };
    let part = HostPart { plan: run.plan.clone(), host: opts.host, bridge_args: opts.bridge_args.clone() };
    let launch = |e| PartError::Launch { host: opts.host, source: e };
    let mut swarm =
        launch_part(&scenario, &run_opts, &LaunchSettings::default(), Some(&part)).map_err(launch)?;
    let started = Instant::now();
    let supervisor_opts = SupervisorOptions { label: format!("host {}", opts.host), ..Default::default() };
    Supervisor::new(supervisor_opts, &swarm).supervise(&mut swarm, &mut ());
    let wall_s = started.elapsed().as_secs_f64();
    // The robots are done; discovery and the bridge end on SIGTERM (the bridge sends what it
    // still holds first).
    swarm.procs.shutdown(Duration::from_secs(5));
    let resources_removed = swarm.prefix.remove_resources();
    let facts = HostFacts {
        host: opts.host,
        robots: host.robots,
        prefix: swarm.prefix.as_str().to_string(),
        netns: host.netns,
        connected_s: swarm.connected_s,
        wall_s,
        exits: swarm.procs.exits(),
        resources_removed,
        leftover_resources: swarm.prefix.resources().iter().map(|p| p.display().to_string()).collect(),
        interrupted: swarm.stopped(),
    };
    write_facts(&opts.dir, &facts)?;
    Ok(facts)
}

fn write_facts(dir: &Path, facts: &HostFacts) -> Result<(), PartError> {
    let path = HostFacts::path_in(dir);
    let text = serde_json::to_string_pretty(facts).expect("host facts serialise");
    std::fs::write(&path, text).map_err(|source| PartError::Write { path, source })
}
