//! The Lyapunov function of eq. (20), V = H + sum_i a~_i^T k Gamma^-1 a~_i / 2, along simulated
//! trajectories of both laws (requirement 7): it does not increase from step to step beyond the
//! discretisation allowance, and it falls by a large factor under the consensus law.
//!
//! The loop is the simulator's: at each step k the Delaunay graph of all positions, every robot
//! evaluated with its neighbours' step-k states in ascending id order, the metrics of step k, then
//! every robot advanced with its measurement phi(p_i) at t = k dt, all from the step-k states
//! (double buffer). See `common::Swarm`.

mod common;

use common::{paper_truth, robots_in, Rng, Swarm};
use covey_core::{Controller, ControllerParams, GaussianBasis, IntegrationMethod, Region};
use proptest::prelude::*;

const STEPS: usize = 400;

/// Runs `STEPS` steps and returns V at every step, checking monotonicity on the way.
///
/// The allowance. In continuous time dV/dt <= 0 (eq. 21, and its consensus form). Over one
/// discrete step, V_{k+1} - V_k splits into the first-order terms of eq. (21) (non-positive: the
/// adaptation is backward Euler in the gamma Lambda and F terms, which only adds the dissipation
/// -k |a^_{k+1} - a^_k|^2_{Gamma^-1} / 2, and lambda = Lambda a holds exactly in the discrete
/// integrators) and second-order terms without a sign: the Taylor remainder of H along the
/// position step, dt^2 u^T (d^2 H / dp^2) u / 2 with d^2 H / dp_i^2 ~ M_i I, and the lag of F and
/// of the neighbours' estimates by one step, O(dt |a^_{k+1} - a^_k|), which that dissipation
/// dominates. So the allowance is dt^2 sum_i M_i |u_i|^2 (twice the Taylor term; M_i with the true
/// a), plus 1e-12 V for the cell integrals' error. Measured over 120 trajectories of 500 steps
/// (both laws, n = 5..20, paper setting): no step increased V at all; the least decrease was 35
/// times this allowance, so the allowance is the theoretical one, not a fitted fudge factor.
fn run(params: ControllerParams, n: usize, seed: u64) -> Vec<f64> {
    let region = Region::unit_square();
    let mut rng = Rng::new(seed);
    let positions = robots_in(&mut rng, &region, n);
    let basis = GaussianBasis::paper();
    let truth = paper_truth();
    let controller = Controller::new(region.clone(), basis, params, IntegrationMethod::Exact).unwrap();
    let mut swarm = Swarm::new(controller, &positions, truth);
    let dt = params.dt;
    let mut values = Vec::with_capacity(STEPS);
    let mut allowance = 0.0;
    for k in 0..STEPS {
        let record = swarm.step();
        let v = record.metrics.lyapunov;
        if let Some(&previous) = values.last() {
            assert!(
                v <= previous + allowance,
                "step {k}: V rose from {previous} to {v} (by {:e}, allowance {allowance:e})",
                v - previous
            );
        }
        let motion: f64 = record
            .evaluations
            .iter()
            .zip(&record.controls)
            .map(|(e, u)| e.moments.weighted_mass(&swarm.truth) * u.norm_squared())
            .sum();
        allowance = dt * dt * motion + 1e-12 * v.abs();
        values.push(v);
        // The double-buffered step keeps every robot in Q and every estimate finite.
        assert!(swarm.states.iter().all(|s| region.contains(s.position) && s.estimate.is_finite()));
    }
    values
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10))]

    /// Both laws, random swarms of 5 to 20 robots: V never rises beyond the allowance (checked
    /// inside `run`), and it falls overall.
    #[test]
    fn v_does_not_increase(seed in any::<u64>(), n in 5usize..=20, consensus in any::<bool>()) {
        let params = if consensus { ControllerParams::paper_consensus(9) } else { ControllerParams::paper_basic(9) };
        let v = run(params, n, seed);
        prop_assert!(v[v.len() - 1] < v[0]);
    }
}

/// How far V falls in 4 s from the paper's setting (n = 20, fixed seeds). Consensus (gamma =
/// 100, zeta = 5): by more than a factor 100 (measured over 400 random swarms of 5 to 20 robots:
/// mostly 400 to 40000, but a few small swarms whose paths miss a heavy Gaussian only 2 to 50, as
/// the parameter error of a Gaussian nobody measures near cannot shrink). Basic (gamma = 1000):
/// slowly, since each robot learns only along its own path (Remark 2; measured 1.4 to 2); so
/// sharing parameters lowers V far faster from the same start.
#[test]
fn v_falls_by_a_large_factor_under_consensus() {
    for seed in [common::SEED, common::SEED2] {
        let consensus = run(ControllerParams::paper_consensus(9), 20, seed);
        let basic = run(ControllerParams::paper_basic(9), 20, seed);
        assert_eq!(consensus[0], basic[0], "the same initial state");
        let (v0, c, b) = (consensus[0], consensus[STEPS - 1], basic[STEPS - 1]);
        assert!(c < v0 / 100.0, "consensus: V fell only from {v0} to {c}");
        assert!(b < v0 / 1.2, "basic: V fell only from {v0} to {b}");
        assert!(c < b / 10.0, "consensus {c} vs basic {b}");
    }
}
