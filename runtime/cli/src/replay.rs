//! `covey replay FILE.mcap`: the command line of a replay (covey_runtime::replay does the work).

use crate::Failure;
use clap::Args;
use covey_runtime::replay::{self, Pace, Recording, ReplayError, ReplayOptions, ReplayOutcome};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (written by `--record FILE.mcap`).
    file: PathBuf,
    /// Rebuild trajectory.csv, metrics.csv and the figures in DIR from the recorded states,
    /// instead of republishing them.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "speed", "as_fast_as_possible", "wait_subscribers"])]
    to: Option<PathBuf>,
    /// With --to: skip the PNG figures.
    #[arg(long, requires = "to")]
    no_figures: bool,
    /// The run folder `covey top` attaches to [default: covey-out/replay-<scenario name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replay this many times as fast as recorded.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    speed: f64,
    /// Send every sample as soon as the one before it, without the recorded timing.
    #[arg(long, conflicts_with = "speed")]
    as_fast_as_possible: bool,
    /// Hold the first sample until every robot's state service has N subscribers.
    #[arg(long, value_name = "N", default_value_t = 0)]
    wait_subscribers: usize,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

fn failure(e: ReplayError) -> Failure {
    match e {
        ReplayError::Replay { .. } | ReplayError::Rebuild(_) => Failure::Run(e.to_string()),
        _ => Failure::BadInput(e.to_string()),
    }
}

fn progress(rec: &Recording, o: &ReplayOutcome) {
    let total =
        rec.span_ns.map_or(String::new(), |(a, b)| format!(" of {:.1}", b.saturating_sub(a) as f64 * 1e-9));
    eprintln!(
        "replay: {:.1}{total} s recorded, {} states and {} graphs sent",
        o.recorded_s, o.states, o.graphs
    );
}

fn rebuild(rec: &Recording, to: &Path, figures: bool) -> Result<(), Failure> {
    let r = replay::rebuild(rec, to, figures).map_err(failure)?;
    println!(
        "rebuilt {} steps of {} ({} recording) from {}",
        r.steps,
        r.name,
        rec.mode.name(),
        rec.path.display()
    );
    for f in &r.files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

pub fn run(args: ReplayArgs) -> Result<(), Failure> {
    let pace = if args.as_fast_as_possible {
        Pace::AsFastAsPossible
    } else if args.speed.is_finite() && args.speed > 0.0 {
        Pace::Recorded { speed: args.speed }
    } else {
        return Err(Failure::BadInput(format!("--speed must be positive and finite, got {}", args.speed)));
    };
    let rec = Recording::open(&args.file).map_err(failure)?;
    if let Some(to) = &args.to {
        return rebuild(&rec, to, !args.no_figures);
    }
    let out =
        args.out.unwrap_or_else(|| PathBuf::from("covey-out").join(format!("replay-{}", rec.scenario.name)));
    let stop = replay::stop_on_signals()
        .map_err(|e| Failure::Run(format!("cannot take SIGINT and SIGTERM: {e}")))?;
    let opts = ReplayOptions { out, pace, wait_subscribers: args.wait_subscribers };
    if !rec.has_counters && !args.quiet {
        eprintln!(
            "replay: the recording has no /covey/counters channel: the beats covey top reads carry steps, positions and the graph, and 0 for every process counter"
        );
    }
    let mut started = |prefix: &str, dir: &Path| {
        println!(
            "replaying {} ({} run, {} robots) under iceoryx2 prefix {prefix}; run folder {}",
            rec.path.display(),
            rec.mode.name(),
            rec.scenario.robots(),
            dir.parent().unwrap_or(dir).display()
        );
    };
    let mut report = |o: &ReplayOutcome| {
        if !args.quiet {
            progress(&rec, o);
        }
    };
    let o = replay::republish(&rec, &opts, &stop, &mut started, &mut report).map_err(failure)?;
    println!(
        "{} {} states and {} graphs ({:.2} s recorded) in {:.2} s; removed {} shared-memory resources",
        if o.interrupted { "interrupted after" } else { "replayed" },
        o.states,
        o.graphs,
        o.recorded_s,
        o.wall_s,
        o.resources_removed
    );
    if !o.leftover.is_empty() {
        return Err(Failure::Run(format!(
            "shared memory of the replay was left behind: {}",
            o.leftover.join(", ")
        )));
    }
    Ok(())
}
