//! The rehearsal across hosts (`[[host]]`): the soak across emulated hosts with each host's
//! settings, a check of every directed link against its host's link budget, and the hosts' part
//! of rehearsal.json and rehearsal.md.
//!
//! A link i -> h is what host h's bridge received from host i's (the links' report,
//! `crate::hosts::links`, in the merged summary.json): its latency is the hop of a state, its
//! robot's publish on host i to host h's bridge publishing it into h's domain (the emulated hosts
//! share one clock), and its loss the states lost by a fault or in transit over those that
//! should have come through. Both are judged against the budget of the receiving host.

use super::manifest_hosts::{HostsDeployment, LinkBudget};
use super::report::applied;
use super::Deployment;
use crate::hosts::host_dir;
use crate::hosts::links::{self, LinkRow, LinksReport};
use crate::soak::{HostsOptions, SoakOutcome};
use covey_node::check::Check;
use covey_node::counters::ProcessCounters;
use covey_node::hosts::Network;
use covey_node::rt::{RtApplied, RtSettings};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The soak across hosts of `h`: no faults across hosts (the manifest's own faults go to the
/// host that runs the robot, the oracle's and discovery's to the last host).
pub(super) fn soak_options(h: &HostsDeployment) -> HostsOptions {
    HostsOptions {
        hosts: h.hosts.len(),
        assignment: h.assignment.clone(),
        loopback: false,
        service_host: h.hosts.len() as u32 - 1,
        kill_bridges: Vec::new(),
        partitions: Vec::new(),
        launch: h.hosts.iter().map(|x| x.launch.clone()).collect(),
        bridge_args: Vec::new(),
        certificates: None,
    }
}

/// The machine's probes: on every CPU some host's robots use (all of them if one host's robots
/// may run anywhere), at the robots' priority.
pub(super) fn probe_settings(d: &Deployment) -> RtSettings {
    let robots = d.launch.settings.robot.clone();
    let Some(h) = &d.hosts else { return robots };
    let per_host: Vec<&Vec<usize>> = h.hosts.iter().map(|x| &x.launch.settings.robot.cpus).collect();
    let mut cpus: Vec<usize> = if per_host.iter().any(|c| c.is_empty()) {
        Vec::new()
    } else {
        per_host.into_iter().flatten().copied().collect()
    };
    cpus.sort_unstable();
    cpus.dedup();
    RtSettings { cpus, ..robots }
}

/// Every host's oracle and discovery counters, from the hosts' folders (the merge copies only
/// the robots'); empty for a run on one host.
pub(super) fn service_counters(o: &SoakOutcome) -> Vec<ProcessCounters> {
    let Some(h) = &o.hosts else { return Vec::new() };
    let out = &o.run.report.out;
    let read = |path: std::path::PathBuf| {
        let text = std::fs::read_to_string(path).ok()?;
        serde_json::from_str::<ProcessCounters>(&text).ok()
    };
    h.plan
        .hosts
        .iter()
        .flat_map(|x| {
            ["oracle", "discovery"].map(|r| host_dir(out, x.id).join("processes").join(format!("{r}.json")))
        })
        .filter_map(read)
        .collect()
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// Every directed link's checks against its receiving host's budget, from the links' report
/// in `out`'s summary.json. A link the report lacks (a bridge that wrote no counters) or that
/// delivered nothing is not measured, and fails.
pub(super) fn link_checks(h: &HostsDeployment, out: &Path) -> Vec<Check> {
    checks_of(h, &links::load(out).unwrap_or_default())
}

/// The link checks of `report`.
pub(super) fn checks_of(h: &HostsDeployment, report: &LinksReport) -> Vec<Check> {
    let mut checks = Vec::new();
    for to in &h.hosts {
        for from in h.hosts.iter().filter(|x| x.id != to.id) {
            let row = report.links.iter().find(|l| l.from == from.id && l.to == to.id);
            checks.extend(judge(from.id, to.id, to.link_budget, row));
        }
    }
    checks
}

fn judge(from: u32, to: u32, budget: LinkBudget, row: Option<&LinkRow>) -> Vec<Check> {
    let name = |what: &str| format!("link-{from}->{to}-{what}");
    let missing = format!("host {to}'s bridge reported nothing from host {from}");
    let mut out = Vec::new();
    if let Some(limit) = budget.latency_p99_ms {
        let hop = row.map(|r| &r.hop_age).filter(|a| a.count > 0);
        let v = hop.map(|a| ms(a.p99_ns));
        let detail = match hop {
            Some(a) => format!(
                "a state's hop from its robot's publish on host {from} to host {to}'s bridge publishing it: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} states",
                ms(a.p50_ns),
                ms(a.p99_ns),
                ms(a.max_ns),
                a.count
            ),
            None => missing.clone(),
        };
        out.push(Check::new(name("latency-p99-ms"), v, limit, v.is_some_and(|v| v <= limit), detail));
    }
    if let Some(limit) = budget.loss_pct {
        let through = row.map(|r| r.delivered + r.lost_fault + r.lost_in_transit).filter(|&t| t > 0);
        let v = row.filter(|_| through.is_some()).map(|r| 100.0 * r.loss_ratio);
        let detail = match row.zip(through) {
            Some((r, _)) => format!(
                "lost by a fault ({}) or in transit ({}) of the states host {from} sent that should have reached host {to}; {} delivered, {} superseded, {} unaccounted (sent before host {to}'s bridge heard host {from} or after it stopped)",
                r.lost_fault, r.lost_in_transit, r.delivered, r.superseded, r.unaccounted
            ),
            None => missing.clone(),
        };
        out.push(Check::new(name("loss-pct"), v, limit, v.is_some_and(|v| v <= limit), detail));
    }
    out
}

/// The hosts in rehearsal.json (`hosts`); fields in alphabetical order like the file's.
#[derive(Debug, Serialize)]
pub struct HostsJson {
    pub hosts: Vec<HostJson>,
    /// `namespaces` or `loopback` (`None`: the swarm did not start).
    pub network: Option<Network>,
    /// Why the hosts are on loopback ports, not in network namespaces.
    pub why_loopback: Option<String>,
}

/// One host in rehearsal.json.
#[derive(Debug, Serialize)]
pub struct HostJson {
    /// The CPUs the manifest pinned its processes to (`None`: `[process.*]`'s).
    pub cpus: Option<Vec<usize>>,
    pub host: u32,
    /// The budget of the links into it.
    pub link_budget: LinkBudget,
    pub robots: Vec<u32>,
    /// What took effect in its bridge (`bridge-<h>`), `discovery`, `oracle` and first robot
    /// (`robot-<id>`), read back from their counters (`None`: the process wrote none).
    pub settings_applied: BTreeMap<String, Option<RtApplied>>,
}

/// The hosts' part of rehearsal.json, from the rehearsal's outputs in `out`.
pub(super) fn document(d: &Deployment, o: Option<&SoakOutcome>, out: &Path) -> Option<HostsJson> {
    let h = d.hosts.as_ref()?;
    let ran = o.and_then(|o| o.hosts.as_ref());
    let hosts = h
        .hosts
        .iter()
        .map(|x| {
            let dir = host_dir(out, x.id);
            let first = x.robots.first().copied().unwrap_or(0);
            HostJson {
                cpus: x.cpus.clone(),
                host: x.id,
                link_budget: x.link_budget,
                robots: x.robots.clone(),
                settings_applied: [
                    format!("bridge-{}", x.id),
                    "discovery".to_string(),
                    "oracle".into(),
                    format!("robot-{first}"),
                ]
                .into_iter()
                .map(|role| {
                    let a = applied(&dir, &role);
                    (role, a)
                })
                .collect(),
            }
        })
        .collect();
    Some(HostsJson {
        hosts,
        network: ran.map(|r| r.network),
        why_loopback: ran.and_then(|r| r.why_loopback.clone()),
    })
}

/// The network line of rehearsal.md.
pub(super) fn network_line(doc: &HostsJson) -> String {
    let n = doc.hosts.len();
    match (doc.network, &doc.why_loopback) {
        (Some(Network::Namespaces), _) => format!(
            "{n} hosts emulated on this machine, each its own network namespace, joined by veth pairs (every byte between hosts through the kernel's network stack)."
        ),
        (Some(_), why) => format!(
            "{n} hosts emulated on this machine on loopback ports, not in network namespaces: {}.",
            why.as_deref().unwrap_or("namespaces not available")
        ),
        (None, _) => format!("{n} hosts; the swarm did not start."),
    }
}

/// The hosts' section of rehearsal.md.
pub(super) fn markdown(md: &mut String, doc: &HostsJson) {
    let _ = writeln!(md, "\n## Hosts\n\n{}\n", network_line(doc));
    let _ = writeln!(
        md,
        "| host | robots | cpus | links into it: latency p99 ms, loss % | robot's and bridge's settings read back |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| v.to_string());
    for x in &doc.hosts {
        let read_back =
            |prefix: &str| match x.settings_applied.iter().find(|(role, _)| role.starts_with(prefix)) {
                Some((role, Some(a))) => format!(
                    "{role}: {}, cpus {:?}{}",
                    a.scheduler,
                    a.cpus,
                    if a.memory_locked { ", memory locked" } else { "" }
                ),
                Some((role, None)) => format!("{role}: not measured"),
                None => "not measured".to_string(),
            };
        let took = format!("{}; {}", read_back("robot-"), read_back("bridge-"));
        let _ = writeln!(
            md,
            "| {} | {:?} | {} | {}, {} | {took} |",
            x.host,
            x.robots,
            x.cpus.as_ref().map_or("[process.*]".to_string(), |c| format!("{c:?}")),
            show(x.link_budget.latency_p99_ms),
            show(x.link_budget.loss_pct),
        );
    }
    let _ = writeln!(md, "\nEvery link's counts: [links.md](links.md).");
}
