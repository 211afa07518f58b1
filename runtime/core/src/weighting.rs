//! The data-collection weighting w(t) of eq. (13) and how one step of it enters the integrators.

use crate::error::ParamsError;
use crate::math;

/// The data-collection weighting w of eq. (13) (paper, section III-A).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Weighting {
    /// w = value.
    Constant { value: f64 },
    /// w = 1 until `until`, then 0.
    SquareWave { until: f64 },
    /// w = exp(-rate t).
    ExponentialDecay { rate: f64 },
    /// w = (erf(centre - t) + 1) / 2.
    DecayingSigmoid { centre: f64 },
    /// w = |p_dot|^2 until `until`, then 0.
    SpeedSquared { until: f64 },
    /// w(t, tau) = exp(-rate (t - tau)): the integrators forget at `rate`.
    Forgetting { rate: f64 },
}

impl Weighting {
    /// w at time t for a robot moving at squared speed `speed_squared` (1 for [`Weighting::Forgetting`],
    /// whose decay is applied to the integrators instead).
    pub fn weight(&self, t: f64, speed_squared: f64) -> f64 {
        match *self {
            Weighting::Constant { value } => value,
            Weighting::SquareWave { until } => f64::from(u8::from(t < until)),
            Weighting::ExponentialDecay { rate } => math::exp(-rate * t),
            Weighting::DecayingSigmoid { centre } => 0.5 * (math::erf(centre - t) + 1.0),
            Weighting::SpeedSquared { until } => {
                if t < until {
                    speed_squared
                } else {
                    0.0
                }
            }
            Weighting::Forgetting { .. } => 1.0,
        }
    }

    /// The factor the integrators are multiplied by over one step of length dt.
    pub fn decay(&self, dt: f64) -> f64 {
        match *self {
            Weighting::Forgetting { rate } => math::exp(-rate * dt),
            _ => 1.0,
        }
    }

    /// The weight of one step's input `w K K^T` (and `w K phi`) in the integrators: dt, or for the
    /// forgetting factor `(1 - e^{-r dt}) / r`, the integral of `e^{-r s}` over the step, which is
    /// the exact step of `Lambda' = -r Lambda + K K^T` with K held (and tends to dt as r -> 0).
    pub fn input_factor(&self, dt: f64) -> f64 {
        match *self {
            Weighting::Forgetting { rate } if rate > 0.0 => -math::expm1(-rate * dt) / rate,
            _ => dt,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), ParamsError> {
        let (name, value) = match *self {
            Weighting::Constant { value } => ("w", value),
            Weighting::SquareWave { until } => ("T_w", until),
            Weighting::ExponentialDecay { rate } => ("the decay rate of w", rate),
            Weighting::DecayingSigmoid { centre } => ("the sigmoid centre c", centre),
            Weighting::SpeedSquared { until } => ("T_w", until),
            Weighting::Forgetting { rate } => ("the forgetting rate", rate),
        };
        if !(value.is_finite() && value >= 0.0) {
            return Err(ParamsError::Negative { name, value });
        }
        Ok(())
    }
}
