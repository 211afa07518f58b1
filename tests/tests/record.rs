//! `--record FILE.mcap`: a lockstep paper-consensus run recorded by the recorder process and read
//! back by an independent reader (the Python `mcap` package, tests/py/read_mcap.py): every
//! channel has its schema, the message counts are the run's steps, the SceneUpdate and Log
//! messages validate against foxglove's published JSON schemas, the metrics are metrics.csv's
//! rows bit for bit, and no sample was lost. `simulate --record` writes the same channels.

use covey_tests::{assert_refused, assert_run_cleaned_up, covey, read_json, Covey, Scratch};
use std::path::Path;
use std::process::Command;

/// The reader's view of a recording.
fn read_back(file: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("py").join("read_mcap.py");
    let o = Command::new("python3").arg(&script).arg(file).output().expect("python3 runs");
    assert!(
        o.status.success(),
        "the mcap reader failed (pip install mcap jsonschema): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("the reader prints JSON")
}

/// metrics.csv's rows: (step, [six metrics]).
fn metrics_csv(out: &Path) -> Vec<(u64, Vec<f64>)> {
    let text = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col =
        |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let names = ["true_pos_err", "est_pos_err", "lyapunov", "param_err", "disagreement", "cost_h"];
    let cols: Vec<usize> = names.iter().map(|n| col(n)).collect();
    let step = col("step");
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[step].parse().unwrap(), cols.iter().map(|&c| f[c].parse().unwrap()).collect())
        })
        .collect()
}

fn check_common(v: &serde_json::Value, robots: usize, steps: u64, mode: &str) {
    assert_eq!(v["problems"].as_array().unwrap().len(), 0, "problems: {}", v["problems"]);
    assert_eq!(v["compression"], serde_json::json!(["zstd"]));
    assert!(v["chunks"].as_u64().unwrap() > 0, "a chunk index");
    for i in 0..robots {
        let topic = format!("/covey/robot/{i}/state");
        assert_eq!(v["channels"][&topic]["schema"], "covey::RobotStateSample");
        assert_eq!(v["channels"][&topic]["encoding"], "covey-repr-c");
        assert_eq!(v["counts"][&topic].as_u64(), Some(steps + 1), "{topic}: steps 0..={steps}");
        assert_eq!(v["statistics"][&topic], v["counts"][&topic], "the summary's statistics agree");
    }
    assert_eq!(v["channels"]["/covey/scene"]["schema"], "foxglove.SceneUpdate");
    assert_eq!(v["schemas"]["foxglove.SceneUpdate"]["encoding"], "jsonschema");
    let state_schema = v["schemas"]["covey::RobotStateSample"]["data"].as_str().unwrap();
    assert!(state_schema.contains(&format!("layout_version {}", covey_wire::LAYOUT_VERSION)));
    assert!(state_schema.contains(&format!("size {}", std::mem::size_of::<covey_wire::RobotStateSample>())));
    assert!(state_schema.contains("little-endian"));
    let run = &v["metadata"]["covey.run"];
    assert_eq!(run["mode"], mode);
    assert_eq!(run["layout_version"], covey_wire::LAYOUT_VERSION.to_string());
    let scenario: serde_json::Value = serde_json::from_str(run["scenario_json"].as_str().unwrap()).unwrap();
    assert_eq!(scenario["name"], "paper-consensus");
}

fn check_metrics_are_the_csv(v: &serde_json::Value, out: &Path) {
    let rows = metrics_csv(out);
    let recorded = v["metrics"].as_array().unwrap();
    assert_eq!(recorded.len(), rows.len(), "one metrics message per row of metrics.csv");
    let names = [
        "true_position_error",
        "estimated_position_error",
        "lyapunov",
        "parameter_error",
        "disagreement",
        "cost",
    ];
    for (m, (step, values)) in recorded.iter().zip(&rows) {
        assert_eq!(m["step"].as_u64(), Some(*step));
        for (name, want) in names.iter().zip(values) {
            let got: f64 = m[*name].as_str().expect("a number as text").parse().expect("a number");
            assert_eq!(got.to_bits(), want.to_bits(), "step {step}: {name}: {got} against {want}");
        }
    }
}

#[test]
fn a_lockstep_run_recorded_reads_back_whole() {
    let dir = Scratch::new("record-lockstep");
    let out = dir.join("run");
    let file = dir.join("run.mcap");
    let duration = 2.0;
    Covey::run("paper-consensus", &out)
        .duration(duration)
        .flag("record", file.display())
        .succeeds(dir.path());
    assert_run_cleaned_up(&out);
    let summary = read_json(&out.join("summary.json"));
    let steps = summary["steps"].as_u64().expect("summary.json has steps");
    let robots = summary["robots"].as_u64().expect("summary.json has robots") as usize;
    let v = read_back(&file);
    check_common(&v, robots, steps, "lockstep");
    assert_eq!(v["metadata"]["covey.run"]["rate_hz"], "100");
    let rec = &v["recorder"];
    assert_eq!(rec["lost"], 0, "the recorder lost samples: {rec}");
    // Discovery's graphs: one per step in lockstep (graph k lets the robots take step k+1),
    // every one recorded: graphs wait for the recorder.
    assert_eq!(v["counts"]["/covey/graph"].as_u64(), Some(steps), "graphs: {rec}");
    // Scenes at 20 Hz of scenario time: every 5th step of dt = 0.01 s, steps 0..=steps.
    assert_eq!(v["counts"]["/covey/scene"].as_u64(), Some(steps / 5 + 1));
    check_metrics_are_the_csv(&v, &out);
    assert_eq!(rec["queue_full"], 0);
    assert_eq!(rec["states"].as_u64(), Some((steps + 1) * robots as u64));
}

#[test]
fn a_simulation_recorded_has_the_same_channels() {
    let dir = Scratch::new("record-simulate");
    let out = dir.join("sim");
    let file = dir.join("sim.mcap");
    Covey::simulate("paper-consensus", &out)
        .duration(1.0)
        .flag("record", file.display())
        .succeeds(dir.path());
    let summary = read_json(&out.join("summary.json"));
    let steps = summary["steps"].as_u64().unwrap();
    let v = read_back(&file);
    check_common(&v, 20, steps, "simulate");
    assert!(v["metadata"]["covey.run"].get("rate_hz").is_none(), "simulate has no rate");
    assert_eq!(v["counts"]["/covey/graph"].as_u64(), Some(steps + 1));
    check_metrics_are_the_csv(&v, &out);
}

#[test]
fn bad_recording_flags_are_refused() {
    let dir = Scratch::new("record-bad");
    let o =
        covey(&["simulate", "--preset", "paper-consensus", "--record", "/no/such/dir/x.mcap"], dir.path());
    assert_refused("a file in a missing folder", &o, "--record");
    let o = covey(&["run", "--preset", "paper-consensus", "--foxglove", "localhost"], dir.path());
    assert_refused("an address without a port", &o, "--foxglove");
}
