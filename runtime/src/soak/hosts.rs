//! `covey soak --hosts N`: the soak across N hosts emulated on this machine as `covey run
//! --hosts N` emulates them (each host its own network namespace joined to the others by veth
//! pairs, as root; else its own loopback port), with faults across hosts: a bridge killed (and
//! restarted by the policy), a host partitioned for a while and healed (its veths set down and
//! up; without namespaces every bridge drops what crosses the cut), a host's discovery killed.
//!
//! Each host's part (its oracle, discovery, bridge and robots, under its own prefix) is
//! launched and supervised by a thread of this process that first enters the host's namespace,
//! so its children start there; each host has its own supervisor (its share of the fault plan)
//! and sampler, and the threads' records are merged as `covey merge` merges them. The
//! invariants are the one-host soak's, per host and combined, and those of [`super::cross`].
//! The partitions are cut and healed by `partition`; the teardown and its count of what was
//! left are `teardown`'s.

use super::cross::{self, HostEvidence, PartitionDone};
use super::sampler::{Sampler, SamplerThread};
use super::{SoakError, SoakOptions};
use crate::hosts::merge::merge;
use crate::hosts::netns::{self, Namespaces};
use crate::hosts::{host_dir, HostFacts};
use crate::swarm::faults::{FaultAction, ScheduledFault};
use crate::swarm::launcher::{launch_part, HostPart, LaunchSettings, RunOptions};
use crate::swarm::supervisor::{Supervisor, SupervisorEvent, SupervisorOptions};
use covey_node::hosts::{Assignment, HostPlan, Network};
use covey_node::membership::{read_events, MembershipEvent};
use covey_node::scenario::Scenario;
use covey_node::transport::{sweep_stale_runs, RunPrefix};
use covey_node::{Mode, RunSpec};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

mod partition;
mod teardown;

pub use partition::PartitionPlan;

/// How to soak across hosts.
#[derive(Clone, Debug)]
pub struct HostsOptions {
    pub hosts: usize,
    pub assignment: Assignment,
    /// Loopback ports even where namespaces are available.
    pub loopback: bool,
    /// The host whose oracle and discovery the fault plan's service faults hit.
    pub service_host: u32,
    /// Bridges to SIGKILL: (host, seconds after its start).
    pub kill_bridges: Vec<(u32, f64)>,
    pub partitions: Vec<PartitionPlan>,
    /// Per host (by id), what its processes run with in place of [`SoakOptions::launch`]
    /// (`covey rehearse`'s `[[host]]` CPUs); empty: the soak's for every host.
    pub launch: Vec<LaunchSettings>,
    /// More arguments of every bridge (`--tls <dir>`: the run's certificates).
    pub bridge_args: Vec<String>,
    /// The folder of the run's certificates (`--tls`): removed at the teardown, and judged
    /// (`certificates-left-after-exit`).
    pub certificates: Option<PathBuf>,
}

/// What one host's thread brings back.
struct HostDone {
    host: u32,
    robots: Vec<u32>,
    start_ns: u64,
    sampler: Sampler,
    events: Vec<SupervisorEvent>,
    spec: RunSpec,
    facts: HostFacts,
    ready_after: Vec<(crate::swarm::processes::ProcessGroup, f64)>,
}

/// What the soak across hosts adds to a soak's outcome.
#[derive(Debug)]
pub struct HostsOutcome {
    pub network: Network,
    pub why_loopback: Option<String>,
    pub plan: HostPlan,
    /// Seconds after the first host's start at which each host started.
    pub start_offsets_s: Vec<f64>,
    pub partitions: Vec<PartitionDone>,
    pub windows: Vec<cross::Window>,
    pub lost_inside: u64,
    pub lost_outside: u64,
    pub namespaces_left: Vec<String>,
    /// Shared-memory files of any host's prefix left after teardown.
    pub shm_left: usize,
    /// The run's certificate folder (`--tls`; None: plain TCP) and what of it was left after
    /// teardown (the folder and its files).
    pub certificates: Option<(PathBuf, usize)>,
    /// Child processes of this launcher still there after teardown.
    pub children_left: usize,
    /// Each host's bridge's per-link counters (its `bridge-<h>.json` `links`).
    pub bridge_links: Vec<serde_json::Value>,
    pub first_start_ns: u64,
}

fn hosts_error(msg: impl Into<String>) -> SoakError {
    SoakError::Hosts(msg.into())
}

/// Which host each of the plan's faults is for, and the bridge kills.
fn faults_per_host(plan: &HostPlan, opts: &SoakOptions, h: &HostsOptions) -> Vec<Vec<ScheduledFault>> {
    let mut per: Vec<Vec<ScheduledFault>> = vec![Vec::new(); plan.hosts.len()];
    for f in &opts.faults {
        let host = match f.process.strip_prefix("robot-").and_then(|i| i.parse().ok()) {
            Some(robot) => plan.owner(robot).unwrap_or(0),
            None => h.service_host,
        };
        per[host as usize].push(f.clone());
    }
    for &(host, at_s) in &h.kill_bridges {
        per[host as usize].push(ScheduledFault {
            at_ns: (at_s * 1e9) as u64,
            action: FaultAction::Kill,
            process: format!("bridge-{host}"),
            for_ns: 0,
        });
    }
    for f in &mut per {
        f.sort_by_key(|f| f.at_ns);
    }
    per
}

/// Enters network namespace `name` on this thread (its children start there).
#[allow(unsafe_code)]
fn enter(name: &str) -> Result<(), String> {
    use std::os::fd::AsRawFd;
    let f = std::fs::File::open(netns::path_of(name))
        .map_err(|e| format!("cannot open namespace {name}: {e}"))?;
    // SAFETY: setns on a descriptor this thread holds open; a network namespace may be entered
    // by one thread of a multi-threaded process (it is per thread, and inherited by children).
    if unsafe { libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
        return Err(format!("cannot enter namespace {name}: {}", std::io::Error::last_os_error()));
    }
    Ok(())
}

/// One host's part, supervised with its share of the plan; its start and stop flag go to
/// `started` as soon as it is up.
fn run_host(
    scenario: &Scenario,
    opts: &SoakOptions,
    part: HostPart,
    faults: Vec<ScheduledFault>,
    started: mpsc::Sender<(u32, u64, Arc<AtomicBool>)>,
) -> Result<HostDone, SoakError> {
    let host = part.plan.host(part.host).map_err(|e| hosts_error(e.to_string()))?.clone();
    if let Some(ns) = &host.netns {
        enter(ns).map_err(hosts_error)?;
    }
    let dir = host_dir(&opts.out, part.host);
    let run_opts = RunOptions {
        mode: Mode::Realtime,
        rate: Some(opts.rate),
        out: dir.clone(),
        figures: false,
        // One progress line, the first host's.
        quiet: opts.quiet || part.host > 0,
        exe: opts.exe.clone(),
        external_robots: Vec::new(),
    };
    let mut swarm = launch_part(scenario, &run_opts, &opts.launch, Some(&part)).map_err(SoakError::Launch)?;
    let _ = started.send((part.host, swarm.start_ns, Arc::clone(&swarm.stop)));
    let t = std::time::Instant::now();
    let sup = SupervisorOptions {
        restart: opts.restart.clone(),
        faults,
        observe_every: opts.sample_every,
        label: format!("covey soak, host {}", part.host),
    };
    let mut supervisor = Supervisor::new(sup, &swarm);
    let mut sampler = SamplerThread::default();
    supervisor.supervise(&mut swarm, &mut sampler);
    let sampler = sampler.finish();
    let wall_s = t.elapsed().as_secs_f64();
    swarm.procs.shutdown(Duration::from_secs(5));
    let resources_removed = swarm.prefix.remove_resources();
    let facts = HostFacts {
        host: part.host,
        robots: host.robots.clone(),
        prefix: swarm.prefix.as_str().to_string(),
        netns: host.netns.clone(),
        connected_s: swarm.connected_s,
        wall_s,
        exits: swarm.procs.exits(),
        resources_removed,
        leftover_resources: swarm.prefix.resources().iter().map(|p| p.display().to_string()).collect(),
        interrupted: swarm.stopped(),
    };
    let path = HostFacts::path_in(&dir);
    std::fs::write(&path, serde_json::to_string_pretty(&facts).expect("host facts serialise"))
        .map_err(|source| SoakError::Write { path, source })?;
    Ok(HostDone {
        host: part.host,
        robots: host.robots,
        start_ns: swarm.start_ns,
        sampler,
        events: supervisor.events().to_vec(),
        spec: swarm.spec.clone(),
        facts,
        ready_after: swarm.ready_after.clone(),
    })
}

/// The run's outputs and each host's accounts after a soak across hosts.
pub(super) struct HostsRun {
    pub run: crate::swarm::gather::RunOutcome,
    pub outcome: HostsOutcome,
    pub per_host: Vec<(u32, Vec<covey_node::check::Check>, Vec<super::Recovery>)>,
    pub cross: Vec<covey_node::check::Check>,
    pub sampler: Sampler,
    pub events: Vec<SupervisorEvent>,
    pub robots: usize,
    pub ready_after: Vec<(crate::swarm::processes::ProcessGroup, f64)>,
}

/// Runs the soak across `h.hosts` emulated hosts.
///
/// # Errors
/// The plan is impossible, a namespace or host cannot be set up, or the records cannot be
/// merged or written.
pub(super) fn run(scenario: &Scenario, opts: &SoakOptions, h: &HostsOptions) -> Result<HostsRun, SoakError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        let _ = signal_hook::flag::register(sig, Arc::clone(&stop));
    }
    netns::sweep_stale();
    sweep_stale_runs();
    let why_loopback =
        if h.loopback { Some("asked (--loopback)".to_string()) } else { netns::available().err() };
    let network = if why_loopback.is_some() { Network::Loopback } else { Network::Namespaces };
    let stem = RunPrefix::generate().as_str().trim_end_matches('_').to_string();
    let ports: Vec<u16> = if network == Network::Loopback {
        let l: Vec<std::net::TcpListener> = (0..h.hosts)
            .map(|_| std::net::TcpListener::bind("127.0.0.1:0"))
            .collect::<Result<_, _>>()
            .map_err(|e| hosts_error(format!("cannot find free ports: {e}")))?;
        l.iter().filter_map(|l| l.local_addr().ok().map(|a| a.port())).collect()
    } else {
        Vec::new()
    };
    let plan =
        HostPlan::emulated(network, &h.assignment, h.hosts, &scenario.initial_positions, &stem, &ports)
            .map_err(|e| hosts_error(e.to_string()))?;
    if !opts.quiet {
        match &why_loopback {
            None => eprintln!("{} hosts in network namespaces joined by veth pairs ({stem}h*)", h.hosts),
            Some(why) => {
                eprintln!("{} hosts on loopback ports {ports:?}, not in network namespaces: {why}", h.hosts)
            }
        }
    }
    let hosts_dir = opts.out.join("hosts");
    std::fs::create_dir_all(&hosts_dir)
        .map_err(|source| SoakError::Write { path: hosts_dir.clone(), source })?;
    // Without namespaces the bridges cut the partition themselves, timed from their host's start.
    let mut bridge_args = partition::bridge_args(network, &h.partitions, &hosts_dir)?;
    bridge_args.extend(h.bridge_args.iter().cloned());
    let mut namespaces = match network {
        Network::Namespaces => Namespaces::create(&plan).map_err(|e| hosts_error(e.to_string()))?,
        _ => Namespaces::default(),
    };
    let per_host_faults = faults_per_host(&plan, opts, h);
    let (tx, rx) = mpsc::channel();
    let mut threads = Vec::new();
    for (host, faults) in plan.hosts.iter().zip(per_host_faults) {
        let part = HostPart { plan: plan.clone(), host: host.id, bridge_args: bridge_args.clone() };
        let (scenario, mut opts, tx) = (scenario.clone(), opts.clone(), tx.clone());
        if let Some(launch) = h.launch.get(host.id as usize) {
            opts.launch = launch.clone();
        }
        threads.push(std::thread::spawn(move || run_host(&scenario, &opts, part, faults, tx)));
    }
    drop(tx);
    // Every host up (or one failed: the others are stopped).
    let mut starts: Vec<Option<u64>> = vec![None; h.hosts];
    let mut flags: Vec<Arc<AtomicBool>> = Vec::new();
    while starts.iter().any(Option::is_none) {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok((host, start, flag)) => {
                starts[host as usize] = Some(start);
                flags.push(flag);
            }
            Err(mpsc::RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => {
                if threads.iter().any(|t| t.is_finished()) {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    let all_up = starts.iter().all(Option::is_some);
    if !all_up {
        for f in &flags {
            f.store(true, Ordering::Relaxed);
        }
    }
    let partitions = if all_up {
        let starts: Vec<u64> = starts.iter().flatten().copied().collect();
        partition::carry_out(&h.partitions, &starts, network, &namespaces, &stop, opts.quiet)
    } else {
        Vec::new()
    };
    let results: Vec<Result<HostDone, SoakError>> = threads
        .into_iter()
        .map(|t| t.join().unwrap_or_else(|_| Err(hosts_error("a host's thread panicked"))))
        .collect();
    // Teardown whatever happened: every host's shared memory, then the namespaces (and veths),
    // then the run's certificates.
    let left = teardown::teardown(&plan, &mut namespaces, h.certificates.as_deref());
    let mut done = Vec::new();
    for r in results {
        done.push(r?);
    }
    let dirs: Vec<PathBuf> = plan.hosts.iter().map(|x| host_dir(&opts.out, x.id)).collect();
    let run = merge(&dirs, &opts.out, opts.figures).map_err(|e| hosts_error(e.to_string()))?;
    let children = teardown::children_left();
    finish(opts, plan, network, why_loopback, done, run, partitions, left, children)
}

/// The invariants and the merged accounts of the hosts.
#[allow(clippy::too_many_arguments)]
fn finish(
    opts: &SoakOptions,
    plan: HostPlan,
    network: Network,
    why_loopback: Option<String>,
    done: Vec<HostDone>,
    run: crate::swarm::gather::RunOutcome,
    partitions: Vec<PartitionDone>,
    left: teardown::Left,
    children: usize,
) -> Result<HostsRun, SoakError> {
    let memberships: Vec<Vec<MembershipEvent>> = done.iter().map(|d| read_events(&d.spec)).collect();
    let first_start_ns = done.iter().map(|d| d.start_ns).min().unwrap_or(0);
    let mut per_host = Vec::new();
    for (d, membership) in done.iter().zip(&memberships) {
        let evidence = super::invariants::Evidence {
            start_ns: d.start_ns,
            robots: d.robots.len(),
            rate_hz: opts.rate.hz(),
            sampler: &d.sampler,
            supervisor: &d.events,
            membership,
            exits: &d.facts.exits,
            leftover: d.facts.leftover_resources.len(),
        };
        let (checks, recoveries) = super::invariants::check(&evidence, &opts.limits);
        // Across hosts the loss on live links is judged by time (cross::check).
        let checks = checks.into_iter().filter(|c| c.name != "samples-lost-on-live-links").collect();
        per_host.push((d.host, checks, recoveries));
    }
    let evidence: Vec<HostEvidence> = done
        .iter()
        .zip(&memberships)
        .map(|(d, m)| HostEvidence {
            host: d.host,
            robots: &d.robots,
            start_ns: d.start_ns,
            sampler: &d.sampler,
            supervisor: &d.events,
            membership: m,
        })
        .collect();
    let (mut cross_checks, facts) = cross::check(&evidence, &partitions, opts.rate.hz(), &opts.limits);
    let ns_left = left.namespaces.len()
        + netns::list().iter().filter(|n| plan.hosts.iter().any(|x| x.netns.as_ref() == Some(n))).count();
    cross_checks.push(covey_node::check::Check::new(
        "namespaces-left-after-exit",
        ns_left,
        0u64,
        ns_left == 0,
        match network {
            Network::Namespaces => "the run's network namespaces (and with them its veths, which live only inside them) still there after teardown",
            _ => "no namespaces were made (loopback ports)",
        },
    ));
    cross_checks.push(covey_node::check::Check::new(
        "children-left-after-exit",
        children,
        0u64,
        children == 0,
        "processes whose parent is the soak, still there after every host's teardown",
    ));
    if let Some((dir, n)) = &left.certificates {
        cross_checks.push(covey_node::check::Check::new(
            "certificates-left-after-exit",
            *n,
            0u64,
            *n == 0,
            format!(
                "the run's certificate folder {} and its files (a key per host) still there after teardown",
                dir.display()
            ),
        ));
    }
    let bridge_links = done
        .iter()
        .map(|d| {
            let path = d.spec.dir.join(format!("bridge-{}.json", d.host));
            std::fs::read_to_string(path)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .map_or(serde_json::Value::Null, |v| v["links"].clone())
        })
        .collect();
    let parts: Vec<(u32, u64, &Sampler)> = done.iter().map(|d| (d.host, d.start_ns, &d.sampler)).collect();
    let sampler = Sampler::merged(&parts, first_start_ns);
    let mut events: Vec<SupervisorEvent> = done
        .iter()
        .flat_map(|d| {
            d.events.iter().map(move |e| SupervisorEvent {
                process: format!("host-{}/{}", d.host, e.process),
                ..e.clone()
            })
        })
        .collect();
    events.sort_by_key(|e| e.at_ns);
    let ready_after = done.first().map(|d| d.ready_after.clone()).unwrap_or_default();
    let outcome = HostsOutcome {
        network,
        why_loopback,
        start_offsets_s: done.iter().map(|d| (d.start_ns - first_start_ns) as f64 / 1e9).collect(),
        plan,
        partitions,
        windows: facts.windows,
        lost_inside: facts.lost_inside,
        lost_outside: facts.lost_outside,
        namespaces_left: left.namespaces,
        shm_left: left.shm,
        certificates: left.certificates,
        children_left: children,
        bridge_links,
        first_start_ns,
    };
    Ok(HostsRun {
        robots: done.iter().map(|d| d.robots.len()).sum(),
        run,
        outcome,
        per_host,
        cross: cross_checks,
        sampler,
        events,
        ready_after,
    })
}
