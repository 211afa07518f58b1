//! The percentile plot: each case's percentile curve, x = percentile on the log scale of
//! 1/(1 - q) (HdrHistogram's convention), y = value in microseconds (log scale). Panels: rows one-way
//! latency, fan-out to 6 (to the last receiver), timestep jitter; columns idle and the heaviest load.

use crate::case::{Metric, Transport, WakeMode};
use crate::error::BenchError;
use crate::report::Measured;
use covey_node::counters::NanosHistogram;
use plotters::prelude::*;
use std::path::Path;

use covey_runtime::plot::{colour as palette, ensure_font, FONT};

/// The largest 1/(1-q) on the x axis (the 99.999th percentile).
const X_MAX: f64 = 1e5;

fn colour(t: Transport) -> RGBColor {
    palette(match t {
        Transport::Covey => 0,
        Transport::Iceoryx2Raw => 1,
        Transport::Uds => 2,
        Transport::Udp => 3,
        Transport::Crossbeam => 4,
        Transport::BareThread => 5,
        Transport::Cyclictest => 6,
    })
}

/// One percentile curve of a panel.
#[derive(Clone, Debug)]
pub struct Curve {
    pub label: String,
    pub colour: RGBColor,
    pub dashed: bool,
    /// (1/(1-q), microseconds), as [`percentile_points`] gives them.
    pub points: Vec<(f64, f64)>,
}

/// The percentile curve of `h` in the panel's coordinates: x = 1/(1-q) (capped at the
/// 99.999th percentile), y = the value in microseconds.
pub fn percentile_points(h: &NanosHistogram) -> Vec<(f64, f64)> {
    crate::stats::curve(h)
        .into_iter()
        .map(|(q, v)| ((1.0 / (1.0 - q)).min(X_MAX), (v as f64 / 1000.0).max(0.01)))
        .collect()
}

fn curves(cases: &[Measured], load: usize, pick: &dyn Fn(&crate::case::Case) -> bool) -> Vec<Curve> {
    cases
        .iter()
        .filter(|m| m.case.load_robots == load && pick(&m.case))
        .filter_map(|m| {
            let h = m.hist.as_ref()?;
            let pts = percentile_points(h);
            let c = &m.case;
            let rate = c.rate_hz.map(|r| format!(" {r} Hz")).unwrap_or_default();
            let label = format!("{} {}{rate}", c.transport.label(), c.wake.label());
            let dashed = c.wake == WakeMode::Event || c.rate_hz == Some(100.0);
            (!pts.is_empty()).then(|| Curve { label, colour: colour(c.transport), dashed, points: pts })
        })
        .collect()
}

/// A part of a bitmap figure.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Draws one panel of percentile curves (log-log, legend upper left) into `area`.
///
/// # Errors
/// plotters failed to draw (the message says why).
pub fn panel(area: &Area<'_>, title: &str, curves: &[Curve]) -> Result<(), String> {
    let (lo, hi) = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo * 0.7, hi * 1.5) } else { (0.1, 10.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d((1.0..X_MAX).log_scale(), (lo..hi).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("percentile (1/(1-q): 10 = p90, 100 = p99, ...)")
        .y_desc("microseconds")
        .x_label_formatter(&|x| {
            if *x < 1.5 {
                return "0".into();
            }
            let decimals = (x.log10().round() as usize).saturating_sub(2);
            format!("{:.*}", decimals, 100.0 * (1.0 - 1.0 / x))
        })
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| e.to_string())?;
    for c in curves {
        let style = ShapeStyle::from(&c.colour).stroke_width(2);
        let series = if c.dashed {
            chart.draw_series(DashedLineSeries::new(c.points.iter().copied(), 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(c.points.iter().copied(), style))
        }
        .map_err(|e| e.to_string())?;
        let col = c.colour;
        series
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 11))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Draws the plot into `path` (PNG) for idle (load 0) and the heaviest load of `loads`.
///
/// # Errors
/// The font or the PNG could not be written.
pub fn percentile_plot(path: &Path, cases: &[Measured], loads: &[usize]) -> Result<(), BenchError> {
    ensure_font(path).map_err(|e| BenchError::Plot(e.to_string()))?;
    let mut columns: Vec<usize> = vec![loads.iter().copied().min().unwrap_or(0)];
    if let Some(&max) = loads.iter().max() {
        if max != columns[0] {
            columns.push(max);
        }
    }
    let width = 760 * columns.len() as u32;
    let root = BitMapBackend::new(path, (width, 1500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| BenchError::Plot(e.to_string()))?;
    let grid = root.split_evenly((3, columns.len()));
    type Pick = Box<dyn Fn(&crate::case::Case) -> bool>;
    let rows: [(&str, Pick); 3] = [
        ("one-way latency", Box::new(|c| c.metric == Metric::LatencyOneway && c.fanout == 1)),
        (
            "fan-out to 6, latency to the last receiver",
            Box::new(|c| c.metric == Metric::LatencyOneway && c.fanout == 6),
        ),
        ("timestep jitter (wake-up lateness)", Box::new(|c| c.metric == Metric::Jitter)),
    ];
    for (r, (title, pick)) in rows.iter().enumerate() {
        for (k, &load) in columns.iter().enumerate() {
            let area = &grid[r * columns.len() + k];
            let t =
                if load == 0 { format!("{title}, idle") } else { format!("{title}, {load} robots running") };
            panel(area, &t, &curves(cases, load, pick.as_ref())).map_err(BenchError::Plot)?;
        }
    }
    root.present().map_err(|e| BenchError::Plot(format!("{}: {e}", path.display())))?;
    Ok(())
}
