//! Exact cell integrals by Green's theorem.
//!
//! For f(x, y) with a closed-form antiderivative G in x (dG/dx = f), `int_V f dA = oint G dy` over
//! the counter-clockwise boundary. For a Gaussian the inner integral is an erf; what is left is a
//! smooth one-dimensional integral along each edge, done with Gauss-Legendre on pieces no longer
//! than about one sigma, which converges to rounding level.
//!
//! Two antiderivatives are used: `int_{-inf}^x f` (lower tail) and `-int_x^{inf} f` (upper tail).
//! Per Gaussian, the tail on the far side of the cell is chosen, so that G stays about as small as
//! the result and no cancellation between edges loses digits for cells far from a centre.
//!
//! In coordinates relative to the origin p, with u = x - a and E = exp(-u^2 / 2 s^2), the
//! antiderivatives of t^k exp(-(t - a)^2 / 2 s^2) for k = 0, 1, 2 are, for the lower tail
//! I0 = s sqrt(pi/2) erfc(-u / (s sqrt 2)), I1 = a I0 - s^2 E, I2 = (a^2 + s^2) I0 - s^2 (x + a) E,
//! and for the upper tail (J0 with erfc(+u/(s sqrt 2))) J1 = a J0 + s^2 E,
//! J2 = (a^2 + s^2) J0 + s^2 (x + a) E, taken with a minus sign.
//!
//! # Boundary layers
//! Along an edge, each Gaussian's terms behave like `exp(-(t - t0)^2 / 2 s^2)` in the arc length t,
//! with t0 the foot of its centre on the edge's line. When t0 lies a distance D beyond an end, the
//! integrand falls off from that end at the rate D / s^2: for a centre many sigmas away, a layer far
//! thinner than the sigma-sized pieces resolve (without this, a lone Gaussian 15-20 sigma from a
//! cell kept only three or four correct digits). Such an end gets graded pieces: the first spans
//! LAYER_DECAY e-folds of the fastest decay (8-point Gauss-Legendre integrates exp(-4 t) on [0, 1]
//! to 4e-14), each next one is LAYER_GROWTH times longer (the later pieces decay faster but hold
//! exponentially less), until they reach the regular length. A Gaussian whose peak in the cell lies
//! `gap` e-folds below the largest Gaussian's may have a relative error larger by e^gap, so its
//! first piece may span `gap / 2` more e-folds, and from LAYER_NEGLIGIBLE on it gets no layer at
//! all: bases centred around the cell (the paper's) get about 1% more pieces.

use super::quadrature::Rule;
use super::CellMoments;
use crate::basis::{GaussianBasis, MAX_BASIS};
use crate::geometry::Point;
use crate::math;

const SQRT_HALF_PI: f64 = 1.253_314_137_315_500_3;

/// Boundary layers: the decay (in e-folds) of a dominant Gaussian over the first graded piece.
const LAYER_DECAY: f64 = 4.0;
/// Boundary layers: each graded piece is this much longer than the one before.
const LAYER_GROWTH: f64 = 1.25;
/// Boundary layers: a Gaussian whose largest value in the cell is this many e-folds below the
/// largest Gaussian's is negligible (e^-46 ~ 1e-20) and gets no layer of its own.
const LAYER_NEGLIGIBLE: f64 = 46.0;

pub(super) fn integrate(
    basis: &GaussianBasis,
    rule: &Rule,
    segment: f64,
    cell: &[Point],
    origin: Point,
    out: &mut CellMoments,
) {
    let m = basis.len();
    let nx = basis.x_keys.len();
    let ny = basis.y_keys.len();
    // Per x key (relative centre a, sigma s): which tail, and constants.
    let mut a = [0.0; MAX_BASIS];
    let mut s = [0.0; MAX_BASIS];
    let mut inv_s_sqrt2 = [0.0; MAX_BASIS];
    let mut upper = [false; MAX_BASIS];
    let mean_x = cell.iter().map(|v| v.x - origin.x).sum::<f64>() / cell.len() as f64;
    for (k, key) in basis.x_keys.iter().enumerate() {
        a[k] = key.centre - origin.x;
        s[k] = key.sigma;
        inv_s_sqrt2[k] = 1.0 / (key.sigma * core::f64::consts::SQRT_2);
        upper[k] = mean_x > a[k];
    }
    let mut b = [0.0; MAX_BASIS];
    let mut inv_2s2_y = [0.0; MAX_BASIS];
    for (k, key) in basis.y_keys.iter().enumerate() {
        b[k] = key.centre - origin.y;
        inv_2s2_y[k] = 1.0 / (2.0 * key.sigma * key.sigma);
    }
    let mut scale = [0.0; MAX_BASIS];
    for (c, g) in scale.iter_mut().zip(basis.gaussians()) {
        *c = g.scale();
    }

    let (mut m0, mut m1x, mut m1y, mut m2) = ([0.0; MAX_BASIS], [0.0; MAX_BASIS], [0.0; MAX_BASIS], [0.0; MAX_BASIS]);
    let (mut i0, mut i1, mut i2) = ([0.0; MAX_BASIS], [0.0; MAX_BASIS], [0.0; MAX_BASIS]);
    let mut gy = [0.0; MAX_BASIS];

    // How much each Gaussian matters in this cell: the exponent of its largest value there, relative to
    // the largest over the basis (a gap in nats; see "Boundary layers" in the module docs).
    let mut gap = [0.0; MAX_BASIS];
    for (gap, g) in gap.iter_mut().zip(basis.gaussians()) {
        let r = distance_to_polygon(cell, g.centre);
        *gap = r * r / (2.0 * g.sigma * g.sigma);
    }
    let nearest = gap[..m].iter().copied().fold(f64::INFINITY, f64::min);
    for g in &mut gap[..m] {
        *g -= nearest;
    }

    let n = cell.len();
    for e in 0..n {
        let p0 = cell[e] - origin;
        let p1 = cell[(e + 1) % n] - origin;
        let d = p1 - p0;
        if d.y == 0.0 {
            continue; // dy = 0: a horizontal edge contributes nothing to oint G dy.
        }
        let extent = d.x.abs().max(d.y.abs());
        let pieces = math::ceil(extent / segment).max(1.0);
        let first = layer_starts(basis, &gap, origin, p0, d, pieces);
        let mut piece = |lo: f64, hi: f64, index: f64, count: f64| {
            for (t, w) in rule.points() {
                let tau = lo + (index + t) * (hi - lo) / count;
                let x = p0.x + tau * d.x;
                let y = p0.y + tau * d.y;
                let weight = w * d.y * (hi - lo) / count;
                for k in 0..nx {
                    let u = x - a[k];
                    let z = u * inv_s_sqrt2[k];
                    let ez = math::exp(-z * z);
                    let s2 = s[k] * s[k];
                    let a2s2 = a[k] * a[k] + s2;
                    if upper[k] {
                        let j0 = s[k] * SQRT_HALF_PI * math::erfc(z);
                        i0[k] = -j0;
                        i1[k] = -(a[k] * j0 + s2 * ez);
                        i2[k] = -(a2s2 * j0 + s2 * (x + a[k]) * ez);
                    } else {
                        let l0 = s[k] * SQRT_HALF_PI * math::erfc(-z);
                        i0[k] = l0;
                        i1[k] = a[k] * l0 - s2 * ez;
                        i2[k] = a2s2 * l0 - s2 * (x + a[k]) * ez;
                    }
                }
                for k in 0..ny {
                    let v = y - b[k];
                    gy[k] = math::exp(-v * v * inv_2s2_y[k]);
                }
                let yy = y * y;
                for j in 0..m {
                    let (kx, ky) = basis.key_of[j];
                    let g = weight * scale[j] * gy[ky];
                    let base = g * i0[kx];
                    m0[j] += base;
                    m1x[j] += g * i1[kx];
                    m1y[j] += base * y;
                    m2[j] += g * i2[kx] + base * yy;
                }
            }
        };
        // Graded pieces from each end that has a boundary layer (each layer at most half the edge),
        // then `pieces`-sized pieces between.
        let mut layer = [0.0_f64; 2];
        for side in 0..2 {
            let mut h = first[side];
            while h * pieces < 1.0 && layer[side] < 0.5 {
                let len = h.min(0.5 - layer[side]);
                let lo = if side == 0 { layer[side] } else { 1.0 - layer[side] - len };
                piece(lo, lo + len, 0.0, 1.0);
                layer[side] += len;
                h *= LAYER_GROWTH;
            }
        }
        let (lo, hi) = (layer[0], 1.0 - layer[1]);
        if hi > lo {
            let count = if layer == [0.0, 0.0] { pieces } else { math::ceil((hi - lo) * pieces).max(1.0) };
            for k in 0..count as usize {
                piece(lo, hi, k as f64, count);
            }
        }
    }
    for j in 0..m {
        out.mass[j] = m0[j];
        out.first[j] = Point::new(m1x[j], m1y[j]);
        out.second[j] = m2[j];
    }
}

/// Boundary layers: the first piece of each end's graded layer, as a fraction of the edge `d` from
/// `p0` (infinite: no layer at that end).
fn layer_starts(basis: &GaussianBasis, gap: &[f64], origin: Point, p0: Point, d: Point, pieces: f64) -> [f64; 2] {
    let length = d.norm();
    let dir = d * (1.0 / length);
    let mut first = [f64::INFINITY; 2];
    for (g, &gap) in basis.gaussians().iter().zip(gap) {
        if gap > LAYER_NEGLIGIBLE {
            continue;
        }
        // The foot of the centre on the edge's line, and how far beyond the nearer end it lies.
        let t0 = (g.centre - origin - p0).dot(dir);
        let (side, beyond) = if t0 < 0.0 { (0, -t0) } else { (1, t0 - length) };
        if beyond <= 0.0 {
            continue;
        }
        // Decay over the first piece: LAYER_DECAY for a dominant Gaussian, more for one that matters
        // less (its relative error may be larger by the same factor).
        let decay = LAYER_DECAY + gap / 2.0;
        let h = decay * g.sigma * g.sigma / (beyond * length);
        if h * pieces < 1.0 {
            first[side] = first[side].min(h);
        }
    }
    first
}

/// The distance from `q` to the convex counter-clockwise polygon (0 inside).
fn distance_to_polygon(cell: &[Point], q: Point) -> f64 {
    if crate::geometry::polygon::contains(cell, q, 0.0) {
        return 0.0;
    }
    let n = cell.len();
    (0..n)
        .map(|k| {
            let (a, b) = (cell[k], cell[(k + 1) % n]);
            let ab = b - a;
            let l2 = ab.norm_squared();
            let t = if l2 > 0.0 { ((q - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
            (q - (a + ab * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}
