//! `covey bench`: consensus-messaging latency, timestep jitter, data age and the lockstep tick
//! rate, idle and under load, beside their baselines (see docs/BENCHMARKS.md).

use crate::Failure;
use clap::Args;
use covey_bench::error::BenchError;
use covey_bench::suite::{self, BenchOptions};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Output folder: bench.json, bench.md, percentiles.png and hgrm/.
    #[arg(long, default_value = "covey-out/bench")]
    out: PathBuf,
    /// Fewer samples and loads 0 and 20 only (under a minute).
    #[arg(long)]
    quick: bool,
    /// Robot counts of the load swarms, 0 for idle [default: 0,20,100,200,500; quick: 0,20].
    #[arg(long, value_delimiter = ',')]
    loads: Option<Vec<usize>>,
    /// Do not ask for CPU affinity, SCHED_FIFO or mlockall.
    #[arg(long)]
    no_rt: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    /// Only the cross-host hop (root, `ip netns`): covey's bridges between two network
    /// namespaces beside raw Zenoh and UDP; writes hosts.json and hosts.md.
    #[arg(long)]
    hosts: bool,
}

fn failure(e: BenchError) -> Failure {
    if e.is_bad_input() {
        Failure::BadInput(e.to_string())
    } else {
        Failure::Run(e.to_string())
    }
}

pub fn run(args: BenchArgs) -> Result<(), Failure> {
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    if args.hosts {
        return hosts(&exe, &args);
    }
    let opts = BenchOptions {
        out: args.out,
        quick: args.quick,
        loads: args.loads,
        rt: !args.no_rt,
        quiet: args.quiet,
        exe,
    };
    let outcome = suite::measure_all(&opts).map_err(failure)?;
    let met = outcome.targets.iter().filter(|t| t.check.ok).count();
    println!("covey bench: {} cases; targets met {met} of {}", outcome.cases.len(), outcome.targets.len());
    for t in outcome.targets.iter().filter(|t| !t.check.ok) {
        println!("  missed at load {}: {} (ratio {:.2})", t.load_robots, t.check.name, t.ratio());
    }
    for f in &outcome.files {
        println!("  wrote {}", f.display());
    }
    if !outcome.failures.is_empty() {
        return Err(Failure::Run(format!(
            "{} case(s) failed (listed in bench.md): {}",
            outcome.failures.len(),
            outcome.failures[0]
        )));
    }
    Ok(())
}

pub fn peer(spec: &str) -> Result<(), Failure> {
    covey_bench::peer::play_role(spec).map_err(failure)
}

/// `covey bench --hosts`.
fn hosts(exe: &std::path::Path, args: &BenchArgs) -> Result<(), Failure> {
    let (ticks, robots) = if args.quick { (300, 10) } else { (2000, 10) };
    let r = covey_bench::hosts::measure(exe, &args.out, ticks, 2000, robots).map_err(failure)?;
    let md = covey_bench::hosts::markdown(&r);
    let write = |name: &str, text: String| {
        let path = args.out.join(name);
        std::fs::write(&path, text)
            .map_err(|e| Failure::BadInput(format!("cannot write {}: {e}", path.display())))
    };
    write("hosts.json", serde_json::to_string_pretty(&r).expect("a report serialises"))?;
    write("hosts.md", md.clone())?;
    print!("{md}");
    Ok(())
}
