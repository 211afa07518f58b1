//! The control law's step (requirements 5, 6, 10): the projection keeps every estimate at or above
//! a_min, the step is the documented implicit scheme (checked against an independent
//! re-derivation), the consensus terms sum to zero over the graph, and the weightings w(t).

mod common;

use common::{brute_force_box, kkt_violation, random_basis, random_region, robots_in, Rng};
use covey_core::{
    Adaptation, Controller, ControllerParams, Gains, GaussianBasis, IntegrationMethod, Law, NeighbourGraph,
    NeighbourState, ParamVector, Point, Projection, Region, RobotState, SwarmMetrics, Weighting,
};
use proptest::prelude::*;

/// Random gains that pass validation, with a random law and weighting.
fn random_params(rng: &mut Rng, m: usize) -> ControllerParams {
    let dt = rng.log_range(1e-3, 0.05);
    let k = rng.range(0.1, 3.0).min(1.0 / dt);
    let law = if rng.chance(0.5) { Law::Basic } else { Law::Consensus { zeta: rng.log_range(0.1, 10.0) } };
    let weighting = match rng.int(0, 5) {
        0 => Weighting::Constant { value: rng.range(0.0, 2.0) },
        1 => Weighting::SquareWave { until: rng.range(0.0, 2.0) },
        2 => Weighting::ExponentialDecay { rate: rng.range(0.0, 3.0) },
        3 => Weighting::DecayingSigmoid { centre: rng.range(0.0, 2.0) },
        4 => Weighting::SpeedSquared { until: rng.range(0.0, 2.0) },
        _ => Weighting::Forgetting { rate: rng.range(0.0, 3.0) },
    };
    let gain: Vec<f64> = (0..m).map(|_| rng.log_range(0.1, 10.0)).collect();
    let params = ControllerParams {
        gains: Gains {
            k,
            gamma: rng.log_range(1.0, 1000.0),
            adaptation_gain: ParamVector::from_slice(&gain),
            law,
            a_min: rng.log_range(0.01, 1.0),
        },
        weighting,
        dt,
        projection: Projection::BoxConstrained,
    };
    params.validate(m).expect("random params are valid");
    params
}

/// An estimate with entries at a_min or above it (some exactly at it).
fn random_estimate(rng: &mut Rng, m: usize, a_min: f64) -> ParamVector {
    let v: Vec<f64> =
        (0..m).map(|_| if rng.chance(0.3) { a_min } else { a_min * rng.log_range(1.0, 1000.0) }).collect();
    ParamVector::from_slice(&v)
}

/// Integrators as after a few random measurement steps: Lambda PSD, lambda arbitrary.
fn random_adaptation(rng: &mut Rng, basis: &GaussianBasis, region: &Region) -> Adaptation {
    let m = basis.len();
    let mut a = Adaptation::new(m);
    for _ in 0..rng.int(0, 20) {
        let k = basis.eval(common::point_in(rng, region.vertices()));
        a.lambda_matrix.decay_add_outer(1.0, rng.range(0.0, 0.05), &k);
        let phi = rng.range(-50.0, 200.0);
        for (l, kj) in a.lambda_vector.as_mut_slice().iter_mut().zip(k.as_slice()) {
            *l += 0.02 * phi * kj;
        }
    }
    a
}

/// What [`expected_step`] gives: the next position, the system S and right-hand side of step 4
/// (dense), and the integrators Lambda (row-major) and lambda.
struct ExpectedStep {
    position: Point,
    system: Vec<Vec<f64>>,
    rhs: Vec<f64>,
    lambda_matrix: Vec<f64>,
    lambda_vector: Vec<f64>,
}

/// The documented discrete step (controller module docs, steps 2-5), written out independently.
#[allow(clippy::too_many_arguments)]
fn expected_step(
    params: &ControllerParams,
    basis: &GaussianBasis,
    t: f64,
    own: &RobotState,
    eval: &covey_core::CellEvaluation,
    adaptation: &Adaptation,
    neighbours: &[NeighbourState],
    phi: f64,
) -> ExpectedStep {
    let m = basis.len();
    let (dt, g) = (params.dt, &params.gains);
    let u = eval.estimated_offset * g.k;
    let k_i: Vec<f64> = basis.gaussians().iter().map(|gauss| gauss.eval(own.position)).collect();
    let w = params.weighting.weight(t, u.norm_squared());
    let (decay, input) = match params.weighting {
        Weighting::Forgetting { rate } if rate > 0.0 => ((-rate * dt).exp(), -(-rate * dt).exp_m1() / rate),
        _ => (1.0, dt),
    };
    let lam: Vec<f64> = (0..m * m)
        .map(|rc| decay * adaptation.lambda_matrix.as_slice()[rc] + input * w * k_i[rc / m] * k_i[rc % m])
        .collect();
    let lv: Vec<f64> =
        (0..m).map(|j| decay * adaptation.lambda_vector.as_slice()[j] + input * w * phi * k_i[j]).collect();
    let zeta = match g.law {
        Law::Basic => 0.0,
        Law::Consensus { zeta } => zeta,
    };
    let b = eval.moments.first();
    let mass = eval.moments.weighted_mass(&own.estimate);
    let mut s = vec![vec![0.0; m]; m];
    let mut rhs = vec![0.0; m];
    for r in 0..m {
        for c in 0..m {
            let f = if mass > 0.0 { b[r].dot(b[c]) / mass } else { 0.0 };
            s[r][c] = dt * (f + g.gamma * lam[r * m + c]);
        }
        let inv = 1.0 / g.adaptation_gain.as_slice()[r];
        // The own-degree consensus term: explicit as far as a^(k)'s weight stays >= 0.
        let own_coupling = dt * zeta * neighbours.len() as f64;
        let explicit = own_coupling.min(inv);
        s[r][r] += inv + own_coupling - explicit;
        let coupling: f64 = neighbours.iter().map(|n| n.state.estimate.as_slice()[r]).sum();
        rhs[r] = (inv - explicit) * own.estimate.as_slice()[r] + dt * (g.gamma * lv[r] + zeta * coupling);
    }
    ExpectedStep { position: own.position + u * dt, system: s, rhs, lambda_matrix: lam, lambda_vector: lv }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Requirement 5, and the step itself: for random states, integrators, measurements (also
    /// negative ones, which drive estimates down onto the bound), neighbours, gains, laws and
    /// weightings, every entry of the next estimate is >= a_min, the step matches the documented
    /// scheme, and the robot stays in Q.
    #[test]
    fn the_step_is_the_documented_scheme_and_respects_a_min(seed in any::<u64>(), m in 1usize..=16) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let region = case.region.clone();
        let (lo, hi) = region.bounding_box();
        let basis = random_basis(&mut rng, m, lo.midpoint(hi), case.scale, 1.5, (0.1, 0.6));
        let params = random_params(&mut rng, m);
        let a_min = params.gains.a_min;
        let mut ctl = Controller::new(region.clone(), basis.clone(), params, IntegrationMethod::Exact).unwrap();

        let n = rng.int(1, 12);
        let positions = robots_in(&mut rng, &region, n);
        let graph = NeighbourGraph::delaunay(&positions).unwrap();
        let states: Vec<RobotState> = positions
            .iter()
            .map(|&p| RobotState { position: p, estimate: random_estimate(&mut rng, m, a_min) })
            .collect();
        let i = rng.int(0, n - 1);
        let neighbours: Vec<NeighbourState> =
            graph.neighbours(i).iter().map(|&j| NeighbourState { id: j, state: states[j as usize] }).collect();
        let own = states[i];
        let eval = ctl.evaluate(i as u32, &own, &neighbours).unwrap();
        // The evaluation is the cell's moments with the robot's own estimate.
        let mass = eval.moments.weighted_mass(&own.estimate);
        prop_assert_eq!(eval.estimated_mass, mass);
        prop_assert!(mass > 0.0);
        let offset = eval.moments.weighted_first(&own.estimate) * (1.0 / mass);
        prop_assert!((eval.estimated_offset - offset).norm() <= 1e-15 * region.diameter());
        // The estimated centroid lies in the cell.
        prop_assert!(covey_core::geometry::polygon::contains(ctl.last_cell(), own.position + offset, 1e-9 * region.diameter()));

        let before = random_adaptation(&mut rng, &basis, &region);
        let phi = if rng.chance(0.3) { -rng.log_range(1.0, 1e4) } else { basis.phi(own.position, &random_estimate(&mut rng, m, a_min)) };
        let t = rng.range(0.0, 3.0);
        let mut adaptation = before.clone();
        let step = ctl.advance(i as u32, t, &own, &eval, &mut adaptation, &neighbours, phi).unwrap();

        for (j, &a) in step.next.estimate.as_slice().iter().enumerate() {
            prop_assert!(a >= a_min, "entry {j} = {a} < a_min = {a_min}");
        }
        let ExpectedStep { position, system, rhs, lambda_matrix: lam, lambda_vector: lv } =
            expected_step(&params, &basis, t, &own, &eval, &before, &neighbours, phi);
        prop_assert_eq!(step.control, eval.estimated_offset * params.gains.k);
        prop_assert!((step.next.position - position).norm() <= 1e-15 * region.diameter());
        prop_assert!(region.contains(step.next.position), "k dt <= 1 keeps the robot in Q");
        // The estimate is the box-constrained minimiser of step 4: its KKT conditions hold for
        // the independently built system, and for small m it is the brute-force enumeration's.
        let estimate = step.next.estimate.as_slice();
        let violation = kkt_violation(&system, &rhs, a_min, estimate);
        prop_assert!(violation <= 1e-10, "KKT violated by {violation:e}: {estimate:?}");
        if m <= 8 {
            let reference = brute_force_box(&system, &rhs, a_min);
            let size = reference.iter().map(|v| v * v).sum::<f64>().sqrt();
            let far = estimate.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            prop_assert!(far <= 1e-8 * size, "estimate {estimate:?}, brute force {reference:?}");
        }
        for (x, y) in adaptation.lambda_matrix.as_slice().iter().zip(&lam) {
            prop_assert!((x - y).abs() <= 1e-14 * (x.abs() + y.abs()) + 1e-300);
        }
        for (x, y) in adaptation.lambda_vector.as_slice().iter().zip(&lv) {
            prop_assert!((x - y).abs() <= 1e-13 * (x.abs() + y.abs()) + 1e-300);
        }
    }

    /// Requirement 6: the consensus terms sum to zero over the graph, sum_i sum_{j in N_i}
    /// (a_i - a_j) = 0, for random estimates on random Delaunay graphs; so the disagreement
    /// metric, sum_i (a_i - a)^T sum_{j in N_i} (a_i - a_j), is the Laplacian form
    /// sum over edges of |a_i - a_j|^2, whatever the true a.
    #[test]
    fn consensus_terms_sum_to_zero(seed in any::<u64>(), n in 1usize..=60, m in 1usize..=32) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let positions = robots_in(&mut rng, &case.region, n);
        let graph = NeighbourGraph::delaunay(&positions).unwrap();
        let estimates: Vec<ParamVector> = (0..n).map(|_| random_estimate(&mut rng, m, 0.1)).collect();
        let mut total = vec![0.0; m];
        let mut magnitude = 0.0f64;
        for i in 0..n {
            for &j in graph.neighbours(i) {
                let d = estimates[i].sub(&estimates[j as usize]);
                for (t, x) in total.iter_mut().zip(d.as_slice()) {
                    *t += x;
                }
                magnitude += estimates[i].norm() + estimates[j as usize].norm();
            }
        }
        let sum = ParamVector::from_slice(&total).norm();
        prop_assert!(sum <= 1e-14 * magnitude, "consensus terms sum to {sum:e} (magnitude {magnitude:e})");

        // The same through the controller's metrics.
        let region = case.region.clone();
        let (lo, hi) = region.bounding_box();
        let basis = random_basis(&mut rng, m, lo.midpoint(hi), case.scale, 1.0, (0.1, 0.5));
        let mut ctl = Controller::new(region, basis, ControllerParams::paper_consensus(m), IntegrationMethod::Exact).unwrap();
        let states: Vec<RobotState> =
            positions.iter().zip(&estimates).map(|(&p, &e)| RobotState { position: p, estimate: e }).collect();
        let laplacian: f64 = (0..n)
            .flat_map(|i| graph.neighbours(i).iter().map(move |&j| (i, j as usize)))
            .filter(|&(i, j)| i < j)
            .map(|(i, j)| estimates[i].sub(&estimates[j]).norm().powi(2))
            .sum();
        for _ in 0..3 {
            let truth = random_estimate(&mut rng, m, 0.1);
            let robots: Vec<_> = (0..n)
                .map(|i| {
                    let nbs: Vec<NeighbourState> = graph.neighbours(i).iter().map(|&j| NeighbourState { id: j, state: states[j as usize] }).collect();
                    let eval = ctl.evaluate(i as u32, &states[i], &nbs).unwrap();
                    ctl.metrics(&states[i], &eval, &nbs, &truth)
                })
                .collect();
            let disagreement = SwarmMetrics::from_robots(&robots).disagreement;
            // Rounding: each term (a_i - a) . (a_i - a_j) is summed with relative error ~1e-16 m.
            let rounding: f64 = (0..n)
                .flat_map(|i| graph.neighbours(i).iter().map(move |&j| (i, j as usize)))
                .map(|(i, j)| (estimates[i].norm() + truth.norm()) * estimates[i].sub(&estimates[j]).norm())
                .sum::<f64>()
                * 1e-15
                * m as f64;
            prop_assert!(
                (disagreement - laplacian).abs() <= rounding + 1e-14 * laplacian,
                "disagreement {disagreement}, Laplacian form {laplacian}"
            );
        }
    }
}

/// The projection is active: a strongly negative measurement drives the unprojected estimate far
/// below a_min near the robot, and the step holds those entries at a_min exactly.
#[test]
fn a_negative_measurement_clamps_at_a_min() {
    let basis = GaussianBasis::paper();
    let params = ControllerParams::paper_basic(9);
    let a_min = params.gains.a_min;
    let mut ctl = Controller::new(Region::unit_square(), basis, params, IntegrationMethod::Exact).unwrap();
    let own = ctl.initial_state(Point::new(0.2, 0.3));
    let eval = ctl.evaluate(0, &own, &[]).unwrap();
    let mut adaptation = Adaptation::new(9);
    let step = ctl.advance(0, 0.0, &own, &eval, &mut adaptation, &[], -1e4).unwrap();
    let a = step.next.estimate;
    assert!(a.as_slice().iter().all(|&x| x >= a_min));
    // The Gaussians around the robot's corner (centres (1/6, 1/6), (1/2, 1/6), (1/6, 1/2), ...).
    for j in [0, 1, 3, 4] {
        assert_eq!(a.as_slice()[j], a_min, "entry {j}: {:?}", a.as_slice());
    }
    // A positive one raises the estimate near the robot above the bound.
    let mut adaptation = Adaptation::new(9);
    let step = ctl.advance(0, 0.0, &own, &eval, &mut adaptation, &[], 50.0).unwrap();
    assert!(step.next.estimate.as_slice()[0] > 1.0);
}

#[test]
fn weightings_at_a_few_times() {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs().max(1.0);
    assert_eq!(Weighting::Constant { value: 0.7 }.weight(123.0, 5.0), 0.7);
    let square = Weighting::SquareWave { until: 2.0 };
    assert_eq!(square.weight(0.0, 9.0), 1.0);
    assert_eq!(square.weight(1.999_999, 9.0), 1.0);
    assert_eq!(square.weight(2.0, 9.0), 0.0);
    assert_eq!(square.weight(50.0, 9.0), 0.0);
    let exp = Weighting::ExponentialDecay { rate: 0.5 };
    assert_eq!(exp.weight(0.0, 0.0), 1.0);
    assert!(close(exp.weight(2.0, 0.0), (-1.0f64).exp()));
    let sigmoid = Weighting::DecayingSigmoid { centre: 3.0 };
    assert!(close(sigmoid.weight(3.0, 0.0), 0.5));
    assert!(sigmoid.weight(0.0, 0.0) > 0.999_9 && sigmoid.weight(0.0, 0.0) <= 1.0);
    assert!(sigmoid.weight(6.0, 0.0) < 1e-4 && sigmoid.weight(6.0, 0.0) >= 0.0);
    // 1/2 (erf(c - t) + 1) is symmetric about c.
    assert!(close(sigmoid.weight(2.0, 0.0) + sigmoid.weight(4.0, 0.0), 1.0));
    let times: Vec<f64> = (0..60).map(|k| k as f64 * 0.1).collect();
    assert!(times.windows(2).all(|t| sigmoid.weight(t[1], 0.0) <= sigmoid.weight(t[0], 0.0)));
    let speed = Weighting::SpeedSquared { until: 1.0 };
    assert_eq!(speed.weight(0.5, 0.36), 0.36);
    assert_eq!(speed.weight(1.0, 0.36), 0.0);
    let forget = Weighting::Forgetting { rate: 2.0 };
    assert_eq!(forget.weight(7.0, 0.3), 1.0);
    assert!(close(forget.decay(0.01), (-0.02f64).exp()));
    for w in [square, exp, sigmoid, speed, Weighting::Constant { value: 2.0 }] {
        assert_eq!(w.decay(0.01), 1.0, "{w:?} does not forget");
    }
}

/// The weighting as the controller applies it to the integrators of eq. (13).
#[test]
fn weightings_drive_the_integrators() {
    let basis = GaussianBasis::paper();
    let p = Point::new(0.4, 0.6);
    let k = basis.eval(p);
    let phi = basis.phi(p, &common::paper_truth());
    let run = |weighting: Weighting, times: &[f64]| -> Vec<Adaptation> {
        let mut params = ControllerParams::paper_consensus(9);
        params.weighting = weighting;
        let mut ctl =
            Controller::new(Region::unit_square(), basis.clone(), params, IntegrationMethod::Exact).unwrap();
        let own = ctl.initial_state(p);
        let eval = ctl.evaluate(0, &own, &[]).unwrap();
        let mut a = Adaptation::new(9);
        times
            .iter()
            .map(|&t| {
                ctl.advance(0, t, &own, &eval, &mut a, &[], phi).unwrap();
                a.clone()
            })
            .collect()
    };
    let dt = 0.01;
    // Square wave: Lambda grows by dt K K^T before T_w, not at all from T_w on.
    let a = run(Weighting::SquareWave { until: 0.02 }, &[0.0, 0.01, 0.02, 0.03]);
    let kk = |r: usize, c: usize| k.as_slice()[r] * k.as_slice()[c];
    assert!((a[0].lambda_matrix.get(1, 2) - dt * kk(1, 2)).abs() <= 1e-15 * kk(1, 2));
    assert!((a[1].lambda_matrix.get(1, 2) - 2.0 * dt * kk(1, 2)).abs() <= 1e-15 * kk(1, 2));
    assert_eq!(a[2], a[1]);
    assert_eq!(a[3], a[1]);
    assert!((a[1].lambda_vector.as_slice()[4] - 2.0 * dt * phi * k.as_slice()[4]).abs() <= 1e-14 * phi);
    // Forgetting: Lambda <- e^{-r dt} Lambda + (1 - e^{-r dt}) / r K K^T.
    let a = run(Weighting::Forgetting { rate: 3.0 }, &[0.0, 0.01, 0.02]);
    let decay = (-3.0 * dt).exp();
    let input = (1.0 - decay) / 3.0;
    assert!(input < dt && input > dt * (1.0 - 1.5 * dt), "the input weight is dt to first order");
    for r in 0..9 {
        for c in 0..9 {
            let expected = input * kk(r, c) * (1.0 + decay + decay * decay);
            assert!((a[2].lambda_matrix.get(r, c) - expected).abs() <= 1e-14 * expected.abs().max(1e-300));
        }
    }
    // Speed squared: w = |u|^2.
    let mut params = ControllerParams::paper_consensus(9);
    params.weighting = Weighting::SpeedSquared { until: 1.0 };
    let mut ctl =
        Controller::new(Region::unit_square(), basis.clone(), params, IntegrationMethod::Exact).unwrap();
    let own = ctl.initial_state(p);
    let eval = ctl.evaluate(0, &own, &[]).unwrap();
    let mut a = Adaptation::new(9);
    let out = ctl.advance(0, 0.0, &own, &eval, &mut a, &[], phi).unwrap();
    let w = out.control.norm_squared();
    assert!(w > 0.0);
    assert!((a.lambda_matrix.get(3, 3) - dt * w * kk(3, 3)).abs() <= 1e-14 * kk(3, 3) * w);
}

/// Each robot's metric terms are the paper's quantities, and the swarm metrics combine them.
#[test]
fn metrics_are_the_papers_quantities() {
    let mut rng = Rng::new(common::SEED);
    let region = Region::unit_square();
    let basis = GaussianBasis::paper();
    let mut params = ControllerParams::paper_consensus(9);
    params.gains.adaptation_gain = ParamVector::from_slice(&[1.0, 2.0, 0.5, 1.0, 3.0, 1.0, 1.0, 0.25, 1.0]);
    let mut ctl = Controller::new(region.clone(), basis, params, IntegrationMethod::Exact).unwrap();
    let truth = common::paper_truth();
    let positions = robots_in(&mut rng, &region, 8);
    let graph = NeighbourGraph::delaunay(&positions).unwrap();
    let states: Vec<RobotState> = positions
        .iter()
        .map(|&p| RobotState { position: p, estimate: random_estimate(&mut rng, 9, 0.1) })
        .collect();
    let mut robots = Vec::new();
    for (i, own) in states.iter().enumerate() {
        let nbs: Vec<NeighbourState> = graph
            .neighbours(i)
            .iter()
            .map(|&j| NeighbourState { id: j, state: states[j as usize] })
            .collect();
        let eval = ctl.evaluate(i as u32, own, &nbs).unwrap();
        let r = ctl.metrics(own, &eval, &nbs, &truth);
        let error = own.estimate.sub(&truth);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * b.abs().max(1e-300);
        assert!(close(r.parameter_error, error.norm()));
        let lyap: f64 = (0..9)
            .map(|j| 0.5 * 3.0 * error.as_slice()[j].powi(2) / params.gains.adaptation_gain.as_slice()[j])
            .sum();
        assert!(close(r.lyapunov_parameter_term, lyap));
        let disagreement: f64 = nbs.iter().map(|n| error.dot(&own.estimate.sub(&n.state.estimate))).sum();
        assert!(close(r.disagreement, disagreement), "robot {i}: {} vs {disagreement}", r.disagreement);
        assert!(close(r.cost, 0.5 * eval.moments.weighted_second(&truth)));
        let m = eval.moments.weighted_mass(&truth);
        assert!(close(r.true_position_error, (eval.moments.weighted_first(&truth) * (1.0 / m)).norm()));
        assert!(close(r.estimated_position_error, eval.estimated_offset.norm()));
        robots.push(r);
    }
    let s = SwarmMetrics::from_robots(&robots);
    let n = robots.len() as f64;
    let sum = |f: fn(&covey_core::RobotMetrics) -> f64| robots.iter().map(f).sum::<f64>();
    assert!((s.cost - sum(|r| r.cost)).abs() <= 1e-14 * s.cost);
    assert!((s.lyapunov - s.cost - sum(|r| r.lyapunov_parameter_term)).abs() <= 1e-12 * s.lyapunov);
    assert!((s.parameter_error - sum(|r| r.parameter_error) / n).abs() <= 1e-14 * s.parameter_error);
    assert!((s.true_position_error - sum(|r| r.true_position_error) / n).abs() <= 1e-14);
    assert!((s.estimated_position_error - sum(|r| r.estimated_position_error) / n).abs() <= 1e-14);
    assert!((s.disagreement - sum(|r| r.disagreement)).abs() <= 1e-12 * s.disagreement.abs());
    assert_eq!(SwarmMetrics::from_robots(&[]), SwarmMetrics::default());
}

/// A controller sized for d neighbours builds cells with d neighbours without growing its
/// buffers (what lets a robot's control loop run allocation-free).
#[test]
fn reserved_cell_buffers_do_not_grow_with_that_many_neighbours() {
    let basis = GaussianBasis::paper();
    let mut ctl = Controller::new(
        Region::unit_square(),
        basis.clone(),
        ControllerParams::paper_consensus(basis.len()),
        IntegrationMethod::Exact,
    )
    .unwrap();
    let degree = 64;
    ctl.reserve_neighbours(degree);
    let capacity = ctl.cell_capacity();
    assert!(capacity >= 4 + degree, "capacity {capacity}");
    // A robot in the middle of a ring of neighbours: a cell with one edge per neighbour.
    let me = ctl.initial_state(Point::new(0.5, 0.5));
    let ring: Vec<NeighbourState> = (0..degree as u32)
        .map(|j| {
            let angle = f64::from(j) * core::f64::consts::TAU / degree as f64;
            let p = Point::new(0.5 + 0.1 * angle.cos(), 0.5 + 0.1 * angle.sin());
            NeighbourState { id: j + 1, state: ctl.initial_state(p) }
        })
        .collect();
    ctl.evaluate(0, &me, &ring).unwrap();
    assert_eq!(ctl.last_cell().len(), degree, "one edge per neighbour");
    assert_eq!(ctl.cell_capacity(), capacity, "the buffers grew");
}
