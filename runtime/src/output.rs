//! Writing a run's results: `trajectory.csv` and `metrics.csv` as the run goes (so nothing
//! recorded is lost if it stops), then `summary.json` and the figures.
//!
//! Every CSV row is a serde struct written by the `csv` crate, its numbers as
//! [`Num`] writes them (Rust's `{}`: the bytes these files have always had, which the
//! lockstep-equals-simulator tests compare); every JSON document is a `Serialize` struct.

use crate::history::MetricsRow;
use crate::simulate::Snapshot;
use covey_core::{Point, RobotState, SwarmMetrics};
use covey_node::csv_text::{header_with_estimate, Num, Nums};
use serde::{Deserialize, Serialize, Serializer};
use std::fs::File;
use std::path::{Path, PathBuf};

/// The columns of `metrics.csv`: the fields of [`MetricsLine`].
pub const METRICS_COLUMNS: [&str; 8] =
    ["step", "t", "true_pos_err", "est_pos_err", "lyapunov", "param_err", "disagreement", "cost_h"];

/// The columns of `trajectory.csv` before the estimate: the fields of [`TrajectoryLine`].
pub const TRAJECTORY_COLUMNS: [&str; 5] = ["step", "t", "robot", "x", "y"];

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsLine {
    pub step: u64,
    pub t: Num,
    pub true_pos_err: Num,
    pub est_pos_err: Num,
    pub lyapunov: Num,
    pub param_err: Num,
    pub disagreement: Num,
    pub cost_h: Num,
}

impl MetricsLine {
    pub fn new(step: u64, t: f64, m: &SwarmMetrics) -> Self {
        MetricsLine {
            step,
            t: Num(t),
            true_pos_err: Num(m.true_position_error),
            est_pos_err: Num(m.estimated_position_error),
            lyapunov: Num(m.lyapunov),
            param_err: Num(m.parameter_error),
            disagreement: Num(m.disagreement),
            cost_h: Num(m.cost),
        }
    }
}

/// One row of `trajectory.csv`: a robot's state at a step, the estimate in `a0,...`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct TrajectoryLine<'a> {
    pub step: u64,
    pub t: Num,
    pub robot: u32,
    pub x: Num,
    pub y: Num,
    pub a: Nums<'a>,
}

/// An output file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {source}", .path.display())]
pub struct OutputError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

impl OutputError {
    fn from_csv(path: &Path, e: csv::Error) -> Self {
        OutputError { path: path.to_path_buf(), source: e.into() }
    }
}

/// Creates `dir` (and parents).
///
/// # Errors
/// The directory cannot be created.
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError { path: dir.to_path_buf(), source })
}

/// A CSV file written row by row, its header first.
struct CsvFile {
    path: PathBuf,
    out: csv::Writer<File>,
}

impl CsvFile {
    fn create<H: AsRef<[u8]>>(path: PathBuf, header: &[H]) -> Result<Self, OutputError> {
        let file = File::create(&path).map_err(|source| OutputError { path: path.clone(), source })?;
        // The header is written here, not taken from the first row, so a run stopped before its
        // first row still leaves it; the rows' fields are the header's columns (tested).
        let out = csv::WriterBuilder::new().has_headers(false).buffer_capacity(1 << 16).from_writer(file);
        let mut f = CsvFile { path, out };
        f.out.write_record(header).map_err(|e| OutputError::from_csv(&f.path, e))?;
        Ok(f)
    }

    fn row(&mut self, row: impl Serialize) -> Result<(), OutputError> {
        self.out.serialize(row).map_err(|e| OutputError::from_csv(&self.path, e))
    }

    fn flush(&mut self) -> Result<(), OutputError> {
        self.out.flush().map_err(|source| OutputError { path: self.path.clone(), source })
    }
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
            trajectory: CsvFile::create(
                dir.join("trajectory.csv"),
                &header_with_estimate(&TRAJECTORY_COLUMNS, m),
            )?,
            metrics: CsvFile::create(dir.join("metrics.csv"), &METRICS_COLUMNS)?,
            output_every: output_every.max(1),
            last_step,
            path_every: (last_step / PATH_POINTS).max(1),
            rows: Vec::new(),
            paths: vec![Vec::new(); robots],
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
        self.metrics.row(MetricsLine::new(step, t, metrics))?;
        for (i, st) in states.iter().enumerate() {
            self.trajectory.row(TrajectoryLine {
                step,
                t: Num(t),
                robot: id_of(i),
                x: Num(st.position.x),
                y: Num(st.position.y),
                a: Nums(st.estimate.as_slice()),
            })?;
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

/// Writes `value` as pretty JSON, and a newline, to `path`.
///
/// # Errors
/// The file cannot be written.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), OutputError> {
    let error = |source| OutputError { path: path.to_path_buf(), source };
    let text = serde_json::to_string_pretty(value).map_err(|e| error(e.into()))?;
    std::fs::write(path, text + "\n").map_err(error)
}

/// The metrics in a JSON document, named as the CSV columns. Fields in alphabetical order: the
/// order the summaries have always had (serde_json, without `preserve_order`, sorts the keys of
/// the `json!` documents they were built as), which no document fixes otherwise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MetricsJson {
    pub cost_h: f64,
    pub disagreement: f64,
    pub est_pos_err: f64,
    pub lyapunov: f64,
    pub param_err: f64,
    pub true_pos_err: f64,
}

impl From<&SwarmMetrics> for MetricsJson {
    fn from(m: &SwarmMetrics) -> Self {
        MetricsJson {
            cost_h: m.cost,
            disagreement: m.disagreement,
            est_pos_err: m.estimated_position_error,
            lyapunov: m.lyapunov,
            param_err: m.parameter_error,
            true_pos_err: m.true_position_error,
        }
    }
}

/// Serialises a value of another crate's type with its object keys sorted at every level, as
/// the summaries have always had them (`#[serde(serialize_with = "sorted_keys")]`): its own
/// declaration order is its own file's (e.g. `processes/robot-0.json`), not the summary's.
///
/// # Errors
/// The value cannot be represented in JSON.
pub fn sorted_keys<T: Serialize, S: Serializer>(value: &T, s: S) -> Result<S::Ok, S::Error> {
    serde_json::to_value(value).map_err(serde::ser::Error::custom)?.serialize(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_core::ParamVector;

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("covey-output-{}-{name}", std::process::id()))
    }

    fn metrics(v: f64) -> SwarmMetrics {
        SwarmMetrics {
            true_position_error: v,
            estimated_position_error: 2.0 * v,
            lyapunov: 1e21 * v,
            parameter_error: 1e-7,
            disagreement: -0.0,
            cost: v / 3.0,
        }
    }

    fn state(x: f64, a: &[f64]) -> RobotState {
        RobotState { position: Point::new(x, 1.0), estimate: ParamVector::from_slice(a) }
    }

    /// The row as the files have always been written: `{}` of every field.
    fn display_row(fields: &[String]) -> String {
        fields.join(",") + "\n"
    }

    #[test]
    fn the_files_are_written_as_display_writes_numbers_and_read_back_to_the_same_values() {
        let dir = scratch("round-trip");
        let states = [state(0.1, &[1.0, 0.30000000000000004]), state(5e-324, &[1e21, -2.5])];
        let mut r = Recorder::create(&dir, 3, 2, 4, 2).unwrap();
        for step in 0..=4 {
            let t = step as f64 * 0.01;
            r.record_states(step, t, Some(&[2, 0]), &states, &metrics(t)).unwrap();
        }
        drop(r);

        let mut want_metrics = display_row(&METRICS_COLUMNS.map(String::from));
        let mut want_trajectory = display_row(&header_with_estimate(&TRAJECTORY_COLUMNS, 2));
        for step in [0u64, 2, 4] {
            let t = step as f64 * 0.01;
            let m = metrics(t);
            let v = [t, m.true_position_error, m.estimated_position_error, m.lyapunov];
            let w = [m.parameter_error, m.disagreement, m.cost];
            let nums = v.iter().chain(&w).map(|x| x.to_string());
            want_metrics += &display_row(&std::iter::once(step.to_string()).chain(nums).collect::<Vec<_>>());
            for (id, s) in [2, 0].iter().zip(&states) {
                let (p, a) = (s.position, s.estimate.as_slice());
                let f = [step.to_string(), t.to_string(), id.to_string(), p.x.to_string(), p.y.to_string()];
                want_trajectory +=
                    &display_row(&[&f[..], &a.iter().map(f64::to_string).collect::<Vec<_>>()].concat());
            }
        }
        let metrics_text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        assert_eq!(metrics_text, want_metrics);
        assert_eq!(std::fs::read_to_string(dir.join("trajectory.csv")).unwrap(), want_trajectory);
        assert!(want_trajectory.contains(",1000000000000000000000,") && !want_trajectory.contains("e-"));

        // csv reads the rows back to the same numbers, bit for bit.
        let mut rd = csv::Reader::from_reader(metrics_text.as_bytes());
        let back: Vec<MetricsLine> = rd.deserialize().collect::<Result<_, _>>().unwrap();
        let sent: Vec<MetricsLine> = [0u64, 2, 4]
            .iter()
            .map(|&k| MetricsLine::new(k, k as f64 * 0.01, &metrics(k as f64 * 0.01)))
            .collect();
        assert_eq!(format!("{back:?}"), format!("{sent:?}"), "-0.0 and all other bits kept");
        let mut rd = csv::ReaderBuilder::new().from_path(dir.join("trajectory.csv")).unwrap();
        let rows: Vec<(u64, f64, u32, f64, f64, Vec<f64>)> =
            rd.records().map(|r| r.unwrap().deserialize(None).unwrap()).collect();
        assert_eq!(rows.len(), 6);
        assert_eq!(rows[1], (0, 0.0, 0, 5e-324, 1.0, vec![1e21, -2.5]));
        assert_eq!(rows[5].5, vec![1e21, -2.5]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_headers_are_the_rows_fields_in_order() {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(MetricsLine::new(1, 0.5, &metrics(1.0))).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(METRICS_COLUMNS.join(",").as_str()));
        assert_eq!(
            METRICS_COLUMNS.join(","),
            "step,t,true_pos_err,est_pos_err,lyapunov,param_err,disagreement,cost_h"
        );
        let line =
            TrajectoryLine { step: 1, t: Num(0.5), robot: 2, x: Num(0.25), y: Num(1.0), a: Nums(&[0.1]) };
        assert_eq!(
            serde_json::to_string(&line).unwrap(),
            r#"{"step":1,"t":"0.5","robot":2,"x":"0.25","y":"1","a":["0.1"]}"#,
            "the fields are TRAJECTORY_COLUMNS and then the estimate"
        );
    }

    #[test]
    fn the_metrics_document_keeps_the_summaries_alphabetical_order() {
        let text = serde_json::to_string(&MetricsJson::from(&metrics(1.0))).unwrap();
        let keys: Vec<&str> = text.split('"').skip(1).step_by(2).collect();
        assert_eq!(keys, ["cost_h", "disagreement", "est_pos_err", "lyapunov", "param_err", "true_pos_err"]);
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(keys, sorted);
    }

    #[test]
    fn sorted_keys_sorts_another_types_fields() {
        #[derive(Serialize)]
        struct Foreign {
            zeta: u8,
            alpha: [u8; 1],
        }
        #[derive(Serialize)]
        struct Doc {
            #[serde(serialize_with = "sorted_keys")]
            inner: Foreign,
        }
        let text = serde_json::to_string(&Doc { inner: Foreign { zeta: 1, alpha: [2] } }).unwrap();
        assert_eq!(text, r#"{"inner":{"alpha":[2],"zeta":1}}"#);
    }

    #[test]
    fn an_unwritable_file_is_an_error_that_names_it() {
        let dir = scratch("unwritable");
        create_dir(&dir).unwrap();
        let path = dir.join("no-such-folder").join("summary.json");
        let e = write_json(&path, &MetricsJson::from(&metrics(1.0))).unwrap_err();
        assert!(e.to_string().starts_with(&format!("cannot write {}: ", path.display())), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
