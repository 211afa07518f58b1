//! What a robot's controller is configured with: the law, its gains, the weighting, the step and
//! how the adaptation is projected.

use crate::error::ParamsError;
use crate::linalg::ParamVector;
pub use crate::weighting::Weighting;

/// Which adaptation law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    /// Eq. (15)-(17).
    Basic,
    /// Eq. (24)-(25) with consensus gain zeta.
    Consensus { zeta: f64 },
}

/// The gains of the law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// k, the proportional gain of eq. (12).
    pub k: f64,
    /// gamma, the scalar adaptation gain of eq. (15).
    pub gamma: f64,
    /// The diagonal of Gamma, the adaptation gain matrix of eq. (16).
    pub adaptation_gain: ParamVector,
    pub law: Law,
    /// The known lower bound a_min of the true parameters (Assumption 2).
    pub a_min: f64,
}

/// How the adaptation step keeps the estimate at or above a_min.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Projection {
    /// The projected backward-Euler step: the box-constrained solve (module docs). The default.
    #[default]
    BoxConstrained,
    /// The unconstrained implicit solution with every entry below a_min set to a_min: covey's
    /// step before the box-constrained one, kept for comparison. Not the projected law when the
    /// system is not diagonal (consistent only as dt -> 0), with other fixed points under noise.
    Clamp,
}

/// Everything a robot's controller is configured with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerParams {
    pub gains: Gains,
    pub weighting: Weighting,
    /// The fixed time step.
    pub dt: f64,
    pub projection: Projection,
}

impl ControllerParams {
    /// The paper's consensus controller for m basis functions: k = 3, Gamma = I, gamma = 100,
    /// zeta = 5, a_min = 0.1; with covey's w = 1 and dt = 0.01 (the paper gives neither).
    pub fn paper_consensus(m: usize) -> Self {
        ControllerParams {
            gains: Gains {
                k: 3.0,
                gamma: 100.0,
                adaptation_gain: ParamVector::filled(m, 1.0),
                law: Law::Consensus { zeta: 5.0 },
                a_min: 0.1,
            },
            weighting: Weighting::Constant { value: 1.0 },
            dt: 0.01,
            projection: Projection::BoxConstrained,
        }
    }

    /// The paper's basic controller: as [`ControllerParams::paper_consensus`] with gamma = 1000 and no
    /// consensus term.
    pub fn paper_basic(m: usize) -> Self {
        let mut p = Self::paper_consensus(m);
        p.gains.gamma = 1000.0;
        p.gains.law = Law::Basic;
        p
    }

    /// Checks the parameters for a basis of `m` functions.
    ///
    /// # Errors
    /// The first parameter out of range.
    pub fn validate(&self, m: usize) -> Result<(), ParamsError> {
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ParamsError::NotPositive { name, value })
            }
        };
        positive("k", self.gains.k)?;
        positive("gamma", self.gains.gamma)?;
        positive("a_min", self.gains.a_min)?;
        positive("dt", self.dt)?;
        if let Law::Consensus { zeta } = self.gains.law {
            positive("zeta", zeta)?;
        }
        let gain = &self.gains.adaptation_gain;
        if gain.len() != m {
            return Err(ParamsError::GainDimension { expected: m, got: gain.len() });
        }
        if let Some((index, &value)) =
            gain.as_slice().iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0))
        {
            return Err(ParamsError::GainEntry { index, value });
        }
        self.weighting.validate()?;
        let k_dt = self.gains.k * self.dt;
        if k_dt > 1.0 {
            return Err(ParamsError::StepTooLong { k_dt });
        }
        Ok(())
    }
}
