//! The scenario file as a person writes it (TOML), before validation.

use serde::{Deserialize, Serialize};

/// A whole scenario file. Every table rejects unknown keys.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// A short name, used in reports and figure titles.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    pub region: RegionSpec,
    pub basis: BasisSpec,
    pub truth: TruthSpec,
    pub robots: RobotsSpec,
    pub controller: ControllerSpec,
    #[serde(default)]
    pub weighting: WeightingSpec,
    #[serde(default)]
    pub integration: IntegrationSpec,
    pub time: TimeSpec,
}

/// `[region]`: the convex polygon Q.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Vertices `[[x, y], ...]`, either orientation.
    pub vertices: Vec<[f64; 2]>,
}

/// `[basis]`: the Gaussians of K(q).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BasisSpec {
    /// Centres `[[x, y], ...]`.
    pub centres: Vec<[f64; 2]>,
    /// One sigma for every Gaussian ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// ... or one per Gaussian.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigmas: Option<Vec<f64>>,
}

/// `[truth]`: the true weights a of phi = K^T a, known only to the oracle.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TruthSpec {
    pub weights: Vec<f64>,
    /// Standard deviation of additive Gaussian measurement noise (0: exact measurements).
    #[serde(default)]
    pub noise: f64,
}

/// `[robots]`: how many and where they start.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotsSpec {
    /// The number of robots (with `placement = "uniform"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
    #[serde(default)]
    pub placement: Placement,
    /// Seed of the uniform placement (and of measurement noise).
    #[serde(default)]
    pub seed: u64,
    /// Explicit initial positions (with `placement = "explicit"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions: Option<Vec<[f64; 2]>>,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// Seeded, uniform in Q.
    #[default]
    Uniform,
    /// The `positions` list.
    Explicit,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum LawName {
    Basic,
    Consensus,
}

/// `[controller]`: the law and its gains.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    pub law: LawName,
    /// k of eq. (12).
    pub k: f64,
    /// gamma of eq. (15).
    pub gamma: f64,
    /// zeta of eq. (24) (consensus only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zeta: Option<f64>,
    /// Gamma = adaptation_gain * I ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation_gain: Option<f64>,
    /// ... or its diagonal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation_gains: Option<Vec<f64>>,
    /// The lower bound a_min of the true weights, known to every robot.
    pub a_min: f64,
}

/// `[weighting]`: w(t) of eq. (13).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum WeightingSpec {
    Constant { value: f64 },
    SquareWave { until: f64 },
    ExponentialDecay { rate: f64 },
    DecayingSigmoid { centre: f64 },
    SpeedSquared { until: f64 },
    Forgetting { rate: f64 },
}

impl Default for WeightingSpec {
    fn default() -> Self {
        WeightingSpec::Constant { value: 1.0 }
    }
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MethodName {
    #[default]
    Exact,
    Grid,
}

/// How the adaptation step keeps the estimate above a_min.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ProjectionName {
    /// The projected backward-Euler step (the box-constrained solve).
    #[default]
    Box,
    /// The old, inconsistent step: the unconstrained solution clamped at a_min (for comparison).
    Clamp,
}

impl ProjectionName {
    fn is_default(&self) -> bool {
        *self == ProjectionName::Box
    }
}

/// `[integration]`: how cell integrals are computed and how the adaptation step is projected.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct IntegrationSpec {
    #[serde(default)]
    pub method: MethodName,
    /// Points per side of the grid method (the paper: 7).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_points: Option<usize>,
    /// `"box"` (default) or `"clamp"`.
    #[serde(default, skip_serializing_if = "ProjectionName::is_default")]
    pub projection: ProjectionName,
}

/// `[time]`: the fixed step and the length of the run.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    pub dt: f64,
    /// Seconds of simulated time.
    pub duration: f64,
    /// Write a row to the CSV files every this many steps (the last step is always written).
    #[serde(default = "one")]
    pub output_every: u64,
}

fn one() -> u64 {
    1
}
