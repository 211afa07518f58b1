//! The paper's integration: the cell's bounding box cut into an n x n grid, the integrand summed at
//! the centres of the grid rectangles that lie in the cell, each weighted by the rectangle's area.

use super::CellMoments;
use crate::basis::GaussianBasis;
use crate::geometry::{polygon, Point};

pub(super) fn integrate(
    basis: &GaussianBasis,
    n: usize,
    cell: &[Point],
    origin: Point,
    out: &mut CellMoments,
) {
    let Some((lo, hi)) = polygon::bounding_box(cell) else {
        return;
    };
    let n = n.max(1);
    let (hx, hy) = ((hi.x - lo.x) / n as f64, (hi.y - lo.y) / n as f64);
    let area = hx * hy;
    for iy in 0..n {
        for ix in 0..n {
            let q = Point::new(lo.x + (ix as f64 + 0.5) * hx, lo.y + (iy as f64 + 0.5) * hy);
            if !polygon::contains(cell, q, 0.0) {
                continue;
            }
            let r = q - origin;
            let r2 = r.norm_squared();
            for (j, g) in basis.gaussians().iter().enumerate() {
                let k = g.eval(q) * area;
                out.mass[j] += k;
                out.first[j] = out.first[j] + r * k;
                out.second[j] += r2 * k;
            }
        }
    }
}
