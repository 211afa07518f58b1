//! Trajectory figures (Fig. 3) from synthetic swarms.

use std::path::Path;
use std::time::Instant;

use covey_core::{Point, Region};

use super::super::trajectory::{draw_trajectory, pixel_polylines};
use super::{png_size, TempDir};
use crate::plot::{trajectory_figure, TrajectoryFigure};

/// The paper's 3x3 grid of centres with the lower-left and upper-right ones significant.
fn paper_centres() -> Vec<(Point, bool)> {
    (0..9)
        .map(|j| {
            let p = Point::new((j % 3) as f64 / 3.0 + 1.0 / 6.0, (j / 3) as f64 / 3.0 + 1.0 / 6.0);
            (p, j == 0 || j == 8)
        })
        .collect()
}

/// `n` robots spiralling from scattered starts towards the two peaks, and square cells around
/// the final positions.
fn synthetic_swarm(n: usize, steps: usize) -> (Vec<Vec<Point>>, Vec<Vec<Point>>) {
    let mut paths = Vec::with_capacity(n);
    let mut cells = Vec::with_capacity(n);
    for i in 0..n {
        let a = i as f64 * 2.399_963;
        let start = Point::new(
            0.5 + 0.45 * (a.cos() * (i as f64 / n as f64).sqrt()),
            0.5 + 0.45 * (a.sin() * (i as f64 / n as f64).sqrt()),
        );
        let goal =
            if i % 2 == 0 { Point::new(1.0 / 6.0, 1.0 / 6.0) } else { Point::new(5.0 / 6.0, 5.0 / 6.0) };
        let spread = 0.12 * ((i / 2) as f64 / (n as f64 / 2.0)).sqrt();
        let goal = goal + Point::new(spread * (3.0 * a).cos(), spread * (3.0 * a).sin());
        let path: Vec<Point> = (0..steps)
            .map(|k| {
                let s = 1.0 - (-(k as f64) / (steps as f64 / 5.0)).exp();
                let wobble = 0.01 * (1.0 - s) * ((k as f64) * 0.05 + a).sin();
                start * (1.0 - s) + goal * s + Point::new(wobble, -wobble)
            })
            .collect();
        let end = *path.last().unwrap_or(&start);
        let h = 0.5 / (n as f64).sqrt();
        cells.push(vec![
            end + Point::new(-h, -h),
            end + Point::new(h, -h),
            end + Point::new(h, h),
            end + Point::new(-h, h),
        ]);
        paths.push(path);
    }
    (paths, cells)
}

fn check_trajectory(path: &Path, fig: &TrajectoryFigure) {
    let layout = draw_trajectory(path, fig).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(png_size(path), layout.size);
    let (x0, x1, y0, y1) = layout.range;
    let (sx, sy) = (f64::from(layout.plot.0) / (x1 - x0), f64::from(layout.plot.1) / (y1 - y0));
    assert!((sx - sy).abs() < 1e-9 * sx, "x scale {sx} px/unit, y scale {sy} px/unit");
    let (min, max) = fig.region.bounding_box();
    assert!(x0 < min.x && x1 > max.x && y0 < min.y && y1 > max.y);
}

#[test]
fn trajectory_figure_for_the_paper_swarm() {
    let dir = TempDir::new("trajectory");
    let region = Region::unit_square();
    let centres = paper_centres();
    let (paths, cells) = synthetic_swarm(20, 3000);
    let fig = TrajectoryFigure {
        title: "Fig. 3(a): consensus controller, 20 robots",
        region: &region,
        centres: &centres,
        paths: &paths,
        final_cells: &cells,
    };
    let out = dir.0.join("fig3_trajectories.png");
    let start = Instant::now();
    trajectory_figure(&out, &fig).unwrap();
    eprintln!("trajectory figure, 20 x 3000 points: {:?}", start.elapsed());
    let (w, h) = png_size(&out);
    assert!(w >= 640 && h > w, "{w} x {h}");
    check_trajectory(&out, &fig);
}

#[test]
fn trajectory_figure_for_a_large_swarm() {
    let dir = TempDir::new("trajectory-large");
    let region = Region::unit_square();
    let centres = paper_centres();
    let (paths, cells) = synthetic_swarm(1000, 3000);
    let fig = TrajectoryFigure {
        title: "1000 robots",
        region: &region,
        centres: &centres,
        paths: &paths,
        final_cells: &cells,
    };
    let start = Instant::now();
    check_trajectory(&dir.0.join("large.png"), &fig);
    eprintln!("trajectory figure, 1000 x 3000 points: {:?}", start.elapsed());
}

#[test]
fn trajectory_figure_keeps_the_aspect_of_a_wide_region() {
    let dir = TempDir::new("trajectory-wide");
    let corners = [Point::new(0.0, 0.0), Point::new(4.0, 0.0), Point::new(5.0, 1.0), Point::new(1.0, 1.0)];
    let region = Region::new(&corners).unwrap();
    let paths = vec![vec![Point::new(0.5, 0.5), Point::new(2.0, 0.7), Point::new(4.0, 0.5)]];
    let fig = TrajectoryFigure {
        title: "a wide parallelogram with a title long enough to need a smaller font size to fit",
        region: &region,
        centres: &[(Point::new(2.5, 0.5), true)],
        paths: &paths,
        final_cells: &[],
    };
    let out = dir.0.join("wide.png");
    check_trajectory(&out, &fig);
    let (w, h) = png_size(&out);
    assert!(w > 2 * h, "{w} x {h}");
}

#[test]
fn trajectory_figure_edge_cases() {
    let dir = TempDir::new("trajectory-edge");
    let region = Region::unit_square();
    let nan = Point::new(f64::NAN, 0.5);
    let paths = vec![
        vec![],
        vec![Point::new(0.5, 0.5)],
        vec![nan, Point::new(0.2, 0.2), Point::new(f64::INFINITY, 1.0), Point::new(0.3, 0.25)],
        vec![nan],
        vec![Point::new(3.0, -2.0), Point::new(0.5, 0.5)],
    ];
    let cells =
        vec![vec![], vec![Point::new(0.0, 0.0), nan, Point::new(1.0, 1.0)], vec![Point::new(0.1, 0.1)]];
    let centres = vec![(nan, true), (Point::new(0.5, 0.5), false)];
    let empty = TrajectoryFigure { title: "", region: &region, centres: &[], paths: &[], final_cells: &[] };
    check_trajectory(&dir.0.join("empty.png"), &empty);
    let odd = TrajectoryFigure {
        title: "odd",
        region: &region,
        centres: &centres,
        paths: &paths,
        final_cells: &cells,
    };
    check_trajectory(&dir.0.join("odd.png"), &odd);
}

#[test]
fn pixel_polylines_never_run_backwards() {
    let pixels = [(5, 5), (5, 5), (4, 5), (3, 5), (3, 4), (4, 3), (5, 3), (5, 4), (5, 2), (9, 9)];
    let lines = pixel_polylines(&pixels, usize::MAX);
    let mut drawn = Vec::new();
    for line in &lines {
        for w in line.windows(2) {
            let (a, b) = (w[0], w[1]);
            assert!(!(a.1 == b.1 && b.0 < a.0), "leftward {a:?} -> {b:?}");
            assert!(!(a.0 == b.0 && b.1 < a.1), "upward {a:?} -> {b:?}");
            drawn.push((a.min(b), a.max(b)));
        }
    }
    let mut unique = pixels.to_vec();
    unique.dedup();
    for w in unique.windows(2) {
        let key = (w[0].min(w[1]), w[0].max(w[1]));
        assert!(drawn.contains(&key), "segment {:?} -> {:?} missing", w[0], w[1]);
    }
    assert_eq!(pixel_polylines(&[(1, 1)], 10), vec![vec![(1, 1)]]);
    assert!(pixel_polylines(&[], 10).is_empty());
}
