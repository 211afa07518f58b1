//! Fig. 3: robot paths over the region, final Voronoi cells and the Gaussian centres.

use std::path::Path;

use covey_core::Point;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::scale::{decimate, tick_label, MAX_POINTS_PER_SERIES};
use super::{colour, ensure_font, PlotError, TrajectoryFigure, FONT};

/// Longest side of the plotting area, in pixels.
const MAX_SIDE: f64 = 760.0;
/// Narrowest image, so that the title and the marker legend fit.
const MIN_WIDTH: u32 = 640;
const TITLE_HEIGHT: u32 = 44;
const MARGIN: u32 = 15;
const Y_LABEL_AREA: u32 = 60;
const X_LABEL_AREA: u32 = 45;
const FOOTER_ROW: u32 = 24;
/// Path points drawn over all robots together; each path gets an equal share (at least 50, at
/// most [`MAX_POINTS_PER_SERIES`]).
const PATH_POINT_BUDGET: usize = 400_000;

const CELL_COLOUR: RGBColor = RGBColor(120, 120, 120);
const CENTRE_COLOUR: RGBColor = RGBColor(220, 0, 0);
const MINOR_CENTRE_COLOUR: RGBColor = RGBColor(150, 150, 150);

/// Pixel layout of a trajectory figure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Layout {
    /// Image size.
    pub size: (u32, u32),
    /// Plotting area size.
    pub plot: (u32, u32),
    /// Data range shown, `(x0, x1, y0, y1)`.
    pub range: (f64, f64, f64, f64),
}

impl Layout {
    /// The image and plotting area for the region's bounding box padded by 4%, with x and y at
    /// the same pixels per unit; `footer` is the height of the marker legend.
    fn new(min: Point, max: Point, footer: u32) -> Layout {
        let (w, h) = (max.x - min.x, max.y - min.y);
        let pad = 0.04 * w.max(h);
        let (x0, y0) = (min.x - pad, min.y - pad);
        let (w, h) = (w + 2.0 * pad, h + 2.0 * pad);
        let scale = MAX_SIDE / w.max(h);
        let plot_w = ((w * scale).round() as u32).max(1);
        let plot_h = ((h * scale).round() as u32).max(1);
        // Fit the data range to the rounded pixel counts so both axes keep the same scale.
        let range = (x0, x0 + f64::from(plot_w) / scale, y0, y0 + f64::from(plot_h) / scale);
        let width = (plot_w + 2 * MARGIN + Y_LABEL_AREA).max(MIN_WIDTH);
        let height = TITLE_HEIGHT + plot_h + 2 * MARGIN + X_LABEL_AREA + footer;
        Layout { size: (width, height), plot: (plot_w, plot_h), range }
    }
}

/// Fig. 3: region outline, each robot's path as a thin line, start marker (hollow circle), final position (filled dot), final cells outlined, centres marked. Square aspect for the region (pixel size chosen so x and y scale equally).
///
/// Non-finite points are skipped. Long paths are thinned (points closer than half a pixel
/// merged, then at most 4000 per path and 400 000 over all paths; first and last kept).
///
/// # Errors
/// The PNG cannot be drawn or written (missing directory, extension other than `.png`).
pub fn trajectory_figure(path: &Path, fig: &TrajectoryFigure) -> Result<(), PlotError> {
    draw_trajectory(path, fig).map(|_| ())
}

/// One entry of the marker legend under the plot.
#[derive(Clone, Copy)]
enum Key {
    Path,
    Start,
    Final,
    Cell,
    Centre,
    MinorCentre,
}

impl Key {
    fn text(self) -> &'static str {
        match self {
            Key::Path => "robot path",
            Key::Start => "start",
            Key::Final => "final position",
            Key::Cell => "final Voronoi cell",
            Key::Centre => "Gaussian centre, weight > a_min",
            Key::MinorCentre => "other Gaussian centre",
        }
    }
}

const KEY_FONT: u32 = 15;
const KEY_SAMPLE: i32 = 22;

/// Positions `(row, x)` of each key entry, flowing into rows of at most `width` pixels.
fn key_layout(keys: &[Key], width: u32) -> Vec<(u32, i32)> {
    let font = (FONT, KEY_FONT).into_font();
    let mut out = Vec::with_capacity(keys.len());
    let (mut row, mut x) = (0u32, 10i32);
    for key in keys {
        let text_w = font.box_size(key.text()).map(|s| s.0 as i32).unwrap_or(8 * key.text().len() as i32);
        let item_w = KEY_SAMPLE + 6 + text_w + 22;
        if x > 10 && x + item_w > width as i32 - 10 {
            row += 1;
            x = 10;
        }
        out.push((row, x));
        x += item_w;
    }
    out
}

/// Draws the figure and returns its layout (the tests check the equal scaling with it).
pub(super) fn draw_trajectory(path: &Path, fig: &TrajectoryFigure) -> Result<Layout, PlotError> {
    ensure_font(path)?;
    let (min, max) = fig.region.bounding_box();

    let paths: Vec<Vec<Point>> =
        fig.paths.iter().map(|p| p.iter().copied().filter(|q| q.is_finite()).collect()).collect();
    let cells: Vec<&Vec<Point>> =
        fig.final_cells.iter().filter(|c| c.len() >= 2 && c.iter().all(|q| q.is_finite())).collect();
    let centres: Vec<(Point, bool)> = fig.centres.iter().copied().filter(|c| c.0.is_finite()).collect();

    let mut keys = Vec::new();
    if paths.iter().any(|p| !p.is_empty()) {
        keys.extend([Key::Path, Key::Start, Key::Final]);
    }
    if !cells.is_empty() {
        keys.push(Key::Cell);
    }
    if centres.iter().any(|c| c.1) {
        keys.push(Key::Centre);
    }
    if centres.iter().any(|c| !c.1) {
        keys.push(Key::MinorCentre);
    }
    // Width does not depend on the footer, so lay the key out against a footer-less layout.
    let width = Layout::new(min, max, 0).size.0;
    let key_pos = key_layout(&keys, width);
    let footer = key_pos.last().map_or(8, |(row, _)| (row + 1) * FOOTER_ROW + 10);
    let layout = Layout::new(min, max, footer);

    let root = BitMapBackend::new(path, layout.size).into_drawing_area();
    draw_all(&root, fig.title, fig.region.vertices(), &layout, &paths, &cells, &centres, &keys, &key_pos)
        .map_err(|e| PlotError::draw(path, e))?;
    root.present().map_err(|e| PlotError::draw(path, e))?;
    Ok(layout)
}

/// Marker radius, smaller for large swarms so the markers stay apart.
fn marker_radius(robots: usize) -> i32 {
    let r = 4.0 * (20.0 / robots.max(1) as f64).sqrt();
    r.clamp(1.5, 4.0).round() as i32
}

/// Pixel polylines for one path already mapped to backend pixels: consecutive duplicates dropped,
/// thinned to `max` points, and split so that no horizontal segment runs leftwards and no
/// vertical one upwards. (plotters' bitmap backend fills 1 px horizontal and vertical lines as
/// rectangles and loses their end pixels when they run backwards, which leaves slow robots'
/// paths dotted; those segments are emitted reversed, as separate two-point lines.)
pub(super) fn pixel_polylines(pixels: &[(i32, i32)], max: usize) -> Vec<Vec<(i32, i32)>> {
    let mut unique = pixels.to_vec();
    unique.dedup();
    let unique = decimate(&unique, max);
    let mut lines = Vec::new();
    let mut current: Vec<(i32, i32)> = Vec::new();
    for (k, &p) in unique.iter().enumerate() {
        let Some(&prev) = k.checked_sub(1).map(|k| &unique[k]) else {
            current.push(p);
            continue;
        };
        let backwards = (prev.1 == p.1 && p.0 < prev.0) || (prev.0 == p.0 && p.1 < prev.1);
        if backwards {
            if current.len() > 1 {
                lines.push(std::mem::take(&mut current));
            }
            lines.push(vec![p, prev]);
            current = vec![p];
        } else {
            current.push(p);
        }
    }
    if current.len() > 1 || (lines.is_empty() && !current.is_empty()) {
        lines.push(current);
    }
    lines
}

#[allow(clippy::too_many_arguments)]
fn draw_all<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    region: &[Point],
    layout: &Layout,
    paths: &[Vec<Point>],
    cells: &[&Vec<Point>],
    centres: &[(Point, bool)],
    keys: &[Key],
    key_pos: &[(u32, i32)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (width, _) = layout.size;
    let (plot_w, plot_h) = layout.plot;
    let chart_h = plot_h + 2 * MARGIN + X_LABEL_AREA;
    let (title_area, rest) = root.split_vertically(TITLE_HEIGHT);
    let (chart_area, footer) = rest.split_vertically(chart_h);

    // Title, shrunk until it fits the width.
    let mut size = 24u32;
    while size > 12 && (FONT, size).into_font().box_size(title).is_ok_and(|s| s.0 + 60 > width) {
        size -= 1;
    }
    let style = TextStyle::from((FONT, size).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    title_area.draw_text(title, &style, (width as i32 / 2, TITLE_HEIGHT as i32 / 2))?;

    let extra = (width - (plot_w + 2 * MARGIN + Y_LABEL_AREA)) as i32;
    let chart_area = chart_area.margin(0, 0, extra / 2, extra - extra / 2);
    let (x0, x1, y0, y1) = layout.range;
    let mut chart = ChartBuilder::on(&chart_area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let format = |v: &f64| tick_label(*v);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&format)
        .y_label_formatter(&format)
        .x_desc("x")
        .y_desc("y")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()?;
    debug_assert_eq!(chart.plotting_area().dim_in_pixel(), layout.plot);

    let closed =
        |poly: &[Point]| -> Vec<(f64, f64)> { poly.iter().chain(poly.first()).map(|p| (p.x, p.y)).collect() };
    // Backend pixel of a point, clamped to the plotting area as plotters does for chart elements.
    let (px, py) = chart.plotting_area().get_pixel_range();
    let plotting = chart.plotting_area().clone();
    let to_pixel = move |p: &Point| {
        let (x, y) = plotting.map_coordinate(&(p.x, p.y));
        (x.clamp(px.start, px.end - 1), y.clamp(py.start, py.end - 1))
    };
    for cell in cells {
        let pixels: Vec<(i32, i32)> = cell.iter().chain(cell.first()).map(&to_pixel).collect();
        draw_pixel_lines(root, &pixel_polylines(&pixels, usize::MAX), CELL_COLOUR)?;
    }
    chart.draw_series(std::iter::once(PathElement::new(closed(region), BLACK.stroke_width(2))))?;

    let minor = MINOR_CENTRE_COLOUR.stroke_width(2);
    chart.draw_series(centres.iter().filter(|c| !c.1).map(|&(p, _)| {
        EmptyElement::at((p.x, p.y))
            + PathElement::new(vec![(-4, 0), (4, 0)], minor)
            + PathElement::new(vec![(0, -4), (0, 4)], minor)
    }))?;

    let per_path = (PATH_POINT_BUDGET / paths.len().max(1)).clamp(50, MAX_POINTS_PER_SERIES);
    for (i, path) in paths.iter().enumerate() {
        let pixels: Vec<(i32, i32)> = path.iter().map(&to_pixel).collect();
        draw_pixel_lines(root, &pixel_polylines(&pixels, per_path), colour(i))?;
    }

    let r = marker_radius(paths.len());
    for (i, path) in paths.iter().enumerate() {
        let c = colour(i);
        if let (Some(first), Some(last)) = (path.first(), path.last()) {
            chart.draw_series([
                Circle::new((first.x, first.y), r + 1, c.stroke_width(1)),
                Circle::new((last.x, last.y), r, c.filled()),
                Circle::new((last.x, last.y), r, BLACK.stroke_width(1)),
            ])?;
        }
    }

    chart.draw_series(
        centres
            .iter()
            .filter(|c| c.1)
            .map(|&(p, _)| Cross::new((p.x, p.y), 7, CENTRE_COLOUR.stroke_width(3))),
    )?;

    draw_key(&footer, keys, key_pos, r)?;
    Ok(())
}

/// 1 px lines in backend pixels.
fn draw_pixel_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    lines: &[Vec<(i32, i32)>],
    colour: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for line in lines {
        if let [p] = line.as_slice() {
            root.draw_pixel(*p, &colour)?;
        } else {
            root.draw(&PathElement::new(line.clone(), colour.stroke_width(1)))?;
        }
    }
    Ok(())
}

fn draw_key<DB: DrawingBackend>(
    footer: &DrawingArea<DB, Shift>,
    keys: &[Key],
    key_pos: &[(u32, i32)],
    r: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let text_style = TextStyle::from((FONT, KEY_FONT).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (&key, &(row, x)) in keys.iter().zip(key_pos) {
        let y = (row * FOOTER_ROW + FOOTER_ROW / 2 + 2) as i32;
        let cx = x + KEY_SAMPLE / 2;
        match key {
            Key::Path => footer
                .draw(&PathElement::new(vec![(x, y), (x + KEY_SAMPLE, y)], colour(0).stroke_width(1)))?,
            Key::Start => footer.draw(&Circle::new((cx, y), r + 1, colour(0).stroke_width(1)))?,
            Key::Final => {
                footer.draw(&Circle::new((cx, y), r, colour(0).filled()))?;
                footer.draw(&Circle::new((cx, y), r, BLACK.stroke_width(1)))?;
            }
            Key::Cell => footer.draw(&Rectangle::new(
                [(x + 3, y - 7), (x + KEY_SAMPLE - 3, y + 7)],
                CELL_COLOUR.stroke_width(1),
            ))?,
            Key::Centre => footer.draw(&Cross::new((cx, y), 7, CENTRE_COLOUR.stroke_width(3)))?,
            Key::MinorCentre => {
                let minor = MINOR_CENTRE_COLOUR.stroke_width(2);
                footer.draw(&PathElement::new(vec![(cx - 4, y), (cx + 4, y)], minor))?;
                footer.draw(&PathElement::new(vec![(cx, y - 4), (cx, y + 4)], minor))?;
            }
        }
        footer.draw_text(key.text(), &text_style, (x + KEY_SAMPLE + 6, y))?;
    }
    Ok(())
}
