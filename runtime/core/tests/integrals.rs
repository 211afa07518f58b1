//! Cell integrals against the brute-force reference (requirement 3): the exact method matches
//! `integrals::reference::moments` to 1e-9 over random cells, origins and Gaussian bases (centres
//! inside, outside and far from the cell), and the paper's 7 x 7 grid is within a few percent on
//! cells of the paper's scale, and orders of magnitude worse than the exact method.

mod common;

use common::{point_in, random_basis, random_region, robots_in, voronoi_cells, Rng, SEED};
use covey_core::geometry::polygon;
use covey_core::integrals::reference;
use covey_core::{CellMoments, Gaussian, GaussianBasis, IntegrationMethod, Integrator, Point, Region};
use proptest::prelude::*;

fn exact(basis: &GaussianBasis, cell: &[Point], origin: Point) -> CellMoments {
    let mut out = CellMoments::zeros(basis.len());
    Integrator::new(IntegrationMethod::Exact, basis).integrate(basis, cell, origin, &mut out);
    out
}

fn grid(basis: &GaussianBasis, cell: &[Point], origin: Point) -> CellMoments {
    let mut out = CellMoments::zeros(basis.len());
    Integrator::new(IntegrationMethod::PAPER_GRID, basis).integrate(basis, cell, origin, &mut out);
    out
}

/// The reference at levels 4 and 5: returns the finer one after checking that the two agree far
/// below the tolerance the exact method is held to. Order 12 (the reference's cost grows with its
/// square) is enough unless a Gaussian decays by many e-folds across a level-4 sub-triangle (a
/// centre far from the cell); then order 20, then 32.
fn converged_reference(basis: &GaussianBasis, cell: &[Point], origin: Point) -> CellMoments {
    let mut convergence = f64::NAN;
    for order in [12, 20, 32] {
        let coarse = reference::moments(basis, cell, origin, 4, order);
        let fine = reference::moments(basis, cell, origin, 5, order);
        convergence = coarse.relative_error(&fine);
        if convergence <= 1e-10 {
            return fine;
        }
    }
    panic!("the reference itself has not converged: {convergence:e}");
}

/// The exact method's error against the reference on the natural scale of each moment kind: mass
/// errors relative to the largest mass, first moments to the largest mass times the cell's
/// diameter d, second moments to the largest mass times d^2.
///
/// Why not only `relative_error`: it scales each kind by its own largest entry, and when the origin
/// sits where a Gaussian's mass concentrates (a lone Gaussian far away puts its mass in a thin
/// layer along the cell's near edge, and the origin may be there), the first or second moments are
/// hundreds of times smaller than mass d or mass d^2. Green's theorem builds them from edge terms
/// of that natural size, which cancel down to them, so `relative_error` then measures the
/// conditioning of the quantity rather than the method (seen: 1.4e-9 with 4e-11 of the natural
/// scale). The direct reference sums non-negative terms and does not suffer it.
fn natural_error(got: &CellMoments, reference: &CellMoments, cell: &[Point]) -> f64 {
    let d = common::diameter(cell);
    let largest = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, f64::max);
    let mass = largest(&mut reference.mass().iter().map(|x| x.abs()));
    let pairs = got.mass().iter().zip(reference.mass());
    let e_mass = largest(&mut pairs.map(|(a, b)| (a - b).abs()));
    let pairs = got.first().iter().zip(reference.first());
    let e_first = largest(&mut pairs.map(|(a, b)| (a.x - b.x).abs().max((a.y - b.y).abs())));
    let pairs = got.second().iter().zip(reference.second());
    let e_second = largest(&mut pairs.map(|(a, b)| (a - b).abs()));
    if mass == 0.0 {
        // Everything underflowed (a Gaussian hundreds of sigmas away): both must be zero.
        return e_mass.max(e_first).max(e_second);
    }
    (e_mass / mass).max(e_first / (mass * d)).max(e_second / (mass * d * d))
}

/// A random cell: a Voronoi cell of a random robot set in a random region, or a whole region.
fn random_cell(rng: &mut Rng) -> (Vec<Point>, f64) {
    let case = random_region(rng);
    if rng.chance(0.2) {
        return (case.region.vertices().to_vec(), case.scale);
    }
    let n = rng.int(2, 30);
    let positions = robots_in(rng, &case.region, n);
    let (_, cells) = voronoi_cells(&case.region, &positions);
    let cell = cells.into_iter().max_by(|a, b| polygon::area(a).total_cmp(&polygon::area(b))).unwrap();
    let size = common::diameter(&cell);
    (cell, size)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Random cells, origins inside them, and random bases of 1 to 32 Gaussians whose centres lie
    /// anywhere within a few cell sizes (inside, outside, far away), sigma 0.05 .. 0.5 of the
    /// cell's size.
    #[test]
    fn exact_matches_the_reference(seed in any::<u64>(), m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let (cell, size) = random_cell(&mut rng);
        let origin = point_in(&mut rng, &cell);
        let centre = polygon::centroid(&cell).unwrap();
        let reach = *[0.5, 2.0, 4.0].get(rng.int(0, 2)).unwrap();
        let basis = random_basis(&mut rng, m, centre, size, reach, (0.05, 0.5));
        let reference = converged_reference(&basis, &cell, origin);
        let got = exact(&basis, &cell, origin);
        let error = got.relative_error(&reference);
        prop_assert!(error <= 1e-9, "relative error {error:e} (m = {m}, reach {reach})");
        let natural = natural_error(&got, &reference, &cell);
        prop_assert!(natural <= 1e-9, "error {natural:e} of the natural scale");
        prop_assert!((got.area() - polygon::area(&cell)).abs() <= 1e-15 * got.area());
    }

    /// One Gaussian far from the cell (5 to 25 sigma from its nearest point): its moments are tiny
    /// but must still be right relative to themselves. (Before the fixes in `integrals/exact.rs`
    /// such a Gaussian kept three or four digits, or none at all when it sat above the cell.)
    #[test]
    fn exact_is_accurate_far_from_a_lone_gaussian(seed in any::<u64>(), distance in 5.0f64..25.0) {
        let mut rng = Rng::new(seed);
        let (cell, size) = random_cell(&mut rng);
        let origin = point_in(&mut rng, &cell);
        let sigma = rng.range(0.05, 0.5) * size;
        // From a random vertex, outwards (away from the centroid), `distance` sigmas.
        let c = polygon::centroid(&cell).unwrap();
        let v = cell[rng.int(0, cell.len() - 1)];
        let dir = (v - c) * (1.0 / (v - c).norm());
        let wobble = Point::new(-dir.y, dir.x) * rng.range(-0.5, 0.5);
        let dir = (dir + wobble) * (1.0 / (dir + wobble).norm());
        let basis = GaussianBasis::new(&[Gaussian { centre: v + dir * (distance * sigma), sigma }]).unwrap();
        let reference = converged_reference(&basis, &cell, origin);
        prop_assert!(reference.mass()[0] > 0.0);
        let got = exact(&basis, &cell, origin);
        let natural = natural_error(&got, &reference, &cell);
        prop_assert!(natural <= 1e-9, "error {natural:e} of the natural scale at {distance:.1} sigma");
        // The conditioning of first and second moments about an origin where the mass sits (see
        // natural_error) costs up to a few digits more by this measure.
        let error = got.relative_error(&reference);
        prop_assert!(error <= 1e-7, "relative error {error:e} at {distance:.1} sigma");
    }
}

#[test]
fn exact_is_exact_for_simple_cases() {
    // The full plane holds all of a Gaussian's mass, 2 pi sigma^2 times its peak: a square of
    // side 20 sigma about the centre misses only e^-50 of it.
    let s = 0.05;
    let basis = GaussianBasis::new(&[Gaussian { centre: Point::new(0.3, 0.2), sigma: s }]).unwrap();
    let half = 10.0 * s;
    let big = [
        Point::new(0.3 - half, 0.2 - half),
        Point::new(0.3 + half, 0.2 - half),
        Point::new(0.3 + half, 0.2 + half),
        Point::new(0.3 - half, 0.2 + half),
    ];
    let got = exact(&basis, &big, Point::new(0.3, 0.2));
    let peak = 1.0 / (s * (2.0 * std::f64::consts::PI).sqrt());
    let mass = 2.0 * std::f64::consts::PI * s * s * peak;
    assert!((got.mass()[0] - mass).abs() <= 1e-11 * mass);
    // About its centre a symmetric cell has no first moment.
    assert!(got.first()[0].norm() <= 1e-13 * mass * s);
    // Second moment of an isotropic Gaussian: 2 sigma^2 times its mass.
    assert!((got.second()[0] - 2.0 * s * s * mass).abs() <= 1e-10 * mass * s * s);
    // Empty and degenerate cells give zero moments.
    let zero = exact(&basis, &[], Point::ORIGIN);
    assert_eq!(zero, CellMoments::zeros(1));
    let two = exact(&basis, &big[..2], Point::ORIGIN);
    assert_eq!(two.mass(), &[0.0]);
}

/// The weighted sums used by the law are the obvious combinations of the moments.
#[test]
fn weighted_moments_combine_the_basis() {
    let basis = GaussianBasis::paper();
    let truth = common::paper_truth();
    let cell = [Point::new(0.1, 0.1), Point::new(0.4, 0.15), Point::new(0.35, 0.5), Point::new(0.05, 0.3)];
    let m = exact(&basis, &cell, Point::new(0.2, 0.2));
    let mass: f64 = m.mass().iter().zip(truth.as_slice()).map(|(x, a)| x * a).sum();
    assert_eq!(m.weighted_mass(&truth), mass);
    let second: f64 = m.second().iter().zip(truth.as_slice()).map(|(x, a)| x * a).sum();
    assert_eq!(m.weighted_second(&truth), second);
    let first = m.first().iter().zip(truth.as_slice()).fold(Point::ORIGIN, |s, (f, a)| s + *f * *a);
    assert!((m.weighted_first(&truth) - first).norm() <= 1e-15 * first.norm());
    assert_eq!(m.relative_error(&m), 0.0);
    // relative_error notices a change in any one moment.
    let shifted = exact(&basis, &cell, Point::new(0.2, 0.2 + 1e-6));
    assert!(shifted.relative_error(&m) > 1e-7);
}

/// The paper's 7 x 7 grid on Voronoi cells of the paper's setting (20 robots in the unit square,
/// the paper's basis and true parameters): mass and centroid within a few percent (the grid
/// misses the corners of thin cells, so single cells can be worse), and orders of magnitude worse
/// than the exact method.
#[test]
fn the_paper_grid_is_a_few_percent_off() {
    let basis = GaussianBasis::paper();
    let truth = common::paper_truth();
    let region = Region::unit_square();
    let mut rng = Rng::new(SEED);
    let centroid = |m: &CellMoments| m.weighted_first(&truth) * (1.0 / m.weighted_mass(&truth));
    let (mut mass_errors, mut centroid_errors) = (Vec::new(), Vec::new());
    let (mut worst_exact, mut worst_grid) = (0.0f64, 0.0f64);
    for _ in 0..5 {
        let positions = robots_in(&mut rng, &region, 20);
        let (_, cells) = voronoi_cells(&region, &positions);
        for (cell, &p) in cells.iter().zip(&positions) {
            let reference = reference::moments(&basis, cell, p, 4, 12);
            let (e, g) = (exact(&basis, cell, p), grid(&basis, cell, p));
            worst_exact = worst_exact.max(e.relative_error(&reference));
            worst_grid = worst_grid.max(g.relative_error(&reference));
            let mass = reference.weighted_mass(&truth);
            mass_errors.push((g.weighted_mass(&truth) - mass).abs() / mass);
            let size = common::diameter(cell);
            centroid_errors.push((centroid(&g) - centroid(&reference)).norm() / size);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let (mean_mass, mean_centroid) = (mean(&mass_errors), mean(&centroid_errors));
    assert!(mean_mass < 0.1, "grid mass error {mean_mass} on average");
    assert!(mean_centroid < 0.02, "grid centroid error {mean_centroid} of the cell size on average");
    assert!(worst(&mass_errors) < 0.5);
    assert!(worst(&centroid_errors) < 0.1);
    // Not exact either: the grid is off by at least a tenth of a percent on average.
    assert!(mean_mass > 1e-3);
    assert!(worst_exact < 1e-9);
    assert!(worst_grid > 1e6 * worst_exact, "grid {worst_grid:e} vs exact {worst_exact:e}");
}
