//! A fixed run for the tests: beats as the processes write them, /proc facts, supervisor events
//! and a graph, so that every snapshot they build is known.

#![allow(dead_code)]

use covey_node::heartbeat::{Heartbeat, HEARTBEAT_BYTES};
use covey_top::graph::GraphFacts;
use covey_top::run::SupervisorEvent;
use covey_top::snapshot::{Look, ProcessInput, RunFacts, Snapshot};

/// The clock of the look, ns.
pub const NOW_NS: u64 = 100_000_000_000;
/// The run's start, ns.
pub const START_NS: u64 = 90_000_000_000;

/// A beat line as a process writes it (padded to the file's size), read back as a reader does.
pub fn beat(fields: &str) -> Heartbeat {
    let mut line = format!("beat1 {fields} end");
    line.push_str(&" ".repeat(HEARTBEAT_BYTES - 1 - line.len()));
    line.push('\n');
    Heartbeat::parse(&line).expect("a whole beat")
}

fn input(
    name: &str,
    beat: Option<Heartbeat>,
    rate: Option<f64>,
    state: Option<char>,
    rss_kb: u64,
) -> ProcessInput {
    ProcessInput {
        name: name.to_string(),
        beat,
        rate_hz: rate,
        proc_state: state,
        rss_kb: state.map(|_| rss_kb),
        descriptors: state.map(|_| 40),
    }
}

/// Five processes: the oracle and discovery fine, robot-0 fine, robot-1 killed and restarted
/// (its new incarnation beating), robot-2 hung (its beat 5 s old), robot-3 not beaten yet.
pub fn processes() -> Vec<ProcessInput> {
    let t = NOW_NS - 400_000_000;
    vec![
        input("oracle", Some(beat(&format!("time_ns={t} pid=101 steps=9000 tick=9000"))), Some(400.0), Some('S'), 8_000),
        input(
            "discovery",
            Some(beat(&format!("time_ns={t} pid=102 steps=500 tick=500 neighbours=3 edges=3 subscriptions=4"))),
            Some(50.0),
            Some('S'),
            11_000,
        ),
        input(
            "robot-0",
            Some(beat(&format!(
                "time_ns={t} pid=103 steps=500 tick=500 deadline_misses=2 samples_missed=1 neighbours=2 \
                 lateness_p99_ns=1500000 data_age_p50_ns=9000000 x_micro=250000 y_micro=250000"
            ))),
            Some(50.0),
            Some('R'),
            16_000,
        ),
        input(
            "robot-1",
            Some(beat(&format!(
                "time_ns={t} pid=201 steps=120 tick=500 neighbours=2 incarnation=1 lateness_p99_ns=4000000 \
                 data_age_p50_ns=8000000 x_micro=750000 y_micro=250000"
            ))),
            Some(49.0),
            Some('S'),
            15_000,
        ),
        input(
            "robot-2",
            Some(beat(&format!(
                "time_ns={} pid=105 steps=300 tick=300 deadline_misses=7 neighbours=2 x_micro=500000 y_micro=750000",
                NOW_NS - 5_000_000_000
            ))),
            None,
            Some('S'),
            15_500,
        ),
        input("robot-3", None, None, None, 0),
    ]
}

pub fn event(
    at_s: f64,
    process: &str,
    pid: u32,
    incarnation: u32,
    kind: &str,
    detail: &str,
) -> SupervisorEvent {
    SupervisorEvent {
        at_ns: START_NS.wrapping_add_signed((at_s * 1e9) as i64),
        process: process.into(),
        pid,
        incarnation,
        kind: kind.into(),
        detail: detail.into(),
    }
}

/// robot-1 killed at 4 s and restarted.
pub fn events() -> Vec<SupervisorEvent> {
    vec![
        event(4.0, "robot-1", 104, 0, "exit", "ended by signal 9"),
        event(4.5, "robot-1", 201, 1, "restart", "incarnation 1"),
        event(4.6, "robot-1", 201, 1, "ready", ""),
    ]
}

/// The graph of robots 0, 1 and 2: a triangle.
pub fn graph() -> GraphFacts {
    GraphFacts {
        sequence: 77,
        epoch: 500,
        members: 3,
        member: vec![0, 1, 2],
        edges: vec![[0, 1], [0, 2], [1, 2]],
        overflowed: false,
    }
}

pub fn run_facts() -> RunFacts {
    RunFacts {
        folder: "covey-out/fixed".into(),
        prefix: "cvy42x0000beef_".into(),
        mode: "realtime".into(),
        rate_hz: 50.0,
        robots: 4,
        live: true,
        elapsed_s: Some(10.0),
        planned_s: 30.0,
    }
}

/// The snapshot of the fixed run.
pub fn snapshot() -> Snapshot {
    let processes = processes();
    let events = events();
    let graph = graph();
    Snapshot::build(Look {
        run: run_facts(),
        now_ns: NOW_NS,
        start_ns: Some(START_NS),
        processes: &processes,
        events: &events,
        graph: Some(&graph),
        region: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
    })
}
