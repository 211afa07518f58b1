//! The run folder of a replay, what `covey top DIR` attaches to: `processes/run.json` (the
//! recorded scenario, mode and rate, and the replay's own prefix), `processes/iceoryx2.toml`,
//! `processes/start_ns`, and beats.
//!
//! `covey top` takes a run as live while the launcher its prefix names is alive: the replay's
//! prefix names the replay process, which is the one publisher of everything it shows, so the
//! run is live exactly while the replay runs. The beats are written by the replay about once a
//! second from what it republished: for `robot-<i>` the last state's step and position, the
//! states sent and the degree in the last graph; for `discovery` the graphs sent and the last
//! graph's members and edges. Their pid is the replay's. The processes' own counters (misses,
//! lateness, data age, losses, incarnation) come from the recording's `/covey/counters` channel
//! as they were at that point of the run; a recording without one leaves them 0, and then the
//! oracle, which nothing replays, has no beat.

use super::recording::Recording;
use super::ReplayError;
use covey_node::clock::monotonic_ns;
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::scenario::ScenarioFile;
use covey_node::spec::Period;
use covey_node::transport::RunPrefix;
use covey_node::{Mode, RunSpec};
use covey_wire::{GraphSample, RobotStateSample};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The keys of a run spec a replay sets; every other key takes its default.
#[derive(Serialize)]
struct SpecKeys<'a> {
    scenario: &'a ScenarioFile,
    mode: Mode,
    rate_hz: Period,
    prefix: &'a str,
    dir: &'a Path,
}

/// A `/covey/counters` message, as far as the beats use it (the recorder writes more).
#[derive(Deserialize)]
struct Counters {
    processes: Vec<CounterRow>,
}

/// One process's row of `/covey/counters`.
#[derive(Default, Deserialize)]
#[serde(default)]
struct CounterRow {
    name: String,
    incarnation: u64,
    steps: u64,
    deadline_misses: u64,
    ticks_skipped: u64,
    lateness_p99_ms: f64,
    data_age_p50_ms: f64,
    samples_missed: u64,
    samples_rejected: u64,
    measurements_missing: u64,
}

fn failed(what: String) -> impl FnOnce(std::io::Error) -> ReplayError {
    move |e| ReplayError::Replay { what, why: e.to_string() }
}

/// One beat file and what it will say; nothing is written before there is something to say.
#[derive(Debug)]
struct Beat {
    writer: HeartbeatWriter,
    beat: Heartbeat,
    seen: bool,
}

/// A replay's run folder and its beats.
#[derive(Debug)]
pub struct RunFolder {
    /// `processes/`.
    pub dir: PathBuf,
    robots: Vec<Beat>,
    discovery: Beat,
    oracle: Beat,
}

impl RunFolder {
    /// Writes the run folder of replaying `rec` with `prefix` into `out`.
    ///
    /// # Errors
    /// A file cannot be written.
    pub fn create(rec: &Recording, prefix: &RunPrefix, out: &Path) -> Result<RunFolder, ReplayError> {
        let dir = out.join("processes");
        std::fs::create_dir_all(&dir).map_err(failed(format!("create {}", dir.display())))?;
        let keys = SpecKeys {
            scenario: &rec.file,
            mode: rec.mode.run_mode(),
            rate_hz: rec.rate,
            prefix: prefix.as_str(),
            dir: &dir,
        };
        let spec: RunSpec = serde_json::to_value(&keys)
            .and_then(serde_json::from_value)
            .map_err(|e| ReplayError::Replay { what: "make the run spec".into(), why: e.to_string() })?;
        spec.save().map_err(failed("write the run spec".into()))?;
        prefix
            .write_config(rec.scenario.robots(), &dir)
            .map_err(failed("write the iceoryx2 config".into()))?;
        let beat = |name: &str| {
            let path = beat_path(&dir, name);
            let writer =
                HeartbeatWriter::create(&path).map_err(failed(format!("create {}", path.display())))?;
            let beat = Heartbeat { pid: std::process::id(), ..Heartbeat::default() };
            Ok::<_, ReplayError>(Beat { writer, beat, seen: false })
        };
        let robots =
            (0..rec.scenario.robots()).map(|i| beat(&format!("robot-{i}"))).collect::<Result<_, _>>()?;
        Ok(RunFolder { robots, discovery: beat("discovery")?, oracle: beat("oracle")?, dir })
    }

    /// Marks the start of the replayed ticks (CLOCK_MONOTONIC ns), as a launcher does.
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn started(&self, start_ns: u64) -> Result<(), ReplayError> {
        std::fs::write(self.dir.join("start_ns"), format!("{start_ns}\n"))
            .map_err(failed("write the start time".into()))
    }

    /// A state was republished.
    pub fn state(&mut self, s: &RobotStateSample) {
        if let Some(r) = self.robots.get_mut(s.robot_id as usize) {
            let b = &mut r.beat;
            (b.steps, b.tick) = (s.step, s.step);
            b.samples_sent += 1;
            b.x_micro = Heartbeat::micro(s.position[0]);
            b.y_micro = Heartbeat::micro(s.position[1]);
            r.seen = true;
        }
    }

    /// A graph was republished.
    pub fn graph(&mut self, g: &GraphSample) {
        let mut entries = 0;
        for (i, r) in self.robots.iter_mut().enumerate() {
            r.beat.neighbours = g.neighbours_of(i).len() as u64;
            entries += r.beat.neighbours;
        }
        let d = &mut self.discovery;
        d.seen = true;
        d.beat.steps += 1;
        d.beat.tick = d.beat.steps;
        d.beat.samples_sent += 1;
        d.beat.neighbours = u64::from(g.members);
        d.beat.edges = entries / 2;
    }

    /// A `/covey/counters` message: each process's counters as the recorder read them. One that
    /// is not JSON of that shape is passed over (the beats keep the last counters).
    pub fn counters(&mut self, json: &[u8]) {
        let Ok(c) = serde_json::from_slice::<Counters>(json) else { return };
        for row in c.processes {
            let target = match row.name.as_str() {
                "oracle" => &mut self.oracle,
                "discovery" => &mut self.discovery,
                name => match name.strip_prefix("robot-").and_then(|i| i.parse::<usize>().ok()) {
                    Some(i) if i < self.robots.len() => &mut self.robots[i],
                    _ => continue,
                },
            };
            if row.name == "oracle" {
                target.seen = true;
                (target.beat.steps, target.beat.tick) = (row.steps, row.steps);
            }
            let b = &mut target.beat;
            b.incarnation = row.incarnation;
            b.deadline_misses = row.deadline_misses;
            b.ticks_skipped = row.ticks_skipped;
            b.lateness_p99_ns = (row.lateness_p99_ms * 1e6).round() as u64;
            b.data_age_p50_ns = (row.data_age_p50_ms * 1e6).round() as u64;
            b.samples_missed = row.samples_missed;
            b.samples_rejected = row.samples_rejected;
            b.measurements_missing = row.measurements_missing;
        }
    }

    /// Rewrites every beat that has something to say, with the time now.
    pub fn beat(&mut self) {
        let now = monotonic_ns();
        let all = self.robots.iter_mut().chain([&mut self.discovery, &mut self.oracle]);
        for r in all.filter(|r| r.seen) {
            r.beat.time_ns = now;
            // A beat that cannot be written leaves the last one: `covey top` shows it stale.
            let _ = r.writer.write(&r.beat);
        }
    }
}
