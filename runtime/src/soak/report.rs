//! The soak's files: soak.json (typed: [`SoakJson`] is its schema), soak.md, the timeline figure
//! and the CSVs ([`tables`](super::tables)).

use super::cross::Window;
use super::invariants::{Recovery, SoakLimits};
use super::{tables, HostsOutcome, SoakError, SoakOptions, SoakOutcome};
use crate::plot::{timeline_figure, Marker, Panel, Series};
use crate::swarm::faults::{Restart, ScheduledFault};
use crate::swarm::supervisor::SupervisorEvent;
use covey_node::check::{self, Check, TableStyle};
use covey_node::hosts::{HostPlan, Network};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The whole of soak.json, its fields in the documented order (docs/SOAK.md, "soak.json").
#[derive(Debug, Serialize)]
pub(super) struct SoakJson<'a> {
    pub ok: bool,
    pub robots: usize,
    pub rate_hz: f64,
    /// Seconds of loop time the robots ran (steps / rate).
    pub duration_s: f64,
    pub wall_s: f64,
    pub connected_s: f64,
    pub iceoryx2_prefix: &'a str,
    pub interrupted: bool,
    pub invariants: &'a [Check],
    pub recoveries: &'a [Recovery],
    pub accounts: Accounts,
    pub restart: &'a Restart,
    pub faults: &'a [ScheduledFault],
    pub limits: &'a SoakLimits,
    pub supervisor_events: &'a [SupervisorEvent],
    /// Across hosts only (`--hosts N`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hosts: Option<HostsJson<'a>>,
}

/// soak.json's `hosts`: how the hosts were joined, who ran what, the partitions and the loss
/// windows (seconds after the first host's start), the loss inside and outside them, what was
/// left, and each bridge's per-link counters.
#[derive(Debug, Serialize)]
pub(super) struct HostsJson<'a> {
    pub network: Network,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub why_loopback: Option<&'a str>,
    pub plan: &'a HostPlan,
    pub start_offsets_s: &'a [f64],
    pub partitions: Vec<PartitionJson>,
    pub windows: &'a [Window],
    pub samples_lost_inside_windows: u64,
    pub samples_lost_outside_windows: u64,
    pub namespaces_left: &'a [String],
    pub shm_files_left: usize,
    pub children_left: usize,
    /// `--tls`: the run's certificate folder (None: plain TCP) ...
    pub certificates: Option<String>,
    /// ... and what of it was left after teardown (the folder and its files).
    pub certificates_left: Option<usize>,
    pub bridge_links: &'a [serde_json::Value],
}

/// One partition as carried out.
#[derive(Debug, Serialize)]
pub(super) struct PartitionJson {
    pub host: u32,
    pub how: &'static str,
    pub down_s: f64,
    pub up_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

fn hosts_json<'a>(h: &'a HostsOutcome) -> HostsJson<'a> {
    let rel = |ns: u64| ns.saturating_sub(h.first_start_ns) as f64 / 1e9;
    HostsJson {
        network: h.network,
        why_loopback: h.why_loopback.as_deref(),
        plan: &h.plan,
        start_offsets_s: &h.start_offsets_s,
        partitions: h
            .partitions
            .iter()
            .map(|p| PartitionJson {
                host: p.host,
                how: if h.network == Network::Namespaces {
                    "its veths set down, then up"
                } else {
                    "every bridge dropped what crossed the cut"
                },
                down_s: rel(p.down_ns),
                up_s: rel(p.up_ns),
                failed: p.failed.clone(),
            })
            .collect(),
        windows: &h.windows,
        samples_lost_inside_windows: h.lost_inside,
        samples_lost_outside_windows: h.lost_outside,
        namespaces_left: &h.namespaces_left,
        shm_files_left: h.shm_left,
        children_left: h.children_left,
        certificates: h.certificates.as_ref().map(|(d, _)| d.display().to_string()),
        certificates_left: h.certificates.as_ref().map(|(_, n)| *n),
        bridge_links: &h.bridge_links,
    }
}

/// soak.json's `accounts`: the swarm's totals at the last look.
#[derive(Debug, Serialize)]
pub(super) struct Accounts {
    pub samples_published: u64,
    pub samples_received: u64,
    pub samples_missed: u64,
    pub samples_rejected: u64,
    pub robot_steps: u64,
    pub deadline_misses: u64,
    pub measurements_missing: u64,
    /// From each robot's final counters (its last incarnation's).
    pub steps_held: u64,
    pub watchdog_flagged: u64,
    pub restarts: usize,
    pub processes_sampled: usize,
    pub samples_taken: usize,
    pub slowest_look_ms: f64,
}

/// soak.md's table of invariants.
const INVARIANTS_TABLE: TableStyle<'static> =
    TableStyle { item: "invariant", pass: "ok", fail: "**FAIL**", missing: "never", detail_column: false };

fn write_file(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), SoakError> {
    std::fs::write(path, bytes).map_err(|source| SoakError::Write { path: path.to_path_buf(), source })
}

/// soak.json of a soak.
pub(super) fn document<'a>(
    o: &'a SoakOutcome,
    opts: &'a SoakOptions,
    events: &'a [SupervisorEvent],
) -> SoakJson<'a> {
    let s = &o.sampler;
    let last = s.swarm.last().copied().unwrap_or_default();
    let facts = &o.run.facts;
    SoakJson {
        ok: o.ok,
        robots: o.robots,
        rate_hz: opts.rate.hz(),
        duration_s: o.run.report.steps as f64 / opts.rate.hz(),
        wall_s: facts.wall_s,
        connected_s: facts.connected_s,
        iceoryx2_prefix: &facts.prefix,
        interrupted: facts.interrupted,
        invariants: &o.invariants,
        recoveries: &o.recoveries,
        accounts: Accounts {
            samples_published: last.samples_sent,
            samples_received: last.samples_received,
            samples_missed: last.samples_missed,
            samples_rejected: last.samples_rejected,
            robot_steps: last.steps,
            deadline_misses: last.deadline_misses,
            measurements_missing: last.measurements_missing,
            steps_held: o.run.counters.iter().filter(|c| c.role == "robot").map(|c| c.steps_held).sum(),
            watchdog_flagged: last.watchdog_flagged,
            restarts: events.iter().filter(|e| e.kind == "restart").count(),
            processes_sampled: s.processes.len(),
            samples_taken: s.swarm.len(),
            slowest_look_ms: s.swarm.iter().map(|p| p.look_ms).fold(0.0, f64::max),
        },
        restart: &opts.restart,
        faults: &opts.faults,
        limits: &opts.limits,
        supervisor_events: events,
        hosts: o.hosts.as_ref().map(hosts_json),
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
    let doc = document(o, opts, events);
    let path = out.join("soak.json");
    write_file(&path, serde_json::to_string_pretty(&doc).expect("the report serialises"))?;
    files.push(path);

    type Table = fn(&super::Sampler) -> Result<Vec<u8>, csv::Error>;
    let csvs: [(&str, Table); 3] = [
        ("soak-timeline.csv", tables::timeline),
        ("soak-processes.csv", tables::processes),
        ("soak-process-series.csv", tables::process_series),
    ];
    for (name, table) in csvs {
        let path = out.join(name);
        let text = table(&o.sampler).map_err(|source| SoakError::Csv { path: path.clone(), source })?;
        write_file(&path, text)?;
        files.push(path);
    }

    let path = out.join("soak_timeline.png");
    timeline(&path, o, events, start_ns)?;
    files.push(path);

    let path = out.join("soak.md");
    write_file(&path, markdown(o, opts, doc.accounts.restarts))?;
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
        opts.rate.hz(),
        r.steps as f64 / opts.rate.hz(),
        o.run.facts.wall_s,
        opts.restart.policy,
        opts.restart.delay_s,
        opts.restart.backoff,
        opts.faults.len(),
        restarts
    );
    if let Some(h) = &o.hosts {
        hosts_markdown(&mut md, h);
    }
    md.push_str(&check::table(&o.invariants, &INVARIANTS_TABLE));
    let _ = writeln!(md, "\nHow each was measured:\n");
    md.push_str(&check::details(&o.invariants));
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

fn hosts_markdown(md: &mut String, h: &HostsOutcome) {
    let j = hosts_json(h);
    let net = match &j.why_loopback {
        None => "network namespaces joined by veth pairs".to_string(),
        Some(why) => format!("loopback ports (no network namespaces: {why})"),
    };
    let _ = writeln!(md, "{} hosts on {net}:\n", j.plan.hosts.len());
    for (x, off) in j.plan.hosts.iter().zip(j.start_offsets_s) {
        let _ = writeln!(md, "- host {}: robots {:?}, started {off:.2} s after the first", x.id, x.robots);
    }
    for p in &j.partitions {
        let _ = writeln!(
            md,
            "- partition of host {} ({}): from {:.2} s to {:.2} s{}",
            p.host,
            p.how,
            p.down_s,
            p.up_s,
            p.failed.as_ref().map_or(String::new(), |f| format!(", FAILED: {f}"))
        );
    }
    for w in j.windows {
        let _ = writeln!(md, "- loss window: {} from {:.2} s to {:.2} s", w.cause, w.from_s, w.to_s);
    }
    if let (Some(dir), Some(left)) = (&j.certificates, j.certificates_left) {
        let _ = writeln!(
            md,
            "- Zenoh between hosts over TLS with mutual authentication and access control, with the run's certificates in {dir}: {}",
            if left == 0 { "removed at teardown".to_string() } else { format!("{left} left after teardown") }
        );
    }
    let _ = writeln!(
        md,
        "\nSamples lost by robots no fault hit: {} outside the windows, {} inside them.\n",
        j.samples_lost_outside_windows, j.samples_lost_inside_windows
    );
}

/// The fields of `value`'s JSON object, in the order the file holds them (read off the pretty
/// form, where they alone are indented by two spaces).
#[cfg(test)]
pub(crate) fn fields_in_order(value: &impl Serialize) -> Vec<String> {
    let text = serde_json::to_string_pretty(value).unwrap();
    text.lines()
        .filter_map(|l| l.strip_prefix("  \"")?.split_once("\":").map(|(k, _)| k.to_string()))
        .collect()
}

/// Whether `doc` lists `fields` as "`a`, `b`, ..." in this order (line breaks read as spaces).
#[cfg(test)]
pub(crate) fn documented(doc: &str, fields: &[String]) -> bool {
    let folded = doc.split_whitespace().collect::<Vec<_>>().join(" ");
    folded.contains(&fields.iter().map(|f| format!("`{f}`")).collect::<Vec<_>>().join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted(mut v: Vec<String>) -> Vec<String> {
        v.sort();
        v
    }

    #[test]
    fn soak_json_has_the_documented_fields_in_the_documented_order() {
        let restart = Restart::default();
        let limits = SoakLimits::default();
        let invariants = [Check::new("robot-rejoin-s", 0.25, 15.0, true, "slowest")];
        let recoveries = [Recovery {
            at_s: 12.0,
            fault: "kill".into(),
            left_after_s: Some(0.2),
            process: "robot-3".into(),
            ready_after_s: Some(1.1),
            recovered_after_s: None,
        }];
        let accounts = || Accounts {
            samples_published: 1,
            samples_received: 2,
            samples_missed: 3,
            samples_rejected: 4,
            robot_steps: 5,
            deadline_misses: 6,
            measurements_missing: 7,
            steps_held: 8,
            watchdog_flagged: 9,
            restarts: 10,
            processes_sampled: 11,
            samples_taken: 12,
            slowest_look_ms: 1.5,
        };
        let doc = SoakJson {
            ok: true,
            robots: 4,
            rate_hz: 10.0,
            duration_s: 30.0,
            wall_s: 31.5,
            connected_s: 0.4,
            iceoryx2_prefix: "cvy1x2_",
            interrupted: false,
            invariants: &invariants,
            recoveries: &recoveries,
            accounts: accounts(),
            restart: &restart,
            faults: &[],
            limits: &limits,
            supervisor_events: &[],
            hosts: None,
        };
        let top = fields_in_order(&doc);
        assert_eq!(
            top,
            [
                "ok",
                "robots",
                "rate_hz",
                "duration_s",
                "wall_s",
                "connected_s",
                "iceoryx2_prefix",
                "interrupted",
                "invariants",
                "recoveries",
                "accounts",
                "restart",
                "faults",
                "limits",
                "supervisor_events"
            ]
        );
        let acc = fields_in_order(&accounts());
        assert_eq!(acc.len(), 13);
        assert_eq!(
            (acc[0].as_str(), acc[4].as_str(), acc[12].as_str()),
            ("samples_published", "robot_steps", "slowest_look_ms")
        );
        let docs = include_str!("../../../docs/SOAK.md");
        assert!(documented(docs, &top), "docs/SOAK.md does not list soak.json's fields as {top:?}");
        assert!(documented(docs, &acc), "docs/SOAK.md does not list `accounts` as {acc:?}");
        // Each invariant in the check's documented order; limits and recoveries as they always were.
        let check = fields_in_order(&invariants[0]);
        assert_eq!(check, ["name", "measured", "limit", "ok", "detail"]);
        assert!(documented(docs, &check), "docs/SOAK.md does not list an invariant's fields as {check:?}");
        let lim = fields_in_order(&limits);
        assert_eq!((lim.len(), sorted(lim.clone())), (10, lim));
        let rec = fields_in_order(&recoveries[0]);
        assert_eq!((rec.len(), sorted(rec.clone())), (6, rec));
        // The values are the ones given, of their JSON types.
        let v = serde_json::to_value(&doc).unwrap();
        assert_eq!(v["invariants"][0]["measured"], 0.25);
        assert_eq!(v["accounts"]["restarts"], 10);
        assert!(v["recoveries"][0]["recovered_after_s"].is_null());
        assert_eq!(v["limits"]["rss_growth_kb"], 4096);
    }

    #[test]
    fn soak_md_has_the_invariants_as_the_one_table_of_checks() {
        let checks = [
            Check::new("samples-lost-on-live-links", 0u64, 0u64, true, "gaps"),
            Check::new("dead-robot-out-of-graph-s", None::<f64>, 1.0, false, "never left"),
        ];
        assert_eq!(
            check::table(&checks, &INVARIANTS_TABLE),
            "| invariant | measured | limit | verdict |\n|---|---|---|---|\n\
             | samples-lost-on-live-links | 0 | 0 | ok |\n\
             | dead-robot-out-of-graph-s | never | 1.000 | **FAIL** |\n"
        );
    }
}
