//! `--foxglove ADDR:PORT`: a realtime swarm served live; a small Foxglove WebSocket client
//! (tests/py/foxglove_client.py, over the Python `websockets` package) connects while the run
//! goes, subscribes to the scene and metrics channels and decodes their messages.

use covey_tests::{assert_run_cleaned_up, wait_for, Covey, Scratch};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    l.local_addr().expect("an address").port()
}

#[test]
fn a_live_run_is_seen_by_a_foxglove_client() {
    let dir = Scratch::new("foxglove-live");
    let out = dir.join("run");
    let addr = format!("127.0.0.1:{}", free_port());
    let mut run = Covey::run("paper-consensus", &out)
        .mode("realtime")
        .duration(15)
        .flag("foxglove", &addr)
        .spawn(dir.path());
    wait_for("the live server to listen", Duration::from_secs(60), || {
        assert!(run.try_wait().expect("the run can be polled").is_none(), "the run ended early");
        std::net::TcpStream::connect(&addr).is_ok()
    });
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("py").join("foxglove_client.py");
    let o = Command::new("python3")
        .arg(&script)
        .args([addr.as_str(), "3", "30", "/covey/scene", "/covey/metrics"])
        .output()
        .expect("python3 runs");
    let still_running = run.try_wait().expect("the run can be polled").is_none();
    assert!(
        o.status.success(),
        "the client failed (pip install websockets): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("the client prints JSON");
    let done = run.wait_with_output().expect("the run ends");
    assert!(done.status.success(), "the run failed: {}", String::from_utf8_lossy(&done.stderr));
    assert!(still_running, "the messages were decoded while the run went");
    let scene = &v["topics"]["/covey/scene"];
    assert_eq!(scene["schema"], "foxglove.SceneUpdate");
    assert_eq!(scene["encoding"], "json");
    assert!(scene["messages"].as_u64().unwrap() >= 3, "scene messages: {v}");
    let entities = scene["last"]["entities"].as_array().expect("a SceneUpdate has entities");
    let robots = entities.iter().find(|e| e["id"] == "robots").expect("the robots entity");
    assert_eq!(robots["spheres"].as_array().map(Vec::len), Some(20), "every robot drawn");
    let metrics = &v["topics"]["/covey/metrics"];
    assert!(metrics["messages"].as_u64().unwrap() >= 3, "metrics messages: {v}");
    let err = metrics["last"]["parameter_error"].as_f64().expect("a numeric parameter error");
    assert!(err.is_finite() && err > 0.0);
    assert!(metrics["last"]["disagreement"].is_f64());
    assert_run_cleaned_up(&out);
}
