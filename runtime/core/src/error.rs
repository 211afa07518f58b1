//! One error enum per operation; each Display reads as a sentence.
//!
//! thiserror without its `std` feature implements `core::error::Error`, so these are errors on a
//! microcontroller too, and `std::error::Error` (the same trait) on a host.

use thiserror::Error;

/// Why a polygon is not a valid region Q.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum RegionError {
    #[error("the region needs at least 3 vertices, got {count}")]
    TooFewVertices { count: usize },
    #[error("region vertex {index} is not a finite point")]
    NonFinite { index: usize },
    #[error("region vertex {index} repeats the vertex before it")]
    RepeatedVertex { index: usize },
    #[error("the region has zero area (its vertices are collinear)")]
    Degenerate,
    #[error("the region is not convex: it turns the wrong way at vertex {index}")]
    NotConvex { index: usize },
    #[error("the region's outline crosses itself (it winds more than once)")]
    SelfIntersecting,
}

/// Why a set of Gaussians is not a valid basis.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum BasisError {
    #[error("the basis needs at least one Gaussian")]
    Empty,
    #[error("the basis has {count} Gaussians, more than the maximum of {max}")]
    TooMany { count: usize, max: usize },
    #[error("the centre of Gaussian {index} is not finite")]
    NonFiniteCentre { index: usize },
    #[error("the sigma of Gaussian {index} must be positive and finite, got {sigma}")]
    BadSigma { index: usize, sigma: f64 },
}

/// Why the neighbour graph could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum GraphError {
    #[error("robot {robot} has a non-finite position")]
    NonFinitePosition { robot: usize },
    #[error("robot {robot} has a coordinate too large to triangulate")]
    OutOfRange { robot: usize },
    #[error("{count} robots are more than a graph can index")]
    TooManyRobots { count: usize },
}

/// Why controller parameters are invalid.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum ParamsError {
    /// A gain or setting that must be positive and finite is not; `name` is the paper's symbol.
    #[error("{name} must be positive and finite, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    /// A setting that must be non-negative and finite is not.
    #[error("{name} must be non-negative and finite, got {value}")]
    Negative { name: &'static str, value: f64 },
    /// Gamma (the adaptation gain matrix) has the wrong dimension.
    #[error("Gamma must have one entry per basis function ({expected}), got {got}")]
    GainDimension { expected: usize, got: usize },
    /// Entry `index` of Gamma is not positive and finite.
    #[error("Gamma entry {index} must be positive and finite, got {value}")]
    GainEntry { index: usize, value: f64 },
    /// k * dt > 1 would let the explicit position step overshoot the centroid and leave Q.
    #[error("k * dt must be at most 1 so that robots stay in the region, got {k_dt}")]
    StepTooLong { k_dt: f64 },
}

/// Why a controller step could not be taken.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum StepError {
    /// The robot's own position is not in Q.
    #[error("robot {robot} at ({x}, {y}) is outside the region")]
    OutsideRegion { robot: u32, x: f64, y: f64 },
    /// The implicit adaptation system was not positive definite (non-finite input).
    #[error("robot {robot}'s adaptation system is singular (non-finite state or measurement)")]
    Singular { robot: u32 },
    /// The box-constrained adaptation solve did not settle (a nearly singular system).
    #[error("robot {robot}'s box-constrained adaptation step did not settle within {passes} passes")]
    ProjectionStalled { robot: u32, passes: u32 },
}
