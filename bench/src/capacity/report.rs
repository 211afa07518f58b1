//! The sweep's outputs: `capacity.json` from the typed structs below (their fields, in order, are
//! the document's schema, as `bench.json`'s), `capacity.md` (the verdict grid, every cell's
//! figures, where a tick's CPU goes, the targets as covey-node checks) and `capacity.png`.

use super::cell::Measured;
use super::grid::{largest_holding, ratio, Budget, Verdict};
use super::{CapacityError, CellOutcome, Sweep};
use crate::schema::Machine;
use covey_node::check::{self, Check, TableStyle};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The whole of `capacity.json`.
#[derive(Debug, Serialize)]
pub struct CapacityJson<'a> {
    pub covey_version: &'static str,
    /// `capacity`.
    pub command: &'static str,
    pub machine: &'a Machine,
    /// The 1-, 5- and 15-minute load averages at the end.
    pub loadavg_end: &'a str,
    pub settings: Settings<'a>,
    /// Row by row (robots ascending), each row's rates ascending; every cell has a verdict.
    pub cells: Vec<CellJson<'a>>,
    /// The holding cell with the largest robots x rate product, if any holds.
    pub largest_holding: Option<Largest>,
    /// The targets (500 robots at 20 Hz, 200 at 100 Hz hold the budget).
    pub targets: Vec<Check>,
    /// Ctrl-C stopped the sweep: the cells not judged are `interrupted`.
    pub interrupted: bool,
}

/// How the sweep was run.
#[derive(Debug, Serialize)]
pub struct Settings<'a> {
    pub robots: &'a [usize],
    pub rates_hz: &'a [f64],
    pub seconds_per_cell: f64,
    /// What every role asked for: `SCHED_FIFO 80` or `inherited`; whether memory was locked.
    pub scheduler_requested: String,
    pub lock_memory: bool,
    pub budget: &'a Budget,
    pub stopping_rule: &'static str,
}

/// One cell.
#[derive(Debug, Serialize)]
pub struct CellJson<'a> {
    pub robots: usize,
    pub rate_hz: f64,
    /// robots x rate: robot ticks per second asked of the machine.
    pub product: f64,
    pub verdict: Verdict,
    pub checks: &'a [Check],
    pub measured: Option<&'a Measured>,
    pub note: Option<&'a str>,
    pub wall_s: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Largest {
    pub robots: usize,
    pub rate_hz: f64,
    pub product: f64,
}

/// What the stopping rule is, in the JSON's words.
const STOPPING_RULE: &str =
    "row by row (robots ascending), rates ascending; a row stops at its first failing cell";

const TARGETS_TABLE: TableStyle<'static> = TableStyle {
    item: "target",
    pass: "met",
    fail: "**missed**",
    missing: "not in the sweep",
    detail_column: true,
};

/// The largest holding cell of the sweep.
pub fn largest(cells: &[CellOutcome]) -> Option<Largest> {
    let v: Vec<(usize, f64, Verdict)> = cells.iter().map(|c| (c.robots, c.rate_hz, c.verdict)).collect();
    largest_holding(&v).map(|(robots, rate_hz)| Largest { robots, rate_hz, product: robots as f64 * rate_hz })
}

/// The two capacity targets, judged on the sweep's cells.
pub fn targets(cells: &[CellOutcome]) -> Vec<Check> {
    [(500usize, 20.0f64), (200, 100.0)]
        .iter()
        .map(|&(n, hz)| {
            let cell = cells.iter().find(|c| c.robots == n && c.rate_hz == hz);
            let name = format!("{n} robots at {hz} Hz hold the budget");
            match cell {
                Some(c) => {
                    let failed: Vec<&str> =
                        c.checks.iter().filter(|k| !k.ok).map(|k| k.name.as_str()).collect();
                    let detail = match (c.verdict, &c.note) {
                        (Verdict::Holds, _) => "every check held".to_string(),
                        (_, Some(note)) => note.clone(),
                        _ => format!("failed: {}", failed.join(", ")),
                    };
                    Check::new(name, c.verdict.label(), "holds", c.verdict == Verdict::Holds, detail)
                }
                None => Check::new(name, None::<f64>, "holds", false, "the cell is not in this sweep's grid"),
            }
        })
        .collect()
}

fn document(s: &Sweep) -> CapacityJson<'_> {
    CapacityJson {
        covey_version: env!("CARGO_PKG_VERSION"),
        command: "capacity",
        machine: &s.machine,
        loadavg_end: &s.loadavg_end,
        settings: Settings {
            robots: &s.opts.robots,
            rates_hz: &s.opts.rates_hz,
            seconds_per_cell: s.opts.seconds,
            scheduler_requested: if s.opts.fifo {
                format!("SCHED_FIFO {}", crate::env::FIFO_LEVEL)
            } else {
                "inherited".to_string()
            },
            lock_memory: s.opts.lock_memory,
            budget: &s.opts.budget,
            stopping_rule: STOPPING_RULE,
        },
        cells: s
            .cells
            .iter()
            .map(|c| CellJson {
                robots: c.robots,
                rate_hz: c.rate_hz,
                product: c.robots as f64 * c.rate_hz,
                verdict: c.verdict,
                checks: &c.checks,
                measured: c.measured.as_ref(),
                note: c.note.as_deref(),
                wall_s: c.wall_s,
            })
            .collect(),
        largest_holding: largest(&s.cells),
        targets: targets(&s.cells),
        interrupted: s.interrupted,
    }
}

/// Removes what a cell's run folder holds beyond its summary.json and processes.csv (the
/// trajectory of 1,000 robots is tens of megabytes per cell).
pub fn prune(folder: &Path) {
    let Ok(entries) = std::fs::read_dir(folder) else { return };
    for e in entries.filter_map(Result::ok) {
        let name = e.file_name();
        if name == "summary.json" || name == "processes.csv" {
            continue;
        }
        let p = e.path();
        let _ = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
    }
}

fn pct(x: f64) -> String {
    format!("{:.3}%", 100.0 * x)
}

fn ms(ns: u64) -> String {
    format!("{:.2}", ns as f64 / 1e6)
}

/// The line printed when a cell is done.
pub fn progress_line(c: &CellOutcome) -> String {
    let head = format!("{} robots x {} Hz: {}", c.robots, c.rate_hz, c.verdict.label());
    match (&c.measured, &c.note) {
        (Some(m), _) => {
            let cpu = m.cpu.as_ref().map_or("-".to_string(), |c| format!("{:.0} us", c.total_us));
            let j = m.judged();
            format!(
                "{head} (misses {}, lateness p99 {} ms, lost {}, without measurement {}, CPU per robot tick {cpu})",
                pct(ratio(j.deadline_misses, j.robot_ticks)),
                ms(j.lateness_p99_ns),
                j.samples_lost,
                pct(ratio(j.steps_without_measurement, j.steps))
            )
        }
        (None, Some(note)) => format!("{head}: {note}"),
        (None, None) => head,
    }
}

/// The verdict grid as a markdown table: rows robots (descending, as the figure), columns rates.
pub fn grid_table(s: &Sweep) -> String {
    let mut t = String::from("| robots \\ rate |");
    for hz in &s.opts.rates_hz {
        let _ = write!(t, " {hz} Hz |");
    }
    t.push_str("\n|---|");
    t.push_str(&"---|".repeat(s.opts.rates_hz.len()));
    t.push('\n');
    for &n in s.opts.robots.iter().rev() {
        let _ = write!(t, "| {n} |");
        for &hz in &s.opts.rates_hz {
            let v =
                s.cells.iter().find(|c| c.robots == n && c.rate_hz == hz).map_or("-", |c| c.verdict.label());
            let v = if v == "holds" { "holds".to_string() } else { format!("**{v}**") };
            let v = if v == "**skipped**" { "skipped".to_string() } else { v };
            let _ = write!(t, " {v} |");
        }
        t.push('\n');
    }
    t
}

fn failed_checks(c: &CellOutcome) -> String {
    let f: Vec<&str> = c.checks.iter().filter(|k| !k.ok).map(|k| k.name.as_str()).collect();
    if f.is_empty() {
        c.note.clone().unwrap_or_default()
    } else {
        f.join(", ")
    }
}

/// The markdown report.
pub fn markdown(s: &Sweep) -> String {
    let doc = document(s);
    let mut md = String::from("# covey capacity\n\n");
    let m = &s.machine;
    let _ = writeln!(
        md,
        "Machine: {} CPUs ({}), kernel {}, sched_rt_runtime_us {}; load average {} at the start, {} at the end.\n",
        m.cpus, m.cpu_model, m.kernel, m.rt_runtime_us, m.loadavg_start, s.loadavg_end
    );
    let b = &s.opts.budget;
    let _ = writeln!(
        md,
        "{} s per cell, every role asking for {}{}; budget: misses <= {}, lateness p99 <= {:.0}% of the period, samples lost <= {}, steps without measurement <= {}. {}.{}\n",
        s.opts.seconds,
        doc.settings.scheduler_requested,
        if s.opts.lock_memory { " and mlockall" } else { "" },
        pct(b.max_miss_ratio),
        100.0 * b.max_lateness_p99_of_period,
        b.max_samples_lost,
        pct(b.max_unmeasured_ratio),
        STOPPING_RULE,
        if s.interrupted { " **Interrupted**: the cells not judged say so." } else { "" }
    );
    md.push_str("## Verdicts\n\n");
    md.push_str(&grid_table(s));
    match &doc.largest_holding {
        Some(l) => {
            let _ = writeln!(
                md,
                "\nLargest robots x rate that holds: **{} robots at {} Hz** ({:.0} robot ticks/s).\n",
                l.robots, l.rate_hz, l.product
            );
        }
        None => md.push_str("\nNo cell holds the budget.\n\n"),
    }
    md.push_str("## Targets\n\n");
    md.push_str(&check::table(&doc.targets, &TARGETS_TABLE));
    md.push_str("\n## Every cell\n\nMisses, samples lost and steps without measurement in the steady part of each cell, as judged: each robot's heartbeat read at the end of the /proc window less its heartbeat at the start (left out: the start-up, until the first quarter of the cell, at most 2 s, is over and 2 s have passed since discovery's first beat that counts a graph, or halfway at the latest, for the first graph and the subscriptions its first moves open; and the last tenth, at most 1 s, robots finishing and exiting beside others' last ticks); lateness p99 over the same window (every robot's wake-ups pooled, less the late ones each robot kept that woke outside its beats); data age p99 over the whole run; CPU over the /proc window; the whole run's counts are in capacity.json (`measured`, beside `measured.steady`).\n\n");
    md.push_str(
        "| robots | rate | verdict | misses | lateness p99 (ms, % of period) | data age p99 (ms) | samples lost | without measurement | CPU / robot tick (us) | cores busy | oracle cores | RSS per robot (MB, median) | private (MB) | failed |\n|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
    );
    for c in s.cells.iter().filter(|c| c.measured.is_some() || c.verdict == Verdict::Fails) {
        let failed = failed_checks(c);
        let Some(m) = &c.measured else {
            let _ = writeln!(
                md,
                "| {} | {} | {} | | | | | | | | | | | {failed} |",
                c.robots,
                c.rate_hz,
                c.verdict.label()
            );
            continue;
        };
        let period_ns = 1e9 / c.rate_hz;
        let cpu = m.cpu.as_ref();
        let j = m.judged();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} ({:.1}%) | {} | {} | {} | {} | {} | {} | {:.1} | {} | {failed} |",
            c.robots,
            c.rate_hz,
            c.verdict.label(),
            pct(ratio(j.deadline_misses, j.robot_ticks)),
            ms(j.lateness_p99_ns),
            100.0 * j.lateness_p99_ns as f64 / period_ns,
            ms(m.data_age_p99_ns),
            j.samples_lost,
            pct(ratio(j.steps_without_measurement, j.steps)),
            cpu.map_or("-".into(), |c| format!("{:.1}", c.total_us)),
            cpu.map_or("-".into(), |c| format!("{:.2}", c.cores_busy)),
            cpu.map_or("-".into(), |c| format!("{:.2}", c.oracle_cores)),
            m.rss_median_kb as f64 / 1024.0,
            m.private_median_kb.map_or("-".into(), |kb| format!("{:.1}", kb as f64 / 1024.0)),
        );
    }
    md.push_str(
        "\n## Where a robot tick's CPU goes\n\nMicroseconds per robot tick over the /proc window: each process's time on a CPU (user + system: every thread's /proc/<pid>/task/*/schedstat in ns; the robots' split into user and system by the ratio of their /proc/<pid>/stat clock ticks, and the part of their control loop, the main thread, beside the record writer and the subscription opener), the time the robots were runnable but waited for a CPU, the robot's own measure of a tick's work (wake-up to its last send, wall time, median over robots) and the control loop's context switches per tick. The robots' own timing of each phase of a tick follows in the next section.\n\n| robots | rate | robots user | robots system | of which loop | oracle | discovery | total CPU | robots' run-queue wait | tick work p50 / p99 (us) | switches per tick (voluntary / involuntary) |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|\n",
    );
    for c in &s.cells {
        let (Some(m), Some(cpu)) = (&c.measured, c.measured.as_ref().and_then(|m| m.cpu.as_ref())) else {
            continue;
        };
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} / {:.0} | {:.2} / {:.2} |",
            c.robots,
            c.rate_hz,
            cpu.robots_user_us,
            cpu.robots_system_us,
            cpu.robots_loop_us,
            cpu.oracle_us,
            cpu.discovery_us,
            cpu.total_us,
            cpu.robots_run_queue_us,
            m.tick_work_p50_ns as f64 / 1e3,
            m.tick_work_p99_ns as f64 / 1e3,
            cpu.robot_voluntary_switches,
            cpu.robot_involuntary_switches
        );
    }
    let timed: Vec<(usize, f64, &[super::phases::PhaseShare])> = s
        .cells
        .iter()
        .filter_map(|c| Some((c.robots, c.rate_hz, &c.measured.as_ref()?.tick_phases[..])))
        .filter(|(_, _, p)| !p.is_empty())
        .collect();
    if !timed.is_empty() {
        md.push_str(&super::phases::markdown(&timed));
    }
    md.push_str("\n![capacity](capacity.png)\n");
    md
}

/// Writes capacity.json and capacity.md into the sweep's folder.
///
/// # Errors
/// A file cannot be written.
pub fn write_all(s: &Sweep) -> Result<Vec<PathBuf>, CapacityError> {
    let out = &s.opts.out;
    let write = |name: &str, text: String| -> Result<PathBuf, CapacityError> {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|source| CapacityError::Output { path: path.clone(), source })?;
        Ok(path)
    };
    let json = serde_json::to_string_pretty(&document(s)).expect("the document serialises");
    Ok(vec![write("capacity.json", json + "\n")?, write("capacity.md", markdown(s))?])
}
