//! Axis ranges, tick labels, decimation and legend placement shared by the figures.

use plotters::chart::SeriesLabelPosition;

/// Most points drawn per series; longer series are thinned (first and last kept).
pub(super) const MAX_POINTS_PER_SERIES: usize = 4000;

/// One axis of a chart: its scale and its (finite, non-empty) range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Axis {
    Linear {
        lo: f64,
        hi: f64,
    },
    /// `0 < lo < hi`.
    Log {
        lo: f64,
        hi: f64,
    },
}

impl Axis {
    /// A linear axis covering every finite value (5% padding); when all values are non-negative
    /// and the padding would cross zero, the axis starts at -1% of its top instead, so that a
    /// curve at zero is not hidden by the axis line. `(0, 1)` without values.
    pub(super) fn linear<I: IntoIterator<Item = f64>>(values: I) -> Axis {
        let Some((min, max)) = finite_extent(values, |_| true) else {
            return Axis::Linear { lo: 0.0, hi: 1.0 };
        };
        let span = max - min;
        let (mut lo, mut hi) = if span > 0.0 && span.is_finite() {
            (min - 0.05 * span, max + 0.05 * span)
        } else {
            // All equal (or a span too large to pad): pad around the value.
            let pad = if min == 0.0 { 1.0 } else { 0.1 * min.abs() };
            (min - pad, max + pad)
        };
        if min >= 0.0 && lo < 0.0 {
            // Non-negative data: start just below zero, so a curve at 0 stays off the axis line.
            lo = -0.01 * hi;
        }
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            (lo, hi) = (min, if max > min { max } else { min + 1.0 });
        }
        if lo >= hi {
            (lo, hi) = (-1.0, 1.0);
        }
        Axis::Linear { lo, hi }
    }

    /// A logarithmic axis covering every finite positive value; `fallback` without any.
    /// Spans under two decades are widened to whole decades so that at least two decade ticks
    /// are labelled; wider spans get 2% padding (in log space) on each side.
    pub(super) fn log<I: IntoIterator<Item = f64>>(values: I, fallback: (f64, f64)) -> Axis {
        let Some((min, max)) = finite_extent(values, |v| v >= f64::MIN_POSITIVE) else {
            return Axis::Log { lo: fallback.0, hi: fallback.1 };
        };
        let (lmin, lmax) = (min.log10(), max.log10());
        let decades = lmax - lmin;
        let (llo, lhi) = if decades < 2.0 {
            let llo = lmin.floor();
            let lhi = lmax.ceil().max(llo + 1.0);
            (llo, lhi)
        } else {
            (lmin - 0.02 * decades, lmax + 0.02 * decades)
        };
        // Keep the span within what `rescaled` can shift into range.
        let lhi = lhi.min(300.0);
        let llo = llo.max(-300.0).max(lhi - 290.0);
        let (lo, hi) = (10f64.powf(llo), 10f64.powf(lhi));
        if lo > 0.0 && hi.is_finite() && lo < hi {
            Axis::Log { lo, hi }
        } else {
            Axis::Log { lo: fallback.0, hi: fallback.1 }
        }
    }

    /// The axis in plotting units and the factor from data to plotting units: log axes reaching
    /// below 1e-6 are shifted by a power of ten so that they start between 1 and 10, because
    /// plotters' log coordinate drops every tick below f64::EPSILON. Tick labels divide by the
    /// factor again.
    pub(super) fn rescaled(self) -> (Axis, f64) {
        match self {
            Axis::Log { lo, hi } if lo < 1e-6 => {
                let snap = |e: f64| {
                    if (e - e.round()).abs() < 1e-9 {
                        e.round()
                    } else {
                        e
                    }
                };
                let (elo, ehi) = (snap(lo.log10()), snap(hi.log10()));
                let k = elo.floor();
                let axis = Axis::Log { lo: 10f64.powf(elo - k), hi: 10f64.powf(ehi - k) };
                (axis, 10f64.powf(-k))
            }
            other => (other, 1.0),
        }
    }

    /// The range to give plotters: log ranges are widened by a relative 1e-9 so that a bound
    /// sitting on a decade keeps its tick despite rounding in plotters' `ceil(ln lo / ln 10)`.
    pub(super) fn plot_range(self) -> std::ops::Range<f64> {
        match self {
            Axis::Linear { lo, hi } => lo..hi,
            Axis::Log { lo, hi } => lo * (1.0 - 1e-9)..hi * (1.0 + 1e-9),
        }
    }

    pub(super) fn bounds(self) -> (f64, f64) {
        match self {
            Axis::Linear { lo, hi } | Axis::Log { lo, hi } => (lo, hi),
        }
    }

    /// Position of `v` along the axis, 0 at `lo` and 1 at `hi`.
    pub(super) fn normalise(self, v: f64) -> f64 {
        match self {
            Axis::Linear { lo, hi } => (v - lo) / (hi - lo),
            Axis::Log { lo, hi } => (v / lo).ln() / (hi / lo).ln(),
        }
    }

    /// How many labels to ask plotters for: one per decade on a log axis (so that no minor
    /// ticks are labelled), ten on a linear one.
    pub(super) fn label_count(self) -> usize {
        match self {
            Axis::Linear { .. } => 10,
            Axis::Log { lo, hi } => ((hi / lo).log10().floor() as usize).clamp(1, 30) + 1,
        }
    }
}

/// `(min, max)` of the finite values accepted by `keep`, or `None` without any.
fn finite_extent<I, F>(values: I, keep: F) -> Option<(f64, f64)>
where
    I: IntoIterator<Item = f64>,
    F: Fn(f64) -> bool,
{
    values.into_iter().filter(|v| v.is_finite() && keep(*v)).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A tick label: plain decimals between 1e-3 and 1e5, otherwise `2.5e-7` style; never more than
/// six significant digits (so 0.30000000000000004 reads 0.3).
pub(super) fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".to_string();
    }
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let digits = (5 - a.log10().floor() as i32).clamp(0, 12) as usize;
        let s = format!("{v:.digits$}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
        if s == "-0" {
            "0".to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.2e}");
        match s.split_once('e') {
            Some((mantissa, exp)) => {
                let mantissa = if mantissa.contains('.') {
                    mantissa.trim_end_matches('0').trim_end_matches('.')
                } else {
                    mantissa
                };
                format!("{mantissa}e{exp}")
            }
            None => s,
        }
    }
}

/// At most `max` items of `items`, evenly spaced by index, always keeping the first and the last.
pub(super) fn decimate<T: Copy>(items: &[T], max: usize) -> Vec<T> {
    let max = max.max(2);
    let n = items.len();
    if n <= max {
        return items.to_vec();
    }
    (0..max).map(|i| items[i * (n - 1) / (max - 1)]).collect()
}

/// The legend corner crossed by the fewest curve cells. `curves` are in normalised chart
/// coordinates (0..1, y up); `legend` is the legend's size as fractions of the plot area.
pub(super) fn quietest_corner(curves: &[Vec<(f64, f64)>], legend: (f64, f64)) -> SeriesLabelPosition {
    const GX: usize = 64;
    const GY: usize = 48;
    let mut occupied = vec![false; GX * GY];
    let mut mark = |x: f64, y: f64| {
        if (0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y) {
            let i = ((x * GX as f64) as usize).min(GX - 1);
            let j = ((y * GY as f64) as usize).min(GY - 1);
            occupied[j * GX + i] = true;
        }
    };
    for curve in curves {
        for pair in curve.windows(2) {
            let ((x0, y0), (x1, y1)) = (pair[0], pair[1]);
            let cells = ((x1 - x0).abs() * GX as f64).max((y1 - y0).abs() * GY as f64);
            let steps = if cells.is_finite() { (cells.ceil() as usize).clamp(1, 4 * GX) } else { 1 };
            for s in 0..=steps {
                let f = s as f64 / steps as f64;
                mark(x0 + f * (x1 - x0), y0 + f * (y1 - y0));
            }
        }
        if let [(x, y)] = curve.as_slice() {
            mark(*x, *y);
        }
    }
    let w = ((legend.0.clamp(0.0, 1.0) * GX as f64).ceil() as usize).max(1);
    let h = ((legend.1.clamp(0.0, 1.0) * GY as f64).ceil() as usize).max(1);
    let count = |left: bool, top: bool| {
        let xs = if left { 0..w } else { GX - w..GX };
        let ys = if top { GY - h..GY } else { 0..h };
        ys.flat_map(|j| xs.clone().map(move |i| j * GX + i)).filter(|&k| occupied[k]).count()
    };
    let candidates = [
        (SeriesLabelPosition::UpperRight, count(false, true)),
        (SeriesLabelPosition::UpperLeft, count(true, true)),
        (SeriesLabelPosition::LowerLeft, count(true, false)),
        (SeriesLabelPosition::LowerRight, count(false, false)),
    ];
    let mut best = 0;
    for (k, c) in candidates.iter().enumerate() {
        if c.1 < candidates[best].1 {
            best = k;
        }
    }
    candidates[best].0.clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_axis_edge_cases() {
        assert_eq!(Axis::linear([]), Axis::Linear { lo: 0.0, hi: 1.0 });
        assert_eq!(Axis::linear([f64::NAN, f64::INFINITY]), Axis::Linear { lo: 0.0, hi: 1.0 });
        let Axis::Linear { lo, hi } = Axis::linear([2.0, 2.0]) else { panic!() };
        assert!(lo < 2.0 && hi > 2.0);
        let Axis::Linear { lo, hi } = Axis::linear([0.0, 0.0]) else { panic!() };
        assert!(lo <= 0.0 && hi > 0.0);
        let Axis::Linear { lo, hi } = Axis::linear([-3.0, 1.0, f64::NAN]) else { panic!() };
        assert!(lo < -3.0 && hi > 1.0);
        let Axis::Linear { lo, hi } = Axis::linear([0.01, 1.0]) else { panic!() };
        assert!(lo < 0.0 && lo > -0.02 && hi > 1.0);
        let Axis::Linear { lo, hi } = Axis::linear([-f64::MAX, f64::MAX]) else { panic!() };
        assert!(lo.is_finite() && hi.is_finite() && lo < hi);
    }

    #[test]
    fn log_axis_edge_cases() {
        assert_eq!(Axis::log([0.0, -1.0], (0.1, 10.0)), Axis::Log { lo: 0.1, hi: 10.0 });
        let Axis::Log { lo, hi } = Axis::log([0.5], (0.1, 10.0)) else { panic!() };
        assert!((lo - 0.1).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12);
        let Axis::Log { lo, hi } = Axis::log([0.01, 30.0], (0.1, 10.0)) else { panic!() };
        assert!(lo < 0.01 && hi > 30.0 && hi < 100.0);
        let Axis::Log { lo, hi } = Axis::log([1e-320, 1e308], (0.1, 10.0)) else { panic!() };
        assert!(lo > 0.0 && hi.is_finite() && lo < hi);
        let tiny = Axis::log([1e-320, 1e-100], (0.1, 10.0));
        let (lo, _) = tiny.bounds();
        let (Axis::Log { lo: l, hi: h }, s) = tiny.rescaled() else { panic!() };
        assert!((1.0..10.0).contains(&l) && h.is_finite() && (l / s - lo).abs() <= 1e-9 * lo);
        let (Axis::Log { lo, hi }, s) = Axis::log([3e-40, 50.0], (0.1, 10.0)).rescaled() else { panic!() };
        assert!((1.0..10.0).contains(&lo) && hi > 50.0 * s && (lo / s) < 3e-40);
        assert_eq!(Axis::log([0.5], (0.1, 10.0)).rescaled().1, 1.0);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(100.0), "100");
        assert_eq!(tick_label(0.001), "0.001");
        assert_eq!(tick_label(1e-5), "1e-5");
        assert_eq!(tick_label(2.5e-7), "2.5e-7");
        assert_eq!(tick_label(-1.5), "-1.5");
        assert_eq!(tick_label(1e6), "1e6");
    }

    #[test]
    fn decimation_keeps_ends() {
        let v: Vec<usize> = (0..10_000).collect();
        let d = decimate(&v, 4000);
        assert_eq!(d.len(), 4000);
        assert_eq!((d[0], d[3999]), (0, 9999));
        assert!(d.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(decimate(&v[..3], 4000), vec![0, 1, 2]);
        assert!(decimate::<u8>(&[], 10).is_empty());
    }

    #[test]
    fn legend_avoids_curves() {
        // A curve falling from the upper left to the lower right leaves the upper right free...
        let falling: Vec<(f64, f64)> =
            (0..=100).map(|i| (i as f64 / 100.0, 1.0 - i as f64 / 100.0)).collect();
        assert!(matches!(quietest_corner(&[falling], (0.3, 0.2)), SeriesLabelPosition::UpperRight));
        // ...while a flat curve along the top pushes the legend down.
        let top: Vec<(f64, f64)> = (0..=100).map(|i| (i as f64 / 100.0, 0.95)).collect();
        assert!(matches!(quietest_corner(&[top], (0.3, 0.2)), SeriesLabelPosition::LowerLeft));
    }
}
