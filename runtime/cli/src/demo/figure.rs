//! `cost.png`: the realtime phase at a glance. Top: percentile curves (the bench's panels) of the
//! robots' wake-up lateness beside the floor's, of the data age beside the perfect schedule's,
//! and of the one-way latency beside bare iceoryx2's. Bottom: the realtime run's parameter error
//! and disagreement against time beside the lockstep run's.

use super::realtime::Realtime;
use covey_bench::case::{Transport, WakeMode};
use covey_bench::plot::{panel, percentile_points, Area, Curve};
use covey_node::counters::NanosHistogram;
use covey_runtime::history::MetricsRow;
use covey_runtime::plot::{colour, ensure_font, FONT};
use plotters::prelude::*;
use std::path::Path;

/// Palette slots shared with `covey bench`'s plot: covey, bare iceoryx2, the bare thread.
const COVEY: usize = 0;
const RAW: usize = 1;
const FLOOR: usize = 5;
const SCHEDULE: usize = 7;
const LOCKSTEP: usize = 2;

fn curve(label: &str, slot: usize, dashed: bool, h: &NanosHistogram) -> Option<Curve> {
    let points = percentile_points(h);
    (!points.is_empty()).then(|| Curve { label: label.to_string(), colour: colour(slot), dashed, points })
}

/// Draws the figure into `path`.
///
/// # Errors
/// The font cannot be loaded, or the PNG cannot be drawn or written.
pub fn cost_figure(path: &Path, rt: &Realtime, lockstep: &[MetricsRow]) -> Result<(), String> {
    let fail = |e: String| format!("cannot draw {}: {e}", path.display());
    ensure_font(path).map_err(|e| e.to_string())?;
    let root = BitMapBackend::new(path, (1800, 1120)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let (top, bottom) = root.split_vertically(580);
    let tops = top.split_evenly((1, 3));
    let bottoms = bottom.split_evenly((1, 2));
    let hz = rt.rate.hz();
    let lateness: Vec<Curve> = [
        curve("robots, merged", COVEY, false, &rt.lateness),
        curve("floor: bare threads, merged", FLOOR, false, &rt.floor),
    ]
    .into_iter()
    .flatten()
    .collect();
    panel(&tops[0], &format!("wake-up lateness at {hz} Hz"), &lateness).map_err(fail)?;
    let age: Vec<Curve> = [
        curve("robots, merged", COVEY, false, &rt.data_age),
        curve("perfect schedule", SCHEDULE, true, &rt.schedule_age),
    ]
    .into_iter()
    .flatten()
    .collect();
    panel(&tops[1], "data age of neighbour states", &age).map_err(fail)?;
    let latency: Vec<Curve> = rt
        .latency
        .iter()
        .filter_map(|l| {
            let slot = if l.transport == Transport::Covey { COVEY } else { RAW };
            let name = if l.transport == Transport::Covey { "covey" } else { "bare iceoryx2" };
            let label = format!("{name}, {}", if l.wake == WakeMode::Poll { "polled" } else { "woken" });
            curve(&label, slot, l.wake == WakeMode::Event, &l.result.oneway)
        })
        .collect();
    panel(&tops[2], "one-way latency of the state sample", &latency).map_err(fail)?;
    let rows = &rt.outcome.report.rows;
    let t_end = rows.last().map_or(1.0, |r| r.t).max(0.1);
    let runs = [
        (format!("realtime, {hz} Hz"), colour(COVEY), rows.as_slice()),
        ("lockstep (bit-identical to the simulator)".to_string(), colour(LOCKSTEP), lockstep),
    ];
    time_panel(&bottoms[0], "mean parameter error", t_end, &runs, |r| r.metrics.parameter_error)
        .map_err(fail)?;
    time_panel(&bottoms[1], "parameter disagreement", t_end, &runs, |r| r.metrics.disagreement)
        .map_err(fail)?;
    root.present().map_err(|e| fail(e.to_string()))
}

/// One metric against time up to `t_end`, log y (positive values only), one curve per run.
fn time_panel(
    area: &Area<'_>,
    title: &str,
    t_end: f64,
    runs: &[(String, RGBColor, &[MetricsRow])],
    value: fn(&MetricsRow) -> f64,
) -> Result<(), String> {
    let series: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|(_, _, rows)| {
            rows.iter()
                .filter(|r| r.t <= t_end * 1.0001)
                .map(|r| (r.t, value(r)))
                .filter(|(t, v)| t.is_finite() && v.is_finite() && *v > 0.0)
                .collect()
        })
        .collect();
    let (lo, hi) =
        series.iter().flatten().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let (lo, hi) = if lo.is_finite() && hi > lo { (lo * 0.5, hi * 2.0) } else { (1e-3, 1.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..t_end, (lo..hi).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (s of controller time, step x 0.01 s)")
        .y_desc(title)
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| e.to_string())?;
    for ((label, c, _), points) in runs.iter().zip(&series) {
        let c = *c;
        chart
            .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(if points.is_empty() { format!("{label} (no data)") } else { label.clone() })
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 12))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}
