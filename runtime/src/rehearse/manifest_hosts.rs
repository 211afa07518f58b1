//! A manifest's hosts: `[[host]]` tables (the robots each host carries, the CPUs its processes
//! are pinned to, the budget of the links into it) and the `[link_budget]` every link is judged
//! by unless its host says otherwise. With two or more hosts the rehearsal runs the swarm across
//! hosts emulated on this machine, as `covey soak --hosts N` does (docs/REHEARSAL.md, "Across
//! hosts").

use super::manifest::{field, Manifest, ManifestError};
use crate::swarm::launcher::LaunchSettings;
use covey_node::hosts::{assign, Assignment};
use covey_node::rt::current_cpus;
use covey_node::scenario::Scenario;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use std::fmt;

/// `[[host]]`: one host of the deployment.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HostEntry {
    /// The robots it carries: a list of ids, or a count (consecutive ids, hosts in order).
    /// Absent on every host: `[swarm] assign` deals them.
    #[serde(default)]
    pub robots: Option<HostRobots>,
    /// The CPUs every process of the host (oracle, discovery, bridge, robots) is pinned to, in
    /// place of `[process.*].cpus`; absent: those.
    #[serde(default)]
    pub cpus: Option<Vec<usize>>,
    /// The budget of the links into this host, key by key over `[link_budget]`.
    #[serde(default)]
    pub link_budget: Option<LinkBudget>,
}

/// A host's `robots`: ids, or how many.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum HostRobots {
    List(Vec<u32>),
    Count(usize),
}

// By hand rather than `#[serde(untagged)]`: an untagged enum reads from a buffered copy of the
// value, so toml's error loses its line and says only "did not match any variant".
impl<'de> Deserialize<'de> for HostRobots {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Robots;
        impl<'de> Visitor<'de> for Robots {
            type Value = HostRobots;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a list of robot ids or a count of robots")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<HostRobots, E> {
                usize::try_from(v)
                    .map(HostRobots::Count)
                    .map_err(|_| E::invalid_value(de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<HostRobots, E> {
                usize::try_from(v)
                    .map(HostRobots::Count)
                    .map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<HostRobots, A::Error> {
                let mut ids = Vec::new();
                while let Some(id) = seq.next_element::<u32>()? {
                    ids.push(id);
                }
                Ok(HostRobots::List(ids))
            }
        }
        d.deserialize_any(Robots)
    }
}

/// A link's budget: what a go needs of every directed link into a host (what that host's
/// bridge received from another host's). Each key optional; the ones given are judged.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkBudget {
    /// p99 of a state's hop over the link (its robot's publish to the receiving bridge's
    /// publish of it), ms.
    #[serde(default)]
    pub latency_p99_ms: Option<f64>,
    /// States lost on the link (by a fault or in transit), % of those that should have come
    /// through.
    #[serde(default)]
    pub loss_pct: Option<f64>,
}

impl LinkBudget {
    /// This budget, its missing keys taken from `default`.
    pub fn over(self, default: LinkBudget) -> LinkBudget {
        LinkBudget {
            latency_p99_ms: self.latency_p99_ms.or(default.latency_p99_ms),
            loss_pct: self.loss_pct.or(default.loss_pct),
        }
    }
}

/// `[swarm] assign`: how robots are dealt to hosts that do not list them.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum AssignRule {
    /// Robot i to host i mod N.
    #[default]
    RoundRobin,
    /// Vertical strips of Q, equal in robots, host 0 the westmost.
    Region,
}

/// The hosts of a checked manifest.
#[derive(Clone, Debug)]
pub struct HostsDeployment {
    /// The rule the run's plan records (the hosts' own lists, or round robin or region).
    pub assignment: Assignment,
    pub hosts: Vec<PlannedHost>,
}

/// One host as it will run.
#[derive(Clone, Debug)]
pub struct PlannedHost {
    pub id: u32,
    /// Its robots, ascending.
    pub robots: Vec<u32>,
    /// The CPUs the manifest pinned it to (`None`: those of `[process.*]`).
    pub cpus: Option<Vec<usize>>,
    /// The budget of the links into it, `[link_budget]` filled in.
    pub link_budget: LinkBudget,
    /// What its processes run with.
    pub launch: LaunchSettings,
}

/// Checks the manifest's hosts; `None` without `[[host]]` (a rehearsal on one machine).
///
/// # Errors
/// One host, more hosts than robots, hosts that give robots in different forms, a robot out of
/// range or on two hosts or on none, a CPU this machine does not allow, a budget out of range,
/// `[link_budget]`, `[swarm] assign` or `[process.bridge]` without hosts.
pub(super) fn check(
    m: &Manifest,
    scenario: &Scenario,
    launch: &LaunchSettings,
) -> Result<Option<HostsDeployment>, ManifestError> {
    if m.host.is_empty() {
        if m.link_budget.is_some() {
            return Err(field("link_budget", "needs [[host]] tables: it budgets the links between hosts"));
        }
        if m.swarm.assign.is_some() {
            return Err(field("swarm.assign", "needs [[host]] tables: it deals the robots to hosts"));
        }
        if m.process.bridge.is_some() {
            return Err(field("process.bridge", "needs [[host]] tables: a bridge joins hosts"));
        }
        return Ok(None);
    }
    let (hosts, robots) = (m.host.len(), scenario.robots());
    if hosts == 1 {
        return Err(field(
            "host",
            "names one host: a rehearsal across hosts needs at least 2 [[host]] tables (without any, it rehearses one machine)",
        ));
    }
    if m.budgets.is_none() {
        return Err(field("host", "needs [budgets]: the hosts run the swarm, which [budgets] judges"));
    }
    if hosts > robots {
        return Err(field(
            "host",
            format!("names {hosts} hosts for {robots} robots: every host needs at least one robot"),
        ));
    }
    let default = m.link_budget.unwrap_or_default();
    check_budget("link_budget", default)?;
    let allowed = current_cpus();
    for (i, h) in m.host.iter().enumerate() {
        if let Some(b) = h.link_budget {
            check_budget(&format!("host[{i}].link_budget"), b)?;
        }
        if let Some(bad) = h.cpus.iter().flatten().find(|c| !allowed.contains(c)) {
            return Err(field(
                format!("host[{i}].cpus"),
                format!("names CPU {bad}, but this machine lets covey use {allowed:?}"),
            ));
        }
    }
    let assignment = assignment(m, robots)?;
    let lists =
        assign(&assignment, hosts, &scenario.initial_positions).map_err(|e| field("host", e.to_string()))?;
    let planned = m
        .host
        .iter()
        .zip(lists)
        .enumerate()
        .map(|(i, (h, robots))| {
            let mut launch = launch.clone();
            if let Some(cpus) = &h.cpus {
                let s = &mut launch.settings;
                for rt in [&mut s.robot, &mut s.oracle, &mut s.discovery, &mut s.bridge] {
                    rt.cpus = cpus.clone();
                }
            }
            PlannedHost {
                id: i as u32,
                robots,
                cpus: h.cpus.clone(),
                link_budget: h.link_budget.unwrap_or_default().over(default),
                launch,
            }
        })
        .collect();
    Ok(Some(HostsDeployment { assignment, hosts: planned }))
}

/// The rule the hosts' `robots` (or `[swarm] assign`) make.
fn assignment(m: &Manifest, robots: usize) -> Result<Assignment, ManifestError> {
    let given: Vec<(usize, &HostRobots)> =
        m.host.iter().enumerate().filter_map(|(i, h)| h.robots.as_ref().map(|r| (i, r))).collect();
    if given.is_empty() {
        return Ok(match m.swarm.assign.unwrap_or_default() {
            AssignRule::RoundRobin => Assignment::RoundRobin,
            AssignRule::Region => Assignment::Region,
        });
    }
    if let Some(i) = m.host.iter().position(|h| h.robots.is_none()) {
        return Err(field(
            format!("host[{i}].robots"),
            "is missing: either every [[host]] gives its robots or none does ([swarm] assign then deals them)",
        ));
    }
    if m.swarm.assign.is_some() {
        return Err(field(
            "swarm.assign",
            "deals robots to hosts, but every [[host]] gives its own: keep one or the other",
        ));
    }
    let mut lists = Vec::with_capacity(given.len());
    let mut next = 0usize;
    let mut owner: Vec<Option<usize>> = vec![None; robots];
    for &(i, r) in &given {
        let key = format!("host[{i}].robots");
        let list: Vec<u32> = match (r, given[0].1) {
            (HostRobots::Count(c), HostRobots::Count(_)) => {
                if *c == 0 {
                    return Err(field(key, "must be at least 1: every host needs a robot"));
                }
                let ids = (next..next + c).map(|r| r as u32).collect();
                next += c;
                ids
            }
            (HostRobots::List(ids), HostRobots::List(_)) => ids.clone(),
            _ => {
                return Err(field(
                    key,
                    "is a count where host[0].robots is a list, or a list where it is a count: give every host a list or every host a count",
                ))
            }
        };
        if list.is_empty() {
            return Err(field(key, "is empty: every host needs at least one robot"));
        }
        for &robot in &list {
            let slot = owner.get_mut(robot as usize).ok_or_else(|| match r {
                HostRobots::Count(_) => field(
                    &key,
                    format!("brings the hosts' counts to {next}, but the swarm has {robots} robots"),
                ),
                HostRobots::List(_) => {
                    field(&key, format!("names robot {robot}, but the swarm has robots 0..{robots}"))
                }
            })?;
            if let Some(first) = slot.replace(i) {
                let whose = if first == i { "this host".to_string() } else { format!("host[{first}]") };
                return Err(field(key, format!("names robot {robot}, which {whose} carries already")));
            }
        }
        lists.push(list);
    }
    if let Some(robot) = owner.iter().position(Option::is_none) {
        let key = match given[0].1 {
            HostRobots::Count(_) => format!("host[{}].robots", given.len() - 1),
            HostRobots::List(_) => "host".to_string(),
        };
        return Err(field(
            key,
            format!(
                "leaves robot {robot} on no host: every robot of 0..{robots} must be on exactly one [[host]]"
            ),
        ));
    }
    Ok(Assignment::Listed(lists))
}

fn check_budget(key: &str, b: LinkBudget) -> Result<(), ManifestError> {
    if let Some(v) = b.latency_p99_ms {
        if !(v.is_finite() && v > 0.0) {
            return Err(field(
                format!("{key}.latency_p99_ms"),
                format!("must be a positive number, got {v}"),
            ));
        }
    }
    if let Some(v) = b.loss_pct {
        if !(0.0..=100.0).contains(&v) {
            return Err(field(
                format!("{key}.loss_pct"),
                format!("must be a percentage in 0..=100, got {v}"),
            ));
        }
    }
    Ok(())
}
