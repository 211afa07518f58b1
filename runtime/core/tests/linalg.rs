//! The small linear algebra behind the step (requirement 9): the Cholesky solve of the implicit
//! adaptation system, and the Gauss-Legendre rule of the edge integrals.

mod common;

use common::Rng;
use covey_core::integrals::gauss_legendre;
use covey_core::{ParamVector, SquareMatrix, MAX_BASIS};
use proptest::prelude::*;

fn random_matrix(rng: &mut Rng, m: usize) -> Vec<Vec<f64>> {
    (0..m).map(|_| (0..m).map(|_| rng.normal()).collect()).collect()
}

/// `Q diag(eigenvalues) Q^T` with Q orthogonal (Gram-Schmidt of a random matrix).
fn with_eigenvalues(rng: &mut Rng, eigenvalues: &[f64]) -> SquareMatrix {
    let m = eigenvalues.len();
    let mut q = random_matrix(rng, m);
    for i in 0..m {
        for j in 0..i {
            let d: f64 = (0..m).map(|k| q[i][k] * q[j][k]).sum();
            let qj = q[j].clone();
            for (x, y) in q[i].iter_mut().zip(&qj) {
                *x -= d * y;
            }
        }
        let norm = q[i].iter().map(|x| x * x).sum::<f64>().sqrt();
        q[i].iter_mut().for_each(|x| *x /= norm);
    }
    let mut a = SquareMatrix::zeros(m);
    for r in 0..m {
        for c in 0..m {
            a.set(r, c, (0..m).map(|k| q[k][r] * eigenvalues[k] * q[k][c]).sum());
        }
    }
    a
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random SPD systems B B^T + delta I (condition up to ~1e8), m up to MAX_BASIS: the residual
    /// is ~1e-10 or better relative to |A| |x|, and the solution matches the one the right-hand
    /// side was made from to the accuracy the conditioning allows.
    #[test]
    fn cholesky_solves_spd_systems(seed in any::<u64>(), m in 1usize..=MAX_BASIS) {
        let mut rng = Rng::new(seed);
        let b = random_matrix(&mut rng, m);
        let delta = rng.log_range(1e-6, 10.0);
        let mut a = SquareMatrix::zeros(m);
        for r in 0..m {
            for c in 0..m {
                let v: f64 = (0..m).map(|k| b[r][k] * b[c][k]).sum();
                a.set(r, c, v + if r == c { delta } else { 0.0 });
            }
        }
        let x_true = ParamVector::from_slice(&(0..m).map(|_| rng.normal()).collect::<Vec<_>>());
        let rhs = a.mul_vec(&x_true);
        let mut x = rhs;
        let mut factor = a.clone();
        prop_assert!(factor.cholesky_solve_in_place(&mut x));
        let norm_a = a.as_slice().iter().map(|v| v * v).sum::<f64>().sqrt();
        let residual = a.mul_vec(&x).sub(&rhs).norm();
        prop_assert!(residual <= 1e-12 * norm_a * x.norm(), "residual {residual:e}");
        prop_assert!(residual <= 1e-10 * rhs.norm().max(norm_a * x.norm()));
        // Forward error: at most ~ cond * eps; cond <= (|A|_F) / delta.
        let cond = norm_a / delta;
        let error = x.sub(&x_true).norm() / x_true.norm();
        prop_assert!(error <= 1e-14 * cond + 1e-14, "error {error:e}, condition <= {cond:e}");
    }

    /// A symmetric matrix with one negative (or zero) eigenvalue is refused.
    #[test]
    fn cholesky_refuses_indefinite_matrices(seed in any::<u64>(), m in 1usize..=MAX_BASIS, zero in any::<bool>()) {
        let mut rng = Rng::new(seed);
        let mut eigenvalues: Vec<f64> = (0..m).map(|_| rng.log_range(0.1, 10.0)).collect();
        let k = rng.int(0, m - 1);
        eigenvalues[k] = if zero { 0.0 } else { -rng.log_range(0.01, 10.0) };
        let mut a = if zero {
            // Exactly singular (rotating it could leave a tiny positive pivot from rounding).
            let mut a = SquareMatrix::zeros(m);
            for (r, &e) in eigenvalues.iter().enumerate() {
                a.set(r, r, e);
            }
            a
        } else {
            with_eigenvalues(&mut rng, &eigenvalues)
        };
        let mut b = ParamVector::filled(m, 1.0);
        prop_assert!(!a.cholesky_solve_in_place(&mut b));
    }
}

#[test]
fn cholesky_refuses_non_finite_input() {
    let mut a = SquareMatrix::zeros(2);
    a.set(0, 0, 1.0);
    a.set(1, 1, f64::NAN);
    assert!(!a.cholesky_solve_in_place(&mut ParamVector::filled(2, 1.0)));
    let mut a = SquareMatrix::zeros(2);
    a.set(0, 0, f64::INFINITY);
    a.set(1, 1, 1.0);
    assert!(!a.cholesky_solve_in_place(&mut ParamVector::filled(2, 1.0)));
    // The 2 x 2 indefinite [[1, 2], [2, 1]] (eigenvalues 3 and -1).
    let mut a = SquareMatrix::zeros(2);
    for (r, c, v) in [(0, 0, 1.0), (0, 1, 2.0), (1, 0, 2.0), (1, 1, 1.0)] {
        a.set(r, c, v);
    }
    assert!(!a.cholesky_solve_in_place(&mut ParamVector::filled(2, 1.0)));
    // The identity solves to the right-hand side exactly.
    let mut a = SquareMatrix::zeros(3);
    (0..3).for_each(|i| a.set(i, i, 1.0));
    let mut b = ParamVector::from_slice(&[1.5, -2.0, 3.25]);
    assert!(a.cholesky_solve_in_place(&mut b));
    assert_eq!(b.as_slice(), &[1.5, -2.0, 3.25]);
}

/// The n-point rule on [0, 1] integrates x^d exactly for d <= 2n - 1 (to rounding), and not for
/// d = 2n, whose error is the textbook one; its nodes are symmetric in (0, 1) and its weights positive and summing to 1.
#[test]
fn gauss_legendre_is_exact_to_degree_2n_minus_1() {
    for n in (1..=24).chain([32, 48, 64]) {
        let (mut x, mut w) = (vec![0.0; n], vec![0.0; n]);
        gauss_legendre(&mut x, &mut w);
        assert!(x.iter().all(|&t| t > 0.0 && t < 1.0), "n = {n}: {x:?}");
        assert!(w.iter().all(|&v| v > 0.0));
        assert!(x.windows(2).all(|p| p[0] < p[1]), "nodes ascend");
        for i in 0..n {
            assert!((x[i] + x[n - 1 - i] - 1.0).abs() <= 1e-15, "n = {n}: nodes symmetric");
            assert!((w[i] - w[n - 1 - i]).abs() <= 1e-14, "n = {n}: weights symmetric");
        }
        let quad = |d: usize| -> f64 { x.iter().zip(&w).map(|(t, v)| v * t.powi(d as i32)).sum() };
        for d in 0..2 * n {
            let exact = 1.0 / (d as f64 + 1.0);
            let error = (quad(d) - exact).abs() / exact;
            assert!(error <= 1e-13, "n = {n}, degree {d}: relative error {error:e}");
        }
        // The first monomial it misses, x^{2n}, with the known error (n!)^4 / ((2n + 1) ((2n)!)^2).
        if n <= 8 {
            let d = 2 * n;
            let factorial = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
            let expected = factorial(n).powi(4) / ((2 * n + 1) as f64 * factorial(2 * n).powi(2));
            let error = 1.0 / (d as f64 + 1.0) - quad(d);
            assert!(
                (error - expected).abs() <= 1e-6 * expected,
                "n = {n}: x^{d} error {error:e}, expected {expected:e}"
            );
        }
    }
}

#[test]
#[should_panic(expected = "differ in length")]
fn gauss_legendre_needs_matching_slices() {
    gauss_legendre(&mut [0.0; 3], &mut [0.0; 2]);
}
