//! What discovery holds: per robot its latest states and where it stands in the graph, and the
//! process's ports, graph buffer and accounts.

use covey_core::Point;
use covey_node::counters::{ProcessCounters, SequenceTracker};
use covey_node::heartbeat::HeartbeatWriter;
use covey_node::links::lockstep::Barrier;
use covey_node::links::{GraphPublisher, Links, Local, StateSubscriber, Wake};
use covey_node::scenario::Scenario;
use covey_wire::{GraphSample, STATE_FINISHED};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// One accepted state of a robot.
#[derive(Clone, Copy)]
pub(crate) struct Seen {
    pub step: u64,
    pub position: Point,
    pub publish_ns: u64,
    pub flags: u16,
}

/// One robot as discovery knows it.
pub(crate) struct Member {
    pub sub: StateSubscriber<Local>,
    pub sequence: SequenceTracker,
    pub recent: [Option<Seen>; 3],
    /// In the graph.
    pub member: bool,
    /// Has been in the graph before (a later join is a rejoin and is logged).
    pub ever_member: bool,
    /// Its process is gone (until samples with another pid come: it was restarted).
    pub dead: bool,
    /// The process id its samples carry (0 until the first).
    pub pid: u32,
    pub last_seen_ns: u64,
    /// It runs on this host. A mirrored robot's samples carry the local bridge's pid, so a dead
    /// pid says the bridge died; the robot's own host going away shows only as silence.
    pub local: bool,
}

impl Member {
    pub fn at_step(&self, k: u64) -> Option<Seen> {
        self.recent.iter().flatten().find(|s| s.step == k).copied()
    }
    pub fn newest(&self) -> Option<Seen> {
        self.recent.iter().flatten().max_by_key(|s| s.step).copied()
    }
    pub fn finished(&self) -> bool {
        self.newest().is_some_and(|s| s.flags & STATE_FINISHED != 0)
    }
}

/// The discovery process.
pub(crate) struct Discovery {
    pub scenario: Scenario,
    /// Discovery's one thread owns every port: the single-threaded variant (no mutex per call).
    pub links: Links<Local>,
    pub publisher: GraphPublisher<Local>,
    /// The same graphs for the recorder (a deep buffer; see covey_wire's `graph_tap`).
    pub tap: GraphPublisher<Local>,
    pub wake: Wake<Local>,
    pub members: Vec<Member>,
    pub counters: ProcessCounters,
    /// The membership log, appended to as events happen (so a crash loses none).
    pub events: std::fs::File,
    pub beat: HeartbeatWriter,
    pub last_beat_ns: u64,
    pub epoch_sequence: u64,
    pub last_liveness_ns: u64,
    pub stop: Arc<AtomicBool>,
    /// Lockstep wakes the robots for each graph; realtime robots read the newest at their tick.
    pub notify_robots: bool,
    /// The graph being published (kept, not rebuilt, between epochs).
    pub graph: Box<GraphSample>,
    /// The lists of the graph being built: every robot's neighbours, and by robot id where its
    /// list is in them (none: not a member).
    pub lists: (Vec<u32>, Vec<Option<(usize, usize)>>),
    /// When the run started (robots that never spoke count as quiet from here).
    pub started_ns: u64,
    /// Lockstep: the barrier the robots announce their states at (discovery asks the oracle
    /// there itself when a death left a step's count short).
    pub lockstep: Option<Barrier>,
    /// Lockstep: how long to spin for the oracle's mark before sleeping (0 on one core).
    pub oracle_spin_ns: u64,
    /// Lockstep on one host: how long to spin for the last robot's announcement of a step once
    /// it is the only one to come (0 on one core).
    pub near_spin_ns: u64,
    /// Lockstep with a recorder: graphs still wait for it (false once it fell behind by
    /// [`crate::loops::RECORDER_WAIT_NS`]: then its losses are counted, not prevented).
    pub recorder_waits: bool,
    /// Realtime: when the first robot was heard (the gathering window runs from here), and how
    /// many robots had been heard, and since when.
    pub first_heard_ns: Option<u64>,
    pub heard: (usize, u64),
    /// Lockstep across hosts: where this host's bridge lists the remote robots it knows gone
    /// (`bridge-<h>.gone`; see `membership`).
    pub gone: Option<std::path::PathBuf>,
}

impl Discovery {
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}
