//! `capacity.png`: the robots x rate grid, each cell coloured by its verdict and labelled with
//! the figures that decide it; the largest holding product in the title.

use super::grid::{layout, ratio, Rect, Verdict};
use super::{CapacityError, Sweep};
use covey_runtime::plot::{ensure_font, FONT};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

const SIZE: (u32, u32) = (1000, 760);
/// Left (robot labels), top (title), right, bottom (rate labels and the legend).
const MARGIN: (u32, u32, u32, u32) = (110, 70, 20, 110);

fn colour(v: Verdict) -> RGBColor {
    match v {
        Verdict::Holds => RGBColor(120, 200, 120),
        Verdict::Fails => RGBColor(230, 110, 100),
        Verdict::Skipped => RGBColor(215, 215, 215),
        Verdict::Interrupted => RGBColor(240, 200, 90),
    }
}

/// Draws the figure into `path`.
///
/// # Errors
/// The font could not be registered or the PNG written.
pub fn draw(path: &Path, s: &Sweep) -> Result<(), CapacityError> {
    let err = |e: String| CapacityError::Plot(format!("{}: {e}", path.display()));
    ensure_font(path).map_err(|e| err(e.to_string()))?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let rects = layout(s.opts.robots.len(), s.opts.rates_hz.len(), SIZE, MARGIN, 6);
    let centre = |r: &Rect| ((r.left + r.right) / 2, (r.top + r.bottom) / 2);
    let text = |t: &str, at: (i32, i32), size: u32| -> Result<(), CapacityError> {
        let style = TextStyle::from((FONT, size).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(t.to_string(), at, style)).map_err(|e| err(e.to_string()))
    };
    let title = match super::report::largest(&s.cells) {
        Some(l) => format!(
            "covey capacity: largest robots x rate that holds: {} robots at {} Hz ({:.0} ticks/s)",
            l.robots, l.rate_hz, l.product
        ),
        None => "covey capacity: no cell holds the budget".to_string(),
    };
    text(&title, (SIZE.0 as i32 / 2, 28), 20)?;
    for (r, &robots) in s.opts.robots.iter().enumerate() {
        for (c, &hz) in s.opts.rates_hz.iter().enumerate() {
            let rect = rects[r][c];
            let Some(cell) = s.cells.iter().find(|x| x.robots == robots && x.rate_hz == hz) else { continue };
            root.draw(&Rectangle::new(
                [(rect.left, rect.top), (rect.right, rect.bottom)],
                colour(cell.verdict).filled(),
            ))
            .map_err(|e| err(e.to_string()))?;
            let (x, y) = centre(&rect);
            text(cell.verdict.label(), (x, y - 22), 17)?;
            if let Some(m) = &cell.measured {
                let j = m.judged();
                let lateness = 100.0 * j.lateness_p99_ns as f64 * hz / 1e9;
                let misses = 100.0 * ratio(j.deadline_misses, j.robot_ticks);
                let unmeasured = 100.0 * ratio(j.steps_without_measurement, j.steps);
                text(&format!("misses {misses:.2}%  late p99 {lateness:.0}%"), (x, y), 12)?;
                text(&format!("no meas. {unmeasured:.2}%  lost {}", j.samples_lost), (x, y + 18), 12)?;
            } else if let Some(note) = &cell.note {
                let short: String = note.chars().take(34).collect();
                text(&short, (x, y + 6), 11)?;
            }
        }
        let row = rects[r][0];
        text(&format!("{robots} robots"), (MARGIN.0 as i32 / 2, centre(&row).1), 15)?;
    }
    let bottom = rects.first().and_then(|row| row.first()).map_or(0, |r| r.bottom);
    for (c, &hz) in s.opts.rates_hz.iter().enumerate() {
        text(&format!("{hz} Hz"), (centre(&rects[0][c]).0, bottom + 20), 15)?;
    }
    let legend_y = SIZE.1 as i32 - 40;
    for (i, v) in
        [Verdict::Holds, Verdict::Fails, Verdict::Skipped, Verdict::Interrupted].into_iter().enumerate()
    {
        let x = MARGIN.0 as i32 + 180 * i as i32;
        root.draw(&Rectangle::new([(x, legend_y - 9), (x + 18, legend_y + 9)], colour(v).filled()))
            .map_err(|e| err(e.to_string()))?;
        let style = TextStyle::from((FONT, 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
        root.draw(&Text::new(v.label().to_string(), (x + 26, legend_y), style))
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
