//! The control law: eq. (12) for the motion, eq. (13)-(17) (basic) and (24)-(25) (consensus) for
//! the adaptation, discretised with a step that is stable for the paper's stiff gains.
//!
//! # The discrete step (from step k to k+1, time t_k = k dt)
//! 1. Cell V_i from p_i and the neighbours' positions p_j (all of step k); moments about p_i.
//! 2. `u = k (C^ - p)` with C^ from a^_i of step k (eq. 12). An empty cell gives u = 0.
//! 3. Integrators with the measurement phi_i = phi(p_i) and K_i = K(p_i), held over the step:
//!    `Lambda += dt w K K^T`, `lambda += dt w K phi` (eq. 13), or for the forgetting factor
//!    `Lambda = e^{-r dt} Lambda + (1 - e^{-r dt}) / r  K K^T` (likewise lambda), the exact
//!    solution of `Lambda' = -r Lambda + K K^T` over the step with K K^T held.
//! 4. The adaptation (eq. 24, with zeta = 0 for eq. 15), implicit in the data terms that act on
//!    a^_i itself, with the neighbours' a^_j of step k. With
//!    `S = Gamma^-1 + dt (F + gamma Lambda) + (dt zeta d - c) I` and
//!    `rhs = (Gamma^-1 - c) a^(k) + dt (gamma lambda + zeta sum_j a^_j(k))`
//!    (F = B B^T / M^ of eq. 14, B the m x 2 moment, M^ from a^(k); d the neighbour count;
//!    `c_j = min(dt zeta d, Gamma_j^-1)` the explicit part of the own-degree consensus term, below),
//!    a^(k+1) is the solution of the box-constrained problem
//!    `a >= a_min,  S a - rhs = mu,  mu >= 0,  mu_j (a_j - a_min) = 0`,
//!    i.e. the minimiser of `1/2 a^T S a - rhs^T a` over the box (`crate::projection`), found
//!    from a^(k) as a warm start: its entries at a_min are the first bound set, so a step whose
//!    bound set does not change is one Cholesky solve of the free block. The minimiser does not
//!    depend on the start (the problem is strictly convex), only on step k's state, which the
//!    simulator, a robot process and the firmware all hold, so their steps agree to the bit.
//! 5. `p(k+1) = p(k) + dt u`.
//!
//! # Why step 4 is the projected law
//! Write g(a) = (F + gamma Lambda + zeta d I) a - gamma lambda - zeta sum_j a^_j, so that eq.
//! (15)/(24) reads `a'_pre = -g(a)` and eq. (16)-(17) `a' = Gamma (a'_pre - I_proj a'_pre)`.
//! Dividing the KKT conditions of step 4 by dt, with `nu = mu / dt`:
//!
//! ```text
//!     Gamma^-1 (a^(k+1) - a^(k)) / dt = -g~ + nu,   nu >= 0,   nu_j (a^(k+1)_j - a_min) = 0,
//! ```
//!
//! where g~ is g with the data terms at a^(k+1) and the consensus terms at a^(k) (the part `c` of
//! the own-degree term and the neighbours) or a^(k+1) (the rest). On an entry above a_min,
//! nu_j = 0 and the entry follows `a' = Gamma a'_pre` (I_proj = 0). On an entry at a_min,
//! nu_j = g~_j >= 0 cancels the push below the bound exactly: the entry stays put because its
//! pre-projection rate is negative (I_proj = 1); an entry at a_min whose rate is positive is
//! released (I_proj = 0). This is the projected law as a differential inclusion with the normal cone
//! of the box (Moreau's sweeping process), stepped by backward Euler in the data terms. Its fixed
//! points are exactly those of (16)-(17): a = a^(k+1) = a^(k) gives g_j = 0 on free entries and
//! g_j >= 0 on bound ones, whatever dt and c. The step is first order in dt: F frozen at step k and
//! the consensus terms at step k are each O(dt) per unit time, like backward Euler itself.
//!
//! # Stability, and the consensus term
//! The minimiser of a strictly convex quadratic over a box exists, is unique and depends
//! continuously on rhs, so the step is defined for any dt. S is symmetric positive definite
//! (Gamma^-1 > 0 plus PSD terms), and backward Euler damps the stiff data modes of
//! gamma Lambda + F (eigenvalues up to ~1e3 with gamma = 1000, so explicit Euler with dt = 0.01
//! diverges) for any dt. The consensus term is the part a robot cannot take implicitly: its
//! neighbours' a^_j(k+1) are not known at step k. Its own-degree part `zeta d a^_i` could be, and
//! taking all of it implicitly is stable for any dt, but it then acts as a mass `1 + dt zeta d` on
//! the slow modes that consensus carries between robots: at the paper's dt zeta d ~ 0.3 they decay
//! about 20% too slowly, and the parameter error at t = 15 s came out 12 times the law's
//! (`covey convergence`, docs/REPRODUCTION.md). So the step takes as much of it at step k as keeps
//! the weight `Gamma_j^-1 - c_j` of a^_i(k) in rhs non-negative: with that, the consensus part of
//! the step is a convex combination of a^_i(k) and the a^_j(k) (a discrete maximum principle, no
//! overshoot for any dt), and at the paper's gains all of it is explicit (c = dt zeta d).
//!
//! Clamping the unconstrained solution `S^-1 rhs` at a_min, with the own-degree term implicit,
//! was covey's step before this one. The clamp is not the projected step when S is not diagonal
//! (it is only consistent as dt -> 0) and has other fixed points when a multiplier is positive at
//! equilibrium (noisy measurements); [`Projection::Clamp`] keeps that step for comparison.
//!
//! The presets' w = 1 and dt = 0.01 are covey's choices: the paper gives neither (it names a
//! fixed-step solver and w(t) >= 0 in L^1, section III-A).

use crate::basis::GaussianBasis;
use crate::error::{ParamsError, StepError};
use crate::geometry::{CellBuilder, Neighbour, Point, Region};
use crate::integrals::{CellMoments, IntegrationMethod, Integrator};
use crate::linalg::{ParamVector, SquareMatrix};
use crate::metrics::RobotMetrics;
use crate::params::{ControllerParams, Law, Projection};
use crate::projection::{self, BoxSolveError};
use crate::state::{Adaptation, CellEvaluation, NeighbourState, RobotState, StepOutput};
use core::cell::RefCell;

/// One robot's controller: the region and basis it knows, its gains, and reusable buffers.
#[derive(Clone, Debug)]
pub struct Controller {
    region: Region,
    basis: GaussianBasis,
    params: ControllerParams,
    integrator: Integrator,
    cells: CellBuilder,
    inverse_gain: ParamVector,
    /// The m x m system of step 4 and its factor, kept between steps: each is 8 KiB at
    /// `MAX_BASIS`, and filling two fresh ones cost a third of a step. `advance` takes `&self`
    /// (the simulator evaluates and advances through one controller per worker), hence the cell.
    buffers: RefCell<StepBuffers>,
}

#[derive(Clone, Debug)]
struct StepBuffers {
    system: SquareMatrix,
    factor: SquareMatrix,
}

impl Controller {
    /// # Errors
    /// Parameters that do not fit the basis or are out of range.
    pub fn new(
        region: Region,
        basis: GaussianBasis,
        params: ControllerParams,
        method: IntegrationMethod,
    ) -> Result<Self, ParamsError> {
        params.validate(basis.len())?;
        let mut inverse_gain = params.gains.adaptation_gain;
        for g in inverse_gain.as_mut_slice() {
            *g = 1.0 / *g;
        }
        let integrator = Integrator::new(method, &basis);
        let cells = CellBuilder::with_capacity(region.vertices().len() + 16);
        let m = basis.len();
        let buffers =
            RefCell::new(StepBuffers { system: SquareMatrix::zeros(m), factor: SquareMatrix::zeros(m) });
        Ok(Controller { region, basis, params, integrator, cells, inverse_gain, buffers })
    }

    pub fn region(&self) -> &Region {
        &self.region
    }

    pub fn basis(&self) -> &GaussianBasis {
        &self.basis
    }

    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Sizes the cell buffers for up to `degree` neighbours, so that [`Controller::evaluate`]
    /// allocates nothing with that many. Clipping a convex polygon by one half-plane adds at
    /// most one vertex, so Q's vertices plus `degree` suffice; twice that leaves room for
    /// rounding near degenerate vertices. (Without it the buffers grow to the largest cell seen.)
    pub fn reserve_neighbours(&mut self, degree: usize) {
        self.cells.reserve(2 * (self.region.vertices().len() + degree));
    }

    /// Vertices a cell may have before building it would grow a buffer.
    pub fn cell_capacity(&self) -> usize {
        self.cells.capacity()
    }

    /// The state Algorithm 1 starts a robot in: at `position` with every a^(j) = a_min.
    pub fn initial_state(&self, position: Point) -> RobotState {
        RobotState { position, estimate: ParamVector::filled(self.basis.len(), self.params.gains.a_min) }
    }

    /// Steps 1-2 of the discrete step: the cell of robot `id` and its moments. Neighbours must be
    /// given by ascending id.
    ///
    /// # Errors
    /// The robot's position is not in Q.
    pub fn evaluate(
        &mut self,
        id: u32,
        own: &RobotState,
        neighbours: &[NeighbourState],
    ) -> Result<CellEvaluation, StepError> {
        let p = own.position;
        if !self.region.contains(p) {
            return Err(StepError::OutsideRegion { robot: id, x: p.x, y: p.y });
        }
        let nbs = neighbours.iter().map(|n| Neighbour { id: n.id, position: n.state.position });
        let cell = self.cells.build(&self.region, id, p, nbs);
        let mut moments = CellMoments::zeros(self.basis.len());
        self.integrator.integrate(&self.basis, cell, p, &mut moments);
        let estimated_mass = moments.weighted_mass(&own.estimate);
        let estimated_offset = if estimated_mass > 0.0 {
            moments.weighted_first(&own.estimate) * (1.0 / estimated_mass)
        } else {
            Point::ORIGIN
        };
        Ok(CellEvaluation { moments, estimated_mass, estimated_offset })
    }

    /// The cell built by the last [`Controller::evaluate`].
    pub fn last_cell(&self) -> &[Point] {
        self.cells.cell()
    }

    /// Steps 2-6: the control input, the integrators (updated in place) and the next state.
    /// `measurement` is phi(p_i) at step k, `t` the time of step k.
    ///
    /// # Errors
    /// A non-finite measurement or state that makes the implicit system singular.
    #[allow(clippy::too_many_arguments)]
    pub fn advance(
        &self,
        id: u32,
        t: f64,
        own: &RobotState,
        eval: &CellEvaluation,
        adaptation: &mut Adaptation,
        neighbours: &[NeighbourState],
        measurement: f64,
    ) -> Result<StepOutput, StepError> {
        self.advance_with(id, t, own, eval, adaptation, neighbours, Some(measurement))
    }

    /// As [`Controller::advance`]; without a measurement (`None`: the sensor was unreachable) the
    /// integrators Lambda_i, lambda_i keep their values for this step (w = 0) while the motion,
    /// the projection and the consensus term proceed.
    ///
    /// # Errors
    /// A non-finite measurement or state that makes the implicit system singular.
    #[allow(clippy::too_many_arguments)]
    pub fn advance_with(
        &self,
        id: u32,
        t: f64,
        own: &RobotState,
        eval: &CellEvaluation,
        adaptation: &mut Adaptation,
        neighbours: &[NeighbourState],
        measurement: Option<f64>,
    ) -> Result<StepOutput, StepError> {
        let m = self.basis.len();
        let dt = self.params.dt;
        let gains = &self.params.gains;
        let control = eval.estimated_offset * gains.k;

        // Eq. (13): the integrators.
        if let Some(measurement) = measurement {
            let k_i = self.basis.eval(own.position);
            let w = self.params.weighting.weight(t, control.norm_squared());
            let decay = self.params.weighting.decay(dt);
            let input = self.params.weighting.input_factor(dt) * w;
            adaptation.lambda_matrix.decay_add_outer(decay, input, &k_i);
            for (l, k) in adaptation.lambda_vector.as_mut_slice().iter_mut().zip(k_i.as_slice()) {
                *l = decay * *l + input * measurement * k;
            }
        }

        // Eq. (24) implicit: S = Gamma^-1 + dt (F + gamma Lambda + zeta d I), rhs (module docs).
        let (zeta, degree) = match gains.law {
            Law::Basic => (0.0, 0.0),
            Law::Consensus { zeta } => (zeta, neighbours.len() as f64),
        };
        let mut buffers = self.buffers.borrow_mut();
        let StepBuffers { system, factor } = &mut *buffers;
        let lam = adaptation.lambda_matrix.as_slice();
        let first = eval.moments.first();
        let f_scale = if eval.estimated_mass > 0.0 { dt / eval.estimated_mass } else { 0.0 };
        for r in 0..m {
            for c in 0..m {
                let f = f_scale * first[r].dot(first[c]);
                system.set(r, c, dt * gains.gamma * lam[r * m + c] + f);
            }
            let own_coupling = dt * zeta * degree - self.explicit_own_coupling(r, dt * zeta * degree);
            let diag = system.get(r, r) + self.inverse_gain.as_slice()[r] + own_coupling;
            system.set(r, r, diag);
        }
        let mut rhs = ParamVector::zeros(m);
        {
            let inv = self.inverse_gain.as_slice();
            let est = own.estimate.as_slice();
            let lv = adaptation.lambda_vector.as_slice();
            for (j, x) in rhs.as_mut_slice().iter_mut().enumerate() {
                let coupling: f64 = neighbours.iter().map(|n| n.state.estimate.as_slice()[j]).sum();
                let keep = inv[j] - self.explicit_own_coupling(j, dt * zeta * degree);
                *x = keep * est[j] + dt * (gains.gamma * lv[j] + zeta * coupling);
            }
        }
        let estimate = match self.params.projection {
            Projection::BoxConstrained => {
                match projection::solve_lower_bounded_from(system, &rhs, gains.a_min, &own.estimate, factor) {
                    Ok(solution) => solution.x,
                    Err(BoxSolveError::NotPositiveDefinite) => return Err(StepError::Singular { robot: id }),
                    Err(BoxSolveError::NoConvergence { passes }) => {
                        return Err(StepError::ProjectionStalled { robot: id, passes })
                    }
                }
            }
            Projection::Clamp => {
                if !system.cholesky_solve_in_place(&mut rhs) || !rhs.is_finite() {
                    return Err(StepError::Singular { robot: id });
                }
                for a in rhs.as_mut_slice() {
                    if *a < gains.a_min {
                        *a = gains.a_min;
                    }
                }
                rhs
            }
        };
        let next = RobotState { position: own.position + control * dt, estimate };
        Ok(StepOutput { next, control })
    }

    /// How much of the own-degree consensus term `dt zeta d a^_i(j)` is taken at step k (explicit)
    /// rather than k+1: all of it while the explicit weight of a^_i(k) in the right-hand side,
    /// `Gamma_j^-1 - dt zeta d`, stays non-negative, else the part that keeps it at zero (module
    /// docs, "the consensus term"). The old clamp step takes none of it.
    fn explicit_own_coupling(&self, j: usize, own_coupling: f64) -> f64 {
        match self.params.projection {
            Projection::BoxConstrained => own_coupling.min(self.inverse_gain.as_slice()[j]),
            Projection::Clamp => 0.0,
        }
    }

    /// The metric terms of one robot at the state `eval` was computed for (needs the true
    /// parameters, so only a simulator or an offline analysis calls it).
    pub fn metrics(
        &self,
        own: &RobotState,
        eval: &CellEvaluation,
        neighbours: &[NeighbourState],
        truth: &ParamVector,
    ) -> RobotMetrics {
        RobotMetrics::new(own, eval, neighbours, truth, self.params.gains.k, &self.inverse_gain)
    }
}
