use super::{polygon, Point};
use crate::error::RegionError;
use alloc::vec::Vec;

/// The environment Q: a validated convex polygon, stored counter-clockwise without repeated or
/// collinear vertices.
#[derive(Clone, Debug, PartialEq)]
pub struct Region {
    vertices: Vec<Point>,
    area: f64,
    diameter: f64,
}

impl Region {
    /// Validates `vertices` as a convex polygon. Either orientation is accepted; vertices that are
    /// collinear with their neighbours are dropped.
    ///
    /// # Errors
    /// Fewer than three vertices, non-finite coordinates, repeated vertices, zero area, a reflex
    /// corner, or a self-intersecting (multiply winding) outline.
    pub fn new(vertices: &[Point]) -> Result<Self, RegionError> {
        if vertices.len() < 3 {
            return Err(RegionError::TooFewVertices { count: vertices.len() });
        }
        if let Some(index) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(RegionError::NonFinite { index });
        }
        let n = vertices.len();
        let scale = vertices
            .iter()
            .flat_map(|a| vertices.iter().map(move |b| (*a - *b).norm()))
            .fold(0.0_f64, f64::max);
        if scale == 0.0 {
            return Err(RegionError::Degenerate);
        }
        for k in 0..n {
            if (vertices[(k + 1) % n] - vertices[k]).norm() <= 1e-12 * scale {
                return Err(RegionError::RepeatedVertex { index: (k + 1) % n });
            }
        }
        let mut vs: Vec<Point> = vertices.to_vec();
        if polygon::twice_signed_area(&vs) < 0.0 {
            vs.reverse();
        }
        // Drop vertices collinear with their neighbours (relative tolerance on the turn).
        let tol = 1e-12 * scale * scale;
        let mut kept: Vec<Point> = Vec::with_capacity(vs.len());
        let mut spike = None;
        for k in 0..vs.len() {
            let prev = vs[(k + vs.len() - 1) % vs.len()];
            let next = vs[(k + 1) % vs.len()];
            let (e0, e1) = (vs[k] - prev, next - vs[k]);
            if e0.cross(e1).abs() > tol {
                kept.push(vs[k]);
            } else if e0.dot(e1) < 0.0 && spike.is_none() {
                // A spike: the outline runs out along a line and back.
                spike = Some(vertices.iter().position(|v| *v == vs[k]).unwrap_or(k));
            }
        }
        if kept.len() < 3 {
            return Err(RegionError::Degenerate);
        }
        if let Some(index) = spike {
            return Err(RegionError::NotConvex { index });
        }
        let m = kept.len();
        let mut turning = 0.0;
        for k in 0..m {
            let prev = kept[(k + m - 1) % m];
            let next = kept[(k + 1) % m];
            let (e0, e1) = (kept[k] - prev, next - kept[k]);
            let turn = e0.cross(e1);
            if turn < 0.0 {
                // The index in the caller's list of the offending corner.
                let index = vertices.iter().position(|v| *v == kept[k]).unwrap_or(k);
                return Err(RegionError::NotConvex { index });
            }
            turning += crate::math::atan2(turn, e0.dot(e1));
        }
        // A star polygon turns left at every corner but winds more than once.
        if (turning - 2.0 * core::f64::consts::PI).abs() > 1e-6 {
            return Err(RegionError::SelfIntersecting);
        }
        let area = polygon::area(&kept);
        if area <= 1e-14 * scale * scale {
            return Err(RegionError::Degenerate);
        }
        Ok(Region { vertices: kept, area, diameter: scale })
    }

    /// The unit square `[0, 1]^2`, the paper's environment.
    pub fn unit_square() -> Self {
        let square = [Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 1.0), Point::new(0.0, 1.0)];
        Region::new(&square).expect("the unit square is convex")
    }

    /// Counter-clockwise vertices.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }

    pub fn area(&self) -> f64 {
        self.area
    }

    /// The largest distance between two vertices.
    pub fn diameter(&self) -> f64 {
        self.diameter
    }

    /// The tolerance used for "inside": a point this far outside still counts as inside, to
    /// absorb rounding in positions computed on the boundary.
    pub fn tolerance(&self) -> f64 {
        1e-9 * self.diameter
    }

    /// Whether `p` lies in Q (closed, with [`Region::tolerance`]).
    pub fn contains(&self, p: Point) -> bool {
        p.is_finite() && polygon::contains(&self.vertices, p, self.tolerance())
    }

    /// `(min, max)` corners of the bounding box.
    pub fn bounding_box(&self) -> (Point, Point) {
        polygon::bounding_box(&self.vertices).expect("a region has vertices")
    }
}
