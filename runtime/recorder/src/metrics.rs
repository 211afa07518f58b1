//! The metrics of Figs. 4-7 from the states the recorder holds, computed as the launcher's
//! gather computes them from the robots' records: the Delaunay graph of the positions, every
//! robot's cell and moments by covey-core's `Controller`, the robots in id order. In lockstep the
//! states of one step give the bits of that step's row of metrics.csv; in realtime the newest
//! states give the same quantities of a swarm that is never at one step.

use covey_core::geometry::Point;
use covey_core::{Controller, NeighbourGraph, NeighbourState, ParamVector, RobotState, SwarmMetrics};
use covey_node::scenario::Scenario;
use covey_wire::RobotStateSample;
use serde::Serialize;

/// One message of `/covey/metrics`: numeric fields for Foxglove's Plot panel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MetricsMessage {
    /// The step (lockstep, simulate: of every state; realtime: the newest state's).
    pub step: u64,
    /// The scenario time of `step`.
    pub t: f64,
    /// Robots whose states went in.
    pub robots: usize,
    pub true_position_error: f64,
    pub estimated_position_error: f64,
    pub lyapunov: f64,
    pub parameter_error: f64,
    pub disagreement: f64,
    pub cost: f64,
}

impl MetricsMessage {
    pub fn new(step: u64, t: f64, robots: usize, m: &SwarmMetrics) -> Self {
        MetricsMessage {
            step,
            t,
            robots,
            true_position_error: m.true_position_error,
            estimated_position_error: m.estimated_position_error,
            lyapunov: m.lyapunov,
            parameter_error: m.parameter_error,
            disagreement: m.disagreement,
            cost: m.cost,
        }
    }
}

/// Computes swarm metrics with its own controller buffers.
pub struct MetricsEngine {
    ctl: Controller,
    truth: ParamVector,
    m: usize,
    ids: Vec<u32>,
    states: Vec<RobotState>,
    neighbours: Vec<NeighbourState>,
    robots: Vec<covey_core::RobotMetrics>,
}

/// The controller state a sample carries.
pub fn robot_state(s: &RobotStateSample, m: usize) -> RobotState {
    RobotState {
        position: Point::new(s.position[0], s.position[1]),
        estimate: ParamVector::from_slice(&s.estimate[..m.min(s.estimate.len())]),
    }
}

impl MetricsEngine {
    /// # Errors
    /// The scenario's controller parameters are invalid (not for a validated scenario).
    pub fn new(scenario: &Scenario) -> Result<Self, String> {
        let ctl = Controller::new(
            scenario.region.clone(),
            scenario.basis.clone(),
            scenario.params,
            scenario.method,
        )
        .map_err(|e| format!("cannot build the metrics' controller: {e}"))?;
        Ok(MetricsEngine {
            ctl,
            truth: scenario.truth,
            m: scenario.basis.len(),
            ids: Vec::new(),
            states: Vec::new(),
            neighbours: Vec::new(),
            robots: Vec::new(),
        })
    }

    /// The metrics of the samples given (robots in the order given; callers give id order).
    ///
    /// # Errors
    /// The positions cannot be triangulated or one lies outside Q.
    pub fn of_samples<'a>(
        &mut self,
        samples: impl Iterator<Item = &'a RobotStateSample>,
    ) -> Result<SwarmMetrics, String> {
        self.ids.clear();
        self.states.clear();
        for s in samples {
            self.ids.push(s.robot_id);
            self.states.push(robot_state(s, self.m));
        }
        self.compute()
    }

    /// The metrics of robots `ids` at `states`.
    ///
    /// # Errors
    /// As [`MetricsEngine::of_samples`].
    pub fn of_states(&mut self, ids: &[u32], states: &[RobotState]) -> Result<SwarmMetrics, String> {
        self.ids.clear();
        self.ids.extend_from_slice(ids);
        self.states.clear();
        self.states.extend_from_slice(states);
        self.compute()
    }

    fn compute(&mut self) -> Result<SwarmMetrics, String> {
        let positions: Vec<Point> = self.states.iter().map(|s| s.position).collect();
        let graph = NeighbourGraph::delaunay(&positions).map_err(|e| e.to_string())?;
        self.robots.clear();
        for (a, st) in self.states.iter().enumerate() {
            self.neighbours.clear();
            self.neighbours.extend(
                graph
                    .neighbours(a)
                    .iter()
                    .map(|&b| NeighbourState { id: self.ids[b as usize], state: self.states[b as usize] }),
            );
            let eval = self.ctl.evaluate(self.ids[a], st, &self.neighbours).map_err(|e| e.to_string())?;
            self.robots.push(self.ctl.metrics(st, &eval, &self.neighbours, &self.truth));
        }
        Ok(SwarmMetrics::from_robots(&self.robots))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_node::scenario::{load_preset, Overrides};

    #[test]
    fn metrics_of_the_initial_states_match_the_controllers_own() {
        let sc = Scenario::new(load_preset("paper-consensus").unwrap(), Overrides::default()).unwrap();
        let mut engine = MetricsEngine::new(&sc).unwrap();
        let ctl = Controller::new(sc.region.clone(), sc.basis.clone(), sc.params, sc.method).unwrap();
        let samples: Vec<RobotStateSample> = sc
            .initial_positions
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let st = ctl.initial_state(*p);
                let mut s = RobotStateSample::new(i as u32, sc.basis.len());
                s.position = [p.x, p.y];
                s.estimate[..sc.basis.len()].copy_from_slice(st.estimate.as_slice());
                s
            })
            .collect();
        let a = engine.of_samples(samples.iter()).unwrap();
        let ids: Vec<u32> = (0..samples.len() as u32).collect();
        let states: Vec<RobotState> = sc.initial_positions.iter().map(|p| ctl.initial_state(*p)).collect();
        let b = engine.of_states(&ids, &states).unwrap();
        assert_eq!(a, b);
        assert!(a.parameter_error > 0.0 && a.cost > 0.0);
        // Every robot starts at a_min: no disagreement.
        assert_eq!(a.disagreement, 0.0);
    }
}
