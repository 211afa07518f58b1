//! `covey convergence`: the same scenario at several time steps, with the projected step and with
//! the old clamp, to show whether the curves of Figs. 4-7 are the law's or the step's. Halving dt
//! must leave a converged scheme's curves where they are.
//!
//! Writes `convergence.csv` (`projection,dt,step,t,param_err,disagreement,true_pos_err`, one row
//! per 0.01 s of simulated time), `convergence.md` (the mean parameter error at a few times, and
//! each run's distance from the finest step of the projected law) and `fig_dt_convergence.png`.

use crate::history::MetricsRow;
use crate::plot::{self, PlotError, RunSeries};
use crate::simulate::{SimulationError, Simulator};
use covey_node::csv_text::Num;
use covey_node::scenario::{Overrides, ProjectionName, Scenario, ScenarioError, ScenarioFile};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Times (s) at which the table compares runs.
pub const TABLE_TIMES: [f64; 8] = [1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 15.0, 30.0];

/// Rows are kept every this many seconds of simulated time (whatever dt).
const ROW_INTERVAL: f64 = 0.01;

/// What to sweep.
#[derive(Clone, Debug)]
pub struct ConvergenceOptions {
    /// Time steps, e.g. 0.02, 0.01, 0.005, 0.001.
    pub steps: Vec<f64>,
    /// Which projections to run each step with.
    pub projections: Vec<ProjectionName>,
    pub duration: Option<f64>,
    pub out: PathBuf,
    pub figures: bool,
}

/// One run of the sweep: its step, projection and metric history.
#[derive(Clone, Debug)]
pub struct Curve {
    pub dt: f64,
    pub projection: ProjectionName,
    pub rows: Vec<MetricsRow>,
}

impl Curve {
    /// The mean parameter error at the kept row nearest to `t`, if the run reached it.
    pub fn parameter_error_at(&self, t: f64) -> Option<f64> {
        let last = self.rows.last()?;
        if t > last.t + 0.5 * self.dt {
            return None;
        }
        let nearest = self.rows.iter().min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))?;
        Some(nearest.metrics.parameter_error)
    }

    /// `box dt=0.01` and the like.
    pub fn label(&self) -> String {
        format!("{} dt={}", projection_name(self.projection), self.dt)
    }
}

/// What a sweep wrote.
#[derive(Clone, Debug)]
pub struct ConvergenceReport {
    pub curves: Vec<Curve>,
    pub table: PathBuf,
    pub figure: Option<PathBuf>,
}

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum ConvergenceError {
    /// A step or duration made the scenario invalid.
    #[error("with dt = {dt}: {source}")]
    Scenario { dt: f64, source: ScenarioError },
    #[error("the {} run at dt = {dt} stopped {source}", projection_name(*.projection))]
    Simulation { dt: f64, projection: ProjectionName, source: SimulationError },
    #[error("cannot write {}: {source}", .path.display())]
    Write { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Plot(PlotError),
    /// No step or no projection was asked for.
    #[error("a convergence sweep needs at least one step and one projection")]
    Empty,
}

fn projection_name(p: ProjectionName) -> &'static str {
    match p {
        ProjectionName::Box => "box",
        ProjectionName::Clamp => "clamp",
    }
}

/// The scenario `file` at step `dt` with `projection` and the duration override.
fn scenario_at(
    file: &ScenarioFile,
    dt: f64,
    projection: ProjectionName,
    duration: Option<f64>,
) -> Result<Scenario, ConvergenceError> {
    let mut file = file.clone();
    file.time.dt = dt;
    file.integration.projection = projection;
    let overrides = Overrides { duration, ..Overrides::default() };
    Scenario::new(file, overrides).map_err(|source| ConvergenceError::Scenario { dt, source })
}

/// Checks that every step of `opts` gives a valid scenario, before anything runs.
///
/// # Errors
/// The first step that does not (e.g. k dt > 1), or an empty sweep.
pub fn validate(file: &ScenarioFile, opts: &ConvergenceOptions) -> Result<(), ConvergenceError> {
    if opts.steps.is_empty() || opts.projections.is_empty() {
        return Err(ConvergenceError::Empty);
    }
    for &dt in &opts.steps {
        scenario_at(file, dt, ProjectionName::Box, opts.duration)?;
    }
    Ok(())
}

/// The scenario `file` at step `dt` with `projection`, simulated in process.
///
/// # Errors
/// The step makes the scenario invalid (e.g. k dt > 1), or the simulation stops.
pub fn run_at(
    file: &ScenarioFile,
    dt: f64,
    projection: ProjectionName,
    duration: Option<f64>,
) -> Result<Curve, ConvergenceError> {
    let scenario = scenario_at(file, dt, projection, duration)?;
    let every = ((ROW_INTERVAL / dt).round() as u64).max(1);
    let mut rows = Vec::with_capacity((scenario.steps / every + 2) as usize);
    let last = scenario.steps;
    Simulator::new(&scenario, 1)
        .run(|snap| {
            if snap.step % every == 0 || snap.step == last {
                rows.push(MetricsRow { step: snap.step, t: snap.t, metrics: snap.metrics });
            }
        })
        .map_err(|source| ConvergenceError::Simulation { dt, projection, source })?;
    Ok(Curve { dt, projection, rows })
}

/// Every (projection, step) of `opts`, run on all cores, written to `opts.out`.
///
/// # Errors
/// As [`run_at`]; or an output cannot be written.
pub fn sweep(file: &ScenarioFile, opts: &ConvergenceOptions) -> Result<ConvergenceReport, ConvergenceError> {
    validate(file, opts)?;
    let jobs: Vec<(ProjectionName, f64)> =
        opts.projections.iter().flat_map(|&p| opts.steps.iter().map(move |&dt| (p, dt))).collect();
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(jobs.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<(usize, Result<Curve, ConvergenceError>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&(projection, dt)) = jobs.get(i) else { return done };
                        done.push((i, run_at(file, dt, projection, opts.duration)));
                    }
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a convergence worker panicked")).collect()
    });
    let mut ordered: Vec<Option<Curve>> = vec![None; jobs.len()];
    for (i, result) in results {
        ordered[i] = Some(result?);
    }
    let curves: Vec<Curve> = ordered.into_iter().map(|c| c.expect("every job ran")).collect();

    std::fs::create_dir_all(&opts.out)
        .map_err(|source| ConvergenceError::Write { path: opts.out.clone(), source })?;
    write_csv(&opts.out.join("convergence.csv"), &curves)?;
    let table = opts.out.join("convergence.md");
    write_file(&table, &table_text(&curves))?;
    let figure = if opts.figures {
        let path = opts.out.join("fig_dt_convergence.png");
        draw(&path, &curves)?;
        Some(path)
    } else {
        None
    };
    Ok(ConvergenceReport { curves, table, figure })
}

fn write_file(path: &Path, text: &str) -> Result<(), ConvergenceError> {
    std::fs::write(path, text).map_err(|source| ConvergenceError::Write { path: path.to_path_buf(), source })
}

/// One row of `convergence.csv`; the metrics in `{:e}` notation (they span 1e2 to 1e-17).
#[derive(serde::Serialize)]
struct CurveRow {
    projection: &'static str,
    dt: Num,
    step: u64,
    t: Num,
    param_err: Exponent,
    disagreement: Exponent,
    true_pos_err: Exponent,
}

const CSV_HEADER: [&str; 7] = ["projection", "dt", "step", "t", "param_err", "disagreement", "true_pos_err"];

/// An `f64` in a CSV field as `{:e}` writes it.
struct Exponent(f64);

impl serde::Serialize for Exponent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:e}", self.0))
    }
}

fn write_csv(path: &Path, curves: &[Curve]) -> Result<(), ConvergenceError> {
    let failed = |e: csv::Error| ConvergenceError::Write { path: path.to_path_buf(), source: e.into() };
    // The header is written by hand so that a sweep with no rows still names its columns.
    let mut out = csv::WriterBuilder::new().has_headers(false).from_path(path).map_err(failed)?;
    out.write_record(CSV_HEADER).map_err(failed)?;
    for c in curves {
        for r in &c.rows {
            let m = &r.metrics;
            out.serialize(CurveRow {
                projection: projection_name(c.projection),
                dt: Num(c.dt),
                step: r.step,
                t: Num(r.t),
                param_err: Exponent(m.parameter_error),
                disagreement: Exponent(m.disagreement),
                true_pos_err: Exponent(m.true_position_error),
            })
            .map_err(failed)?;
        }
    }
    out.flush().map_err(|source| ConvergenceError::Write { path: path.to_path_buf(), source })
}

/// The markdown table: mean parameter error at [`TABLE_TIMES`] for every run, and the largest
/// relative distance of each run from the reference, the finest step of the projected law.
pub fn table_text(curves: &[Curve]) -> String {
    let times: Vec<f64> = TABLE_TIMES
        .iter()
        .copied()
        .filter(|&t| curves.iter().any(|c| c.parameter_error_at(t).is_some()))
        .collect();
    // The reference: the finest run of the projected step (the law), else the finest of any.
    let finest_of = |p: Option<ProjectionName>| {
        curves.iter().filter(|o| p.is_none_or(|p| o.projection == p)).min_by(|a, b| a.dt.total_cmp(&b.dt))
    };
    let Some(finest) = finest_of(Some(ProjectionName::Box)).or_else(|| finest_of(None)) else {
        return String::new();
    };
    let mut text = String::from("| run |");
    for t in &times {
        let _ = write!(text, " t = {t} s |");
    }
    let _ = writeln!(text, " worst distance from {} |", finest.label());
    text.push_str("|---|");
    text.push_str(&"---|".repeat(times.len() + 1));
    text.push('\n');
    for c in curves {
        let _ = write!(text, "| {} |", c.label());
        let mut worst = 0.0f64;
        for &t in &times {
            match (c.parameter_error_at(t), finest.parameter_error_at(t)) {
                (Some(e), Some(f)) => {
                    worst = worst.max((e - f).abs() / f.abs().max(f64::MIN_POSITIVE));
                    let _ = write!(text, " {e:.3e} |");
                }
                (Some(e), None) => {
                    let _ = write!(text, " {e:.3e} |");
                }
                _ => text.push_str(" - |"),
            }
        }
        if std::ptr::eq(c, finest) {
            text.push_str(" (the reference) |\n");
        } else {
            let _ = writeln!(text, " {:.0}% |", 100.0 * worst);
        }
    }
    text
}

fn draw(path: &Path, curves: &[Curve]) -> Result<(), ConvergenceError> {
    let labels: Vec<String> = curves.iter().map(|c| format!("dt = {}", c.dt)).collect();
    let mut panels: Vec<(String, Vec<RunSeries>)> = Vec::new();
    for projection in [ProjectionName::Box, ProjectionName::Clamp] {
        let runs: Vec<RunSeries> = curves
            .iter()
            .zip(&labels)
            .filter(|(c, _)| c.projection == projection)
            .map(|(c, label)| RunSeries { label, metrics: &c.rows })
            .collect();
        if !runs.is_empty() {
            let title = match projection {
                ProjectionName::Box => "box-constrained step (the projected law)",
                ProjectionName::Clamp => "clamp at a_min (the old step)",
            };
            panels.push((title.to_string(), runs));
        }
    }
    let panels: Vec<(&str, &[RunSeries])> = panels.iter().map(|(t, r)| (t.as_str(), r.as_slice())).collect();
    plot::parameter_error_panels(path, "Mean parameter error against time, by time step", &panels)
        .map_err(ConvergenceError::Plot)
}
