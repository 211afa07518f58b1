//! `covey simulate --record`: the simulator has no processes, so the recording is written in
//! process from its steps, on the same channels as a run's: every robot's state and the graph of
//! every step as the samples a run would carry (log time: the recording's start plus t = k dt;
//! publish time the same; sequence the step; `pid` 0 and `control` zero, which the simulator's
//! snapshot does not carry), the metrics on metrics.csv's cadence and the scene at the display
//! rate of scenario time.

use crate::metrics::MetricsMessage;
use crate::outputs::{Recording, RunMetadata, Sinks};
use crate::process::realtime_ns;
use crate::scene::build_scene;
use crate::writer::{scene_every, RecorderReport};
use covey_core::geometry::CellBuilder;
use covey_core::{NeighbourGraph, Point, RobotState, SwarmMetrics};
use covey_node::scenario::Scenario;
use covey_wire::{GraphSample, RobotStateSample};

/// A simulation being recorded.
pub struct SimulationRecording {
    rec: Recording,
    start_ns: u64,
    dt_ns: f64,
    output_every: u64,
    last_step: u64,
    scene_every: u64,
    region: covey_core::Region,
    centres: Vec<Point>,
    m: usize,
    cells: CellBuilder,
    graph: Box<GraphSample>,
    report: RecorderReport,
}

impl SimulationRecording {
    /// Opens the sinks for `scenario`.
    ///
    /// # Errors
    /// The file or the server cannot be opened.
    pub fn open(scenario: &Scenario, sinks: &Sinks, display_hz: f64) -> Result<Self, String> {
        let run = RunMetadata {
            scenario_json: serde_json::to_string(&scenario.file).map_err(|e| e.to_string())?,
            mode: "simulate".into(),
            rate_hz: None,
        };
        Ok(SimulationRecording {
            rec: Recording::open(sinks, scenario.robots(), &run)?,
            start_ns: realtime_ns(),
            dt_ns: scenario.params.dt * 1e9,
            output_every: scenario.output_every,
            last_step: scenario.steps,
            scene_every: scene_every(scenario.params.dt, display_hz),
            region: scenario.region.clone(),
            centres: scenario.basis.gaussians().iter().map(|g| g.centre).collect(),
            m: scenario.basis.len(),
            cells: CellBuilder::new(),
            graph: Box::new(GraphSample::empty(scenario.robots() as u32)),
            report: RecorderReport::default(),
        })
    }

    /// Records step `step`: the states, the graph they were stepped with, the metrics.
    pub fn step(&mut self, step: u64, states: &[RobotState], graph: &NeighbourGraph, metrics: &SwarmMetrics) {
        let at = self.start_ns + (step as f64 * self.dt_ns).round() as u64;
        for (i, st) in states.iter().enumerate() {
            let mut s = RobotStateSample::new(i as u32, self.m);
            s.pid = 0;
            s.sequence = step;
            s.step = step;
            s.publish_time_ns = at;
            s.position = [st.position.x, st.position.y];
            s.estimate[..self.m].copy_from_slice(&st.estimate.as_slice()[..self.m]);
            self.rec.state(&s, at);
            self.report.states += 1;
        }
        if graph.len() == states.len() {
            self.graph.set_lists((0..states.len()).map(|i| Some(graph.neighbours(i))));
            self.graph.epoch = step;
            self.graph.sequence = step;
            self.graph.publish_time_ns = at;
            self.rec.graph(&self.graph, at);
            self.report.graphs += 1;
        }
        if step % self.output_every == 0 || step == self.last_step {
            let t = step as f64 * self.dt_ns / 1e9;
            Recording::json(&self.rec.metrics, &MetricsMessage::new(step, t, states.len(), metrics), at);
            self.report.metrics += 1;
        }
        if step % self.scene_every == 0 {
            let positions: Vec<Option<Point>> = states.iter().map(|s| Some(s.position)).collect();
            let g = (graph.len() == states.len()).then_some(&*self.graph);
            let scene = build_scene(&self.region, &self.centres, &positions, g, at, &mut self.cells);
            Recording::json(&self.rec.scene, &scene, at);
            self.report.scenes += 1;
        }
    }

    /// Finishes the file.
    ///
    /// # Errors
    /// The file could not be finished.
    pub fn finish(mut self) -> Result<RecorderReport, String> {
        if let Some(t) = self.rec.finish()? {
            self.report.file_bytes = t.bytes;
        }
        Ok(self.report)
    }
}
