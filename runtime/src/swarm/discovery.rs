//! The discovery service: subscribes to every robot's state, keeps the Delaunay graph of the
//! current positions and publishes it with its epoch; notices robots that leave (a dead process,
//! through iceoryx2's node monitoring, or a robot silent past its heartbeat deadline) and join.
//!
//! Lockstep: graph epoch k is published once every live robot's state of step k is in, then every
//! robot is woken. Realtime: the graph of the newest positions is republished at
//! `discovery_rate_hz`.

use covey_core::{NeighbourGraph, Point};
use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::counters::{ProcessCounters, SequenceTracker};
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::links::{GraphPublisher, Ipc, LinkError, Links, StateSubscriber, Wake, WakeNotifier};
use covey_node::rt;
use covey_node::scenario::Scenario;
use covey_node::{Mode, RunSpec};
use covey_wire::{GraphSample, MAX_ROBOTS, STATE_FINISHED};
use iceoryx2::node::{Node, NodeState};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::CallbackProgression;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Why discovery stopped with an error.
#[derive(Debug)]
pub enum DiscoveryError {
    Spec(String),
    Link(LinkError),
    Io(std::io::Error),
    Handshake(String),
    /// A live robot sent nothing for too long in lockstep.
    Stalled {
        step: u64,
        robot: u32,
    },
    TooManyRobots {
        robots: usize,
    },
}

impl fmt::Display for DiscoveryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DiscoveryError::Spec(e) => write!(f, "bad run spec: {e}"),
            DiscoveryError::Link(e) => e.fmt(f),
            DiscoveryError::Io(e) => write!(f, "discovery I/O failed: {e}"),
            DiscoveryError::Handshake(e) => write!(f, "start-up handshake failed: {e}"),
            DiscoveryError::Stalled { step, robot } => {
                write!(f, "robot {robot} is alive but sent no state for step {step} in time")
            }
            DiscoveryError::TooManyRobots { robots } => {
                write!(f, "{robots} robots are more than a graph sample holds ({MAX_ROBOTS})")
            }
        }
    }
}

impl std::error::Error for DiscoveryError {}

impl From<LinkError> for DiscoveryError {
    fn from(e: LinkError) -> Self {
        DiscoveryError::Link(e)
    }
}
impl From<std::io::Error> for DiscoveryError {
    fn from(e: std::io::Error) -> Self {
        DiscoveryError::Io(e)
    }
}

/// A change of the graph's membership, as logged (one JSON object per line, as it happens) in
/// `discovery-events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MembershipEvent {
    pub robot: u32,
    /// `joined`, `left` (its process is dead) or `silent` (no state within the heartbeat deadline).
    /// A restarted discovery logs every robot it finds as `joined` again.
    pub kind: String,
    /// CLOCK_MONOTONIC when discovery noticed, ns.
    pub at_ns: u64,
    /// CLOCK_MONOTONIC of the robot's last state, ns (0 if none).
    pub last_seen_ns: u64,
    /// The epoch of the first graph that reflects the change.
    pub epoch: u64,
}

/// The file discovery logs membership changes to.
pub fn events_path(spec: &RunSpec) -> std::path::PathBuf {
    spec.dir.join("discovery-events.jsonl")
}

/// Every event logged so far (also while discovery runs, and across its restarts); a torn last
/// line is skipped.
pub fn read_events(spec: &RunSpec) -> Vec<MembershipEvent> {
    std::fs::read_to_string(events_path(spec))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[derive(Clone, Copy)]
struct Seen {
    step: u64,
    position: Point,
    publish_ns: u64,
    flags: u16,
}

struct Member {
    sub: StateSubscriber,
    /// Lockstep only (realtime robots read the newest graph at their tick): opening a port costs
    /// milliseconds, and a restarted discovery of hundreds of robots opens them all.
    waker: Option<WakeNotifier>,
    sequence: SequenceTracker,
    recent: [Option<Seen>; 3],
    /// In the graph.
    member: bool,
    /// Has been in the graph before (a later join is a rejoin and is logged).
    ever_member: bool,
    /// Its process is gone (until samples with another pid come: it was restarted).
    dead: bool,
    /// The process id its samples carry (0 until the first).
    pid: u32,
    last_seen_ns: u64,
}

impl Member {
    fn at_step(&self, k: u64) -> Option<Seen> {
        self.recent.iter().flatten().find(|s| s.step == k).copied()
    }
    fn newest(&self) -> Option<Seen> {
        self.recent.iter().flatten().max_by_key(|s| s.step).copied()
    }
    fn finished(&self) -> bool {
        self.newest().is_some_and(|s| s.flags & STATE_FINISHED != 0)
    }
}

struct Discovery {
    scenario: Scenario,
    links: Links,
    publisher: GraphPublisher,
    wake: Wake,
    members: Vec<Member>,
    counters: ProcessCounters,
    /// The membership log, appended to as events happen (so a crash loses none).
    events: std::fs::File,
    beat: HeartbeatWriter,
    last_beat_ns: u64,
    epoch_sequence: u64,
    last_liveness_ns: u64,
    stop: Arc<AtomicBool>,
    /// Lockstep wakes the robots for each graph; realtime robots read the newest at their tick.
    notify_robots: bool,
    /// The graph being published (kept, not rebuilt, between epochs).
    graph: Box<GraphSample>,
    /// When the run started (robots that never spoke count as quiet from here).
    started_ns: u64,
    /// Robots that announced a sample since the last drain.
    woken: Vec<usize>,
    last_full_drain_ns: u64,
    /// Realtime: when the first robot was heard (the gathering window runs from here), and how
    /// many robots had been heard, and since when.
    first_heard_ns: Option<u64>,
    heard: (usize, u64),
}

/// Realtime: a robot silent this long leaves the graph (it rejoins when it speaks again).
const HEARTBEAT_TIMEOUT_NS: u64 = 500_000_000;
/// How often dead processes are looked for while some robot is quiet (listing the nodes reads
/// and locks a file per node: too costly to do at every tick of a large swarm). Lockstep waits
/// on the quiet robot, so it looks more often.
const LIVENESS_PERIOD_LOCKSTEP_NS: u64 = 50_000_000;
const LIVENESS_PERIOD_REALTIME_NS: u64 = 200_000_000;
/// A robot quiet for this long makes discovery look for dead processes.
const QUIET_NS: u64 = 60_000_000;
/// How often discovery rewrites its heartbeat.
const BEAT_PERIOD_NS: u64 = 1_000_000_000;
/// Lockstep: how long a live robot may take to send its state of a step.
const LOCKSTEP_STALL_NS: u64 = 30_000_000_000;
/// Realtime: a starting (or restarted) discovery gathers robots before its first graph until
/// every robot has spoken, or no new robot has for `GATHER_QUIET_NS` (and at least
/// `GATHER_MIN_NS` passed), and at most `GATHER_MAX_NS`, from the first robot heard. Hundreds of
/// robots connecting to a new discovery at once take seconds.
const GATHER_MIN_NS: u64 = 2_000_000_000;
const GATHER_QUIET_NS: u64 = 1_000_000_000;
const GATHER_MAX_NS: u64 = 10_000_000_000;

/// Runs discovery for the run described by `spec_path`.
///
/// # Errors
/// The spec cannot be read, a port cannot be opened, or a live robot stalls the lockstep.
pub fn run(spec_path: &Path, incarnation: u32) -> Result<(), DiscoveryError> {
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
    let links = Links::open(&spec.prefix(), n, "discovery")?;
    let publisher = graph_publisher(&links, &spec)?;
    let wake = links.discovery_wake()?;
    let mut members = Vec::with_capacity(n);
    for id in 0..n as u32 {
        members.push(Member {
            sub: links.state_subscriber(id)?,
            waker: if spec.mode == Mode::Lockstep { Some(links.robot_waker(id)?) } else { None },
            sequence: SequenceTracker::default(),
            recent: [None; 3],
            member: false,
            // A restarted discovery logs every robot it finds, so the log shows the graph refill.
            ever_member: incarnation > 0,
            dead: false,
            pid: 0,
            last_seen_ns: 0,
        });
    }
    let mut d = Discovery {
        scenario,
        links,
        publisher,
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
        started_ns: 0,
        woken: Vec::with_capacity(n),
        last_full_drain_ns: 0,
        first_heard_ns: None,
        heard: (0, 0),
    };
    spec.handshake("discovery").map_err(DiscoveryError::Handshake)?;
    d.started_ns = monotonic_ns();
    let result = match spec.mode {
        Mode::Lockstep => d.lockstep(),
        Mode::Realtime => d.realtime(spec.discovery_rate_hz),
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

impl Discovery {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Takes every waiting sample of every robot.
    fn drain(&mut self) {
        for id in 0..self.members.len() {
            self.drain_one(id);
        }
    }

    /// Takes robot `id`'s waiting samples; checks each and keeps the accepted ones by step.
    fn drain_one(&mut self, id: usize) {
        let region = &self.scenario.region;
        let m = self.scenario.basis.len();
        let Some(mem) = self.members.get_mut(id) else { return };
        while let Ok(Some(sample)) = mem.sub.receive() {
            let s = *sample.payload();
            self.counters.samples_received += 1;
            match s.to_state(id as u32, region, m) {
                Ok(state) => {
                    if mem.pid != 0 && s.pid != mem.pid {
                        // A new process publishes as this robot: it was restarted. Its sequence
                        // numbers start again, and it may join the graph again.
                        mem.sequence = SequenceTracker::default();
                        mem.dead = false;
                    }
                    self.counters.samples_missed += mem.sequence.observe(s.sequence);
                    let seen = Seen {
                        step: s.step,
                        position: state.position,
                        publish_ns: s.publish_time_ns,
                        flags: s.flags,
                    };
                    let slot =
                        mem.recent.iter().position(|r| r.is_none_or(|r| r.step == seen.step)).unwrap_or_else(
                            || (0..3).min_by_key(|&k| mem.recent[k].map_or(0, |r| r.step)).unwrap_or(0),
                        );
                    mem.recent[slot] = Some(seen);
                    mem.last_seen_ns = monotonic_ns();
                    mem.pid = s.pid;
                }
                Err(why) => self.counters.reject(why),
            }
        }
    }

    fn log(&mut self, robot: usize, kind: &str) {
        let last = self.members[robot].newest().map_or(0, |s| s.publish_ns);
        let event = MembershipEvent {
            robot: robot as u32,
            kind: kind.to_string(),
            at_ns: monotonic_ns(),
            last_seen_ns: last,
            epoch: self.epoch_sequence,
        };
        let mut line = serde_json::to_string(&event).expect("an event serialises");
        line.push('\n');
        if let Err(e) = self.events.write_all(line.as_bytes()) {
            eprintln!("discovery: cannot log a membership event: {e}");
        }
    }

    /// Puts robot `id` into the graph; a rejoin (after it was silent) is logged.
    fn join(&mut self, id: usize) {
        let m = &mut self.members[id];
        if m.member {
            return;
        }
        m.member = true;
        let rejoin = std::mem::replace(&mut m.ever_member, true);
        if rejoin {
            self.log(id, "joined");
        }
    }

    /// Marks robots whose process died as gone and removes their stale resources. Only quiet
    /// robots are looked at, by the process id their samples carry (a cheap /proc look-up):
    /// listing iceoryx2's nodes reads and locks files per node, far too slow to do at every tick
    /// of hundreds of robots, so it runs only once a death is seen, to clean up after it.
    fn check_liveness(&mut self) {
        let now = monotonic_ns();
        let period =
            if self.notify_robots { LIVENESS_PERIOD_LOCKSTEP_NS } else { LIVENESS_PERIOD_REALTIME_NS };
        if now < self.last_liveness_ns + period {
            return;
        }
        self.last_liveness_ns = now;
        let quiet_since = |m: &Member| now.saturating_sub(m.last_seen_ns.max(self.started_ns));
        let dead: Vec<usize> = (0..self.members.len())
            .filter(|&i| {
                let m = &self.members[i];
                !m.dead && m.pid != 0 && quiet_since(m) > QUIET_NS && !process_alive(m.pid)
            })
            .collect();
        if dead.is_empty() {
            return;
        }
        for &robot in &dead {
            self.members[robot].dead = true;
            self.members[robot].member = false;
            self.log(robot, "left");
        }
        let _ = Node::<Ipc>::list(self.links.node.config(), |state| {
            if let NodeState::Dead(view) = state {
                let _ = view.try_remove_stale_resources();
            }
            CallbackProgression::Continue
        });
    }

    /// Builds and publishes the graph of `positions` (robot id, position), waking the robots.
    fn publish(&mut self, epoch: u64, positions: &[(usize, Point)]) -> Result<(), DiscoveryError> {
        let points: Vec<Point> = positions.iter().map(|(_, p)| *p).collect();
        let graph = NeighbourGraph::delaunay(&points).map_err(|e| DiscoveryError::Spec(e.to_string()))?;
        let mut lists: Vec<Option<Vec<u32>>> = vec![None; self.members.len()];
        for (a, &(id, _)) in positions.iter().enumerate() {
            // Graph indices ascend with id, so the lists stay ascending.
            lists[id] = Some(graph.neighbours(a).iter().map(|&b| positions[b as usize].0 as u32).collect());
        }
        let g = &mut self.graph;
        g.epoch = epoch;
        g.sequence = self.epoch_sequence;
        self.counters.graph_overflows += g.set_lists(lists.iter().map(|l| l.as_deref())) as u64;
        g.publish_time_ns = monotonic_ns();
        let sample = self.publisher.loan_uninit().map_err(|e| link("a graph sample", e))?;
        sample.write_payload(**g).send().map_err(|e| link("a graph sample", e))?;
        self.epoch_sequence += 1;
        self.counters.samples_sent += 1;
        self.counters.steps += 1;
        if self.notify_robots {
            for &(id, _) in positions {
                if let Some(w) = &self.members[id].waker {
                    let _ = w.notify();
                }
            }
        }
        Ok(())
    }

    /// Sleeps until a robot announces a sample (or 2 ms pass), then takes the samples of the
    /// robots that announced one; every 20 ms, of all robots (a robot may have published
    /// without being able to notify).
    fn wait_and_drain(&mut self) {
        let mut woken = std::mem::take(&mut self.woken);
        woken.clear();
        let _ = self.wake.timed_wait(|a| woken.push(a.id.as_value()), Duration::from_millis(2));
        let now = monotonic_ns();
        if woken.is_empty() || now > self.last_full_drain_ns + 20_000_000 {
            self.last_full_drain_ns = now;
            self.drain();
        } else {
            for &id in &woken {
                self.drain_one(id);
            }
        }
        self.woken = woken;
        let _ = self.publisher.update_connections();
    }

    fn lockstep(&mut self) -> Result<(), DiscoveryError> {
        let steps = self.scenario.steps;
        for k in 0..=steps {
            let started = monotonic_ns();
            loop {
                self.check_liveness();
                let missing = self.members.iter().position(|m| !m.dead && m.at_step(k).is_none());
                match missing {
                    None => break,
                    Some(robot) if monotonic_ns() > started + LOCKSTEP_STALL_NS => {
                        return Err(DiscoveryError::Stalled { step: k, robot: robot as u32 })
                    }
                    Some(_) => {}
                }
                if self.stopped() {
                    return Ok(());
                }
                self.wait_and_drain();
            }
            if k == steps {
                break; // every robot has sent its final state; nobody needs a graph of it
            }
            let positions: Vec<(usize, Point)> = self
                .members
                .iter()
                .enumerate()
                .filter(|(_, m)| !m.dead)
                .filter_map(|(id, m)| m.at_step(k).map(|s| (id, s.position)))
                .collect();
            for &(id, _) in &positions {
                self.join(id);
            }
            self.publish(k, &positions)?;
        }
        Ok(())
    }

    fn realtime(&mut self, rate_hz: f64) -> Result<(), DiscoveryError> {
        let clock = Periodic { start_ns: monotonic_ns(), period_ns: (1e9 / rate_hz).round() as u64 };
        let mut tick = 0u64;
        while !self.stopped() {
            clock.wait(tick);
            tick += 1;
            self.drain();
            self.check_liveness();
            let now = monotonic_ns();
            if now > self.last_beat_ns + BEAT_PERIOD_NS {
                self.last_beat_ns = now;
                self.heartbeat(now);
            }
            if self.gathering(now) {
                let _ = self.publisher.update_connections();
                continue;
            }
            let mut positions = Vec::new();
            for id in 0..self.members.len() {
                let m = &self.members[id];
                let fresh = m.newest().is_some() && now.saturating_sub(m.last_seen_ns) < HEARTBEAT_TIMEOUT_NS;
                let (dead, was) = (m.dead, m.member);
                if dead {
                    continue;
                }
                if fresh && !was {
                    self.join(id);
                } else if !fresh && was {
                    self.members[id].member = false;
                    self.log(id, "silent");
                }
                if self.members[id].member {
                    positions.push((id, self.members[id].newest().expect("a member has a state").position));
                }
            }
            let all_done = self.members.iter().all(|m| m.dead || m.finished());
            if all_done {
                break;
            }
            if !positions.is_empty() {
                let epoch = positions
                    .iter()
                    .map(|(id, _)| self.members[*id].newest().map_or(0, |s| s.step))
                    .max()
                    .unwrap_or(0);
                self.publish(epoch, &positions)?;
            }
            let _ = self.publisher.update_connections();
        }
        Ok(())
    }
}

impl Discovery {
    /// Realtime: true while the first graph is held back. A graph of the few robots heard first
    /// gives each of them far-away neighbours; as the rest are heard the graph would change at
    /// every tick, and every robot would subscribe to (and later drop) dozens of transient
    /// neighbours, hundreds of descriptors and megabytes each. Robots keep their last graph (or
    /// hold position) meanwhile, so the first graph waits until every robot not known dead has
    /// spoken, or until the robots stop coming (see [`GATHER_MIN_NS`]).
    fn gathering(&mut self, now: u64) -> bool {
        if self.epoch_sequence > 0 {
            return false;
        }
        let heard = self.members.iter().filter(|m| m.dead || m.newest().is_some()).count();
        if heard == 0 {
            return true;
        }
        if heard > self.heard.0 {
            self.heard = (heard, now);
        }
        let first = *self.first_heard_ns.get_or_insert(now);
        let settled = now >= first + GATHER_MIN_NS && now >= self.heard.1 + GATHER_QUIET_NS;
        heard < self.members.len() && !settled && now < first + GATHER_MAX_NS
    }

    /// Writes the heartbeat: graphs published, robots in the graph and its edges.
    fn heartbeat(&mut self, now: u64) {
        let members = self.members.iter().filter(|m| m.member).count() as u64;
        let g = &self.graph;
        let edges = (0..self.members.len()).map(|i| g.neighbours_of(i).len() as u64).sum::<u64>() / 2;
        let beat = Heartbeat {
            time_ns: now,
            pid: self.counters.pid,
            steps: self.counters.steps,
            tick: self.epoch_sequence,
            samples_sent: self.counters.samples_sent,
            samples_received: self.counters.samples_received,
            samples_missed: self.counters.samples_missed,
            samples_rejected: self.counters.rejected_total(),
            neighbours: members,
            edges,
            subscriptions: self.members.len() as u64,
            ..Heartbeat::default()
        };
        let _ = self.beat.write(&beat);
    }
}

/// The graph publisher. A killed predecessor may still hold the service's single publisher
/// slot until its resources are cleaned up: then dead nodes are removed and it is tried again,
/// until the spec's connect timeout.
fn graph_publisher(links: &Links, spec: &RunSpec) -> Result<GraphPublisher, DiscoveryError> {
    let until = monotonic_ns() + (spec.connect_timeout_s * 1e9) as u64;
    loop {
        match links.graph_publisher() {
            Ok(p) => return Ok(p),
            Err(e) if monotonic_ns() > until => return Err(DiscoveryError::Link(e)),
            Err(_) => {
                let _ = Node::<Ipc>::list(links.node.config(), |state| {
                    if let NodeState::Dead(view) = state {
                        let _ = view.try_remove_stale_resources();
                    }
                    CallbackProgression::Continue
                });
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// Whether process `pid` exists and is not a zombie (a killed child not yet reaped is dead to us).
fn process_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()) != Some("Z"),
        Err(_) => false,
    }
}

fn link(what: &str, e: impl fmt::Debug) -> DiscoveryError {
    DiscoveryError::Link(LinkError { what: what.to_string(), detail: format!("{e:?}") })
}
