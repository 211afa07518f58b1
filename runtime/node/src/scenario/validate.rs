//! From a [`ScenarioFile`] to a validated [`Scenario`] of core types: every error names its field.

use super::file::*;
use super::ScenarioError;
use covey_core::{
    ControllerParams, Gains, Gaussian, GaussianBasis, IntegrationMethod, Law, ParamVector, ParamsError,
    Point, Projection, Region, Weighting,
};
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// Command-line overrides of a scenario.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overrides {
    pub duration: Option<f64>,
    pub robots: Option<usize>,
    pub seed: Option<u64>,
}

/// A validated scenario, ready to simulate or run.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file as read, with the overrides applied (echoed into summaries).
    pub file: ScenarioFile,
    pub name: String,
    pub region: Region,
    pub basis: GaussianBasis,
    /// The true a (only the oracle may know it).
    pub truth: ParamVector,
    /// Standard deviation of the measurement noise.
    pub noise: f64,
    pub seed: u64,
    pub params: ControllerParams,
    pub method: IntegrationMethod,
    pub initial_positions: Vec<Point>,
    /// Steps after the initial state (duration / dt, rounded).
    pub steps: u64,
    pub output_every: u64,
}

type Result<T> = std::result::Result<T, ScenarioError>;

fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ScenarioError::invalid(field, format!("must be a finite number, got {v}")))
    }
}

fn positive(field: &str, v: f64) -> Result<f64> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(ScenarioError::invalid(field, format!("must be positive, got {v}")))
    }
}

fn points(field: &str, list: &[[f64; 2]]) -> Result<Vec<Point>> {
    list.iter()
        .enumerate()
        .map(|(i, p)| {
            finite(&format!("{field}[{i}]"), p[0])?;
            finite(&format!("{field}[{i}]"), p[1])?;
            Ok(Point::new(p[0], p[1]))
        })
        .collect()
}

impl Scenario {
    /// Validates `file` with `overrides` applied.
    ///
    /// # Errors
    /// The first invalid field, named by its dotted path.
    pub fn new(mut file: ScenarioFile, overrides: Overrides) -> Result<Self> {
        if let Some(d) = overrides.duration {
            file.time.duration = d;
        }
        if let Some(s) = overrides.seed {
            file.robots.seed = s;
        }
        if let Some(n) = overrides.robots {
            if file.robots.placement == Placement::Explicit {
                return Err(ScenarioError::invalid(
                    "robots.count",
                    "--robots needs placement = \"uniform\"; this scenario lists explicit positions",
                ));
            }
            file.robots.count = Some(n);
        }

        let vertices = points("region.vertices", &file.region.vertices)?;
        let region = Region::new(&vertices).map_err(|e| ScenarioError::invalid("region.vertices", e))?;

        let basis = basis(&file.basis)?;
        let m = basis.len();

        let c = &file.controller;
        let a_min = positive("controller.a_min", c.a_min)?;
        let t = &file.truth;
        if t.weights.len() != m {
            return Err(ScenarioError::invalid(
                "truth.weights",
                format!("has {} weights for {m} basis functions", t.weights.len()),
            ));
        }
        for (i, &w) in t.weights.iter().enumerate() {
            let field = format!("truth.weights[{i}]");
            finite(&field, w)?;
            if w < a_min {
                return Err(ScenarioError::invalid(
                    field,
                    format!("{w} is below controller.a_min = {a_min} (Assumption 2 of the paper)"),
                ));
            }
        }
        let noise = finite("truth.noise", t.noise)?;
        if noise < 0.0 {
            return Err(ScenarioError::invalid("truth.noise", format!("must not be negative, got {noise}")));
        }
        let truth = ParamVector::from_slice(&t.weights);

        let params = controller_params(&file, m)?;
        let method = match (file.integration.method, file.integration.grid_points) {
            (MethodName::Exact, None) => IntegrationMethod::Exact,
            (MethodName::Exact, Some(_)) => {
                return Err(ScenarioError::invalid(
                    "integration.grid_points",
                    "only applies to method = \"grid\"",
                ))
            }
            (MethodName::Grid, None) => IntegrationMethod::PAPER_GRID,
            (MethodName::Grid, Some(0)) => {
                return Err(ScenarioError::invalid("integration.grid_points", "must be at least 1"))
            }
            (MethodName::Grid, Some(n)) => IntegrationMethod::Grid { points_per_side: n },
        };

        let tm = &file.time;
        let dt = params.dt;
        let duration = positive("time.duration", tm.duration)?;
        let steps = (duration / dt).round();
        if steps < 1.0 {
            return Err(ScenarioError::invalid(
                "time.duration",
                format!("{duration} s is shorter than one step of {dt} s"),
            ));
        }
        if steps > 1e12 {
            return Err(ScenarioError::invalid(
                "time.duration",
                format!("{duration} s is more than 1e12 steps of {dt} s"),
            ));
        }
        if tm.output_every == 0 {
            return Err(ScenarioError::invalid("time.output_every", "must be at least 1"));
        }

        let seed = file.robots.seed;
        let initial_positions = initial_positions(&file.robots, &region, seed)?;
        let name = file.name.clone().unwrap_or_else(|| "scenario".to_string());
        Ok(Scenario {
            output_every: tm.output_every,
            file,
            name,
            region,
            basis,
            truth,
            noise,
            seed,
            params,
            method,
            initial_positions,
            steps: steps as u64,
        })
    }

    /// The number of robots.
    pub fn robots(&self) -> usize {
        self.initial_positions.len()
    }

    /// The time of step `k`: `k * dt` (computed, never accumulated).
    pub fn time_of(&self, step: u64) -> f64 {
        step as f64 * self.params.dt
    }
}

fn basis(b: &BasisSpec) -> Result<GaussianBasis> {
    let centres = points("basis.centres", &b.centres)?;
    let sigmas: Vec<f64> = match (&b.sigma, &b.sigmas) {
        (Some(s), None) => vec![*s; centres.len()],
        (None, Some(list)) => {
            if list.len() != centres.len() {
                return Err(ScenarioError::invalid(
                    "basis.sigmas",
                    format!("has {} entries for {} centres", list.len(), centres.len()),
                ));
            }
            list.clone()
        }
        (Some(_), Some(_)) => {
            return Err(ScenarioError::invalid("basis.sigma", "give either sigma or sigmas, not both"))
        }
        (None, None) => return Err(ScenarioError::invalid("basis.sigma", "is missing (or give sigmas)")),
    };
    for (i, s) in sigmas.iter().enumerate() {
        let field = if b.sigma.is_some() { "basis.sigma".to_string() } else { format!("basis.sigmas[{i}]") };
        positive(&field, *s)?;
    }
    let gaussians: Vec<Gaussian> =
        centres.iter().zip(&sigmas).map(|(c, s)| Gaussian { centre: *c, sigma: *s }).collect();
    GaussianBasis::new(&gaussians).map_err(|e| ScenarioError::invalid("basis.centres", e))
}

fn controller_params(file: &ScenarioFile, m: usize) -> Result<ControllerParams> {
    let c = &file.controller;
    let law = match (c.law, c.zeta) {
        (LawName::Basic, None) => Law::Basic,
        (LawName::Basic, Some(_)) => {
            return Err(ScenarioError::invalid("controller.zeta", "only applies to law = \"consensus\""))
        }
        (LawName::Consensus, Some(zeta)) => Law::Consensus { zeta: positive("controller.zeta", zeta)? },
        (LawName::Consensus, None) => {
            return Err(ScenarioError::invalid("controller.zeta", "is required by law = \"consensus\""))
        }
    };
    let adaptation_gain = match (&c.adaptation_gain, &c.adaptation_gains) {
        (Some(g), None) => ParamVector::filled(m, positive("controller.adaptation_gain", *g)?),
        (None, Some(list)) => {
            if list.len() != m {
                return Err(ScenarioError::invalid(
                    "controller.adaptation_gains",
                    format!("has {} entries for {m} basis functions", list.len()),
                ));
            }
            for (i, g) in list.iter().enumerate() {
                positive(&format!("controller.adaptation_gains[{i}]"), *g)?;
            }
            ParamVector::from_slice(list)
        }
        (None, None) => ParamVector::filled(m, 1.0),
        (Some(_), Some(_)) => {
            return Err(ScenarioError::invalid(
                "controller.adaptation_gain",
                "give either adaptation_gain or adaptation_gains, not both",
            ))
        }
    };
    let weighting = match file.weighting {
        WeightingSpec::Constant { value } => Weighting::Constant { value },
        WeightingSpec::SquareWave { until } => Weighting::SquareWave { until },
        WeightingSpec::ExponentialDecay { rate } => Weighting::ExponentialDecay { rate },
        WeightingSpec::DecayingSigmoid { centre } => Weighting::DecayingSigmoid { centre },
        WeightingSpec::SpeedSquared { until } => Weighting::SpeedSquared { until },
        WeightingSpec::Forgetting { rate } => Weighting::Forgetting { rate },
    };
    let params = ControllerParams {
        gains: Gains {
            k: positive("controller.k", c.k)?,
            gamma: positive("controller.gamma", c.gamma)?,
            adaptation_gain,
            law,
            a_min: c.a_min,
        },
        weighting,
        dt: positive("time.dt", file.time.dt)?,
        projection: match file.integration.projection {
            ProjectionName::Box => Projection::BoxConstrained,
            ProjectionName::Clamp => Projection::Clamp,
        },
    };
    params.validate(m).map_err(|e| {
        let field = match e {
            ParamsError::StepTooLong { .. } => "controller.k",
            ParamsError::NotPositive { name: "dt", .. } => "time.dt",
            ParamsError::NotPositive { .. }
            | ParamsError::GainDimension { .. }
            | ParamsError::GainEntry { .. } => "controller",
            ParamsError::Negative { .. } => "weighting",
        };
        ScenarioError::invalid(field, e)
    })?;
    Ok(params)
}

fn initial_positions(r: &RobotsSpec, region: &Region, seed: u64) -> Result<Vec<Point>> {
    match r.placement {
        Placement::Explicit => {
            let Some(list) = &r.positions else {
                return Err(ScenarioError::invalid(
                    "robots.positions",
                    "is required by placement = \"explicit\"",
                ));
            };
            let ps = points("robots.positions", list)?;
            if ps.is_empty() {
                return Err(ScenarioError::invalid("robots.positions", "must list at least one robot"));
            }
            if let Some(n) = r.count {
                if n != ps.len() {
                    return Err(ScenarioError::invalid(
                        "robots.count",
                        format!("is {n} but robots.positions lists {}", ps.len()),
                    ));
                }
            }
            if let Some(i) = ps.iter().position(|p| !region.contains(*p)) {
                return Err(ScenarioError::invalid(
                    format!("robots.positions[{i}]"),
                    format!("({}, {}) is outside the region", ps[i].x, ps[i].y),
                ));
            }
            Ok(ps)
        }
        Placement::Uniform => {
            if r.positions.is_some() {
                return Err(ScenarioError::invalid(
                    "robots.positions",
                    "only applies to placement = \"explicit\"",
                ));
            }
            let n = r.count.ok_or_else(|| ScenarioError::invalid("robots.count", "is missing"))?;
            if n == 0 {
                return Err(ScenarioError::invalid("robots.count", "must be at least 1"));
            }
            if n > 1_000_000 {
                return Err(ScenarioError::invalid("robots.count", format!("{n} is more than 1000000")));
            }
            Ok(uniform_positions(region, n, seed))
        }
    }
}

/// `n` positions uniform in `region` from `seed` (ChaCha8, rejection sampling in the bounding box).
pub fn uniform_positions(region: &Region, n: usize, seed: u64) -> Vec<Point> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = move || (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let (lo, hi) = region.bounding_box();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let p = Point::new(lo.x + unit() * (hi.x - lo.x), lo.y + unit() * (hi.y - lo.y));
        if region.contains(p) {
            out.push(p);
        }
    }
    out
}
