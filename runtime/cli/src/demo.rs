//! `covey demo`: the main job. The paper's consensus swarm as processes (lockstep), checked bit
//! for bit against the in-process simulator, the basic controller beside it, and a report.

use covey_runtime::report::{self, SimulateOptions, SimulationReport};
use covey_runtime::scenario::{self, Overrides, Scenario};
use covey_runtime::swarm::gather::RunOutcome;
use covey_runtime::swarm::launcher::{self, RunOptions};
use covey_runtime::swarm::Mode;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What the demo needs from the command line.
#[derive(Debug)]
pub struct DemoOptions {
    pub out: PathBuf,
    pub duration: Option<f64>,
    pub quiet: bool,
}

/// Runs the demo; returns the path of its report.
///
/// # Errors
/// A run failed; the message says which and why.
pub fn run(opts: &DemoOptions) -> Result<PathBuf, String> {
    let overrides = Overrides { duration: opts.duration, robots: None, seed: None };
    let consensus =
        Scenario::new(scenario::load_preset("paper-consensus").map_err(|e| e.to_string())?, overrides)
            .map_err(|e| e.to_string())?;
    let basic = Scenario::new(scenario::load_preset("paper-basic").map_err(|e| e.to_string())?, overrides)
        .map_err(|e| e.to_string())?;
    let say = |m: &str| {
        if !opts.quiet {
            eprintln!("{m}");
        }
    };

    say("1/3 the 20-robot consensus swarm as processes (lockstep) ...");
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the covey executable: {e}"))?;
    let swarm_dir = opts.out.join("swarm");
    let run_opts = RunOptions {
        mode: Mode::Lockstep,
        rate_hz: None,
        out: swarm_dir.clone(),
        figures: true,
        quiet: opts.quiet,
        exe,
        external_robots: Vec::new(),
    };
    let outcome = launcher::run(&consensus, &run_opts).map_err(|e| e.to_string())?;

    say("2/3 the same scenario in process, for the bit-for-bit check ...");
    let sim = report::simulate(
        &consensus,
        &SimulateOptions {
            out: opts.out.join("simulate-consensus"),
            threads: 1,
            figures: false,
            quiet: true,
        },
    )
    .map_err(|e| e.to_string())?;
    let identical = files_equal(&swarm_dir.join("trajectory.csv"), &sim.out.join("trajectory.csv"));

    say("3/3 the basic controller, for the paper's comparison ...");
    let basic_report = report::simulate(
        &basic,
        &SimulateOptions { out: opts.out.join("simulate-basic"), threads: 1, figures: true, quiet: true },
    )
    .map_err(|e| e.to_string())?;
    let figures = report::comparison_figures(&opts.out, &[&outcome.report, &basic_report])
        .map_err(|e| e.to_string())?;

    let report_path = opts.out.join("report.md");
    let text = report_text(&outcome, &basic_report, identical, &figures, &opts.out);
    std::fs::write(&report_path, text).map_err(|e| format!("cannot write {}: {e}", report_path.display()))?;
    if !identical {
        return Err(format!(
            "the swarm's trajectory.csv differs from the simulator's (see {})",
            report_path.display()
        ));
    }
    Ok(report_path)
}

fn files_equal(a: &Path, b: &Path) -> bool {
    matches!((std::fs::read(a), std::fs::read(b)), (Ok(x), Ok(y)) if x == y)
}

fn rel(path: &Path, base: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}

fn report_text(
    o: &RunOutcome,
    basic: &SimulationReport,
    identical: bool,
    figures: &[PathBuf],
    base: &Path,
) -> String {
    let c = &o.report.final_metrics;
    let b = &basic.final_metrics;
    let robots: Vec<_> = o.counters.iter().filter(|c| c.role == "robot").collect();
    let rss_max = robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0) as f64 / 1024.0;
    let sent: u64 = robots.iter().map(|c| c.samples_sent).sum();
    let received: u64 = robots.iter().map(|c| c.samples_received).sum();
    let rejected: u64 = robots.iter().map(|c| c.rejected_total()).sum();
    let missed: u64 = robots.iter().map(|c| c.samples_missed).sum();
    let mut t = String::new();
    let _ = writeln!(t, "# covey demo: consensus learning for coverage, as a swarm of processes\n");
    let _ = writeln!(
        t,
        "{} robots, each its own process, plus the sensor oracle and the discovery service, ran the paper's \
         consensus controller for {} steps (dt = 0.01 s) in lockstep over iceoryx2 shared memory.\n",
        robots.len(),
        o.report.steps
    );
    let _ = writeln!(t, "## Result\n");
    let _ = writeln!(t, "| metric (final) | consensus, processes | basic, in process | paper's claim |");
    let _ = writeln!(t, "|---|---|---|---|");
    let _ = writeln!(
        t,
        "| mean parameter error ‖ã‖ | {:.3e} | {:.3e} | consensus converges, basic does not (Fig. 6) |",
        c.parameter_error, b.parameter_error
    );
    let _ = writeln!(
        t,
        "| mean true position error ‖C - p‖ | {:.3e} | {:.3e} | zero only with consensus (Fig. 4a) |",
        c.true_position_error, b.true_position_error
    );
    let _ = writeln!(
        t,
        "| mean estimated position error ‖Ĉ - p‖ | {:.3e} | {:.3e} | zero for both (Fig. 4b) |",
        c.estimated_position_error, b.estimated_position_error
    );
    let _ = writeln!(
        t,
        "| Lyapunov function V | {:.4e} | {:.4e} | consensus far lower (Fig. 5) |",
        c.lyapunov, b.lyapunov
    );
    let _ = writeln!(
        t,
        "| disagreement | {:.3e} | {:.3e} | zero only with consensus (Fig. 7) |",
        c.disagreement, b.disagreement
    );
    let _ = writeln!(t, "| coverage cost H | {:.5} | {:.5} | |\n", c.cost, b.cost);
    let _ = writeln!(
        t,
        "**Bit-for-bit check:** the swarm's `trajectory.csv` is {} the in-process simulator's.\n",
        if identical { "byte-identical to" } else { "DIFFERENT from" }
    );
    let _ = writeln!(t, "## The processes\n");
    let _ = writeln!(
        t,
        "- connected in {:.2} s; {} lockstep steps in {:.2} s ({:.0} steps/s)",
        o.facts.connected_s,
        o.report.steps,
        o.facts.wall_s,
        if o.facts.wall_s > 0.0 { o.report.steps as f64 / o.facts.wall_s } else { 0.0 }
    );
    let _ = writeln!(t, "- robot samples: {sent} sent, {received} received, {rejected} rejected, {missed} lost (sequence gaps)");
    let _ = writeln!(t, "- peak memory per robot process: {rss_max:.1} MB");
    let _ = writeln!(
        t,
        "- processes that did not exit cleanly: {}",
        if o.failed.is_empty() { "none".to_string() } else { o.failed.join("; ") }
    );
    let _ = writeln!(
        t,
        "- iceoryx2 resources left after the run: {}\n",
        if o.facts.leftover_resources.is_empty() {
            "none".to_string()
        } else {
            o.facts.leftover_resources.join(", ")
        }
    );
    let _ = writeln!(
        t,
        "Per-process counters: `swarm/processes.csv`; everything else in `swarm/summary.json`.\n"
    );
    let _ = writeln!(t, "## Figures\n");
    let _ = writeln!(t, "![Fig. 3, consensus](swarm/fig3_trajectories.png)\n");
    let _ = writeln!(t, "![Fig. 3, basic](simulate-basic/fig3_trajectories.png)\n");
    for f in figures {
        let r = rel(f, base);
        let _ = writeln!(t, "![{r}]({r})\n");
    }
    t
}
