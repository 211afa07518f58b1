//! The gradient of the coverage cost (requirement 4): central finite differences of
//! H(P) = sum_i int_Vi |q - p_i|^2 phi(q) / 2, recomputing the graph and every cell at the
//! perturbed positions, match eq. (5), dH/dp_i = -M_Vi (C_Vi - p_i) = -sum_j a_j first_j, which
//! the control law relies on (the terms from the moving cell boundaries cancel).

mod common;

use common::{random_basis, random_region, robots_in, voronoi_cells, Rng};
use covey_core::{CellMoments, GaussianBasis, IntegrationMethod, Integrator, ParamVector, Point, Region};
use proptest::prelude::*;

/// Every robot's cost term H_i, moments, and cell diameter at `positions`.
fn cost_terms(
    region: &Region,
    basis: &GaussianBasis,
    truth: &ParamVector,
    positions: &[Point],
) -> Vec<(f64, CellMoments, f64)> {
    let integrator = Integrator::new(IntegrationMethod::Exact, basis);
    let (_, cells) = voronoi_cells(region, positions);
    cells
        .iter()
        .zip(positions)
        .map(|(cell, &p)| {
            let mut m = CellMoments::zeros(basis.len());
            integrator.integrate(basis, cell, p, &mut m);
            (0.5 * m.weighted_second(truth), m, common::diameter(cell))
        })
        .collect()
}

/// H(P') - H(P) summed cell by cell (cells that do not change cancel exactly).
fn cost_change(after: &[(f64, CellMoments, f64)], before: &[(f64, CellMoments, f64)]) -> f64 {
    after.iter().zip(before).map(|(a, b)| a.0 - b.0).sum()
}

/// Central differences of H with respect to robot `i`, Richardson-extrapolated from steps h and
/// 2h (so the truncation error is O(h^4)), and a bound on their error from rounding, which is
/// not smooth in p and is amplified by 1 / h. The exact integrals' rounding is ~1e-13 of a cell's
/// cost, more for a cell of width w much narrower than the widest sigma: Green's theorem then sums
/// antiderivative terms of size ~(sigma / w)^3 times the second moment (measured: ~2e-15
/// (sigma / w)^3 of H_i; allowed here: 1e-14 (sigma / w)^3).
fn numeric_gradient(
    region: &Region,
    basis: &GaussianBasis,
    truth: &ParamVector,
    positions: &[Point],
    base: &[(f64, CellMoments, f64)],
    i: usize,
    h: f64,
) -> (Point, f64) {
    let mut numeric = [0.0; 2];
    let mut noise = 0.0f64;
    let sigma = basis.gaussians().iter().map(|g| g.sigma).fold(0.0, f64::max);
    for (axis, unit) in [Point::new(1.0, 0.0), Point::new(0.0, 1.0)].into_iter().enumerate() {
        let mut central = [0.0; 2];
        for (k, step) in [h, 2.0 * h].into_iter().enumerate() {
            let mut plus = positions.to_vec();
            plus[i] = positions[i] + unit * step;
            let mut minus = positions.to_vec();
            minus[i] = positions[i] - unit * step;
            let (up, down) =
                (cost_terms(region, basis, truth, &plus), cost_terms(region, basis, truth, &minus));
            central[k] = (cost_change(&up, base) - cost_change(&down, base)) / (2.0 * step);
            let touched: f64 = up
                .iter()
                .zip(&down)
                .filter(|(a, b)| a.0 != b.0)
                .map(|(a, _)| (1e-13 + 1e-14 * (sigma / a.2).max(1.0).powi(3)) * a.0.abs())
                .sum();
            noise = noise.max(2.0 * touched / h);
        }
        numeric[axis] = (4.0 * central[0] - central[1]) / 3.0;
    }
    (Point::new(numeric[0], numeric[1]), noise)
}

/// The step for robot `i`: small against the distance to its nearest robot, over which its cell
/// (and H's higher derivatives) change.
fn step_for(positions: &[Point], i: usize, region: &Region) -> f64 {
    let nearest = (0..positions.len())
        .filter(|&j| j != i)
        .map(|j| (positions[j] - positions[i]).norm())
        .fold(region.diameter(), f64::min);
    1e-4 * nearest
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Random regions, robots, and a sensory function of one broad Gaussian (sigma = |Q|'s
    /// diameter) plus up to 8 narrower ones (sigma 0.2 .. 0.5 of the region's size), weighted so
    /// that phi varies by about two orders of magnitude over Q, as the paper's does. (Where phi
    /// varies by many orders, a robot's gradient drowns in its neighbours' cost: no finite
    /// difference of H can resolve it.)
    #[test]
    fn finite_differences_match_eq_5(seed in any::<u64>(), n in 1usize..=30, m in 1usize..=9) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let region = &case.region;
        let positions = robots_in(&mut rng, region, n);
        let (lo, hi) = region.bounding_box();
        let mut gaussians = random_basis(&mut rng, m, lo.midpoint(hi), case.scale, 1.0, (0.2, 0.5)).gaussians().to_vec();
        gaussians[0].sigma = region.diameter();
        let basis = GaussianBasis::new(&gaussians).unwrap();
        let mut truth = ParamVector::from_slice(&(0..m).map(|_| rng.log_range(0.1, 10.0)).collect::<Vec<_>>());
        truth.as_mut_slice()[0] = rng.range(10.0, 100.0);
        let base = cost_terms(region, &basis, &truth, &positions);
        // A few robots per case (all of them for small n).
        for _ in 0..n.min(4) {
            let i = rng.int(0, n - 1);
            let h = step_for(&positions, i, region);
            let analytic = -base[i].1.weighted_first(&truth);
            let (numeric, noise) = numeric_gradient(region, &basis, &truth, &positions, &base, i, h);
            let error = (numeric - analytic).norm();
            prop_assert!(
                error <= 1e-6 * analytic.norm() + noise,
                "robot {i} of {n}: finite differences {numeric:?}, eq. (5) {analytic:?} (noise bound {noise:e})"
            );
        }
    }
}

/// The paper's setting, every robot: the same, with the paper's basis and parameters.
#[test]
fn finite_differences_match_eq_5_in_the_paper_setting() {
    let region = Region::unit_square();
    let basis = GaussianBasis::paper();
    let truth = common::paper_truth();
    let mut rng = Rng::new(common::SEED2);
    let positions = robots_in(&mut rng, &region, 20);
    let base = cost_terms(&region, &basis, &truth, &positions);
    for i in 0..positions.len() {
        let analytic = -base[i].1.weighted_first(&truth);
        let h = step_for(&positions, i, &region);
        let (numeric, noise) = numeric_gradient(&region, &basis, &truth, &positions, &base, i, h);
        let error = (numeric - analytic).norm();
        assert!(error <= 1e-6 * analytic.norm() + noise, "robot {i}: {numeric:?} vs {analytic:?}");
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
        assert!(change < 0.0, "robot {i}: moving 1% towards its centroid changed H by {change}");
    }
}
