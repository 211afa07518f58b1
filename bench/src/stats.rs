//! Histograms of nanosecond values (hdrhistogram, 3 significant digits), their percentiles, the
//! HdrHistogram percentile-distribution text (`.hgrm`) and the compact form peers send them in.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The largest value a histogram holds (100 s); larger values are clamped to it.
pub const MAX_NS: u64 = 100_000_000_000;

/// A histogram of nanosecond values, 1 ns to 100 s, 3 significant digits.
#[derive(Debug, Clone)]
pub struct Hist(Histogram<u64>);

impl Default for Hist {
    fn default() -> Self {
        Hist(Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds"))
    }
}

/// The percentiles every case reports, in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Summary {
    pub count: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub p9999_ns: u64,
    pub max_ns: u64,
}

impl Hist {
    /// Records one value (values below 1 ns count as 1 ns, above [`MAX_NS`] as [`MAX_NS`]).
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
        let _ = self.0.record_n(ns.clamp(1, MAX_NS), n);
    }

    pub fn add(&mut self, other: &Hist) {
        let _ = self.0.add(&other.0);
    }

    pub fn len(&self) -> u64 {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The value at quantile `q` (0..=1).
    pub fn quantile(&self, q: f64) -> u64 {
        self.0.value_at_quantile(q)
    }

    pub fn summary(&self) -> Summary {
        let h = &self.0;
        if h.is_empty() {
            return Summary::default();
        }
        Summary {
            count: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            p9999_ns: h.value_at_quantile(0.9999),
            max_ns: h.max(),
        }
    }

    /// The recorded values as (value, count) pairs, for sending between processes.
    pub fn to_counts(&self) -> Vec<(u64, u64)> {
        self.0.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect()
    }

    /// The inverse of [`Hist::to_counts`].
    pub fn from_counts(counts: &[(u64, u64)]) -> Hist {
        let mut h = Hist::default();
        for &(v, n) in counts {
            let _ = h.0.record_n(v.clamp(1, MAX_NS), n);
        }
        h
    }

    /// The percentile curve: (quantile, value in ns) at five points per halving of the distance
    /// to 100% (HdrHistogram's percentile iteration), ending at the maximum.
    pub fn curve(&self) -> Vec<(f64, u64)> {
        if self.0.is_empty() {
            return Vec::new();
        }
        let mut out: Vec<(f64, u64)> = self
            .0
            .iter_quantiles(5)
            .map(|v| (v.quantile_iterated_to(), self.0.highest_equivalent(v.value_iterated_to())))
            .collect();
        out.dedup_by(|b, a| b.0 <= a.0 && b.1 == a.1);
        out
    }

    /// HdrHistogram's percentile-distribution text (the `.hgrm` format), values in microseconds.
    pub fn hgrm(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        );
        if !self.0.is_empty() {
            let mut total = 0u64;
            for v in self.0.iter_quantiles(5) {
                total += v.count_since_last_iteration();
                let q = v.quantile_iterated_to();
                let value = self.0.highest_equivalent(v.value_iterated_to()) as f64 / 1000.0;
                if q < 1.0 {
                    let _ = writeln!(s, "{value:>12.3} {q:>14.12} {total:>10} {:>14.2}", 1.0 / (1.0 - q));
                } else {
                    let _ = writeln!(s, "{value:>12.3} {q:>14.12} {total:>10}");
                }
            }
        }
        let h = &self.0;
        let _ = writeln!(
            s,
            "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
            h.mean() / 1000.0,
            h.stdev() / 1000.0
        );
        let _ =
            writeln!(s, "#[Max     = {:>12.3}, Total count    = {:>12}]", h.max() as f64 / 1000.0, h.len());
        let _ = writeln!(
            s,
            "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
            h.buckets(),
            h.distinct_values() / h.buckets().max(1) as usize
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_ordered_and_counts_round_trip() {
        let mut h = Hist::default();
        for v in 1..=100_000u64 {
            h.record(v * 37 % 9_973 * 1000 + 1);
        }
        let s = h.summary();
        assert_eq!(s.count, 100_000);
        assert!(s.p50_ns <= s.p90_ns && s.p90_ns <= s.p99_ns && s.p99_ns <= s.p999_ns);
        assert!(s.p999_ns <= s.p9999_ns && s.p9999_ns <= s.max_ns);
        let back = Hist::from_counts(&h.to_counts());
        assert_eq!(back.summary(), s);
    }

    #[test]
    fn coordinated_omission_fills_in_the_delayed_wake_ups() {
        let mut h = Hist::default();
        h.record_correct(10_500_000, 1_000_000);
        // 10.5 ms late with a 1 ms period: the wake-ups it delayed saw 9.5 ms ... 1.5 ms (those
        // still later than one period).
        assert_eq!(h.len(), 10);
    }

    #[test]
    fn the_hgrm_text_has_the_header_rows_and_footer() {
        let mut h = Hist::default();
        for v in 1..=1000 {
            h.record(v * 1000);
        }
        let text = h.hgrm();
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"), "{text}");
        assert!(text.contains("#[Max     ="), "{text}");
        let last_row = text.lines().rfind(|l| !l.starts_with('#') && !l.trim().is_empty()).unwrap();
        assert!(last_row.contains("1.000000000000"), "{last_row}");
        let curve = h.curve();
        assert!(curve.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
    }
}
