//! Where a realtime tick's time goes, phase by phase, in fixed storage: a coarse log-bucketed
//! histogram per phase (8 buckets per octave, so a quantile is within 9% of the true value) and
//! its total. Recording is a leading-zeros count and an add; nothing allocates, so a control loop
//! whose allocations are counted can time itself.

use serde::{Deserialize, Serialize};

/// Buckets per octave of a [`CoarseHistogram`].
const PER_OCTAVE: u32 = 8;
/// Octaves covered: 1 ns to 2^37 ns (137 s); larger values fall in the last bucket.
const OCTAVES: u32 = 37;
const BUCKETS: usize = (PER_OCTAVE * OCTAVES) as usize;

/// A histogram of nanosecond values in [`BUCKETS`] fixed log buckets: 2.4 kB, no allocation,
/// O(1) to record and a scan of 296 counters for a quantile (cheap enough for a heartbeat).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CoarseHistogram {
    counts: [u64; BUCKETS],
    len: u64,
    total_ns: u64,
    max_ns: u64,
}

impl Default for CoarseHistogram {
    fn default() -> Self {
        CoarseHistogram { counts: [0; BUCKETS], len: 0, total_ns: 0, max_ns: 0 }
    }
}

/// The bucket of `ns`: the octave from its leading bit, the next three bits the eighth within it.
fn bucket(ns: u64) -> usize {
    let v = ns.max(1);
    let octave = 63 - v.leading_zeros();
    let sub = if octave >= 3 { (v >> (octave - 3)) & 7 } else { (v << (3 - octave)) & 7 };
    ((octave * PER_OCTAVE + sub as u32) as usize).min(BUCKETS - 1)
}

/// The largest value bucket `i` holds.
fn upper(i: usize) -> u64 {
    let (octave, sub) = (i as u32 / PER_OCTAVE, u64::from(i as u32 % PER_OCTAVE));
    (((9 + sub) << octave) - 1) >> 3
}

impl CoarseHistogram {
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket(ns)] += 1;
        self.len += 1;
        self.total_ns = self.total_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn len(&self) -> u64 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn total_ns(&self) -> u64 {
        self.total_ns
    }

    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The upper edge of the bucket holding quantile `q` (0..=1), at most the largest value
    /// recorded; 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.len == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.len as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return upper(i).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// Adds every value of `other`.
    pub fn add(&mut self, other: &CoarseHistogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.len += other.len;
        self.total_ns = self.total_ns.saturating_add(other.total_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// The summary kept in the counters, as phase `phase`.
    pub fn summary(&self, phase: &str) -> PhaseTime {
        PhaseTime {
            phase: phase.to_string(),
            count: self.len,
            total_ns: self.total_ns,
            mean_ns: self.total_ns.checked_div(self.len).unwrap_or(0),
            p50_ns: self.quantile(0.5),
            p99_ns: self.quantile(0.99),
            max_ns: self.max_ns,
        }
    }
}

/// One phase of a tick over a run: how often it ran, its total and its distribution (ns).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct PhaseTime {
    pub phase: String,
    pub count: u64,
    pub total_ns: u64,
    pub mean_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// Times the phases of a loop, tick by tick: `lap(i)` adds the time since the previous lap to
/// phase `i` of this tick (a phase may lap more than once in a tick), and `end_tick` records each
/// phase's sum for the tick. `N` phases, named at report time; one clock read per lap.
#[derive(Clone, Debug)]
pub struct PhaseClock<const N: usize> {
    phases: [CoarseHistogram; N],
    tick: [u64; N],
    last_ns: u64,
}

impl<const N: usize> Default for PhaseClock<N> {
    fn default() -> Self {
        PhaseClock { phases: std::array::from_fn(|_| CoarseHistogram::default()), tick: [0; N], last_ns: 0 }
    }
}

impl<const N: usize> PhaseClock<N> {
    /// Starts the next lap at `now_ns` without charging anything.
    pub fn start(&mut self, now_ns: u64) {
        self.last_ns = now_ns;
    }

    /// Adds `now_ns` less the last lap to `phase` and starts the next lap.
    pub fn lap_at(&mut self, phase: usize, now_ns: u64) {
        self.tick[phase] += now_ns.saturating_sub(self.last_ns);
        self.last_ns = now_ns;
    }

    /// Adds `ns` to `phase` directly (a span measured otherwise, such as a wake-up's lateness),
    /// leaving the lap alone.
    pub fn charge(&mut self, phase: usize, ns: u64) {
        self.tick[phase] += ns;
    }

    /// Records this tick's sum of every phase and starts the next tick.
    pub fn end_tick(&mut self) {
        for (h, t) in self.phases.iter_mut().zip(self.tick.iter_mut()) {
            h.record(*t);
            *t = 0;
        }
    }

    pub fn phase(&self, phase: usize) -> &CoarseHistogram {
        &self.phases[phase]
    }

    /// The phases by their `names`, in order, for the counters.
    pub fn report(&self, names: &[&str; N]) -> Vec<PhaseTime> {
        names.iter().zip(self.phases.iter()).map(|(n, h)| h.summary(n)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_rise_with_the_value_and_hold_it() {
        let mut last = 0;
        for v in (1..5000u64).chain([1 << 20, 123_456_789, 1 << 36]) {
            let b = bucket(v);
            assert!(b >= last, "{v}");
            last = b;
            assert!(upper(b) >= v, "bucket {b} upper {} below {v}", upper(b));
            assert!(b == 0 || upper(b - 1) < v, "{v} belongs below bucket {b}");
        }
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn quantiles_are_within_a_bucket_of_the_truth() {
        let mut h = CoarseHistogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1000);
        }
        let near = |got: u64, want: f64| (got as f64 - want).abs() <= want * 0.125;
        assert!(near(h.quantile(0.5), 5e6), "{}", h.quantile(0.5));
        assert!(near(h.quantile(0.99), 9.9e6), "{}", h.quantile(0.99));
        assert_eq!(h.quantile(1.0), 10_000_000, "never above the largest value");
        let s = h.summary("x");
        assert_eq!((s.count, s.max_ns, s.mean_ns), (10_000, 10_000_000, 5_000_500));
        assert_eq!(CoarseHistogram::default().quantile(0.5), 0);
        let mut merged = CoarseHistogram::default();
        merged.add(&h);
        merged.add(&h);
        assert_eq!((merged.len(), merged.quantile(0.5)), (20_000, h.quantile(0.5)));
    }

    #[test]
    fn laps_add_up_within_a_tick() {
        let mut c = PhaseClock::<3>::default();
        c.start(1000);
        c.lap_at(0, 1500);
        c.lap_at(2, 1600);
        c.charge(1, 7);
        c.lap_at(0, 2600);
        c.end_tick();
        c.start(5000);
        c.lap_at(2, 5040);
        c.end_tick();
        let r = c.report(&["a", "b", "c"]);
        assert_eq!(r.iter().map(|p| p.phase.as_str()).collect::<Vec<_>>(), ["a", "b", "c"]);
        // Phase a lapped twice in the first tick (500 + 1000 ns) and not in the second.
        assert_eq!((r[0].count, r[0].total_ns, r[0].max_ns), (2, 1500, 1500));
        assert_eq!((r[1].total_ns, r[2].total_ns, r[2].max_ns), (7, 140, 100));
    }
}
