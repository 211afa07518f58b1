//! The invariants of a soak across hosts (`covey soak --hosts N`), computed from every host's
//! accounts on one clock (CLOCK_MONOTONIC; each host's looks are timed from its own start):
//! the graph of every host whole again after a partition heals and after a bridge or discovery
//! is killed; each side of a partition stepping on the graph it can see; samples lost on live
//! links outside the fault windows (those inside are counted apart). The per-host invariants of
//! a one-host soak are computed per host and combined here ([`combine`]).

use super::invariants::SoakLimits;
use super::sampler::Sampler;
use crate::swarm::supervisor::SupervisorEvent;
use covey_node::check::{Check, Figure};
use covey_node::membership::MembershipEvent;
use serde::Serialize;
use std::collections::BTreeSet;

/// How long a loss window lasts after every graph is whole again: a robot sees the gap of an
/// outage at the first sample it takes after it, and its subscription to a restarted bridge's
/// mirrored publisher connects at its next subscription update, after discovery's `joined`.
const WINDOW_TAIL_NS: u64 = 2_000_000_000;

/// One host's accounts, as the cross-host invariants read them.
pub struct HostEvidence<'a> {
    pub host: u32,
    pub robots: &'a [u32],
    pub start_ns: u64,
    pub sampler: &'a Sampler,
    pub supervisor: &'a [SupervisorEvent],
    pub membership: &'a [MembershipEvent],
}

/// A partition as it was carried out (CLOCK_MONOTONIC ns).
#[derive(Clone, Debug)]
pub struct PartitionDone {
    pub host: u32,
    /// The cut began (on loopback: the first bridge's cut; each bridge times it from its own
    /// host's start).
    pub down_ns: u64,
    /// The heal was complete (on loopback: the last bridge's).
    pub up_ns: u64,
    /// The cut held until here (on loopback: the first bridge's heal; with namespaces `up_ns`).
    pub held_until_ns: u64,
    /// Why it could not be carried out (an `ip` error), if so.
    pub failed: Option<String>,
}

/// A time during which links were not live, for the loss accounts.
#[derive(Clone, Debug, Serialize)]
pub struct Window {
    pub cause: String,
    /// Seconds after the first host's start.
    pub from_s: f64,
    pub to_s: f64,
}

/// What the cross-host invariants found besides their checks.
#[derive(Debug, Default)]
pub struct CrossFacts {
    pub windows: Vec<Window>,
    pub lost_inside: u64,
    pub lost_outside: u64,
    /// Per partition: seconds from the heal until every host's graph was whole.
    pub whole_after_heal_s: Vec<Option<f64>>,
}

/// The robots a host's discovery has in its graph at `t_ns`, from its membership events: the
/// first discovery starts with every robot of the run (the swarm starts once all are
/// connected, and it logs changes only); a killed discovery's graph is gone, its successor
/// starts empty and logs each robot it finds as `joined`.
fn members_at(h: &HostEvidence, t_ns: u64, everyone: &BTreeSet<u32>) -> BTreeSet<u32> {
    let kills: Vec<u64> = h
        .supervisor
        .iter()
        .filter(|e| e.process == "discovery" && e.kind == "kill" && e.at_ns <= t_ns)
        .map(|e| e.at_ns)
        .collect();
    let from = kills.last().copied().unwrap_or(0);
    let mut set = if kills.is_empty() { everyone.clone() } else { BTreeSet::new() };
    for m in h.membership.iter().filter(|m| m.at_ns >= from && m.at_ns <= t_ns) {
        if m.kind == "joined" {
            set.insert(m.robot);
        } else {
            set.remove(&m.robot);
        }
    }
    set
}

/// The first time at or after `from_ns` at which every host in `hosts` has every robot of
/// `expected` in its graph.
fn whole_at(all: &[HostEvidence], hosts: &[u32], expected: &BTreeSet<u32>, from_ns: u64) -> Option<u64> {
    let everyone: BTreeSet<u32> = all.iter().flat_map(|h| h.robots.iter().copied()).collect();
    let mut times: Vec<u64> = vec![from_ns];
    for h in all.iter().filter(|h| hosts.contains(&h.host)) {
        times.extend(h.membership.iter().map(|m| m.at_ns).filter(|&t| t > from_ns));
    }
    times.sort_unstable();
    times.dedup();
    times.into_iter().find(|&t| {
        all.iter()
            .filter(|h| hosts.contains(&h.host))
            .all(|h| expected.is_subset(&members_at(h, t, &everyone)))
    })
}

fn host_events<'a>(
    all: &'a [HostEvidence<'a>],
    process: &'a str,
    kind: &'a str,
) -> impl Iterator<Item = (u32, &'a SupervisorEvent)> + 'a {
    all.iter().flat_map(move |h| {
        h.supervisor.iter().filter(move |e| e.process == process && e.kind == kind).map(move |e| (h.host, e))
    })
}

/// The cross-host invariants.
pub fn check(
    all: &[HostEvidence],
    partitions: &[PartitionDone],
    rate_hz: f64,
    limits: &SoakLimits,
) -> (Vec<Check>, CrossFacts) {
    let mut out = Vec::new();
    let mut facts = CrossFacts::default();
    let t0 = all.iter().map(|h| h.start_ns).min().unwrap_or(0);
    let rel = |ns: u64| ns.saturating_sub(t0) as f64 / 1e9;
    let every_host: Vec<u32> = all.iter().map(|h| h.host).collect();
    // Robots a fault of the plan hit are not expected back in every graph at a given moment.
    let robot_faulted: BTreeSet<u32> = all
        .iter()
        .flat_map(|h| h.supervisor.iter())
        .filter(|e| e.kind == "kill" || e.kind == "stop")
        .filter_map(|e| e.process.strip_prefix("robot-")?.parse().ok())
        .collect();
    let everyone: BTreeSet<u32> = all.iter().flat_map(|h| h.robots.iter().copied()).collect();
    let expected: BTreeSet<u32> = everyone.iter().copied().filter(|r| !robot_faulted.contains(r)).collect();
    let end_ns = all
        .iter()
        .flat_map(|h| h.sampler.swarm.last().map(|p| h.start_ns + (p.t_s * 1e9) as u64))
        .max()
        .unwrap_or(t0);

    // Partitions: each side's graph at the end of the cut, the heal, the steps meanwhile.
    let mut wrong_graphs = Vec::new();
    let mut worst_heal: Option<f64> = Some(0.0);
    let mut stalled = Vec::new();
    for p in partitions {
        if let Some(why) = &p.failed {
            wrong_graphs.push(format!("the partition of host {} was not carried out: {why}", p.host));
            worst_heal = None;
            continue;
        }
        let cut: BTreeSet<u32> =
            all.iter().filter(|h| h.host == p.host).flat_map(|h| h.robots.iter().copied()).collect();
        let before_heal = p.held_until_ns.saturating_sub(1_000_000);
        for h in all {
            let side: BTreeSet<u32> =
                expected.iter().copied().filter(|r| cut.contains(r) == (h.host == p.host)).collect();
            let seen: BTreeSet<u32> =
                members_at(h, before_heal, &everyone).intersection(&expected).copied().collect();
            if seen != side {
                wrong_graphs.push(format!(
                    "host {}: {} robots in its graph at the end of the cut, {} on its side",
                    h.host,
                    seen.len(),
                    side.len()
                ));
            }
        }
        let whole = whole_at(all, &every_host, &expected, p.up_ns);
        let after = whole.map(|t| (t - p.up_ns) as f64 / 1e9);
        facts.whole_after_heal_s.push(after);
        worst_heal = match (worst_heal, after) {
            (Some(w), Some(a)) => Some(w.max(a)),
            _ => None,
        };
        let to_ns = whole.unwrap_or(p.up_ns + (limits.heal_s * 1e9) as u64) + WINDOW_TAIL_NS;
        facts.windows.push(Window {
            cause: format!("partition of host {}", p.host),
            from_s: rel(p.down_ns),
            to_s: rel(to_ns),
        });
        for h in all {
            for (pid, series) in &h.sampler.robot_series {
                let at = |ns: u64| ns.saturating_sub(h.start_ns) as f64 / 1e9;
                let before = series.iter().rev().find(|s| s.0 <= at(p.down_ns));
                let after = series.iter().find(|s| s.0 >= at(p.up_ns));
                if let (Some(b), Some(a)) = (before, after) {
                    let periods = (a.0 - b.0) * rate_hz;
                    if ((a.1 - b.1) as f64) < 0.8 * periods {
                        stalled.push(format!(
                            "pid {pid} on host {}: {} steps in {periods:.0} periods",
                            h.host,
                            a.1 - b.1
                        ));
                    }
                }
            }
        }
    }
    if !partitions.is_empty() {
        out.push(Check::new(
            "partition-graphs-wrong",
            wrong_graphs.len(),
            0u64,
            wrong_graphs.is_empty(),
            if wrong_graphs.is_empty() {
                "at the end of each cut, every host's graph held exactly the robots on its side (membership events)".to_string()
            } else {
                wrong_graphs.join("; ")
            },
        ));
        out.push(Check::new(
            "robots-stalled-in-partition",
            stalled.len(),
            0u64,
            stalled.is_empty(),
            if stalled.is_empty() {
                "every robot on each side stepped through the cut (at least 80% of its periods, from its beats)".to_string()
            } else {
                stalled.join("; ")
            },
        ));
        out.push(Check::new(
            "graph-whole-after-heal-s",
            worst_heal,
            limits.heal_s,
            worst_heal.is_some_and(|w| w <= limits.heal_s),
            format!(
                "from the link up until every host's discovery had every robot of the run again ({} robots; its `joined` events)",
                expected.len()
            ),
        ));
    }

    // A bridge killed: its host loses the mirrored robots and the others lose its robots until
    // the restarted bridge speaks again.
    let mut bridge_worst: Option<f64> = Some(0.0);
    let mut bridge_kills = 0;
    for h in all {
        let name = format!("bridge-{}", h.host);
        for k in h.supervisor.iter().filter(|e| e.process == name && e.kind == "kill") {
            bridge_kills += 1;
            let ready =
                h.supervisor.iter().find(|e| e.process == name && e.kind == "ready" && e.at_ns >= k.at_ns);
            let whole = ready.and_then(|r| whole_at(all, &every_host, &expected, r.at_ns));
            let took = whole.map(|t| (t - k.at_ns) as f64 / 1e9);
            bridge_worst = match (bridge_worst, took) {
                (Some(w), Some(t)) => Some(w.max(t)),
                _ => None,
            };
            facts.windows.push(Window {
                cause: format!("bridge of host {} killed", h.host),
                from_s: rel(k.at_ns),
                to_s: rel(whole.map_or(end_ns, |t| t + WINDOW_TAIL_NS)),
            });
        }
    }
    if bridge_kills > 0 {
        out.push(Check::new(
            "bridge-recovery-s",
            bridge_worst,
            limits.bridge_recovery_s,
            bridge_worst.is_some_and(|w| w <= limits.bridge_recovery_s),
            format!(
                "slowest of {bridge_kills} bridge kills, from SIGKILL until every host's graph had every robot again (restart delay included)"
            ),
        ));
    }
    let mut disc_worst: Option<f64> = Some(0.0);
    let mut disc_kills = 0;
    for (host, k) in host_events(all, "discovery", "kill") {
        disc_kills += 1;
        let whole = whole_at(all, &[host], &expected, k.at_ns + 1);
        let took = whole.map(|t| (t - k.at_ns) as f64 / 1e9);
        disc_worst = match (disc_worst, took) {
            (Some(w), Some(t)) => Some(w.max(t)),
            _ => None,
        };
    }
    if disc_kills > 0 {
        out.push(Check::new(
            "host-discovery-recovery-s",
            disc_worst,
            limits.recovery_s,
            disc_worst.is_some_and(|w| w <= limits.recovery_s),
            format!(
                "slowest of {disc_kills} discovery kills, from SIGKILL until that host's restarted discovery had every robot of the run (local and mirrored) in its graph"
            ),
        ));
    }

    // Gaps in neighbours' sequence numbers, by when a look saw them: inside a window (a cut
    // link, a dead bridge: the first sample after it shows the gap) or outside.
    let faulted_pids: BTreeSet<u32> = all
        .iter()
        .flat_map(|h| h.supervisor.iter())
        .filter(|e| e.kind == "kill" || e.kind == "stop")
        .map(|e| e.pid)
        .collect();
    let (mut inside, mut outside, mut received) = (0u64, 0u64, 0u64);
    let mut faulted_lost = 0u64;
    let mut where_outside: Vec<String> = Vec::new();
    for h in all {
        received += h.sampler.robot_beats.values().map(|(_, b)| b.samples_received).sum::<u64>();
        for (pid, series) in &h.sampler.robot_series {
            if faulted_pids.contains(pid) {
                faulted_lost += series.last().map_or(0, |s| s.2);
                continue;
            }
            let mut prev = (0.0, 0u64);
            for &(t, _, missed) in series {
                let gap = missed.saturating_sub(prev.1);
                if gap > 0 {
                    let (a, b) = (h.start_ns as f64 / 1e9 + prev.0, h.start_ns as f64 / 1e9 + t);
                    let t0s = t0 as f64 / 1e9;
                    let hit = facts.windows.iter().any(|w| a - t0s <= w.to_s && b - t0s >= w.from_s);
                    if hit {
                        inside += gap;
                    } else {
                        outside += gap;
                        where_outside.push(format!(
                            "{gap} by pid {pid} (host {}) between {:.1} and {:.1} s",
                            h.host,
                            a - t0s,
                            b - t0s
                        ));
                    }
                }
                prev = (t, missed);
            }
        }
    }
    facts.lost_inside = inside;
    facts.lost_outside = outside;
    out.push(Check::new(
        "samples-lost-on-live-links",
        outside,
        0u64,
        outside == 0,
        format!(
            "gaps in neighbours' sequence numbers seen by robots no fault hit outside the fault windows, of {received} samples received; \
             {inside} more inside the windows (a cut link or a dead bridge, until every graph was whole again and 2 s more; \
             at the sampler's resolution) and {faulted_lost} by robots a fault hit, counted apart{}",
            if where_outside.is_empty() {
                String::new()
            } else {
                format!("; outside: {}", where_outside.iter().take(6).cloned().collect::<Vec<_>>().join(", "))
            }
        ),
    ));
    (out, facts)
}

/// The per-host invariants of every host as one list: a check holds if it holds on every host;
/// its figure is the worst host's (a failing host's first), `robots-finished` the sum.
pub fn combine(per_host: &[(u32, Vec<Check>)]) -> Vec<Check> {
    let mut names: Vec<String> = Vec::new();
    for (_, checks) in per_host {
        for c in checks {
            if !names.contains(&c.name) {
                names.push(c.name.clone());
            }
        }
    }
    let value = |f: &Figure| f.as_f64().unwrap_or(f64::INFINITY);
    names
        .into_iter()
        .map(|name| {
            let found: Vec<(u32, &Check)> = per_host
                .iter()
                .filter_map(|(h, cs)| cs.iter().find(|c| c.name == name).map(|c| (*h, c)))
                .collect();
            let ok = found.iter().all(|(_, c)| c.ok);
            let detail =
                found.iter().map(|(h, c)| format!("host {h}: {}", c.detail)).collect::<Vec<_>>().join(" | ");
            if name == "robots-finished" {
                let sum =
                    |f: fn(&Check) -> &Figure| found.iter().filter_map(|(_, c)| f(c).as_u64()).sum::<u64>();
                return Check::new(name, sum(|c| &c.measured), sum(|c| &c.limit), ok, detail);
            }
            let worst = found
                .iter()
                .find(|(_, c)| !c.ok)
                .or_else(|| found.iter().max_by(|a, b| value(&a.1.measured).total_cmp(&value(&b.1.measured))))
                .map(|(_, c)| *c)
                .expect("a name comes from some host");
            Check { name, measured: worst.measured.clone(), limit: worst.limit.clone(), ok, detail }
        })
        .collect()
}
