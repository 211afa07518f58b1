//! What every process counts, written as `<process>.json` into the run folder when it exits and
//! gathered by the launcher.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Percentiles of a latency-like quantity, in nanoseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

/// A histogram of nanosecond values (1 ns to 100 s, 3 significant digits).
#[derive(Debug, Clone)]
pub struct NanosHistogram(Histogram<u64>);

impl Default for NanosHistogram {
    fn default() -> Self {
        NanosHistogram(Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid histogram bounds"))
    }
}

impl NanosHistogram {
    pub fn record(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }

    pub fn summary(&self) -> Percentiles {
        let h = &self.0;
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }
}

/// One process's counters.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessCounters {
    /// `robot`, `oracle` or `discovery`.
    pub role: String,
    pub robot: Option<u32>,
    pub pid: u32,
    /// Control steps (robots), graphs published (discovery), requests answered (oracle).
    pub steps: u64,
    pub samples_sent: u64,
    pub samples_received: u64,
    /// Samples dropped by the receiver's checks, by reason.
    pub samples_rejected: BTreeMap<String, u64>,
    /// Samples lost in transit: gaps in a publisher's sequence numbers.
    pub samples_missed: u64,
    /// Realtime loop wake-ups later than one period.
    pub deadline_misses: u64,
    /// Realtime ticks skipped because their whole period had passed (frozen or starved).
    pub ticks_skipped: u64,
    /// Steps that ran without a measurement (oracle unreachable or late).
    pub measurements_missing: u64,
    /// Error responses (oracle: sent; robot: received).
    pub oracle_errors: u64,
    /// Neighbour lists cut at the wire's maximum degree.
    pub graph_overflows: u64,
    /// Neighbour subscriptions opened over the run.
    pub subscriptions: u64,
    /// How long opening one subscription took.
    pub subscribe_time: Percentiles,
    /// Realtime: how long the work of one tick took (wake-up to publish).
    pub tick_work: Percentiles,
    /// Realtime: lateness of each periodic wake-up against its deadline.
    pub wake_lateness: Percentiles,
    /// Realtime: age of the neighbour data a step used (now minus its publish time).
    pub data_age: Percentiles,
    /// Peak resident memory (VmHWM), kB.
    pub max_rss_kb: u64,
    /// Open file descriptors at exit.
    pub open_fds: u64,
}

impl ProcessCounters {
    pub fn new(role: &str, robot: Option<u32>) -> Self {
        ProcessCounters { role: role.to_string(), robot, pid: std::process::id(), ..Default::default() }
    }

    pub fn reject(&mut self, reason: impl ToString) {
        *self.samples_rejected.entry(reason.to_string()).or_default() += 1;
    }

    pub fn rejected_total(&self) -> u64 {
        self.samples_rejected.values().sum()
    }

    /// Fills the memory and descriptor figures of this process.
    pub fn sample_resources(&mut self) {
        self.max_rss_kb = status_kb("VmHWM").unwrap_or(0);
        self.open_fds = std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count() as u64);
    }

    /// Writes the counters as JSON.
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self).expect("counters serialise"))
    }
}

/// A `kB` field of /proc/self/status.
pub fn status_kb(field: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Tracks one publisher's sequence numbers and counts the gaps.
#[derive(Debug, Clone, Copy, Default)]
pub struct SequenceTracker {
    last: Option<u64>,
}

impl SequenceTracker {
    /// Notes `sequence`; returns how many samples were skipped since the last one seen.
    pub fn observe(&mut self, sequence: u64) -> u64 {
        let missed = match self.last {
            Some(last) if sequence > last => sequence - last - 1,
            _ => 0,
        };
        self.last = Some(self.last.map_or(sequence, |l| l.max(sequence)));
        missed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_are_counted() {
        let mut t = SequenceTracker::default();
        assert_eq!(t.observe(0), 0);
        assert_eq!(t.observe(1), 0);
        assert_eq!(t.observe(4), 2);
        assert_eq!(t.observe(3), 0, "a late duplicate is not a gap");
        assert_eq!(t.observe(5), 0);
    }

    #[test]
    fn percentiles_are_ordered() {
        let mut h = NanosHistogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 10_000);
        assert!(s.p50_ns <= s.p99_ns && s.p99_ns <= s.p999_ns && s.p999_ns <= s.max_ns);
        assert!((s.p50_ns as f64 - 5e6).abs() < 5e6 * 0.01);
    }
}
