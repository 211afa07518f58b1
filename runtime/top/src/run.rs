//! The run being watched: found by its output folder or its iceoryx2 prefix, and what its folder
//! holds while it goes (the spec, the start time, the beats, the supervisor's log).

use crate::TopError;
use covey_node::heartbeat::{beat_path, Heartbeat};
use covey_node::scenario::Scenario;
use covey_node::transport::RunPrefix;
use covey_node::{procfs, RunSpec};
use serde::Deserialize;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// A run's folder and what it was started with.
#[derive(Debug)]
pub struct Run {
    /// The output folder (the one holding `processes/`).
    pub folder: PathBuf,
    /// `processes/`: the spec, beats, records and logs.
    pub dir: PathBuf,
    pub spec: RunSpec,
    pub scenario: Scenario,
}

impl Run {
    /// The run in `target`: an output folder, its `processes/` folder, or the iceoryx2 prefix of
    /// a run that is going (found through its launcher's children, which name their spec).
    ///
    /// # Errors
    /// Nothing there is a covey run.
    pub fn locate(target: &str) -> Result<Run, TopError> {
        let path = Path::new(target);
        if path.is_dir() {
            return Run::open(path);
        }
        if let Ok(prefix) = RunPrefix::parse(target) {
            return Run::by_prefix(&prefix);
        }
        Err(TopError::NotARun { target: target.to_string(), why: "no such folder".into() })
    }

    /// The run whose output folder (or `processes/` folder) is `path`.
    ///
    /// # Errors
    /// It holds no readable run spec.
    pub fn open(path: &Path) -> Result<Run, TopError> {
        let dir = if path.join("run.json").is_file() { path.to_path_buf() } else { path.join("processes") };
        let not_a_run = |why: String| TopError::NotARun { target: path.display().to_string(), why };
        if !dir.join("run.json").is_file() {
            return Err(not_a_run("it has no processes/run.json".into()));
        }
        let spec = RunSpec::load(&RunSpec::path_in(&dir)).map_err(not_a_run)?;
        let scenario = spec.scenario().map_err(|e| not_a_run(format!("its run spec is invalid: {e}")))?;
        let folder =
            if dir.ends_with("processes") { dir.parent().unwrap_or(&dir).to_path_buf() } else { dir.clone() };
        Ok(Run { folder, dir, spec, scenario })
    }

    fn by_prefix(prefix: &RunPrefix) -> Result<Run, TopError> {
        let not_found =
            |why: &str| TopError::NotARun { target: prefix.as_str().to_string(), why: why.into() };
        let launcher = launcher_pid(prefix.as_str()).ok_or_else(|| not_found("it names no launcher"))?;
        if !procfs::alive(launcher) {
            return Err(not_found("its launcher is not running (give the run's folder)"));
        }
        for child in procfs::children(launcher) {
            let Some(spec) = procfs::cmdline(child).as_deref().and_then(spec_argument) else { continue };
            // A relative spec path is relative to the launcher's folder; from this one it is tried
            // as it stands.
            let Some(dir) = Path::new(&spec).parent() else { continue };
            if let Ok(run) = Run::open(dir) {
                if run.spec.prefix == prefix.as_str() {
                    return Ok(run);
                }
            }
        }
        Err(not_found("no process of its launcher names a run folder reachable from here (give the folder)"))
    }

    /// The processes a run has, in the order the table starts from: the oracle, discovery, then
    /// robots by id.
    pub fn process_names(&self) -> Vec<String> {
        let mut names = vec!["oracle".to_string(), "discovery".to_string()];
        names.extend((0..self.scenario.robots()).map(|i| format!("robot-{i}")));
        names
    }

    /// The newest beat of `process`, if it has written a whole one.
    pub fn beat(&self, process: &str) -> Option<Heartbeat> {
        Heartbeat::read(&beat_path(&self.dir, process))
    }

    /// When the run's ticks started (CLOCK_MONOTONIC, ns), once the launcher said go.
    pub fn start_ns(&self) -> Option<u64> {
        std::fs::read_to_string(self.dir.join("start_ns")).ok()?.trim().parse().ok()
    }

    /// Whether the launcher of the run (named by its prefix) is still running.
    pub fn launcher_alive(&self) -> bool {
        launcher_pid(&self.spec.prefix).is_some_and(procfs::alive)
    }

    /// The run's planned length, seconds of its clock.
    pub fn planned_s(&self) -> f64 {
        self.scenario.steps as f64 * self.spec.rate.seconds()
    }
}

/// `cvy<pid>x<nonce>_`: the launcher's pid.
fn launcher_pid(prefix: &str) -> Option<u32> {
    prefix.strip_prefix(covey_node::transport::PREFIX_STEM)?.split_once('x')?.0.parse().ok()
}

/// The value of `--spec` in a command line whose arguments are each followed by a space.
fn spec_argument(cmdline: &str) -> Option<String> {
    let mut words = cmdline.split(' ');
    words.by_ref().find(|w| *w == "--spec")?;
    words.next().filter(|w| !w.is_empty()).map(str::to_string)
}

/// One line of `supervisor-events.jsonl`, as the supervisor writes it.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
pub struct SupervisorEvent {
    /// CLOCK_MONOTONIC, ns.
    pub at_ns: u64,
    pub process: String,
    pub pid: u32,
    pub incarnation: u32,
    pub kind: String,
    #[serde(default)]
    pub detail: String,
}

/// The supervisor's log, read as it grows: each look reads only what was appended, up to its
/// last whole line.
#[derive(Debug, Default)]
pub struct EventLog {
    offset: u64,
    pub events: Vec<SupervisorEvent>,
}

impl EventLog {
    /// Reads what was appended to `processes/supervisor-events.jsonl` since the last call. A line
    /// that does not parse is skipped (the log is the supervisor's; a reader is not its judge).
    pub fn update(&mut self, dir: &Path) {
        let Ok(mut file) = std::fs::File::open(dir.join("supervisor-events.jsonl")) else { return };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return;
        }
        let mut text = String::new();
        if file.read_to_string(&mut text).is_err() {
            return;
        }
        let whole = text.rfind('\n').map_or(0, |i| i + 1);
        self.offset += whole as u64;
        self.events.extend(text[..whole].lines().filter_map(|l| serde_json::from_str(l).ok()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spec_argument_is_found_in_a_command_line() {
        let cmd = "/x/covey robot --spec out/processes/run.json --id 3 ";
        assert_eq!(spec_argument(cmd).as_deref(), Some("out/processes/run.json"));
        assert_eq!(spec_argument("/x/covey oracle --spec "), None);
        assert_eq!(spec_argument("/x/covey run --preset p "), None);
        assert_eq!(launcher_pid("cvy4242x0000abcd_"), Some(4242));
        assert_eq!(launcher_pid("iox2_"), None);
    }

    #[test]
    fn a_folder_without_a_run_spec_is_not_a_run() {
        let dir = std::env::temp_dir().join(format!("covey-top-norun-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let err = Run::open(&dir).unwrap_err().to_string();
        assert!(err.contains("is not a covey run") && err.contains("processes/run.json"), "{err}");
        std::fs::write(dir.join("run.json"), "{}").unwrap();
        let err = Run::open(&dir).unwrap_err().to_string();
        assert!(err.contains("not a run spec"), "{err}");
        let missing = Run::locate(&dir.join("nowhere").display().to_string()).unwrap_err().to_string();
        assert!(missing.contains("no such folder"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_event_log_reads_appended_whole_lines_only() {
        let dir = std::env::temp_dir().join(format!("covey-top-events-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("supervisor-events.jsonl");
        let line = |pid: u32, kind: &str| {
            format!(
                r#"{{"at_ns":5,"process":"robot-1","pid":{pid},"incarnation":1,"kind":"{kind}","detail":""}}"#
            )
        };
        std::fs::write(&path, format!("{}\nnot json\n{}", line(10, "exit"), &line(11, "restart")[..20]))
            .unwrap();
        let mut log = EventLog::default();
        log.update(&dir);
        assert_eq!(log.events.len(), 1, "the torn last line waits");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.truncate(text.rfind('\n').unwrap() + 1);
        std::fs::write(&path, format!("{text}{}\n", line(11, "restart"))).unwrap();
        log.update(&dir);
        let kinds: Vec<_> = log.events.iter().map(|e| (e.pid, e.kind.as_str())).collect();
        assert_eq!(kinds, [(10, "exit"), (11, "restart")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
