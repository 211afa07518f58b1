//! `covey rehearse`: a deployment rehearsed on one machine. Brings the swarm up in the manifest's
//! order (each part ready within its timeout), runs it for the manifest's duration with its
//! real-time settings and fault schedule, measures every budget, tears everything down and gives
//! a verdict: go or no-go, in `rehearsal.json` and `rehearsal.md` (beside the soak's accounts).
//! A manifest's `[mcu]` adds the robot's step on a microcontroller, run in QEMU ([`mcu`]).

mod manifest;
pub mod mcu;
pub mod mcu_export;
pub mod mcu_target;
mod probe;

pub use manifest::{Budgets, Deployment, Manifest, ManifestError, McuBudgets, McuEntry};
pub use probe::{MachineProbe, MachineReport, ProbeThread};

use crate::soak::{self, Invariant, SoakError, SoakLimits, SoakOptions, SoakOutcome};
use crate::swarm::launcher::LaunchError;
use covey_node::counters::{LateWake, WORST_WAKES};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How to rehearse.
#[derive(Clone, Debug)]
pub struct RehearseOptions {
    pub out: PathBuf,
    pub quiet: bool,
    pub exe: PathBuf,
}

/// One budget's verdict.
#[derive(Clone, Debug, Serialize)]
pub struct Budget {
    pub name: String,
    pub limit: serde_json::Value,
    pub measured: serde_json::Value,
    pub ok: bool,
    pub detail: String,
}

/// The verdict of a rehearsal.
#[derive(Debug)]
pub struct Rehearsal {
    pub go: bool,
    pub budgets: Vec<Budget>,
    /// The soak's invariants (nothing lost, nothing leaked, everything reaped), also needed for go.
    pub checks: Vec<Invariant>,
    /// What bare threads at the robots' priority saw of the machine meanwhile (with a swarm).
    pub machine: Option<MachineReport>,
    /// The microcontroller's part (with `[mcu]`), for rehearsal.json.
    pub mcu: Option<serde_json::Value>,
    pub files: Vec<PathBuf>,
}

/// Why a rehearsal could not be carried out at all (a failed budget is a no-go, not an error).
#[derive(Debug)]
pub struct RehearseError(pub String);

impl std::fmt::Display for RehearseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RehearseError {}

fn budget(name: &str, limit: impl Serialize, measured: impl Serialize, ok: bool, detail: String) -> Budget {
    Budget {
        name: name.to_string(),
        limit: serde_json::to_value(limit).expect("a number serialises"),
        measured: serde_json::to_value(measured).expect("a number serialises"),
        ok,
        detail,
    }
}

/// Rehearses `d` and writes the verdict into `opts.out`.
///
/// # Errors
/// The output cannot be written, or the swarm failed for a reason that is not a budget.
pub fn rehearse(d: &Deployment, opts: &RehearseOptions) -> Result<Rehearsal, RehearseError> {
    let m = &d.manifest;
    std::fs::create_dir_all(&opts.out)
        .map_err(|e| RehearseError(format!("cannot create {}: {e}", opts.out.display())))?;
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
    r.files = write(d, &r, outcome.as_ref(), &opts.out)?;
    Ok(r)
}

type SwarmResult = (Vec<Budget>, Vec<Invariant>, Option<MachineReport>, Option<SoakOutcome>);

/// The swarm of processes: a soak with the manifest's settings, its budgets and invariants.
fn rehearse_swarm(d: &Deployment, b: &Budgets, opts: &RehearseOptions) -> Result<SwarmResult, RehearseError> {
    let m = &d.manifest;
    let duration_s = m.duration_s.unwrap_or(0.0);
    let soak_opts = SoakOptions {
        rate_hz: m.rate_hz,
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
    };
    let probe = MachineProbe::start(&d.launch.settings.robot, m.rate_hz);
    let soaked = soak::soak(&d.scenario, &soak_opts);
    let machine = probe.stop();
    match soaked {
        Ok(o) => Ok((measure(b, &o, &machine), o.invariants.clone(), Some(machine), Some(o))),
        Err(SoakError::Launch(LaunchError::Startup(why))) => {
            let failed = budget("startup", "every part ready within its timeout", why.clone(), false, why);
            Ok((vec![failed], Vec::new(), Some(machine), None))
        }
        Err(e) => Err(RehearseError(e.to_string())),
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

fn measure(b: &Budgets, o: &SoakOutcome, machine: &MachineReport) -> Vec<Budget> {
    let robots: Vec<_> = o.run.counters.iter().filter(|c| c.role == "robot").collect();
    let services: Vec<_> = o.run.counters.iter().filter(|c| c.role != "robot").collect();
    let mut out = Vec::new();
    let max = |v: &mut dyn Iterator<Item = u64>| v.max().unwrap_or(0);
    let reported = format!("{} of {} robots reported their counters", robots.len(), o.robots);
    if let Some(limit) = b.startup_s {
        let parts: Vec<String> =
            o.ready_after.iter().map(|(p, s)| format!("{} ready after {s:.2} s", p.name())).collect();
        let s = o.run.facts.connected_s;
        out.push(budget("startup-s", limit, s, s <= limit, parts.join(", ")));
    }
    if let Some(limit) = b.robot_rss_mb {
        let v = max(&mut robots.iter().map(|c| c.max_rss_kb)) as f64 / 1024.0;
        out.push(budget(
            "robot-rss-mb",
            limit,
            v,
            v <= limit && !robots.is_empty(),
            format!("peak (VmHWM) of the largest robot; {reported}"),
        ));
    }
    if let Some(limit) = b.service_rss_mb {
        let v = max(&mut services.iter().map(|c| c.max_rss_kb)) as f64 / 1024.0;
        out.push(budget(
            "service-rss-mb",
            limit,
            v,
            v <= limit && !services.is_empty(),
            "peak of the oracle and discovery".into(),
        ));
    }
    if let Some(limit) = b.jitter_p99_us {
        let v = max(&mut robots.iter().map(|c| c.wake_lateness.p99_ns)) as f64 / 1e3;
        out.push(budget(
            "jitter-p99-us",
            limit,
            v,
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
        out.push(budget("jitter-max-us", limit, v, v <= limit && !robots.is_empty(), detail));
    }
    if let Some(limit) = b.data_age_p99_ms {
        let v = max(&mut robots.iter().map(|c| c.data_age.p99_ns)) as f64 / 1e6;
        out.push(budget(
            "data-age-p99-ms",
            limit,
            v,
            v <= limit && !robots.is_empty(),
            "age of the neighbour data a step used (publish to use), p99 of the worst robot".into(),
        ));
    }
    if let Some(limit) = b.deadline_miss_ratio {
        let steps: u64 = robots.iter().map(|c| c.steps).sum();
        let misses: u64 = robots.iter().map(|c| c.deadline_misses).sum();
        let v = if steps > 0 { misses as f64 / steps as f64 } else { 1.0 };
        out.push(budget(
            "deadline-miss-ratio",
            limit,
            v,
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
        out.push(budget("loop-allocations", limit, total, ok, detail));
    }
    let invariant = |name: &str| o.invariants.iter().find(|i| i.name == name);
    if let Some(limit) = b.samples_lost {
        if let Some(i) = invariant("samples-lost-on-live-links") {
            let v = i.measured.as_u64();
            out.push(budget("samples-lost", limit, v, v.is_some_and(|v| v <= limit), i.detail.clone()));
        }
    }
    if let Some(limit) = b.watchdog_flags {
        let v = o.sampler.swarm.last().map_or(0, |p| p.watchdog_flagged);
        out.push(budget(
            "watchdog-flags",
            limit,
            v,
            v <= limit,
            "robots whose watchdog saw too many overruns in a row".into(),
        ));
    }
    if let (Some(limit), Some(i)) = (b.leave_s, invariant("dead-robot-out-of-graph-s")) {
        out.push(budget("leave-s", limit, i.measured.clone(), i.ok, i.detail.clone()));
    }
    out
}

/// What the probes saw, in one line: the machine's own stalls beside the robots'.
fn machine_line(machine: &MachineReport) -> String {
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

fn show(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Number(n) if n.is_f64() => format!("{:.3}", n.as_f64().unwrap_or(f64::NAN)),
        serde_json::Value::Null => "not measured".to_string(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn write(
    d: &Deployment,
    r: &Rehearsal,
    o: Option<&SoakOutcome>,
    out: &Path,
) -> Result<Vec<PathBuf>, RehearseError> {
    let m = &d.manifest;
    let settings = |role: &str| -> serde_json::Value {
        std::fs::read_to_string(out.join("processes").join(format!("{role}.json")))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v.get("rt").cloned())
            .unwrap_or(serde_json::Value::Null)
    };
    let failing: Vec<&str> = r
        .budgets
        .iter()
        .filter(|b| !b.ok)
        .map(|b| b.name.as_str())
        .chain(r.checks.iter().filter(|c| !c.ok).map(|c| c.name.as_str()))
        .collect();
    let json = serde_json::json!({
        "go": r.go,
        "failing": failing,
        "name": m.name,
        "manifest": d.path.display().to_string(),
        "robots": d.scenario.robots(),
        "rate_hz": m.rate_hz,
        "duration_s": m.duration_s,
        "budgets": r.budgets,
        "checks": r.checks,
        "startup": o.map(|o| o.ready_after.iter().map(|(p, s)| serde_json::json!({"part": p.name(), "ready_after_s": s})).collect::<Vec<_>>()),
        "settings_requested": d.launch.settings,
        "machine": r.machine,
        "mcu": r.mcu,
        "settings_applied": {
            "oracle": settings("oracle"),
            "discovery": settings("discovery"),
            "robot-0": settings("robot-0"),
        },
        "manifest_text": std::fs::read_to_string(&d.path).unwrap_or_default(),
    });
    let json_path = out.join("rehearsal.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json).expect("serialises"))
        .map_err(|e| RehearseError(format!("cannot write {}: {e}", json_path.display())))?;
    let mut md = String::new();
    let _ = writeln!(md, "# Rehearsal `{}`: {}\n", m.name, if r.go { "GO" } else { "NO-GO" });
    if !failing.is_empty() {
        let _ = writeln!(md, "Failing: {}.\n", failing.join(", "));
    }
    if let Some(duration_s) = m.duration_s.filter(|_| m.budgets.is_some()) {
        let _ =
            writeln!(md, "{} robot processes at {} Hz for {duration_s} s.", d.scenario.robots(), m.rate_hz);
    }
    if let Some(mcu) = &m.mcu {
        let _ = writeln!(
            md,
            "The robot's step on a microcontroller: `{}` on QEMU's {}.",
            mcu.firmware.display(),
            mcu.machine
        );
    }
    let _ = writeln!(
        md,
        "From `{}`.\n\n## Budgets\n\n| budget | limit | measured | verdict |\n|---|---|---|---|",
        d.path.display()
    );
    for b in &r.budgets {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            b.name,
            show(&b.limit),
            show(&b.measured),
            if b.ok { "ok" } else { "**NO-GO**" }
        );
    }
    if let Some(report) = &r.mcu {
        md.push_str(&mcu::markdown(report));
    }
    if let Some(machine) = &r.machine {
        swarm_markdown(&mut md, r, machine, &settings);
    }
    let _ = writeln!(md, "\nHow each budget was measured:\n");
    for b in &r.budgets {
        let _ = writeln!(md, "- `{}`: {}", b.name, b.detail);
    }
    if o.is_some() {
        let _ =
            writeln!(md, "\nThe swarm's accounts over time are in [soak.md](soak.md) and soak_timeline.png.");
    }
    let md_path = out.join("rehearsal.md");
    std::fs::write(&md_path, md)
        .map_err(|e| RehearseError(format!("cannot write {}: {e}", md_path.display())))?;
    Ok(vec![json_path, md_path])
}

/// The swarm's checks, settings and the machine, in rehearsal.md.
fn swarm_markdown(
    md: &mut String,
    r: &Rehearsal,
    machine: &MachineReport,
    settings: &dyn Fn(&str) -> serde_json::Value,
) {
    let _ = writeln!(md, "\n## Checks (nothing lost, nothing leaked, everything reaped)\n\n| check | limit | measured | verdict |\n|---|---|---|---|");
    for c in &r.checks {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            c.name,
            show(&c.limit),
            show(&c.measured),
            if c.ok { "ok" } else { "**NO-GO**" }
        );
    }
    let _ = writeln!(md, "\n## What took effect\n");
    for role in ["oracle", "discovery", "robot-0"] {
        let _ = writeln!(md, "- {role}: {}", show(&settings(role)));
    }
    let _ = writeln!(
        md,
        "\n## The machine meanwhile\n\n{}. A robot stall that the bare threads saw at the same moment is the machine's (a descheduled vCPU, an interrupt storm), not covey's.",
        machine_line(machine)
    );
}
