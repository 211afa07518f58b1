//! Recordings written here with the mcap crate per docs/RECORDING.md, from a real simulation's
//! states, then read back: rebuilt outputs, refusals, and a subscriber of the republished states.

use super::recording::{state_topic, ENCODING, GRAPH_SCHEMA, GRAPH_TOPIC, RUN_METADATA, STATE_SCHEMA};
use super::*;
use crate::report::{self, SimulateOptions};
use crate::simulate::Simulator;
use covey_node::links::Links;
use covey_node::scenario::{load_preset, Overrides, Scenario};
use covey_wire::bytes::{self, graph_bytes, state_bytes};
use covey_wire::{GraphSample, RobotStateSample, LAYOUT_VERSION};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// What to write into a recording.
struct Fixture {
    layout: u16,
    run_metadata: bool,
    state_schema: &'static str,
    /// The step's log_time spacing, ns.
    log_step_ns: u64,
}

const FINE: Fixture = Fixture {
    layout: LAYOUT_VERSION,
    run_metadata: true,
    state_schema: STATE_SCHEMA,
    log_step_ns: 10_000_000,
};

fn scratch(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("covey-replay-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn scenario(robots: usize, seconds: f64) -> Scenario {
    let file = load_preset("paper-consensus").unwrap();
    Scenario::new(file, Overrides { duration: Some(seconds), robots: Some(robots), seed: Some(3) }).unwrap()
}

fn schema_text(name: &str, layout: u16, size: usize) -> String {
    format!("covey-repr-c 1\ntype {name}\nlayout_version {layout}\nsize {size}\nendianness little-endian\n")
}

/// Simulates `sc` and records it as `covey simulate --record` would; returns the recorded state
/// bytes of each robot, in order.
fn record(sc: &Scenario, path: &std::path::Path, f: &Fixture) -> Vec<Vec<Vec<u8>>> {
    let out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd));
    let mut w = mcap::Writer::with_options(out, opts).unwrap();
    let size = bytes::STATE_BYTES;
    let state_schema =
        w.add_schema(f.state_schema, ENCODING, schema_text(STATE_SCHEMA, f.layout, size).as_bytes()).unwrap();
    let graph_text = schema_text(GRAPH_SCHEMA, f.layout, bytes::GRAPH_BYTES);
    let graph_schema = w.add_schema(GRAPH_SCHEMA, ENCODING, graph_text.as_bytes()).unwrap();
    let none = BTreeMap::new();
    let n = sc.robots();
    let channels: Vec<u16> = (0..n as u32)
        .map(|i| w.add_channel(state_schema, &state_topic(i), ENCODING, &none).unwrap())
        .collect();
    let graph = w.add_channel(graph_schema, GRAPH_TOPIC, ENCODING, &none).unwrap();
    let other = w.add_channel(0, "/covey/log", "json", &none).unwrap();
    let counters = w.add_channel(0, recording::COUNTERS_TOPIC, "json", &none).unwrap();
    if f.run_metadata {
        let metadata = BTreeMap::from([
            ("scenario_json".to_string(), serde_json::to_string(&sc.file).unwrap()),
            ("mode".to_string(), "simulate".to_string()),
            ("layout_version".to_string(), f.layout.to_string()),
            ("covey_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ]);
        w.write_metadata(&mcap::records::Metadata { name: RUN_METADATA.into(), metadata }).unwrap();
    }
    let mut sent = vec![Vec::new(); n];
    let start = 1_700_000_000_000_000_000u64;
    Simulator::new(sc, 1)
        .run(|snap| {
            let log_time = start + snap.step * f.log_step_ns;
            let header = |channel_id, sequence: u64| mcap::records::MessageHeader {
                channel_id,
                sequence: sequence as u32,
                log_time,
                publish_time: log_time,
            };
            let mut g = Box::new(GraphSample::empty(n as u32));
            g.set_lists((0..n).map(|i| Some(snap.graph.neighbours(i))));
            (g.epoch, g.sequence) = (snap.step, snap.step);
            w.write_to_known_channel(&header(graph, snap.step), &graph_bytes(&g)).unwrap();
            for (i, st) in snap.states.iter().enumerate() {
                let mut s = RobotStateSample::new(i as u32, sc.basis.len());
                (s.step, s.sequence, s.publish_time_ns) = (snap.step, snap.step, log_time);
                s.position = [st.position.x, st.position.y];
                s.estimate[..sc.basis.len()].copy_from_slice(st.estimate.as_slice());
                let b = state_bytes(&s);
                w.write_to_known_channel(&header(channels[i], snap.step), &b).unwrap();
                sent[i].push(b);
            }
            w.write_to_known_channel(&header(other, snap.step), b"{}").unwrap();
            let row = format!(
                r#"{{"processes":[{{"name":"robot-1","pid":1,"deadline_misses":{},"lateness_p99_ms":1.5}}]}}"#,
                snap.step
            );
            w.write_to_known_channel(&header(counters, snap.step), row.as_bytes()).unwrap();
        })
        .unwrap();
    w.finish().unwrap();
    sent
}

#[test]
fn the_rebuilt_outputs_are_the_simulation_s_bytes() {
    let dir = scratch("rebuild");
    let sc = scenario(6, 0.5);
    let simulated = dir.join("simulated");
    report::simulate(
        &sc,
        &SimulateOptions { out: simulated.clone(), threads: 1, figures: false, quiet: true },
    )
    .unwrap();
    let path = dir.join("run.mcap");
    record(&sc, &path, &FINE);
    let rec = Recording::open(&path).unwrap();
    assert_eq!((rec.mode, rec.scenario.robots(), rec.samples), (RecordedMode::Simulate, 6, Some(51 * 7)));
    let rebuilt = dir.join("rebuilt");
    let r = rebuild(&rec, &rebuilt, false).unwrap();
    assert_eq!(r.steps, sc.steps);
    for file in ["trajectory.csv", "metrics.csv"] {
        let (a, b) =
            (std::fs::read(simulated.join(file)).unwrap(), std::fs::read(rebuilt.join(file)).unwrap());
        assert!(a.len() > 1000 && a == b, "{file} differs");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_recordings_are_refused_in_one_line_naming_the_file() {
    let dir = scratch("bad");
    let sc = scenario(3, 0.05);
    let open = |name: &str| Recording::open(&dir.join(name)).unwrap_err().to_string();
    let mut cases = vec![(open("missing.mcap"), "cannot read")];
    std::fs::write(dir.join("text.mcap"), "not a recording\n").unwrap();
    cases.push((open("text.mcap"), "is not an MCAP file"));
    record(&sc, &dir.join("bare.mcap"), &Fixture { run_metadata: false, ..FINE });
    cases.push((open("bare.mcap"), "is not a covey recording: it has no `covey.run` metadata"));
    record(&sc, &dir.join("old.mcap"), &Fixture { layout: LAYOUT_VERSION + 1, ..FINE });
    let layout = format!("layout version {}; this covey reads version {LAYOUT_VERSION}", LAYOUT_VERSION + 1);
    cases.push((open("old.mcap"), &layout));
    record(&sc, &dir.join("foreign.mcap"), &Fixture { state_schema: "ros::Pose", ..FINE });
    cases.push((open("foreign.mcap"), "channel `/covey/robot/0/state` has schema `ros::Pose`"));
    let good = std::fs::read(dir.join("bare.mcap")).unwrap();
    std::fs::write(dir.join("cut.mcap"), &good[..good.len() / 2]).unwrap();
    cases.push((open("cut.mcap"), ""));
    for (err, expect) in &cases {
        assert!(err.contains(expect) && err.contains(dir.to_str().unwrap()), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_subscriber_sees_the_recorded_states_in_order_with_their_bytes() {
    let dir = scratch("republish");
    let sc = scenario(4, 0.2);
    let path = dir.join("run.mcap");
    // 40 ms between steps: the subscriber below has 8 samples (320 ms) of slack.
    let sent = record(&sc, &path, &Fixture { log_step_ns: 40_000_000, ..FINE });
    let rec = Recording::open(&path).unwrap();
    let opts =
        ReplayOptions { out: dir.join("replay"), pace: Pace::Recorded { speed: 1.0 }, wait_subscribers: 1 };
    let stop = AtomicBool::new(false);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|s| {
        let replay = s.spawn(|| {
            republish(&rec, &opts, &stop, &mut |prefix, _| tx.send(prefix.to_string()).unwrap(), &mut |_| {})
        });
        let prefix = covey_node::transport::RunPrefix::parse(&rx.recv().unwrap()).unwrap();
        let links = Links::open(&prefix, 4, "test").unwrap();
        let subs: Vec<_> = (0..4).map(|i| links.state_subscriber(i).unwrap()).collect();
        let mut got = vec![Vec::new(); 4];
        let mut receive = || {
            for (i, sub) in subs.iter().enumerate() {
                while let Some(sample) = sub.receive().unwrap() {
                    got[i].push(state_bytes(sample.payload()));
                }
            }
        };
        while !replay.is_finished() {
            receive();
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        receive();
        let outcome = replay.join().unwrap().unwrap();
        assert_eq!(got, sent, "every state, in order, with its recorded bytes");
        assert_eq!((outcome.states, outcome.graphs, outcome.interrupted), (4 * 21, 21, false));
        assert!(outcome.leftover.is_empty(), "{:?}", outcome.leftover);
        let spec = covey_node::RunSpec::load(&dir.join("replay/processes/run.json")).unwrap();
        assert_eq!(spec.prefix, outcome.prefix);
        let beat =
            covey_node::heartbeat::Heartbeat::read(&dir.join("replay/processes/robot-3.beat")).unwrap();
        assert_eq!((beat.steps, beat.samples_sent, beat.pid), (20, 21, std::process::id()));
        let beat =
            covey_node::heartbeat::Heartbeat::read(&dir.join("replay/processes/robot-1.beat")).unwrap();
        assert_eq!((beat.deadline_misses, beat.lateness_p99_ns), (20, 1_500_000), "from /covey/counters");
        assert!(rec.has_counters);
    });
    std::fs::remove_dir_all(&dir).unwrap();
}
