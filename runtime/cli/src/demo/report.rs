//! `report.md`: the lockstep result, the processes, and what the realtime phase cost.

use super::cost::{self, Comparison, PERCENTILES};
use super::realtime::Realtime;
use covey_node::rt::Priority;
use covey_runtime::convergence::{self, ConvergenceReport};
use covey_runtime::report::SimulationReport;
use covey_runtime::swarm::gather::RunOutcome;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The heading of the realtime phase's section.
pub const COST_HEADING: &str = "## What it costs";

fn rel(path: &Path, base: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}

/// The title, the results table and the bit-for-bit check.
pub fn result_text(o: &RunOutcome, basic: &SimulationReport, identical: bool) -> String {
    let c = &o.report.final_metrics;
    let b = &basic.final_metrics;
    let robots = o.counters.iter().filter(|c| c.role == "robot").count();
    let mut t = String::new();
    let _ = writeln!(t, "# covey demo: consensus learning for coverage, as a swarm of processes\n");
    let _ = writeln!(
        t,
        "{robots} robots, each its own process, plus the sensor oracle and the discovery service, ran the paper's \
         consensus controller for {} steps (dt = 0.01 s, covey's choice: the paper gives none) in lockstep over \
         iceoryx2 shared memory.\n",
        o.report.steps
    );
    let _ = writeln!(t, "## Result\n");
    let _ = writeln!(t, "| metric (final) | consensus, processes | basic, in process | paper's claim |");
    let _ = writeln!(t, "|---|---|---|---|");
    let rows: [(&str, f64, f64, &str); 5] = [
        (
            "mean parameter error ‖ã‖",
            c.parameter_error,
            b.parameter_error,
            "consensus converges, basic does not (Fig. 6)",
        ),
        (
            "mean true position error ‖C - p‖",
            c.true_position_error,
            b.true_position_error,
            "zero only with consensus (Fig. 4a)",
        ),
        (
            "mean estimated position error ‖Ĉ - p‖",
            c.estimated_position_error,
            b.estimated_position_error,
            "zero for both (Fig. 4b)",
        ),
        ("Lyapunov function V", c.lyapunov, b.lyapunov, "consensus far lower (Fig. 5)"),
        ("disagreement", c.disagreement, b.disagreement, "zero only with consensus (Fig. 7)"),
    ];
    for (name, x, y, claim) in rows {
        let _ = writeln!(t, "| {name} | {x:.3e} | {y:.3e} | {claim} |");
    }
    let _ = writeln!(t, "| coverage cost H | {:.5} | {:.5} | |\n", c.cost, b.cost);
    let _ = writeln!(
        t,
        "**Bit-for-bit check:** the swarm's `trajectory.csv` is {} the in-process simulator's.\n",
        if identical { "byte-identical to" } else { "DIFFERENT from" }
    );
    t
}

/// The lockstep run's processes and the paper's figures.
pub fn processes_text(o: &RunOutcome, figures: &[PathBuf], base: &Path) -> String {
    let robots: Vec<_> = o.counters.iter().filter(|c| c.role == "robot").collect();
    let rss_max = robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0) as f64 / 1024.0;
    let sent: u64 = robots.iter().map(|c| c.samples_sent).sum();
    let received: u64 = robots.iter().map(|c| c.samples_received).sum();
    let rejected: u64 = robots.iter().map(|c| c.rejected_total()).sum();
    let missed: u64 = robots.iter().map(|c| c.samples_missed).sum();
    let list = |v: &[String]| if v.is_empty() { "none".to_string() } else { v.join("; ") };
    let mut t = String::new();
    let _ = writeln!(t, "## The processes\n");
    let _ = writeln!(
        t,
        "- connected in {:.2} s; {} lockstep steps in {:.2} s ({:.0} steps/s)",
        o.facts.connected_s,
        o.report.steps,
        o.facts.wall_s,
        if o.facts.wall_s > 0.0 { o.report.steps as f64 / o.facts.wall_s } else { 0.0 }
    );
    let _ = writeln!(
        t,
        "- robot samples: {sent} sent, {received} received, {rejected} rejected, {missed} lost (sequence gaps)"
    );
    let _ = writeln!(t, "- peak memory per robot process: {rss_max:.1} MB");
    let _ = writeln!(t, "- processes that did not exit cleanly: {}", list(&o.failed));
    let _ = writeln!(t, "- iceoryx2 resources left after the run: {}\n", list(&o.facts.leftover_resources));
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

/// The heading of the time-step section.
pub const STEP_HEADING: &str = "## Convergence in the time step";

/// Whether the lockstep curves are the law's: the consensus law at the run's step and at a tenth
/// of it, with the projected step and with the old clamp (`covey convergence`).
pub fn step_text(c: &ConvergenceReport, base: &Path) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{STEP_HEADING}
"
    );
    let _ = writeln!(
        t,
        "The same consensus scenario in process at dt = 0.01 s and dt = 0.001 s, with the projected step \
         (`box`: each adaptation step is the minimiser over the box a >= a_min, the projection of eq. (16)-(17) \
         inside the implicit solve) and with covey's old step (`clamp`: the unconstrained solution clamped at \
         a_min). Mean parameter error; the last column is each run's largest distance from `box dt=0.001`. \
         A converged scheme keeps its curve when the step is cut tenfold.\n"
    );
    t.push_str(&convergence::table_text(&c.curves));
    if let Some(f) = &c.figure {
        let r = rel(f, base);
        let _ = writeln!(t, "\n![mean parameter error by time step]({r})");
    }
    let _ = writeln!(t, "\nEvery run: `{}` (CSV).\n", rel(&base.join("convergence/convergence.csv"), base));
    t
}

/// The section when the realtime phase was skipped.
pub fn skipped_text() -> String {
    format!(
        "{COST_HEADING}\n\nThe realtime phase was skipped (`--no-realtime`). Without that flag the demo runs the same \
         swarm in realtime at 100 Hz beside the machine's floor and reports its wake-up lateness, data age, deadline \
         misses, lost samples and one-way latency, each against its baseline.\n"
    )
}

fn percent(part: u64, whole: u64) -> String {
    if whole == 0 {
        "-".into()
    } else {
        format!("{:.3}%", 100.0 * part as f64 / whole as f64)
    }
}

fn settings_text(rt: &Realtime) -> String {
    let mut t = String::new();
    let asked = match rt.requested.robot.priority {
        Priority::Fifo(level) => format!("SCHED_FIFO {level}"),
        Priority::Nice(n) => format!("nice {n}"),
        Priority::Inherit => "the inherited scheduling".into(),
    };
    let _ = writeln!(
        t,
        "**Real-time settings** asked for: {asked} and locked memory (mlockall) for the robots, the oracle, \
         discovery and the floor threads, on any CPU; the ping-pong ends pinned one to each CPU with locked memory \
         and normal scheduling (they spin). What took effect, read back from the kernel:\n"
    );
    for (role, list) in cost::applied(rt) {
        let items: Vec<String> =
            list.iter().map(|(d, n)| if *n > 1 { format!("{n} × {d}") } else { d.clone() }).collect();
        let _ = writeln!(t, "- {role}: {}", items.join("; "));
    }
    t
}

fn machine_text(rt: &Realtime) -> String {
    let m = &rt.machine;
    format!(
        "**Machine:** {} CPUs ({}), Linux {}, real-time throttling `sched_rt_runtime_us` = {}, load average {} at the start.\n",
        m.cpus, m.cpu_model, m.kernel, m.rt_runtime_us, m.loadavg_start
    )
}

fn comparison_rows(t: &mut String, c: &Comparison) {
    let cells = |s: &covey_bench::stats::Summary| -> String {
        PERCENTILES.iter().map(|(_, f)| cost::duration(f(s))).collect::<Vec<_>>().join(" | ")
    };
    let ratios: Vec<String> =
        c.ratios().iter().map(|r| r.map_or("-".into(), |r| format!("**{r:.2}**"))).collect();
    let _ = writeln!(t, "| {} | {} | {} |", c.what, c.measured_label, cells(&c.measured));
    let _ = writeln!(t, "| | {} | {} |", c.baseline_label, cells(&c.baseline));
    let _ = writeln!(t, "| | ratio | {} |", ratios.join(" | "));
}

/// The realtime phase's section; `lockstep` is the lockstep run's metric history, `figure` the
/// path of `cost.png` relative to the report.
pub fn cost_text(rt: &Realtime, lockstep: &RunOutcome, figure: &str) -> String {
    let robots = cost::robots(rt).len();
    let rows = &rt.outcome.report.rows;
    let t_end = rows.last().map_or(0.0, |r| r.t);
    let period_ns = rt.rate.ns();
    let instants = covey_robot::tick_instants(period_ns, robots as u64);
    let mut t = String::new();
    let _ = writeln!(t, "{COST_HEADING}\n");
    let _ = writeln!(
        t,
        "The same {robots} robots, now in realtime: each process woke on absolute deadlines at {} Hz for {t_end:.0} s \
         (spread over the period by robot id, in {instants} instants that up to ten robots share) and stepped with \
         the newest states of its neighbours, not in lockstep. \
         Beside them {robots} bare threads, one for each robot, half-way between its instant and the next, woke at \
         the same rate and \
         priority and did nothing else: the floor any periodic loop on this machine can reach, with as many \
         wake-ups as the robots. Then covey's state sample (336 bytes) went back and forth between \
         two processes, over covey's layers and over bare iceoryx2, for up to 1 s per case.\n",
        rt.rate.hz()
    );
    let _ = writeln!(t, "{}", machine_text(rt));
    let _ = writeln!(t, "{}", settings_text(rt));
    let _ = writeln!(t, "| what | measured | p50 | p99 | p99.9 | max |");
    let _ = writeln!(t, "|---|---|---:|---:|---:|---:|");
    for c in cost::comparisons(rt) {
        comparison_rows(&mut t, &c);
    }
    let late = cost::count_above(&rt.lateness, period_ns);
    let floor_late = cost::count_above(&rt.floor, period_ns);
    let received = cost::total(rt, |c| c.samples_received);
    let lost = cost::total(rt, |c| c.samples_missed);
    let steps = cost::total(rt, |c| c.steps);
    let ls_robots = lockstep.counters.iter().filter(|c| c.role == "robot");
    let (ls_received, ls_lost) =
        ls_robots.fold((0, 0), |(r, l), c| (r + c.samples_received, l + c.samples_missed));
    let _ = writeln!(t, "\n| count | realtime robots | baseline |");
    let _ = writeln!(t, "|---|---|---|");
    let _ = writeln!(
        t,
        "| wake-ups later than one period ({}) | {} of {} ({}) | floor: {} of {} ({}) |",
        cost::duration(period_ns),
        cost::thousands(late),
        cost::thousands(rt.lateness.len()),
        percent(late, rt.lateness.len()),
        cost::thousands(floor_late),
        cost::thousands(rt.floor.len()),
        percent(floor_late, rt.floor.len())
    );
    let _ = writeln!(
        t,
        "| samples lost (gaps in a publisher's sequence) | {} of {} ({}) | lockstep phase: {} of {} |",
        cost::thousands(lost),
        cost::thousands(received + lost),
        percent(lost, received + lost),
        cost::thousands(ls_lost),
        cost::thousands(ls_received + ls_lost)
    );
    let _ = writeln!(
        t,
        "| samples rejected by the receivers' checks | {} | 0 expected |",
        cost::thousands(cost::total(rt, covey_node::counters::ProcessCounters::rejected_total))
    );
    let _ = writeln!(
        t,
        "| steps without the oracle's answer in time | {} of {} ({}) | lockstep waits for it: 0 |",
        cost::thousands(cost::total(rt, |c| c.measurements_missing)),
        cost::thousands(steps),
        percent(cost::total(rt, |c| c.measurements_missing), steps)
    );
    let _ = writeln!(
        t,
        "| steps held (no graph yet, or a neighbour not yet heard) | {} | lockstep: 0 |\n",
        cost::thousands(cost::total(rt, |c| c.steps_held))
    );
    let _ = writeln!(t, "{}", convergence_text(rt, &lockstep.report));
    for f in &rt.failures {
        let _ = writeln!(t, "**Not measured:** {f}\n");
    }
    if !rt.missing.is_empty() {
        let _ = writeln!(t, "**Robots without histograms** (they did not finish): {:?}\n", rt.missing);
    }
    let _ = writeln!(t, "![What it costs]({figure})\n");
    let _ = writeln!(
        t,
        "`{figure}`, top: percentile curves (x: the percentile on HdrHistogram's 1/(1-q) scale, y: log) of the \
         wake-up lateness, the data age and the one-way latency, each beside its baseline. Bottom: the realtime run's \
         parameter error and disagreement against controller time beside the lockstep run's.\n"
    );
    let _ = writeln!(t, "How to read it:\n");
    let _ = writeln!(
        t,
        "- Lateness is the wake-up time minus the deadline. A wake-up late by more than a period also counts the \
         wake-ups it delayed (coordinated omission, corrected as `covey bench` does), for the robots and the floor \
         alike; each robot's uncorrected figures are in `realtime/processes.csv`."
    );
    let _ = writeln!(
        t,
        "- The perfect schedule: robot i wakes at its instant of the period (the {robots} robots share {instants} \
         instants spread evenly over it, up to ten an instant: each timer expiry is an interrupt), so if every robot \
         woke on time and messaging took no time, neighbour j's newest sample from before robot i woke would be \
         the gap between their instants old, a whole period for a neighbour of robot i's own instant. The ratio is \
         what lateness and transport add to that; below 1 where a robot of the same instant ran first."
    );
    let _ = writeln!(
        t,
        "- Polled latency is the transport alone (both ends spin); woken includes the kernel's wake-up. Realtime \
         robots poll their neighbours at their own tick, so no wake-up per message is on their path. Polled tails \
         of milliseconds are the scheduler taking a spinning end off its CPU for anything else that runs on the \
         machine, not the transport: compare p50 and p99."
    );
    let _ = writeln!(
        t,
        "- These figures move from run to run and with whatever else the machine runs: compare the ratios of one \
         run, not absolute numbers across runs. `docs/BENCHMARKS.md` has longer measurements (`covey bench`)."
    );
    let _ = writeln!(
        t,
        "\nFiles: `realtime/` (the run's trajectory.csv, metrics.csv, summary.json, processes.csv, processes/), \
         `cost.json` (every figure of this section), `cost/*.hgrm` (the distributions, HdrHistogram's text format)."
    );
    t
}

fn convergence_text(rt: &Realtime, lockstep: &SimulationReport) -> String {
    let rows = &rt.outcome.report.rows;
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
        return "**Convergence in realtime:** the run recorded no step.\n".into();
    };
    let ls_err = cost::at_time(&lockstep.rows, last.t, |r| r.metrics.parameter_error);
    let ls_end = lockstep.rows.last().map_or(0.0, |r| r.t);
    let ls_dis = cost::at_time(&lockstep.rows, last.t, |r| r.metrics.disagreement);
    let show = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3e}"));
    let versus = match ls_err {
        Some(ls) if ls > 0.0 => format!(
            ", against {ls:.3e} in lockstep at the same time (realtime / lockstep = {:.2}: realtime is {})",
            last.metrics.parameter_error / ls,
            if last.metrics.parameter_error <= ls { "ahead" } else { "behind" }
        ),
        _ => format!(" (the lockstep run ended at t = {ls_end:.2} s, before that time)"),
    };
    format!(
        "**Convergence in realtime:** the mean parameter error fell from {:.3e} to {:.3e} at t = {:.2} s{versus}; \
         the disagreement is {:.3e} (lockstep: {}). A realtime robot steps with the newest states it has: \
         neighbours that wake earlier in the period have already taken their step, data fresher than lockstep's, \
         which can speed consensus up; a late oracle answer leaves a step without a measurement, and the first \
         steps wait for discovery's graph. The lockstep run is the law's reference (byte-identical to the \
         simulator).\n",
        first.metrics.parameter_error,
        last.metrics.parameter_error,
        last.t,
        last.metrics.disagreement,
        show(ls_dis)
    )
}
