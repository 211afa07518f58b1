//! Snapshots built from fixed beats, /proc facts, events and a graph; the sort orders; the JSON.

mod common;

use common::{snapshot, NOW_NS};
use covey_top::snapshot::{rate_between, role_of, ProcState, ProcessRow, EVENTS_SHOWN};
use covey_top::sort::{sort, SortKey};

fn row<'a>(rows: &'a [ProcessRow], name: &str) -> &'a ProcessRow {
    rows.iter().find(|r| r.name == name).unwrap_or_else(|| panic!("no row {name}"))
}

fn names(rows: &[ProcessRow]) -> Vec<&str> {
    rows.iter().map(|r| r.name.as_str()).collect()
}

#[test]
fn each_row_takes_its_beat_its_proc_facts_and_its_restarts() {
    let s = snapshot();
    let r0 = row(&s.processes, "robot-0");
    assert_eq!(
        (r0.role.as_str(), r0.id, r0.pid, r0.state),
        ("robot", Some(0), Some(103), ProcState::Running)
    );
    assert_eq!((r0.steps, r0.deadline_misses, r0.samples_lost, r0.neighbours), (500, 2, 1, Some(2)));
    assert_eq!((r0.lateness_p99_ns, r0.data_age_p50_ns), (Some(1_500_000), Some(9_000_000)));
    assert_eq!((r0.rss_kb, r0.descriptors, r0.rate_hz), (Some(16_000), Some(40), Some(50.0)));
    assert!((r0.beat_age_s.unwrap() - 0.4).abs() < 1e-9);
    // Killed and restarted: the new pid, incarnation 1 and one restart.
    let r1 = row(&s.processes, "robot-1");
    assert_eq!((r1.pid, r1.incarnation, r1.restarts, r1.state), (Some(201), 1, 1, ProcState::Sleeping));
    // Alive but its beat is 5 s old: hung.
    assert_eq!(row(&s.processes, "robot-2").state, ProcState::Stale);
    let r3 = row(&s.processes, "robot-3");
    assert_eq!((r3.state, r3.pid, r3.neighbours, r3.rss_kb), (ProcState::Starting, None, None, None));
    // Not a robot: no loop percentiles; the oracle has no neighbours, discovery counts members.
    let oracle = row(&s.processes, "oracle");
    assert_eq!(
        (oracle.role.as_str(), oracle.id, oracle.lateness_p99_ns, oracle.neighbours),
        ("oracle", None, None, None)
    );
    assert_eq!(row(&s.processes, "discovery").neighbours, Some(3));
}

#[test]
fn proc_states_and_beats_combine() {
    use covey_top::snapshot::{Look, ProcessInput, Snapshot};
    let look = |state: Option<char>, fields: &str| {
        let p = [ProcessInput {
            name: "robot-9".into(),
            beat: Some(common::beat(&format!("time_ns={} pid=5 {fields}", NOW_NS - 1))),
            proc_state: state,
            ..Default::default()
        }];
        let s = Snapshot::build(Look {
            run: common::run_facts(),
            now_ns: NOW_NS,
            start_ns: None,
            processes: &p,
            events: &[],
            graph: None,
            region: vec![],
        });
        s.processes[0].state
    };
    assert_eq!(look(Some('S'), "flagged=1"), ProcState::Flagged);
    assert_eq!(look(Some('T'), "flagged=1"), ProcState::Stopped, "a frozen process is stopped first");
    assert_eq!(look(Some('Z'), ""), ProcState::Zombie);
    assert_eq!(look(None, ""), ProcState::Exited);
    assert_eq!(look(Some('D'), ""), ProcState::Sleeping);
    assert!(ProcState::Stopped.is_up() && !ProcState::Zombie.is_up());
}

#[test]
fn totals_sum_the_rows_and_name_the_graph() {
    let s = snapshot();
    let t = &s.totals;
    assert_eq!((t.processes, t.up), (6, 5));
    assert_eq!(t.steps, 500 + 120 + 300, "robot steps only");
    assert_eq!((t.deadline_misses, t.samples_lost, t.restarts), (9, 1, 1));
    assert_eq!(t.rss_kb, 8_000 + 11_000 + 16_000 + 15_000 + 15_500);
    assert_eq!((t.graph_members, t.graph_edges, t.graph_sequence), (Some(3), Some(3), Some(77)));
}

#[test]
fn the_map_has_each_robot_where_its_beat_put_it_and_the_graph_edges() {
    let m = snapshot().map;
    let at: Vec<(u32, f64, f64, bool, bool)> =
        m.robots.iter().map(|r| (r.id, r.x, r.y, r.up, r.in_graph)).collect();
    assert_eq!(at, [(0, 0.25, 0.25, true, true), (1, 0.75, 0.25, true, true), (2, 0.5, 0.75, true, true)]);
    assert_eq!(m.edges, [[0, 1], [0, 2], [1, 2]]);
    assert_eq!(m.region.len(), 4);
}

#[test]
fn events_are_the_newest_timed_from_the_start() {
    let s = snapshot();
    let at: Vec<(Option<i64>, &str)> = s.events.iter().map(|e| (e.at_ms, e.kind.as_str())).collect();
    assert_eq!(at, [(Some(4000), "exit"), (Some(4500), "restart"), (Some(4600), "ready")]);
    // Only the newest are kept.
    let many: Vec<_> = (0..30).map(|i| common::event(f64::from(i), "robot-0", 1, 0, "kill", "")).collect();
    let p = common::processes();
    let s = covey_top::Snapshot::build(covey_top::snapshot::Look {
        run: common::run_facts(),
        now_ns: NOW_NS,
        start_ns: Some(common::START_NS),
        processes: &p,
        events: &many,
        graph: None,
        region: vec![],
    });
    assert_eq!(s.events.len(), EVENTS_SHOWN);
    assert_eq!(s.events.last().unwrap().at_ms, Some(29_000));
    assert_eq!(s.totals.graph_members, None);
    assert!(s.map.edges.is_empty() && s.map.robots.iter().all(|r| !r.in_graph));
}

#[test]
fn rates_need_two_beats_of_one_process() {
    let a = common::beat("time_ns=1000000000 pid=7 steps=100");
    let b = common::beat("time_ns=2000000000 pid=7 steps=150");
    assert_eq!(rate_between(&a, &b), Some(50.0));
    assert_eq!(rate_between(&a, &a), None, "time did not move");
    let other = common::beat("time_ns=2000000000 pid=8 steps=3");
    assert_eq!(rate_between(&a, &other), None, "a new incarnation starts counting again");
    assert_eq!(role_of("robot-12"), ("robot".to_string(), Some(12)));
    assert_eq!(role_of("discovery"), ("discovery".to_string(), None));
}

#[test]
fn the_default_order_is_worst_state_first_then_restarts_and_misses() {
    let s = snapshot();
    assert_eq!(names(&s.processes), ["robot-2", "robot-3", "robot-1", "robot-0", "oracle", "discovery"]);
}

#[test]
fn each_column_sorts_worst_first_and_reverses() {
    let mut rows = snapshot().processes;
    let order = |rows: &mut Vec<ProcessRow>, key, reversed| {
        sort(rows, key, reversed);
        names(rows).into_iter().map(str::to_string).collect::<Vec<_>>()
    };
    assert_eq!(
        order(&mut rows, SortKey::Name, false),
        ["oracle", "discovery", "robot-0", "robot-1", "robot-2", "robot-3"]
    );
    assert_eq!(order(&mut rows, SortKey::Misses, false)[..2], ["robot-2", "robot-0"]);
    // Fewest steps first (robot-3 has none: 0 steps).
    assert_eq!(order(&mut rows, SortKey::Steps, false)[..2], ["robot-3", "robot-1"]);
    // Unknown values go last either way round.
    assert_eq!(order(&mut rows, SortKey::Lateness, false)[..3], ["robot-1", "robot-0", "oracle"]);
    // The slowest first; equal rates in process order.
    assert_eq!(order(&mut rows, SortKey::Rate, false)[..4], ["robot-1", "discovery", "robot-0", "oracle"]);
    assert_eq!(order(&mut rows, SortKey::Rate, false).last().unwrap(), "robot-3");
    assert_eq!(order(&mut rows, SortKey::Restarts, false)[0], "robot-1");
    assert_eq!(order(&mut rows, SortKey::Incarnation, false)[0], "robot-1");
    assert_eq!(order(&mut rows, SortKey::Rss, false)[0], "robot-0");
    assert_eq!(order(&mut rows, SortKey::Neighbours, false)[..2], ["robot-0", "robot-1"]);
    assert_eq!(order(&mut rows, SortKey::Pid, false)[..2], ["oracle", "discovery"]);
    let worst = order(&mut rows, SortKey::Misses, false);
    let best = order(&mut rows, SortKey::Misses, true);
    assert_eq!(best, worst.into_iter().rev().collect::<Vec<_>>());
}

#[test]
fn sort_keys_walk_the_columns_and_wrap() {
    assert_eq!(SortKey::default(), SortKey::State);
    assert_eq!(SortKey::State.next(), SortKey::Steps);
    assert_eq!(SortKey::Name.previous(), SortKey::Restarts);
    assert_eq!(SortKey::Restarts.next(), SortKey::Name);
    let mut k = SortKey::Name;
    for _ in 0..SortKey::ALL.len() {
        k = k.next();
    }
    assert_eq!(k, SortKey::Name);
}

#[test]
fn the_json_names_every_field() {
    let v = serde_json::to_value(snapshot()).unwrap();
    let p = &v["processes"][0];
    assert_eq!(p["name"], "robot-2");
    assert_eq!(p["state"], "stale");
    for key in [
        "role",
        "id",
        "pid",
        "incarnation",
        "steps",
        "rate_hz",
        "deadline_misses",
        "lateness_p99_ns",
        "data_age_p50_ns",
        "neighbours",
        "samples_lost",
        "rss_kb",
        "descriptors",
        "restarts",
        "beat_age_s",
    ] {
        assert!(p.get(key).is_some(), "no {key} in {p}");
    }
    assert_eq!(v["run"]["mode"], "realtime");
    assert_eq!(v["totals"]["restarts"], 1);
    assert_eq!(v["map"]["edges"][2], serde_json::json!([1, 2]));
    assert_eq!(v["map"]["robots"][1]["x"], 0.75);
    assert_eq!(v["events"][1]["kind"], "restart");
    let starting = v["processes"].as_array().unwrap().iter().find(|p| p["name"] == "robot-3").unwrap();
    assert!(starting["pid"].is_null() && starting["state"] == "starting");
}
