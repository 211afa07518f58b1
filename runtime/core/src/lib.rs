//! # covey-core
//!
//! The decentralized adaptive coverage controller with parameter consensus of Schwager, Slotine and
//! Rus, "Consensus Learning for Distributed Coverage Control": robots in a convex region Q move to
//! a centroidal Voronoi configuration while each learns the sensory function
//! `phi(q) = K(q)^T a`, coupling its estimate with its Delaunay neighbours.
//!
//! Pure computation: no I/O, no clock (time is passed in), no threads, `no_std` with `alloc` when the
//! default `std` feature is off. The in-process simulator and every robot process call the same
//! [`Controller`], which is what makes their lockstep runs bit-identical.
//!
//! ```
//! use covey_core::{Controller, ControllerParams, GaussianBasis, IntegrationMethod, Point, Region};
//! let region = Region::unit_square();
//! let basis = GaussianBasis::paper();
//! let params = ControllerParams::paper_consensus(basis.len());
//! let mut ctl = Controller::new(region, basis, params, IntegrationMethod::Exact).unwrap();
//! let me = ctl.initial_state(Point::new(0.3, 0.4));
//! let eval = ctl.evaluate(0, &me, &[]).unwrap();
//! assert!(eval.estimated_mass > 0.0);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_debug_implementations)]

extern crate alloc;

mod basis;
mod controller;
mod error;
pub mod geometry;
pub mod integrals;
mod linalg;
mod math;
mod metrics;
mod params;
mod projection;
mod state;
mod weighting;

pub use basis::{Gaussian, GaussianBasis};
pub use controller::Controller;
pub use error::{BasisError, GraphError, ParamsError, RegionError, StepError};
pub use geometry::{NeighbourGraph, Point, Region};
pub use integrals::{CellMoments, IntegrationMethod, Integrator};
pub use linalg::{ParamVector, SquareMatrix, MAX_BASIS};
pub use metrics::{RobotMetrics, SwarmMetrics};
pub use params::{ControllerParams, Gains, Law, Projection, Weighting};
pub use projection::{
    solve_lower_bounded, solve_lower_bounded_from, solve_lower_bounded_in, BoundSet, BoxSolution,
    BoxSolveError,
};
pub use state::{Adaptation, CellEvaluation, NeighbourState, RobotState, StepOutput};
