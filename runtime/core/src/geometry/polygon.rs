//! Operations on convex polygons given as counter-clockwise vertex slices.

use super::Point;
use alloc::vec::Vec;

/// Twice the signed area (positive for counter-clockwise vertices).
pub fn twice_signed_area(vertices: &[Point]) -> f64 {
    let n = vertices.len();
    if n < 3 {
        return 0.0;
    }
    // Relative to the first vertex, which keeps the sum well conditioned far from the origin.
    let o = vertices[0];
    let mut sum = 0.0;
    for k in 1..n - 1 {
        sum += (vertices[k] - o).cross(vertices[k + 1] - o);
    }
    sum
}

/// The area of a counter-clockwise polygon (0 for fewer than three vertices).
pub fn area(vertices: &[Point]) -> f64 {
    0.5 * twice_signed_area(vertices)
}

/// The area centroid, or `None` for a polygon of zero area.
pub fn centroid(vertices: &[Point]) -> Option<Point> {
    let n = vertices.len();
    if n < 3 {
        return None;
    }
    let o = vertices[0];
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for k in 1..n - 1 {
        let (u, v) = (vertices[k] - o, vertices[k + 1] - o);
        let c = u.cross(v);
        a2 += c;
        cx += c * (u.x + v.x);
        cy += c * (u.y + v.y);
    }
    (a2 > 0.0).then(|| Point::new(o.x + cx / (3.0 * a2), o.y + cy / (3.0 * a2)))
}

/// Whether `p` lies in the closed convex counter-clockwise polygon, allowing `tolerance` (a
/// distance) outside each edge.
pub fn contains(vertices: &[Point], p: Point, tolerance: f64) -> bool {
    let n = vertices.len();
    if n < 3 {
        return false;
    }
    (0..n).all(|k| {
        let a = vertices[k];
        let b = vertices[(k + 1) % n];
        let edge = b - a;
        // Signed distance of p to the left of the edge.
        edge.cross(p - a) >= -tolerance * edge.norm()
    })
}

/// Axis-aligned bounding box `(min, max)`; `None` for no vertices.
pub fn bounding_box(vertices: &[Point]) -> Option<(Point, Point)> {
    let first = *vertices.first()?;
    Some(vertices.iter().fold((first, first), |(lo, hi), v| {
        (Point::new(lo.x.min(v.x), lo.y.min(v.y)), Point::new(hi.x.max(v.x), hi.y.max(v.y)))
    }))
}

/// Clips a convex polygon to the half-plane `{q : normal . q <= offset}` (Sutherland-Hodgman),
/// writing the result into `out` (cleared first). Convexity and orientation are preserved.
pub fn clip_half_plane(input: &[Point], normal: Point, offset: f64, out: &mut Vec<Point>) {
    out.clear();
    let n = input.len();
    if n == 0 {
        return;
    }
    let side = |q: Point| normal.dot(q) - offset;
    let mut prev = input[n - 1];
    let mut prev_side = side(prev);
    for &cur in input {
        let cur_side = side(cur);
        let cur_in = cur_side <= 0.0;
        let prev_in = prev_side <= 0.0;
        if cur_in != prev_in {
            // The edge crosses the line: prev_side and cur_side have opposite signs, so the
            // denominator is non-zero and the parameter lies in [0, 1].
            let s = prev_side / (prev_side - cur_side);
            out.push(prev + (cur - prev) * s);
        }
        if cur_in {
            out.push(cur);
        }
        prev = cur;
        prev_side = cur_side;
    }
    if out.len() < 3 {
        out.clear();
    }
}
