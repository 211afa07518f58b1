//! `covey soak`: a realtime swarm left running while a fault plan kills, freezes and restarts its
//! processes, with its accounts sampled over time and checked against invariants at the end:
//! nothing lost on live links, dead robots out of the graph quickly, restarted ones back,
//! services recovered, no growth of memory, descriptors or shared memory, nothing left behind.
//!
//! Writes into the output folder: `soak.json` (top-level `ok`, every invariant a
//! [`Check`] with its measured value, limit and verdict), `soak.md`, `soak_timeline.png`,
//! `soak-timeline.csv`, `soak-processes.csv`, `soak-process-series.csv`, and the usual outputs of
//! a run.

mod cross;
mod hosts;
mod invariants;
mod report;
mod sampler;
mod tables;

pub use hosts::{HostsOptions, HostsOutcome, PartitionPlan};
pub use invariants::{Recovery, SoakLimits};
#[cfg(test)]
pub(crate) use report::{documented, fields_in_order};
pub use sampler::{Sampler, SwarmPoint};

use crate::swarm::faults::{Restart, ScheduledFault};
use crate::swarm::launcher::{self, LaunchError, LaunchSettings, RunOptions};
use crate::swarm::supervisor::{Supervisor, SupervisorOptions};
use covey_node::check::Check;
use covey_node::membership::read_events;
use covey_node::scenario::Scenario;
use covey_node::Mode;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How to soak.
#[derive(Clone, Debug)]
pub struct SoakOptions {
    /// The robots' loop period (`--rate-hz`).
    pub rate: covey_node::spec::Period,
    pub out: PathBuf,
    pub quiet: bool,
    pub exe: PathBuf,
    pub restart: Restart,
    pub faults: Vec<ScheduledFault>,
    pub limits: SoakLimits,
    /// How often the accounts are sampled.
    pub sample_every: Duration,
    /// What the processes run with (`covey rehearse` passes its manifest's settings).
    pub launch: LaunchSettings,
    /// The run's output figures (trajectories, metrics) besides the soak's own.
    pub figures: bool,
    /// Across emulated hosts (`--hosts N`), with the faults across hosts.
    pub hosts: Option<HostsOptions>,
}

/// Why a soak could not be carried out (a failed invariant is not an error: see `ok`).
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    #[error(transparent)]
    Launch(LaunchError),
    #[error("cannot write {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    /// A CSV file's rows could not be formed (writing the file is `Write`).
    #[error("cannot write {}: {source}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
    #[error(transparent)]
    Plot(crate::plot::PlotError),
    /// Across hosts: the hosts could not be set up, run or merged.
    #[error("{0}")]
    Hosts(String),
}

/// The result of a soak.
#[derive(Debug)]
pub struct SoakOutcome {
    pub ok: bool,
    pub robots: usize,
    /// Seconds from the first spawn until each start-up step was ready.
    pub ready_after: Vec<(crate::swarm::processes::ProcessGroup, f64)>,
    pub invariants: Vec<Check>,
    pub recoveries: Vec<Recovery>,
    pub sampler: Sampler,
    pub run: crate::swarm::gather::RunOutcome,
    pub files: Vec<PathBuf>,
    /// Across hosts: the network, the partitions, the loss windows, what was left.
    pub hosts: Option<HostsOutcome>,
}

/// Runs `scenario` as a realtime swarm under `opts`' fault plan and checks the invariants.
///
/// # Errors
/// The swarm could not start, or the results could not be written.
pub fn soak(scenario: &Scenario, opts: &SoakOptions) -> Result<SoakOutcome, SoakError> {
    if let Some(h) = &opts.hosts {
        return soak_hosts(scenario, opts, h);
    }
    let run_opts = RunOptions {
        mode: Mode::Realtime,
        rate: Some(opts.rate),
        out: opts.out.clone(),
        figures: opts.figures,
        quiet: opts.quiet,
        exe: opts.exe.clone(),
        external_robots: Vec::new(),
    };
    let mut swarm = launcher::launch(scenario, &run_opts, &opts.launch).map_err(SoakError::Launch)?;
    let started = Instant::now();
    let sup_opts = SupervisorOptions {
        restart: opts.restart.clone(),
        faults: opts.faults.clone(),
        observe_every: opts.sample_every,
        label: "covey soak".to_string(),
    };
    let mut supervisor = Supervisor::new(sup_opts, &swarm);
    let mut sampler_thread = sampler::SamplerThread::default();
    supervisor.supervise(&mut swarm, &mut sampler_thread);
    let sampler = sampler_thread.finish();
    let wall_s = started.elapsed().as_secs_f64();
    let start_ns = swarm.start_ns;
    let spec = swarm.spec.clone();
    let robots = swarm.scenario.robots();
    let ready_after = swarm.ready_after.clone();
    let run = swarm
        .finish(wall_s, &opts.out, opts.figures)
        .map_err(|e| SoakError::Launch(LaunchError::Gather(e)))?;
    let membership = read_events(&spec);
    let evidence = invariants::Evidence {
        start_ns,
        robots,
        rate_hz: opts.rate.hz(),
        sampler: &sampler,
        supervisor: supervisor.events(),
        membership: &membership,
        exits: &run.facts.exits,
        leftover: run.facts.leftover_resources.len(),
    };
    let (invariants, recoveries) = invariants::check(&evidence, &opts.limits);
    let ok = invariants.iter().all(|i| i.ok);
    let mut outcome = SoakOutcome {
        ok,
        robots,
        ready_after,
        invariants,
        recoveries,
        sampler,
        run,
        files: Vec::new(),
        hosts: None,
    };
    outcome.files = report::write(&outcome, opts, supervisor.events(), start_ns)?;
    Ok(outcome)
}

/// [`soak`] across emulated hosts: every host's invariants combined, then those across hosts.
fn soak_hosts(scenario: &Scenario, opts: &SoakOptions, h: &HostsOptions) -> Result<SoakOutcome, SoakError> {
    let r = hosts::run(scenario, opts, h)?;
    let per: Vec<(u32, Vec<Check>)> = r.per_host.iter().map(|(h, c, _)| (*h, c.clone())).collect();
    let mut invariants = cross::combine(&per);
    invariants.extend(r.cross);
    let recoveries = r
        .per_host
        .into_iter()
        .flat_map(|(h, _, rec)| {
            rec.into_iter().map(move |x| Recovery { process: format!("host-{h}/{}", x.process), ..x })
        })
        .collect();
    let ok = invariants.iter().all(|i| i.ok);
    let start_ns = r.outcome.first_start_ns;
    let mut outcome = SoakOutcome {
        ok,
        robots: r.robots,
        ready_after: r.ready_after,
        invariants,
        recoveries,
        sampler: r.sampler,
        run: r.run,
        files: Vec::new(),
        hosts: Some(r.outcome),
    };
    outcome.files = report::write(&outcome, opts, &r.events, start_ns)?;
    Ok(outcome)
}
