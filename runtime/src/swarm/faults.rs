//! Fault plans: which processes to kill, freeze or restart, and when. A plan is a TOML file (or
//! the equivalent command-line flags) validated against the run it is for, then expanded into a
//! time-ordered list of actions with a seeded choice of the random robots, so the same plan and
//! seed give the same campaign.
//!
//! ```toml
//! seed = 7
//! [restart]                 # the supervisor's restart policy
//! policy = "on-failure"     # never | on-failure | always
//! delay_s = 1.0             # before the first restart of a process
//! backoff = 2.0             # each further restart of the same process waits this much longer
//! max_delay_s = 30.0
//! max_restarts = 20         # per process; then it stays down
//! [kill_robots]             # SIGKILL random robots spread over a window
//! fraction = 0.1            # of the robots (or `count = 5`)
//! from_s = 5.0
//! to_s = 50.0
//! [[fault]]
//! at_s = 20.0
//! action = "kill"           # kill | stop (SIGSTOP, then SIGCONT after for_s)
//! process = "oracle"        # oracle | discovery | robot-<id> | random-robot
//! ```

use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// When the supervisor restarts a process that exited.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never: a process that exits stays down.
    #[default]
    Never,
    /// When it failed: a non-zero exit status or ended by a signal.
    OnFailure,
    /// Whenever it exits before the run's end.
    Always,
}

impl fmt::Display for RestartPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => "on-failure",
            RestartPolicy::Always => "always",
        })
    }
}

/// The supervisor's restart policy with its backoff.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Restart {
    pub policy: RestartPolicy,
    /// Seconds before the first restart of a process.
    pub delay_s: f64,
    /// Factor by which each further restart of the same process waits longer (>= 1).
    pub backoff: f64,
    /// The longest wait, seconds.
    pub max_delay_s: f64,
    /// Restarts per process; then it stays down.
    pub max_restarts: u32,
}

impl Default for Restart {
    fn default() -> Self {
        Restart {
            policy: RestartPolicy::Never,
            delay_s: 1.0,
            backoff: 2.0,
            max_delay_s: 30.0,
            max_restarts: 20,
        }
    }
}

impl Restart {
    /// The wait before restart number `n` (1 for the first) of one process.
    pub fn delay(&self, n: u32) -> std::time::Duration {
        let s = self.delay_s * self.backoff.powi(n.saturating_sub(1).min(64) as i32);
        std::time::Duration::from_secs_f64(s.min(self.max_delay_s).max(0.0))
    }

    /// Whether an exit (`failed`: non-zero status or a signal) calls for a restart.
    pub fn wants(&self, failed: bool) -> bool {
        match self.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failed,
            RestartPolicy::Always => true,
        }
    }
}

/// What is done to a process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultAction {
    /// SIGKILL.
    Kill,
    /// SIGSTOP, then SIGCONT after `for_s`.
    Stop,
}

/// One fault of a plan file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultEntry {
    /// Seconds after the start of the run.
    pub at_s: f64,
    pub action: FaultAction,
    /// `oracle`, `discovery`, `robot-<id>` or `random-robot`.
    pub process: String,
    /// For `stop`: how long the process stays frozen, seconds.
    #[serde(default)]
    pub for_s: Option<f64>,
}

/// Random robots killed over a window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KillRobots {
    /// Fraction of the robots, 0..=1 (or give `count`).
    #[serde(default)]
    pub fraction: Option<f64>,
    #[serde(default)]
    pub count: Option<usize>,
    /// The window, seconds after the start (default: the middle 80% of the run).
    #[serde(default)]
    pub from_s: Option<f64>,
    #[serde(default)]
    pub to_s: Option<f64>,
}

/// A fault plan as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    /// Seed of the random choices (default 1).
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub restart: Option<Restart>,
    #[serde(default)]
    pub kill_robots: Option<KillRobots>,
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultEntry>,
}

/// Why a plan was refused; Display names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("cannot read the fault plan {path}: {message}")]
    Read { path: String, message: String },
    #[error("the fault plan {path} is not valid: {}", .message.trim().replace('\n', " "))]
    Syntax { path: String, message: String },
    #[error("fault plan: `{field}` {message}")]
    Field { field: String, message: String },
}

fn field(field: impl Into<String>, message: impl Into<String>) -> PlanError {
    PlanError::Field { field: field.into(), message: message.into() }
}

/// One action at one time, as the supervisor carries it out.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScheduledFault {
    /// Nanoseconds after the run's start.
    pub at_ns: u64,
    pub action: FaultAction,
    pub process: String,
    /// For `stop`: nanoseconds frozen.
    pub for_ns: u64,
}

impl FaultPlan {
    /// Reads a plan file.
    ///
    /// # Errors
    /// The file is missing, unreadable or not a plan (syntax, types, unknown keys).
    pub fn load(path: &Path) -> Result<FaultPlan, PlanError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| PlanError::Read { path: shown.clone(), message: e.to_string() })?;
        toml::from_str(&text).map_err(|e| {
            // Where: the line and its text, so the key at fault is named.
            let message = match e.span() {
                Some(span) => {
                    let line = text[..span.start.min(text.len())].matches('\n').count();
                    let source = text.lines().nth(line).unwrap_or("").trim();
                    format!("line {}, `{source}`: {}", line + 1, e.message())
                }
                None => e.message().to_string(),
            };
            PlanError::Syntax { path: shown, message }
        })
    }

    /// The restart policy (never, unless the plan says otherwise).
    pub fn restart(&self) -> Restart {
        self.restart.clone().unwrap_or_default()
    }

    /// Checks the plan against a run of `robots` robots lasting `duration_s`, and expands it into
    /// the time-ordered actions.
    ///
    /// # Errors
    /// A value out of range, an unknown process, or a fault outside the run.
    pub fn schedule(&self, robots: usize, duration_s: f64) -> Result<Vec<ScheduledFault>, PlanError> {
        let r = self.restart();
        if !(r.delay_s.is_finite() && r.delay_s >= 0.0) {
            return Err(field(
                "restart.delay_s",
                format!("must be a non-negative number, got {}", r.delay_s),
            ));
        }
        if !(r.backoff.is_finite() && r.backoff >= 1.0) {
            return Err(field("restart.backoff", format!("must be at least 1, got {}", r.backoff)));
        }
        if !(r.max_delay_s.is_finite() && r.max_delay_s >= r.delay_s) {
            return Err(field(
                "restart.max_delay_s",
                format!("must be at least delay_s, got {}", r.max_delay_s),
            ));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed.unwrap_or(1));
        let mut out = Vec::new();
        let ns = |s: f64| (s * 1e9) as u64;
        if let Some(k) = &self.kill_robots {
            let count = match (k.fraction, k.count) {
                (Some(_), Some(_)) => {
                    return Err(field("kill_robots", "takes either `fraction` or `count`, not both"))
                }
                (Some(f), None) if (0.0..=1.0).contains(&f) => (f * robots as f64).round() as usize,
                (Some(f), None) => {
                    return Err(field("kill_robots.fraction", format!("must be in 0..=1, got {f}")))
                }
                (None, Some(c)) if c <= robots => c,
                (None, Some(c)) => {
                    return Err(field("kill_robots.count", format!("is {c}, more than the {robots} robots")))
                }
                (None, None) => return Err(field("kill_robots", "needs `fraction` or `count`")),
            };
            let from = k.from_s.unwrap_or(0.1 * duration_s);
            let to = k.to_s.unwrap_or(0.9 * duration_s);
            check_time("kill_robots.from_s", from, duration_s)?;
            check_time("kill_robots.to_s", to, duration_s)?;
            if to < from {
                return Err(field("kill_robots.to_s", format!("({to}) is before from_s ({from})")));
            }
            let mut ids: Vec<usize> = (0..robots).collect();
            for i in 0..count {
                let j = i + (rng.next_u64() % (robots - i) as u64) as usize;
                ids.swap(i, j);
            }
            for (i, &id) in ids[..count].iter().enumerate() {
                // Evenly spread over the window, in a random order of robots.
                let t = if count > 1 { from + (to - from) * i as f64 / (count - 1) as f64 } else { from };
                out.push(ScheduledFault {
                    at_ns: ns(t),
                    action: FaultAction::Kill,
                    process: format!("robot-{id}"),
                    for_ns: 0,
                });
            }
        }
        for (i, f) in self.faults.iter().enumerate() {
            let at = format!("fault[{i}]");
            check_time(&format!("{at}.at_s"), f.at_s, duration_s)?;
            let process = match f.process.as_str() {
                "oracle" | "discovery" => f.process.clone(),
                "random-robot" if robots > 0 => format!("robot-{}", rng.next_u64() % robots as u64),
                other => match other.strip_prefix("robot-").map(str::parse::<usize>) {
                    Some(Ok(id)) if id < robots => other.to_string(),
                    Some(Ok(id)) => {
                        return Err(field(
                            format!("{at}.process"),
                            format!("names robot {id}, but the run has {robots} robots"),
                        ))
                    }
                    _ => {
                        return Err(field(
                            format!("{at}.process"),
                            format!("must be oracle, discovery, robot-<id> or random-robot, got `{other}`"),
                        ))
                    }
                },
            };
            let for_ns = match (f.action, f.for_s) {
                (FaultAction::Stop, Some(s)) if s.is_finite() && s > 0.0 => ns(s),
                (FaultAction::Stop, Some(s)) => {
                    return Err(field(format!("{at}.for_s"), format!("must be a positive number, got {s}")))
                }
                (FaultAction::Stop, None) => {
                    return Err(field(format!("{at}.for_s"), "is needed by a stop (how long frozen)"))
                }
                (FaultAction::Kill, Some(_)) => {
                    return Err(field(format!("{at}.for_s"), "only goes with action = \"stop\""))
                }
                (FaultAction::Kill, None) => 0,
            };
            out.push(ScheduledFault { at_ns: ns(f.at_s), action: f.action, process, for_ns });
        }
        out.sort_by_key(|f| f.at_ns);
        Ok(out)
    }
}

fn check_time(name: &str, t: f64, duration_s: f64) -> Result<(), PlanError> {
    if !(t.is_finite() && t >= 0.0) {
        return Err(field(name, format!("must be a non-negative number of seconds, got {t}")));
    }
    if t >= duration_s {
        return Err(field(name, format!("({t} s) is not within the run ({duration_s} s)")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> FaultPlan {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn backoff_grows_to_its_cap() {
        let r = Restart { delay_s: 0.5, backoff: 2.0, max_delay_s: 3.0, ..Default::default() };
        let s: Vec<f64> = (1..=5).map(|n| r.delay(n).as_secs_f64()).collect();
        assert_eq!(s, vec![0.5, 1.0, 2.0, 3.0, 3.0]);
    }

    #[test]
    fn policies_decide_by_how_a_process_ended() {
        let r = |policy| Restart { policy, ..Default::default() };
        assert!(!r(RestartPolicy::Never).wants(true));
        assert!(r(RestartPolicy::OnFailure).wants(true));
        assert!(!r(RestartPolicy::OnFailure).wants(false));
        assert!(r(RestartPolicy::Always).wants(false));
    }

    #[test]
    fn random_kills_are_distinct_robots_in_the_window_and_seeded() {
        let p = plan("seed = 3\n[kill_robots]\nfraction = 0.1\nfrom_s = 10\nto_s = 50\n");
        let a = p.schedule(100, 60.0).unwrap();
        assert_eq!(a.len(), 10);
        let mut names: Vec<&str> = a.iter().map(|f| f.process.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 10, "distinct robots");
        assert!(a.iter().all(|f| (10_000_000_000..=50_000_000_000).contains(&f.at_ns)));
        assert!(a.windows(2).all(|w| w[0].at_ns <= w[1].at_ns));
        assert_eq!(a, p.schedule(100, 60.0).unwrap(), "same seed, same campaign");
        let other = plan("seed = 4\n[kill_robots]\nfraction = 0.1\nfrom_s = 10\nto_s = 50\n");
        assert_ne!(a, other.schedule(100, 60.0).unwrap());
    }

    #[test]
    fn named_faults_are_checked_against_the_run() {
        let ok = plan("[[fault]]\nat_s = 5\naction = \"stop\"\nprocess = \"robot-2\"\nfor_s = 1.5\n");
        let s = ok.schedule(4, 10.0).unwrap();
        assert_eq!(s[0].for_ns, 1_500_000_000);
        let cases = [
            ("[[fault]]\nat_s = 5\naction = \"kill\"\nprocess = \"robot-9\"\n", "fault[0].process"),
            ("[[fault]]\nat_s = 5\naction = \"kill\"\nprocess = \"robbie\"\n", "fault[0].process"),
            ("[[fault]]\nat_s = 50\naction = \"kill\"\nprocess = \"oracle\"\n", "fault[0].at_s"),
            ("[[fault]]\nat_s = -1\naction = \"kill\"\nprocess = \"oracle\"\n", "fault[0].at_s"),
            ("[[fault]]\nat_s = 1\naction = \"stop\"\nprocess = \"oracle\"\n", "fault[0].for_s"),
            ("[[fault]]\nat_s = 1\naction = \"kill\"\nprocess = \"oracle\"\nfor_s = 2\n", "fault[0].for_s"),
            ("[kill_robots]\nfraction = 1.5\n", "kill_robots.fraction"),
            ("[kill_robots]\ncount = 9\n", "kill_robots.count"),
            ("[kill_robots]\n", "kill_robots"),
            ("[kill_robots]\nfraction = 0.5\nfrom_s = 8\nto_s = 2\n", "kill_robots.to_s"),
            ("[restart]\nbackoff = 0.5\n", "restart.backoff"),
            ("[restart]\ndelay_s = -1\n", "restart.delay_s"),
        ];
        for (text, name) in cases {
            let e = plan(text).schedule(4, 10.0).unwrap_err();
            assert!(matches!(&e, PlanError::Field { field, .. } if field == name), "{text}: {e}");
        }
    }

    #[test]
    fn unknown_keys_and_bad_types_are_syntax_errors() {
        for text in ["colour = 1\n", "[restart]\npolicy = \"sometimes\"\n", "[[fault]]\nat_s = \"x\"\n"] {
            assert!(toml::from_str::<FaultPlan>(text).is_err(), "{text}");
        }
    }
}
