//! One error enum per operation; each Display reads as a sentence.

use core::fmt;

/// Why a polygon is not a valid region Q.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RegionError {
    TooFewVertices { count: usize },
    NonFinite { index: usize },
    RepeatedVertex { index: usize },
    Degenerate,
    NotConvex { index: usize },
    SelfIntersecting,
}

impl fmt::Display for RegionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RegionError::TooFewVertices { count } => {
                write!(f, "the region needs at least 3 vertices, got {count}")
            }
            RegionError::NonFinite { index } => write!(f, "region vertex {index} is not a finite point"),
            RegionError::RepeatedVertex { index } => {
                write!(f, "region vertex {index} repeats the vertex before it")
            }
            RegionError::Degenerate => write!(f, "the region has zero area (its vertices are collinear)"),
            RegionError::NotConvex { index } => {
                write!(f, "the region is not convex: it turns the wrong way at vertex {index}")
            }
            RegionError::SelfIntersecting => {
                write!(f, "the region's outline crosses itself (it winds more than once)")
            }
        }
    }
}

/// Why a set of Gaussians is not a valid basis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BasisError {
    Empty,
    TooMany { count: usize, max: usize },
    NonFiniteCentre { index: usize },
    BadSigma { index: usize, sigma: f64 },
}

impl fmt::Display for BasisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BasisError::Empty => write!(f, "the basis needs at least one Gaussian"),
            BasisError::TooMany { count, max } => {
                write!(f, "the basis has {count} Gaussians, more than the maximum of {max}")
            }
            BasisError::NonFiniteCentre { index } => {
                write!(f, "the centre of Gaussian {index} is not finite")
            }
            BasisError::BadSigma { index, sigma } => {
                write!(f, "the sigma of Gaussian {index} must be positive and finite, got {sigma}")
            }
        }
    }
}

/// Why the neighbour graph could not be built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GraphError {
    NonFinitePosition { robot: usize },
    OutOfRange { robot: usize },
    TooManyRobots { count: usize },
}

impl fmt::Display for GraphError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GraphError::NonFinitePosition { robot } => write!(f, "robot {robot} has a non-finite position"),
            GraphError::OutOfRange { robot } => {
                write!(f, "robot {robot} has a coordinate too large to triangulate")
            }
            GraphError::TooManyRobots { count } => {
                write!(f, "{count} robots are more than a graph can index")
            }
        }
    }
}

/// Why controller parameters are invalid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParamsError {
    /// A gain or setting that must be positive and finite is not; `name` is the paper's symbol.
    NotPositive { name: &'static str, value: f64 },
    /// A setting that must be non-negative and finite is not.
    Negative { name: &'static str, value: f64 },
    /// Gamma (the adaptation gain matrix) has the wrong dimension.
    GainDimension { expected: usize, got: usize },
    /// Entry `index` of Gamma is not positive and finite.
    GainEntry { index: usize, value: f64 },
    /// k * dt > 1 would let the explicit position step overshoot the centroid and leave Q.
    StepTooLong { k_dt: f64 },
}

impl fmt::Display for ParamsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamsError::NotPositive { name, value } => {
                write!(f, "{name} must be positive and finite, got {value}")
            }
            ParamsError::Negative { name, value } => {
                write!(f, "{name} must be non-negative and finite, got {value}")
            }
            ParamsError::GainDimension { expected, got } => {
                write!(f, "Gamma must have one entry per basis function ({expected}), got {got}")
            }
            ParamsError::GainEntry { index, value } => {
                write!(f, "Gamma entry {index} must be positive and finite, got {value}")
            }
            ParamsError::StepTooLong { k_dt } => {
                write!(f, "k * dt must be at most 1 so that robots stay in the region, got {k_dt}")
            }
        }
    }
}

/// Why a controller step could not be taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError {
    /// The robot's own position is not in Q.
    OutsideRegion { robot: u32, x: f64, y: f64 },
    /// The implicit adaptation system was not positive definite (non-finite input).
    Singular { robot: u32 },
    /// The box-constrained adaptation solve did not settle (a nearly singular system).
    ProjectionStalled { robot: u32, passes: u32 },
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::OutsideRegion { robot, x, y } => {
                write!(f, "robot {robot} at ({x}, {y}) is outside the region")
            }
            StepError::Singular { robot } => {
                write!(f, "robot {robot}'s adaptation system is singular (non-finite state or measurement)")
            }
            StepError::ProjectionStalled { robot, passes } => write!(
                f,
                "robot {robot}'s box-constrained adaptation step did not settle within {passes} passes"
            ),
        }
    }
}

#[cfg(feature = "std")]
mod std_impls {
    extern crate std;
    impl std::error::Error for super::RegionError {}
    impl std::error::Error for super::BasisError {}
    impl std::error::Error for super::GraphError {}
    impl std::error::Error for super::ParamsError {}
    impl std::error::Error for super::StepError {}
    impl std::error::Error for crate::projection::BoxSolveError {}
}
