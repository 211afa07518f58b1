//! Metric figures (Figs. 4-7) from synthetic runs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use covey_core::SwarmMetrics;

use super::super::metrics::METRIC_SIZE;
use super::{png_size, TempDir};
use crate::history::MetricsRow;
use crate::plot::{metric_figures, RunSeries};

fn row(step: u64, t: f64, m: SwarmMetrics) -> MetricsRow {
    MetricsRow { step, t, metrics: m }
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
        RunSeries { label: "consensus", metrics: &consensus },
        RunSeries { label: "basic", metrics: &basic },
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
    let written = metric_figures(&dir.0, &[RunSeries { label: "long", metrics: &long }]).unwrap();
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
            let m = SwarmMetrics { disagreement: -(k as f64), parameter_error: -1.0, ..equal };
            row(k, k as f64 * 0.1, m)
        })
        .collect();
    let empty: Vec<MetricsRow> = Vec::new();

    let cases: Vec<(&str, Vec<RunSeries>)> = vec![
        ("no-runs", vec![]),
        ("empty", vec![RunSeries { label: "empty", metrics: &empty }]),
        ("only-t0", vec![RunSeries { label: "t0", metrics: &only_t0 }]),
        ("single", vec![RunSeries { label: "single", metrics: &single }]),
        ("all-nan", vec![RunSeries { label: "nan", metrics: &all_nan }]),
        (
            "some-nan",
            vec![RunSeries { label: "", metrics: &some_nan }, RunSeries { label: "flat", metrics: &flat }],
        ),
        ("flat", vec![RunSeries { label: "flat", metrics: &flat }]),
        ("negative", vec![RunSeries { label: "negative", metrics: &negative }]),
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
    let written = metric_figures(&nested, &[RunSeries { label: "r", metrics: &run }]).unwrap();
    assert_metric_files(&written, &nested);
}
