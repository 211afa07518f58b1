//! `covey rehearse`: a deployment rehearsed on one machine. Brings the swarm up in the manifest's
//! order (each part ready within its timeout), runs it for the manifest's duration with its
//! real-time settings and fault schedule, measures every budget, tears everything down and gives
//! a verdict: go or no-go, in `rehearsal.json` and `rehearsal.md` (beside the soak's accounts).
//! Every budget, like every soak invariant, is a [`Check`]. A manifest's `[mcu]` adds the
//! robot's step on a microcontroller, run in QEMU ([`mcu`]). With `[[host]]` the swarm runs
//! across hosts emulated on this machine and every link between them is judged against its
//! link budget ([`hosts`]).

mod hosts;
mod manifest;
mod manifest_hosts;
#[cfg(test)]
mod manifest_hosts_tests;
#[cfg(test)]
mod manifest_tests;
pub mod mcu;
pub mod mcu_export;
mod mcu_report;
pub mod mcu_target;
mod probe;
mod report;

pub use hosts::{HostJson, HostsJson};
pub use manifest::{Budgets, Deployment, Manifest, ManifestError, McuBudgets, McuEntry, ProcessEntry};
pub use manifest_hosts::{AssignRule, HostEntry, HostRobots, HostsDeployment, LinkBudget, PlannedHost};
pub use mcu_report::{McuHeap, McuReport, McuStack, McuStep};
pub use probe::{MachineProbe, MachineReport, ProbeThread};
pub use report::RehearsalJson;

use crate::soak::{self, SoakError, SoakLimits, SoakOptions, SoakOutcome};
use crate::swarm::launcher::LaunchError;
use covey_node::check::Check;
use covey_node::counters::{LateWake, WORST_WAKES};
use std::path::PathBuf;
use std::time::Duration;

/// How to rehearse.
#[derive(Clone, Debug)]
pub struct RehearseOptions {
    pub out: PathBuf,
    pub quiet: bool,
    pub exe: PathBuf,
}

/// The verdict of a rehearsal.
#[derive(Debug)]
pub struct Rehearsal {
    pub go: bool,
    /// The manifest's budgets, each judged on what was measured.
    pub budgets: Vec<Check>,
    /// The soak's invariants (nothing lost, nothing leaked, everything reaped), also needed for go.
    pub checks: Vec<Check>,
    /// What bare threads at the robots' priority saw of the machine meanwhile (with a swarm).
    pub machine: Option<MachineReport>,
    /// The microcontroller's part (with `[mcu]`), for rehearsal.json.
    pub mcu: Option<McuReport>,
    pub files: Vec<PathBuf>,
}

impl Rehearsal {
    /// The budgets and then the checks that failed, by name.
    pub fn failing(&self) -> Vec<&str> {
        self.budgets.iter().chain(&self.checks).filter(|c| !c.ok).map(|c| c.name.as_str()).collect()
    }
}

/// Why a rehearsal could not be carried out at all (a failed budget is a no-go, not an error).
#[derive(Debug, thiserror::Error)]
pub enum RehearseError {
    #[error("cannot create {}: {source}", path.display())]
    Create { path: PathBuf, source: std::io::Error },
    #[error("cannot write {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    /// The swarm failed for a reason that is not a budget.
    #[error(transparent)]
    Soak(SoakError),
    /// The microcontroller's part could not be made (a tool missing, the host run failed).
    #[error("mcu: {0}")]
    Mcu(String),
    /// What was asked cannot be rehearsed (bad input, refused before anything starts).
    #[error("{0}")]
    Refused(String),
}

/// Rehearses `d` and writes the verdict into `opts.out`.
///
/// # Errors
/// The output cannot be written, or the swarm failed for a reason that is not a budget.
pub fn rehearse(d: &Deployment, opts: &RehearseOptions) -> Result<Rehearsal, RehearseError> {
    let m = &d.manifest;
    if d.hosts.is_some() && d.launch.recording.is_some() {
        // One recorder hears one host's domain; a recording of every host is not made yet.
        return Err(RehearseError::Refused(
            "--record and --foxglove record one machine's swarm, not a rehearsal across hosts ([[host]])"
                .into(),
        ));
    }
    std::fs::create_dir_all(&opts.out)
        .map_err(|source| RehearseError::Create { path: opts.out.clone(), source })?;
    let mcu = match &m.mcu {
        Some(entry) => Some(mcu::rehearse(d, entry, &opts.out, opts.quiet)?),
        None => None,
    };
    let (mut budgets, checks, machine, outcome) = match &m.budgets {
        Some(b) => rehearse_swarm(d, b, opts)?,
        None => (Vec::new(), Vec::new(), None, None),
    };
    let mcu_report = mcu.map(|o| {
        budgets.extend(o.budgets);
        o.report
    });
    let go = budgets.iter().all(|b| b.ok) && checks.iter().all(|c| c.ok);
    let mut r = Rehearsal { go, budgets, checks, machine, mcu: mcu_report, files: Vec::new() };
    r.files = report::write(d, &r, outcome.as_ref(), &opts.out)?;
    Ok(r)
}

type SwarmResult = (Vec<Check>, Vec<Check>, Option<MachineReport>, Option<SoakOutcome>);

/// The swarm of processes: a soak with the manifest's settings, its budgets and invariants.
fn rehearse_swarm(d: &Deployment, b: &Budgets, opts: &RehearseOptions) -> Result<SwarmResult, RehearseError> {
    let m = &d.manifest;
    let duration_s = m.duration_s.unwrap_or(0.0);
    let rate = covey_node::spec::Period::from_hz(m.rate_hz)
        .map_err(|e| RehearseError::Soak(SoakError::Launch(LaunchError::BadRate(e))))?;
    let soak_opts = SoakOptions {
        rate,
        out: opts.out.clone(),
        quiet: opts.quiet,
        exe: opts.exe.clone(),
        restart: d.restart.clone(),
        faults: d.faults.clone(),
        limits: SoakLimits {
            warmup_s: (0.2 * duration_s).min(10.0),
            leave_s: b.leave_s.unwrap_or(1.0),
            deadline_miss_ratio: b.deadline_miss_ratio.unwrap_or(1.0),
            ..Default::default()
        },
        sample_every: Duration::from_secs(1),
        launch: d.launch.clone(),
        figures: true,
        hosts: d.hosts.as_ref().map(hosts::soak_options),
    };
    let probe = MachineProbe::start(&hosts::probe_settings(d), m.rate_hz);
    let soaked = soak::soak(&d.scenario, &soak_opts);
    let machine = probe.stop();
    match soaked {
        Ok(o) => {
            let mut budgets = measure(b, &o, &machine);
            if let Some(h) = &d.hosts {
                budgets.extend(hosts::link_checks(h, &o.run.report.out));
            }
            Ok((budgets, o.invariants.clone(), Some(machine), Some(o)))
        }
        Err(SoakError::Launch(LaunchError::Startup(why))) => {
            let failed =
                Check::new("startup", why.clone(), "every part ready within its timeout", false, why);
            Ok((vec![failed], Vec::new(), Some(machine), None))
        }
        Err(e) => Err(RehearseError::Soak(e)),
    }
}

/// Reads a field the robot processes report in their counters (kept loose: a missing field is
/// reported as not measured).
fn counter_values(o: &SoakOutcome, field: &str) -> Vec<serde_json::Value> {
    let dir = o.run.report.out.join("processes");
    (0..o.robots)
        .filter_map(|i| std::fs::read_to_string(dir.join(format!("robot-{i}.json"))).ok())
        .filter_map(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .filter_map(|v| v.get(field).cloned())
        .collect()
}

fn measure(b: &Budgets, o: &SoakOutcome, machine: &MachineReport) -> Vec<Check> {
    let robots: Vec<_> = o.run.counters.iter().filter(|c| c.role == "robot").collect();
    // Across hosts every host's oracle and discovery (in the hosts' folders; not the bridges).
    let across = hosts::service_counters(o);
    let services: Vec<_> = match &o.hosts {
        Some(_) => across.iter().collect(),
        None => o.run.counters.iter().filter(|c| c.role != "robot").collect(),
    };
    let mut out = Vec::new();
    let max = |v: &mut dyn Iterator<Item = u64>| v.max().unwrap_or(0);
    let reported = format!("{} of {} robots reported their counters", robots.len(), o.robots);
    if let Some(limit) = b.startup_s {
        let parts: Vec<String> =
            o.ready_after.iter().map(|(p, s)| format!("{} ready after {s:.2} s", p.name())).collect();
        let s = o.run.facts.connected_s;
        out.push(Check::new("startup-s", s, limit, s <= limit, parts.join(", ")));
    }
    if let Some(limit) = b.robot_rss_mb {
        let v = max(&mut robots.iter().map(|c| c.max_rss_kb)) as f64 / 1024.0;
        out.push(Check::new(
            "robot-rss-mb",
            v,
            limit,
            v <= limit && !robots.is_empty(),
            format!("peak (VmHWM) of the largest robot; {reported}"),
        ));
    }
    if let Some(limit) = b.service_rss_mb {
        let v = max(&mut services.iter().map(|c| c.max_rss_kb)) as f64 / 1024.0;
        out.push(Check::new(
            "service-rss-mb",
            v,
            limit,
            v <= limit && !services.is_empty(),
            if o.hosts.is_some() {
                "peak of every host's oracle and discovery (the bridges apart)"
            } else {
                "peak of the oracle and discovery"
            },
        ));
    }
    if let Some(limit) = b.jitter_p99_us {
        let v = max(&mut robots.iter().map(|c| c.wake_lateness.p99_ns)) as f64 / 1e3;
        out.push(Check::new(
            "jitter-p99-us",
            v,
            limit,
            v <= limit && !robots.is_empty(),
            format!("wake-up lateness against the absolute deadline, p99 of the worst robot; {reported}"),
        ));
    }
    if let Some(limit) = b.jitter_max_us {
        let overall = max(&mut robots.iter().map(|c| c.wake_lateness.max_ns));
        let kept: Vec<(Vec<LateWake>, bool)> =
            robots.iter().map(|c| (c.worst_wakes.clone(), c.worst_wakes.len() == WORST_WAKES)).collect();
        let v = machine.own_lateness_ns(&kept) as f64 / 1e3;
        let shared: usize = kept.iter().flat_map(|(w, _)| w).filter(|w| machine.shared(w)).count();
        let detail = format!(
            "largest wake-up lateness of any robot that the machine did not share ({shared} of the robots' latest wake-ups happened while the probes were stalled too; the latest of all was {:.1} ms); {}",
            overall as f64 / 1e6,
            machine_line(machine)
        );
        out.push(Check::new("jitter-max-us", v, limit, v <= limit && !robots.is_empty(), detail));
    }
    if let Some(limit) = b.data_age_p99_ms {
        let v = max(&mut robots.iter().map(|c| c.data_age.p99_ns)) as f64 / 1e6;
        out.push(Check::new(
            "data-age-p99-ms",
            v,
            limit,
            v <= limit && !robots.is_empty(),
            "age of the neighbour data a step used (publish to use), p99 of the worst robot",
        ));
    }
    if let Some(limit) = b.deadline_miss_ratio {
        let steps: u64 = robots.iter().map(|c| c.steps).sum();
        let misses: u64 = robots.iter().map(|c| c.deadline_misses).sum();
        let v = if steps > 0 { misses as f64 / steps as f64 } else { 1.0 };
        out.push(Check::new(
            "deadline-miss-ratio",
            v,
            limit,
            v <= limit && steps > 0,
            format!("{misses} misses in {steps} steps"),
        ));
    }
    if let Some(limit) = b.loop_allocations {
        let values = counter_values(o, "loop_allocations");
        let total: Option<u64> =
            (values.len() == o.robots).then(|| values.iter().filter_map(|v| v.as_u64()).sum());
        let ok = total.is_some_and(|t| t <= limit);
        let detail = format!(
            "heap allocations on the robots' control threads during their loops; {} of {} robots reported",
            values.len(),
            o.robots
        );
        out.push(Check::new("loop-allocations", total, limit, ok, detail));
    }
    let invariant = |name: &str| o.invariants.iter().find(|i| i.name == name);
    if let Some(limit) = b.samples_lost {
        if let Some(i) = invariant("samples-lost-on-live-links") {
            let v = i.measured.as_u64();
            out.push(Check::new("samples-lost", v, limit, v.is_some_and(|v| v <= limit), i.detail.clone()));
        }
    }
    if let Some(limit) = b.watchdog_flags {
        let v = o.sampler.swarm.last().map_or(0, |p| p.watchdog_flagged);
        out.push(Check::new(
            "watchdog-flags",
            v,
            limit,
            v <= limit,
            "robots whose watchdog saw too many overruns in a row",
        ));
    }
    if let (Some(limit), Some(i)) = (b.leave_s, invariant("dead-robot-out-of-graph-s")) {
        out.push(Check::new("leave-s", i.measured.clone(), limit, i.ok, i.detail.clone()));
    }
    out
}

/// What the probes saw, in one line: the machine's own stalls beside the robots'.
pub(crate) fn machine_line(machine: &MachineReport) -> String {
    let probes: Vec<String> = machine
        .probes
        .iter()
        .map(|p| {
            format!(
                "{} ({}) late by at most {:.1} ms at {:.1} s, p99 {:.0} us",
                p.cpu.map_or("unpinned".to_string(), |c| format!("cpu {c}")),
                p.scheduler,
                p.lateness_max_us / 1e3,
                p.lateness_max_at_s,
                p.lateness_p99_us
            )
        })
        .collect();
    let steal = machine.steal_ms.map_or("steal not readable".to_string(), |s| format!("steal {s:.0} ms"));
    format!(
        "a bare thread at the robots' priority waking at {:.0} Hz on {}; {steal}",
        machine.rate_hz,
        probes.join(", ")
    )
}
