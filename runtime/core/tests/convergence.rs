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
