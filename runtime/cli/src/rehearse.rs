//! `covey rehearse`: the command line of a deployment rehearsal.

use crate::Failure;
use clap::Args;
use covey_node::check::Figure;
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
    #[command(flatten)]
    record: crate::record::RecordArgs,
}

/// Exit 0 on go, 1 on no-go, 2 for a bad manifest.
pub fn run(args: RehearseArgs) -> Result<(), Failure> {
    let mut deployment = Manifest::load(&args.manifest).map_err(|e| Failure::BadInput(e.to_string()))?;
    deployment.launch.recording = args.record.launch()?;
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("covey-out").join(format!("rehearse-{}", deployment.manifest.name)));
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    let opts = RehearseOptions { out: out.clone(), quiet: args.quiet, exe };
    let r = rehearse::rehearse(&deployment, &opts).map_err(|e| match e {
        rehearse::RehearseError::Refused(why) => Failure::BadInput(why),
        e => Failure::Run(e.to_string()),
    })?;
    println!(
        "covey rehearse `{}`: {} robots, verdict: {}",
        deployment.manifest.name,
        deployment.scenario.robots(),
        if r.go { "GO" } else { "NO-GO" }
    );
    // Figures as rehearsal.json has them (no padding: the columns have never been aligned).
    let json = |f: &Figure| serde_json::to_string(f).expect("a figure serialises");
    for b in &r.budgets {
        println!(
            "  {:<24} measured {} limit {} {}",
            b.name,
            json(&b.measured),
            json(&b.limit),
            if b.ok { "ok" } else { "NO-GO" }
        );
    }
    for c in r.checks.iter().filter(|c| !c.ok) {
        println!("  check {:<30} measured {} limit {} NO-GO", c.name, json(&c.measured), json(&c.limit));
    }
    println!("report: {}", out.join("rehearsal.md").display());
    if r.go {
        Ok(())
    } else {
        Err(Failure::Run(format!("no-go: {}", r.failing().join(", "))))
    }
}
