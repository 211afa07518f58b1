//! The run folder of a replay, what `covey top DIR` attaches to: `processes/run.json` (the
//! recorded scenario, mode and rate, and the replay's own prefix), `processes/iceoryx2.toml`,
//! `processes/start_ns`, and beats.
//!
//! `covey top` takes a run as live while the launcher its prefix names is alive: the replay's
//! prefix names the replay process, which is the one publisher of everything it shows, so the
//! run is live exactly while the replay runs. The beats are written by the replay about once a
//! second from what it republished: for `robot-<i>` the last state's step and position, the
//! states sent and the degree in the last graph; for `discovery` the graphs sent and the last
//! graph's members and edges. Their pid is the replay's. A recording holds no counters of the
//! processes (misses, lateness, data age, losses), so those fields stay 0, and the oracle, which
//! nothing replays, has no beat.

use super::recording::Recording;
use super::ReplayError;
use covey_node::clock::monotonic_ns;
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::scenario::ScenarioFile;
use covey_node::spec::Period;
use covey_node::transport::RunPrefix;
use covey_node::{Mode, RunSpec};
use covey_wire::{GraphSample, RobotStateSample};
use serde::Serialize;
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

fn failed(what: String) -> impl FnOnce(std::io::Error) -> ReplayError {
    move |e| ReplayError::Replay { what, why: e.to_string() }
}

/// A replay's run folder and its beats.
#[derive(Debug)]
pub struct RunFolder {
    /// `processes/`.
    pub dir: PathBuf,
    robots: Vec<(HeartbeatWriter, Heartbeat)>,
    discovery: (HeartbeatWriter, Heartbeat),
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
        let pid = std::process::id();
        let writer = |name: &str| {
            let path = beat_path(&dir, name);
            HeartbeatWriter::create(&path).map_err(failed(format!("create {}", path.display())))
        };
        let beat = Heartbeat { pid, ..Heartbeat::default() };
        let robots = (0..rec.scenario.robots())
            .map(|i| Ok((writer(&format!("robot-{i}"))?, beat)))
            .collect::<Result<_, ReplayError>>()?;
        let discovery = (writer("discovery")?, beat);
        Ok(RunFolder { dir, robots, discovery })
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
        if let Some((_, b)) = self.robots.get_mut(s.robot_id as usize) {
            b.steps = s.step;
            b.tick = s.step;
            b.samples_sent += 1;
            b.x_micro = Heartbeat::micro(s.position[0]);
            b.y_micro = Heartbeat::micro(s.position[1]);
        }
    }

    /// A graph was republished.
    pub fn graph(&mut self, g: &GraphSample) {
        let b = &mut self.discovery.1;
        b.steps += 1;
        b.tick = b.steps;
        b.samples_sent += 1;
        b.neighbours = u64::from(g.members);
        let mut entries = 0;
        for (i, (_, rb)) in self.robots.iter_mut().enumerate() {
            let degree = g.neighbours_of(i).len() as u64;
            rb.neighbours = degree;
            entries += degree;
        }
        b.edges = entries / 2;
    }

    /// Rewrites every beat with the time now.
    pub fn beat(&mut self) {
        let now = monotonic_ns();
        for (w, b) in self.robots.iter_mut().chain(std::iter::once(&mut self.discovery)) {
            if b.samples_sent == 0 {
                continue; // nothing sent yet: no beat, as before a process's first
            }
            b.time_ns = now;
            // A beat that cannot be written leaves the last one: `covey top` shows it stale.
            let _ = w.write(b);
        }
    }
}
