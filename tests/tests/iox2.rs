//! Seen by iceoryx2's own tools: a run writes the iceoryx2 config it uses
//! (`processes/iceoryx2.toml`, and `processes/config/iceoryx2.toml` where `iox2` looks), and
//! `iox2 service list` and `iox2 node list` run in `processes/` list the run's services and nodes.
//! Needs `iox2` (`cargo install iceoryx2-cli --version 0.10.0`, which .ci/run does).

use covey_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The `iox2` executable: on PATH, or where `cargo install` puts it.
fn iox2() -> PathBuf {
    let on_path =
        std::env::var_os("PATH").into_iter().flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>());
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cargo")));
    on_path
        .chain(cargo_home.map(|c| c.join("bin")))
        .map(|d| d.join("iox2"))
        .find(|p| p.is_file())
        .expect("iox2 is not installed: `cargo install iceoryx2-cli --version 0.10.0` (.ci/run installs it)")
}

/// `iox2 <args>` run in `dir`, its own folder first on PATH (it runs `iox2-service`, `iox2-node`).
fn iox2_in(dir: &Path, args: &[&str]) -> String {
    let bin = iox2();
    let path = std::env::join_paths(
        std::iter::once(bin.parent().unwrap().to_path_buf())
            .chain(std::env::var_os("PATH").iter().flat_map(std::env::split_paths)),
    )
    .unwrap();
    let o = Command::new(&bin).args(args).current_dir(dir).env("PATH", path).output().expect("iox2 starts");
    assert!(o.status.success(), "iox2 {args:?} failed: {}", stderr(&o));
    stdout(&o)
}

#[test]
fn iox2_lists_the_services_and_nodes_of_a_running_swarm() {
    let dir = Scratch::new("iox2");
    let out = dir.join("run");
    let mut run = Covey::run("paper-consensus", &out)
        .mode("realtime")
        .flag("robots", 4)
        .flag("rate-hz", 50)
        .duration(60)
        .spawn(dir.path());
    wait_until_stepping(&mut run, &out, 3, 300);
    let processes = out.join("processes");
    let config = std::fs::read_to_string(processes.join("iceoryx2.toml")).unwrap();
    let prefix = read_json(&processes.join("run.json"))["prefix"].as_str().unwrap().to_string();
    assert!(config.contains(&prefix), "the config names the run's prefix: {config}");

    let services = iox2_in(&processes, &["service", "list"]);
    let nodes = iox2_in(&processes, &["node", "list"]);
    // Ask the run to stop before judging, so a failed assertion leaves nothing running.
    let pid = nix::unistd::Pid::from_raw(run.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::SIGTERM).unwrap();
    let status = run.wait().unwrap();

    for service in
        std::iter::once("covey/graph".to_string()).chain((0..4).map(|i| format!("covey/robot/{i}/state")))
    {
        let listed = format!("PublishSubscribe(\"{service}\")");
        assert!(services.contains(&listed), "iox2 service list lacks {service}:\n{services}");
    }
    assert!(services.contains("RequestResponse(\"covey/oracle"), "the oracle's service:\n{services}");
    for node in ["oracle", "discovery", "robot-0", "robot-3"] {
        assert!(nodes.contains(&format!("\"{node}\"")), "iox2 node list lacks {node}:\n{nodes}");
    }
    // And the same tool outside the run's folder sees none of it.
    let elsewhere = iox2_in(dir.path(), &["service", "list"]);
    assert!(!elsewhere.contains("covey/graph"), "{elsewhere}");

    assert!(status.code().is_some(), "the run ended by a signal");
    let left = shm_files_with_prefix(&prefix);
    assert!(left.is_empty(), "shared memory of the run is left: {left:?}");
}
