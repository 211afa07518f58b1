//! The run specification the launcher writes for its children (`run.json` in the run's process
//! folder): the scenario with every override applied, the timing mode and the iceoryx2 prefix.

use crate::rt::RtSettings;
use crate::scenario::{Overrides, Scenario, ScenarioError, ScenarioFile};
use crate::transport::RunPrefix;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How the robots keep time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Step k+1 of every robot is computed from the states of step k and the graph of epoch k:
    /// the same bits as `covey simulate`.
    Lockstep,
    /// Every robot runs a periodic loop at `rate_hz` on absolute deadlines with the newest data
    /// it has.
    Realtime,
}

/// Everything a child process needs to join a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSpec {
    pub scenario: ScenarioFile,
    pub mode: Mode,
    /// The loop rate of realtime robots (and the controller's dt = 1 / rate_hz).
    pub rate_hz: f64,
    /// How often realtime discovery republishes the graph.
    pub discovery_rate_hz: f64,
    pub prefix: String,
    /// Where the processes write their records and counters.
    pub dir: PathBuf,
    /// Real-time settings of each role (`covey rehearse` sets them from its manifest).
    #[serde(default)]
    pub settings: RoleSettings,
    /// A realtime robot that overruns its deadline this many periods in a row is flagged by its
    /// watchdog (0: never).
    #[serde(default = "default_watchdog")]
    pub watchdog_overruns: u64,
    /// How long a process may take to reach the oracle and discovery at start-up before it
    /// gives up with an error.
    #[serde(default = "default_connect_timeout")]
    pub connect_timeout_s: f64,
    /// Restarted processes (by the supervisor) resume from their own record instead of the
    /// scenario's initial state.
    #[serde(default)]
    pub resume: bool,
}

/// Real-time settings per role.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoleSettings {
    #[serde(default)]
    pub robot: RtSettings,
    #[serde(default)]
    pub oracle: RtSettings,
    #[serde(default)]
    pub discovery: RtSettings,
}

fn default_watchdog() -> u64 {
    10
}

fn default_connect_timeout() -> f64 {
    20.0
}

impl RunSpec {
    /// The validated scenario of the run. In realtime mode dt is the loop period.
    ///
    /// # Errors
    /// An invalid scenario (the launcher validated it, so only a tampered file).
    pub fn scenario(&self) -> Result<Scenario, ScenarioError> {
        let mut file = self.scenario.clone();
        if self.mode == Mode::Realtime {
            file.time.dt = 1.0 / self.rate_hz;
        }
        Scenario::new(file, Overrides::default())
    }

    pub fn prefix(&self) -> RunPrefix {
        RunPrefix::parse(&self.prefix).expect("the launcher writes a valid prefix")
    }

    /// The file a spec is saved to in a run's process folder.
    pub fn path_in(dir: &Path) -> PathBuf {
        dir.join("run.json")
    }

    /// # Errors
    /// The file cannot be written.
    pub fn save(&self) -> std::io::Result<PathBuf> {
        let path = Self::path_in(&self.dir);
        std::fs::write(&path, serde_json::to_string_pretty(self).expect("a spec serialises"))?;
        Ok(path)
    }

    /// # Errors
    /// The file is missing or malformed.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{} is not a run spec: {e}", path.display()))
    }

    /// Robot `id`'s trajectory record.
    pub fn robot_record(&self, id: u32) -> PathBuf {
        self.dir.join(format!("robot-{id}.csv"))
    }

    /// A process's counters (`robot-3`, `oracle`, `discovery`).
    pub fn counters_path(&self, process: &str) -> PathBuf {
        self.dir.join(format!("{process}.json"))
    }
}

impl RunSpec {
    /// The file whose existence tells the launcher that `process` has its ports open.
    pub fn ready_path(&self, process: &str) -> PathBuf {
        self.dir.join(format!("{process}.ready"))
    }

    /// A child's side of the start-up handshake: marks `process` ready, then waits for the
    /// launcher's `go <start_ns>` line on stdin and returns the common start time
    /// (CLOCK_MONOTONIC, ns).
    ///
    /// # Errors
    /// The ready file cannot be written, or stdin closes or carries something else.
    pub fn handshake(&self, process: &str) -> Result<u64, String> {
        use std::io::BufRead;
        std::fs::write(self.ready_path(process), b"ready\n")
            .map_err(|e| format!("cannot mark {process} ready: {e}"))?;
        let mut line = String::new();
        let read =
            std::io::stdin().lock().read_line(&mut line).map_err(|e| format!("cannot read stdin: {e}"))?;
        if read == 0 {
            return Err("the launcher closed stdin before `go`".into());
        }
        let mut words = line.split_whitespace();
        match (words.next(), words.next().map(str::parse::<u64>)) {
            (Some("go"), Some(Ok(start))) => Ok(start),
            _ => Err(format!("expected `go <start_ns>`, got `{}`", line.trim())),
        }
    }
}
