//! Seeded generators shared by the integration tests, in the spirit of spade's `test_utilities`:
//! every random scene is a function of one `u64` seed, so a failing proptest case (which reports
//! its seed and size) can be replayed exactly.
//!
//! The generator is SplitMix64 (Steele, Lea, Flood 2014): small, fast, and good enough for test
//! inputs; no extra dependency is needed.

#![allow(dead_code)] // Each test binary uses a different subset.

use covey_core::geometry::{polygon, CellBuilder, Neighbour};
use covey_core::{Gaussian, GaussianBasis, NeighbourGraph, Point, Region};

/// Fixed seeds for the non-property tests.
pub const SEED: u64 = 0x5EED_C0FE_E000_0001;
pub const SEED2: u64 = 0x5EED_C0FE_E000_0002;

/// SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Log-uniform in [lo, hi) (both positive).
    pub fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
    }

    /// Uniform integer in lo..=hi.
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal deviate (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.unit(); // (0, 1]
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }

    pub fn point_in_box(&mut self, lo: Point, hi: Point) -> Point {
        Point::new(self.range(lo.x, hi.x), self.range(lo.y, hi.y))
    }
}

/// The convex hull (counter-clockwise, strictly convex: collinear points dropped) by Andrew's
/// monotone chain.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let turn = |o: Point, a: Point, b: Point| (a - o).cross(b - o);
    let mut hull: Vec<Point> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && turn(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // The last point of each chain starts the other.
    }
    hull
}

/// How a random region was made.
#[derive(Clone, Debug)]
pub struct RegionCase {
    pub region: Region,
    /// The vertex list exactly as passed to `Region::new`.
    pub input: Vec<Point>,
    /// Whether `input` was clockwise.
    pub clockwise: bool,
    /// A length scale of the region (about its half-diameter).
    pub scale: f64,
}

/// A random convex polygon: either the hull of random points in a box, or random angles on a
/// rotated ellipse; at a random scale (1e-2 .. 1e2) and offset from the origin, given to
/// `Region::new` in a random orientation and from a random starting vertex. Fat enough that the
/// area is at least 5% of diameter^2 (thin slivers get their own tests).
pub fn random_region(rng: &mut Rng) -> RegionCase {
    loop {
        let scale = rng.log_range(1e-2, 1e2);
        let centre = Point::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)) * scale;
        let mut vs: Vec<Point> = if rng.chance(0.5) {
            let k = rng.int(3, 24);
            let pts: Vec<Point> = (0..k)
                .map(|_| centre + Point::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * scale)
                .collect();
            convex_hull(&pts)
        } else {
            let k = rng.int(3, 24);
            let (rx, ry) = (rng.range(0.3, 1.0) * scale, rng.range(0.3, 1.0) * scale);
            let rot = rng.range(0.0, std::f64::consts::TAU);
            let mut angles: Vec<f64> = (0..k).map(|_| rng.range(0.0, std::f64::consts::TAU)).collect();
            angles.sort_by(f64::total_cmp);
            angles
                .iter()
                .map(|&t| {
                    let (x, y) = (rx * t.cos(), ry * t.sin());
                    centre + Point::new(x * rot.cos() - y * rot.sin(), x * rot.sin() + y * rot.cos())
                })
                .collect()
        };
        if vs.len() < 3 {
            continue;
        }
        let a = polygon::area(&vs);
        let d = diameter(&vs);
        if a.is_nan() || a < 0.05 * d * d {
            continue;
        }
        let start = rng.int(0, vs.len() - 1);
        vs.rotate_left(start);
        let clockwise = rng.chance(0.5);
        if clockwise {
            vs.reverse();
        }
        let region = Region::new(&vs).unwrap_or_else(|e| panic!("generated region {vs:?} rejected: {e}"));
        return RegionCase { region, input: vs, clockwise, scale };
    }
}

pub fn diameter(vs: &[Point]) -> f64 {
    vs.iter().flat_map(|a| vs.iter().map(move |b| (*a - *b).norm())).fold(0.0, f64::max)
}

/// A point uniformly distributed in the convex polygon (rejection from the bounding box).
pub fn point_in(rng: &mut Rng, vertices: &[Point]) -> Point {
    let (lo, hi) = polygon::bounding_box(vertices).expect("non-empty polygon");
    loop {
        let p = rng.point_in_box(lo, hi);
        if polygon::contains(vertices, p, 0.0) {
            return p;
        }
    }
}

/// `n` robots uniformly in `region`.
pub fn robots_in(rng: &mut Rng, region: &Region, n: usize) -> Vec<Point> {
    (0..n).map(|_| point_in(rng, region.vertices())).collect()
}

/// A random basis of `m` Gaussians, sigma in `sigma_range` (relative to `scale`), centres within
/// `reach * scale` of `centre` (so inside, outside, or far from a region of that scale).
pub fn random_basis(
    rng: &mut Rng,
    m: usize,
    centre: Point,
    scale: f64,
    reach: f64,
    sigma: (f64, f64),
) -> GaussianBasis {
    let gs: Vec<Gaussian> = (0..m)
        .map(|_| Gaussian {
            centre: centre + Point::new(rng.range(-reach, reach), rng.range(-reach, reach)) * scale,
            sigma: rng.range(sigma.0, sigma.1) * scale,
        })
        .collect();
    GaussianBasis::new(&gs).expect("valid random basis")
}

/// The Voronoi cells of all robots, each from its Delaunay neighbours in ascending id (as
/// `graph.neighbours(i)` gives them).
pub fn voronoi_cells(region: &Region, positions: &[Point]) -> (NeighbourGraph, Vec<Vec<Point>>) {
    let graph = NeighbourGraph::delaunay(positions).expect("finite positions triangulate");
    let mut builder = CellBuilder::new();
    let cells = (0..positions.len())
        .map(|i| {
            let nbs =
                graph.neighbours(i).iter().map(|&j| Neighbour { id: j, position: positions[j as usize] });
            builder.build(region, i as u32, positions[i], nbs).to_vec()
        })
        .collect();
    (graph, cells)
}

/// Robot `i`'s cell clipped by every other robot (ascending id): the brute-force definition.
pub fn brute_force_cell(region: &Region, positions: &[Point], i: usize) -> Vec<Point> {
    let nbs =
        (0..positions.len()).filter(|&j| j != i).map(|j| Neighbour { id: j as u32, position: positions[j] });
    CellBuilder::new().build(region, i as u32, positions[i], nbs).to_vec()
}

/// The index of the robot nearest to `q` (lowest id on ties) and the gap between the nearest and
/// second-nearest distances (infinite for one robot).
pub fn nearest(positions: &[Point], q: Point) -> (usize, f64) {
    let mut best = (usize::MAX, f64::INFINITY);
    let mut second = f64::INFINITY;
    for (i, p) in positions.iter().enumerate() {
        let d = (q - *p).norm();
        if d < best.1 {
            second = best.1;
            best = (i, d);
        } else if d < second {
            second = d;
        }
    }
    (best.0, second - best.1)
}

/// Whether the undirected graph is connected (breadth-first search from robot 0).
pub fn is_connected(graph: &NeighbourGraph) -> bool {
    let n = graph.len();
    if n == 0 {
        return true;
    }
    let mut seen = vec![false; n];
    let mut queue = vec![0usize];
    seen[0] = true;
    while let Some(i) = queue.pop() {
        for &j in graph.neighbours(i) {
            if !std::mem::replace(&mut seen[j as usize], true) {
                queue.push(j as usize);
            }
        }
    }
    seen.into_iter().all(|s| s)
}

/// An in-test swarm: one controller stepped for every robot, as the simulator does it, with a
/// double buffer (every robot's step k+1 is computed from the step-k states of all robots).
#[derive(Debug)]
pub struct Swarm {
    pub controller: covey_core::Controller,
    pub states: Vec<covey_core::RobotState>,
    pub adaptations: Vec<covey_core::Adaptation>,
    pub truth: covey_core::ParamVector,
    pub step: usize,
}

/// What one step of a [`Swarm`] saw at step k (before advancing).
#[derive(Debug)]
pub struct StepRecord {
    pub metrics: covey_core::SwarmMetrics,
    pub graph: NeighbourGraph,
    pub evaluations: Vec<covey_core::CellEvaluation>,
    pub controls: Vec<Point>,
}

impl Swarm {
    pub fn new(
        controller: covey_core::Controller,
        positions: &[Point],
        truth: covey_core::ParamVector,
    ) -> Self {
        let m = controller.basis().len();
        let states = positions.iter().map(|&p| controller.initial_state(p)).collect();
        let adaptations = positions.iter().map(|_| covey_core::Adaptation::new(m)).collect();
        Swarm { controller, states, adaptations, truth, step: 0 }
    }

    /// The neighbour states of robot `i` in ascending id order.
    pub fn neighbour_states(&self, graph: &NeighbourGraph, i: usize) -> Vec<covey_core::NeighbourState> {
        graph
            .neighbours(i)
            .iter()
            .map(|&j| covey_core::NeighbourState { id: j, state: self.states[j as usize] })
            .collect()
    }

    /// Evaluates every robot at the current step (graph, cells, moments, metrics).
    pub fn observe(&mut self) -> StepRecord {
        let positions: Vec<Point> = self.states.iter().map(|s| s.position).collect();
        let graph = NeighbourGraph::delaunay(&positions).expect("positions triangulate");
        let mut evaluations = Vec::with_capacity(self.states.len());
        let mut robot_metrics = Vec::with_capacity(self.states.len());
        for i in 0..self.states.len() {
            let nbs = self.neighbour_states(&graph, i);
            let eval = self.controller.evaluate(i as u32, &self.states[i], &nbs).expect("robot inside Q");
            robot_metrics.push(self.controller.metrics(&self.states[i], &eval, &nbs, &self.truth));
            evaluations.push(eval);
        }
        let metrics = covey_core::SwarmMetrics::from_robots(&robot_metrics);
        StepRecord { metrics, graph, evaluations, controls: Vec::new() }
    }

    /// One step: observe at step k, then advance every robot with its measurement phi(p_i) and
    /// t = k dt. Returns what was observed at step k.
    pub fn step(&mut self) -> StepRecord {
        let mut record = self.observe();
        let t = self.step as f64 * self.controller.params().dt;
        let mut next = self.states.clone();
        for (i, slot) in next.iter_mut().enumerate() {
            let nbs = self.neighbour_states(&record.graph, i);
            let own = self.states[i];
            let measurement = self.controller.basis().phi(own.position, &self.truth);
            let out = self
                .controller
                .advance(
                    i as u32,
                    t,
                    &own,
                    &record.evaluations[i],
                    &mut self.adaptations[i],
                    &nbs,
                    measurement,
                )
                .expect("a finite step");
            record.controls.push(out.control);
            *slot = out.next;
        }
        self.states = next;
        self.step += 1;
        record
    }
}

/// The paper's true parameters: a = [100, 0.1 x 7, 100].
pub fn paper_truth() -> covey_core::ParamVector {
    let mut a = covey_core::ParamVector::filled(9, 0.1);
    a.as_mut_slice()[0] = 100.0;
    a.as_mut_slice()[8] = 100.0;
    a
}

/// Dense Gaussian elimination with partial pivoting: an independent solver for the checks.
pub fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs())).unwrap();
        a.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = a[col].clone();
        for row in col + 1..n {
            let f = a[row][col] / pivot_row[col];
            for (x, y) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * y;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|c| a[row][c] * x[c]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x
}

/// How far `x` is from the KKT point of `min 1/2 x^T S x - rhs^T x` over `x >= lower`, relative
/// to the size of the terms: the worst of the bound's violation, a free entry's residual, a
/// bound entry's negative multiplier, and the complementarity product. 0 at the exact solution.
/// An entry counts as bound when it equals `lower` exactly.
pub fn kkt_violation(s: &[Vec<f64>], rhs: &[f64], lower: f64, x: &[f64]) -> f64 {
    let scale_x = x.iter().map(|v| v.abs()).fold(lower.abs(), f64::max);
    let mut worst = 0.0f64;
    for (j, row) in s.iter().enumerate() {
        let mu: f64 = row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() - rhs[j];
        let magnitude: f64 = row.iter().zip(x).map(|(a, b)| (a * b).abs()).sum::<f64>() + rhs[j].abs();
        let magnitude = magnitude.max(f64::MIN_POSITIVE);
        worst = worst.max((lower - x[j]).max(0.0) / scale_x);
        if x[j] == lower {
            worst = worst.max((-mu).max(0.0) / magnitude);
        } else {
            worst = worst.max(mu.abs() / magnitude);
        }
    }
    worst
}

/// The box-constrained minimiser by enumerating every set of bound entries (2^m solves): the
/// unique set whose face solution is feasible with non-negative multipliers. For small m only.
pub fn brute_force_box(s: &[Vec<f64>], rhs: &[f64], lower: f64) -> Vec<f64> {
    let m = rhs.len();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for set in 0u32..(1 << m) {
        let free: Vec<usize> = (0..m).filter(|&j| set & (1 << j) == 0).collect();
        let mut x = vec![lower; m];
        if !free.is_empty() {
            let a: Vec<Vec<f64>> = free.iter().map(|&r| free.iter().map(|&c| s[r][c]).collect()).collect();
            let b: Vec<f64> = free
                .iter()
                .map(|&r| {
                    rhs[r] - (0..m).filter(|&c| set & (1 << c) != 0).map(|c| s[r][c] * lower).sum::<f64>()
                })
                .collect();
            for (&j, v) in free.iter().zip(dense_solve(a, b)) {
                x[j] = v;
            }
        }
        // Among the candidate sets, keep the one closest to KKT (rounding can make an exact
        // zero multiplier or a free entry at the bound come out a few ulps on the wrong side).
        let violation = kkt_violation(s, rhs, lower, &x.iter().map(|&v| v.max(lower)).collect::<Vec<_>>())
            + (0..m).map(|j| (lower - x[j]).max(0.0)).sum::<f64>();
        if best.as_ref().is_none_or(|(v, _)| violation < *v) {
            best = Some((violation, x));
        }
    }
    best.expect("at least one set").1
}
