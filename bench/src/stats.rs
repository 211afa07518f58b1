//! What the bench reports of a histogram (covey-node's [`NanosHistogram`], the one histogram
//! type of covey): the percentiles of a case, the percentile curve and HdrHistogram's
//! percentile-distribution text (`.hgrm`).

use covey_node::counters::NanosHistogram;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The percentiles every case reports, in nanoseconds (the fields of a case in `bench.json`).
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

impl Summary {
    /// The percentiles of `h` (all zero when it is empty).
    pub fn of(h: &NanosHistogram) -> Summary {
        if h.is_empty() {
            return Summary::default();
        }
        let p = h.summary();
        Summary {
            count: p.count,
            p50_ns: p.p50_ns,
            p90_ns: h.quantile(0.9),
            p99_ns: p.p99_ns,
            p999_ns: p.p999_ns,
            p9999_ns: h.quantile(0.9999),
            max_ns: p.max_ns,
        }
    }
}

/// The percentile curve of `h`: (quantile, value in ns) at five points per halving of the
/// distance to 100% (HdrHistogram's percentile iteration), ending at the maximum.
pub fn curve(h: &NanosHistogram) -> Vec<(f64, u64)> {
    let h = h.hdr();
    if h.is_empty() {
        return Vec::new();
    }
    let mut out: Vec<(f64, u64)> = h
        .iter_quantiles(5)
        .map(|v| (v.quantile_iterated_to(), h.highest_equivalent(v.value_iterated_to())))
        .collect();
    out.dedup_by(|b, a| b.0 <= a.0 && b.1 == a.1);
    out
}

/// HdrHistogram's percentile-distribution text of `h` (the `.hgrm` format), values in
/// microseconds.
pub fn hgrm(h: &NanosHistogram) -> String {
    let h = h.hdr();
    let mut s = String::new();
    let _ =
        writeln!(s, "{:>12} {:>14} {:>10} {:>14}\n", "Value", "Percentile", "TotalCount", "1/(1-Percentile)");
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = h.highest_equivalent(v.value_iterated_to()) as f64 / 1000.0;
            if q < 1.0 {
                let _ = writeln!(s, "{value:>12.3} {q:>14.12} {total:>10} {:>14.2}", 1.0 / (1.0 - q));
            } else {
                let _ = writeln!(s, "{value:>12.3} {q:>14.12} {total:>10}");
            }
        }
    }
    let _ = writeln!(
        s,
        "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
        h.mean() / 1000.0,
        h.stdev() / 1000.0
    );
    let _ = writeln!(s, "#[Max     = {:>12.3}, Total count    = {:>12}]", h.max() as f64 / 1000.0, h.len());
    let _ = writeln!(
        s,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        h.distinct_values() / h.buckets().max(1) as usize
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_ordered_and_counts_round_trip() {
        let mut h = NanosHistogram::default();
        for v in 1..=100_000u64 {
            h.record(v * 37 % 9_973 * 1000 + 1);
        }
        let s = Summary::of(&h);
        assert_eq!(s.count, 100_000);
        assert!(s.p50_ns <= s.p90_ns && s.p90_ns <= s.p99_ns && s.p99_ns <= s.p999_ns);
        assert!(s.p999_ns <= s.p9999_ns && s.p9999_ns <= s.max_ns);
        let p = h.summary();
        assert_eq!(
            (p.count, p.p50_ns, p.p99_ns, p.p999_ns, p.max_ns),
            (s.count, s.p50_ns, s.p99_ns, s.p999_ns, s.max_ns)
        );
        let back = NanosHistogram::from_counts(&h.to_counts());
        assert_eq!(Summary::of(&back), s);
        assert_eq!(Summary::of(&NanosHistogram::default()), Summary::default());
    }

    #[test]
    fn coordinated_omission_fills_in_the_delayed_wake_ups() {
        let mut h = NanosHistogram::default();
        h.record_correct(10_500_000, 1_000_000);
        // 10.5 ms late with a 1 ms period: the wake-ups it delayed saw 9.5 ms ... 1.5 ms (those
        // still later than one period).
        assert_eq!(h.len(), 10);
        let s = Summary::of(&h);
        assert_eq!(s.count, 10);
        assert!((s.p50_ns as f64 - 5.5e6).abs() < 5.5e6 * 1e-3, "{s:?}");
    }

    #[test]
    fn the_hgrm_text_has_the_header_rows_and_footer() {
        let mut h = NanosHistogram::default();
        for v in 1..=1000 {
            h.record(v * 1000);
        }
        let text = hgrm(&h);
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"), "{text}");
        assert!(text.contains("#[Max     ="), "{text}");
        let last_row = text.lines().rfind(|l| !l.starts_with('#') && !l.trim().is_empty()).unwrap();
        assert!(last_row.contains("1.000000000000"), "{last_row}");
        let curve = curve(&h);
        assert!(curve.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
    }
}
