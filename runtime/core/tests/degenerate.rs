//! Degenerate inputs (requirement 8, geometry and controller side): one robot, two robots,
//! collinear robots, coincident robots, robots on the boundary and on a vertex, a robot outside Q.
//! None may panic, and each must give the sensible answer.

mod common;

use common::{random_region, robots_in, voronoi_cells, Rng, SEED};
use covey_core::geometry::polygon;
use covey_core::{
    Adaptation, Controller, ControllerParams, GaussianBasis, IntegrationMethod, NeighbourGraph,
    NeighbourState, Point, Region, RobotState, StepError,
};
use proptest::prelude::*;

fn paper_controller() -> Controller {
    let basis = GaussianBasis::paper();
    let params = ControllerParams::paper_consensus(basis.len());
    Controller::new(Region::unit_square(), basis, params, IntegrationMethod::Exact).unwrap()
}

/// Evaluates and advances every robot once (estimates at a_min, one entry raised by 10), checking that
/// nothing fails, every control is finite and every next position is in Q.
fn step_all(ctl: &mut Controller, positions: &[Point]) -> Vec<(covey_core::CellEvaluation, Point)> {
    let graph = NeighbourGraph::delaunay(positions).unwrap();
    let states: Vec<RobotState> = positions
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let mut s = ctl.initial_state(p);
            s.estimate.as_mut_slice()[i % 9] += 10.0;
            s
        })
        .collect();
    let truth = common::paper_truth();
    let mut out = Vec::new();
    for (i, own) in states.iter().enumerate() {
        let nbs: Vec<NeighbourState> = graph
            .neighbours(i)
            .iter()
            .map(|&j| NeighbourState { id: j, state: states[j as usize] })
            .collect();
        let eval = ctl.evaluate(i as u32, own, &nbs).expect("robot in Q");
        assert!(eval.estimated_mass.is_finite() && eval.estimated_mass >= 0.0);
        let phi = ctl.basis().phi(own.position, &truth);
        let mut adaptation = Adaptation::new(9);
        let step = ctl.advance(i as u32, 0.0, own, &eval, &mut adaptation, &nbs, phi).expect("finite step");
        assert!(step.control.is_finite(), "robot {i}: control {:?}", step.control);
        assert!(step.next.estimate.is_finite());
        assert!(ctl.region().contains(step.next.position), "robot {i} left Q: {:?}", step.next.position);
        out.push((eval, step.control));
    }
    out
}

#[test]
fn one_robot_gets_the_whole_region() {
    let mut rng = Rng::new(SEED);
    for _ in 0..20 {
        let case = random_region(&mut rng);
        let p = robots_in(&mut rng, &case.region, 1);
        let (graph, cells) = voronoi_cells(&case.region, &p);
        assert_eq!(graph.neighbours(0), &[] as &[u32]);
        assert_eq!(cells[0], case.region.vertices());
    }
    let mut ctl = paper_controller();
    let evals = step_all(&mut ctl, &[Point::new(0.3, 0.7)]);
    assert_eq!(evals[0].0.moments.area(), 1.0);
    assert_eq!(ctl.last_cell(), Region::unit_square().vertices());
}

#[test]
fn two_robots_split_the_region_at_their_bisector() {
    let mut rng = Rng::new(SEED);
    for _ in 0..50 {
        let case = random_region(&mut rng);
        let p = robots_in(&mut rng, &case.region, 2);
        let (graph, cells) = voronoi_cells(&case.region, &p);
        assert_eq!(graph.neighbours(0), &[1]);
        assert_eq!(graph.neighbours(1), &[0]);
        let total = polygon::area(&cells[0]) + polygon::area(&cells[1]);
        assert!((total - case.region.area()).abs() <= 1e-12 * case.region.area());
        let tol = 1e-12 * case.region.diameter();
        for (i, cell) in cells.iter().enumerate() {
            let (own, other) = (p[i], p[1 - i]);
            for v in cell {
                assert!(
                    (*v - own).norm() <= (*v - other).norm() + tol,
                    "vertex {v:?} of cell {i} is nearer the other robot"
                );
            }
        }
    }
}

#[test]
fn collinear_robots_form_a_path_with_strip_cells() {
    // In the unit square, on a horizontal line: the cells are the vertical strips between the
    // midpoints, and the graph is the path in x order.
    let mut rng = Rng::new(SEED);
    for n in [2usize, 3, 5, 12, 40] {
        let y = rng.range(0.0, 1.0);
        let p: Vec<Point> = (0..n).map(|_| Point::new(rng.range(0.0, 1.0), y)).collect();
        let (graph, cells) = voronoi_cells(&Region::unit_square(), &p);
        assert_eq!(graph.sanity_check(), Ok(()));
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| p[a].x.total_cmp(&p[b].x));
        for (rank, &i) in order.iter().enumerate() {
            let mut expected: Vec<u32> = Vec::new();
            if rank > 0 {
                expected.push(order[rank - 1] as u32);
            }
            if rank + 1 < n {
                expected.push(order[rank + 1] as u32);
            }
            expected.sort_unstable();
            assert_eq!(graph.neighbours(i), expected.as_slice(), "robot {i} (rank {rank} of {n})");
            let left = if rank == 0 { 0.0 } else { 0.5 * (p[i].x + p[order[rank - 1]].x) };
            let right = if rank + 1 == n { 1.0 } else { 0.5 * (p[i].x + p[order[rank + 1]].x) };
            let area = polygon::area(&cells[i]);
            assert!(
                (area - (right - left)).abs() < 1e-14,
                "strip of robot {i}: area {area}, expected {}",
                right - left
            );
            for v in &cells[i] {
                assert!(v.x >= left - 1e-14 && v.x <= right + 1e-14);
            }
        }
    }
    // Exactly collinear on a slanted line (dyadic coordinates, so no rounding takes the points off
    // the line): the path in order along the line.
    for _ in 0..20 {
        let base = Point::new(1.0 / 16.0, rng.int(0, 16) as f64 / 64.0);
        let mut ks: Vec<usize> = (0..20).collect();
        ks.retain(|_| rng.chance(0.5));
        if ks.len() < 2 {
            continue;
        }
        let p: Vec<Point> =
            ks.iter().rev().map(|&k| base + Point::new(3.0, 1.0) * (k as f64 / 64.0)).collect();
        let graph = NeighbourGraph::delaunay(&p).unwrap();
        for i in 0..p.len() {
            let mut expected: Vec<u32> = Vec::new();
            if i > 0 {
                expected.push(i as u32 - 1);
            }
            if i + 1 < p.len() {
                expected.push(i as u32 + 1);
            }
            assert_eq!(graph.neighbours(i), expected.as_slice());
        }
    }
    // Horizontal and vertical lines in random regions: a path, and the cells partition Q. Nearly
    // collinear robots (a slanted line, rounded) may have extra Delaunay edges, but still
    // partition Q with each robot in its own cell.
    for round in 0..60 {
        let case = random_region(&mut rng);
        let c = common::point_in(&mut rng, case.region.vertices());
        let n = rng.int(3, 20);
        let (lo, hi) = case.region.bounding_box();
        let mut p = Vec::new();
        while p.len() < n {
            let q = match round % 3 {
                0 => Point::new(rng.range(lo.x, hi.x), c.y),
                1 => Point::new(c.x, rng.range(lo.y, hi.y)),
                _ => c + (hi - lo) * rng.range(-1.0, 1.0),
            };
            if case.region.contains(q) {
                p.push(q);
            }
        }
        let (graph, cells) = voronoi_cells(&case.region, &p);
        assert_eq!(graph.sanity_check(), Ok(()));
        assert!(common::is_connected(&graph));
        if round % 3 != 2 {
            assert_eq!(graph.edge_count(), n - 1, "collinear robots form a path");
            assert!(graph.max_degree() <= 2);
        }
        let total: f64 = cells.iter().map(|c| polygon::area(c)).sum();
        assert!((total - case.region.area()).abs() <= 1e-12 * case.region.area());
        for (i, cell) in cells.iter().enumerate() {
            assert!(polygon::contains(cell, p[i], 1e-12 * case.region.diameter()));
        }
    }
    let mut ctl = paper_controller();
    step_all(&mut ctl, &[Point::new(0.1, 0.5), Point::new(0.4, 0.5), Point::new(0.9, 0.5)]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Two robots at one position: the lower id gets the shared cell, the other an empty one; the
    /// graph links them; evaluate and advance work for both.
    #[test]
    fn coincident_robots(seed in any::<u64>(), n in 2usize..=12) {
        let mut rng = Rng::new(seed);
        let region = Region::unit_square();
        let mut p = robots_in(&mut rng, &region, n);
        let (first, second) = (rng.int(0, n - 1), rng.int(0, n - 1));
        prop_assume!(first != second);
        let (owner, shadow) = (first.min(second), first.max(second));
        p[shadow] = p[owner];
        let (graph, cells) = voronoi_cells(&region, &p);
        prop_assert_eq!(graph.sanity_check(), Ok(()));
        prop_assert_eq!(graph.neighbours(shadow), &[owner as u32]);
        prop_assert!(graph.neighbours(owner).contains(&(shadow as u32)));
        prop_assert!(common::is_connected(&graph));
        prop_assert!(cells[shadow].is_empty());
        prop_assert!(polygon::area(&cells[owner]) > 0.0);
        let total: f64 = cells.iter().map(|c| polygon::area(c)).sum();
        prop_assert!((total - 1.0).abs() <= 1e-12);

        let mut ctl = paper_controller();
        let results = step_all(&mut ctl, &p);
        let (shadow_eval, shadow_control) = &results[shadow];
        prop_assert_eq!(shadow_eval.estimated_mass, 0.0);
        prop_assert_eq!(shadow_eval.moments.area(), 0.0);
        prop_assert_eq!(*shadow_control, Point::ORIGIN);
        prop_assert!(results[owner].0.estimated_mass > 0.0);
    }
}

#[test]
fn robots_on_the_boundary_and_on_vertices() {
    let region = Region::unit_square();
    let mut rng = Rng::new(SEED);
    let mut p = vec![Point::new(0.0, 0.0), Point::new(0.5, 0.0), Point::new(1.0, 0.3), Point::new(1.0, 1.0)];
    p.extend(robots_in(&mut rng, &region, 6));
    let (graph, cells) = voronoi_cells(&region, &p);
    assert_eq!(graph.sanity_check(), Ok(()));
    let total: f64 = cells.iter().map(|c| polygon::area(c)).sum();
    assert!((total - 1.0).abs() <= 1e-12);
    for (i, cell) in cells.iter().enumerate() {
        assert!(polygon::area(cell) > 0.0, "robot {i}");
        assert!(polygon::contains(cell, p[i], 1e-12), "robot {i} at {:?} not in {cell:?}", p[i]);
    }
    let mut ctl = paper_controller();
    let results = step_all(&mut ctl, &p);
    // A robot on a vertex moves into Q (its centroid is inside its cell).
    assert!(results[0].1.x > 0.0 && results[0].1.y > 0.0);

    // Random regions: robots on random vertices and edge points.
    for _ in 0..30 {
        let case = random_region(&mut rng);
        let vs = case.region.vertices();
        let k = rng.int(0, vs.len() - 1);
        let mut p = vec![vs[k], vs[k].midpoint(vs[(k + 1) % vs.len()])];
        p.extend(robots_in(&mut rng, &case.region, 5));
        let (graph, cells) = voronoi_cells(&case.region, &p);
        assert_eq!(graph.sanity_check(), Ok(()));
        let total: f64 = cells.iter().map(|c| polygon::area(c)).sum();
        assert!((total - case.region.area()).abs() <= 1e-12 * case.region.area());
        let tol = 1e-12 * case.region.diameter();
        for (i, cell) in cells.iter().enumerate() {
            assert!(polygon::contains(cell, p[i], tol), "robot {i}");
        }
        assert!(p.iter().all(|&q| case.region.contains(q)));
    }
}

#[test]
fn a_robot_outside_the_region_is_an_error() {
    let mut ctl = paper_controller();
    for (x, y) in [(1.5, 0.5), (-1e-6, 0.5), (0.5, 1.0 + 1e-7), (f64::NAN, 0.5), (0.5, f64::INFINITY)] {
        let state = ctl.initial_state(Point::new(x, y));
        match ctl.evaluate(7, &state, &[]) {
            Err(StepError::OutsideRegion { robot: 7, x: ex, y: ey }) => {
                assert!(ex.to_bits() == x.to_bits() && ey.to_bits() == y.to_bits());
            }
            other => panic!("({x}, {y}): expected OutsideRegion, got {other:?}"),
        }
    }
    // Within the region's tolerance (1e-9 of its diameter) a point just outside still counts.
    let state = ctl.initial_state(Point::new(1.0 + 1e-12, 0.5));
    assert!(ctl.evaluate(0, &state, &[]).is_ok());
}

#[test]
fn a_non_finite_measurement_is_an_error_not_a_panic() {
    let mut ctl = paper_controller();
    let own = ctl.initial_state(Point::new(0.5, 0.5));
    let eval = ctl.evaluate(3, &own, &[]).unwrap();
    let mut adaptation = Adaptation::new(9);
    let r = ctl.advance(3, 0.0, &own, &eval, &mut adaptation, &[], f64::NAN);
    assert_eq!(r, Err(StepError::Singular { robot: 3 }));
}
