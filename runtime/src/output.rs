//! Writing a run's results: `trajectory.csv` and `metrics.csv` as the run goes (so nothing
//! recorded is lost if it stops), then `summary.json` and the figures.

use crate::history::MetricsRow;
use crate::simulate::Snapshot;
use covey_core::{Point, RobotState, SwarmMetrics};
use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The header of `metrics.csv`.
pub const METRICS_HEADER: &str = "step,t,true_pos_err,est_pos_err,lyapunov,param_err,disagreement,cost_h";

/// The header of `trajectory.csv` for `m` basis functions.
pub fn trajectory_header(m: usize) -> String {
    let mut h = String::from("step,t,robot,x,y");
    for j in 0..m {
        h.push_str(&format!(",a{j}"));
    }
    h
}

/// An output file could not be written.
#[derive(Debug)]
pub struct OutputError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot write {}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for OutputError {}

/// Creates `dir` (and parents).
///
/// # Errors
/// The directory cannot be created.
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError { path: dir.to_path_buf(), source })
}

struct CsvFile {
    path: PathBuf,
    out: BufWriter<File>,
}

impl CsvFile {
    fn create(path: PathBuf, header: &str) -> Result<Self, OutputError> {
        let file = File::create(&path).map_err(|source| OutputError { path: path.clone(), source })?;
        let mut f = CsvFile { path, out: BufWriter::with_capacity(1 << 16, file) };
        f.line(format_args!("{header}"))?;
        Ok(f)
    }

    fn line(&mut self, args: fmt::Arguments<'_>) -> Result<(), OutputError> {
        self.out
            .write_fmt(args)
            .and_then(|()| self.out.write_all(b"\n"))
            .map_err(|source| OutputError { path: self.path.clone(), source })
    }

    fn flush(&mut self) -> Result<(), OutputError> {
        self.out.flush().map_err(|source| OutputError { path: self.path.clone(), source })
    }
}

/// Formats one metrics row as in `metrics.csv`.
pub fn metrics_line(step: u64, t: f64, m: &SwarmMetrics) -> String {
    format!(
        "{step},{t},{},{},{},{},{},{}",
        m.true_position_error,
        m.estimated_position_error,
        m.lyapunov,
        m.parameter_error,
        m.disagreement,
        m.cost
    )
}

/// Records a run: the CSV files on disk as it goes, the metric rows and decimated paths in memory
/// for the summary and the figures.
pub struct Recorder {
    trajectory: CsvFile,
    metrics: CsvFile,
    output_every: u64,
    last_step: u64,
    path_every: u64,
    rows: Vec<MetricsRow>,
    paths: Vec<Vec<Point>>,
    line: String,
}

/// At most about this many points per robot path are kept for the trajectory figure.
const PATH_POINTS: u64 = 2000;

impl Recorder {
    /// Opens `trajectory.csv` and `metrics.csv` in `dir` for a run of `robots` robots, `m` basis
    /// functions and `last_step` steps, writing every `output_every`-th step and the last.
    ///
    /// # Errors
    /// A file cannot be created.
    pub fn create(
        dir: &Path,
        robots: usize,
        m: usize,
        last_step: u64,
        output_every: u64,
    ) -> Result<Self, OutputError> {
        create_dir(dir)?;
        Ok(Recorder {
            trajectory: CsvFile::create(dir.join("trajectory.csv"), &trajectory_header(m))?,
            metrics: CsvFile::create(dir.join("metrics.csv"), METRICS_HEADER)?,
            output_every: output_every.max(1),
            last_step,
            path_every: (last_step / PATH_POINTS).max(1),
            rows: Vec::new(),
            paths: vec![Vec::new(); robots],
            line: String::new(),
        })
    }

    /// Records one step (if it falls on the output cadence).
    ///
    /// # Errors
    /// A write fails.
    pub fn record(&mut self, s: &Snapshot<'_>) -> Result<(), OutputError> {
        self.record_states(s.step, s.t, None, s.states, &s.metrics)
    }

    /// Records one step of the robots `ids` (all robots, in order, when `None`) with `states`.
    ///
    /// # Errors
    /// A write fails.
    pub fn record_states(
        &mut self,
        step: u64,
        t: f64,
        ids: Option<&[u32]>,
        states: &[RobotState],
        metrics: &SwarmMetrics,
    ) -> Result<(), OutputError> {
        let id_of = |i: usize| ids.map_or(i as u32, |ids| ids[i]);
        let last = step == self.last_step;
        if step % self.path_every == 0 || last {
            for (i, st) in states.iter().enumerate() {
                if let Some(path) = self.paths.get_mut(id_of(i) as usize) {
                    path.push(st.position);
                }
            }
        }
        if step % self.output_every != 0 && !last {
            return Ok(());
        }
        self.rows.push(MetricsRow { step, t, metrics: *metrics });
        self.metrics.line(format_args!("{}", metrics_line(step, t, metrics)))?;
        use fmt::Write as _;
        for (i, st) in states.iter().enumerate() {
            self.line.clear();
            let _ = write!(self.line, "{step},{t},{},{},{}", id_of(i), st.position.x, st.position.y);
            for a in st.estimate.as_slice() {
                let _ = write!(self.line, ",{a}");
            }
            self.trajectory.line(format_args!("{}", self.line))?;
        }
        if last {
            self.flush()?;
        }
        Ok(())
    }

    /// Flushes both CSV files.
    ///
    /// # Errors
    /// A write fails.
    pub fn flush(&mut self) -> Result<(), OutputError> {
        self.trajectory.flush()?;
        self.metrics.flush()
    }

    /// The recorded metric rows.
    pub fn rows(&self) -> &[MetricsRow] {
        &self.rows
    }

    /// Each robot's (decimated) path.
    pub fn paths(&self) -> &[Vec<Point>] {
        &self.paths
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Keep what was recorded even when the run ends early.
        let _ = self.flush();
    }
}

/// Writes `value` as pretty JSON to `path`.
///
/// # Errors
/// The file cannot be written.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(value).expect("a JSON value serialises");
    std::fs::write(path, text + "\n").map_err(|source| OutputError { path: path.to_path_buf(), source })
}

/// The metrics as a JSON object with the CSV column names.
pub fn metrics_json(m: &SwarmMetrics) -> serde_json::Value {
    serde_json::json!({
        "true_pos_err": m.true_position_error,
        "est_pos_err": m.estimated_position_error,
        "lyapunov": m.lyapunov,
        "param_err": m.parameter_error,
        "disagreement": m.disagreement,
        "cost_h": m.cost,
    })
}
