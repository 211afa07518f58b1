//! The swarms the bench starts with `covey run`: the realtime load the cases run under, and the
//! lockstep swarms whose tick rate is measured.

use crate::children::end_child;
use crate::env::Env;
use crate::error::BenchError;
use covey_node::counters::NanosHistogram;
use covey_node::counters::ProcessCounters;
use covey_node::transport::RunPrefix;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A realtime swarm running in the background.
pub struct Load {
    pub robots: usize,
    pub rate_hz: f64,
    pub prefix: RunPrefix,
    pub connected_s: f64,
    out: PathBuf,
    child: Child,
}

/// What the load's own robots counted, gathered after it stopped.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LoadFacts {
    pub robots: usize,
    /// The load run's iceoryx2 prefix.
    pub prefix: String,
    pub rate_hz: f64,
    pub connected_s: f64,
    pub robot_ticks: u64,
    pub deadline_misses: u64,
    pub ticks_skipped: u64,
    /// Median over robots of each robot's p50 / p99 wake-up lateness, and the worst maximum.
    pub wake_lateness_p50_median_ns: u64,
    pub wake_lateness_p99_median_ns: u64,
    pub wake_lateness_max_ns: u64,
    /// Median over robots of each robot's p50 / p99 data age.
    pub data_age_p50_median_ns: u64,
    pub data_age_p99_median_ns: u64,
}

fn covey_run(env: &Env, args: &[String], log: &Path) -> Result<Child, BenchError> {
    let stderr = std::fs::File::create(log).map_err(BenchError::output(log))?;
    Command::new(&env.exe)
        .arg("run")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .map_err(|source| BenchError::Spawn { what: "covey run".into(), source })
}

fn tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message").to_string()
}

impl Load {
    /// Starts `covey run --mode realtime` with `robots` robots at `rate_hz` and waits until every
    /// process is connected and the loops have begun.
    ///
    /// # Errors
    /// It could not start, exited, or was not connected in time.
    pub fn start(env: &Env, robots: usize, rate_hz: f64) -> Result<Load, BenchError> {
        let out = env.sock_dir.join(format!("load-{robots}"));
        std::fs::create_dir_all(&out).map_err(BenchError::output(&out))?;
        let log = out.join("covey-run.log");
        let args: Vec<String> = [
            "--mode",
            "realtime",
            "--preset",
            "paper-consensus",
            "--robots",
            &robots.to_string(),
            "--rate-hz",
            &rate_hz.to_string(),
            "--duration",
            "3600",
            "--out",
            &out.display().to_string(),
            "--quiet",
            "--no-figures",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let started = Instant::now();
        let child = covey_run(env, &args, &log)?;
        let mut load = Load { robots, rate_hz, prefix: RunPrefix::generate(), connected_s: 0.0, out, child };
        let limit = Duration::from_secs(40) + Duration::from_millis(200 * robots as u64);
        let dir = load.out.join("processes");
        let prefix = loop {
            env.check()?;
            if let Ok(spec) = covey_node::RunSpec::load(&dir.join("run.json")) {
                break RunPrefix::parse(&spec.prefix).map_err(BenchError::Load)?;
            }
            load.wait_step(started, limit, &log)?;
        };
        load.prefix = prefix;
        loop {
            env.check()?;
            let ready = std::fs::read_dir(&dir)
                .map(|d| {
                    d.filter_map(Result::ok)
                        .filter(|e| e.file_name().to_string_lossy().ends_with(".ready"))
                        .count()
                })
                .unwrap_or(0);
            if ready >= robots + 2 {
                break;
            }
            load.wait_step(started, limit, &log)?;
        }
        load.connected_s = started.elapsed().as_secs_f64();
        // The launcher starts every loop 50 ms after the last ready file; let them settle.
        std::thread::sleep(Duration::from_millis(500));
        if let Ok(Some(status)) = load.child.try_wait() {
            return Err(BenchError::Load(format!("covey run exited ({status}): {}", tail(&log))));
        }
        Ok(load)
    }

    fn wait_step(&mut self, started: Instant, limit: Duration, log: &Path) -> Result<(), BenchError> {
        if let Ok(Some(status)) = self.child.try_wait() {
            return Err(BenchError::Load(format!("covey run exited ({status}): {}", tail(log))));
        }
        if started.elapsed() > limit {
            return Err(BenchError::Load(format!(
                "{} robots were not connected after {:.0} s",
                self.robots,
                limit.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(50));
        Ok(())
    }

    /// Stops the swarm (SIGTERM to the launcher, by its PID), waits for its teardown and reads
    /// what its robots counted.
    pub fn stop(mut self) -> LoadFacts {
        end_child(&mut self.child, Duration::from_secs(120));
        let mut facts = LoadFacts {
            robots: self.robots,
            prefix: self.prefix.as_str().to_string(),
            rate_hz: self.rate_hz,
            connected_s: self.connected_s,
            ..Default::default()
        };
        let dir = self.out.join("processes");
        let mut counters = Vec::new();
        for id in 0..self.robots {
            let path = dir.join(format!("robot-{id}.json"));
            if let Ok(text) = std::fs::read_to_string(&path) {
                if let Ok(c) = serde_json::from_str::<ProcessCounters>(&text) {
                    counters.push(c);
                }
            }
        }
        let median = |f: fn(&ProcessCounters) -> u64| {
            let mut h = NanosHistogram::default();
            for c in &counters {
                h.record(f(c));
            }
            if h.is_empty() {
                0
            } else {
                h.quantile(0.5)
            }
        };
        facts.robot_ticks = counters.iter().map(|c| c.steps).sum();
        facts.deadline_misses = counters.iter().map(|c| c.deadline_misses).sum();
        facts.ticks_skipped = counters.iter().map(|c| c.ticks_skipped).sum();
        facts.wake_lateness_p50_median_ns = median(|c| c.wake_lateness.p50_ns);
        facts.wake_lateness_p99_median_ns = median(|c| c.wake_lateness.p99_ns);
        facts.wake_lateness_max_ns = counters.iter().map(|c| c.wake_lateness.max_ns).max().unwrap_or(0);
        facts.data_age_p50_median_ns = median(|c| c.data_age.p50_ns);
        facts.data_age_p99_median_ns = median(|c| c.data_age.p99_ns);
        let _ = std::fs::remove_dir_all(&self.out);
        facts
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        end_child(&mut self.child, Duration::from_secs(60));
    }
}

/// A lockstep run's tick rate.
#[derive(Clone, Copy, Debug)]
pub struct TickRate {
    pub robots: usize,
    pub steps: u64,
    pub ticks_per_s: f64,
}

/// What the bench reads of a run's `summary.json` (a field it lacks reads as 0).
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct RunSummary {
    steps: u64,
    steps_per_second: f64,
}

/// Runs `covey run --mode lockstep` with `robots` robots for `seconds` of simulated time and reads
/// its steps per second (robot steps over the wall time after connection) from `summary.json`.
///
/// # Errors
/// The run failed or its summary is missing.
pub fn lockstep(env: &Env, robots: usize, seconds: f64) -> Result<TickRate, BenchError> {
    let out = env.sock_dir.join(format!("lockstep-{robots}"));
    std::fs::create_dir_all(&out).map_err(BenchError::output(&out))?;
    let log = out.join("covey-run.log");
    let args: Vec<String> = [
        "--mode",
        "lockstep",
        "--preset",
        "paper-consensus",
        "--robots",
        &robots.to_string(),
        "--duration",
        &seconds.to_string(),
        "--out",
        &out.display().to_string(),
        "--quiet",
        "--no-figures",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut child = covey_run(env, &args, &log)?;
    let status = loop {
        if env.stopped() {
            end_child(&mut child, Duration::from_secs(10));
            return Err(BenchError::Interrupted);
        }
        if let Ok(Some(s)) = child.try_wait() {
            break s;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let failed =
        |detail: String| BenchError::Peer { what: format!("lockstep run of {robots} robots"), detail };
    if !status.success() {
        return Err(failed(format!("it exited ({status}): {}", tail(&log))));
    }
    let text =
        std::fs::read_to_string(out.join("summary.json")).map_err(|e| failed(format!("no summary: {e}")))?;
    let summary: RunSummary = serde_json::from_str(&text).map_err(|e| failed(format!("bad summary: {e}")))?;
    let rate = TickRate { robots, steps: summary.steps, ticks_per_s: summary.steps_per_second };
    let _ = std::fs::remove_dir_all(&out);
    Ok(rate)
}
