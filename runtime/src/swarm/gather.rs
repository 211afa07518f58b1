//! After a run of processes: the robots' records merged into the same outputs as
//! `covey simulate` (trajectory.csv, metrics.csv, summary.json, figures), plus every process's
//! counters (processes.csv) and the membership events.

use super::processes::ExitRecord;
use crate::output::{metrics_json, write_json, OutputError, Recorder};
use crate::plot::{self, PlotError, RunSeries};
use crate::report::{trajectory_figure, SimulationReport};
use crate::simulate::{cells_of, swarm_metrics};
use covey_core::{Controller, ParamVector, Point, RobotState, SwarmMetrics};
use covey_node::counters::ProcessCounters;
use covey_node::membership::{read_events, MembershipEvent};
use covey_node::scenario::Scenario;
use covey_node::{Mode, RunSpec};
use std::fmt;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// What the launcher knows of a run besides the records.
#[derive(Clone, Debug)]
pub struct RunFacts {
    pub mode: Mode,
    pub rate_hz: f64,
    pub prefix: String,
    /// Seconds from the first spawn until every process was ready.
    pub connected_s: f64,
    /// Seconds from `go` until the last robot exited.
    pub wall_s: f64,
    /// How every incarnation of every process ended.
    pub exits: Vec<ExitRecord>,
    pub resources_removed: usize,
    pub leftover_resources: Vec<String>,
    pub interrupted: bool,
}

/// A finished run of processes.
#[derive(Debug)]
pub struct RunOutcome {
    pub report: SimulationReport,
    pub facts: RunFacts,
    pub counters: Vec<ProcessCounters>,
    pub events: Vec<MembershipEvent>,
    /// Processes that did not exit with status 0.
    pub failed: Vec<String>,
}

/// Why the results could not be gathered.
#[derive(Debug)]
pub enum GatherError {
    Read { path: PathBuf, message: String },
    Output(OutputError),
    Plot(PlotError),
    Metrics(String),
}

impl fmt::Display for GatherError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GatherError::Read { path, message } => write!(f, "cannot read {}: {message}", path.display()),
            GatherError::Output(e) => e.fmt(f),
            GatherError::Plot(e) => e.fmt(f),
            GatherError::Metrics(e) => write!(f, "cannot compute the run's metrics: {e}"),
        }
    }
}

impl std::error::Error for GatherError {}

impl From<OutputError> for GatherError {
    fn from(e: OutputError) -> Self {
        GatherError::Output(e)
    }
}
impl From<PlotError> for GatherError {
    fn from(e: PlotError) -> Self {
        GatherError::Plot(e)
    }
}

/// One robot's record: its state at each step it completed, in order.
fn read_record(path: &Path, m: usize) -> Result<Vec<(u64, RobotState)>, GatherError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(GatherError::Read { path: path.to_path_buf(), message: e.to_string() }),
    };
    let bad = |line: usize, why: &str| GatherError::Read {
        path: path.to_path_buf(),
        message: format!("line {line}: {why}"),
    };
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 3 + m {
            // A robot killed mid-write leaves a partial last line; anything else is corruption.
            if n + 1 == text.lines().count() {
                break;
            }
            return Err(bad(n + 1, "wrong number of fields"));
        }
        let step: u64 = fields[0].parse().map_err(|_| bad(n + 1, "bad step"))?;
        let nums: Result<Vec<f64>, _> = fields[1..].iter().map(|f| f.parse::<f64>()).collect();
        let nums = nums.map_err(|_| bad(n + 1, "bad number"))?;
        rows.push((
            step,
            RobotState {
                position: Point::new(nums[0], nums[1]),
                estimate: ParamVector::from_slice(&nums[2..]),
            },
        ));
    }
    Ok(rows)
}

/// The last step robot `id` has recorded so far (for progress), read from the file's tail.
pub fn progress_of(spec: &RunSpec, id: u32) -> u64 {
    let Ok(mut f) = std::fs::File::open(spec.robot_record(id)) else { return 0 };
    let len = f.metadata().map_or(0, |m| m.len());
    let from = len.saturating_sub(4096);
    if f.seek(SeekFrom::Start(from)).is_err() {
        return 0;
    }
    let mut tail = String::new();
    let _ = f.read_to_string(&mut tail);
    tail.lines().rev().filter_map(|l| l.split(',').next()?.parse::<u64>().ok()).next().unwrap_or(0)
}

/// Merges the run's records and counters into `out`.
///
/// # Errors
/// A record is corrupt, or an output cannot be written.
pub fn gather(
    scenario: &Scenario,
    spec: &RunSpec,
    out: &Path,
    figures: bool,
    facts: RunFacts,
) -> Result<RunOutcome, GatherError> {
    let n = scenario.robots();
    let m = scenario.basis.len();
    let mut records = Vec::with_capacity(n);
    for id in 0..n as u32 {
        records.push(read_record(&spec.robot_record(id), m)?);
    }
    let last_step = records.iter().filter_map(|r| r.last().map(|(s, _)| *s)).max().unwrap_or(0);
    let mut ctl =
        Controller::new(scenario.region.clone(), scenario.basis.clone(), scenario.params, scenario.method)
            .map_err(|e| GatherError::Metrics(e.to_string()))?;
    let mut recorder = Recorder::create(out, n, m, last_step, scenario.output_every)?;
    let mut cursor = vec![0usize; n];
    let mut final_metrics = SwarmMetrics::default();
    let (mut ids, mut states) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for step in 0..=last_step {
        ids.clear();
        states.clear();
        for (id, rec) in records.iter().enumerate() {
            while cursor[id] < rec.len() && rec[cursor[id]].0 < step {
                cursor[id] += 1;
            }
            if let Some((s, st)) = rec.get(cursor[id]) {
                if *s == step {
                    ids.push(id as u32);
                    states.push(*st);
                }
            }
        }
        if states.is_empty() {
            continue;
        }
        let on_cadence = step % scenario.output_every == 0 || step == last_step;
        let metrics = if on_cadence {
            swarm_metrics(&mut ctl, &ids, &states, &scenario.truth)
                .map_err(|e| GatherError::Metrics(e.to_string()))?
        } else {
            SwarmMetrics::default()
        };
        final_metrics = metrics;
        recorder.record_states(step, scenario.time_of(step), Some(&ids), &states, &metrics)?;
    }
    recorder.flush()?;
    let final_cells = if states.is_empty() {
        Vec::new()
    } else {
        let cells = cells_of(&mut ctl, &ids, &states).map_err(|e| GatherError::Metrics(e.to_string()))?;
        let mut by_id = vec![Vec::new(); n];
        for (id, c) in ids.iter().zip(cells) {
            by_id[*id as usize] = c;
        }
        by_id
    };
    let mut report = SimulationReport {
        name: scenario.name.clone(),
        out: out.to_path_buf(),
        steps: last_step,
        final_metrics,
        compute_seconds: facts.wall_s,
        rows: recorder.rows().to_vec(),
        paths: recorder.paths().to_vec(),
        final_cells,
        files: vec![out.join("trajectory.csv"), out.join("metrics.csv")],
    };
    drop(recorder);

    let mut counters = Vec::new();
    for name in ["oracle".to_string(), "discovery".to_string()]
        .into_iter()
        .chain((0..n).map(|i| format!("robot-{i}")))
    {
        if let Ok(text) = std::fs::read_to_string(spec.counters_path(&name)) {
            if let Ok(c) = serde_json::from_str::<ProcessCounters>(&text) {
                counters.push(c);
            }
        }
    }
    let events: Vec<MembershipEvent> = read_events(spec);
    let failed: Vec<String> = facts
        .exits
        .iter()
        .filter(|e| e.code != Some(0))
        .map(|ExitRecord { name, pid, code, signal: sig, .. }| match (code, sig) {
            (_, Some(sig)) => format!("{name} (pid {pid}) was ended by signal {sig}"),
            (Some(c), _) => format!("{name} (pid {pid}) exited with status {c}"),
            _ => format!("{name} (pid {pid}) did not exit"),
        })
        .collect();

    if figures {
        let fig = out.join("fig3_trajectories.png");
        trajectory_figure(scenario, &report, &fig)?;
        report.files.push(fig);
        report.files.extend(plot::metric_figures(
            out,
            &[RunSeries { label: &scenario.name, metrics: &report.rows }],
        )?);
    }
    let processes_csv = out.join("processes.csv");
    write_processes_csv(&processes_csv, &counters, &facts)?;
    report.files.push(processes_csv);
    let summary = out.join("summary.json");
    report.files.push(summary.clone());
    let outcome = RunOutcome { report, facts, counters, events, failed };
    write_json(&summary, &summary_json(scenario, &outcome))?;
    Ok(outcome)
}

fn write_processes_csv(
    path: &Path,
    counters: &[ProcessCounters],
    facts: &RunFacts,
) -> Result<(), OutputError> {
    let mut text = String::from(
        "process,pid,exit_code,signal,steps,samples_sent,samples_received,samples_rejected,samples_missed,deadline_misses,ticks_skipped,measurements_missing,oracle_errors,subscriptions,max_rss_kb,open_fds,wake_lateness_p50_ns,wake_lateness_p99_ns,wake_lateness_max_ns,data_age_p50_ns,data_age_p99_ns,data_age_max_ns\n",
    );
    let latest =
        |e: &ExitRecord| !facts.exits.iter().any(|o| o.name == e.name && o.incarnation > e.incarnation);
    for e in &facts.exits {
        let (name, pid, code, sig) = (&e.name, &e.pid, &e.code, &e.signal);
        // The counters on disk are those of a process's last incarnation.
        let c = counters.iter().filter(|_| latest(e)).find(|c| {
            let cname = c.robot.map_or(c.role.clone(), |r| format!("robot-{r}"));
            &cname == name
        });
        let opt = |v: Option<i32>| v.map_or(String::new(), |v| v.to_string());
        let row = match c {
            Some(c) => format!(
                "{name},{pid},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                opt(*code),
                opt(*sig),
                c.steps,
                c.samples_sent,
                c.samples_received,
                c.rejected_total(),
                c.samples_missed,
                c.deadline_misses,
                c.ticks_skipped,
                c.measurements_missing,
                c.oracle_errors,
                c.subscriptions,
                c.max_rss_kb,
                c.open_fds,
                c.wake_lateness.p50_ns,
                c.wake_lateness.p99_ns,
                c.wake_lateness.max_ns,
                c.data_age.p50_ns,
                c.data_age.p99_ns,
                c.data_age.max_ns
            ),
            None => format!("{name},{pid},{},{},,,,,,,,,,,,,,,,,,\n", opt(*code), opt(*sig)),
        };
        text.push_str(&row);
    }
    std::fs::write(path, text).map_err(|source| OutputError { path: path.to_path_buf(), source })
}

fn summary_json(scenario: &Scenario, o: &RunOutcome) -> serde_json::Value {
    let r = &o.report;
    let robots: Vec<&ProcessCounters> = o.counters.iter().filter(|c| c.role == "robot").collect();
    let sum = |f: fn(&ProcessCounters) -> u64| robots.iter().map(|c| f(c)).sum::<u64>();
    let max_rss = robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0);
    let mean_rss = if robots.is_empty() {
        0
    } else {
        robots.iter().map(|c| c.max_rss_kb).sum::<u64>() / robots.len() as u64
    };
    serde_json::json!({
        "covey_version": env!("CARGO_PKG_VERSION"),
        "command": "run",
        "mode": o.facts.mode,
        "rate_hz": o.facts.rate_hz,
        "scenario": scenario.file,
        "robots": scenario.robots(),
        "basis_functions": scenario.basis.len(),
        "dt": scenario.params.dt,
        "steps": r.steps,
        "simulated_seconds": scenario.time_of(r.steps),
        "initial_metrics": r.rows.first().map(|row| metrics_json(&row.metrics)),
        "final_metrics": metrics_json(&r.final_metrics),
        "connect_seconds": o.facts.connected_s,
        "wall_seconds": o.facts.wall_s,
        "steps_per_second": if o.facts.wall_s > 0.0 { r.steps as f64 / o.facts.wall_s } else { 0.0 },
        "interrupted": o.facts.interrupted,
        "iceoryx2_prefix": o.facts.prefix,
        "resources_removed": o.facts.resources_removed,
        "leftover_resources": o.facts.leftover_resources,
        "failed_processes": o.failed,
        "membership_events": o.events,
        "robot_totals": {
            "steps": sum(|c| c.steps),
            "samples_sent": sum(|c| c.samples_sent),
            "samples_received": sum(|c| c.samples_received),
            "samples_rejected": sum(ProcessCounters::rejected_total),
            "samples_missed": sum(|c| c.samples_missed),
            "deadline_misses": sum(|c| c.deadline_misses),
            "ticks_skipped": sum(|c| c.ticks_skipped),
            "measurements_missing": sum(|c| c.measurements_missing),
            "oracle_errors": sum(|c| c.oracle_errors),
            "max_rss_kb": max_rss,
            "mean_rss_kb": mean_rss,
        },
        "processes": o.counters,
        "files": r.files.iter().filter_map(|p| p.file_name()).map(|f| f.to_string_lossy().into_owned()).collect::<Vec<_>>(),
    })
}
