//! The robot's step, without I/O: covey-core's `evaluate` and `advance_with` on the robot's own
//! view (the simulator's steps 2-3 for one robot), and the state sample it publishes after.
//!
//! The simulator calls the same two functions of covey-core, but in two passes over the swarm
//! (every cell and the metrics of step k, observed, then every advance), so it cannot take the
//! robot's one-robot step whole; a lockstep run of processes reproduces it byte for byte.

use covey_core::{Adaptation, Controller, NeighbourState, Point, RobotState, StepError, StepOutput};
use covey_wire::{RobotStateSample, STATE_FINISHED, STATE_NO_MEASUREMENT};

/// The controller and the private integrators of one robot.
pub struct Law {
    controller: Controller,
    adaptation: Adaptation,
}

impl Law {
    /// `controller` with zero integrators (Algorithm 1's start).
    pub fn new(controller: Controller) -> Self {
        let m = controller.basis().len();
        Law { controller, adaptation: Adaptation::new(m) }
    }

    /// Algorithm 1's initial state at `position`.
    pub fn initial_state(&self, position: Point) -> RobotState {
        self.controller.initial_state(position)
    }

    /// Robot `id`'s step from `state` at time `t`, with its neighbours' states `neighbours`
    /// (ascending id) and the measurement phi(p) if the oracle answered.
    ///
    /// # Errors
    /// The robot is outside Q, or the adaptation step failed (see [`StepError`]).
    pub fn step(
        &mut self,
        id: u32,
        t: f64,
        state: &RobotState,
        neighbours: &[NeighbourState],
        measurement: Option<f64>,
    ) -> Result<StepOutput, StepError> {
        let eval = self.controller.evaluate(id, state, neighbours)?;
        self.controller.advance_with(id, t, state, &eval, &mut self.adaptation, neighbours, measurement)
    }
}

/// The sample robot `id` publishes for `step`: its state, the control it applied to reach it,
/// whether the step had a measurement and whether it is the run's last. The sequence number and
/// publish time are the publisher's to set.
pub fn state_sample(
    id: u32,
    step: u64,
    state: &RobotState,
    control: Point,
    measured: bool,
    last: bool,
) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, state.estimate.len());
    s.set_state(state);
    s.control = [control.x, control.y];
    s.step = step;
    s.flags = (if measured { 0 } else { STATE_NO_MEASUREMENT }) | if last { STATE_FINISHED } else { 0 };
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_core::{ControllerParams, GaussianBasis, IntegrationMethod, Region};

    fn law() -> (Law, Region) {
        let region = Region::unit_square();
        let basis = GaussianBasis::grid(Point::new(0.0, 0.0), Point::new(1.0, 1.0), 3, 3, 0.18).unwrap();
        let params = ControllerParams::paper_consensus(basis.len());
        let ctl = Controller::new(region.clone(), basis, params, IntegrationMethod::Exact).unwrap();
        (Law::new(ctl), region)
    }

    #[test]
    fn a_step_moves_toward_the_estimated_centroid_and_adapts_only_when_measured() {
        let (mut law, region) = law();
        let own = law.initial_state(Point::new(0.2, 0.3));
        let nb = NeighbourState { id: 1, state: law.initial_state(Point::new(0.7, 0.6)) };
        let measured = law.step(0, 0.0, &own, &[nb], Some(3.0)).unwrap();
        assert!(measured.control.norm_squared() > 0.0, "the cell's centroid is not at the robot");
        assert_eq!(measured.next.position, own.position + measured.control * law.controller.params().dt);
        assert!(region.contains(measured.next.position));
        // The same step without a measurement: the integrators stay, the motion is the same.
        let (mut fresh, _) = self::law();
        let unmeasured = fresh.step(0, 0.0, &own, &[nb], None).unwrap();
        assert_eq!(unmeasured.control, measured.control);
        assert_eq!(fresh.adaptation, Adaptation::new(own.estimate.len()), "no measurement, no adaptation");
        assert_ne!(law.adaptation, fresh.adaptation, "a measurement feeds the integrators");
    }

    #[test]
    fn a_robot_outside_q_is_an_error() {
        let (mut law, _) = law();
        let out = law.initial_state(Point::new(1.5, 0.5));
        assert!(matches!(
            law.step(4, 0.0, &out, &[], Some(1.0)),
            Err(StepError::OutsideRegion { robot: 4, .. })
        ));
    }

    #[test]
    fn the_sample_carries_the_state_and_passes_the_receivers_checks() {
        let (law, region) = law();
        let state = law.initial_state(Point::new(0.4, 0.6));
        let s = state_sample(7, 12, &state, Point::new(0.01, -0.02), false, true);
        assert_eq!((s.step, s.control), (12, [0.01, -0.02]));
        assert_eq!(s.flags, STATE_NO_MEASUREMENT | STATE_FINISHED);
        assert_eq!(s.to_state(7, &region, state.estimate.len()), Ok(state), "bit for bit");
        assert_eq!(state_sample(7, 12, &state, Point::ORIGIN, true, false).flags, 0);
    }
}
