//! Across hosts: which host runs which robots, and how the hosts reach each other.
//!
//! A run spread over hosts has one [`HostPlan`], written into every host's `run.json`
//! ([`crate::RunSpec::hosts`], with [`crate::RunSpec::host`] naming the host the file is for).
//! Each host runs its own oracle, its own discovery, its own bridge and the robots the plan gives
//! it, under its own iceoryx2 prefix (so no shared memory crosses hosts); the bridges carry the
//! robots' states between hosts over Zenoh, listening on [`Host::listen`] and connecting to
//! [`Host::connect`].
//!
//! The assignment rule ([`assign`], a pure function):
//! - `round-robin` (default): robot i goes to host i mod N;
//! - `region`: vertical strips of Q. The robots are ordered by their initial x (ties by id) and
//!   cut into N runs of consecutive robots, host 0 the westmost; the strips' borders sit where
//!   they give each host floor(n/N) or ceil(n/N) robots (the first n mod N hosts one more), so no
//!   host is empty and neighbours in space mostly share a host;
//! - `listed`: the robots of each host given by hand (every robot exactly once).

use crate::transport::{RunPrefix, PREFIX_STEM};
use covey_core::Point;
use serde::{Deserialize, Serialize};

/// The Zenoh port every host listens on inside its own network namespace.
pub const NAMESPACE_PORT: u16 = 7447;

/// How robots are given to hosts.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "rule", content = "robots")]
pub enum Assignment {
    /// Robot i to host i mod N.
    #[default]
    RoundRobin,
    /// Vertical strips of Q, equal in robots (see the module docs).
    Region,
    /// Host h runs the robots of entry h.
    Listed(Vec<Vec<u32>>),
}

/// Why robots cannot be assigned, or a plan is not valid.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HostsError {
    #[error("a run needs at least one host")]
    NoHosts,
    #[error("{hosts} hosts for {robots} robots: every host needs at least one robot")]
    TooManyHosts { hosts: usize, robots: usize },
    #[error("the listed assignment names {listed} hosts, the run has {hosts}")]
    ListedHosts { listed: usize, hosts: usize },
    #[error("robot {robot} is assigned to no host")]
    Unassigned { robot: u32 },
    #[error("robot {robot} is assigned to more than one host")]
    Twice { robot: u32 },
    #[error("robot {robot} is assigned, but the run has only {robots} robots")]
    Unknown { robot: u32, robots: usize },
    #[error("host {host} has no robots")]
    Empty { host: u32 },
    #[error("host {host} is not in the plan (it has {hosts} hosts)")]
    NoSuchHost { host: u32, hosts: usize },
    #[error("the robots of host {host} are not listed in ascending order")]
    Unsorted { host: u32 },
    #[error("host {host} has id {id}: hosts are numbered 0..N in order")]
    BadId { host: usize, id: u32 },
}

/// The robots of each host (index: host id), each list ascending, by `rule`. `initial` are the
/// robots' initial positions (its length is the number of robots).
///
/// # Errors
/// No hosts, more hosts than robots, or a listed assignment that does not give every robot of
/// the run to exactly one host.
pub fn assign(rule: &Assignment, hosts: usize, initial: &[Point]) -> Result<Vec<Vec<u32>>, HostsError> {
    let n = initial.len();
    if hosts == 0 {
        return Err(HostsError::NoHosts);
    }
    if hosts > n {
        return Err(HostsError::TooManyHosts { hosts, robots: n });
    }
    let mut out = vec![Vec::new(); hosts];
    match rule {
        Assignment::RoundRobin => {
            for i in 0..n {
                out[i % hosts].push(i as u32);
            }
        }
        Assignment::Region => {
            let mut by_x: Vec<u32> = (0..n as u32).collect();
            by_x.sort_by(|&a, &b| initial[a as usize].x.total_cmp(&initial[b as usize].x).then(a.cmp(&b)));
            let (base, extra) = (n / hosts, n % hosts);
            let mut next = by_x.into_iter();
            for (h, robots) in out.iter_mut().enumerate() {
                robots.extend(next.by_ref().take(base + usize::from(h < extra)));
                robots.sort_unstable();
            }
        }
        Assignment::Listed(lists) => {
            if lists.len() != hosts {
                return Err(HostsError::ListedHosts { listed: lists.len(), hosts });
            }
            for (h, list) in lists.iter().enumerate() {
                out[h] = list.clone();
                out[h].sort_unstable();
            }
            check_partition(&out, n)?;
        }
    }
    Ok(out)
}

/// Every robot of `0..robots` on exactly one host, and no host empty.
fn check_partition(lists: &[Vec<u32>], robots: usize) -> Result<(), HostsError> {
    let mut owner = vec![None; robots];
    for (h, list) in lists.iter().enumerate() {
        if list.is_empty() {
            return Err(HostsError::Empty { host: h as u32 });
        }
        for &r in list {
            let slot = owner.get_mut(r as usize).ok_or(HostsError::Unknown { robot: r, robots })?;
            if slot.replace(h).is_some() {
                return Err(HostsError::Twice { robot: r });
            }
        }
    }
    match owner.iter().position(Option::is_none) {
        Some(r) => Err(HostsError::Unassigned { robot: r as u32 }),
        None => Ok(()),
    }
}

/// How the hosts of a run are joined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Network {
    /// Emulated on one machine: each host its own Linux network namespace, every pair of hosts
    /// joined by its own veth pair (so a link can be set down on its own).
    Namespaces,
    /// Emulated on one machine without namespaces: each host on its own loopback port.
    Loopback,
    /// Real machines: the endpoints were given by hand (`covey host`).
    Machines,
}

/// One host of a run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Host {
    /// 0..N, its index in [`HostPlan::hosts`].
    pub id: u32,
    /// The robots it runs and speaks for (ascending): the only ones whose states its bridge may
    /// publish.
    pub robots: Vec<u32>,
    /// Zenoh endpoints its bridge listens on (`tcp/10.77.0.1:7447`).
    pub listen: Vec<String>,
    /// Zenoh endpoints of other hosts its bridge connects to (each pair of hosts is joined once:
    /// the lower id connects to the higher).
    pub connect: Vec<String>,
    /// Its iceoryx2 prefix (its own root folder under /dev/shm).
    pub prefix: String,
    /// The network namespace it runs in ([`Network::Namespaces`] only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub netns: Option<String>,
}

/// The hosts of a run: who runs which robots and how they reach each other.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostPlan {
    pub network: Network,
    /// The rule the robots were assigned by (kept for the record).
    pub assignment: Assignment,
    pub hosts: Vec<Host>,
}

impl HostPlan {
    /// Host `id`.
    ///
    /// # Errors
    /// The plan has no such host.
    pub fn host(&self, id: u32) -> Result<&Host, HostsError> {
        self.hosts.get(id as usize).ok_or(HostsError::NoSuchHost { host: id, hosts: self.hosts.len() })
    }

    /// The host that runs `robot` (None: no host does).
    pub fn owner(&self, robot: u32) -> Option<u32> {
        self.hosts.iter().find(|h| h.robots.binary_search(&robot).is_ok()).map(|h| h.id)
    }

    /// A plan read from a file is what a planner would have written: hosts numbered in order,
    /// each robot of `0..robots` on exactly one host.
    ///
    /// # Errors
    /// The first thing that is wrong.
    pub fn validate(&self, robots: usize) -> Result<(), HostsError> {
        if self.hosts.is_empty() {
            return Err(HostsError::NoHosts);
        }
        for (i, h) in self.hosts.iter().enumerate() {
            if h.id as usize != i {
                return Err(HostsError::BadId { host: i, id: h.id });
            }
        }
        if let Some(h) = self.hosts.iter().find(|h| h.robots.windows(2).any(|w| w[0] >= w[1])) {
            return Err(HostsError::Unsorted { host: h.id });
        }
        let lists: Vec<Vec<u32>> = self.hosts.iter().map(|h| h.robots.clone()).collect();
        check_partition(&lists, robots)
    }

    /// The plan of `hosts` emulated hosts on this machine (the robots by `rule`), each with its
    /// own prefix made from `stem` (a prefix of this launcher: `cvy<pid>x<nonce>`).
    ///
    /// Namespaces: the link between hosts i < j is its own veth pair with the /30 subnet
    /// 10.77.L.0 (L the pair's index), i at .1 and j at .2; each host listens on its link
    /// addresses at [`NAMESPACE_PORT`]. Loopback: host h listens on 127.0.0.1 at `ports[h]`.
    ///
    /// # Errors
    /// The robots cannot be assigned by `rule`.
    pub fn emulated(
        network: Network,
        rule: &Assignment,
        hosts: usize,
        initial: &[Point],
        stem: &str,
        ports: &[u16],
    ) -> Result<HostPlan, HostsError> {
        let lists = assign(rule, hosts, initial)?;
        let mut plan = HostPlan { network, assignment: rule.clone(), hosts: Vec::with_capacity(hosts) };
        for (h, robots) in lists.into_iter().enumerate() {
            plan.hosts.push(Host {
                id: h as u32,
                robots,
                listen: Vec::new(),
                connect: Vec::new(),
                prefix: format!("{stem}h{h}_"),
                netns: (network == Network::Namespaces).then(|| format!("{stem}h{h}")),
            });
        }
        for link in links(hosts) {
            let (lo, hi) = (link.lo as usize, link.hi as usize);
            let (at_lo, at_hi) = match network {
                Network::Namespaces => {
                    let (a, b) = link.addresses();
                    (format!("tcp/{a}:{NAMESPACE_PORT}"), format!("tcp/{b}:{NAMESPACE_PORT}"))
                }
                _ => (format!("tcp/127.0.0.1:{}", ports[lo]), format!("tcp/127.0.0.1:{}", ports[hi])),
            };
            if network == Network::Namespaces || !plan.hosts[lo].listen.contains(&at_lo) {
                plan.hosts[lo].listen.push(at_lo);
            }
            if network == Network::Namespaces || !plan.hosts[hi].listen.contains(&at_hi) {
                plan.hosts[hi].listen.push(at_hi.clone());
            }
            plan.hosts[lo].connect.push(at_hi);
        }
        if hosts == 1 && network == Network::Loopback {
            plan.hosts[0].listen.push(format!("tcp/127.0.0.1:{}", ports[0]));
        }
        Ok(plan)
    }

    /// Every host's prefix, parsed.
    ///
    /// # Errors
    /// A prefix that is not a covey prefix (a tampered file).
    pub fn prefixes(&self) -> Result<Vec<RunPrefix>, String> {
        self.hosts.iter().map(|h| RunPrefix::parse(&h.prefix)).collect()
    }
}

/// The link between two emulated hosts (`lo` < `hi`); `index` numbers the links in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Link {
    pub index: u32,
    pub lo: u32,
    pub hi: u32,
}

impl Link {
    /// The addresses of `lo` and `hi` on this link (a /30 of 10.77.0.0/16).
    pub fn addresses(self) -> (String, String) {
        let (a, b) = (self.index / 64, (self.index % 64) * 4);
        (format!("10.77.{a}.{}", b + 1), format!("10.77.{a}.{}", b + 2))
    }

    /// The interface's name at `lo` (it names the other end: `h<hi>`), and at `hi` (`h<lo>`).
    pub fn interfaces(self) -> (String, String) {
        (format!("h{}", self.hi), format!("h{}", self.lo))
    }
}

/// Every pair of `hosts` hosts, in order (0-1, 0-2, ..., 1-2, ...).
pub fn links(hosts: usize) -> Vec<Link> {
    let mut out = Vec::new();
    for lo in 0..hosts as u32 {
        for hi in lo + 1..hosts as u32 {
            out.push(Link { index: out.len() as u32, lo, hi });
        }
    }
    out
}

/// The launcher pid a covey namespace or prefix name carries (`cvy<pid>x...`): a stale one
/// (its launcher dead) is swept at the next start.
pub fn launcher_pid_of(name: &str) -> Option<u32> {
    let rest = name.strip_prefix(PREFIX_STEM)?;
    let (pid, _) = rest.split_once('x')?;
    pid.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(xs: &[f64]) -> Vec<Point> {
        xs.iter().map(|&x| Point { x, y: 0.5 }).collect()
    }

    #[test]
    fn round_robin_deals_the_robots_in_turn() {
        let a = assign(&Assignment::RoundRobin, 3, &pts(&[0.0; 8])).unwrap();
        assert_eq!(a, vec![vec![0, 3, 6], vec![1, 4, 7], vec![2, 5]]);
        assert_eq!(assign(&Assignment::RoundRobin, 1, &pts(&[0.0; 3])).unwrap(), vec![vec![0, 1, 2]]);
    }

    #[test]
    fn region_cuts_vertical_strips_equal_in_robots_westmost_first() {
        // x of robots 0..7; ties at 0.5 broken by id.
        let xs = [0.9, 0.1, 0.5, 0.3, 0.5, 0.7, 0.2];
        let a = assign(&Assignment::Region, 3, &pts(&xs)).unwrap();
        // by x: 1 (0.1), 6 (0.2), 3 (0.3), 2 (0.5), 4 (0.5), 5 (0.7), 0 (0.9); 7 robots -> 3, 2, 2.
        assert_eq!(a, vec![vec![1, 3, 6], vec![2, 4], vec![0, 5]]);
        let west_max = a[0].iter().map(|&r| xs[r as usize]).fold(f64::MIN, f64::max);
        let east_min = a[2].iter().map(|&r| xs[r as usize]).fold(f64::MAX, f64::min);
        assert!(west_max < east_min);
    }

    #[test]
    fn a_listed_assignment_must_give_every_robot_to_one_host() {
        let four = pts(&[0.0; 4]);
        let listed = |l: Vec<Vec<u32>>| assign(&Assignment::Listed(l), 2, &four);
        assert_eq!(listed(vec![vec![3, 0], vec![1, 2]]).unwrap(), vec![vec![0, 3], vec![1, 2]]);
        assert_eq!(listed(vec![vec![0, 1], vec![2]]), Err(HostsError::Unassigned { robot: 3 }));
        assert_eq!(listed(vec![vec![0, 1, 2], vec![2, 3]]), Err(HostsError::Twice { robot: 2 }));
        assert_eq!(listed(vec![vec![0, 1, 2, 3], vec![4]]), Err(HostsError::Unknown { robot: 4, robots: 4 }));
        assert_eq!(listed(vec![vec![0, 1, 2, 3], vec![]]), Err(HostsError::Empty { host: 1 }));
        assert_eq!(listed(vec![vec![0, 1, 2, 3]]), Err(HostsError::ListedHosts { listed: 1, hosts: 2 }));
    }

    #[test]
    fn no_hosts_or_more_hosts_than_robots_is_refused() {
        assert_eq!(assign(&Assignment::RoundRobin, 0, &pts(&[0.0; 2])), Err(HostsError::NoHosts));
        assert_eq!(
            assign(&Assignment::Region, 3, &pts(&[0.0; 2])),
            Err(HostsError::TooManyHosts { hosts: 3, robots: 2 })
        );
    }

    #[test]
    fn namespaces_join_every_pair_once_and_the_lower_id_connects() {
        let plan = HostPlan::emulated(
            Network::Namespaces,
            &Assignment::RoundRobin,
            3,
            &pts(&[0.0; 5]),
            "cvy42xab",
            &[],
        )
        .unwrap();
        assert_eq!(links(3).iter().map(|l| (l.lo, l.hi)).collect::<Vec<_>>(), vec![(0, 1), (0, 2), (1, 2)]);
        let h = &plan.hosts;
        assert_eq!(h[0].listen, vec!["tcp/10.77.0.1:7447", "tcp/10.77.0.5:7447"]);
        assert_eq!(h[0].connect, vec!["tcp/10.77.0.2:7447", "tcp/10.77.0.6:7447"]);
        assert_eq!(h[1].listen, vec!["tcp/10.77.0.2:7447", "tcp/10.77.0.9:7447"]);
        assert_eq!(h[1].connect, vec!["tcp/10.77.0.10:7447"]);
        assert!(h[2].connect.is_empty());
        assert_eq!(h[2].netns.as_deref(), Some("cvy42xabh2"));
        assert_eq!(launcher_pid_of(h[2].netns.as_ref().unwrap()), Some(42));
        assert_eq!(plan.prefixes().unwrap()[1].as_str(), "cvy42xabh1_");
        assert_eq!(plan.owner(4), Some(1));
        plan.validate(5).unwrap();
        assert_eq!(plan.validate(6), Err(HostsError::Unassigned { robot: 5 }));
    }

    #[test]
    fn loopback_hosts_listen_on_their_own_port_once() {
        let plan = HostPlan::emulated(
            Network::Loopback,
            &Assignment::RoundRobin,
            3,
            &pts(&[0.0; 3]),
            "cvy7x1",
            &[9000, 9001, 9002],
        )
        .unwrap();
        let h = &plan.hosts;
        assert_eq!(h[0].listen, vec!["tcp/127.0.0.1:9000"]);
        assert_eq!(h[0].connect, vec!["tcp/127.0.0.1:9001", "tcp/127.0.0.1:9002"]);
        assert_eq!(h[2].listen, vec!["tcp/127.0.0.1:9002"]);
        assert_eq!(h[1].netns, None);
    }

    #[test]
    fn the_plan_round_trips_through_json() {
        let plan = HostPlan::emulated(
            Network::Namespaces,
            &Assignment::Listed(vec![vec![1], vec![0]]),
            2,
            &pts(&[0.0; 2]),
            "cvy1x2",
            &[],
        )
        .unwrap();
        let text = serde_json::to_string(&plan).unwrap();
        assert!(text.contains(r#""assignment":{"rule":"listed","robots":[[1],[0]]}"#), "{text}");
        let back: HostPlan = serde_json::from_str(&text).unwrap();
        assert_eq!(back, plan);
        let rr: Assignment = serde_json::from_str(r#"{"rule":"round-robin"}"#).unwrap();
        assert_eq!(rr, Assignment::RoundRobin);
    }
}
