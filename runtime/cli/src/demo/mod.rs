//! `covey demo`: the main job. The paper's consensus swarm as processes (lockstep), checked bit
//! for bit against the in-process simulator, the basic controller beside it; then the same swarm
//! in realtime beside the machine's floor, with what it costs; and a report.

mod cost;
mod figure;
mod realtime;
mod report;

use covey_node::scenario::{self, Overrides, ProjectionName, Scenario};
use covey_node::Mode;
use covey_runtime::convergence::{self, ConvergenceOptions};
use covey_runtime::report::{self as sim_report, SimulateOptions};
use covey_runtime::swarm::launcher::{self, RunOptions};
use std::path::{Path, PathBuf};

/// Seconds of the realtime phase by default: long enough for the consensus law to bring the
/// parameter error down by orders of magnitude, short enough for the demo to stay under a minute.
pub const REALTIME_SECONDS: f64 = 15.0;

/// What the demo needs from the command line.
#[derive(Debug)]
pub struct DemoOptions {
    pub out: PathBuf,
    /// Simulated seconds of the lockstep phase (default: the paper's 30 s).
    pub duration: Option<f64>,
    /// Seconds of the realtime phase; `None`: skip it.
    pub realtime: Option<f64>,
    pub quiet: bool,
}

/// What the demo wrote.
#[derive(Debug)]
pub struct DemoOutcome {
    pub report: PathBuf,
    /// The results table and, if it ran, the realtime phase's table: for the terminal.
    pub headline: String,
}

fn scenario_of(preset: &str, duration: Option<f64>) -> Result<Scenario, String> {
    let file = scenario::load_preset(preset).map_err(|e| e.to_string())?;
    Scenario::new(file, Overrides { duration, robots: None, seed: None }).map_err(|e| e.to_string())
}

/// Runs the demo.
///
/// # Errors
/// A run failed; the message says which and why. The report is written whenever the runs got
/// far enough to have something to report.
pub fn run(opts: &DemoOptions) -> Result<DemoOutcome, String> {
    let consensus = scenario_of("paper-consensus", opts.duration)?;
    let basic = scenario_of("paper-basic", opts.duration)?;
    let realtime_sc = opts.realtime.map(|s| scenario_of("paper-consensus", Some(s))).transpose()?;
    let phases = if realtime_sc.is_some() { 5 } else { 3 };
    let say = |k: usize, m: &str| {
        if !opts.quiet {
            eprintln!("{k}/{phases} {m}");
        }
    };

    say(1, "the 20-robot consensus swarm as processes (lockstep) ...");
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the covey executable: {e}"))?;
    let swarm_dir = opts.out.join("swarm");
    let run_opts = RunOptions {
        mode: Mode::Lockstep,
        rate: None,
        out: swarm_dir.clone(),
        figures: true,
        quiet: opts.quiet,
        exe: exe.clone(),
        external_robots: Vec::new(),
    };
    let outcome = launcher::run_and_gather(&consensus, &run_opts).map_err(|e| e.to_string())?;

    say(2, "the same scenario in process, for the bit-for-bit check ...");
    let sim_opts =
        SimulateOptions { out: opts.out.join("simulate-consensus"), threads: 1, figures: false, quiet: true };
    let sim = sim_report::simulate(&consensus, &sim_opts).map_err(|e| e.to_string())?;
    let identical = files_equal(&swarm_dir.join("trajectory.csv"), &sim.out.join("trajectory.csv"));

    say(3, "the basic controller, and the consensus law at a tenth of the step (convergence in dt) ...");
    let basic_opts =
        SimulateOptions { out: opts.out.join("simulate-basic"), threads: 1, figures: true, quiet: true };
    let basic_report = sim_report::simulate(&basic, &basic_opts).map_err(|e| e.to_string())?;
    let figures = sim_report::comparison_figures(&opts.out, &[&outcome.report, &basic_report])
        .map_err(|e| e.to_string())?;
    // Up to 15 s: the whole decay of the parameter error, at a tenth of the step.
    let steps = ConvergenceOptions {
        steps: vec![consensus.params.dt, consensus.params.dt / 10.0],
        projections: vec![ProjectionName::Box, ProjectionName::Clamp],
        duration: Some(consensus.time_of(consensus.steps).min(15.0)),
        out: opts.out.join("convergence"),
        figures: true,
    };
    let steps = convergence::sweep(&consensus.file, &steps).map_err(|e| e.to_string())?;

    let result = report::result_text(&outcome, &basic_report, identical);
    let mut text = result.clone();
    text.push_str(&report::step_text(&steps, &opts.out));
    let mut headline = result;
    let mut failures = Vec::new();
    match &realtime_sc {
        Some(sc) => {
            let secs = sc.time_of(sc.steps);
            say(
                4,
                &format!(
                    "the same swarm in realtime at {} Hz for {secs:.0} s, beside bare periodic threads ...",
                    realtime::RATE_HZ
                ),
            );
            let before_latency =
                || say(5, "one-way latency of the state sample, covey against bare iceoryx2 ...");
            let rt = realtime::measure(sc, &opts.out.join("realtime"), &exe, opts.quiet, &before_latency)?;
            let section = cost_outputs(&rt, &outcome, &opts.out)?;
            headline.push_str(&section_table(&section));
            text.push_str(&section);
            text.push('\n');
            failures.extend(rt.failures.iter().cloned());
            failures.extend(rt.outcome.failed.iter().cloned());
            if !rt.outcome.facts.leftover_resources.is_empty() {
                failures.push(format!(
                    "iceoryx2 resources of the realtime run were left behind: {}",
                    rt.outcome.facts.leftover_resources.join(", ")
                ));
            }
        }
        None => {
            text.push_str(&report::skipped_text());
            text.push('\n');
        }
    }
    text.push_str(&report::processes_text(&outcome, &figures, &opts.out));

    let report_path = opts.out.join("report.md");
    std::fs::write(&report_path, text).map_err(|e| format!("cannot write {}: {e}", report_path.display()))?;
    if !identical {
        return Err(format!(
            "the swarm's trajectory.csv differs from the simulator's (see {})",
            report_path.display()
        ));
    }
    if !failures.is_empty() {
        return Err(format!(
            "the realtime phase did not go cleanly: {} (see {})",
            failures.join("; "),
            report_path.display()
        ));
    }
    Ok(DemoOutcome { report: report_path, headline })
}

/// Writes `cost.png`, `cost.json` and `cost/*.hgrm`; returns the report's section.
fn cost_outputs(
    rt: &realtime::Realtime,
    lockstep: &covey_runtime::swarm::gather::RunOutcome,
    out: &Path,
) -> Result<String, String> {
    let write = |path: &Path, text: &str| {
        std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
    };
    let png = out.join("cost.png");
    figure::cost_figure(&png, rt, &lockstep.report.rows)?;
    let json = cost::json(rt, &lockstep.report.rows);
    write(&out.join("cost.json"), &serde_json::to_string_pretty(&json).expect("cost.json serialises"))?;
    let hgrm = out.join("cost");
    std::fs::create_dir_all(&hgrm).map_err(|e| format!("cannot create {}: {e}", hgrm.display()))?;
    let mut hists = vec![
        ("lateness-robots", &rt.lateness),
        ("lateness-floor", &rt.floor),
        ("data-age-robots", &rt.data_age),
        ("data-age-schedule", &rt.schedule_age),
    ];
    let names: Vec<String> =
        rt.latency.iter().map(|l| format!("oneway-{}-{}", l.transport.label(), l.wake.label())).collect();
    hists.extend(names.iter().map(String::as_str).zip(rt.latency.iter().map(|l| &l.result.oneway)));
    for (name, h) in hists {
        write(&hgrm.join(format!("{name}.hgrm")), &covey_bench::stats::hgrm(h))?;
    }
    Ok(report::cost_text(rt, lockstep, "cost.png"))
}

/// The section's tables, for the terminal.
fn section_table(section: &str) -> String {
    let mut out = format!("{} (realtime; the whole section is in the report)\n\n", report::COST_HEADING);
    let mut in_table = false;
    for line in section.lines() {
        if line.starts_with('|') {
            out.push_str(line);
            out.push('\n');
            in_table = true;
        } else if in_table {
            out.push('\n');
            in_table = false;
        }
    }
    out
}

fn files_equal(a: &Path, b: &Path) -> bool {
    matches!((std::fs::read(a), std::fs::read(b)), (Ok(x), Ok(y)) if x == y)
}
