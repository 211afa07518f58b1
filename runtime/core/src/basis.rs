//! The sensory basis K(q): Gaussians as the paper's eq. (28).

use crate::error::BasisError;
use crate::geometry::Point;
use crate::linalg::{ParamVector, MAX_BASIS};
use alloc::vec::Vec;

/// One basis function `K(q) = exp(-|q - centre|^2 / (2 sigma^2)) / (sigma sqrt(2 pi))`.
///
/// The normalisation is the paper's as printed (one-dimensional), not `1/(2 pi sigma^2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gaussian {
    pub centre: Point,
    pub sigma: f64,
}

impl Gaussian {
    /// The normalisation constant `1 / (sigma sqrt(2 pi))`.
    pub fn scale(&self) -> f64 {
        1.0 / (self.sigma * crate::math::sqrt(2.0 * core::f64::consts::PI))
    }

    pub fn eval(&self, q: Point) -> f64 {
        let d = q - self.centre;
        self.scale() * crate::math::exp(-d.norm_squared() / (2.0 * self.sigma * self.sigma))
    }
}

/// A separable factor shared by several Gaussians: a centre coordinate with its sigma. Gaussians on
/// a grid share them, which lets the cell integrals evaluate each transcendental once per point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct AxisKey {
    pub centre: f64,
    pub sigma: f64,
}

/// The vector of basis functions K, known to every robot.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianBasis {
    gaussians: Vec<Gaussian>,
    pub(crate) x_keys: Vec<AxisKey>,
    pub(crate) y_keys: Vec<AxisKey>,
    /// For each Gaussian, its (x key, y key).
    pub(crate) key_of: Vec<(usize, usize)>,
}

impl GaussianBasis {
    /// # Errors
    /// No Gaussians, more than [`MAX_BASIS`], a non-finite centre, or a sigma that is not positive
    /// and finite.
    pub fn new(gaussians: &[Gaussian]) -> Result<Self, BasisError> {
        if gaussians.is_empty() {
            return Err(BasisError::Empty);
        }
        if gaussians.len() > MAX_BASIS {
            return Err(BasisError::TooMany { count: gaussians.len(), max: MAX_BASIS });
        }
        for (index, g) in gaussians.iter().enumerate() {
            if !g.centre.is_finite() {
                return Err(BasisError::NonFiniteCentre { index });
            }
            if !(g.sigma.is_finite() && g.sigma > 0.0) {
                return Err(BasisError::BadSigma { index, sigma: g.sigma });
            }
        }
        let mut x_keys: Vec<AxisKey> = Vec::new();
        let mut y_keys: Vec<AxisKey> = Vec::new();
        let mut key_of = Vec::with_capacity(gaussians.len());
        let intern = |keys: &mut Vec<AxisKey>, key: AxisKey| {
            keys.iter().position(|k| *k == key).unwrap_or_else(|| {
                keys.push(key);
                keys.len() - 1
            })
        };
        for g in gaussians {
            let kx = intern(&mut x_keys, AxisKey { centre: g.centre.x, sigma: g.sigma });
            let ky = intern(&mut y_keys, AxisKey { centre: g.centre.y, sigma: g.sigma });
            key_of.push((kx, ky));
        }
        Ok(GaussianBasis { gaussians: gaussians.to_vec(), x_keys, y_keys, key_of })
    }

    /// Gaussians of one `sigma` centred on the middles of an `nx` x `ny` grid over the box
    /// `min`..`max` (the paper: 3 x 3 over the unit square, sigma 0.18).
    ///
    /// # Errors
    /// As [`GaussianBasis::new`].
    pub fn grid(min: Point, max: Point, nx: usize, ny: usize, sigma: f64) -> Result<Self, BasisError> {
        let mut gs = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                let cx = min.x + (max.x - min.x) * (ix as f64 + 0.5) / nx as f64;
                let cy = min.y + (max.y - min.y) * (iy as f64 + 0.5) / ny as f64;
                gs.push(Gaussian { centre: Point::new(cx, cy), sigma });
            }
        }
        Self::new(&gs)
    }

    /// The paper's basis: 9 Gaussians, sigma 0.18, on the 3 x 3 grid of the unit square, ordered
    /// row by row from the lower left.
    pub fn paper() -> Self {
        Self::grid(Point::new(0.0, 0.0), Point::new(1.0, 1.0), 3, 3, 0.18)
            .expect("the paper's basis is valid")
    }

    /// m, the number of basis functions.
    pub fn len(&self) -> usize {
        self.gaussians.len()
    }

    pub fn is_empty(&self) -> bool {
        self.gaussians.is_empty()
    }

    pub fn gaussians(&self) -> &[Gaussian] {
        &self.gaussians
    }

    /// The smallest sigma (sets the quadrature's segment length).
    pub fn min_sigma(&self) -> f64 {
        self.gaussians.iter().map(|g| g.sigma).fold(f64::INFINITY, f64::min)
    }

    /// K(q).
    pub fn eval(&self, q: Point) -> ParamVector {
        let mut k = ParamVector::zeros(self.len());
        for (o, g) in k.as_mut_slice().iter_mut().zip(&self.gaussians) {
            *o = g.eval(q);
        }
        k
    }

    /// phi(q) = K(q)^T a.
    ///
    /// # Panics
    /// If `a` has another dimension than the basis.
    pub fn phi(&self, q: Point, a: &ParamVector) -> f64 {
        assert_eq!(a.len(), self.len(), "parameter vector of the wrong dimension");
        self.eval(q).dot(a)
    }
}
