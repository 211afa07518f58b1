//! `covey rehearse`: the command line of a deployment rehearsal.

use crate::Failure;
use clap::Args;
use covey_runtime::rehearse::{self, Manifest, RehearseOptions};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RehearseArgs {
    /// The deployment manifest (TOML; see manifests/ and docs/REHEARSAL.md).
    manifest: PathBuf,
    /// Output folder [default: covey-out/rehearse-<manifest name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Exit 0 on go, 1 on no-go, 2 for a bad manifest.
pub fn run(args: RehearseArgs) -> Result<(), Failure> {
    let deployment = Manifest::load(&args.manifest).map_err(|e| Failure::BadInput(e.to_string()))?;
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("covey-out").join(format!("rehearse-{}", deployment.manifest.name)));
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    let opts = RehearseOptions { out: out.clone(), quiet: args.quiet, exe };
    let r = rehearse::rehearse(&deployment, &opts).map_err(|e| Failure::Run(e.to_string()))?;
    println!(
        "covey rehearse `{}`: {} robots, verdict: {}",
        deployment.manifest.name,
        deployment.scenario.robots(),
        if r.go { "GO" } else { "NO-GO" }
    );
    for b in &r.budgets {
        println!(
            "  {:<24} measured {:<14} limit {:<10} {}",
            b.name,
            b.measured,
            b.limit,
            if b.ok { "ok" } else { "NO-GO" }
        );
    }
    for c in r.checks.iter().filter(|c| !c.ok) {
        println!("  check {:<30} measured {:<12} limit {:<8} NO-GO", c.name, c.measured, c.limit);
    }
    println!("report: {}", out.join("rehearsal.md").display());
    if r.go {
        Ok(())
    } else {
        let failing: Vec<&str> = r
            .budgets
            .iter()
            .filter(|b| !b.ok)
            .map(|b| b.name.as_str())
            .chain(r.checks.iter().filter(|c| !c.ok).map(|c| c.name.as_str()))
            .collect();
        Err(Failure::Run(format!("no-go: {}", failing.join(", "))))
    }
}
