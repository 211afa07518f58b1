//! The discovery process's start-up and end: the spec, the real-time settings, the ports (a
//! subscriber per robot; in lockstep the barrier), the handshake, the loop of the spec's mode,
//! and the counters written at exit.

use crate::error::DiscoveryError;
use crate::graph::graph_publisher;
use crate::state::{Discovery, Member};
use covey_node::counters::{ProcessCounters, SequenceTracker};
use covey_node::heartbeat::{beat_path, HeartbeatWriter};
use covey_node::links::{Links, Local};
use covey_node::membership::events_path;
use covey_node::{clock::monotonic_ns, rt, Mode, RunSpec};
use covey_wire::{GraphSample, MAX_ROBOTS};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Serves the neighbour graph to the run described by `spec_path`: follows every robot, publishes
/// the graph (lockstep: each epoch once every live robot's state is in; realtime: once a
/// period) and tells who left and joined, until a stop request or the lockstep's last step.
///
/// # Errors
/// The spec cannot be read, a port cannot be opened, or a live robot stalls the lockstep.
pub fn serve_graph(spec_path: &Path, incarnation: u32) -> Result<(), DiscoveryError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let spec = RunSpec::load(spec_path).map_err(DiscoveryError::Spec)?;
    let scenario = spec.scenario().map_err(|e| DiscoveryError::Spec(e.to_string()))?;
    let n = scenario.robots();
    if n > MAX_ROBOTS {
        return Err(DiscoveryError::TooManyRobots { robots: n });
    }
    let applied = rt::apply(&spec.settings.discovery);
    if !applied.complete() {
        eprintln!("discovery: real-time settings: {}", applied.describe());
    }
    let links = Links::<Local>::open_as(&spec.prefix(), n, "discovery")?;
    // Before the graph publisher: robots wait for it, and then count on step 0's expectation.
    let lockstep = if spec.mode == Mode::Lockstep {
        let barrier = links.lockstep_barrier()?;
        barrier.expect(0, n);
        // Across hosts the bridge's mirrored states wake discovery on its event.
        barrier.set_discovery_on_event(spec.host.is_some());
        Some(barrier)
    } else {
        None
    };
    let publisher = graph_publisher(&links, &spec, Links::graph_publisher)?;
    let tap = graph_publisher(&links, &spec, Links::graph_tap_publisher)?;
    let wake = links.discovery_wake()?;
    let mut members = Vec::with_capacity(n);
    for id in 0..n as u32 {
        members.push(Member {
            sub: links.state_subscriber(id)?,
            sequence: SequenceTracker::default(),
            recent: [None; 3],
            member: false,
            // A restarted discovery logs every robot it finds, so the log shows the graph refill.
            ever_member: incarnation > 0,
            dead: false,
            pid: 0,
            last_seen_ns: 0,
            local: spec.is_local(id),
        });
    }
    let mut d = Discovery {
        scenario,
        links,
        publisher,
        tap,
        wake,
        members,
        counters: ProcessCounters::new("discovery", None),
        events: std::fs::OpenOptions::new().create(true).append(true).open(events_path(&spec))?,
        beat: HeartbeatWriter::create(&beat_path(&spec.dir, "discovery"))?,
        last_beat_ns: 0,
        epoch_sequence: 0,
        last_liveness_ns: 0,
        stop,
        notify_robots: spec.mode == Mode::Lockstep,
        graph: Box::new(GraphSample::empty(n as u32)),
        lists: (Vec::with_capacity(8 * n), Vec::with_capacity(n)),
        started_ns: 0,
        lockstep,
        oracle_spin_ns: spin_ns("COVEY_LOCKSTEP_SPIN_US", ORACLE_SPIN_NS),
        near_spin_ns: spin_ns("COVEY_LOCKSTEP_LAST_SPIN_US", LAST_ROBOT_SPIN_NS),
        recorder_waits: true,
        first_heard_ns: None,
        heard: (0, 0),
        gone: spec
            .host
            .filter(|_| spec.mode == Mode::Lockstep)
            .map(|h| spec.dir.join(format!("bridge-{h}.gone"))),
    };
    spec.handshake("discovery").map_err(DiscoveryError::Handshake)?;
    d.started_ns = monotonic_ns();
    let result = match spec.mode {
        Mode::Lockstep => d.lockstep(),
        Mode::Realtime => d.realtime(spec.rate),
    };
    d.counters.rt = Some(applied);
    d.counters.incarnation = u64::from(incarnation);
    d.counters.sample_resources();
    d.counters.save(&spec.counters_path("discovery"))?;
    if incarnation > 0 {
        eprintln!("discovery: incarnation {incarnation} stopped after {} graphs", d.counters.steps);
    }
    result
}

/// Lockstep: discovery spins this long for the oracle's answer before it sleeps, where the
/// machine has a core for each of them (while the oracle answers a step every robot is asleep).
const ORACLE_SPIN_NS: u64 = 100_000;
/// Lockstep on one host: how long discovery spins (yielding) for the last robot's announcement
/// of a step, where the machine has a core for it: off unless `COVEY_LOCKSTEP_LAST_SPIN_US` is
/// set. On a busy machine a yielding discovery waits behind other processes' slices and the
/// swarm slowed 2-3 times (docs/BENCHMARKS.md); for an idle one it is to be measured quiet.
const LAST_ROBOT_SPIN_NS: u64 = 0;

/// A spin of `default` ns where the machine has two cores or more (0 on one), or `var` (in us)
/// if set.
fn spin_ns(var: &str, default: u64) -> u64 {
    if let Some(us) = std::env::var(var).ok().and_then(|v| v.parse::<u64>().ok()) {
        return us * 1000;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cores >= 2 {
        default
    } else {
        0
    }
}
