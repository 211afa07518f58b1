//! Figures from synthetic data: files exist, are PNGs of the expected size, edge cases are Ok.
//!
//! Set `COVEY_PLOT_KEEP=1` to keep the output directories (their paths are printed) for viewing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use covey_core::{Point, Region, SwarmMetrics};

use super::metrics::METRIC_SIZE;
use super::trajectory::draw_trajectory;
use super::*;
use crate::record::MetricsRow;

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let unique = format!(
            "covey-plot-{name}-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let dir = std::env::temp_dir().join(unique);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::env::var_os("COVEY_PLOT_KEEP").is_some() {
            eprintln!("kept {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Width and height from the IHDR chunk, after checking the PNG signature.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.len() > 24,
        "{} is too short for a PNG",
        path.display()
    );
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} lacks the PNG signature",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let word = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (word(16), word(20))
}

fn row(step: u64, t: f64, m: SwarmMetrics) -> MetricsRow {
    MetricsRow {
        step,
        t,
        metrics: m,
    }
}

/// A run shaped like the paper's: errors decaying with rate `rate`, a disagreement that rises
/// then falls through zero, rows every 0.01 s from t = 0.
fn synthetic_run(rows: usize, rate: f64, floor: f64) -> Vec<MetricsRow> {
    (0..rows)
        .map(|k| {
            let t = k as f64 * 0.01;
            let decay = (-rate * t).exp();
            let m = SwarmMetrics {
                true_position_error: floor + 0.2 * decay + 0.005 * (37.0 * t).sin().abs(),
                estimated_position_error: 0.2 * decay,
                lyapunov: 50.0 * decay + 10.0 * floor,
                parameter_error: 100.0 * decay + 100.0 * floor,
                disagreement: 400.0 * rate * t * decay - 20.0 * floor * (1.0 - decay),
                cost: 0.5 * decay,
            };
            row(k as u64, t, m)
        })
        .collect()
}

fn assert_metric_files(written: &[PathBuf], dir: &Path) {
    let names = [
        "fig4a_true_position_error.png",
        "fig4b_estimated_position_error.png",
        "fig5_lyapunov.png",
        "fig6_parameter_error.png",
        "fig6_parameter_error_log.png",
        "fig7_disagreement.png",
    ];
    assert_eq!(written.len(), names.len());
    for name in names {
        let path = dir.join(name);
        assert!(written.contains(&path), "{name} not returned");
        assert_eq!(png_size(&path), METRIC_SIZE, "{name}");
    }
}

#[test]
fn metric_figures_for_two_long_runs() {
    let dir = TempDir::new("metrics");
    let consensus = synthetic_run(3000, 3.0, 0.0);
    let basic = synthetic_run(3000, 0.3, 0.05);
    let runs = [
        RunSeries {
            label: "consensus",
            metrics: &consensus,
        },
        RunSeries {
            label: "basic",
            metrics: &basic,
        },
    ];
    let start = Instant::now();
    let written = metric_figures(&dir.0, &runs).unwrap();
    eprintln!("metric figures, 2 x 3000 rows: {:?}", start.elapsed());
    assert_metric_files(&written, &dir.0);
}

#[test]
fn metric_figures_decimate_very_long_runs() {
    let dir = TempDir::new("metrics-long");
    let long = synthetic_run(50_000, 1.0, 0.01);
    let written = metric_figures(
        &dir.0,
        &[RunSeries {
            label: "long",
            metrics: &long,
        }],
    )
    .unwrap();
    assert_metric_files(&written, &dir.0);
}

#[test]
fn metric_figures_edge_cases() {
    let nan = SwarmMetrics {
        true_position_error: f64::NAN,
        estimated_position_error: f64::INFINITY,
        lyapunov: f64::NEG_INFINITY,
        parameter_error: f64::NAN,
        disagreement: f64::NAN,
        cost: f64::NAN,
    };
    let equal = SwarmMetrics {
        true_position_error: 0.25,
        estimated_position_error: 0.0,
        lyapunov: 3.0,
        parameter_error: 1.0,
        disagreement: -2.0,
        cost: 1.0,
    };
    let only_t0 = vec![row(0, 0.0, equal)];
    let single = vec![row(1, 0.5, equal)];
    let all_nan: Vec<MetricsRow> = (1..50).map(|k| row(k, k as f64 * 0.1, nan)).collect();
    let mut some_nan = synthetic_run(500, 2.0, 0.01);
    for r in some_nan.iter_mut().step_by(7) {
        r.metrics = nan;
    }
    some_nan[3].t = f64::NAN;
    some_nan[4].t = f64::INFINITY;
    let flat: Vec<MetricsRow> = (0..100).map(|k| row(k, k as f64 * 0.1, equal)).collect();
    let negative: Vec<MetricsRow> = (1..100)
        .map(|k| {
            let m = SwarmMetrics {
                disagreement: -(k as f64),
                parameter_error: -1.0,
                ..equal
            };
            row(k, k as f64 * 0.1, m)
        })
        .collect();
    let empty: Vec<MetricsRow> = Vec::new();

    let cases: Vec<(&str, Vec<RunSeries>)> = vec![
        ("no-runs", vec![]),
        (
            "empty",
            vec![RunSeries {
                label: "empty",
                metrics: &empty,
            }],
        ),
        (
            "only-t0",
            vec![RunSeries {
                label: "t0",
                metrics: &only_t0,
            }],
        ),
        (
            "single",
            vec![RunSeries {
                label: "single",
                metrics: &single,
            }],
        ),
        (
            "all-nan",
            vec![RunSeries {
                label: "nan",
                metrics: &all_nan,
            }],
        ),
        (
            "some-nan",
            vec![
                RunSeries {
                    label: "",
                    metrics: &some_nan,
                },
                RunSeries {
                    label: "flat",
                    metrics: &flat,
                },
            ],
        ),
        (
            "flat",
            vec![RunSeries {
                label: "flat",
                metrics: &flat,
            }],
        ),
        (
            "negative",
            vec![RunSeries {
                label: "negative",
                metrics: &negative,
            }],
        ),
    ];
    for (name, runs) in cases {
        let dir = TempDir::new(name);
        let written = metric_figures(&dir.0, &runs).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_metric_files(&written, &dir.0);
    }
}

#[test]
fn metric_figures_create_the_directory() {
    let dir = TempDir::new("mkdir");
    let nested = dir.0.join("a").join("b");
    let run = synthetic_run(20, 1.0, 0.0);
    let written = metric_figures(
        &nested,
        &[RunSeries {
            label: "r",
            metrics: &run,
        }],
    )
    .unwrap();
    assert_metric_files(&written, &nested);
}

#[test]
fn errors_name_the_file() {
    let dir = TempDir::new("errors");
    let blocker = dir.0.join("not-a-dir");
    std::fs::write(&blocker, b"x").unwrap();
    let err = metric_figures(&blocker, &[]).unwrap_err();
    assert!(matches!(err, PlotError::CreateDir { .. }));
    assert!(err.to_string().contains("not-a-dir"), "{err}");

    let region = Region::unit_square();
    let fig = TrajectoryFigure {
        title: "t",
        region: &region,
        centres: &[],
        paths: &[],
        final_cells: &[],
    };
    let target = dir.0.join("missing").join("fig3.png");
    let err = trajectory_figure(&target, &fig).unwrap_err();
    assert!(matches!(err, PlotError::Draw { .. }));
    assert!(err.to_string().contains("fig3.png"), "{err}");
    assert_eq!(err.path(), target);
    let _: &dyn std::error::Error = &err;
}

/// The paper's 3x3 grid of centres with the lower-left and upper-right ones significant.
fn paper_centres() -> Vec<(Point, bool)> {
    (0..9)
        .map(|j| {
            let p = Point::new(
                (j % 3) as f64 / 3.0 + 1.0 / 6.0,
                (j / 3) as f64 / 3.0 + 1.0 / 6.0,
            );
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
        let goal = if i % 2 == 0 {
            Point::new(1.0 / 6.0, 1.0 / 6.0)
        } else {
            Point::new(5.0 / 6.0, 5.0 / 6.0)
        };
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
    let (sx, sy) = (
        f64::from(layout.plot.0) / (x1 - x0),
        f64::from(layout.plot.1) / (y1 - y0),
    );
    assert!(
        (sx - sy).abs() < 1e-9 * sx,
        "x scale {sx} px/unit, y scale {sy} px/unit"
    );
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
    eprintln!(
        "trajectory figure, 1000 x 3000 points: {:?}",
        start.elapsed()
    );
}

#[test]
fn trajectory_figure_keeps_the_aspect_of_a_wide_region() {
    let dir = TempDir::new("trajectory-wide");
    let corners = [
        Point::new(0.0, 0.0),
        Point::new(4.0, 0.0),
        Point::new(5.0, 1.0),
        Point::new(1.0, 1.0),
    ];
    let region = Region::new(&corners).unwrap();
    let paths = vec![vec![
        Point::new(0.5, 0.5),
        Point::new(2.0, 0.7),
        Point::new(4.0, 0.5),
    ]];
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
        vec![
            nan,
            Point::new(0.2, 0.2),
            Point::new(f64::INFINITY, 1.0),
            Point::new(0.3, 0.25),
        ],
        vec![nan],
        vec![Point::new(3.0, -2.0), Point::new(0.5, 0.5)],
    ];
    let cells = vec![
        vec![],
        vec![Point::new(0.0, 0.0), nan, Point::new(1.0, 1.0)],
        vec![Point::new(0.1, 0.1)],
    ];
    let centres = vec![(nan, true), (Point::new(0.5, 0.5), false)];
    let empty = TrajectoryFigure {
        title: "",
        region: &region,
        centres: &[],
        paths: &[],
        final_cells: &[],
    };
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
    use super::trajectory::pixel_polylines;
    let pixels = [
        (5, 5),
        (5, 5),
        (4, 5),
        (3, 5),
        (3, 4),
        (4, 3),
        (5, 3),
        (5, 4),
        (5, 2),
        (9, 9),
    ];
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
        assert!(
            drawn.contains(&key),
            "segment {:?} -> {:?} missing",
            w[0],
            w[1]
        );
    }
    assert_eq!(pixel_polylines(&[(1, 1)], 10), vec![vec![(1, 1)]]);
    assert!(pixel_polylines(&[], 10).is_empty());
}
