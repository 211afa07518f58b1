//! A brute-force reference for the cell integrals: a fan of triangles, each cut into 4^level
//! sub-triangles, each integrated with a collapsed (Duffy) tensor Gauss-Legendre rule evaluating
//! K(q) directly. Slow and independent of the Green's-theorem code; tests and benchmarks measure the
//! other methods against it.

use super::quadrature::Rule;
use super::CellMoments;
use crate::basis::GaussianBasis;
use crate::geometry::Point;

/// Reference moments of `basis` over the convex `cell` about `origin`.
pub fn moments(
    basis: &GaussianBasis,
    cell: &[Point],
    origin: Point,
    level: u32,
    order: usize,
) -> CellMoments {
    let mut out = CellMoments::zeros(basis.len());
    if cell.len() < 3 {
        return out;
    }
    out.area = crate::geometry::polygon::area(cell);
    let rule = Rule::new(order);
    for k in 1..cell.len() - 1 {
        triangle(basis, &rule, [cell[0], cell[k], cell[k + 1]], origin, level, &mut out);
    }
    out
}

fn triangle(
    basis: &GaussianBasis,
    rule: &Rule,
    t: [Point; 3],
    origin: Point,
    level: u32,
    out: &mut CellMoments,
) {
    if level > 0 {
        let (m01, m12, m20) = (t[0].midpoint(t[1]), t[1].midpoint(t[2]), t[2].midpoint(t[0]));
        for sub in [[t[0], m01, m20], [m01, t[1], m12], [m20, m12, t[2]], [m01, m12, m20]] {
            triangle(basis, rule, sub, origin, level - 1, out);
        }
        return;
    }
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let jac = e1.cross(e2).abs();
    // q = t0 + u e1 + v (1 - u) e2 over the unit square, Jacobian jac (1 - u).
    for (u, wu) in rule.points() {
        for (v, wv) in rule.points() {
            let q = t[0] + e1 * u + e2 * (v * (1.0 - u));
            let w = wu * wv * jac * (1.0 - u);
            let r = q - origin;
            for (j, g) in basis.gaussians().iter().enumerate() {
                let k = g.eval(q) * w;
                out.mass[j] += k;
                out.first[j] = out.first[j] + r * k;
                out.second[j] += r.norm_squared() * k;
            }
        }
    }
}
