//! What a soak must show, computed from its accounts: each invariant a
//! [`Check`](covey_node::check::Check) with its measured value, its limit and a verdict.

use super::sampler::{ProcSeries, Sampler};
use crate::swarm::processes::ExitRecord;
use crate::swarm::supervisor::SupervisorEvent;
use covey_node::check::Check;
use covey_node::membership::MembershipEvent;
use serde::Serialize;
use std::collections::BTreeSet;

/// The limits of a soak's invariants. The fields are in alphabetical order: soak.json's `limits`
/// has always had them so.
#[derive(Clone, Debug, Serialize)]
pub struct SoakLimits {
    /// Across hosts: a killed bridge's host and the others must have every robot in their graphs
    /// again within this many seconds of the kill (restart delay included).
    pub bridge_recovery_s: f64,
    /// Deadline misses per robot step.
    pub deadline_miss_ratio: f64,
    /// Growth of open descriptors allowed per process after warm-up (median of the last quarter
    /// of its samples minus the median of the first quarter).
    pub fd_growth: u64,
    /// Across hosts: every host's graph must be whole again within this many seconds of a
    /// partition's heal.
    pub heal_s: f64,
    /// A killed robot must be out of the graph within this many seconds.
    pub leave_s: f64,
    /// The oracle / discovery must be serving again within this many seconds of being killed.
    pub recovery_s: f64,
    /// A restarted robot must be back in the graph within this many seconds of its restart.
    pub rejoin_s: f64,
    /// Growth of private resident memory allowed per process after warm-up, kB (as `fd_growth`).
    pub rss_growth_kb: u64,
    /// Growth of descriptors open on the run's files in /dev/shm (as `fd_growth`).
    pub shm_growth: u64,
    /// Seconds after the start whose growth does not count (connecting, first subscriptions).
    pub warmup_s: f64,
}

impl Default for SoakLimits {
    fn default() -> Self {
        SoakLimits {
            warmup_s: 10.0,
            leave_s: 1.0,
            rejoin_s: 15.0,
            recovery_s: 30.0,
            // A robot that gains neighbours (after a fault, its neighbours re-cover the dead
            // robot's cell) opens a subscription: about 6 descriptors and 6 shm files, and up to
            // about 1 MB of resident shared memory. The limits allow four; a leak grows past
            // them over a long run.
            rss_growth_kb: 4096,
            fd_growth: 24,
            shm_growth: 24,
            deadline_miss_ratio: 0.01,
            heal_s: 2.0,
            bridge_recovery_s: 15.0,
        }
    }
}

/// How one fault went, for the report. The fields are in alphabetical order, as soak.json's
/// `recoveries` have always had them.
#[derive(Clone, Debug, Serialize)]
pub struct Recovery {
    /// Seconds since the run's start.
    pub at_s: f64,
    pub fault: String,
    /// Seconds from the fault until the robot was out of the graph (robots killed).
    pub left_after_s: Option<f64>,
    pub process: String,
    /// Seconds from the fault until its restart was ready.
    pub ready_after_s: Option<f64>,
    /// Seconds from the fault until it was back: a robot in the graph again; the oracle answering
    /// (robots' measurements flowing); discovery publishing the whole graph again.
    pub recovered_after_s: Option<f64>,
}

/// Everything the invariants are computed from.
pub struct Evidence<'a> {
    pub start_ns: u64,
    pub robots: usize,
    pub rate_hz: f64,
    pub sampler: &'a Sampler,
    pub supervisor: &'a [SupervisorEvent],
    pub membership: &'a [MembershipEvent],
    pub exits: &'a [ExitRecord],
    /// iceoryx2 resources of the run left after teardown.
    pub leftover: usize,
}

fn secs(e: &Evidence, at_ns: u64) -> f64 {
    at_ns.saturating_sub(e.start_ns) as f64 / 1e9
}

/// Faults and what followed each.
pub fn recoveries(e: &Evidence) -> Vec<Recovery> {
    let mut out = Vec::new();
    for f in e.supervisor.iter().filter(|f| f.kind == "kill" || f.kind == "stop") {
        let after = |kind: &str| {
            e.supervisor
                .iter()
                .find(|s| s.process == f.process && s.kind == kind && s.at_ns >= f.at_ns)
                .map(|s| s.at_ns)
        };
        let ready = after("ready");
        let robot: Option<u32> = f.process.strip_prefix("robot-").and_then(|i| i.parse().ok());
        let (left, recovered) = match robot {
            Some(id) => {
                let left = e
                    .membership
                    .iter()
                    .find(|m| m.robot == id && m.at_ns >= f.at_ns && (m.kind == "left" || m.kind == "silent"))
                    .map(|m| m.at_ns);
                let back_from = ready.or(left).unwrap_or(f.at_ns);
                let joined =
                    e.membership.iter().find(|m| m.robot == id && m.kind == "joined" && m.at_ns >= back_from);
                (left, joined.map(|m| m.at_ns))
            }
            None => (None, ready.and_then(|r| service_back(e, &f.process, r))),
        };
        let rel = |t: Option<u64>| t.map(|t| t.saturating_sub(f.at_ns) as f64 / 1e9);
        out.push(Recovery {
            process: f.process.clone(),
            fault: f.kind.clone(),
            at_s: secs(e, f.at_ns),
            left_after_s: rel(left),
            ready_after_s: rel(ready),
            recovered_after_s: rel(recovered),
        });
    }
    out
}

/// When a restarted service was serving again, at the sampler's resolution: the oracle when the
/// robots' missing measurements stop growing, discovery when its graph holds every running robot.
fn service_back(e: &Evidence, process: &str, ready_ns: u64) -> Option<u64> {
    let ready_s = secs(e, ready_ns);
    let points = &e.sampler.swarm;
    let later = points.windows(2).filter(|w| w[0].t_s >= ready_s);
    for w in later {
        let (a, b) = (&w[0], &w[1]);
        let back = match process {
            "oracle" => {
                let dt = (b.t_s - a.t_s).max(1e-9);
                let rate = (b.measurements_missing.saturating_sub(a.measurements_missing)) as f64 / dt;
                // Fewer than 5% of the robots' steps go without a measurement.
                rate < 0.05 * e.robots as f64 * e.rate_hz
            }
            _ => b.graph_robots + 1 >= b.robots_running && b.graph_robots > 0,
        };
        if back {
            return Some(e.start_ns + (b.t_s * 1e9) as u64);
        }
    }
    None
}

/// [growth of private resident memory (kB), fds, shm files] of one process after warm-up, if it has enough samples.
fn growth(s: &ProcSeries, warmup_s: f64) -> Option<[i64; 3]> {
    // A restarted process has a warm-up of its own.
    let from = match s.points.first() {
        Some(first) if s.incarnation > 0 => first.t_s + warmup_s,
        _ => warmup_s,
    };
    let pts: Vec<_> = s.points.iter().filter(|p| p.t_s >= from).collect();
    if pts.len() < 8 {
        return None;
    }
    let q = pts.len() / 4;
    let median = |v: &mut Vec<u64>| {
        v.sort_unstable();
        v[v.len() / 2] as i64
    };
    let f = |sel: fn(&super::sampler::ProcPoint) -> u64| {
        let mut first: Vec<u64> = pts[..q].iter().map(|p| sel(p)).collect();
        let mut last: Vec<u64> = pts[pts.len() - q..].iter().map(|p| sel(p)).collect();
        median(&mut last) - median(&mut first)
    };
    Some([f(|p| p.private_kb), f(|p| p.fds), f(|p| p.shm_files)])
}

/// Every invariant of a soak.
pub fn check(e: &Evidence, limits: &SoakLimits) -> (Vec<Check>, Vec<Recovery>) {
    let rec = recoveries(e);
    let mut out = Vec::new();
    // Incarnations a fault hit (their receive side was frozen or cut short).
    let faulted: BTreeSet<u32> =
        e.supervisor.iter().filter(|f| f.kind == "kill" || f.kind == "stop").map(|f| f.pid).collect();
    let beats = &e.sampler.robot_beats;
    let lost: u64 =
        beats.iter().filter(|(pid, _)| !faulted.contains(pid)).map(|(_, (_, b))| b.samples_missed).sum();
    let lost_faulted: u64 =
        beats.iter().filter(|(pid, _)| faulted.contains(pid)).map(|(_, (_, b))| b.samples_missed).sum();
    let received: u64 = beats.values().map(|(_, b)| b.samples_received).sum();
    out.push(Check::new(
        "samples-lost-on-live-links",
        lost,
        0u64,
        lost == 0,
        format!(
            "gaps in neighbours' sequence numbers seen by robots no fault hit, of {received} samples received; \
             robots that were frozen or killed saw {lost_faulted} more (their buffers overflowed while they could not run)"
        ),
    ));

    let robot_kills: Vec<&Recovery> =
        rec.iter().filter(|r| r.fault == "kill" && r.process.starts_with("robot-")).collect();
    let discovery_down = |at_s: f64| {
        rec.iter().any(|r| {
            r.process == "discovery"
                && at_s >= r.at_s - 1.0
                && at_s <= r.at_s + r.recovered_after_s.unwrap_or(1e9)
        })
    };
    let measurable: Vec<&&Recovery> = robot_kills.iter().filter(|r| !discovery_down(r.at_s)).collect();
    let worst_leave = measurable.iter().map(|r| r.left_after_s.unwrap_or(f64::INFINITY)).fold(0.0, f64::max);
    out.push(Check::new(
        "dead-robot-out-of-graph-s",
        if worst_leave.is_finite() { Some(worst_leave) } else { None },
        limits.leave_s,
        worst_leave <= limits.leave_s,
        format!(
            "slowest of {} robot kills, from SIGKILL to discovery's `left`; {} kills while discovery was down are not measurable",
            measurable.len(),
            robot_kills.len() - measurable.len()
        ),
    ));
    let restarted: Vec<&&Recovery> = robot_kills.iter().filter(|r| r.ready_after_s.is_some()).collect();
    let not_back = restarted.iter().filter(|r| r.recovered_after_s.is_none()).count();
    let worst_rejoin =
        restarted.iter().filter_map(|r| Some(r.recovered_after_s? - r.ready_after_s?)).fold(0.0, f64::max);
    out.push(Check::new(
        "restarted-robots-not-rejoined",
        not_back,
        0u64,
        not_back == 0,
        format!("{} robots were restarted; each must appear in the graph again", restarted.len()),
    ));
    out.push(Check::new(
        "robot-rejoin-s",
        worst_rejoin,
        limits.rejoin_s,
        worst_rejoin <= limits.rejoin_s,
        "slowest, from the restarted robot being ready to its `joined`",
    ));
    for service in ["oracle", "discovery"] {
        let kills: Vec<&Recovery> =
            rec.iter().filter(|r| r.process == service && r.fault == "kill").collect();
        if kills.is_empty() {
            continue;
        }
        let worst = kills.iter().map(|r| r.recovered_after_s.unwrap_or(f64::INFINITY)).fold(0.0, f64::max);
        out.push(Check::new(
            format!("{service}-recovery-s"),
            if worst.is_finite() { Some(worst) } else { None },
            limits.recovery_s,
            worst <= limits.recovery_s,
            format!(
                "slowest of {} kills, from SIGKILL until {} (sampler resolution)",
                kills.len(),
                if service == "oracle" {
                    "the robots' measurements flow again"
                } else {
                    "the graph holds every running robot again"
                }
            ),
        ));
    }

    let grown: Vec<(String, [i64; 3])> = e
        .sampler
        .processes
        .values()
        .filter_map(|s| Some((format!("{} (pid {})", s.name, s.pid), growth(s, limits.warmup_s)?)))
        .collect();
    let growths = [
        (
            "rss-growth-kb",
            limits.rss_growth_kb,
            "private resident memory (RSS less the pages of shared memory and files it maps: those grow as a process touches more of its peers' segments, and are bounded by them)",
        ),
        ("fd-growth", limits.fd_growth, "open descriptors"),
        ("shm-files-open-growth", limits.shm_growth, "descriptors open on the run's files in /dev/shm"),
    ];
    for (k, (name, limit, what)) in growths.into_iter().enumerate() {
        let worst = grown.iter().filter(|(_, g)| g[k] > 0).max_by_key(|(_, g)| g[k]);
        let measured = worst.map_or(0, |(_, g)| g[k]);
        let detail = format!(
            "largest growth of {what} over {} processes after {} s of warm-up (of the run, and of each restarted process; median of the last quarter of samples minus the first){}",
            grown.len(),
            limits.warmup_s,
            worst.map_or(String::new(), |(who, _)| format!("; worst: {who}"))
        );
        out.push(Check::new(name, measured, limit, measured <= limit as i64, detail));
    }
    out.push(Check::new(
        "shared-memory-left-after-exit",
        e.leftover,
        0u64,
        e.leftover == 0,
        "files and folders of the run's iceoryx2 prefix in /dev/shm after teardown",
    ));

    let steps: u64 = beats.values().map(|(_, b)| b.steps).sum();
    let misses: u64 = beats.values().map(|(_, b)| b.deadline_misses).sum();
    let ratio = if steps > 0 { misses as f64 / steps as f64 } else { 0.0 };
    out.push(Check::new(
        "deadline-miss-ratio",
        ratio,
        limits.deadline_miss_ratio,
        ratio <= limits.deadline_miss_ratio && steps > 0,
        format!("{misses} wake-ups later than one period in {steps} robot steps"),
    ));
    let rejected: u64 = beats.values().map(|(_, b)| b.samples_rejected).sum();
    out.push(Check::new(
        "samples-rejected",
        rejected,
        0u64,
        rejected == 0,
        "samples that failed a receiver's checks",
    ));

    let killed_pids: BTreeSet<u32> =
        e.supervisor.iter().filter(|f| f.kind == "kill").map(|f| f.pid).collect();
    let unexpected: Vec<String> = e
        .exits
        .iter()
        .filter(|x| x.code != Some(0) && !killed_pids.contains(&x.pid))
        .map(|x| match (x.code, x.signal) {
            (_, Some(s)) => format!("{} (pid {}) signal {s}", x.name, x.pid),
            (Some(c), _) => format!("{} (pid {}) status {c}", x.name, x.pid),
            _ => format!("{} (pid {}) still running", x.name, x.pid),
        })
        .collect();
    out.push(Check::new(
        "unexpected-exits",
        unexpected.len(),
        0u64,
        unexpected.is_empty(),
        if unexpected.is_empty() {
            "every process the plan did not kill exited with status 0, and all were reaped".to_string()
        } else {
            unexpected.join(", ")
        },
    ));
    let finished = e
        .exits
        .iter()
        .filter(|x| x.name.starts_with("robot-"))
        .filter(|x| !e.exits.iter().any(|o| o.name == x.name && o.incarnation > x.incarnation))
        .filter(|x| x.code == Some(0))
        .count();
    out.push(Check::new(
        "robots-finished",
        finished,
        e.robots,
        finished == e.robots,
        "robots whose last incarnation ran to the end of the run",
    ));
    (out, rec)
}
