//! `covey capacity`: the robots x rate grid of realtime swarms this machine holds within a budget
//! (see docs/BENCHMARKS.md, "Capacity"). Its own command rather than `covey bench --capacity`:
//! none of bench's flags (--quick, --loads) applies to it and its outputs are other files.

use crate::Failure;
use clap::Args;
use covey_bench::capacity::{self, grid::Budget, CapacityOptions};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CapacityArgs {
    /// Output folder: capacity.json, capacity.md, capacity.png and runs/ (each cell's summary).
    #[arg(long, default_value = "covey-out/capacity")]
    out: PathBuf,
    /// Robot counts, rising [default: 20,50,100,200,500,1000].
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    robots: Option<Vec<usize>>,
    /// Loop rates in Hz, rising [default: 10,20,50,100].
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    rates: Option<Vec<f64>>,
    /// Seconds each cell runs (after its swarm is connected).
    #[arg(long, default_value_t = capacity::SECONDS, allow_negative_numbers = true)]
    seconds: f64,
    /// Budget: deadline misses at most this percentage of robot ticks.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    max_miss_pct: f64,
    /// Budget: wake-up lateness p99 at most this percentage of the period.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    max_lateness_pct: f64,
    /// Budget: samples lost on the robots' links at most this many.
    #[arg(long, default_value_t = 0)]
    max_lost: u64,
    /// Budget: steps without the oracle's measurement at most this percentage of steps.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    max_unmeasured_pct: f64,
    /// Do not ask for SCHED_FIFO (every role keeps the inherited scheduler).
    #[arg(long)]
    no_rt: bool,
    /// Also lock every process's memory (mlockall): 1,000 robots lock gigabytes.
    #[arg(long)]
    lock_memory: bool,
    /// Keep each cell's whole run folder (records, trajectory), not only its summary.
    #[arg(long)]
    keep_runs: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: CapacityArgs) -> Result<(), Failure> {
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    let opts = CapacityOptions {
        robots: args.robots.unwrap_or_else(|| capacity::ROBOTS.to_vec()),
        rates_hz: args.rates.unwrap_or_else(|| capacity::RATES_HZ.to_vec()),
        seconds: args.seconds,
        budget: Budget {
            max_miss_ratio: args.max_miss_pct / 100.0,
            max_lateness_p99_of_period: args.max_lateness_pct / 100.0,
            max_samples_lost: args.max_lost,
            max_unmeasured_ratio: args.max_unmeasured_pct / 100.0,
        },
        fifo: !args.no_rt,
        lock_memory: args.lock_memory,
        keep_runs: args.keep_runs,
        out: args.out,
        exe,
        quiet: args.quiet,
    };
    let sweep = capacity::sweep(&opts).map_err(|e| {
        if e.is_bad_input() {
            Failure::BadInput(e.to_string())
        } else {
            Failure::Run(e.to_string())
        }
    })?;
    let holds = sweep.cells.iter().filter(|c| c.verdict == capacity::grid::Verdict::Holds).count();
    println!("covey capacity: {holds} of {} cells hold the budget", sweep.cells.len());
    match capacity::report::largest(&sweep.cells) {
        Some(l) => println!(
            "  largest that holds: {} robots at {} Hz ({:.0} robot ticks/s)",
            l.robots, l.rate_hz, l.product
        ),
        None => println!("  no cell holds"),
    }
    for f in &sweep.files {
        println!("  wrote {}", f.display());
    }
    if sweep.interrupted {
        return Err(Failure::Run("interrupted; what was measured is in the outputs above".into()));
    }
    Ok(())
}
