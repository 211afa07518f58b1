//! `covey simulate` and `covey paper`: run scenarios in process and write their outputs.

use crate::output::{self, metrics_json, OutputError, Recorder};
use crate::plot::{self, PlotError, RunSeries, TrajectoryFigure};
use crate::progress::Progress;
use crate::history::MetricsRow;
use crate::simulate::{SimulationError, Simulator};
use covey_core::{Point, SwarmMetrics};
use covey_node::scenario::Scenario;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to simulate.
#[derive(Clone, Debug)]
pub struct SimulateOptions {
    pub out: PathBuf,
    /// Worker threads (0: one per core).
    pub threads: usize,
    pub figures: bool,
    pub quiet: bool,
}

/// A run failed after it started; what was written so far stays on disk.
#[derive(Debug)]
pub enum RunError {
    Output(OutputError),
    Simulation(SimulationError),
    Plot(PlotError),
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::Output(e) => e.fmt(f),
            RunError::Simulation(e) => write!(f, "the simulation stopped {e}"),
            RunError::Plot(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for RunError {}

impl From<OutputError> for RunError {
    fn from(e: OutputError) -> Self {
        RunError::Output(e)
    }
}
impl From<SimulationError> for RunError {
    fn from(e: SimulationError) -> Self {
        RunError::Simulation(e)
    }
}
impl From<PlotError> for RunError {
    fn from(e: PlotError) -> Self {
        RunError::Plot(e)
    }
}

/// What a finished simulation leaves for reports and comparisons.
#[derive(Debug)]
pub struct SimulationReport {
    pub name: String,
    pub out: PathBuf,
    pub steps: u64,
    pub final_metrics: SwarmMetrics,
    pub compute_seconds: f64,
    pub rows: Vec<MetricsRow>,
    pub paths: Vec<Vec<Point>>,
    pub final_cells: Vec<Vec<Point>>,
    pub files: Vec<PathBuf>,
}

impl SimulationReport {
    /// Steps per second of compute.
    pub fn steps_per_second(&self) -> f64 {
        if self.compute_seconds > 0.0 {
            self.steps as f64 / self.compute_seconds
        } else {
            f64::INFINITY
        }
    }
}

/// Runs `scenario` and writes trajectory.csv, metrics.csv, summary.json and (optionally) the
/// figures into `opts.out`.
///
/// # Errors
/// The simulation stopped (a robot left Q) or a file could not be written.
pub fn simulate(scenario: &Scenario, opts: &SimulateOptions) -> Result<SimulationReport, RunError> {
    let m = scenario.basis.len();
    let mut recorder =
        Recorder::create(&opts.out, scenario.robots(), m, scenario.steps, scenario.output_every)?;
    let mut sim = Simulator::new(scenario, opts.threads);
    let mut progress = Progress::new(&scenario.name, scenario.steps, opts.quiet);
    let mut final_metrics = SwarmMetrics::default();
    let mut write_error = None;
    let started = Instant::now();
    let result = sim.run(|snap| {
        if write_error.is_none() {
            write_error = recorder.record(snap).err();
        }
        final_metrics = snap.metrics;
        progress.set(snap.step);
    });
    let compute_seconds = started.elapsed().as_secs_f64();
    progress.finish();
    recorder.flush()?;
    if let Some(e) = write_error {
        return Err(e.into());
    }
    result?;
    let final_cells = sim.cells()?;
    let mut report = SimulationReport {
        name: scenario.name.clone(),
        out: opts.out.clone(),
        steps: scenario.steps,
        final_metrics,
        compute_seconds,
        rows: recorder.rows().to_vec(),
        paths: recorder.paths().to_vec(),
        final_cells,
        files: vec![opts.out.join("trajectory.csv"), opts.out.join("metrics.csv")],
    };
    drop(recorder);
    if opts.figures {
        let fig = opts.out.join("fig3_trajectories.png");
        trajectory_figure(scenario, &report, &fig)?;
        report.files.push(fig);
        let label = scenario.name.as_str();
        report.files.extend(plot::metric_figures(&opts.out, &[RunSeries { label, metrics: &report.rows }])?);
    }
    let summary = opts.out.join("summary.json");
    report.files.push(summary.clone());
    output::write_json(&summary, &summary_json(scenario, &report))?;
    Ok(report)
}

/// Fig. 3 for one run.
///
/// # Errors
/// The image cannot be written.
pub fn trajectory_figure(
    scenario: &Scenario,
    report: &SimulationReport,
    path: &Path,
) -> Result<(), PlotError> {
    let a_min = scenario.params.gains.a_min;
    let centres: Vec<(Point, bool)> = scenario
        .basis
        .gaussians()
        .iter()
        .zip(scenario.truth.as_slice())
        .map(|(g, w)| (g.centre, *w > a_min))
        .collect();
    let title = format!("{}: trajectories and final Voronoi cells (Fig. 3)", scenario.name);
    plot::trajectory_figure(
        path,
        &TrajectoryFigure {
            title: &title,
            region: &scenario.region,
            centres: &centres,
            paths: &report.paths,
            final_cells: &report.final_cells,
        },
    )
}

fn summary_json(scenario: &Scenario, r: &SimulationReport) -> serde_json::Value {
    let initial = r.rows.first().map(|row| metrics_json(&row.metrics));
    serde_json::json!({
        "covey_version": env!("CARGO_PKG_VERSION"),
        "command": "simulate",
        "scenario": scenario.file,
        "robots": scenario.robots(),
        "basis_functions": scenario.basis.len(),
        "dt": scenario.params.dt,
        "steps": r.steps,
        "simulated_seconds": scenario.time_of(r.steps),
        "initial_metrics": initial,
        "final_metrics": metrics_json(&r.final_metrics),
        "compute_seconds": r.compute_seconds,
        "steps_per_second": r.steps_per_second(),
        "files": r.files.iter().filter_map(|p| p.file_name()).map(|f| f.to_string_lossy().into_owned()).collect::<Vec<_>>(),
    })
}

/// The paper's comparison: both runs on the same axes (Figs. 4-7) into `dir`.
///
/// # Errors
/// An image cannot be written.
pub fn comparison_figures(dir: &Path, reports: &[&SimulationReport]) -> Result<Vec<PathBuf>, RunError> {
    output::create_dir(dir)?;
    let runs: Vec<RunSeries<'_>> =
        reports.iter().map(|r| RunSeries { label: r.name.as_str(), metrics: &r.rows }).collect();
    Ok(plot::metric_figures(dir, &runs)?)
}
