//! Voronoi cells and the Delaunay neighbour graph over random robot sets in random convex regions:
//! the cells partition Q (areas, containment, no overlap, each point in its nearest robot's cell),
//! the Delaunay neighbours are enough (the same cell as clipping by every robot), and the graph is
//! symmetric, valid and connected.

mod common;

use common::{
    brute_force_cell, is_connected, nearest, point_in, random_region, robots_in, voronoi_cells, Rng,
};
use covey_core::geometry::polygon;
use covey_core::{GraphError, NeighbourGraph, Point};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Requirement 1: the cells built from the Delaunay neighbours partition Q.
    #[test]
    fn cells_partition_the_region(seed in any::<u64>(), n in 1usize..=60) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let region = &case.region;
        let positions = robots_in(&mut rng, region, n);
        let (_, cells) = voronoi_cells(region, &positions);
        let q_area = region.area();
        let length = region.diameter();

        // Areas sum to |Q| (relative to |Q|).
        let total: f64 = cells.iter().map(|c| polygon::area(c)).sum();
        prop_assert!(
            (total - q_area).abs() <= 1e-12 * q_area,
            "cell areas sum to {total}, |Q| = {q_area} (relative gap {:e})",
            (total - q_area).abs() / q_area
        );

        for (i, cell) in cells.iter().enumerate() {
            // Every cell is a valid counter-clockwise convex polygon holding its robot.
            prop_assert!(cell.len() >= 3, "robot {i} has an empty cell");
            prop_assert!(polygon::twice_signed_area(cell) > 0.0);
            prop_assert!(
                polygon::contains(cell, positions[i], 1e-12 * length),
                "robot {i} at {:?} is outside its cell {cell:?}", positions[i]
            );
            // Its vertices lie in Q.
            for v in cell {
                prop_assert!(polygon::contains(region.vertices(), *v, 1e-12 * length));
            }
            // The Delaunay neighbours are enough: clipping by every robot gives the same cell.
            let brute = brute_force_cell(region, &positions, i);
            let (a, b) = (polygon::area(cell), polygon::area(&brute));
            prop_assert!(
                (a - b).abs() <= 1e-12 * q_area,
                "robot {i}: cell area {a} from its neighbours, {b} from all robots"
            );
        }

        // No overlap and no gap: a random point of Q (clear of the cell boundaries, that is of
        // the bisector between its two nearest robots) lies strictly inside exactly one cell,
        // the one of its nearest robot.
        let tol = 1e-9 * length;
        let mut checked = 0;
        for _ in 0..200 {
            let q = point_in(&mut rng, region.vertices());
            let (owner, gap) = nearest(&positions, q);
            if gap <= 4.0 * tol || !polygon::contains(region.vertices(), q, -tol) {
                continue;
            }
            checked += 1;
            prop_assert!(polygon::contains(&cells[owner], q, -tol), "{q:?} is not in its nearest robot's cell");
            let holders = cells.iter().filter(|c| polygon::contains(c, q, -tol)).count();
            prop_assert_eq!(holders, 1, "{:?} lies strictly inside {} cells", q, holders);
        }
        prop_assert!(checked > 100, "too few sample points were usable ({checked})");
    }

    /// Requirement 2: the graph is symmetric, passes its sanity check, and is connected; with
    /// robots in general position it is a triangulation's graph (n - 1 <= E <= 3n - 6).
    #[test]
    fn graph_is_symmetric_and_connected(seed in any::<u64>(), n in 1usize..=60) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let positions = robots_in(&mut rng, &case.region, n);
        let graph = NeighbourGraph::delaunay(&positions).unwrap();
        prop_assert_eq!(graph.len(), n);
        prop_assert_eq!(graph.sanity_check(), Ok(()));
        for i in 0..n {
            for &j in graph.neighbours(i) {
                prop_assert!(graph.neighbours(j as usize).contains(&(i as u32)));
            }
        }
        let degree_sum: usize = (0..n).map(|i| graph.neighbours(i).len()).sum();
        prop_assert_eq!(degree_sum, 2 * graph.edge_count());
        prop_assert!(is_connected(&graph), "the Delaunay graph of {n} robots is disconnected");
        match n {
            1 => prop_assert_eq!(graph.edge_count(), 0),
            2 => prop_assert_eq!(graph.edge_count(), 1),
            _ => {
                prop_assert!(graph.edge_count() >= n - 1);
                prop_assert!(graph.edge_count() <= 3 * n - 6);
            }
        }
        // Every pair of robots whose cells share an edge of positive length is linked.
        let (_, cells) = voronoi_cells(&case.region, &positions);
        let scale = case.region.diameter();
        for i in 0..n {
            for j in (i + 1)..n {
                let shared = shared_boundary(&cells[i], &cells[j], 1e-9 * scale);
                if shared > 1e-6 * scale {
                    prop_assert!(
                        graph.neighbours(i).contains(&(j as u32)),
                        "cells {i} and {j} share {shared} of boundary but are not neighbours"
                    );
                }
            }
        }
    }
}

/// The length of `a`'s boundary that lies on `b`'s boundary (within `tol`).
fn shared_boundary(a: &[Point], b: &[Point], tol: f64) -> f64 {
    let on_boundary = |p: Point| polygon::contains(b, p, tol) && !polygon::contains(b, p, -tol);
    let n = a.len();
    (0..n)
        .filter(|&k| {
            let (p, q) = (a[k], a[(k + 1) % n]);
            on_boundary(p) && on_boundary(q) && on_boundary(p.midpoint(q))
        })
        .map(|k| (a[(k + 1) % n] - a[k]).norm())
        .sum()
}

#[test]
fn graph_rejects_non_finite_and_huge_positions() {
    let ok = Point::new(0.5, 0.5);
    assert_eq!(
        NeighbourGraph::delaunay(&[ok, Point::new(f64::NAN, 0.0)]),
        Err(GraphError::NonFinitePosition { robot: 1 })
    );
    assert_eq!(
        NeighbourGraph::delaunay(&[Point::new(0.0, f64::INFINITY), ok]),
        Err(GraphError::NonFinitePosition { robot: 0 })
    );
    assert_eq!(
        NeighbourGraph::delaunay(&[ok, Point::new(0.2, 0.1), Point::new(1e200, 0.0)]),
        Err(GraphError::OutOfRange { robot: 2 })
    );
    let empty = NeighbourGraph::delaunay(&[]).unwrap();
    assert!(empty.is_empty());
    assert_eq!(empty.edge_count(), 0);
}

#[test]
fn from_adjacency_sorts_and_deduplicates() {
    let g = NeighbourGraph::from_adjacency(&[vec![2, 1, 1], vec![0], vec![0]]);
    assert_eq!(g.neighbours(0), &[1, 2]);
    assert_eq!(g.sanity_check(), Ok(()));
    assert_eq!(g.edge_count(), 2);
    assert_eq!(g.max_degree(), 2);
    // The sanity check catches what it promises to catch.
    let asymmetric = NeighbourGraph::from_adjacency(&[vec![1], vec![]]);
    assert_eq!(asymmetric.sanity_check(), Err("the graph is not symmetric"));
    let self_loop = NeighbourGraph::from_adjacency(&[vec![0]]);
    assert_eq!(self_loop.sanity_check(), Err("a robot is its own neighbour"));
    let out_of_range = NeighbourGraph::from_adjacency(&[vec![5]]);
    assert_eq!(out_of_range.sanity_check(), Err("a neighbour index is out of range"));
}
