//! The quantities of the paper's figures 4-7, per robot and over the swarm.

use crate::geometry::Point;
use crate::linalg::ParamVector;
use crate::state::{CellEvaluation, NeighbourState, RobotState};

/// One robot's terms of the swarm metrics at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotMetrics {
    /// |C_Vi - p_i| with the true phi (Fig. 4a); 0 for an empty cell.
    pub true_position_error: f64,
    /// |C^_Vi - p_i| with the robot's estimate (Fig. 4b).
    pub estimated_position_error: f64,
    /// H_i = int_Vi |q - p_i|^2 phi / 2, this robot's share of eq. (1).
    pub cost: f64,
    /// |a~_i| (Fig. 6).
    pub parameter_error: f64,
    /// a~_i^T k Gamma^-1 a~_i / 2, this robot's share of the parameter part of V, eq. (20).
    pub lyapunov_parameter_term: f64,
    /// a~_i^T sum_{j in N_i} (a^_i - a^_j), this robot's share of the disagreement (Fig. 7).
    pub disagreement: f64,
}

impl RobotMetrics {
    pub(crate) fn new(
        own: &RobotState,
        eval: &CellEvaluation,
        neighbours: &[NeighbourState],
        truth: &ParamVector,
        k: f64,
        inverse_gain: &ParamVector,
    ) -> Self {
        let mass = eval.moments.weighted_mass(truth);
        let true_offset =
            if mass > 0.0 { eval.moments.weighted_first(truth) * (1.0 / mass) } else { Point::ORIGIN };
        let error = own.estimate.sub(truth);
        let lyap: f64 =
            error.as_slice().iter().zip(inverse_gain.as_slice()).map(|(e, g)| 0.5 * k * e * e * g).sum();
        let mut disagreement = 0.0;
        for n in neighbours {
            disagreement += error.dot(&own.estimate.sub(&n.state.estimate));
        }
        RobotMetrics {
            true_position_error: true_offset.norm(),
            estimated_position_error: eval.estimated_offset.norm(),
            cost: 0.5 * eval.moments.weighted_second(truth),
            parameter_error: error.norm(),
            lyapunov_parameter_term: lyap,
            disagreement,
        }
    }
}

/// The swarm metrics at one step, as the columns of `metrics.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SwarmMetrics {
    /// Mean |C_Vi - p_i|.
    pub true_position_error: f64,
    /// Mean |C^_Vi - p_i|.
    pub estimated_position_error: f64,
    /// V of eq. (20): H + sum_i a~_i^T k Gamma^-1 a~_i / 2.
    pub lyapunov: f64,
    /// Mean |a~_i|.
    pub parameter_error: f64,
    /// sum_i a~_i^T sum_{j in N_i} (a^_i - a^_j).
    pub disagreement: f64,
    /// H of eq. (1).
    pub cost: f64,
}

impl SwarmMetrics {
    /// Combines robot terms (summed in the order given, so the result is reproducible).
    pub fn from_robots(robots: &[RobotMetrics]) -> Self {
        let n = robots.len().max(1) as f64;
        let mut s = SwarmMetrics::default();
        for r in robots {
            s.true_position_error += r.true_position_error;
            s.estimated_position_error += r.estimated_position_error;
            s.cost += r.cost;
            s.parameter_error += r.parameter_error;
            s.lyapunov += r.lyapunov_parameter_term;
            s.disagreement += r.disagreement;
        }
        s.true_position_error /= n;
        s.estimated_position_error /= n;
        s.parameter_error /= n;
        s.lyapunov += s.cost;
        s
    }
}
