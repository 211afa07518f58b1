//! The host's side of the MCU check: one robot's steps taken from a run of the simulator, written
//! as the firmware's inputs file, and the host's own results of the same steps (the expectation the
//! firmware's bits are compared with).
//!
//! The robot is stepped here beside the simulator, with its own [`Controller`] and integrators, and
//! every step's result must equal the simulator's next state bit for bit: what is exported is the
//! simulator's run, and what is expected is what the simulator computes.

use crate::simulate::Simulator;
use covey_core::{
    Adaptation, Controller, ControllerParams, GaussianBasis, IntegrationMethod, NeighbourState, Region,
    RobotState,
};
use covey_node::measure::SensorModel;
use covey_node::scenario::Scenario;

/// The file's first bytes (the firmware's `inputs.rs` reads the same layout).
pub const MAGIC: &[u8; 8] = b"CVYMCU01";

/// One exported step: what the robot had before it, and the host's result.
#[derive(Clone, Debug)]
pub struct ExportedStep {
    pub step: u64,
    pub t: f64,
    pub measurement: f64,
    pub own: RobotState,
    pub adaptation: Adaptation,
    pub neighbours: Vec<NeighbourState>,
    /// The host's result, in the firmware's order: next position (2), next estimate (m), control
    /// (2), estimated mass, estimated offset (2), Lambda after the step (m x m), lambda (m).
    pub expected: Vec<f64>,
}

/// A robot's exported steps.
#[derive(Clone, Debug)]
pub struct Export {
    pub robot: u32,
    pub m: usize,
    pub steps: Vec<ExportedStep>,
}

/// The firmware runs the paper's consensus controller with exact integrals; a scenario that
/// differs cannot be compared with it.
///
/// # Errors
/// The first part of the scenario's controller that is not the paper's.
pub fn check_paper_controller(sc: &Scenario) -> Result<(), String> {
    let m = sc.basis.len();
    let differs = if sc.region != Region::unit_square() {
        Some("region (not the unit square)")
    } else if sc.basis != GaussianBasis::paper() {
        Some("basis (not the paper's 9 Gaussians)")
    } else if sc.params != ControllerParams::paper_consensus(m) {
        Some("controller parameters (not ControllerParams::paper_consensus)")
    } else if sc.method != IntegrationMethod::Exact {
        Some("integration method (not exact)")
    } else {
        None
    };
    match differs {
        Some(what) => Err(format!(
            "the firmware runs the paper's consensus controller, but the scenario `{}` differs in its {what}",
            sc.name
        )),
        None => Ok(()),
    }
}

/// Runs the scenario up to the last of `steps` + 1 and exports robot `robot` at each of `steps`.
///
/// # Errors
/// The simulation failed, or the robot stepped here differs from the simulator (a broken lockstep
/// identity: reported with the step).
pub fn export(sc: &Scenario, robot: u32, steps: &[u64]) -> Result<Export, String> {
    let last = steps.iter().copied().max().ok_or("no steps to export")?;
    let mut short = sc.clone();
    short.steps = last + 1;
    let mut ctl = Controller::new(sc.region.clone(), sc.basis.clone(), sc.params, sc.method)
        .map_err(|e| format!("the scenario's controller: {e}"))?;
    let m = sc.basis.len();
    let sensor = SensorModel { basis: &sc.basis, truth: &sc.truth, noise: sc.noise, seed: sc.seed };
    let mut adaptation = Adaptation::new(m);
    let mut predicted: Option<RobotState> = None;
    let mut out = Vec::with_capacity(steps.len());
    let mut failure: Option<String> = None;
    let i = robot as usize;
    let mut simulator = Simulator::new(&short, 1);
    simulator
        .run(|snap| {
            if failure.is_some() || snap.step > last {
                return;
            }
            let own = snap.states[i];
            if let Some(p) = predicted.take() {
                if !same_bits(&p, &own) {
                    failure = Some(format!(
                        "robot {robot} stepped on the host differs from the simulator at step {}",
                        snap.step
                    ));
                    return;
                }
            }
            if snap.step == last + 1 {
                return;
            }
            let neighbours: Vec<NeighbourState> = snap
                .graph
                .neighbours(i)
                .iter()
                .map(|&j| NeighbourState { id: j, state: snap.states[j as usize] })
                .collect();
            let measurement = sensor.measure(own.position, robot, snap.step);
            let before = adaptation.clone();
            let stepped = ctl.evaluate(robot, &own, &neighbours).and_then(|eval| {
                let s = ctl.advance(robot, snap.t, &own, &eval, &mut adaptation, &neighbours, measurement)?;
                Ok((eval, s))
            });
            let (eval, s) = match stepped {
                Ok(r) => r,
                Err(e) => {
                    failure = Some(format!("robot {robot} at step {}: {e}", snap.step));
                    return;
                }
            };
            predicted = Some(s.next);
            if steps.contains(&snap.step) {
                let mut expected = vec![s.next.position.x, s.next.position.y];
                expected.extend_from_slice(s.next.estimate.as_slice());
                expected.extend_from_slice(&[
                    s.control.x,
                    s.control.y,
                    eval.estimated_mass,
                    eval.estimated_offset.x,
                    eval.estimated_offset.y,
                ]);
                expected.extend_from_slice(adaptation.lambda_matrix.as_slice());
                expected.extend_from_slice(adaptation.lambda_vector.as_slice());
                out.push(ExportedStep {
                    step: snap.step,
                    t: snap.t,
                    measurement,
                    own,
                    adaptation: before,
                    neighbours,
                    expected,
                });
            }
        })
        .map_err(|e| format!("the host run: {e}"))?;
    if let Some(f) = failure {
        return Err(f);
    }
    Ok(Export { robot, m, steps: out })
}

fn same_bits(a: &RobotState, b: &RobotState) -> bool {
    fn bits(s: &RobotState) -> impl Iterator<Item = u64> + '_ {
        [s.position.x, s.position.y]
            .into_iter()
            .chain(s.estimate.as_slice().iter().copied())
            .map(f64::to_bits)
    }
    a.estimate.len() == b.estimate.len() && bits(a).eq(bits(b))
}

impl Export {
    /// The inputs file (layout in the firmware's `src/inputs.rs`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let max_neighbours = self.steps.iter().map(|s| s.neighbours.len()).max().unwrap_or(0);
        let mut b = MAGIC.to_vec();
        for v in [self.m, self.steps.len(), max_neighbours, 0] {
            b.extend_from_slice(&(v as u32).to_le_bytes());
        }
        let f = |b: &mut Vec<u8>, vs: &[f64]| vs.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        for s in &self.steps {
            b.extend_from_slice(&s.step.to_le_bytes());
            f(&mut b, &[s.t]);
            b.extend_from_slice(&self.robot.to_le_bytes());
            b.extend_from_slice(&(s.neighbours.len() as u32).to_le_bytes());
            f(&mut b, &[s.measurement, s.own.position.x, s.own.position.y]);
            f(&mut b, s.own.estimate.as_slice());
            f(&mut b, s.adaptation.lambda_matrix.as_slice());
            f(&mut b, s.adaptation.lambda_vector.as_slice());
            for n in &s.neighbours {
                b.extend_from_slice(&n.id.to_le_bytes());
                b.extend_from_slice(&0u32.to_le_bytes());
                f(&mut b, &[n.state.position.x, n.state.position.y]);
                f(&mut b, n.state.estimate.as_slice());
            }
        }
        b
    }
}

/// FNV-1a, as the firmware prints it for its embedded inputs.
pub fn digest(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}
