//! The box-constrained solve of the projected adaptation step: on random symmetric positive-definite
//! systems its result satisfies the KKT conditions and equals a brute-force enumeration of the sets
//! of bound entries; where the unconstrained solution is feasible it is that solution bit for bit.
//! Warm-started from any feasible point it finds the same minimiser, and from the minimiser itself
//! it returns that point in one pass.

mod common;

use common::{brute_force_box, kkt_violation, Rng};
use covey_core::{solve_lower_bounded, solve_lower_bounded_from, ParamVector, SquareMatrix};
use proptest::prelude::*;

/// A random SPD system of dimension m, `A A^T + c I` with A's entries spread over decades and a
/// right-hand side that puts some entries of the unconstrained solution below `lower`.
fn random_system(rng: &mut Rng, m: usize) -> (Vec<Vec<f64>>, Vec<f64>, f64) {
    let a: Vec<Vec<f64>> =
        (0..m).map(|_| (0..m).map(|_| rng.normal() * rng.log_range(0.01, 10.0)).collect()).collect();
    let shift = rng.log_range(1e-3, 10.0);
    let s: Vec<Vec<f64>> = (0..m)
        .map(|r| {
            (0..m)
                .map(|c| (0..m).map(|k| a[r][k] * a[c][k]).sum::<f64>() + if r == c { shift } else { 0.0 })
                .collect()
        })
        .collect();
    let lower = if rng.chance(0.2) { 0.0 } else { rng.range(-2.0, 2.0) };
    let rhs: Vec<f64> = (0..m).map(|_| rng.normal() * rng.log_range(0.1, 100.0)).collect();
    (s, rhs, lower)
}

fn to_core(s: &[Vec<f64>], rhs: &[f64]) -> (SquareMatrix, ParamVector) {
    let m = rhs.len();
    let mut system = SquareMatrix::zeros(m);
    for (r, row) in s.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            system.set(r, c, v);
        }
    }
    (system, ParamVector::from_slice(rhs))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// KKT to 1e-10 relative for m = 1..32: a >= lower, S a - rhs = 0 on free entries, >= 0 on
    /// bound ones (which are exactly at the bound, so complementarity holds by construction).
    #[test]
    fn the_solution_satisfies_the_kkt_conditions(seed in any::<u64>(), m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let (s, rhs, lower) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let solution = solve_lower_bounded(&system, &b, lower).unwrap();
        let x = solution.x.as_slice();
        prop_assert!(x.iter().all(|&v| v >= lower), "{x:?} below {lower}");
        for (j, &v) in x.iter().enumerate() {
            if solution.bound.contains(j) {
                prop_assert_eq!(v, lower, "a bound entry sits exactly at the bound");
            }
        }
        let violation = kkt_violation(&s, &rhs, lower, x);
        prop_assert!(violation <= 1e-10, "KKT violated by {violation:e} (m = {m}, {} passes)", solution.passes);
        prop_assert!(solution.passes as usize <= 3 * m + 1);
    }

    /// The same point as enumerating all 2^m sets of bound entries, for m <= 8.
    #[test]
    fn the_solution_is_the_brute_force_one(seed in any::<u64>(), m in 1usize..=8) {
        let mut rng = Rng::new(seed);
        let (s, rhs, lower) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let x = solve_lower_bounded(&system, &b, lower).unwrap().x;
        let reference = brute_force_box(&s, &rhs, lower);
        let size = reference.iter().map(|v| v * v).sum::<f64>().sqrt().max(lower.abs()).max(1e-300);
        // The S-norm distance bounds how far apart two near-KKT points can be; cond(S) can reach
        // ~1e8 here, so compare in the objective's natural norm and in x with room for it.
        let d: Vec<f64> = x.as_slice().iter().zip(&reference).map(|(a, b)| a - b).collect();
        let energy: f64 = (0..m).map(|r| d[r] * (0..m).map(|c| s[r][c] * d[c]).sum::<f64>()).sum();
        let scale: f64 = (0..m).map(|r| reference[r] * (0..m).map(|c| s[r][c] * reference[c]).sum::<f64>()).sum::<f64>().abs()
            + rhs.iter().zip(&reference).map(|(a, b)| (a * b).abs()).sum::<f64>();
        prop_assert!(energy <= 1e-20 * scale.max(1e-300), "S-norm distance^2 {energy:e} of scale {scale:e}: {:?} vs {reference:?}", x.as_slice());
        let far = d.iter().map(|v| v.abs()).fold(0.0, f64::max);
        prop_assert!(far <= 1e-6 * size, "{:?} vs {reference:?}", x.as_slice());
    }

    /// When nothing falls below the bound, the result is the plain Cholesky solve, bit for bit.
    #[test]
    fn a_feasible_unconstrained_solution_is_returned_as_is(seed in any::<u64>(), m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let (s, rhs, _) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let mut plain = b;
        prop_assert!(system.clone().cholesky_solve_in_place(&mut plain));
        let lower = plain.as_slice().iter().copied().fold(f64::INFINITY, f64::min) - 1.0;
        let solution = solve_lower_bounded(&system, &b, lower).unwrap();
        prop_assert_eq!(solution.x, plain);
        prop_assert_eq!(solution.passes, 1);
        prop_assert!(solution.bound.is_empty());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// From any feasible start (some entries at the bound, the rest above it): the KKT conditions
    /// to 1e-10 and the cold start's minimiser; to the bit whenever both end on the same set of
    /// bound entries.
    #[test]
    fn a_warm_start_finds_the_same_minimiser(seed in any::<u64>(), m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let (s, rhs, lower) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let cold = solve_lower_bounded(&system, &b, lower).unwrap();
        let start: Vec<f64> =
            (0..m).map(|_| if rng.chance(0.4) { lower } else { lower + rng.log_range(1e-6, 10.0) }).collect();
        let mut factor = SquareMatrix::zeros(1);
        let warm = solve_lower_bounded_from(&system, &b, lower, &ParamVector::from_slice(&start), &mut factor).unwrap();
        let x = warm.x.as_slice();
        prop_assert!(x.iter().all(|&v| v >= lower), "{x:?} below {lower}");
        let violation = kkt_violation(&s, &rhs, lower, x);
        prop_assert!(violation <= 1e-10, "KKT violated by {violation:e} (m = {m}, {} passes)", warm.passes);
        prop_assert!(warm.passes as usize <= 3 * m + 1);
        if warm.bound == cold.bound {
            prop_assert_eq!(warm.x, cold.x);
        }
    }

    /// From the minimiser itself (the converged step): one pass, the same point to the bit.
    #[test]
    fn a_warm_start_at_the_minimiser_is_one_pass(seed in any::<u64>(), m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let (s, rhs, lower) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let cold = solve_lower_bounded(&system, &b, lower).unwrap();
        let mut factor = SquareMatrix::zeros(m);
        let warm = solve_lower_bounded_from(&system, &b, lower, &cold.x, &mut factor).unwrap();
        prop_assert_eq!(warm.passes, 1);
        prop_assert_eq!(warm.bound, cold.bound);
        prop_assert_eq!(warm.x, cold.x);
    }
}

/// A start that is not feasible (below the bound, or not finite) is ignored: the cold start.
#[test]
fn an_infeasible_warm_start_is_the_cold_start() {
    let (system, b) = to_core(&[vec![2.0, 1.0], vec![1.0, 2.0]], &[3.0, -3.0]);
    let cold = solve_lower_bounded(&system, &b, 0.0).unwrap();
    let mut factor = SquareMatrix::zeros(2);
    for start in [[-1.0, 5.0], [f64::NAN, 0.0], [0.0, f64::INFINITY]] {
        let warm = solve_lower_bounded_from(&system, &b, 0.0, &ParamVector::from_slice(&start), &mut factor);
        assert_eq!(warm, Ok(cold), "from {start:?}");
    }
}

/// A coupled 2 x 2 case worked by hand, where the clamp is wrong: S = [[2, 1], [1, 2]],
/// rhs = [3, -3], lower = 0. Unconstrained: x = (3, -3); the clamp gives (3, 0), but with x_2
/// held at 0 the first equation wants x_1 = 3/2, whose multiplier 1 * 3/2 + 2 * 0 + 3 >= 0 keeps
/// x_2 bound: the minimiser is (1.5, 0).
#[test]
fn a_coupled_case_by_hand() {
    let (system, b) = to_core(&[vec![2.0, 1.0], vec![1.0, 2.0]], &[3.0, -3.0]);
    let solution = solve_lower_bounded(&system, &b, 0.0).unwrap();
    let x = solution.x.as_slice();
    assert!((x[0] - 1.5).abs() <= 1e-15 && x[1] == 0.0, "{x:?}");
    assert!(solution.bound.contains(1) && !solution.bound.contains(0));
    assert_eq!(solution.passes, 2);
}

/// An entry the clamp binds can belong above the bound: S = [[1, -0.9], [-0.9, 1]],
/// rhs = [-1, 0.5], lower = 0. Unconstrained x = (-1.39, -0.75): both below. With both bound the
/// multipliers are (1, -0.5): x_2 is released, and x_2 = 0.5 with x_1 = 0 has multiplier
/// -0.45 + 1 = 0.55 >= 0 for x_1: the minimiser is (0, 0.5), not the clamp's (0, 0).
#[test]
fn a_clamped_entry_is_released() {
    let (system, b) = to_core(&[vec![1.0, -0.9], vec![-0.9, 1.0]], &[-1.0, 0.5]);
    let solution = solve_lower_bounded(&system, &b, 0.0).unwrap();
    let x = solution.x.as_slice();
    assert!(x[0] == 0.0 && (x[1] - 0.5).abs() <= 1e-15, "{x:?}");
    assert!(solution.bound.contains(0) && !solution.bound.contains(1));
}

#[test]
fn a_singular_system_is_an_error() {
    let (system, b) = to_core(&[vec![1.0, 1.0], vec![1.0, 1.0]], &[1.0, 1.0]);
    assert_eq!(solve_lower_bounded(&system, &b, 0.0), Err(covey_core::BoxSolveError::NotPositiveDefinite));
    let (system, b) = to_core(&[vec![1.0]], &[f64::NAN]);
    assert!(solve_lower_bounded(&system, &b, 0.0).is_err());
}

/// The generator exercises what the solve is for: over many seeds, most systems bind some entry,
/// and in many the minimiser differs from the clamp of the unconstrained solution.
#[test]
fn the_random_systems_bind_and_the_clamp_differs() {
    let (mut bound, mut differs, mut released, cases) = (0usize, 0usize, 0usize, 400u64);
    for seed in 0..cases {
        let mut rng = Rng::new(common::SEED ^ seed);
        let m = rng.int(2, 16);
        let (s, rhs, lower) = random_system(&mut rng, m);
        let (system, b) = to_core(&s, &rhs);
        let solution = solve_lower_bounded(&system, &b, lower).unwrap();
        let mut clamp = b;
        assert!(system.clone().cholesky_solve_in_place(&mut clamp));
        let clamped: Vec<bool> = clamp.as_slice().iter().map(|&v| v < lower).collect();
        for v in clamp.as_mut_slice() {
            *v = v.max(lower);
        }
        bound += usize::from(!solution.bound.is_empty());
        differs += usize::from(clamp.sub(&solution.x).norm() > 1e-9 * clamp.norm());
        released += usize::from((0..m).any(|j| clamped[j] && !solution.bound.contains(j)));
    }
    assert!(bound > cases as usize / 2, "{bound} of {cases} bind an entry");
    assert!(differs > cases as usize / 4, "the clamp differs in {differs} of {cases}");
    assert!(released > cases as usize / 10, "a clamped entry is released in {released} of {cases}");
}
