//! The states the control law passes around: what a robot publishes, what it keeps, what one step
//! of its cell gives and what one step produces.

use crate::geometry::Point;
use crate::integrals::CellMoments;
use crate::linalg::{ParamVector, SquareMatrix};

/// What a robot publishes: its position and its parameter estimate a^_i.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotState {
    pub position: Point,
    pub estimate: ParamVector,
}

/// A neighbour's published state as a robot uses it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourState {
    pub id: u32,
    pub state: RobotState,
}

/// A robot's private integrators Lambda_i (m x m) and lambda_i (m), eq. (13).
#[derive(Clone, Debug, PartialEq)]
pub struct Adaptation {
    pub lambda_matrix: SquareMatrix,
    pub lambda_vector: ParamVector,
}

impl Adaptation {
    /// Zero integrators, as Algorithm 1 starts them.
    pub fn new(m: usize) -> Self {
        Adaptation { lambda_matrix: SquareMatrix::zeros(m), lambda_vector: ParamVector::zeros(m) }
    }
}

/// A robot's cell at one step and what follows from it with its own estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct CellEvaluation {
    /// Moments of the basis over V_i about p_i.
    pub moments: CellMoments,
    /// M^_i = int_V K^T a^_i.
    pub estimated_mass: f64,
    /// C^_i - p_i (zero for an empty cell).
    pub estimated_offset: Point,
}

/// The result of advancing a robot by one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    pub next: RobotState,
    /// The control input u_i applied over the step.
    pub control: Point,
}
