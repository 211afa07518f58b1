//! Integrals of the basis over a cell: the moments from which M, L, C, their estimates, F_i and H
//! follow.
//!
//! For each basis function K_j and a cell V with respect to an origin p (the robot):
//! `mass_j = int_V K_j`, `first_j = int_V (q - p) K_j`, `second_j = int_V |q - p|^2 K_j`. Then for
//! any weights a: M = a . mass, L - p M = sum_j a_j first_j, H_i = a . second / 2, and the m x 2
//! moment of eq. (14) has rows `first_j`.
//!
//! Two methods: [`IntegrationMethod::Exact`] (Green's theorem with the closed-form erf inner
//! integral, Gauss-Legendre along the edges; ~1e-13 relative error) and
//! [`IntegrationMethod::Grid`], the paper's own n x n grid per cell (~1% error, discontinuous in p).

mod exact;
mod grid;
mod quadrature;
pub mod reference;

use crate::basis::GaussianBasis;
use crate::geometry::Point;
use crate::linalg::ParamVector;
use crate::linalg::MAX_BASIS;

pub use quadrature::gauss_legendre;

/// How cell integrals are computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum IntegrationMethod {
    /// Green's theorem with the exact inner integral in x (erf) and Gauss-Legendre along edges.
    Exact,
    /// The paper's method: the cell's bounding box cut into `points_per_side`^2 rectangles, the
    /// integrand summed at the centres that fall inside the cell.
    Grid { points_per_side: usize },
}

impl IntegrationMethod {
    /// The paper's 7 x 7 grid.
    pub const PAPER_GRID: IntegrationMethod = IntegrationMethod::Grid { points_per_side: 7 };
}

/// The moments of every basis function over one cell (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct CellMoments {
    len: usize,
    area: f64,
    mass: [f64; MAX_BASIS],
    first: [Point; MAX_BASIS],
    second: [f64; MAX_BASIS],
}

impl CellMoments {
    /// All-zero moments for `len` basis functions (an empty cell).
    pub fn zeros(len: usize) -> Self {
        assert!(len <= MAX_BASIS, "dimension {len} exceeds MAX_BASIS = {MAX_BASIS}");
        CellMoments {
            len,
            area: 0.0,
            mass: [0.0; MAX_BASIS],
            first: [Point::ORIGIN; MAX_BASIS],
            second: [0.0; MAX_BASIS],
        }
    }

    pub(crate) fn reset(&mut self, len: usize) {
        *self = Self::zeros(len);
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The cell's area.
    pub fn area(&self) -> f64 {
        self.area
    }

    /// `int_V K_j`.
    pub fn mass(&self) -> &[f64] {
        &self.mass[..self.len]
    }

    /// `int_V (q - p) K_j`.
    pub fn first(&self) -> &[Point] {
        &self.first[..self.len]
    }

    /// `int_V |q - p|^2 K_j`.
    pub fn second(&self) -> &[f64] {
        &self.second[..self.len]
    }

    /// `int_V K^T a` (M for the true a, M-hat for an estimate).
    pub fn weighted_mass(&self, a: &ParamVector) -> f64 {
        self.mass().iter().zip(a.as_slice()).map(|(m, w)| m * w).sum()
    }

    /// `int_V (q - p) K^T a`, that is `L - p M`.
    pub fn weighted_first(&self, a: &ParamVector) -> Point {
        self.first().iter().zip(a.as_slice()).fold(Point::ORIGIN, |acc, (f, w)| acc + *f * *w)
    }

    /// `int_V |q - p|^2 K^T a`.
    pub fn weighted_second(&self, a: &ParamVector) -> f64 {
        self.second().iter().zip(a.as_slice()).map(|(m, w)| m * w).sum()
    }

    /// The largest absolute difference to `other`, relative to the size of each moment kind
    /// (used by tests and benchmarks to report an integration error).
    pub fn relative_error(&self, reference: &CellMoments) -> f64 {
        fn rel(a: &[f64], b: &[f64]) -> f64 {
            let scale = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let diff = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            if scale == 0.0 {
                diff
            } else {
                diff / scale
            }
        }
        let fx = |m: &CellMoments| -> [f64; MAX_BASIS] {
            let mut o = [0.0; MAX_BASIS];
            for (o, f) in o.iter_mut().zip(m.first()) {
                *o = f.x;
            }
            o
        };
        let fy = |m: &CellMoments| -> [f64; MAX_BASIS] {
            let mut o = [0.0; MAX_BASIS];
            for (o, f) in o.iter_mut().zip(m.first()) {
                *o = f.y;
            }
            o
        };
        let first_scale = {
            let s = reference.first().iter().map(|f| f.x.abs().max(f.y.abs())).fold(0.0, f64::max);
            if s == 0.0 {
                1.0
            } else {
                s
            }
        };
        let first_err = fx(self)[..self.len]
            .iter()
            .zip(&fx(reference)[..self.len])
            .chain(fy(self)[..self.len].iter().zip(&fy(reference)[..self.len]))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / first_scale;
        rel(self.mass(), reference.mass()).max(first_err).max(rel(self.second(), reference.second()))
    }
}

/// Computes cell moments by a chosen method; holds the quadrature nodes.
#[derive(Clone, Debug)]
pub struct Integrator {
    method: IntegrationMethod,
    edge_rule: quadrature::Rule,
    /// Longest edge piece (in x or y extent) integrated with one Gauss-Legendre rule.
    segment: f64,
}

/// Gauss-Legendre points per edge piece of the exact method.
const EDGE_NODES: usize = 8;
/// Edge pieces are at most this many sigmas long.
const SEGMENT_SIGMAS: f64 = 2.0;

impl Integrator {
    pub fn new(method: IntegrationMethod, basis: &GaussianBasis) -> Self {
        Integrator {
            method,
            edge_rule: quadrature::Rule::new(EDGE_NODES),
            segment: SEGMENT_SIGMAS * basis.min_sigma(),
        }
    }

    pub fn method(&self) -> IntegrationMethod {
        self.method
    }

    /// The moments of `basis` over the convex counter-clockwise `cell`, about `origin`.
    pub fn integrate(&self, basis: &GaussianBasis, cell: &[Point], origin: Point, out: &mut CellMoments) {
        out.reset(basis.len());
        if cell.len() < 3 {
            return;
        }
        out.area = crate::geometry::polygon::area(cell);
        match self.method {
            IntegrationMethod::Exact => {
                exact::integrate(basis, &self.edge_rule, self.segment, cell, origin, out)
            }
            IntegrationMethod::Grid { points_per_side } => {
                grid::integrate(basis, points_per_side, cell, origin, out)
            }
        }
    }
}
