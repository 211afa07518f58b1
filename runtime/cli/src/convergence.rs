//! `covey convergence`: a scenario at several time steps, with the projected step and the old
//! clamp, to see whether its curves are the law's or the step's.

use crate::Failure;
use clap::Args;
use covey_node::scenario::{self, ProjectionName, ScenarioFile};
use covey_runtime::convergence::{self, ConvergenceOptions};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ConvergenceArgs {
    /// A scenario TOML file.
    #[arg(conflicts_with = "preset", required_unless_present = "preset")]
    scenario: Option<PathBuf>,
    /// A shipped preset instead of a file (see `covey presets`).
    #[arg(long)]
    preset: Option<String>,
    /// The time steps to compare.
    #[arg(long, value_delimiter = ',', default_value = "0.02,0.01,0.005,0.001")]
    dt: Vec<f64>,
    /// The projections to run each step with: box (the projected law), clamp (the old step).
    #[arg(long, value_delimiter = ',', default_value = "box,clamp")]
    projection: Vec<ProjectionArg>,
    /// Simulated seconds (overrides time.duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Output folder [default: covey-out/convergence-<scenario name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the figure.
    #[arg(long)]
    no_figures: bool,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ProjectionArg {
    Box,
    Clamp,
}

pub fn run(args: ConvergenceArgs) -> Result<(), Failure> {
    let file: ScenarioFile = match (&args.scenario, &args.preset) {
        (Some(path), _) => scenario::load_file(path)?,
        (None, Some(name)) => scenario::load_preset(name)?,
        (None, None) => return Err(Failure::BadInput("give a scenario file or --preset NAME".into())),
    };
    if let Some(bad) = args.dt.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
        return Err(Failure::BadInput(format!("--dt: every step must be positive and finite, got {bad}")));
    }
    let name = file.name.clone().unwrap_or_else(|| "scenario".into());
    let opts = ConvergenceOptions {
        steps: args.dt,
        projections: args
            .projection
            .iter()
            .map(|p| match p {
                ProjectionArg::Box => ProjectionName::Box,
                ProjectionArg::Clamp => ProjectionName::Clamp,
            })
            .collect(),
        duration: args.duration,
        out: args.out.unwrap_or_else(|| PathBuf::from("covey-out").join(format!("convergence-{name}"))),
        figures: !args.no_figures,
    };
    convergence::validate(&file, &opts).map_err(|e| Failure::BadInput(e.to_string()))?;
    eprintln!("running {} at dt = {:?} with {} projection(s) ...", name, opts.steps, opts.projections.len());
    let report = convergence::sweep(&file, &opts).map_err(|e| match e {
        convergence::ConvergenceError::Scenario { .. } | convergence::ConvergenceError::Empty => {
            Failure::BadInput(e.to_string())
        }
        other => Failure::Run(other.to_string()),
    })?;
    print!("{}", convergence::table_text(&report.curves));
    println!("wrote {}", report.table.display());
    if let Some(f) = &report.figure {
        println!("figure {}", f.display());
    }
    Ok(())
}
