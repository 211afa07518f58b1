//! What every process counts, written as `<process>.json` into the run folder when it exits and
//! gathered by the launcher.

use crate::procfs::{self, Process};
use crate::rt::RtApplied;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

mod phases;
pub use phases::{CoarseHistogram, PhaseClock, PhaseTime};

/// Percentiles of a latency-like quantity, in nanoseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

/// The largest value a [`NanosHistogram`] holds (100 s); larger values are recorded as it.
pub const MAX_NS: u64 = 100_000_000_000;

/// A histogram of nanosecond values, 1 ns to [`MAX_NS`], 3 significant digits: the one type behind
/// every process's counters, the bench's cases and the demo's merged distributions. Recording
/// never allocates (the bounds are fixed at creation).
#[derive(Debug, Clone)]
pub struct NanosHistogram(Histogram<u64>);

impl Default for NanosHistogram {
    fn default() -> Self {
        NanosHistogram(Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds"))
    }
}

impl NanosHistogram {
    /// Records one value (below 1 ns as 1 ns, above [`MAX_NS`] as [`MAX_NS`]).
    pub fn record(&mut self, ns: u64) {
        self.0.saturating_record(ns.clamp(1, MAX_NS));
    }

    /// Records `ns` and, for coordinated omission, the values the wake-ups that `ns` delayed would
    /// have seen: `ns - interval`, `ns - 2 interval`, ... while they are at least `interval`.
    pub fn record_correct(&mut self, ns: u64, interval_ns: u64) {
        let v = ns.clamp(1, MAX_NS);
        if self.0.record_correct(v, interval_ns).is_err() {
            self.record(v);
        }
    }

    /// Records `n` occurrences of one value.
    pub fn record_n(&mut self, ns: u64, n: u64) {
        self.0.saturating_record_n(ns.clamp(1, MAX_NS), n);
    }

    /// Adds every value of `other` (same bounds, so nothing is lost).
    pub fn add(&mut self, other: &NanosHistogram) {
        let _ = self.0.add(&other.0);
    }

    pub fn len(&self) -> u64 {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The value at quantile `q` (0..=1); 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        self.0.value_at_quantile(q)
    }

    /// The hdrhistogram itself, for reports that iterate it (percentile curves, `.hgrm` text).
    pub fn hdr(&self) -> &Histogram<u64> {
        &self.0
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

    /// The recorded values as (value ns, count) pairs: the whole distribution, so that several
    /// processes' histograms can be merged after a run.
    pub fn to_counts(&self) -> Vec<(u64, u64)> {
        self.0.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect()
    }

    /// The inverse of [`NanosHistogram::to_counts`].
    pub fn from_counts(counts: &[(u64, u64)]) -> NanosHistogram {
        let mut h = NanosHistogram::default();
        for &(v, n) in counts {
            h.record_n(v, n);
        }
        h
    }
}

/// A realtime loop's whole distributions (the counters keep only percentiles, which cannot be
/// merged across robots), written as `<process>.hist.json` beside the counters.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoopHistograms {
    /// Wake-up lateness, (value ns, count), as recorded (no coordinated-omission correction).
    pub wake_lateness: Vec<(u64, u64)>,
    /// Age of the neighbour data a step used, (value ns, count).
    pub data_age: Vec<(u64, u64)>,
}

impl LoopHistograms {
    /// The file of `process` (`robot-3`) in a run's process folder `dir`.
    pub fn path(dir: &std::path::Path, process: &str) -> std::path::PathBuf {
        dir.join(format!("{process}.hist.json"))
    }

    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string(self).expect("histograms serialise"))
    }

    /// The histograms saved at `path`, if the file exists and parses.
    pub fn load(path: &std::path::Path) -> Option<LoopHistograms> {
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
    }
}

/// A late wake-up of a periodic loop: when it was due and how late it came (CLOCK_MONOTONIC ns).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LateWake {
    pub due_ns: u64,
    pub late_ns: u64,
}

impl LateWake {
    pub fn woke_ns(&self) -> u64 {
        self.due_ns + self.late_ns
    }
}

/// How many of a loop's latest wake-ups [`WorstWakes`] keeps.
pub const WORST_WAKES: usize = 16;

/// The [`WORST_WAKES`] latest wake-ups of a loop, in fixed storage (nothing allocated per tick).
#[derive(Clone, Copy, Debug, Default)]
pub struct WorstWakes {
    wakes: [LateWake; WORST_WAKES],
}

impl WorstWakes {
    /// Keeps this wake-up if it is later than the earliest one kept.
    pub fn observe(&mut self, due_ns: u64, late_ns: u64) {
        let (i, least) = self
            .wakes
            .iter()
            .enumerate()
            .min_by_key(|(_, w)| w.late_ns)
            .map(|(i, w)| (i, w.late_ns))
            .unwrap_or((0, 0));
        if late_ns > least {
            self.wakes[i] = LateWake { due_ns, late_ns };
        }
    }

    /// The wake-ups kept, latest first.
    pub fn sorted(&self) -> Vec<LateWake> {
        let mut v: Vec<LateWake> = self.wakes.iter().copied().filter(|w| w.late_ns > 0).collect();
        v.sort_by_key(|w| std::cmp::Reverse(w.late_ns));
        v
    }
}

/// One process's counters.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProcessCounters {
    /// `robot`, `oracle` or `discovery`.
    pub role: String,
    pub robot: Option<u32>,
    pub pid: u32,
    /// Control steps (robots), graphs published (discovery), requests answered (oracle).
    pub steps: u64,
    pub samples_sent: u64,
    pub samples_received: u64,
    /// Samples dropped by the receiver's checks, by reason (the run's counts live in a fixed
    /// table, `rejections`, and are merged in here when the counters are saved).
    pub samples_rejected: BTreeMap<String, u64>,
    /// Rejections counted during the run, without allocating.
    #[serde(skip)]
    pub rejections: RejectTally,
    /// Samples lost in transit: gaps in a publisher's sequence numbers.
    pub samples_missed: u64,
    /// Realtime loop wake-ups later than one period.
    pub deadline_misses: u64,
    /// Realtime ticks skipped because their whole period had passed (frozen or starved).
    pub ticks_skipped: u64,
    /// Steps that ran without a measurement (oracle unreachable or late).
    pub measurements_missing: u64,
    /// Of those, steps whose request was out but not answered by the tick.
    pub measurements_unanswered: u64,
    /// Of those, steps for which no request was out (the one out was for a tick that was then
    /// skipped, or none could be sent).
    pub measurements_not_asked: u64,
    /// Realtime steps a robot held its position because a neighbour of the graph had no state
    /// yet (just subscribed to), or the graph did not hold the robot (not yet readmitted).
    pub steps_held: u64,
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
    /// Realtime: where a tick's time went, by phase (wake-up lateness, then each part of the
    /// tick's work up to the heartbeat), in the loop's order of its phase names.
    pub tick_phases: Vec<PhaseTime>,
    /// Realtime: lateness of each periodic wake-up against its deadline.
    pub wake_lateness: Percentiles,
    /// Realtime: the [`WORST_WAKES`] latest wake-ups, latest first (to line a stall up with the
    /// machine's: see `covey rehearse`'s probe).
    pub worst_wakes: Vec<LateWake>,
    /// Realtime: age of the neighbour data a step used (now minus its publish time).
    pub data_age: Percentiles,
    /// Peak resident memory (VmHWM), kB.
    pub max_rss_kb: u64,
    /// Open file descriptors at exit.
    pub open_fds: u64,
    /// Heap allocations made by the control thread inside its loop (`None`: not measured, the
    /// executable has no counting allocator).
    pub loop_allocations: Option<u64>,
    /// Heap allocations inside iceoryx2 on the control thread in its loop (one per loaned
    /// sample or request, and connection set-up when a port appears), not in `loop_allocations`.
    pub loop_allocations_iceoryx2: Option<u64>,
    /// Where in the loop they were made, by part (only parts that allocated).
    pub loop_allocations_by_part: BTreeMap<String, u64>,
    /// Heap allocations of the control thread before its loop (set-up: shows the counter works).
    pub startup_allocations: Option<u64>,
    /// The real-time settings that took effect (affinity, scheduler, locked memory).
    pub rt: Option<RtApplied>,
    /// Times the watchdog flagged the process (a streak of deadline overruns reached
    /// `watchdog_overruns`).
    pub watchdog_flags: u64,
    /// Longest streak of deadline overruns in a row.
    pub longest_overrun_streak: u64,
    /// Neighbour subscriptions not opened because the robot's fixed table was full.
    pub subscriptions_refused: u64,
    /// Which start of this process this is (0: the first; restarts by a supervisor count up).
    pub incarnation: u64,
    /// The step of its own record a restarted robot resumed from (`resume` in the run spec).
    pub resumed_from_step: Option<u64>,
}

impl ProcessCounters {
    pub fn new(role: &str, robot: Option<u32>) -> Self {
        ProcessCounters { role: role.to_string(), robot, pid: std::process::id(), ..Default::default() }
    }

    /// Counts a dropped sample under `reason` (no allocation: see [`RejectTally`]).
    pub fn reject(&mut self, reason: impl std::fmt::Display) {
        self.rejections.count(reason);
    }

    pub fn rejected_total(&self) -> u64 {
        self.samples_rejected.values().sum::<u64>() + self.rejections.total()
    }

    /// Moves the run's rejection counts into `samples_rejected` (done by [`ProcessCounters::save`]).
    pub fn settle_rejections(&mut self) {
        for (reason, n) in self.rejections.drain() {
            *self.samples_rejected.entry(reason).or_default() += n;
        }
    }

    /// Fills the memory and descriptor figures of this process.
    pub fn sample_resources(&mut self) {
        self.max_rss_kb = procfs::status(Process::Current).and_then(|s| s.kb("VmHWM")).unwrap_or(0);
        self.open_fds = procfs::fd_count(Process::Current).unwrap_or(0);
    }

    /// Writes the counters as JSON.
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        let mut settled = self.clone();
        settled.settle_rejections();
        std::fs::write(path, serde_json::to_string_pretty(&settled).expect("counters serialise"))
    }
}

/// Reasons a tally keeps apart; further reasons are counted under [`RejectTally::OTHER`].
const TALLY_REASONS: usize = 16;
/// Bytes of a reason kept; longer reasons are cut (at a character boundary).
const TALLY_REASON_BYTES: usize = 96;

/// Counts by reason in fixed storage: a reason is formatted into a stack buffer and matched
/// against the reasons seen so far, so counting allocates nothing (a control loop counts
/// rejections while its allocations are being counted).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RejectTally {
    reasons: [([u8; TALLY_REASON_BYTES], u8); TALLY_REASONS],
    counts: [u64; TALLY_REASONS],
    used: usize,
    other: u64,
}

impl Default for RejectTally {
    fn default() -> Self {
        RejectTally {
            reasons: [([0; TALLY_REASON_BYTES], 0); TALLY_REASONS],
            counts: [0; TALLY_REASONS],
            used: 0,
            other: 0,
        }
    }
}

/// A `fmt::Write` into a fixed buffer that keeps what fits.
struct StackText {
    buf: [u8; TALLY_REASON_BYTES],
    len: usize,
}

impl std::fmt::Write for StackText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        for c in s.chars() {
            let mut utf8 = [0u8; 4];
            let bytes = c.encode_utf8(&mut utf8).as_bytes();
            if self.len + bytes.len() > TALLY_REASON_BYTES {
                break;
            }
            self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
            self.len += bytes.len();
        }
        Ok(())
    }
}

impl RejectTally {
    /// The reason under which rejections beyond the table's capacity are counted.
    pub const OTHER: &'static str = "other reasons (the tally was full)";

    /// Counts one under `reason`.
    pub fn count(&mut self, reason: impl std::fmt::Display) {
        let mut text = StackText { buf: [0; TALLY_REASON_BYTES], len: 0 };
        let _ = write!(text, "{reason}");
        let key = &text.buf[..text.len];
        if let Some(i) = (0..self.used).find(|&i| &self.reasons[i].0[..usize::from(self.reasons[i].1)] == key)
        {
            self.counts[i] += 1;
        } else if self.used < TALLY_REASONS {
            self.reasons[self.used] = (text.buf, text.len as u8);
            self.counts[self.used] = 1;
            self.used += 1;
        } else {
            self.other += 1;
        }
    }

    pub fn total(&self) -> u64 {
        self.counts[..self.used].iter().sum::<u64>() + self.other
    }

    /// Takes the counts out as (reason, count), leaving the tally empty.
    pub fn drain(&mut self) -> Vec<(String, u64)> {
        let mut out: Vec<(String, u64)> = (0..self.used)
            .map(|i| {
                let (buf, len) = &self.reasons[i];
                (String::from_utf8_lossy(&buf[..usize::from(*len)]).into_owned(), self.counts[i])
            })
            .collect();
        if self.other > 0 {
            out.push((Self::OTHER.to_string(), self.other));
        }
        *self = RejectTally::default();
        out
    }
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
    fn rejections_are_tallied_by_reason_and_saved_as_a_map() {
        let mut c = ProcessCounters::new("robot", Some(1));
        c.reject("bad graph header");
        c.reject(String::from("bad graph header"));
        c.reject(3u8);
        assert_eq!(c.rejected_total(), 3);
        for i in 0..TALLY_REASONS {
            c.reject(i + 100);
        }
        assert_eq!(c.rejected_total(), 3 + TALLY_REASONS as u64);
        c.settle_rejections();
        assert_eq!(c.samples_rejected["bad graph header"], 2);
        assert_eq!(c.samples_rejected["3"], 1);
        assert_eq!(c.samples_rejected[RejectTally::OTHER], 2, "two reasons did not fit");
        assert_eq!(c.rejected_total(), 3 + TALLY_REASONS as u64, "settling keeps the total");
        let long = "é".repeat(200);
        c.reject(&long);
        c.settle_rejections();
        assert!(c.samples_rejected.keys().any(|k| k.starts_with("éé") && k.len() <= TALLY_REASON_BYTES));
    }

    #[test]
    fn counters_without_the_newer_fields_still_load() {
        let c: ProcessCounters = serde_json::from_str(r#"{"role":"oracle","steps":4}"#).unwrap();
        assert_eq!((c.role.as_str(), c.steps, c.loop_allocations), ("oracle", 4, None));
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
        let counts = h.to_counts();
        assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), 10_000);
        assert!(counts.windows(2).all(|w| w[0].0 < w[1].0), "ascending values");
        let back = NanosHistogram::from_counts(&counts);
        assert_eq!(back.summary(), s);
        assert_eq!(back.quantile(0.9), h.quantile(0.9));
    }

    #[test]
    fn values_out_of_bounds_are_clamped_to_them() {
        let mut h = NanosHistogram::default();
        h.record(0);
        h.record_n(2 * MAX_NS, 2);
        assert_eq!(h.len(), 3);
        assert_eq!(h.quantile(0.0), 1);
        assert_eq!(h.hdr().highest_equivalent(h.summary().max_ns), h.hdr().highest_equivalent(MAX_NS));
    }

    #[test]
    fn coordinated_omission_fills_in_the_delayed_wake_ups() {
        let mut h = NanosHistogram::default();
        h.record_correct(10_500_000, 1_000_000);
        // 10.5 ms late with a 1 ms period: the wake-ups it delayed saw 9.5 ms ... 1.5 ms (those
        // still later than one period).
        assert_eq!(h.len(), 10);
        let mut merged = NanosHistogram::default();
        merged.record(500_000);
        merged.add(&h);
        assert_eq!(merged.len(), 11);
        assert!(merged.quantile(1.0) >= 10_500_000);
    }
}
