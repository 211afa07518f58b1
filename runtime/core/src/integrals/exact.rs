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
//! # Centres beside the cell
//! The far-side tail keeps G small only if the centre's x lies outside the cell's x range. When it
//! lies inside that range but the centre is far above or below the cell (or beside a slanted cell),
//! the ray of G from some boundary points passes close to the centre: G there is larger than the
//! result by up to exp((dist^2 - dy^2) / 2 s^2) (dist: from the centre to the cell, dy: to the
//! cell's y range), and that much cancels between edges (a lone Gaussian 25 sigma above a cell came
//! out 24% off). Such a Gaussian, when the loss relative to the basis's largest moment would exceed
//! ROTATE_LOSS e-folds, is integrated alone in a rotated frame whose x axis points from the cell's
//! nearest point to the centre: the cell lies entirely on the near side, so the lower tail's rays
//! all run away from the centre. Gaussians are isotropic, so the formulas are the same.
//!
//! # Boundary layers
//! Along an edge, each Gaussian's terms behave like `exp(-(t - t0)^2 / 2 s^2)` in the arc length t,
//! with t0 the foot of its centre on the edge's line where G is in its tail, and like the y factor
//! alone, `exp(-(y(t) - b)^2 / 2 s^2)`, where G is saturated. When the foot of either lies a
//! distance D beyond an end, the integrand falls off from that end at the rate D / s_t^2 (s_t = s,
//! or s over the edge's y slope): for a centre many sigmas away, a layer far thinner than the
//! sigma-sized pieces resolve (without this, a lone Gaussian 15-20 sigma from a cell kept only three
//! or four correct digits). Such an end gets graded pieces: the first spans LAYER_DECAY e-folds of
//! the fastest decay (8-point Gauss-Legendre integrates exp(-4 t) on [0, 1] to 4e-14), each next one
//! is LAYER_GROWTH times longer (the later pieces decay faster but hold exponentially less), until
//! they reach the regular length. A Gaussian whose peak in the cell lies `gap` e-folds below the
//! largest Gaussian's may have a relative error larger by e^gap, so its first piece may span
//! `gap / 2` more e-folds, and from LAYER_NEGLIGIBLE on it gets no layer at all: bases centred
//! around the cell (the paper's) get about 1% more pieces; with the per-cell set-up (each centre's
//! nearest point of the cell) a paper cell costs about 13% more time than without either fix.

use super::quadrature::Rule;
use super::CellMoments;
use crate::basis::GaussianBasis;
use crate::geometry::Point;
use crate::linalg::MAX_BASIS;
use crate::math;

const SQRT_HALF_PI: f64 = 1.253_314_137_315_500_3;

/// Boundary layers: the decay (in e-folds) of a dominant Gaussian over the first graded piece.
const LAYER_DECAY: f64 = 4.0;
/// Boundary layers: each graded piece is this much longer than the one before.
const LAYER_GROWTH: f64 = 1.25;
/// Boundary layers: a Gaussian whose largest value in the cell is this many e-folds below the
/// largest Gaussian's is negligible (e^-46 ~ 1e-20) and gets no layer of its own.
const LAYER_NEGLIGIBLE: f64 = 46.0;
/// Centres beside the cell: the cancellation (in e-folds, relative to the largest moment) above
/// which a Gaussian is integrated in its own rotated frame (e^4.6 ~ 100).
const ROTATE_LOSS: f64 = 4.6;

/// The antiderivative keys of one pass, in the pass's frame: per x key the centre a relative to
/// the origin, its sigma and tail; per y key the centre b; and each Gaussian's pair of keys.
struct Keys {
    nx: usize,
    ny: usize,
    a: [f64; MAX_BASIS],
    s: [f64; MAX_BASIS],
    upper: [bool; MAX_BASIS],
    b: [f64; MAX_BASIS],
    s_y: [f64; MAX_BASIS],
    key_of: [(usize, usize); MAX_BASIS],
}

/// A rotation: frame coordinates of a vector d are (d . e1, d . e2).
#[derive(Clone, Copy)]
struct Frame {
    e1: Point,
    e2: Point,
}

impl Frame {
    const IDENTITY: Frame = Frame { e1: Point::new(1.0, 0.0), e2: Point::new(0.0, 1.0) };

    fn apply(&self, d: Point) -> Point {
        Point::new(d.dot(self.e1), d.dot(self.e2))
    }
}

/// Per Gaussian: the moments accumulated so far, and what the passes need to know of it.
struct Work {
    m0: [f64; MAX_BASIS],
    m1x: [f64; MAX_BASIS],
    m1y: [f64; MAX_BASIS],
    m2: [f64; MAX_BASIS],
    scale: [f64; MAX_BASIS],
    /// e-folds below the basis's largest peak in the cell (see "Boundary layers").
    gap: [f64; MAX_BASIS],
    /// e-folds below the basis's largest peak of G's saturated part (its y factor at the cell's y
    /// range), clamped at 0 (see "Centres beside the cell").
    gap_y: [f64; MAX_BASIS],
}

pub(super) fn integrate(
    basis: &GaussianBasis,
    rule: &Rule,
    segment: f64,
    cell: &[Point],
    origin: Point,
    out: &mut CellMoments,
) {
    let m = basis.len();
    let gaussians = basis.gaussians();
    let mut work = Work {
        m0: [0.0; MAX_BASIS],
        m1x: [0.0; MAX_BASIS],
        m1y: [0.0; MAX_BASIS],
        m2: [0.0; MAX_BASIS],
        scale: [0.0; MAX_BASIS],
        gap: [0.0; MAX_BASIS],
        gap_y: [0.0; MAX_BASIS],
    };
    // How much each Gaussian matters in this cell: the exponent of its largest value there, relative
    // to the largest over the basis (a gap in nats).
    let mut nearest = [Point::ORIGIN; MAX_BASIS];
    let mut dist = [0.0; MAX_BASIS];
    for (j, g) in gaussians.iter().enumerate() {
        work.scale[j] = g.scale();
        let (d, q) = nearest_point(cell, g.centre);
        (dist[j], nearest[j]) = (d, q);
        work.gap[j] = d * d / (2.0 * g.sigma * g.sigma);
    }
    let closest = work.gap[..m].iter().copied().fold(f64::INFINITY, f64::min);
    let (lo, hi) = crate::geometry::polygon::bounding_box(cell).unwrap_or((origin, origin));
    let mut rotate = [false; MAX_BASIS];
    for (j, g) in gaussians.iter().enumerate() {
        work.gap[j] -= closest;
        let dy = (lo.y - g.centre.y).max(g.centre.y - hi.y).max(0.0);
        let gap_y = dy * dy / (2.0 * g.sigma * g.sigma) - closest;
        work.gap_y[j] = gap_y.max(0.0);
        let in_x_range = lo.x <= g.centre.x && g.centre.x <= hi.x;
        rotate[j] = in_x_range && dist[j] > 0.0 && work.gap[j] <= LAYER_NEGLIGIBLE && -gap_y > ROTATE_LOSS;
    }

    // The Gaussians that need no rotation, in one pass sharing the basis's separable keys.
    let mut keys = Keys {
        nx: basis.x_keys.len(),
        ny: basis.y_keys.len(),
        a: [0.0; MAX_BASIS],
        s: [0.0; MAX_BASIS],
        upper: [false; MAX_BASIS],
        b: [0.0; MAX_BASIS],
        s_y: [0.0; MAX_BASIS],
        key_of: [(0, 0); MAX_BASIS],
    };
    let mean_x = cell.iter().map(|v| v.x - origin.x).sum::<f64>() / cell.len() as f64;
    for (k, key) in basis.x_keys.iter().enumerate() {
        keys.a[k] = key.centre - origin.x;
        keys.s[k] = key.sigma;
        keys.upper[k] = mean_x > keys.a[k];
    }
    for (k, key) in basis.y_keys.iter().enumerate() {
        keys.b[k] = key.centre - origin.y;
        keys.s_y[k] = key.sigma;
    }
    keys.key_of[..m].copy_from_slice(&basis.key_of);
    let mut members = [false; MAX_BASIS];
    for j in 0..m {
        members[j] = !rotate[j];
    }
    pass(&keys, &members[..m], &mut work, rule, segment, cell, origin, Frame::IDENTITY);

    // Each Gaussian beside the cell alone, in the frame whose x axis points from the cell to it.
    for (j, g) in gaussians.iter().enumerate() {
        if !rotate[j] {
            continue;
        }
        let e1 = (g.centre - nearest[j]) * (1.0 / dist[j]);
        let frame = Frame { e1, e2: Point::new(-e1.y, e1.x) };
        let centre = frame.apply(g.centre - origin);
        keys.nx = 1;
        keys.ny = 1;
        (keys.a[0], keys.s[0], keys.upper[0]) = (centre.x, g.sigma, false);
        (keys.b[0], keys.s_y[0]) = (centre.y, g.sigma);
        keys.key_of[j] = (0, 0);
        let mut only = [false; MAX_BASIS];
        only[j] = true;
        pass(&keys, &only[..m], &mut work, rule, segment, cell, origin, frame);
        // Back to the plane's axes: q - p = u e1 + v e2.
        let first = e1 * work.m1x[j] + frame.e2 * work.m1y[j];
        (work.m1x[j], work.m1y[j]) = (first.x, first.y);
    }

    for j in 0..m {
        out.mass[j] = work.m0[j];
        out.first[j] = Point::new(work.m1x[j], work.m1y[j]);
        out.second[j] = work.m2[j];
    }
}

/// Green's theorem over the cell, in `frame`, for the Gaussians of `members`, accumulated into
/// `work` (first moments in the frame's axes).
#[allow(clippy::too_many_arguments)]
fn pass(
    keys: &Keys,
    members: &[bool],
    work: &mut Work,
    rule: &Rule,
    segment: f64,
    cell: &[Point],
    origin: Point,
    frame: Frame,
) {
    let (nx, ny) = (keys.nx, keys.ny);
    let (a, s, upper, b) = (&keys.a, &keys.s, &keys.upper, &keys.b);
    let mut inv_s_sqrt2 = [0.0; MAX_BASIS];
    for (inv, s) in inv_s_sqrt2[..nx].iter_mut().zip(s) {
        *inv = 1.0 / (s * core::f64::consts::SQRT_2);
    }
    let mut inv_2s2_y = [0.0; MAX_BASIS];
    for (inv, s) in inv_2s2_y[..ny].iter_mut().zip(&keys.s_y) {
        *inv = 1.0 / (2.0 * s * s);
    }
    let (mut i0, mut i1, mut i2) = ([0.0; MAX_BASIS], [0.0; MAX_BASIS], [0.0; MAX_BASIS]);
    let mut gy = [0.0; MAX_BASIS];
    let Work { m0, m1x, m1y, m2, scale, gap, gap_y } = work;
    let (gap, gap_y) = (&*gap, &*gap_y);
    let mut list = [0usize; MAX_BASIS];
    let mut count = 0;
    for (j, _) in members.iter().enumerate().filter(|(_, &member)| member) {
        list[count] = j;
        count += 1;
    }
    let list = &list[..count];
    // Per Gaussian, the first graded piece's decay times sigma^2, for the tail and saturated models
    // of "Boundary layers" (infinite: negligible, no layer).
    let (mut tail, mut saturated) = ([f64::INFINITY; MAX_BASIS], [f64::INFINITY; MAX_BASIS]);
    for &j in list {
        let s2 = s[keys.key_of[j].0] * s[keys.key_of[j].0];
        if gap[j] <= LAYER_NEGLIGIBLE {
            tail[j] = (LAYER_DECAY + gap[j] / 2.0) * s2;
        }
        if gap[j] <= LAYER_NEGLIGIBLE && gap_y[j] <= LAYER_NEGLIGIBLE {
            saturated[j] = (LAYER_DECAY + gap_y[j] / 2.0) * s2;
        }
    }

    let n = cell.len();
    for e in 0..n {
        let p0 = frame.apply(cell[e] - origin);
        let p1 = frame.apply(cell[(e + 1) % n] - origin);
        let d = p1 - p0;
        if d.y == 0.0 {
            continue; // dy = 0: a horizontal edge contributes nothing to oint G dy.
        }
        let extent = d.x.abs().max(d.y.abs());
        let pieces = math::ceil(extent / segment).max(1.0);
        let first = layer_starts(keys, list, &tail, &saturated, p0, d, pieces);
        for (start, len) in EdgePieces::new(first, pieces) {
            let dy_len = d.y * len;
            for (t, w) in rule.points() {
                let tau = start + t * len;
                let x = p0.x + tau * d.x;
                let y = p0.y + tau * d.y;
                let weight = w * dy_len;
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
                for &j in list {
                    let (kx, ky) = keys.key_of[j];
                    let g = weight * scale[j] * gy[ky];
                    let base = g * i0[kx];
                    m0[j] += base;
                    m1x[j] += g * i1[kx];
                    m1y[j] += base * y;
                    m2[j] += g * i2[kx] + base * yy;
                }
            }
        }
    }
}

/// The pieces of one edge as (start, length) fractions of it: graded pieces from each end with a
/// boundary layer (first length `first[side]`, each LAYER_GROWTH times longer, until a regular
/// piece is shorter; each layer at most half the edge), then `pieces` regular pieces between.
struct EdgePieces {
    next: [f64; 2],
    done: [f64; 2],
    side: usize,
    middle: (f64, f64, f64),
    index: f64,
    pieces: f64,
}

impl EdgePieces {
    fn new(first: [f64; 2], pieces: f64) -> Self {
        // Where the end layer stops, so that the regular pieces know their span.
        let (mut h, mut end) = (first[1], 0.0);
        while h * pieces < 1.0 && end < 0.5 {
            end += h.min(0.5 - end);
            h *= LAYER_GROWTH;
        }
        let (mut h, mut start) = (first[0], 0.0);
        while h * pieces < 1.0 && start < 0.5 {
            start += h.min(0.5 - start);
            h *= LAYER_GROWTH;
        }
        let (lo, hi) = (start, 1.0 - end);
        let count = if start == 0.0 && end == 0.0 {
            pieces
        } else if hi > lo {
            math::ceil((hi - lo) * pieces).max(1.0)
        } else {
            0.0
        };
        EdgePieces { next: first, done: [0.0; 2], side: 0, middle: (lo, hi, count), index: 0.0, pieces }
    }
}

impl Iterator for EdgePieces {
    type Item = (f64, f64);

    fn next(&mut self) -> Option<(f64, f64)> {
        while self.side < 2 {
            let s = self.side;
            let h = self.next[s];
            if h * self.pieces < 1.0 && self.done[s] < 0.5 {
                let len = h.min(0.5 - self.done[s]);
                let start = if s == 0 { self.done[s] } else { 1.0 - self.done[s] - len };
                self.done[s] += len;
                self.next[s] = h * LAYER_GROWTH;
                return Some((start, len));
            }
            self.side += 1;
        }
        let (lo, hi, count) = self.middle;
        if self.index < count {
            let len = (hi - lo) / count;
            let start = lo + self.index * len;
            self.index += 1.0;
            return Some((start, len));
        }
        None
    }
}

/// Boundary layers: the first piece of each end's graded layer, as a fraction of the edge `d` from
/// `p0` (infinite: no layer at that end), for the Gaussians `list` with the first pieces' decays
/// times sigma^2 `tail` and `saturated`. Divides only where a layer is needed.
fn layer_starts(
    keys: &Keys,
    list: &[usize],
    tail: &[f64; MAX_BASIS],
    saturated: &[f64; MAX_BASIS],
    p0: Point,
    d: Point,
    pieces: f64,
) -> [f64; 2] {
    let length = d.norm();
    let dir = d * (1.0 / length);
    let slope = 1.0 / dir.y; // dt / dy along the edge (horizontal edges never get here)
    let mut first = [f64::INFINITY; 2];
    // A foot at `foot` (arc length) of a Gaussian of width^2 `spread` (times the decay): a layer
    // at the nearer end if its first piece is shorter than a regular one.
    let mut consider = |foot: f64, spread: f64| {
        let (side, beyond) = if foot < 0.0 { (0, -foot) } else { (1, foot - length) };
        if beyond * length > spread * pieces {
            first[side] = first[side].min(spread / (beyond * length));
        }
    };
    for &j in list {
        let (kx, ky) = keys.key_of[j];
        // Where G is in its tail: the foot of the centre on the edge's line, width sigma.
        consider((keys.a[kx] - p0.x) * dir.x + (keys.b[ky] - p0.y) * dir.y, tail[j]);
        // Where G is saturated: the y factor alone, a Gaussian of width sigma / |dir.y| in t.
        consider((keys.b[ky] - p0.y) * slope, saturated[j] * slope * slope);
    }
    first
}

/// The distance from `q` to the convex counter-clockwise polygon and the polygon's point nearest
/// to `q` (`q` itself inside).
fn nearest_point(cell: &[Point], q: Point) -> (f64, Point) {
    let n = cell.len();
    let mut inside = true;
    let mut best = (f64::INFINITY, q);
    for k in 0..n {
        let (a, b) = (cell[k], cell[(k + 1) % n]);
        let ab = b - a;
        if ab.cross(q - a) >= 0.0 {
            continue; // q is on the inner side of this edge, whose nearest point is no nearer.
        }
        inside = false;
        let l2 = ab.norm_squared();
        let t = if l2 > 0.0 { ((q - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
        let p = a + ab * t;
        let d2 = (q - p).norm_squared();
        if d2 < best.0 {
            best = (d2, p);
        }
    }
    if inside {
        (0.0, q)
    } else {
        (math::sqrt(best.0), best.1)
    }
}
