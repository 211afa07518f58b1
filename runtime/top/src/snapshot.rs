//! One look at a run, as typed data: what the table, the map and the totals show and what
//! `covey top --once --json` prints. Built by a pure function from what was read, so it is tested
//! on fixed beats.

use crate::graph::GraphFacts;
pub use crate::row::{ProcState, ProcessRow};
use crate::run::SupervisorEvent;
use covey_node::heartbeat::Heartbeat;
use serde::Serialize;

/// A beat older than this, of a process that is not stopped, is stale (beats come about once a
/// second).
pub const STALE_BEAT_NS: u64 = 3_000_000_000;
/// Supervisor events kept in a snapshot (the newest).
pub const EVENTS_SHOWN: usize = 12;

/// One look at a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Snapshot {
    pub run: RunFacts,
    pub totals: Totals,
    pub processes: Vec<ProcessRow>,
    pub map: SwarmMap,
    /// The newest supervisor events, oldest first.
    pub events: Vec<EventLine>,
}

/// What the run is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunFacts {
    pub folder: String,
    pub prefix: String,
    pub mode: String,
    pub rate_hz: f64,
    pub robots: usize,
    /// Its launcher is still running.
    pub live: bool,
    /// Seconds since the ticks started (none before the launcher said go).
    pub elapsed_s: Option<f64>,
    pub planned_s: f64,
}

/// The run's totals over its processes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Totals {
    pub processes: usize,
    /// Processes whose pid is alive (not a zombie).
    pub up: usize,
    pub steps: u64,
    pub deadline_misses: u64,
    pub samples_lost: u64,
    pub restarts: u64,
    pub rss_kb: u64,
    /// Robots in the newest graph and its edges (none without a graph).
    pub graph_members: Option<u32>,
    pub graph_edges: Option<usize>,
    pub graph_sequence: Option<u64>,
}

/// The swarm as the map draws it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SwarmMap {
    /// Q's vertices, counter-clockwise.
    pub region: Vec<[f64; 2]>,
    pub robots: Vec<MapRobot>,
    /// The newest graph's edges (empty without a graph).
    pub edges: Vec<[u32; 2]>,
}

/// A robot on the map, where its last beat put it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapRobot {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub up: bool,
    pub in_graph: bool,
}

/// A supervisor event, timed from the run's start.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EventLine {
    /// Milliseconds after the ticks started (negative: before).
    pub at_ms: Option<i64>,
    pub process: String,
    pub pid: u32,
    pub incarnation: u32,
    pub kind: String,
    pub detail: String,
}

/// What was read of one process.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProcessInput {
    pub name: String,
    pub beat: Option<Heartbeat>,
    /// Its rate from its last two distinct beats ([`rate_between`]).
    pub rate_hz: Option<f64>,
    /// /proc of the beat's pid: its state letter (`None`: gone), RSS and descriptors.
    pub proc_state: Option<char>,
    pub rss_kb: Option<u64>,
    pub descriptors: Option<u64>,
}

/// Steps per second from beat `older` to beat `newer` of the same process (same pid, time moved).
pub fn rate_between(older: &Heartbeat, newer: &Heartbeat) -> Option<f64> {
    let dt = newer.time_ns.checked_sub(older.time_ns).filter(|&dt| dt > 0)?;
    let steps = newer.steps.checked_sub(older.steps)?;
    (older.pid == newer.pid).then(|| steps as f64 * 1e9 / dt as f64)
}

/// Role and robot id of a process name (`robot-3`, `oracle`, `discovery`).
pub fn role_of(name: &str) -> (String, Option<u32>) {
    match name.strip_prefix("robot-").and_then(|id| id.parse().ok()) {
        Some(id) => ("robot".into(), Some(id)),
        None => (name.to_string(), None),
    }
}

/// Everything a snapshot is built from.
#[derive(Debug)]
pub struct Look<'a> {
    pub run: RunFacts,
    pub now_ns: u64,
    pub start_ns: Option<u64>,
    pub processes: &'a [ProcessInput],
    pub events: &'a [SupervisorEvent],
    pub graph: Option<&'a GraphFacts>,
    pub region: Vec<[f64; 2]>,
}

fn row(p: &ProcessInput, events: &[SupervisorEvent], now_ns: u64) -> ProcessRow {
    let (role, id) = role_of(&p.name);
    let mine = || events.iter().filter(|e| e.process == p.name);
    let restarts = mine().filter(|e| e.kind == "restart").count() as u64;
    let incarnation = mine().map(|e| u64::from(e.incarnation)).chain(p.beat.map(|b| b.incarnation)).max();
    let beat_age_ns = p.beat.map(|b| now_ns.saturating_sub(b.time_ns));
    let state = match (p.beat, ProcState::from_proc(p.proc_state)) {
        // Without a beat there is no pid to look at.
        (None, _) => ProcState::Starting,
        (Some(b), s) if s.is_up() && s != ProcState::Stopped => {
            if beat_age_ns.is_some_and(|a| a > STALE_BEAT_NS) {
                ProcState::Stale
            } else if b.flagged > 0 {
                ProcState::Flagged
            } else {
                s
            }
        }
        (_, s) => s,
    };
    let b = p.beat.unwrap_or_default();
    let robot = id.is_some();
    let up = state.is_up();
    ProcessRow {
        name: p.name.clone(),
        role,
        id,
        pid: p.beat.map(|b| b.pid),
        incarnation: incarnation.unwrap_or(0),
        state,
        steps: b.steps,
        rate_hz: p.rate_hz,
        deadline_misses: b.deadline_misses,
        lateness_p99_ns: (robot && b.lateness_p99_ns > 0).then_some(b.lateness_p99_ns),
        data_age_p50_ns: (robot && b.data_age_p50_ns > 0).then_some(b.data_age_p50_ns),
        neighbours: (p.beat.is_some() && p.name != "oracle").then_some(b.neighbours),
        samples_lost: b.samples_missed,
        rss_kb: p.rss_kb.filter(|_| up),
        descriptors: p.descriptors.filter(|_| up),
        restarts,
        beat_age_s: beat_age_ns.map(|a| a as f64 * 1e-9),
    }
}

impl Snapshot {
    /// The snapshot of `look`, its processes in the table's starting order (worst first).
    pub fn build(look: Look<'_>) -> Snapshot {
        let mut processes: Vec<ProcessRow> =
            look.processes.iter().map(|p| row(p, look.events, look.now_ns)).collect();
        let in_graph = |id: u32| look.graph.is_some_and(|g| g.member.binary_search(&id).is_ok());
        let mut robots: Vec<MapRobot> = look
            .processes
            .iter()
            .zip(&processes)
            .filter_map(|(p, r)| {
                let (x, y) = p.beat?.position();
                let id = r.id?;
                Some(MapRobot { id, x, y, up: r.state.is_up(), in_graph: in_graph(id) })
            })
            .collect();
        robots.sort_by_key(|r| r.id);
        crate::sort::sort(&mut processes, crate::sort::SortKey::default(), false);
        let totals = Totals {
            processes: processes.len(),
            up: processes.iter().filter(|p| p.pid.is_some() && p.state.is_up()).count(),
            steps: processes.iter().filter(|p| p.role == "robot").map(|p| p.steps).sum(),
            deadline_misses: processes.iter().map(|p| p.deadline_misses).sum(),
            samples_lost: processes.iter().map(|p| p.samples_lost).sum(),
            restarts: processes.iter().map(|p| p.restarts).sum(),
            rss_kb: processes.iter().filter_map(|p| p.rss_kb).sum(),
            graph_members: look.graph.map(|g| g.members),
            graph_edges: look.graph.map(|g| g.edges.len()),
            graph_sequence: look.graph.map(|g| g.sequence),
        };
        let map = SwarmMap {
            region: look.region,
            robots,
            edges: look.graph.map(|g| g.edges.clone()).unwrap_or_default(),
        };
        let skip = look.events.len().saturating_sub(EVENTS_SHOWN);
        let events = look.events[skip..]
            .iter()
            .map(|e| EventLine {
                at_ms: look.start_ns.map(|s| (e.at_ns as i128 - s as i128).div_euclid(1_000_000) as i64),
                process: e.process.clone(),
                pid: e.pid,
                incarnation: e.incarnation,
                kind: e.kind.clone(),
                detail: e.detail.clone(),
            })
            .collect();
        Snapshot { run: look.run, totals, processes, map, events }
    }
}
