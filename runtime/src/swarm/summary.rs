//! The documents a run of processes adds to the simulator's outputs: `processes.csv` (how each
//! process ended and what it counted) and `summary.json` of `covey run`. Gather fills them in; they
//! use nothing of gather's.

use super::processes::ExitRecord;
use crate::output::{sorted_keys, MetricsJson, OutputError};
use covey_node::counters::ProcessCounters;
use covey_node::membership::MembershipEvent;
use covey_node::scenario::ScenarioFile;
use covey_node::Mode;
use serde::Serialize;
use std::path::Path;

/// The header of `processes.csv`: the fields of [`ProcessRow`] (tested). Written before any row,
/// so a run without processes still has it.
pub const PROCESSES_HEADER: &str = "process,pid,exit_code,signal,steps,samples_sent,samples_received,samples_rejected,samples_missed,deadline_misses,ticks_skipped,measurements_missing,oracle_errors,subscriptions,max_rss_kb,open_fds,wake_lateness_p50_ns,wake_lateness_p99_ns,wake_lateness_max_ns,data_age_p50_ns,data_age_p99_ns,data_age_max_ns";

/// One row of `processes.csv`: one incarnation of a process. The counters are those of its last
/// incarnation, the only ones on disk; other incarnations, and processes that left none, have
/// those columns empty.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProcessRow<'a> {
    pub process: &'a str,
    pub pid: u32,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    pub steps: Option<u64>,
    pub samples_sent: Option<u64>,
    pub samples_received: Option<u64>,
    pub samples_rejected: Option<u64>,
    pub samples_missed: Option<u64>,
    pub deadline_misses: Option<u64>,
    pub ticks_skipped: Option<u64>,
    pub measurements_missing: Option<u64>,
    pub oracle_errors: Option<u64>,
    pub subscriptions: Option<u64>,
    pub max_rss_kb: Option<u64>,
    pub open_fds: Option<u64>,
    pub wake_lateness_p50_ns: Option<u64>,
    pub wake_lateness_p99_ns: Option<u64>,
    pub wake_lateness_max_ns: Option<u64>,
    pub data_age_p50_ns: Option<u64>,
    pub data_age_p99_ns: Option<u64>,
    pub data_age_max_ns: Option<u64>,
}

impl<'a> ProcessRow<'a> {
    /// The row of the incarnation `e`, with the counters `c` if it left them.
    pub fn new(e: &'a ExitRecord, c: Option<&ProcessCounters>) -> Self {
        let n = |f: fn(&ProcessCounters) -> u64| c.map(f);
        ProcessRow {
            process: &e.name,
            pid: e.pid,
            exit_code: e.code,
            signal: e.signal,
            steps: n(|c| c.steps),
            samples_sent: n(|c| c.samples_sent),
            samples_received: n(|c| c.samples_received),
            samples_rejected: n(ProcessCounters::rejected_total),
            samples_missed: n(|c| c.samples_missed),
            deadline_misses: n(|c| c.deadline_misses),
            ticks_skipped: n(|c| c.ticks_skipped),
            measurements_missing: n(|c| c.measurements_missing),
            oracle_errors: n(|c| c.oracle_errors),
            subscriptions: n(|c| c.subscriptions),
            max_rss_kb: n(|c| c.max_rss_kb),
            open_fds: n(|c| c.open_fds),
            wake_lateness_p50_ns: n(|c| c.wake_lateness.p50_ns),
            wake_lateness_p99_ns: n(|c| c.wake_lateness.p99_ns),
            wake_lateness_max_ns: n(|c| c.wake_lateness.max_ns),
            data_age_p50_ns: n(|c| c.data_age.p50_ns),
            data_age_p99_ns: n(|c| c.data_age.p99_ns),
            data_age_max_ns: n(|c| c.data_age.max_ns),
        }
    }
}

/// The rows of `processes.csv`: every incarnation of every process in `exits`, in order.
pub fn process_rows<'a>(exits: &'a [ExitRecord], counters: &[ProcessCounters]) -> Vec<ProcessRow<'a>> {
    let latest = |e: &ExitRecord| !exits.iter().any(|o| o.name == e.name && o.incarnation > e.incarnation);
    let name_of = |c: &ProcessCounters| c.robot.map_or(c.role.clone(), |r| format!("robot-{r}"));
    exits
        .iter()
        .map(|e| ProcessRow::new(e, counters.iter().filter(|_| latest(e)).find(|c| name_of(c) == e.name)))
        .collect()
}

/// Writes `processes.csv` to `path`.
///
/// # Errors
/// The file cannot be written.
pub fn write_processes_csv(
    path: &Path,
    exits: &[ExitRecord],
    counters: &[ProcessCounters],
) -> Result<(), OutputError> {
    let error = |source| OutputError { path: path.to_path_buf(), source };
    let mut out =
        csv::WriterBuilder::new().has_headers(false).from_path(path).map_err(|e| error(e.into()))?;
    out.write_record(PROCESSES_HEADER.split(',')).map_err(|e| error(e.into()))?;
    for row in process_rows(exits, counters) {
        out.serialize(row).map_err(|e| error(e.into()))?;
    }
    out.flush().map_err(error)
}

/// `summary.json` of `covey run`. Fields in alphabetical order at every level, the order the file
/// has always had (it was a `json!` document, whose keys serde_json sorts); no document fixes
/// another. The other crates' types (the scenario, the counters, the events) are written with
/// their keys sorted too ([`sorted_keys`]).
#[derive(Debug, Serialize)]
pub struct RunSummary<'a> {
    pub basis_functions: usize,
    pub command: &'static str,
    pub connect_seconds: f64,
    pub covey_version: &'static str,
    pub dt: f64,
    pub failed_processes: &'a [String],
    pub files: Vec<String>,
    pub final_metrics: MetricsJson,
    pub iceoryx2_prefix: &'a str,
    pub initial_metrics: Option<MetricsJson>,
    pub interrupted: bool,
    pub leftover_resources: &'a [String],
    #[serde(serialize_with = "sorted_keys")]
    pub membership_events: &'a [MembershipEvent],
    pub mode: Mode,
    #[serde(serialize_with = "sorted_keys")]
    pub processes: &'a [ProcessCounters],
    pub rate_hz: f64,
    pub resources_removed: usize,
    pub robot_totals: RobotTotals,
    pub robots: usize,
    #[serde(serialize_with = "sorted_keys")]
    pub scenario: &'a ScenarioFile,
    pub simulated_seconds: f64,
    pub steps: u64,
    pub steps_per_second: f64,
    pub wall_seconds: f64,
}

/// The robots' counters summed (RSS: the largest and the mean). Alphabetical, as [`RunSummary`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RobotTotals {
    pub deadline_misses: u64,
    pub max_rss_kb: u64,
    pub mean_rss_kb: u64,
    pub measurements_missing: u64,
    pub oracle_errors: u64,
    pub samples_missed: u64,
    pub samples_received: u64,
    pub samples_rejected: u64,
    pub samples_sent: u64,
    pub steps: u64,
    pub ticks_skipped: u64,
}

impl RobotTotals {
    /// The totals over the robots among `counters`.
    pub fn of(counters: &[ProcessCounters]) -> Self {
        let robots: Vec<&ProcessCounters> = counters.iter().filter(|c| c.role == "robot").collect();
        let sum = |f: fn(&ProcessCounters) -> u64| robots.iter().map(|c| f(c)).sum::<u64>();
        RobotTotals {
            deadline_misses: sum(|c| c.deadline_misses),
            max_rss_kb: robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0),
            mean_rss_kb: sum(|c| c.max_rss_kb).checked_div(robots.len() as u64).unwrap_or(0),
            measurements_missing: sum(|c| c.measurements_missing),
            oracle_errors: sum(|c| c.oracle_errors),
            samples_missed: sum(|c| c.samples_missed),
            samples_received: sum(|c| c.samples_received),
            samples_rejected: sum(ProcessCounters::rejected_total),
            samples_sent: sum(|c| c.samples_sent),
            steps: sum(|c| c.steps),
            ticks_skipped: sum(|c| c.ticks_skipped),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exit(name: &str, pid: u32, incarnation: u32, code: Option<i32>, signal: Option<i32>) -> ExitRecord {
        ExitRecord { name: name.into(), pid, incarnation, code, signal }
    }

    fn robot(id: u32, steps: u64) -> ProcessCounters {
        let mut c = ProcessCounters { role: "robot".into(), robot: Some(id), steps, ..Default::default() };
        c.samples_sent = steps;
        c.samples_received = 1205;
        c.max_rss_kb = 15444 + u64::from(id);
        c.open_fds = 80;
        c.wake_lateness.p50_ns = 111935;
        c.wake_lateness.max_ns = 1855487;
        c.data_age.p99_ns = 8757247;
        c
    }

    #[test]
    fn processes_csv_has_its_columns_and_empty_fields_where_nothing_was_counted() {
        let dir = std::env::temp_dir().join(format!("covey-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("processes.csv");
        let exits = [
            exit("oracle", 32237, 0, Some(0), None),
            exit("robot-0", 32239, 0, None, Some(9)),
            exit("robot-0", 32300, 1, Some(0), None),
            exit("robot-1", 32240, 0, Some(1), None),
        ];
        let oracle =
            ProcessCounters { role: "oracle".into(), steps: 1608, max_rss_kb: 8652, ..Default::default() };
        write_processes_csv(&path, &exits, &[oracle, robot(0, 200)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            format!(
                "{PROCESSES_HEADER}\n\
                 oracle,32237,0,,1608,0,0,0,0,0,0,0,0,0,8652,0,0,0,0,0,0,0\n\
                 robot-0,32239,,9,,,,,,,,,,,,,,,,,,\n\
                 robot-0,32300,0,,200,200,1205,0,0,0,0,0,0,0,15444,80,111935,0,1855487,0,8757247,0\n\
                 robot-1,32240,1,,,,,,,,,,,,,,,,,,,\n"
            ),
            "an earlier incarnation and a process without counters have the counter columns empty"
        );
        write_processes_csv(&path, &[], &[]).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), format!("{PROCESSES_HEADER}\n"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_processes_header_is_the_rows_fields() {
        let e = exit("robot-2", 1, 0, Some(0), None);
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(ProcessRow::new(&e, None)).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(PROCESSES_HEADER));
        assert_eq!(PROCESSES_HEADER.split(',').count(), 22);
    }

    #[test]
    fn the_totals_sum_the_robots_only() {
        let oracle = ProcessCounters { role: "oracle".into(), steps: 1608, ..Default::default() };
        let t = RobotTotals::of(&[oracle, robot(0, 200), robot(1, 100)]);
        assert_eq!((t.steps, t.samples_sent, t.samples_received), (300, 300, 2410));
        assert_eq!((t.max_rss_kb, t.mean_rss_kb), (15445, 15444));
        assert_eq!(RobotTotals::of(&[]), RobotTotals::default(), "no robots: zeros, no division");
        let text = serde_json::to_string(&t).unwrap();
        assert_eq!(text, serde_json::to_value(t).unwrap().to_string(), "alphabetical, as before");
    }
}
