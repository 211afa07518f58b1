//! Time histories of a long run stacked in one figure (memory, misses, graph size, ...), with the
//! faults of the run drawn as vertical lines across every panel.

use std::path::Path;

use plotters::prelude::*;

use super::scale::{decimate, MAX_POINTS_PER_SERIES};
use super::{colour, ensure_font, PlotError, FONT};

/// One curve.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    /// (seconds since the start, value)
    pub points: Vec<(f64, f64)>,
}

/// One panel: its y axis and its curves.
#[derive(Clone, Debug)]
pub struct Panel {
    pub y_desc: String,
    pub series: Vec<Series>,
}

/// A vertical line at time `t` (seconds) across every panel, e.g. a fault.
#[derive(Clone, Debug)]
pub struct Marker {
    pub t: f64,
    pub label: String,
}

const PANEL_HEIGHT: u32 = 300;
const WIDTH: u32 = 1100;
const MARKER_COLOUR: RGBColor = RGBColor(200, 60, 60);

/// Draws `panels` stacked over a common time axis into the PNG `path`. Non-finite points are
/// skipped; long series are thinned evenly.
///
/// # Errors
/// The embedded font cannot be loaded, or the PNG cannot be drawn or written.
pub fn timeline_figure(
    path: &Path,
    title: &str,
    panels: &[Panel],
    markers: &[Marker],
) -> Result<(), PlotError> {
    ensure_font(path)?;
    let height = 60 + PANEL_HEIGHT * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| PlotError::draw(path, e))?;
    let root = root.titled(title, (FONT, 24)).map_err(|e| PlotError::draw(path, e))?;
    let t_max = panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
        .chain(markers.iter().map(|m| m.t))
        .filter(|t| t.is_finite())
        .fold(1.0_f64, f64::max);
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(&areas) {
        let series: Vec<(String, Vec<(f64, f64)>)> = panel
            .series
            .iter()
            .map(|s| {
                let pts: Vec<(f64, f64)> =
                    s.points.iter().copied().filter(|(t, v)| t.is_finite() && v.is_finite()).collect();
                (s.label.clone(), decimate(&pts, MAX_POINTS_PER_SERIES))
            })
            .collect();
        let (lo, hi) = series
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.1))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo.is_finite() { (lo.min(0.0), hi) } else { (0.0, 1.0) };
        let hi = if hi > lo { hi + 0.08 * (hi - lo) } else { lo + 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..t_max * 1.02, lo..hi)
            .map_err(|e| PlotError::draw(path, e))?;
        chart
            .configure_mesh()
            .x_desc("seconds since the start")
            .y_desc(panel.y_desc.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| PlotError::draw(path, e))?;
        for m in markers {
            chart
                .draw_series(LineSeries::new([(m.t, lo), (m.t, hi)], MARKER_COLOUR.mix(0.35).stroke_width(1)))
                .map_err(|e| PlotError::draw(path, e))?;
        }
        for (i, (label, points)) in series.iter().enumerate() {
            let c = colour(i);
            chart
                .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(2)))
                .map_err(|e| PlotError::draw(path, e))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(|e| PlotError::draw(path, e))?;
    }
    root.present().map_err(|e| PlotError::draw(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timeline_with_markers_is_written() {
        let dir = std::env::temp_dir().join(format!("covey-timeline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        let panel = |name: &str| Panel {
            y_desc: name.to_string(),
            series: vec![Series {
                label: name.to_string(),
                points: (0..100).map(|i| (i as f64, (i as f64).sin())).chain([(5.0, f64::NAN)]).collect(),
            }],
        };
        let markers = [Marker { t: 30.0, label: "kill robot-3".into() }];
        timeline_figure(&path, "test", &[panel("a"), panel("b")], &markers).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
        // Empty panels still draw.
        timeline_figure(&path, "empty", &[Panel { y_desc: "x".into(), series: vec![] }], &[]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
