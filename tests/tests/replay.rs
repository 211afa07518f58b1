//! `covey replay` through the binary: a recording of a lockstep paper-consensus run rebuilt by
//! `--to` into the run's own trajectory.csv and metrics.csv, byte for byte; the recording
//! republished under a fresh prefix, `covey top` attached to the replay's folder, and SIGINT
//! ending it with its shared memory removed; bad input refused in one line.

use covey_tests::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

/// A lockstep run of paper-consensus recorded to `<dir>/run.mcap` (its outputs in `<dir>/run`).
fn recorded_run(dir: &Scratch, robots: usize, seconds: &str) -> std::path::PathBuf {
    let file = dir.join("run.mcap");
    Covey::run("paper-consensus", &dir.join("run"))
        .mode("lockstep")
        .flag("robots", robots)
        .duration(seconds)
        .seed(11)
        .flag("record", file.display())
        .succeeds(dir.path());
    file
}

#[test]
fn replay_to_rebuilds_the_lockstep_run_s_outputs_byte_for_byte() {
    let dir = Scratch::new("replay-to");
    let file = recorded_run(&dir, 20, "2");
    let rebuilt = dir.join("rebuilt");
    let o = covey(&["replay", file.to_str().unwrap(), "--to", rebuilt.to_str().unwrap()], dir.path());
    assert!(o.status.success(), "covey replay --to failed: {}", stderr(&o));
    for name in ["trajectory.csv", "metrics.csv"] {
        let run = std::fs::read(dir.join("run").join(name)).unwrap();
        let again = std::fs::read(rebuilt.join(name)).unwrap();
        assert_eq!(run.len(), again.len(), "{name}: lengths differ");
        assert!(run == again, "{name} rebuilt from the recording differs from the run's");
    }
    assert!(rebuilt.join("fig3_trajectories.png").is_file(), "the figures, as gather draws them");
    assert!(stdout(&o).contains("rebuilt 200 steps"), "{}", stdout(&o));
}

#[test]
fn a_replay_is_watched_by_covey_top_and_sigint_ends_it_cleanly() {
    let dir = Scratch::new("replay-top");
    let file = recorded_run(&dir, 6, "3");
    let out = dir.join("replay");
    // A hundredth of the recorded speed: the 300 lockstep steps (well under a second recorded)
    // take long enough for covey top's two looks; SIGINT ends it before.
    let mut replay = spawn_covey(
        &["replay", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--speed", "0.01", "-q"],
        dir.path(),
    );
    let beat = out.join("processes").join("robot-5.beat");
    wait_for("the replay's beats", Duration::from_secs(60), || {
        assert!(replay.try_wait().unwrap().is_none(), "the replay ended early");
        covey_node::heartbeat::Heartbeat::read(&beat).is_some()
    });
    let prefix = read_json(&out.join("processes").join("run.json"))["prefix"].as_str().unwrap().to_string();
    let o = covey(&["top", out.to_str().unwrap(), "--once", "--json"], dir.path());
    let interrupt =
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(replay.id() as i32), nix::sys::signal::SIGINT);
    let ended = replay.wait_with_output().unwrap();
    interrupt.unwrap();
    assert!(o.status.success(), "covey top failed: {}", stderr(&o));
    let snap: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(snap["run"]["live"], true, "{:#}", snap["run"]);
    assert_eq!(snap["run"]["prefix"], prefix.as_str());
    assert_eq!(snap["map"]["robots"].as_array().unwrap().len(), 6, "{:#}", snap["map"]);
    assert_eq!(snap["totals"]["graph_members"], 6, "the replayed graph, through covey/graph");

    assert_eq!(ended.status.code(), Some(0), "{}", stderr(&ended));
    let said = stdout(&ended);
    assert!(said.contains(&prefix) && said.contains("interrupted after"), "{said}");
    let left = shm_files_with_prefix(&prefix);
    assert!(left.is_empty(), "the replay left shared memory: {left:?}");
}

/// An MCAP file with one foreign channel and, if given, a `covey.run` metadata record.
fn mcap_with(path: &Path, run: Option<BTreeMap<String, String>>) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
    let ch = w.add_channel(0, "/chatter", "json", &BTreeMap::new()).unwrap();
    let header = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 0, publish_time: 0 };
    w.write_to_known_channel(&header, b"{}").unwrap();
    if let Some(metadata) = run {
        w.write_metadata(&mcap::records::Metadata { name: "covey.run".into(), metadata }).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn bad_recordings_and_flags_are_refused_in_one_line() {
    let dir = Scratch::new("replay-bad");
    std::fs::write(dir.join("notes.mcap"), "not a recording\n").unwrap();
    mcap_with(&dir.join("foreign.mcap"), None);
    let scenario = covey_node::scenario::load_preset("paper-consensus").unwrap();
    let old = BTreeMap::from([
        ("scenario_json".to_string(), serde_json::to_string(&scenario).unwrap()),
        ("mode".to_string(), "lockstep".to_string()),
        ("rate_hz".to_string(), "100".to_string()),
        ("layout_version".to_string(), "1".to_string()),
        ("covey_version".to_string(), "0.0.1".to_string()),
    ]);
    mcap_with(&dir.join("old.mcap"), Some(old));
    let to = dir.join("out");
    let to = to.to_str().unwrap();
    for (case, args, expect) in [
        ("a missing file", vec!["missing.mcap"], "cannot read missing.mcap"),
        ("a file that is not MCAP", vec!["notes.mcap"], "notes.mcap is not an MCAP file"),
        ("an MCAP without covey.run", vec!["foreign.mcap"], "no `covey.run` metadata"),
        ("an older layout", vec!["old.mcap", "--to", to], "recorded with sample layout version 1"),
        ("a speed of zero", vec!["old.mcap", "--speed", "0"], "--speed must be positive"),
        ("--to beside --speed", vec!["old.mcap", "--to", to, "--speed", "2"], "--speed"),
    ] {
        let args: Vec<&str> = std::iter::once("replay").chain(args).collect();
        assert_refused(case, &covey(&args, dir.path()), expect);
    }
    assert!(!dir.join("out").exists(), "nothing was written");
}
