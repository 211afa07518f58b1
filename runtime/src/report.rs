//! `covey simulate` and `covey paper`: run scenarios in process and write their outputs.

use crate::history::MetricsRow;
use crate::output::{self, sorted_keys, MetricsJson, OutputError, Recorder};
use crate::plot::{self, PlotError, RunSeries, TrajectoryFigure};
use crate::progress::Progress;
use crate::simulate::{SimulationError, Simulator};
use covey_core::{Point, SwarmMetrics};
use covey_node::scenario::{Scenario, ScenarioFile};
use serde::Serialize;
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
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("the simulation stopped {0}")]
    Simulation(#[from] SimulationError),
    #[error(transparent)]
    Plot(#[from] PlotError),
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

/// `summary.json` of `covey simulate`. Fields in alphabetical order, the order the file has
/// always had (it was a `json!` document, whose keys serde_json sorts); no document fixes another.
#[derive(Debug, Serialize)]
pub struct SimulateSummary<'a> {
    pub basis_functions: usize,
    pub command: &'static str,
    pub compute_seconds: f64,
    pub covey_version: &'static str,
    pub dt: f64,
    pub files: Vec<String>,
    pub final_metrics: MetricsJson,
    pub initial_metrics: Option<MetricsJson>,
    pub robots: usize,
    #[serde(serialize_with = "sorted_keys")]
    pub scenario: &'a ScenarioFile,
    pub simulated_seconds: f64,
    pub steps: u64,
    pub steps_per_second: f64,
}

/// The names of `files`, as the summaries list them.
pub fn file_names(files: &[PathBuf]) -> Vec<String> {
    files.iter().filter_map(|p| p.file_name()).map(|f| f.to_string_lossy().into_owned()).collect()
}

fn summary_json<'a>(scenario: &'a Scenario, r: &SimulationReport) -> SimulateSummary<'a> {
    SimulateSummary {
        basis_functions: scenario.basis.len(),
        command: "simulate",
        compute_seconds: r.compute_seconds,
        covey_version: env!("CARGO_PKG_VERSION"),
        dt: scenario.params.dt,
        files: file_names(&r.files),
        final_metrics: MetricsJson::from(&r.final_metrics),
        initial_metrics: r.rows.first().map(|row| MetricsJson::from(&row.metrics)),
        robots: scenario.robots(),
        scenario: &scenario.file,
        simulated_seconds: scenario.time_of(r.steps),
        steps: r.steps,
        steps_per_second: r.steps_per_second(),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use covey_core::GraphError;
    use covey_node::scenario::{load_preset, Overrides};

    fn report(scenario: &Scenario) -> SimulationReport {
        let metrics = SwarmMetrics { parameter_error: 2.5, ..SwarmMetrics::default() };
        SimulationReport {
            name: scenario.name.clone(),
            out: PathBuf::from("out"),
            steps: 40,
            final_metrics: metrics,
            compute_seconds: 0.0,
            rows: vec![MetricsRow { step: 0, t: 0.0, metrics }],
            paths: Vec::new(),
            final_cells: Vec::new(),
            files: vec![PathBuf::from("out/trajectory.csv"), PathBuf::from("out/summary.json")],
        }
    }

    #[test]
    fn the_summary_has_its_fields_in_the_order_it_always_had() {
        let scenario = Scenario::new(load_preset("paper-consensus").unwrap(), Overrides::default()).unwrap();
        let summary = summary_json(&scenario, &report(&scenario));
        let text = serde_json::to_string_pretty(&summary).unwrap();
        // A `serde_json::Value` sorts its keys: the struct writes every level in that order.
        let value = serde_json::to_value(&summary).unwrap();
        assert_eq!(text, serde_json::to_string_pretty(&value).unwrap());
        let keys: Vec<&str> = value.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "basis_functions",
                "command",
                "compute_seconds",
                "covey_version",
                "dt",
                "files",
                "final_metrics",
                "initial_metrics",
                "robots",
                "scenario",
                "simulated_seconds",
                "steps",
                "steps_per_second"
            ]
        );
        assert_eq!(value["files"], serde_json::json!(["trajectory.csv", "summary.json"]));
        assert_eq!(value["steps_per_second"], serde_json::Value::Null, "no compute time: infinite, null");
        assert_eq!(value["initial_metrics"]["param_err"], 2.5);
        assert_eq!(value["scenario"]["robots"]["count"], scenario.robots());
    }

    #[test]
    fn a_stopped_simulation_reads_as_a_sentence() {
        let e = RunError::from(SimulationError::Graph {
            step: 3,
            source: GraphError::NonFinitePosition { robot: 1 },
        });
        assert!(e.to_string().starts_with("the simulation stopped at step 3: "), "{e}");
    }
}
