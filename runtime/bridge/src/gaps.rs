//! Where states go missing, told apart: a robot's sequence numbers as one link saw them (which
//! of the recent ones arrived, so a state that comes after its gap was counted is taken back off
//! the lost), the sender's batch ticks (a tick that never arrived is a Zenoh message lost between
//! the bridges, not a state the sending bridge never put), and each gap with its times, so the
//! bridge's counters can be laid beside Zenoh's log (`RUST_LOG=zenoh=debug`) and the run's events.

use serde::Serialize;

/// How many of a link's (or a sender's) gaps are kept with their times; the rest are counted.
pub const KEPT_GAPS: usize = 64;

/// One gap in a robot's sequence numbers.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Gap {
    /// When it showed (CLOCK_MONOTONIC ns; the counters file gives it as `at_s` from the run's
    /// start).
    #[serde(skip)]
    pub at_ns: u64,
    /// Seconds after the run's start (this host's).
    pub at_s: f64,
    /// Wall clock, ms since the Unix epoch (Zenoh's log is stamped in UTC).
    pub unix_ms: u64,
    pub robot: u32,
    /// Sequence numbers skipped before the state that showed the gap.
    pub missed: u64,
    /// Receiving side: the sender's batch tick of the batch that showed it, and how many of the
    /// sender's batches did not arrive just before that batch (0: every batch came, so the
    /// missing states were never in one: lost before the sending bridge's put, at its pickup).
    pub tick: u64,
    pub batches_missed: u64,
}

/// A bounded list of gaps.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Gaps {
    /// Every gap seen (events, not states).
    pub count: u64,
    /// The first [`KEPT_GAPS`].
    pub first: Vec<Gap>,
}

impl Gaps {
    pub fn note(&mut self, gap: Gap) {
        self.count += 1;
        if self.first.len() < KEPT_GAPS {
            self.first.push(gap);
        }
    }

    /// Fills in `at_s` from the run's start.
    pub fn settle(&mut self, start_ns: u64) {
        for g in &mut self.first {
            g.at_s = g.at_ns.saturating_sub(start_ns) as f64 * 1e-9;
        }
    }
}

/// Wall clock, ms since the Unix epoch.
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

/// What a sequence number was, against those seen before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// Newer than every one before; this many were skipped (0: the next one).
    Newer(u64),
    /// Older, and one of those skipped when a newer one came: it arrived after all.
    Filled,
    /// Seen already, or older than the window (a duplicate, a copy, a restarted sender).
    Again,
}

/// A robot's sequence numbers on one link: the newest and which of the 64 before it arrived.
#[derive(Clone, Copy, Debug, Default)]
pub struct Holes {
    last: Option<u64>,
    /// Bit k: sequence `last - 1 - k` arrived (or came before the first one seen).
    seen: u64,
}

impl Holes {
    pub fn observe(&mut self, sequence: u64) -> Seen {
        let Some(last) = self.last else {
            self.last = Some(sequence);
            self.seen = u64::MAX;
            return Seen::Newer(0);
        };
        if sequence > last {
            let d = sequence - last;
            let shifted = if d >= 64 { 0 } else { self.seen << d };
            let mark = if d <= 64 { 1u64 << (d - 1) } else { 0 };
            self.seen = shifted | mark;
            self.last = Some(sequence);
            return Seen::Newer(d - 1);
        }
        let k = last - sequence;
        if k == 0 || k > 64 {
            return Seen::Again;
        }
        let bit = 1u64 << (k - 1);
        if self.seen & bit != 0 {
            return Seen::Again;
        }
        self.seen |= bit;
        Seen::Filled
    }
}

/// A sender's batch ticks as one link saw them.
#[derive(Clone, Copy, Debug, Default)]
pub struct Ticks {
    last: Option<u64>,
}

impl Ticks {
    /// How many of the sender's batches did not arrive before the one of `tick`. A tick below
    /// the last (a restarted sender counts from 0 again) starts over.
    pub fn observe(&mut self, tick: u64) -> u64 {
        let missed = match self.last {
            Some(last) if tick > last + 1 => tick - last - 1,
            _ => 0,
        };
        self.last = Some(tick);
        missed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hole_is_counted_once_and_filled_once() {
        let mut h = Holes::default();
        assert_eq!(h.observe(10), Seen::Newer(0));
        assert_eq!(h.observe(9), Seen::Again, "before the first one seen: not a hole");
        assert_eq!(h.observe(11), Seen::Newer(0));
        assert_eq!(h.observe(14), Seen::Newer(2), "12 and 13 skipped");
        assert_eq!(h.observe(13), Seen::Filled);
        assert_eq!(h.observe(13), Seen::Again);
        assert_eq!(h.observe(14), Seen::Again);
        assert_eq!(h.observe(12), Seen::Filled);
        assert_eq!(h.observe(11), Seen::Again);
        assert_eq!(h.observe(14 + 64), Seen::Newer(63));
        assert_eq!(h.observe(14), Seen::Again, "64 back: arrived");
        assert_eq!(h.observe(15), Seen::Filled, "63 back: skipped");
        assert_eq!(h.observe(300), Seen::Newer(300 - 78 - 1));
        assert_eq!(h.observe(299), Seen::Filled);
        assert_eq!(h.observe(200), Seen::Again, "older than the window");
    }

    #[test]
    fn missing_ticks_are_counted_and_a_restart_starts_over() {
        let mut t = Ticks::default();
        assert_eq!((t.observe(5), t.observe(6), t.observe(6), t.observe(9)), (0, 0, 0, 2));
        assert_eq!((t.observe(0), t.observe(1), t.observe(3)), (0, 0, 1));
    }

    #[test]
    fn only_the_first_gaps_are_kept_with_their_times() {
        let mut g = Gaps::default();
        for k in 0..100u64 {
            g.note(Gap { at_ns: 1_000_000_000 + k, robot: k as u32, missed: 1, ..Default::default() });
        }
        g.settle(500_000_000);
        assert_eq!((g.count, g.first.len()), (100, KEPT_GAPS));
        assert!((g.first[0].at_s - 0.5).abs() < 1e-9);
    }
}
