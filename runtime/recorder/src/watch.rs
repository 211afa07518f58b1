//! What the recorder reads besides samples: the processes' heartbeats (and their RSS from
//! /proc) as `/covey/counters` rows about once a second, and the supervisor's and discovery's
//! event logs, followed as they grow, as `foxglove.Log` messages.

use crate::scene::Time;
use covey_node::heartbeat::{beat_path, Heartbeat};
use serde::{Deserialize, Serialize};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// One process's row of `/covey/counters` (Foxglove's Table panel shows the array).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CounterRow {
    pub name: String,
    pub pid: u32,
    pub incarnation: u64,
    pub steps: u64,
    pub deadline_misses: u64,
    pub ticks_skipped: u64,
    pub lateness_p99_ms: f64,
    pub data_age_p50_ms: f64,
    pub samples_missed: u64,
    pub samples_rejected: u64,
    pub measurements_missing: u64,
    pub neighbours: u64,
    pub rss_mb: f64,
    /// Seconds since the beat was written (a stalled process shows a growing age).
    pub beat_age_s: f64,
}

impl CounterRow {
    /// The row of process `name` from its beat; `rss_kb` from /proc, `now_ns` CLOCK_MONOTONIC.
    pub fn new(name: &str, b: &Heartbeat, rss_kb: Option<u64>, now_ns: u64) -> Self {
        CounterRow {
            name: name.to_string(),
            pid: b.pid,
            incarnation: b.incarnation,
            steps: b.steps,
            deadline_misses: b.deadline_misses,
            ticks_skipped: b.ticks_skipped,
            lateness_p99_ms: b.lateness_p99_ns as f64 / 1e6,
            data_age_p50_ms: b.data_age_p50_ns as f64 / 1e6,
            samples_missed: b.samples_missed,
            samples_rejected: b.samples_rejected,
            measurements_missing: b.measurements_missing,
            neighbours: b.neighbours,
            rss_mb: rss_kb.map_or(0.0, |kb| kb as f64 / 1024.0),
            beat_age_s: now_ns.saturating_sub(b.time_ns) as f64 / 1e9,
        }
    }
}

/// One message of `/covey/counters`: every process that has beaten, and the swarm's totals.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CountersMessage {
    pub processes: Vec<CounterRow>,
    pub deadline_misses: u64,
    pub samples_missed: u64,
    pub restarts: u64,
    pub rss_mb: f64,
}

impl CountersMessage {
    pub fn from_rows(processes: Vec<CounterRow>) -> Self {
        CountersMessage {
            deadline_misses: processes.iter().map(|r| r.deadline_misses).sum(),
            samples_missed: processes.iter().map(|r| r.samples_missed).sum(),
            restarts: processes.iter().map(|r| r.incarnation).sum(),
            rss_mb: processes.iter().map(|r| r.rss_mb).sum(),
            processes,
        }
    }
}

/// The counters of processes `names` from their beats in `dir` (processes without a beat yet are
/// left out).
pub fn read_counters(dir: &Path, names: &[String], now_ns: u64) -> CountersMessage {
    let rows = names
        .iter()
        .filter_map(|name| {
            let beat = Heartbeat::read(&beat_path(dir, name))?;
            let rss = covey_node::procfs::statm(beat.pid).map(|s| s.resident_kb());
            Some(CounterRow::new(name, &beat, rss, now_ns))
        })
        .collect();
    CountersMessage::from_rows(rows)
}

/// A `foxglove.Log` message.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogMessage {
    pub timestamp: Time,
    /// 2 info, 3 warning, 4 error.
    pub level: u8,
    pub message: String,
    pub name: String,
    pub file: String,
    pub line: u32,
}

pub const INFO: u8 = 2;
pub const WARNING: u8 = 3;

/// A line of `supervisor-events.jsonl` (the supervisor's `SupervisorEvent`).
#[derive(Deserialize)]
struct SupervisorLine {
    at_ns: u64,
    process: String,
    pid: u32,
    incarnation: u32,
    kind: String,
    detail: String,
}

/// A line of `discovery-events.jsonl` (covey_node::membership).
#[derive(Deserialize)]
struct DiscoveryLine {
    robot: u32,
    kind: String,
    at_ns: u64,
    epoch: u64,
}

/// The log message of one supervisor event; `realtime_minus_monotonic_ns` turns its
/// CLOCK_MONOTONIC time into the recording's CLOCK_REALTIME. `None` for a line that is not one.
pub fn supervisor_log(line: &str, realtime_minus_monotonic_ns: i128) -> Option<LogMessage> {
    let e: SupervisorLine = serde_json::from_str(line).ok()?;
    let failed = e.kind == "exit" && !e.detail.contains("status 0");
    let level = if matches!(e.kind.as_str(), "kill" | "stop" | "watchdog" | "give-up") || failed {
        WARNING
    } else {
        INFO
    };
    Some(LogMessage {
        timestamp: Time::from_ns(shift(e.at_ns, realtime_minus_monotonic_ns)),
        level,
        message: format!(
            "{} {} (pid {}, incarnation {}) {}",
            e.kind, e.process, e.pid, e.incarnation, e.detail
        ),
        name: "supervisor".into(),
        file: "supervisor-events.jsonl".into(),
        line: 0,
    })
}

/// The log message of one membership event (as [`supervisor_log`]).
pub fn discovery_log(line: &str, realtime_minus_monotonic_ns: i128) -> Option<LogMessage> {
    let e: DiscoveryLine = serde_json::from_str(line).ok()?;
    Some(LogMessage {
        timestamp: Time::from_ns(shift(e.at_ns, realtime_minus_monotonic_ns)),
        level: if e.kind == "joined" { INFO } else { WARNING },
        message: format!("robot {} {} (graph epoch {})", e.robot, e.kind, e.epoch),
        name: "discovery".into(),
        file: "discovery-events.jsonl".into(),
        line: 0,
    })
}

fn shift(ns: u64, by: i128) -> u64 {
    (i128::from(ns) + by).clamp(0, i128::from(u64::MAX)) as u64
}

/// Follows a file that is appended to: each call returns the lines completed since the last.
#[derive(Debug)]
pub struct Tail {
    path: PathBuf,
    offset: u64,
    partial: String,
    /// Lines handed out so far.
    pub lines: u64,
}

impl Tail {
    pub fn new(path: PathBuf) -> Self {
        Tail { path, offset: 0, partial: String::new(), lines: 0 }
    }

    /// The whole lines appended since the last call (a line still being written waits).
    pub fn new_lines(&mut self) -> Vec<String> {
        let Ok(mut f) = std::fs::File::open(&self.path) else { return Vec::new() };
        let mut text = String::new();
        if f.seek(SeekFrom::Start(self.offset)).is_err() || f.read_to_string(&mut text).is_err() {
            return Vec::new();
        }
        self.offset += text.len() as u64;
        self.partial.push_str(&text);
        let mut out = Vec::new();
        while let Some(end) = self.partial.find('\n') {
            let line: String = self.partial.drain(..=end).collect();
            out.push(line.trim_end().to_string());
        }
        self.lines += out.len() as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn supervisor_events_become_logs_at_the_realtime_of_the_event() {
        let line = r#"{"at_ns":5000000000,"process":"robot-3","pid":42,"incarnation":1,"kind":"kill","detail":"SIGKILL (fault plan)"}"#;
        let log = supervisor_log(line, 1_000_000_000).unwrap();
        assert_eq!(log.timestamp, Time { sec: 6, nsec: 0 });
        assert_eq!(log.level, WARNING);
        assert_eq!(log.message, "kill robot-3 (pid 42, incarnation 1) SIGKILL (fault plan)");
        assert_eq!(log.name, "supervisor");
        let ok = r#"{"at_ns":1,"process":"robot-0","pid":7,"incarnation":0,"kind":"exit","detail":"exited with status 0"}"#;
        assert_eq!(supervisor_log(ok, 0).unwrap().level, INFO);
        let bad = r#"{"at_ns":1,"process":"oracle","pid":7,"incarnation":0,"kind":"exit","detail":"ended by signal 9"}"#;
        assert_eq!(supervisor_log(bad, 0).unwrap().level, WARNING);
        assert!(supervisor_log("{\"at_ns\":1", 0).is_none());
    }

    #[test]
    fn membership_events_become_logs() {
        let line = r#"{"robot":4,"kind":"left","at_ns":2500000000,"last_seen_ns":1,"epoch":17}"#;
        let log = discovery_log(line, -500_000_000).unwrap();
        assert_eq!(log.timestamp, Time { sec: 2, nsec: 0 });
        assert_eq!((log.level, log.message.as_str()), (WARNING, "robot 4 left (graph epoch 17)"));
        let joined = r#"{"robot":4,"kind":"joined","at_ns":1,"last_seen_ns":1,"epoch":18}"#;
        assert_eq!(discovery_log(joined, 0).unwrap().level, INFO);
    }

    #[test]
    fn a_tail_hands_out_whole_lines_once() {
        let dir = std::env::temp_dir().join(format!("covey-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("events.jsonl");
        let mut t = Tail::new(path.clone());
        assert!(t.new_lines().is_empty(), "no file yet");
        let mut f = std::fs::File::create(&path).unwrap();
        write!(f, "one\ntw").unwrap();
        assert_eq!(t.new_lines(), vec!["one"]);
        write!(f, "o\nthree\n").unwrap();
        assert_eq!(t.new_lines(), vec!["two", "three"]);
        assert!(t.new_lines().is_empty());
        assert_eq!(t.lines, 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn counter_rows_take_the_beat_and_the_rss() {
        let beat = Heartbeat {
            time_ns: 1_000_000_000,
            pid: 9,
            steps: 100,
            deadline_misses: 2,
            samples_missed: 3,
            lateness_p99_ns: 1_500_000,
            data_age_p50_ns: 250_000,
            incarnation: 1,
            ..Heartbeat::default()
        };
        let row = CounterRow::new("robot-1", &beat, Some(2048), 3_000_000_000);
        assert_eq!((row.steps, row.deadline_misses, row.samples_missed), (100, 2, 3));
        assert_eq!((row.lateness_p99_ms, row.data_age_p50_ms, row.rss_mb), (1.5, 0.25, 2.0));
        assert_eq!(row.beat_age_s, 2.0);
        let other = CounterRow::new("oracle", &Heartbeat { deadline_misses: 1, ..beat }, None, 0);
        let msg = CountersMessage::from_rows(vec![row, other]);
        assert_eq!((msg.deadline_misses, msg.samples_missed, msg.restarts), (3, 6, 2));
        assert_eq!(msg.rss_mb, 2.0);
    }
}
