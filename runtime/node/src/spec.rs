//! The run specification the launcher writes for its children (`run.json` in the run's process
//! folder): the scenario with every override applied, the timing mode, the loop [`Period`] and
//! the iceoryx2 prefix.

use crate::hosts::{Host, HostPlan};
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
    /// Every robot runs a periodic loop at the run's rate on absolute deadlines with the newest
    /// data it has.
    Realtime,
}

/// Everything a child process needs to join a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSpec {
    pub scenario: ScenarioFile,
    pub mode: Mode,
    /// The loop period of realtime robots and of realtime discovery's republishing (and the
    /// controller's dt). Written as the rate, `rate_hz`.
    #[serde(rename = "rate_hz")]
    pub rate: Period,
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
    /// Across hosts: the run's host plan (absent: one host runs every robot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hosts: Option<HostPlan>,
    /// Across hosts: the host this spec is for (its prefix and folder are this host's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<u32>,
}

/// A loop's period, made from its rate: the one form of a run's rate, and the one place where a
/// rate becomes nanoseconds. Serialised as the rate in Hz.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Period {
    hz: f64,
}

/// Why a number is not a loop rate.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("the loop rate must be positive and finite with a period of at least 1 ns, got {hz} Hz")]
pub struct RateError {
    pub hz: f64,
}

impl Period {
    /// The highest rate: a period of 1 ns.
    pub const MAX_HZ: f64 = 1e9;

    /// The period of a loop at `hz`.
    ///
    /// # Errors
    /// `hz` is not finite, not positive, or above [`Period::MAX_HZ`].
    pub fn from_hz(hz: f64) -> Result<Period, RateError> {
        if hz.is_finite() && hz > 0.0 && hz <= Self::MAX_HZ {
            Ok(Period { hz })
        } else {
            Err(RateError { hz })
        }
    }

    /// The rate, in Hz.
    pub fn hz(self) -> f64 {
        self.hz
    }

    /// The period in seconds, `1 / hz` unrounded: a realtime run's dt.
    pub fn seconds(self) -> f64 {
        1.0 / self.hz
    }

    /// The period in nanoseconds, rounded to the nearest (at least 1): what the loops sleep by.
    pub fn ns(self) -> u64 {
        (1e9 / self.hz).round() as u64
    }
}

impl TryFrom<f64> for Period {
    type Error = RateError;
    fn try_from(hz: f64) -> Result<Self, RateError> {
        Period::from_hz(hz)
    }
}

impl From<Period> for f64 {
    fn from(p: Period) -> f64 {
        p.hz
    }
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
    /// Across hosts, each host's bridge (its loop and Zenoh's threads).
    #[serde(default)]
    pub bridge: RtSettings,
    /// The recorder's receiving loop; None: one SCHED_FIFO level above the robots.
    #[serde(default)]
    pub recorder: Option<RtSettings>,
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
            file.time.dt = self.rate.seconds();
        }
        Scenario::new(file, Overrides::default())
    }

    pub fn prefix(&self) -> RunPrefix {
        RunPrefix::parse(&self.prefix).expect("the launcher writes a valid prefix")
    }

    /// Across hosts: this spec's host in the plan (None: a one-host run).
    pub fn this_host(&self) -> Option<&Host> {
        self.hosts.as_ref()?.hosts.get(self.host? as usize)
    }

    /// Whether this host runs robot `id` (every robot, in a one-host run).
    pub fn is_local(&self, id: u32) -> bool {
        self.this_host().is_none_or(|h| h.robots.binary_search(&id).is_ok())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_period_is_its_rate_rounded_to_the_nanosecond() {
        let p = Period::from_hz(100.0).unwrap();
        assert_eq!((p.hz(), p.ns(), p.seconds()), (100.0, 10_000_000, 0.01));
        // 1e9 / 30 = 33 333 333.33...: the nearest nanosecond, while dt stays unrounded.
        let p = Period::from_hz(30.0).unwrap();
        assert_eq!(p.ns(), 33_333_333);
        assert_eq!(p.seconds(), 1.0 / 30.0);
        assert_eq!(Period::from_hz(3.0).unwrap().ns(), 333_333_333);
        assert_eq!(Period::from_hz(1.5e9 / 2.0).unwrap().ns(), 1);
        assert_eq!(Period::from_hz(Period::MAX_HZ).unwrap().ns(), 1);
    }

    #[test]
    fn a_rate_that_is_not_positive_finite_or_is_under_a_nanosecond_is_refused() {
        for hz in [0.0, -0.0, -50.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1.000_001e9] {
            let e = Period::from_hz(hz).unwrap_err();
            assert_eq!(e.hz.to_bits(), hz.to_bits());
            assert!(e.to_string().starts_with("the loop rate must be positive and finite"), "{e}");
        }
        assert_eq!(
            Period::from_hz(0.0).unwrap_err().to_string(),
            "the loop rate must be positive and finite with a period of at least 1 ns, got 0 Hz"
        );
    }

    #[test]
    fn run_json_keeps_the_rate_in_hz_and_refuses_a_bad_one() {
        #[derive(Serialize, Deserialize)]
        struct Doc {
            #[serde(rename = "rate_hz")]
            rate: Period,
        }
        let text = serde_json::to_string(&Doc { rate: Period::from_hz(1.0 / 0.01).unwrap() }).unwrap();
        assert_eq!(text, r#"{"rate_hz":100.0}"#);
        let back: Doc = serde_json::from_str(r#"{"rate_hz":33.5}"#).unwrap();
        assert_eq!(back.rate, Period::from_hz(33.5).unwrap());
        let e = serde_json::from_str::<Doc>(r#"{"rate_hz":0.0}"#).err().unwrap();
        assert!(e.to_string().contains("the loop rate must be positive"), "{e}");
    }
}
