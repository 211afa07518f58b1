//! `covey replay FILE.mcap`: the command line of a replay (covey_runtime::replay does the work).

use crate::Failure;
use clap::Args;
use covey_runtime::replay::frame::{render_frame, FrameRequest, FrameTime};
use covey_runtime::replay::{self, Pace, Recording, ReplayError, ReplayOptions, ReplayOutcome};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (written by `--record FILE.mcap`).
    file: PathBuf,
    /// Rebuild trajectory.csv, metrics.csv and the figures in DIR from the recorded states,
    /// instead of republishing them.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "speed", "as_fast_as_possible", "wait_subscribers", "frame"])]
    to: Option<PathBuf>,
    /// Draw the recorded scene (`/covey/scene`) as it stands T seconds after the recording's
    /// start (or at its `end`) into the PNG of --png, top-down, instead of republishing.
    #[arg(long, value_name = "T", requires = "png", conflicts_with_all = ["out", "speed", "as_fast_as_possible", "wait_subscribers"])]
    frame: Option<FrameTime>,
    /// With --frame: the PNG file to write.
    #[arg(long, value_name = "FILE.png", requires = "frame")]
    png: Option<PathBuf>,
    /// With --frame: the picture's width and height in pixels, WxH.
    #[arg(long, value_name = "WxH", default_value = "800x800", requires = "frame", value_parser = parse_size)]
    size: (u32, u32),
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

/// `800x600` as (800, 600), each side 16 to 8192 pixels.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let side = |v: &str| v.parse::<u32>().ok().filter(|n| (16..=8192).contains(n));
    match s.split_once('x').map(|(w, h)| (side(w), side(h))) {
        Some((Some(w), Some(h))) => Ok((w, h)),
        _ => Err(format!("`{s}` is not WxH with each side 16 to 8192 pixels")),
    }
}

fn frame(rec: &Recording, at: FrameTime, png: PathBuf, size: (u32, u32)) -> Result<(), Failure> {
    let req = FrameRequest { at, png, size };
    let r = render_frame(rec, &req).map_err(failure)?;
    let v = r.view;
    println!(
        "drew {} at {:.3} s of {:.3} s ({} scene updates, the newest at {:.3} s): {} entities, {} lines, {} spheres in frame {}",
        req.png.display(),
        r.t_s,
        r.span_s,
        r.updates,
        r.scene_s,
        r.entities,
        r.lines,
        r.spheres,
        r.frames.join(", ")
    );
    println!(
        "  {} x {} px; pixel (col, row) = ((x - {}) * {}, ({} - y) * {})",
        size.0, size.1, v.x0, v.scale, v.y1, v.scale
    );
    for (kind, n) in &r.not_drawn {
        println!("  not drawn: {n} {kind}");
    }
    Ok(())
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
    if let (Some(at), Some(png)) = (args.frame, args.png) {
        return frame(&rec, at, png, args.size);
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
