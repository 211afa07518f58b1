//! Convergence in dt of the projected adaptation step, against an independent computation of the
//! continuous law: one robot carried along a fixed path through the paper's field with the basic
//! law at gamma = 1000, where `dt gamma Lambda` reaches 10^2 at dt = 0.01. The reference is projected
//! explicit Euler of eq. (13), (15)-(17) at dt = 1e-5, written out here from the paper (with a
//! diagonal Gamma the projection of an explicit step is exactly a clamp of each entry).

mod common;

use covey_core::{
    Adaptation, Controller, ControllerParams, GaussianBasis, IntegrationMethod, ParamVector, Point,
    Projection, Region, RobotState,
};

/// The path: a circle of radius 0.3 about the centre of Q, once every 2 pi / 0.8 s.
fn path(t: f64) -> Point {
    let angle = 0.8 * t;
    Point::new(0.5 + 0.3 * angle.cos(), 0.5 + 0.3 * angle.sin())
}

fn basic_params(dt: f64, projection: Projection) -> ControllerParams {
    let mut params = ControllerParams::paper_basic(9);
    params.dt = dt;
    params.projection = projection;
    params
}

/// Parameter errors |a^ - a| at `times`, stepping the controller itself along the path.
fn controller_run(dt: f64, projection: Projection, times: &[f64]) -> Vec<f64> {
    let truth = common::paper_truth();
    let basis = GaussianBasis::paper();
    let mut ctl = Controller::new(
        Region::unit_square(),
        basis.clone(),
        basic_params(dt, projection),
        IntegrationMethod::Exact,
    )
    .unwrap();
    let mut estimate = ctl.initial_state(path(0.0)).estimate;
    let mut adaptation = Adaptation::new(9);
    let mut out = Vec::new();
    let last = (times[times.len() - 1] / dt).round() as u64;
    for k in 0..=last {
        let t = k as f64 * dt;
        if times.iter().any(|&s| (s / dt).round() as u64 == k) {
            out.push(estimate.sub(&truth).norm());
        }
        let own = RobotState { position: path(t), estimate };
        let eval = ctl.evaluate(0, &own, &[]).unwrap();
        let phi = basis.phi(own.position, &truth);
        estimate = ctl.advance(0, t, &own, &eval, &mut adaptation, &[], phi).unwrap().next.estimate;
    }
    out
}

/// The continuous law by projected explicit Euler. The cell is all of Q, so its mass and first
/// moment about the origin are fixed, and the moment about p is `first_0 - mass p` (exact).
fn reference_run(dt: f64, times: &[f64]) -> Vec<f64> {
    let truth = common::paper_truth();
    let basis = GaussianBasis::paper();
    let params = basic_params(dt, Projection::BoxConstrained);
    let (gamma, a_min, m) = (params.gains.gamma, params.gains.a_min, 9);
    let mut ctl =
        Controller::new(Region::unit_square(), basis.clone(), params, IntegrationMethod::Exact).unwrap();
    let p0 = Point::new(0.5, 0.5);
    let moments = ctl
        .evaluate(0, &RobotState { position: p0, estimate: ParamVector::filled(m, 1.0) }, &[])
        .unwrap()
        .moments;
    let mass: Vec<f64> = moments.mass().to_vec();
    let first_at_origin: Vec<Point> = moments.first().iter().zip(&mass).map(|(&b, &w)| b + p0 * w).collect();
    let mut a = vec![a_min; m];
    let mut big_lambda = vec![0.0; m * m];
    let mut small_lambda = vec![0.0; m];
    let mut out = Vec::new();
    let last = (times[times.len() - 1] / dt).round() as u64;
    for k in 0..=last {
        let t = k as f64 * dt;
        if times.iter().any(|&s| (s / dt).round() as u64 == k) {
            out.push(a.iter().zip(truth.as_slice()).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt());
        }
        let p = path(t);
        let kp: Vec<f64> = basis.gaussians().iter().map(|g| g.eval(p)).collect();
        let phi: f64 = kp.iter().zip(truth.as_slice()).map(|(k, a)| k * a).sum();
        let b: Vec<Point> = first_at_origin.iter().zip(&mass).map(|(&f, &w)| f - p * w).collect();
        let estimated_mass: f64 = mass.iter().zip(&a).map(|(w, x)| w * x).sum();
        // Eq. (15): a'_pre = -F a - gamma (Lambda a - lambda), F = B B^T / M^ (eq. 14).
        let ba = b.iter().zip(&a).fold(Point::ORIGIN, |s, (&bj, &x)| s + bj * x);
        let rate: Vec<f64> = (0..m)
            .map(|r| {
                let lambda_a: f64 = (0..m).map(|c| big_lambda[r * m + c] * a[c]).sum();
                -b[r].dot(ba) / estimated_mass - gamma * (lambda_a - small_lambda[r])
            })
            .collect();
        // Eq. (16)-(17) with Gamma = I, then eq. (13) with w = 1.
        for (x, r) in a.iter_mut().zip(&rate) {
            *x = (*x + dt * r).max(a_min);
        }
        for r in 0..m {
            for c in 0..m {
                big_lambda[r * m + c] += dt * kp[r] * kp[c];
            }
            small_lambda[r] += dt * kp[r] * phi;
        }
    }
    out
}

#[test]
fn the_projected_step_converges_to_the_continuous_law_and_the_clamp_does_not() {
    let times = [2.0, 4.0, 8.0];
    let reference = reference_run(1e-5, &times);
    eprintln!("reference (explicit, dt = 1e-5): {reference:?}");
    // The reference itself has converged: twice its step changes it by well under the tolerance.
    for (r2, r) in reference_run(2e-5, &times).iter().zip(&reference) {
        assert!((r2 - r).abs() <= 0.01 * r, "explicit Euler at 2e-5 gives {r2}, at 1e-5 {r}");
    }
    for dt in [0.01, 0.001] {
        let errors = controller_run(dt, Projection::BoxConstrained, &times);
        eprintln!("box, dt = {dt}: {errors:?}");
        for ((t, e), r) in times.iter().zip(&errors).zip(&reference) {
            assert!((e - r).abs() <= 0.1 * r, "t = {t}, dt = {dt}: box step {e}, continuous law {r}");
        }
    }
    // The clamp at the preset's step is far from the law (what the box-constrained solve fixes).
    let clamp = controller_run(0.01, Projection::Clamp, &times);
    eprintln!("clamp, dt = 0.01: {clamp:?}");
    assert!(
        times.iter().zip(&clamp).zip(&reference).any(|((_, e), r)| (e - r).abs() > 0.5 * r),
        "the clamp {clamp:?} agrees with the law {reference:?}: the test no longer tells the two apart"
    );
}

/// The projected fixed-point residual of eq. (16)-(17) at one state: g = F a + gamma (Lambda a -
/// lambda) is the negated pre-projection rate; a free entry must have g_j = 0, a bound one g_j >= 0.
/// Returns the residual entries (g_j on free entries, min(g_j, 0) on bound ones) and the scale
/// gamma |lambda| they are measured against.
fn fixed_point_residual(
    eval: &covey_core::CellEvaluation,
    adaptation: &Adaptation,
    a: &ParamVector,
    gamma: f64,
    a_min: f64,
) -> (Vec<f64>, f64) {
    let m = a.len();
    let b = eval.moments.first();
    let mass = eval.moments.weighted_mass(a);
    let ba = b.iter().zip(a.as_slice()).fold(Point::ORIGIN, |s, (&bj, &x)| s + bj * x);
    let lam = adaptation.lambda_matrix.as_slice();
    let lv = adaptation.lambda_vector.as_slice();
    let residual = (0..m)
        .map(|r| {
            let lambda_a: f64 = (0..m).map(|c| lam[r * m + c] * a.as_slice()[c]).sum();
            let g = b[r].dot(ba) / mass + gamma * (lambda_a - lv[r]);
            if a.as_slice()[r] > a_min {
                g
            } else {
                g.min(0.0)
            }
        })
        .collect();
    let scale = gamma * adaptation.lambda_vector.norm();
    (residual, scale)
}

/// With noisy measurements the multipliers of the bound entries stay positive at equilibrium, so
/// the clamp's fixed point is not the law's. Over the last third of a 60 s run with noise of
/// standard deviation 0.5 (fixed seed) along the path, the time average of the projected
/// fixed-point residual, relative to gamma |lambda|, is below 1e-8 for the box-constrained step
/// (it telescopes to the drift of a^ over the window; measured 2.4e-10) and above 1e-5 for the
/// clamp (measured 1.3e-4, from bound entries held where the law releases them).
#[test]
fn under_noise_the_projected_step_has_the_laws_fixed_point_and_the_clamp_does_not() {
    let run = |projection: Projection| -> f64 {
        let (dt, duration, noise) = (0.01, 60.0, 0.5);
        let truth = common::paper_truth();
        let basis = GaussianBasis::paper();
        let params = basic_params(dt, projection);
        let (gamma, a_min) = (params.gains.gamma, params.gains.a_min);
        let mut ctl =
            Controller::new(Region::unit_square(), basis.clone(), params, IntegrationMethod::Exact).unwrap();
        let mut rng = common::Rng::new(common::SEED);
        let mut estimate = ctl.initial_state(path(0.0)).estimate;
        let mut adaptation = Adaptation::new(9);
        let steps = (duration / dt) as u64;
        let (mut sum, mut scale, mut count) = (vec![0.0; 9], 0.0, 0.0);
        for k in 0..=steps {
            let t = k as f64 * dt;
            let own = RobotState { position: path(t), estimate };
            let eval = ctl.evaluate(0, &own, &[]).unwrap();
            if k >= 2 * steps / 3 {
                let (residual, s) = fixed_point_residual(&eval, &adaptation, &estimate, gamma, a_min);
                sum.iter_mut().zip(&residual).for_each(|(a, r)| *a += r);
                scale += s;
                count += 1.0;
            }
            let phi = basis.phi(own.position, &truth) + noise * rng.normal();
            estimate = ctl.advance(0, t, &own, &eval, &mut adaptation, &[], phi).unwrap().next.estimate;
        }
        let mean = ParamVector::from_slice(&sum.iter().map(|s| s / count).collect::<Vec<_>>());
        mean.norm() / (scale / count)
    };
    let boxed = run(Projection::BoxConstrained);
    let clamp = run(Projection::Clamp);
    eprintln!("time-averaged fixed-point residual / (gamma |lambda|): box {boxed:e}, clamp {clamp:e}");
    assert!(boxed <= 1e-8, "the box-constrained step's residual {boxed:e}");
    assert!(clamp >= 1e-5, "the clamp's residual {clamp:e}: the test no longer tells the two apart");
}
