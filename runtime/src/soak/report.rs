//! The soak's files: soak.json, soak.md, the timeline figure and CSVs.

use super::{SoakError, SoakOptions, SoakOutcome};
use crate::plot::{timeline_figure, Marker, Panel, Series};
use crate::swarm::supervisor::SupervisorEvent;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn write_file(path: &Path, text: &str) -> Result<(), SoakError> {
    std::fs::write(path, text).map_err(|source| SoakError::Write { path: path.to_path_buf(), source })
}

fn show(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{f:.3}"),
            _ => n.to_string(),
        },
        serde_json::Value::Null => "never".to_string(),
        other => other.to_string(),
    }
}

/// Writes every file of the soak report; returns their paths.
pub(super) fn write(
    o: &SoakOutcome,
    opts: &SoakOptions,
    events: &[SupervisorEvent],
    start_ns: u64,
) -> Result<Vec<PathBuf>, SoakError> {
    let out = &opts.out;
    let mut files = Vec::new();
    let s = &o.sampler;
    let last = s.swarm.last().copied().unwrap_or_default();
    let facts = &o.run.facts;
    let restarts = events.iter().filter(|e| e.kind == "restart").count();
    let json = serde_json::json!({
        "ok": o.ok,
        "robots": o.robots,
        "rate_hz": opts.rate_hz,
        "duration_s": o.run.report.steps as f64 / opts.rate_hz,
        "wall_s": facts.wall_s,
        "connected_s": facts.connected_s,
        "iceoryx2_prefix": facts.prefix,
        "restart": opts.restart,
        "faults": opts.faults,
        "limits": opts.limits,
        "invariants": o.invariants,
        "recoveries": o.recoveries,
        "accounts": {
            "robot_steps": last.steps,
            "samples_published": last.samples_sent,
            "samples_received": last.samples_received,
            "samples_missed": last.samples_missed,
            "samples_rejected": last.samples_rejected,
            "deadline_misses": last.deadline_misses,
            "measurements_missing": last.measurements_missing,
            // From each robot's final counters (its last incarnation's).
            "steps_held": o.run.counters.iter().filter(|c| c.role == "robot").map(|c| c.steps_held).sum::<u64>(),
            "watchdog_flagged": last.watchdog_flagged,
            "restarts": restarts,
            "processes_sampled": s.processes.len(),
            "samples_taken": s.swarm.len(),
            "slowest_look_ms": s.swarm.iter().map(|p| p.look_ms).fold(0.0, f64::max),
        },
        "interrupted": facts.interrupted,
        "supervisor_events": events,
    });
    let path = out.join("soak.json");
    write_file(&path, &serde_json::to_string_pretty(&json).expect("the report serialises"))?;
    files.push(path);

    let mut csv = String::from(
        "t_s,robots_running,rss_median_kb,rss_max_kb,fds_max,shm_files,steps,deadline_misses,samples_sent,samples_received,samples_missed,samples_rejected,measurements_missing,watchdog_flagged,graph_robots,graph_edges,look_ms\n",
    );
    for p in &s.swarm {
        let _ = writeln!(
            csv,
            "{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.2}",
            p.t_s,
            p.robots_running,
            p.rss_median_kb,
            p.rss_max_kb,
            p.fds_max,
            p.shm_files,
            p.steps,
            p.deadline_misses,
            p.samples_sent,
            p.samples_received,
            p.samples_missed,
            p.samples_rejected,
            p.measurements_missing,
            p.watchdog_flagged,
            p.graph_robots,
            p.graph_edges,
            p.look_ms
        );
    }
    let path = out.join("soak-timeline.csv");
    write_file(&path, &csv)?;
    files.push(path);

    let mut csv = String::from("process,pid,incarnation,samples,first_t_s,last_t_s,rss_first_kb,rss_last_kb,rss_max_kb,private_first_kb,private_last_kb,fds_first,fds_last,fds_max,shm_first,shm_last\n");
    for p in s.processes.values() {
        let (Some(a), Some(b)) = (p.points.first(), p.points.last()) else { continue };
        let _ = writeln!(
            csv,
            "{},{},{},{},{:.1},{:.1},{},{},{},{},{},{},{},{},{},{}",
            p.name,
            p.pid,
            p.incarnation,
            p.points.len(),
            a.t_s,
            b.t_s,
            a.rss_kb,
            b.rss_kb,
            p.points.iter().map(|q| q.rss_kb).max().unwrap_or(0),
            a.private_kb,
            b.private_kb,
            a.fds,
            b.fds,
            p.points.iter().map(|q| q.fds).max().unwrap_or(0),
            a.shm_files,
            b.shm_files
        );
    }
    let path = out.join("soak-processes.csv");
    write_file(&path, &csv)?;
    files.push(path);

    let mut csv = String::from("process,pid,incarnation,t_s,rss_kb,private_kb,fds,shm_files,subscriptions\n");
    for p in s.processes.values() {
        for q in &p.points {
            let _ = writeln!(
                csv,
                "{},{},{},{:.2},{},{},{},{},{}",
                p.name,
                p.pid,
                p.incarnation,
                q.t_s,
                q.rss_kb,
                q.private_kb,
                q.fds,
                q.shm_files,
                q.subscriptions
            );
        }
    }
    let path = out.join("soak-process-series.csv");
    write_file(&path, &csv)?;
    files.push(path);

    let path = out.join("soak_timeline.png");
    timeline(&path, o, events, start_ns)?;
    files.push(path);

    let path = out.join("soak.md");
    write_file(&path, &markdown(o, opts, restarts))?;
    files.push(path);
    Ok(files)
}

fn timeline(
    path: &Path,
    o: &SoakOutcome,
    events: &[SupervisorEvent],
    start_ns: u64,
) -> Result<(), SoakError> {
    let pts = &o.sampler.swarm;
    let series = |label: &str, f: &dyn Fn(&super::SwarmPoint) -> f64| Series {
        label: label.to_string(),
        points: pts.iter().map(|p| (p.t_s, f(p))).collect(),
    };
    // Per-second rates from the cumulative counters.
    let rate = |label: &str, f: fn(&super::SwarmPoint) -> u64| Series {
        label: label.to_string(),
        points: pts
            .windows(2)
            .map(|w| (w[1].t_s, f(&w[1]).saturating_sub(f(&w[0])) as f64 / (w[1].t_s - w[0].t_s).max(1e-9)))
            .collect(),
    };
    let panels = [
        Panel {
            y_desc: "robot RSS (MB)".into(),
            series: vec![
                series("median", &|p| p.rss_median_kb as f64 / 1024.0),
                series("max", &|p| p.rss_max_kb as f64 / 1024.0),
            ],
        },
        Panel {
            y_desc: "descriptors, shm files".into(),
            series: vec![
                series("max fds of a robot", &|p| p.fds_max as f64),
                series("run's files in /dev/shm / 10", &|p| p.shm_files as f64 / 10.0),
            ],
        },
        Panel {
            y_desc: "per second".into(),
            series: vec![
                rate("deadline misses", |p| p.deadline_misses),
                rate("samples missed", |p| p.samples_missed),
                rate("steps without measurement", |p| p.measurements_missing),
            ],
        },
        Panel {
            y_desc: "graph".into(),
            series: vec![
                series("robots running", &|p| p.robots_running as f64),
                series("robots in the graph", &|p| p.graph_robots as f64),
            ],
        },
    ];
    let markers: Vec<Marker> = events
        .iter()
        .filter(|e| e.kind == "kill" || e.kind == "stop")
        .map(|e| Marker {
            t: e.at_ns.saturating_sub(start_ns) as f64 / 1e9,
            label: format!("{} {}", e.kind, e.process),
        })
        .collect();
    timeline_figure(path, "covey soak: the swarm over time (red lines: faults)", &panels, &markers)
        .map_err(SoakError::Plot)
}

fn markdown(o: &SoakOutcome, opts: &SoakOptions, restarts: usize) -> String {
    let r = &o.run.report;
    let mut md = String::new();
    let _ = writeln!(md, "# covey soak: {}\n", if o.ok { "every invariant holds" } else { "FAILED" });
    let _ = writeln!(
        md,
        "{} robot processes at {} Hz for {:.0} s ({:.0} s wall), restart policy {} (first delay {} s, backoff x{}), {} faults planned, {} restarts.\n",
        o.robots,
        opts.rate_hz,
        r.steps as f64 / opts.rate_hz,
        o.run.facts.wall_s,
        opts.restart.policy,
        opts.restart.delay_s,
        opts.restart.backoff,
        opts.faults.len(),
        restarts
    );
    let _ = writeln!(md, "| invariant | measured | limit | verdict |\n|---|---|---|---|");
    for i in &o.invariants {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            i.name,
            show(&i.measured),
            show(&i.limit),
            if i.ok { "ok" } else { "**FAIL**" }
        );
    }
    let _ = writeln!(md, "\nHow each was measured:\n");
    for i in &o.invariants {
        let _ = writeln!(md, "- `{}`: {}", i.name, i.detail);
    }
    if !o.recoveries.is_empty() {
        let _ = writeln!(
            md,
            "\n## Faults and recoveries (seconds after the fault)\n\n| at s | fault | process | out of graph | restart ready | back |\n|---|---|---|---|---|---|"
        );
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        for x in &o.recoveries {
            let _ = writeln!(
                md,
                "| {:.1} | {} | {} | {} | {} | {} |",
                x.at_s,
                x.fault,
                x.process,
                f(x.left_after_s),
                f(x.ready_after_s),
                f(x.recovered_after_s)
            );
        }
    }
    let _ = writeln!(
        md,
        "\nA restarted robot resumes from the last state in its own record (position and estimate), as a robot keeps its position and its estimate in non-volatile memory; it rejoins the loop at the current tick of the run's common schedule.\n\n![timeline](soak_timeline.png)\n\nFiles: soak.json, soak-timeline.csv (the swarm over time), soak-processes.csv (each process incarnation's resources), processes/supervisor-events.jsonl, processes/discovery-events.jsonl."
    );
    md
}
