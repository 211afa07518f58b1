//! Figs. 4-7: the swarm metrics against log-scaled time, every run on the same axes.

use std::path::{Path, PathBuf};

use covey_core::SwarmMetrics;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::scale::{decimate, quietest_corner, tick_label, Axis, MAX_POINTS_PER_SERIES};
use super::{colour, ensure_font, PlotError, RunSeries, FONT};

/// Pixel size of every metric figure.
pub(super) const METRIC_SIZE: (u32, u32) = (1024, 768);

/// Series with at most this many points are also drawn with a marker at each point.
const MARKER_LIMIT: usize = 40;

const NOTE_COLOUR: RGBColor = RGBColor(100, 100, 100);

/// What one metric figure shows.
struct MetricSpec<'a> {
    file: &'a str,
    title: &'a str,
    y_desc: &'a str,
    value: fn(&SwarmMetrics) -> f64,
    log_y: bool,
}

const SPECS: [MetricSpec<'static>; 6] = [
    MetricSpec {
        file: "fig4a_true_position_error.png",
        title: "Fig. 4(a): true position error, mean over robots",
        y_desc: "mean ||C_Vi - p_i|| (length units)",
        value: |m| m.true_position_error,
        log_y: false,
    },
    MetricSpec {
        file: "fig4b_estimated_position_error.png",
        title: "Fig. 4(b): estimated position error, mean over robots",
        y_desc: "mean ||C^_Vi - p_i|| (length units)",
        value: |m| m.estimated_position_error,
        log_y: false,
    },
    MetricSpec {
        file: "fig5_lyapunov.png",
        title: "Fig. 5: Lyapunov function V",
        y_desc: "V = H + sum_i a~_i^T k Gamma^-1 a~_i / 2",
        value: |m| m.lyapunov,
        log_y: false,
    },
    MetricSpec {
        file: "fig6_parameter_error.png",
        title: "Fig. 6: parameter error, mean over robots",
        y_desc: "mean ||a~_i||, a~_i = a^_i - a",
        value: |m| m.parameter_error,
        log_y: false,
    },
    MetricSpec {
        file: "fig6_parameter_error_log.png",
        title: "Fig. 6 (log scale): parameter error, mean over robots",
        y_desc: "mean ||a~_i||, log scale",
        value: |m| m.parameter_error,
        log_y: true,
    },
    MetricSpec {
        file: "fig7_disagreement.png",
        title: "Fig. 7: parameter disagreement among robots",
        y_desc: "sum_i a~_i^T sum_(j in N_i) (a^_i - a^_j)",
        value: |m| m.disagreement,
        log_y: false,
    },
];

/// Figs. 4-7 with every run on the same axes (legend with labels), log-scaled time axis (t > 0 only; skip t = 0 rows), as the paper does. Writes into `dir`: fig4a_true_position_error.png, fig4b_estimated_position_error.png, fig5_lyapunov.png, fig6_parameter_error.png, fig7_disagreement.png, and a second version of fig 6 with log-scaled y as fig6_parameter_error_log.png (only positive values). Returns the written paths.
///
/// `dir` is created if missing. Rows whose time or value is not finite are skipped; series longer
/// than 4000 points are thinned evenly (first and last row kept). Runs without any drawable row
/// still get a legend entry, marked "(no data)".
///
/// # Errors
/// The directory cannot be created, or a PNG cannot be drawn or written.
pub fn metric_figures(dir: &Path, runs: &[RunSeries]) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir)
        .map_err(|source| PlotError::CreateDir { path: dir.to_path_buf(), source })?;
    let mut written = Vec::with_capacity(SPECS.len());
    for spec in &SPECS {
        let path = dir.join(spec.file);
        ensure_font(&path)?;
        draw_metric(&path, spec, runs)?;
        written.push(path);
    }
    Ok(written)
}

/// The drawable `(t, value)` points of one run: t > 0, both finite, value > 0 on a log y axis.
fn run_points(run: &RunSeries, spec: &MetricSpec<'_>) -> Vec<(f64, f64)> {
    let points: Vec<(f64, f64)> = run
        .metrics
        .iter()
        .map(|row| (row.t, (spec.value)(&row.metrics)))
        .filter(|&(t, v)| t.is_finite() && t > 0.0 && v.is_finite() && (!spec.log_y || v > 0.0))
        .collect();
    decimate(&points, MAX_POINTS_PER_SERIES)
}

fn draw_metric(path: &Path, spec: &MetricSpec<'_>, runs: &[RunSeries]) -> Result<(), PlotError> {
    let series: Vec<Vec<(f64, f64)>> = runs.iter().map(|run| run_points(run, spec)).collect();
    let labels = legend_labels(runs, &series);
    let x = Axis::log(series.iter().flatten().map(|p| p.0), (0.1, 10.0));
    let values = series.iter().flatten().map(|p| p.1);
    let y = if spec.log_y { Axis::log(values, (0.1, 10.0)) } else { Axis::linear(values) };

    // Plot in rescaled units (see `Axis::rescaled`); tick labels undo the factors.
    let (x, sx) = x.rescaled();
    let (y, sy) = y.rescaled();
    let series: Vec<Vec<(f64, f64)>> =
        series.iter().map(|s| s.iter().map(|&(t, v)| (t * sx, v * sy)).collect()).collect();
    let scales = (sx, sy);

    let root = BitMapBackend::new(path, METRIC_SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| PlotError::draw(path, e))?;
    let drawn = match y {
        Axis::Linear { .. } => draw_chart(&root, spec, &labels, &series, (x, y), scales, y.plot_range()),
        Axis::Log { .. } => {
            draw_chart(&root, spec, &labels, &series, (x, y), scales, y.plot_range().log_scale())
        }
    };
    drawn.map_err(|e| PlotError::draw(path, e))?;
    root.present().map_err(|e| PlotError::draw(path, e))
}

/// Legend entries: the run's label ("run N" if blank), marked "(no data)" when nothing is drawable.
fn legend_labels(runs: &[RunSeries], series: &[Vec<(f64, f64)>]) -> Vec<String> {
    runs.iter()
        .zip(series)
        .enumerate()
        .map(|(i, (run, points))| {
            let label =
                if run.label.trim().is_empty() { format!("run {}", i + 1) } else { run.label.to_string() };
            if points.is_empty() {
                format!("{label} (no data)")
            } else {
                label
            }
        })
        .collect()
}

/// Mean parameter error (log scale) against log time in panels side by side, one per
/// `(panel title, runs)`, on shared axes so that the panels compare at a glance: the figure of
/// `covey convergence` (one panel per projection, one curve per time step).
///
/// # Errors
/// The PNG cannot be drawn or written.
pub fn parameter_error_panels(
    path: &Path,
    title: &str,
    panels: &[(&str, &[RunSeries])],
) -> Result<(), PlotError> {
    ensure_font(path)?;
    let spec = |title| MetricSpec {
        file: "",
        title,
        y_desc: "mean ||a~_i||, log scale",
        value: |m: &SwarmMetrics| m.parameter_error,
        log_y: true,
    };
    let series: Vec<Vec<Vec<(f64, f64)>>> =
        panels.iter().map(|(t, runs)| runs.iter().map(|run| run_points(run, &spec(t))).collect()).collect();
    let all = || series.iter().flatten().flatten();
    let (x, sx) = Axis::log(all().map(|p| p.0), (0.1, 10.0)).rescaled();
    let (y, sy) = Axis::log(all().map(|p| p.1), (0.1, 10.0)).rescaled();
    let width = METRIC_SIZE.0 * 3 / 4 * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, METRIC_SIZE.1)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| PlotError::draw(path, e))?;
    let titled = root.titled(title, (FONT, 28)).map_err(|e| PlotError::draw(path, e))?;
    let areas = titled.split_evenly((1, panels.len().max(1)));
    for ((area, (panel_title, runs)), panel_series) in areas.iter().zip(panels).zip(&series) {
        let labels = legend_labels(runs, panel_series);
        let scaled: Vec<Vec<(f64, f64)>> =
            panel_series.iter().map(|s| s.iter().map(|&(t, v)| (t * sx, v * sy)).collect()).collect();
        draw_chart(area, &spec(panel_title), &labels, &scaled, (x, y), (sx, sy), y.plot_range().log_scale())
            .map_err(|e| PlotError::draw(path, e))?;
    }
    root.present().map_err(|e| PlotError::draw(path, e))
}

fn draw_chart<DB, YS>(
    root: &DrawingArea<DB, Shift>,
    spec: &MetricSpec<'_>,
    labels: &[String],
    series: &[Vec<(f64, f64)>],
    (x, y): (Axis, Axis),
    (sx, sy): (f64, f64),
    y_spec: YS,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend,
    YS: AsRangedCoord<Value = f64>,
    YS::CoordDescType: ValueFormatter<f64>,
{
    let (x0, x1) = x.bounds();
    let mut chart = ChartBuilder::on(root)
        .margin(20)
        .caption(spec.title, (FONT, 26))
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(x.plot_range().log_scale(), y_spec)?;
    let format_x = |v: &f64| tick_label(*v / sx);
    let format_y = |v: &f64| tick_label(*v / sy);
    chart
        .configure_mesh()
        .x_labels(x.label_count())
        .y_labels(y.label_count())
        .x_label_formatter(&format_x)
        .y_label_formatter(&format_y)
        .x_desc("time t (s), log scale")
        .y_desc(spec.y_desc)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()?;

    // The zero line when the values change sign (Fig. 7's disagreement can go negative).
    if let Axis::Linear { lo, hi } = y {
        if lo < 0.0 && hi > 0.0 {
            chart.draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], BLACK.mix(0.5)))?;
        }
    }

    for (i, (points, label)) in series.iter().zip(labels).enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(2)))?
            .label(label.as_str())
            .legend(move |(px, py)| PathElement::new(vec![(px, py), (px + 24, py)], c.stroke_width(3)));
        if points.len() <= MARKER_LIMIT {
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
        }
    }

    let (area_w, area_h) = chart.plotting_area().dim_in_pixel();
    if series.iter().all(Vec::is_empty) {
        let note = if spec.log_y {
            "no data: needs rows with t > 0 and a positive finite value"
        } else {
            "no data: needs rows with t > 0 and a finite value"
        };
        let style = TextStyle::from((FONT, 20).into_font())
            .color(&NOTE_COLOUR)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.plotting_area().strip_coord_spec().draw_text(
            note,
            &style,
            (area_w as i32 / 2, area_h as i32 / 2),
        )?;
    }

    if !labels.is_empty() {
        let font = (FONT, 16).into_font();
        let text_w = labels
            .iter()
            .map(|l| font.box_size(l).map(|s| s.0).unwrap_or(8 * l.len() as u32))
            .max()
            .unwrap_or(0);
        // plotters' legend box: 30 px sample + text + 5 px margins; about 1.25 lines per font size.
        let legend_w = f64::from(text_w + 40) + 10.0;
        let legend_h = labels.len() as f64 * 20.0 + 10.0;
        let curves: Vec<Vec<(f64, f64)>> = series
            .iter()
            .map(|s| s.iter().map(|&(t, v)| (x.normalise(t), y.normalise(v))).collect())
            .collect();
        let corner = quietest_corner(
            &curves,
            (legend_w / f64::from(area_w.max(1)), legend_h / f64::from(area_h.max(1))),
        );
        chart
            .configure_series_labels()
            .position(corner)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.6))
            .label_font(font)
            .draw()?;
    }
    Ok(())
}
