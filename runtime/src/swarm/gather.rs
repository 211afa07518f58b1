//! After a run of processes: the robots' records merged into the same outputs as
//! `covey simulate` (trajectory.csv, metrics.csv, summary.json, figures), plus every process's
//! counters (processes.csv) and the membership events.

use super::processes::ExitRecord;
use super::summary::{write_processes_csv, RobotTotals, RunSummary};
use crate::output::{write_json, MetricsJson, OutputError, Recorder};
use crate::plot::{self, PlotError, RunSeries};
use crate::report::{file_names, trajectory_figure, SimulationReport};
use crate::simulate::{cells_of, swarm_metrics};
use covey_core::{Controller, ParamVector, Point, RobotState, SwarmMetrics};
use covey_node::counters::ProcessCounters;
use covey_node::csv_text::RecordRow;
use covey_node::membership::{read_events, MembershipEvent};
use covey_node::scenario::Scenario;
use covey_node::{Mode, RunSpec};
use serde::Deserialize;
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

impl RunOutcome {
    /// Processes whose last incarnation ended with a non-zero status of its own or crashed (an
    /// error; a fault plan's kill or the supervisor's give-up is a signal covey sent and is listed
    /// in `failed` only). A run with one did not do what it was asked.
    pub fn errored(&self) -> Vec<&ExitRecord> {
        errored(&self.facts.exits)
    }

    /// [`Self::errored`] as one sentence, if any.
    pub fn errored_sentence(&self) -> Option<String> {
        let errored = self.errored();
        (!errored.is_empty()).then(|| {
            let names: Vec<String> = errored
                .iter()
                .map(|e| match e.signal {
                    Some(sig) => format!("{} (crashed on signal {sig})", e.name),
                    None => format!("{} (status {})", e.name, e.code.unwrap_or_default()),
                })
                .collect();
            format!(
                "{} process(es) ended with an error: {}; their logs are in processes/, the outputs hold what was recorded",
                names.len(),
                names.join(", ")
            )
        })
    }
}

/// The last incarnation of each process in `exits`, where it ended with a non-zero status.
fn errored(exits: &[ExitRecord]) -> Vec<&ExitRecord> {
    let mut last: std::collections::BTreeMap<&str, &ExitRecord> = std::collections::BTreeMap::new();
    for e in exits {
        if last.get(e.name.as_str()).is_none_or(|l| e.incarnation >= l.incarnation) {
            last.insert(&e.name, e);
        }
    }
    last.into_values()
        .filter(|e| match e.signal {
            Some(sig) => CRASHES.contains(&sig),
            None => e.code.is_some_and(|c| c != 0),
        })
        .collect()
}

/// Signals covey never sends (it sends KILL, TERM, INT, STOP and CONT): a process ended by one
/// crashed (an abort, a bad memory access), and that is an error of its own.
const CRASHES: [i32; 7] =
    [libc::SIGILL, libc::SIGTRAP, libc::SIGABRT, libc::SIGBUS, libc::SIGFPE, libc::SIGSEGV, libc::SIGSYS];

/// Why the results could not be gathered.
#[derive(Debug, thiserror::Error)]
pub enum GatherError {
    #[error("cannot read {}: {source}", .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// A robot's record holds a line that is not a state (`line` counts from 1, the header's).
    #[error("cannot read {}: line {line}: {why}", .path.display())]
    Corrupt { path: PathBuf, line: u64, why: &'static str },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("cannot compute the run's metrics: {0}")]
    Metrics(String),
}

/// One robot's record: its state at each step it completed, in order.
fn read_record(path: &Path, m: usize) -> Result<Vec<(u64, RobotState)>, GatherError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(GatherError::Read { path: path.to_path_buf(), source }),
    };
    let corrupt = |line: u64, why| GatherError::Corrupt { path: path.to_path_buf(), line, why };
    let line_of = |p: Option<&csv::Position>| p.map_or(0, csv::Position::line);
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(text.as_bytes());
    let mut records = reader.records().peekable();
    let mut rows = Vec::new();
    while let Some(record) = records.next() {
        let record = record.map_err(|e| corrupt(line_of(e.position()), "not text"))?;
        let line = line_of(record.position());
        if record.len() != 3 + m {
            // A robot killed mid-write leaves a partial last line; anything else is corruption.
            if records.peek().is_none() {
                break;
            }
            return Err(corrupt(line, "wrong number of fields"));
        }
        let row: RecordRow = record.deserialize(None).map_err(|e| match e.kind() {
            csv::ErrorKind::Deserialize { err, .. } if err.field() == Some(0) => corrupt(line, "bad step"),
            _ => corrupt(line, "bad number"),
        })?;
        let state =
            RobotState { position: Point::new(row.x, row.y), estimate: ParamVector::from_slice(&row.a) };
        rows.push((row.step, state));
    }
    Ok(rows)
}

/// The step column of a robot's record.
#[derive(Deserialize)]
struct StepField {
    step: u64,
}

/// The last step robot `id` has recorded so far (for progress), read from the file's tail.
pub fn progress_of(spec: &RunSpec, id: u32) -> u64 {
    let Ok(mut f) = std::fs::File::open(spec.robot_record(id)) else { return 0 };
    let len = f.metadata().map_or(0, |m| m.len());
    let from = len.saturating_sub(4096);
    if f.seek(SeekFrom::Start(from)).is_err() {
        return 0;
    }
    let mut tail = Vec::new();
    let _ = f.read_to_end(&mut tail);
    last_step(&tail, from == 0).unwrap_or(0)
}

/// The last step in `tail`, the end of a record (`whole` if it is the whole file; otherwise it
/// starts inside a line, which is not read).
fn last_step(tail: &[u8], whole: bool) -> Option<u64> {
    let start = if whole { 0 } else { tail.iter().position(|&b| b == b'\n').map_or(tail.len(), |i| i + 1) };
    let mut reader = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(&tail[start..]);
    reader.deserialize::<StepField>().filter_map(Result::ok).last().map(|s| s.step)
}

/// Every robot's states at the steps it completed, in step order: `[i]` is robot i's
/// `(step, state)` list. A run's records give it ([`read_records`]), and so does a recording
/// (`covey replay --to`).
pub type RobotStates = [Vec<(u64, RobotState)>];

/// Every robot's record of the run.
///
/// # Errors
/// A record is corrupt.
pub fn read_records(scenario: &Scenario, spec: &RunSpec) -> Result<Vec<Vec<(u64, RobotState)>>, GatherError> {
    let m = scenario.basis.len();
    (0..scenario.robots() as u32).map(|id| read_record(&spec.robot_record(id), m)).collect()
}

/// Merges the robots' states step by step into the outputs `covey simulate` writes
/// (trajectory.csv, metrics.csv, and the figures if asked), the metrics recomputed offline
/// exactly as the simulator does; `compute_seconds` is what the report says the run took.
///
/// # Errors
/// The metrics cannot be computed, or an output cannot be written.
pub fn write_outputs(
    scenario: &Scenario,
    records: &RobotStates,
    out: &Path,
    figures: bool,
    compute_seconds: f64,
) -> Result<SimulationReport, GatherError> {
    let n = scenario.robots();
    let m = scenario.basis.len();
    let last_step = records.iter().filter_map(|r| r.last().map(|(s, _)| *s)).max().unwrap_or(0);
    let mut ctl =
        Controller::new(scenario.region.clone(), scenario.basis.clone(), scenario.params, scenario.method)
            .map_err(|e| GatherError::Metrics(e.to_string()))?;
    let mut recorder = Recorder::create(out, n, m, last_step, scenario.output_every)?;
    let mut cursor = vec![0usize; records.len()];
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
            if let Some(slot) = by_id.get_mut(*id as usize) {
                *slot = c;
            }
        }
        by_id
    };
    let mut report = SimulationReport {
        name: scenario.name.clone(),
        out: out.to_path_buf(),
        steps: last_step,
        final_metrics,
        compute_seconds,
        rows: recorder.rows().to_vec(),
        paths: recorder.paths().to_vec(),
        final_cells,
        files: vec![out.join("trajectory.csv"), out.join("metrics.csv")],
    };
    drop(recorder);
    if figures {
        let fig = out.join("fig3_trajectories.png");
        trajectory_figure(scenario, &report, &fig)?;
        report.files.push(fig);
        report.files.extend(plot::metric_figures(
            out,
            &[RunSeries { label: &scenario.name, metrics: &report.rows }],
        )?);
    }
    Ok(report)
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
    let records = read_records(scenario, spec)?;
    let mut report = write_outputs(scenario, &records, out, figures, facts.wall_s)?;
    drop(records);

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

    let processes_csv = out.join("processes.csv");
    write_processes_csv(&processes_csv, &facts.exits, &counters)?;
    report.files.push(processes_csv);
    let summary = out.join("summary.json");
    report.files.push(summary.clone());
    let outcome = RunOutcome { report, facts, counters, events, failed };
    write_json(&summary, &summary_json(scenario, &outcome))?;
    Ok(outcome)
}

fn summary_json<'a>(scenario: &'a Scenario, o: &'a RunOutcome) -> RunSummary<'a> {
    let (r, facts) = (&o.report, &o.facts);
    RunSummary {
        basis_functions: scenario.basis.len(),
        command: "run",
        connect_seconds: facts.connected_s,
        covey_version: env!("CARGO_PKG_VERSION"),
        dt: scenario.params.dt,
        failed_processes: &o.failed,
        files: file_names(&r.files),
        final_metrics: MetricsJson::from(&r.final_metrics),
        iceoryx2_prefix: &facts.prefix,
        initial_metrics: r.rows.first().map(|row| MetricsJson::from(&row.metrics)),
        interrupted: facts.interrupted,
        leftover_resources: &facts.leftover_resources,
        membership_events: &o.events,
        mode: facts.mode,
        processes: &o.counters,
        rate_hz: facts.rate_hz,
        resources_removed: facts.resources_removed,
        robot_totals: RobotTotals::of(&o.counters),
        robots: scenario.robots(),
        scenario: &scenario.file,
        simulated_seconds: scenario.time_of(r.steps),
        steps: r.steps,
        steps_per_second: if facts.wall_s > 0.0 { r.steps as f64 / facts.wall_s } else { 0.0 },
        wall_seconds: facts.wall_s,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_run_errs_when_a_process_s_last_incarnation_ended_with_an_error() {
        let exit = |name: &str, incarnation, code, signal| ExitRecord {
            name: name.into(),
            pid: 1,
            incarnation,
            code,
            signal,
        };
        // Killed (by a plan) and restarted fine, or killed for good: not an error of its own.
        let fine = [
            exit("robot-0", 0, None, Some(9)),
            exit("robot-0", 1, Some(0), None),
            exit("robot-1", 0, None, Some(9)),
            exit("oracle", 0, Some(0), None),
        ];
        assert!(errored(&fine).is_empty());
        // An error before a good restart is history; a last incarnation's error is the run's.
        let bad = [
            exit("robot-0", 0, Some(1), None),
            exit("robot-0", 1, Some(0), None),
            exit("robot-2", 0, Some(0), None),
            exit("robot-2", 1, Some(3), None),
        ];
        let names: Vec<_> = errored(&bad).iter().map(|e| (e.name.as_str(), e.code)).collect();
        assert_eq!(names, vec![("robot-2", Some(3))]);
        // A crash (an abort, a bad memory access) is the process's own error, whatever sent it.
        let crashed =
            [exit("bridge-1", 0, None, Some(libc::SIGABRT)), exit("robot-3", 0, None, Some(libc::SIGSEGV))];
        let names: Vec<_> = errored(&crashed).iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec!["bridge-1", "robot-3"]);
    }

    use super::*;

    fn record(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("covey-gather-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("robot-0.csv");
        std::fs::write(&path, text).unwrap();
        path
    }

    fn clean(path: &Path) {
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_record_reads_back_to_its_states_and_a_partial_last_line_is_dropped() {
        let path = record(
            "good",
            "step,x,y,a0,a1\n0,0.25,0.5,0.1,1000000000000000000000\n1,5e-324,-0,0.2,0.0000001\n2,0.3,0.",
        );
        let rows = read_record(&path, 2).unwrap();
        let state = |x: f64, y: f64, a: [f64; 2]| RobotState {
            position: Point::new(x, y),
            estimate: ParamVector::from_slice(&a),
        };
        assert_eq!(rows, [(0, state(0.25, 0.5, [0.1, 1e21])), (1, state(5e-324, -0.0, [0.2, 1e-7]))]);
        assert!(rows[1].1.position.y.is_sign_negative());
        clean(&path);
        let missing = std::env::temp_dir().join(format!("covey-gather-{}-none.csv", std::process::id()));
        assert_eq!(read_record(&missing, 2).unwrap(), [], "a robot that never started recorded nothing");
    }

    #[test]
    fn a_corrupt_record_is_a_one_line_error_naming_the_line() {
        for (text, why) in [
            ("step,x,y,a0\n0,0.25,0.5,0.1\n1,0.3,0.5\n2,0.3,0.5,0.1\n", "line 3: wrong number of fields"),
            ("step,x,y,a0\n0,0.25,0.5,0.1\nx,0.3,0.5,0.1\n2,0.3,0.5,0.1\n", "line 3: bad step"),
            ("step,x,y,a0\n0,0.25,0.5,0.1\n1,0.3,0.5,-\n2,0.3,0.5,0.1\n", "line 3: bad number"),
            ("step,x,y,a0\n0,0.25,0.5,0.1\n1,\"0.3\",0.5,nan-ish\n", "line 3: bad number"),
        ] {
            let path = record("corrupt", text);
            let e = read_record(&path, 1).unwrap_err().to_string();
            assert_eq!(e, format!("cannot read {}: {why}", path.display()));
            clean(&path);
        }
    }

    #[test]
    fn progress_is_the_last_step_of_the_tail() {
        assert_eq!(last_step(b"step,x,y,a0\n0,0.1,0.2,0.3\n1,0.1,0.2,0.3\n", true), Some(1));
        assert_eq!(
            last_step(b"3,0.1,0.2,0.3\n41,0.1,0.2,0.3\n42,0.1", false),
            Some(42),
            "a partial line's step counts"
        );
        assert_eq!(last_step(b"7,0.1,0.2,0.3\n", false), None, "the first line of a tail is cut");
        assert_eq!(last_step(b"step,x,y,a0\n", true), None);
    }
}
