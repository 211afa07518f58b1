//! The gradient of the coverage cost (requirement 4): central finite differences of
//! H(P) = sum_i int_Vi |q - p_i|^2 phi(q) / 2, recomputing the graph and every cell at the
//! perturbed positions, match eq. (5), dH/dp_i = -M_Vi (C_Vi - p_i) = -sum_j a_j first_j, which
//! the control law relies on (the terms from the moving cell boundaries cancel).

mod common;

use common::{random_basis, random_region, robots_in, voronoi_cells, Rng};
use covey_core::{
    CellMoments, GaussianBasis, IntegrationMethod, Integrator, ParamVector, Point, Region,
};
use proptest::prelude::*;

/// Every robot's cost term H_i and moments at `positions`.
fn cost_terms(
    region: &Region,
    basis: &GaussianBasis,
    truth: &ParamVector,
    positions: &[Point],
) -> Vec<(f64, CellMoments)> {
    let integrator = Integrator::new(IntegrationMethod::Exact, basis);
    let (_, cells) = voronoi_cells(region, positions);
    cells
        .iter()
        .zip(positions)
        .map(|(cell, &p)| {
            let mut m = CellMoments::zeros(basis.len());
            integrator.integrate(basis, cell, p, &mut m);
            (0.5 * m.weighted_second(truth), m)
        })
        .collect()
}

/// H(P') - H(P) summed cell by cell (cells that do not change cancel exactly).
fn cost_change(after: &[(f64, CellMoments)], before: &[(f64, CellMoments)]) -> f64 {
    after.iter().zip(before).map(|(a, b)| a.0 - b.0).sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn finite_differences_match_eq_5(seed in any::<u64>(), n in 1usize..=30, m in 1usize..=9) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let region = &case.region;
        let positions = robots_in(&mut rng, region, n);
        let (lo, hi) = region.bounding_box();
        let basis = random_basis(&mut rng, m, lo.midpoint(hi), case.scale, 1.0, (0.1, 0.5));
        let truth = ParamVector::from_slice(&(0..m).map(|_| rng.log_range(0.1, 100.0)).collect::<Vec<_>>());
        let base = cost_terms(region, &basis, &truth, &positions);
        let h = 1e-6 * region.diameter();
        // A few robots per case (all of them for small n).
        for _ in 0..n.min(4) {
            let i = rng.int(0, n - 1);
            let analytic = -base[i].1.weighted_first(&truth);
            let mass = base[i].1.weighted_mass(&truth);
            let mut numeric = [0.0; 2];
            for (axis, d) in [Point::new(h, 0.0), Point::new(0.0, h)].into_iter().enumerate() {
                let mut plus = positions.clone();
                plus[i] = positions[i] + d;
                let mut minus = positions.clone();
                minus[i] = positions[i] - d;
                let up = cost_change(&cost_terms(region, &basis, &truth, &plus), &base);
                let down = cost_change(&cost_terms(region, &basis, &truth, &minus), &base);
                numeric[axis] = (up - down) / (2.0 * h);
            }
            let numeric = Point::new(numeric[0], numeric[1]);
            let error = (numeric - analytic).norm();
            // Relative to the gradient, with a floor for a robot near its centroid (where the
            // gradient vanishes): M times 1e-9 of the region's size.
            let scale = analytic.norm().max(1e-3 * mass * region.diameter());
            eprintln!("rel {:e}", error / scale);
            prop_assert!(
                error <= 1e-6 * scale,
                "robot {i} of {n}: finite differences {numeric:?}, eq. (5) {analytic:?}"
            );
        }
    }
}

/// The paper's setting: the gradient vanishes at a centroidal configuration only, so a robot
/// away from its centroid has a descent direction along u = k (C - p).
#[test]
fn moving_towards_the_centroid_lowers_the_cost() {
    let region = Region::unit_square();
    let basis = GaussianBasis::paper();
    let truth = common::paper_truth();
    let mut rng = Rng::new(common::SEED);
    let positions = robots_in(&mut rng, &region, 20);
    let base = cost_terms(&region, &basis, &truth, &positions);
    for i in 0..positions.len() {
        let m = &base[i].1;
        let offset = m.weighted_first(&truth) * (1.0 / m.weighted_mass(&truth));
        let mut moved = positions.clone();
        moved[i] = positions[i] + offset * 0.01;
        let change = cost_change(&cost_terms(&region, &basis, &truth, &moved), &base);
        assert!(
            change < 0.0,
            "robot {i}: moving 1% towards its centroid changed H by {change}"
        );
    }
}
