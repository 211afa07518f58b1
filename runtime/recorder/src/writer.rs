//! The recorder's writer thread: logs every sample it is handed, and from them the display
//! channels: the scene at the display rate, the metrics (lockstep: exact, on metrics.csv's
//! cadence; realtime: from the newest states at the display rate), the processes' counters about
//! once a second and the supervisor's and discovery's events as they are logged.

use crate::metrics::{MetricsEngine, MetricsMessage};
use crate::outputs::Recording;
use crate::process::realtime_ns;
use crate::scene::build_scene;
use crate::watch::{discovery_log, read_counters, supervisor_log, Tail};
use covey_core::geometry::CellBuilder;
use covey_core::Point;
use covey_node::clock::monotonic_ns;
use covey_node::scenario::Scenario;
use covey_node::Mode;
use covey_wire::{GraphSample, RobotStateSample};
use crossbeam_channel::{Receiver, Sender};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What the receiving loop hands the writer. States are most of the traffic and travel inline
/// (boxing them would allocate per sample); a graph is 18 KB and is boxed.
#[allow(clippy::large_enum_variant)]
pub enum Arrival {
    /// A state and its CLOCK_REALTIME arrival, ns.
    State(RobotStateSample, u64),
    Graph(Box<GraphSample>, u64),
    /// The run is over: the samples the receiver found missing and could not queue.
    End {
        lost: u64,
        queue_full: u64,
    },
}

/// Samples the queue may hold before the receiver counts them as not queued: ten seconds of a
/// 1,000-robot swarm at 100 Hz. The queue grows in blocks as needed (a preallocated one would
/// hold 350 MB), so a writer that keeps up costs little memory.
pub const QUEUE: usize = 1 << 20;

/// The writer thread, which returns the recorder's account.
pub type WriterHandle = std::thread::JoinHandle<Result<RecorderReport, String>>;

/// How the writer paces its display channels.
#[derive(Clone, Debug)]
pub struct WriterConfig {
    pub mode: Mode,
    /// Lockstep: a scene every this many steps (the display rate in scenario time).
    pub scene_every: u64,
    /// Realtime: the display period, ns.
    pub display_ns: u64,
    /// The run folder (beats, event logs); the processes whose beats are read.
    pub dir: PathBuf,
    pub processes: Vec<String>,
}

impl WriterConfig {
    pub fn new(scenario: &Scenario, mode: Mode, display_hz: f64, dir: PathBuf) -> Self {
        let mut processes: Vec<String> = (0..scenario.robots()).map(|i| format!("robot-{i}")).collect();
        processes.extend(["oracle".to_string(), "discovery".to_string()]);
        WriterConfig {
            mode,
            scene_every: scene_every(scenario.params.dt, display_hz),
            display_ns: (1e9 / display_hz) as u64,
            dir,
            processes,
        }
    }
}

/// Steps between scenes so that they come at `display_hz` of scenario time (at least every step).
pub fn scene_every(dt: f64, display_hz: f64) -> u64 {
    ((1.0 / (display_hz * dt)).round() as u64).max(1)
}

/// The recorder's account, on `/covey/recorder` every second and at the end.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RecorderReport {
    pub states: u64,
    pub graphs: u64,
    pub scenes: u64,
    pub metrics: u64,
    pub logs: u64,
    /// Gaps in the robots' and the graph's sequence numbers (samples iceoryx2 dropped before the
    /// recorder read them).
    pub lost: u64,
    /// Samples read but not queued (the writer fell a whole queue behind).
    pub queue_full: u64,
    pub file_bytes: u64,
}

impl std::fmt::Display for RecorderReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} states, {} graphs, {} scenes, {} metrics, {} log lines; {} samples lost, {} not queued; {} bytes",
            self.states, self.graphs, self.scenes, self.metrics, self.logs, self.lost, self.queue_full, self.file_bytes
        )
    }
}

/// The writer thread's state.
pub struct Writer {
    rec: Recording,
    scenario: Scenario,
    config: WriterConfig,
    engine: MetricsEngine,
    cells: CellBuilder,
    centres: Vec<Point>,
    newest: Vec<Option<RobotStateSample>>,
    graph: Option<Box<GraphSample>>,
    /// Lockstep: the states of steps still waiting for a metrics row or a scene.
    pending: BTreeMap<u64, Vec<Option<RobotStateSample>>>,
    report: RecorderReport,
    supervisor: Tail,
    discovery: Tail,
    last_counters_ns: u64,
    last_display_ns: u64,
}

impl Writer {
    /// Starts the writer thread; returns its handle and the queue to feed it.
    ///
    /// # Errors
    /// The metrics' controller cannot be built.
    pub fn spawn(
        rec: Recording,
        scenario: Scenario,
        config: WriterConfig,
    ) -> Result<(WriterHandle, Sender<Arrival>), String> {
        let (tx, rx) = crossbeam_channel::unbounded();
        let n = scenario.robots();
        let w = Writer {
            engine: MetricsEngine::new(&scenario)?,
            centres: scenario.basis.gaussians().iter().map(|g| g.centre).collect(),
            supervisor: Tail::new(config.dir.join("supervisor-events.jsonl")),
            discovery: Tail::new(config.dir.join("discovery-events.jsonl")),
            rec,
            scenario,
            config,
            cells: CellBuilder::new(),
            newest: vec![None; n],
            graph: None,
            pending: BTreeMap::new(),
            report: RecorderReport::default(),
            last_counters_ns: 0,
            last_display_ns: 0,
        };
        let handle = std::thread::Builder::new()
            .name("writer".into())
            .spawn(move || w.run(rx))
            .map_err(|e| format!("cannot start the writer thread: {e}"))?;
        Ok((handle, tx))
    }

    fn run(mut self, rx: Receiver<Arrival>) -> Result<RecorderReport, String> {
        loop {
            match rx.recv_timeout(std::time::Duration::from_millis(50)) {
                Ok(Arrival::State(s, at)) => self.state(s, at),
                Ok(Arrival::Graph(g, at)) => self.graph(g, at),
                Ok(Arrival::End { lost, queue_full }) => {
                    self.report.lost = lost;
                    self.report.queue_full = queue_full;
                    break;
                }
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            }
            self.periodic();
        }
        self.finish()
    }

    fn is_cadence(&self, step: u64) -> (bool, bool) {
        let metrics = step % self.scenario.output_every == 0 || step == self.scenario.steps;
        let scene = step % self.config.scene_every == 0;
        (metrics, scene)
    }

    fn state(&mut self, s: RobotStateSample, at: u64) {
        self.rec.state(&s, at);
        self.report.states += 1;
        let id = s.robot_id as usize;
        if let Some(slot) = self.newest.get_mut(id) {
            *slot = Some(s);
        }
        if self.config.mode == Mode::Lockstep {
            let (metrics, scene) = self.is_cadence(s.step);
            if metrics || scene {
                let n = self.newest.len();
                let row = self.pending.entry(s.step).or_insert_with(|| vec![None; n]);
                if let Some(slot) = row.get_mut(id) {
                    *slot = Some(s);
                }
                if row.iter().all(Option::is_some) {
                    self.complete(s.step, at);
                }
            }
        }
    }

    fn graph(&mut self, g: Box<GraphSample>, at: u64) {
        self.rec.graph(&g, at);
        self.report.graphs += 1;
        self.graph = Some(g);
    }

    /// Lockstep: every state of `step` is in; its metrics row and scene.
    fn complete(&mut self, step: u64, at: u64) {
        let Some(row) = self.pending.remove(&step) else { return };
        let (metrics, scene) = self.is_cadence(step);
        if metrics {
            self.metrics(step, row.iter().flatten(), at);
        }
        if scene {
            let positions: Vec<Option<Point>> =
                row.iter().map(|s| s.map(|s| Point::new(s.position[0], s.position[1]))).collect();
            self.scene(&positions, at);
        }
    }

    fn metrics<'a>(&mut self, step: u64, states: impl Iterator<Item = &'a RobotStateSample>, at: u64) {
        if !Recording::wanted(&self.rec.metrics) {
            return;
        }
        let states: Vec<&RobotStateSample> = states.collect();
        if states.is_empty() {
            return;
        }
        if let Ok(m) = self.engine.of_samples(states.iter().copied()) {
            let msg = MetricsMessage::new(step, self.scenario.time_of(step), states.len(), &m);
            Recording::json(&self.rec.metrics, &msg, at);
            self.report.metrics += 1;
        }
    }

    fn scene(&mut self, positions: &[Option<Point>], at: u64) {
        if !Recording::wanted(&self.rec.scene) {
            return;
        }
        let scene = build_scene(
            &self.scenario.region,
            &self.centres,
            positions,
            self.graph.as_deref(),
            at,
            &mut self.cells,
        );
        Recording::json(&self.rec.scene, &scene, at);
        self.report.scenes += 1;
    }

    fn periodic(&mut self) {
        let now = monotonic_ns();
        let real = realtime_ns();
        if self.config.mode == Mode::Realtime && now >= self.last_display_ns + self.config.display_ns {
            self.last_display_ns = now;
            let positions: Vec<Option<Point>> =
                self.newest.iter().map(|s| s.map(|s| Point::new(s.position[0], s.position[1]))).collect();
            self.scene(&positions, real);
            let newest: Vec<RobotStateSample> = self.newest.iter().flatten().copied().collect();
            let step = newest.iter().map(|s| s.step).max().unwrap_or(0);
            self.metrics(step, newest.iter(), real);
        }
        if now >= self.last_counters_ns + 1_000_000_000 {
            self.last_counters_ns = now;
            let counters = read_counters(&self.config.dir, &self.config.processes, now);
            Recording::json(&self.rec.counters, &counters, real);
            self.logs(now, real);
            self.report.file_bytes = 0;
            Recording::json(&self.rec.recorder, &self.report, real);
        }
    }

    fn logs(&mut self, now: u64, real: u64) {
        let offset = i128::from(real) - i128::from(now);
        for line in self.supervisor.new_lines() {
            if let Some(log) = supervisor_log(&line, offset) {
                let at = log.timestamp.sec * 1_000_000_000 + u64::from(log.timestamp.nsec);
                Recording::json(&self.rec.log, &log, at);
                self.report.logs += 1;
            }
        }
        for line in self.discovery.new_lines() {
            if let Some(log) = discovery_log(&line, offset) {
                let at = log.timestamp.sec * 1_000_000_000 + u64::from(log.timestamp.nsec);
                Recording::json(&self.rec.log, &log, at);
                self.report.logs += 1;
            }
        }
    }

    fn finish(mut self) -> Result<RecorderReport, String> {
        // Steps some robot never reached (it died in lockstep): their rows with who was there,
        // as gather writes them.
        let steps: Vec<u64> = self.pending.keys().copied().collect();
        let at = realtime_ns();
        for step in steps {
            self.complete(step, at);
        }
        self.last_counters_ns = 0;
        self.periodic();
        Recording::json(&self.rec.recorder, &self.report, at);
        if let Some(totals) = self.rec.finish()? {
            self.report.file_bytes = totals.bytes;
        }
        Ok(self.report)
    }
}
