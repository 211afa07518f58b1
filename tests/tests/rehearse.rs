//! `covey rehearse` of the real binaries: a bad manifest is refused with one line (exit 2); a
//! manifest with an impossible budget is a no-go (exit 1) that names exactly that budget, after
//! bringing the swarm up in order, killing and restarting a robot, and tearing it all down.

use covey_tests::{
    assert_edits_refused, assert_refused, covey, read_json, shm_files_with_prefix, stderr, stdout, Scratch,
};

const EXAMPLE: &str = include_str!("../../manifests/rehearsal-20.toml");

/// (case, edit of the example (find, replace), text the error must contain)
const BAD: &[(&str, (&str, &str), &str)] = &[
    ("syntax error", ("rate_hz = 50.0", "rate_hz = = 50.0"), "line 6"),
    ("unknown key", ("rate_hz = 50.0", "rate_hz = 50.0\nspeed = 3"), "unknown field `speed`"),
    ("wrong type", ("robots = 20", "robots = \"twenty\""), "robots"),
    ("zero rate", ("rate_hz = 50.0", "rate_hz = 0.0"), "rate_hz"),
    ("negative duration", ("duration_s = 60.0", "duration_s = -1.0"), "duration_s"),
    ("unknown cpu", ("cpus = [0, 1]", "cpus = [0, 4096]"), "process.robots.cpus"),
    (
        "fifo out of range",
        ("priority = { fifo = 20 }", "priority = { fifo = 200 }"),
        "process.robots.priority",
    ),
    (
        "nice out of range",
        ("priority = { fifo = 30 }", "priority = { nice = 40 }"),
        "process.oracle.priority",
    ),
    ("unknown priority", ("priority = { fifo = 20 }", "priority = \"urgent\""), "urgent"),
    (
        "order incomplete",
        ("order = [\"oracle\", \"discovery\", \"robots\"]", "order = [\"oracle\", \"robots\"]"),
        "startup.order",
    ),
    (
        "order repeated",
        ("order = [\"oracle\", \"discovery\", \"robots\"]", "order = [\"oracle\", \"oracle\", \"robots\"]"),
        "startup.order",
    ),
    (
        "zero ready timeout",
        ("ready_timeout_s = 30.0", "ready_timeout_s = 0.0"),
        "process.robots.ready_timeout_s",
    ),
    ("negative budget", ("robot_rss_mb = 32.0", "robot_rss_mb = -32.0"), "budgets.robot_rss_mb"),
    (
        "miss ratio above one",
        ("deadline_miss_ratio = 0.001", "deadline_miss_ratio = 2.0"),
        "budgets.deadline_miss_ratio",
    ),
    ("unknown preset", ("preset = \"paper-consensus\"", "preset = \"paper-nothing\""), "swarm.preset"),
    (
        "fault on a missing robot",
        ("process = \"robot-5\"", "process = \"robot-50\""),
        "faults.fault[0].process",
    ),
    ("fault after the end", ("at_s = 20.0", "at_s = 200.0"), "faults.fault[0].at_s"),
    ("unknown restart policy", ("policy = \"on-failure\"", "policy = \"sometimes\""), "sometimes"),
    ("missing budgets", ("[budgets]", "[unused]"), "budgets"),
];

#[test]
fn invalid_manifests_fail_with_one_line_naming_the_field() {
    let dir = Scratch::new("bad-manifests");
    assert_edits_refused(&dir, "rehearse", EXAMPLE, BAD);
    let o = covey(&["rehearse", "no-such-manifest.toml"], dir.path());
    assert_refused("missing manifest", &o, "no-such-manifest.toml");
}

#[test]
fn an_impossible_jitter_budget_is_a_no_go_that_names_it() {
    let dir = Scratch::new("rehearse");
    // The example, shorter and smaller, with every budget generous but a jitter p99 of 1 us.
    let manifest = EXAMPLE
        .replacen("robots = 20", "robots = 10", 1)
        .replacen("duration_s = 60.0", "duration_s = 14.0", 1)
        .replacen("at_s = 20.0", "at_s = 5.0", 1)
        .replacen("jitter_p99_us = 2000.0", "jitter_p99_us = 1.0", 1)
        .replacen("jitter_max_us = 80000.0", "jitter_max_us = 10000000.0", 1)
        .replacen("data_age_p99_ms = 60.0", "data_age_p99_ms = 10000.0", 1)
        .replacen("deadline_miss_ratio = 0.001", "deadline_miss_ratio = 1.0", 1)
        .replacen("leave_s = 1.0", "leave_s = 5.0", 1)
        .replacen("robot_rss_mb = 32.0", "robot_rss_mb = 1000.0", 1)
        .replacen("service_rss_mb = 64.0", "service_rss_mb = 1000.0", 1);
    let path = dir.join("impossible.toml");
    std::fs::write(&path, manifest).unwrap();
    let out = dir.join("out");
    let o = covey(&["rehearse", path.to_str().unwrap(), "--out", out.to_str().unwrap()], dir.path());
    let report = read_json(&out.join("rehearsal.json"));
    assert_eq!(o.status.code(), Some(1), "a no-go exits 1; stdout {} stderr {}", stdout(&o), stderr(&o));
    assert_eq!(report["go"], false);
    assert_eq!(report["failing"], serde_json::json!(["jitter-p99-us"]), "{report:#}");
    assert!(stderr(&o).contains("no-go: jitter-p99-us"), "{}", stderr(&o));
    let budgets = report["budgets"].as_array().unwrap();
    let names: Vec<&str> = budgets.iter().filter_map(|b| b["name"].as_str()).collect();
    for needed in [
        "startup-s",
        "robot-rss-mb",
        "jitter-p99-us",
        "data-age-p99-ms",
        "loop-allocations",
        "samples-lost",
        "leave-s",
    ] {
        assert!(names.contains(&needed), "no budget {needed}: {names:?}");
    }
    for b in budgets {
        for field in ["name", "limit", "measured", "ok"] {
            assert!(b.get(field).is_some(), "budget without `{field}`: {b}");
        }
    }
    let jitter = budgets.iter().find(|b| b["name"] == "jitter-p99-us").unwrap();
    assert!(jitter["measured"].as_f64().unwrap() > 1.0, "{jitter}");
    // The start-up went in the manifest's order, and the killed robot came back.
    let startup: Vec<&str> =
        report["startup"].as_array().unwrap().iter().filter_map(|s| s["part"].as_str()).collect();
    assert_eq!(startup, ["oracle", "discovery", "robots"]);
    let soak = read_json(&out.join("soak.json"));
    let restarted = soak["supervisor_events"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["kind"] == "restart" && e["process"] == "robot-5");
    assert!(restarted, "robot-5 was not restarted");
    // What took effect is reported for every role.
    for role in ["oracle", "discovery", "robot-0"] {
        assert!(
            report["settings_applied"][role]["scheduler"].is_string(),
            "{role}: {}",
            report["settings_applied"]
        );
    }
    // The machine was probed beside the swarm, at the robots' priority on each of their CPUs, and
    // covey's own latest wake-up is at most the latest of all.
    let probes = report["machine"]["probes"].as_array().expect("rehearsal.json has the machine's probes");
    assert_eq!(probes.len(), 2, "one probe per robot CPU: {probes:?}");
    for p in probes {
        assert!(p["wakes"].as_u64().unwrap() > 0, "{p}");
        assert_eq!(p["scheduler"], report["settings_applied"]["robot-0"]["scheduler"], "{p}");
    }
    let own = budgets.iter().find(|b| b["name"] == "jitter-max-us").unwrap();
    let latest = (0..10)
        .map(|i| read_json(&out.join(format!("processes/robot-{i}.json"))))
        .map(|c| c["wake_lateness"]["max_ns"].as_f64().unwrap() / 1e3)
        .fold(0.0, f64::max);
    let measured = own["measured"].as_f64().unwrap();
    assert!(measured > 0.0 && measured <= latest * 1.001, "own {measured} us, latest {latest} us");
    assert!(own["detail"].as_str().unwrap().contains("did not share"), "{own}");
    let md = std::fs::read_to_string(out.join("rehearsal.md")).unwrap();
    assert!(md.contains("NO-GO") && md.contains("jitter-p99-us"), "{md}");
    assert!(md.contains("## The machine meanwhile"), "{md}");
    assert!(shm_files_with_prefix(soak["iceoryx2_prefix"].as_str().unwrap()).is_empty());
    covey_tests::assert_run_cleaned_up(&out);
}

#[test]
fn a_recorded_rehearsal_runs_the_recorders_loop_with_the_manifests_settings() {
    let dir = Scratch::new("rehearse-recorder-rt");
    // Small and short; the verdict may be either on a busy machine: what the recorder applied
    // is what this test is about.
    let manifest = EXAMPLE
        .replacen("robots = 20", "robots = 6", 1)
        .replacen("duration_s = 60.0", "duration_s = 4.0", 1)
        .replacen("at_s = 20.0", "at_s = 2.0", 1)
        .replacen("[budgets]", "[process.recorder]\ncpus = [0]\npriority = { fifo = 35 }\n\n[budgets]", 1);
    let path = dir.join("recorded.toml");
    std::fs::write(&path, manifest).unwrap();
    let out = dir.join("out");
    let file = dir.join("rehearsal.mcap");
    let (p, o, f) = (path.display().to_string(), out.display().to_string(), file.display().to_string());
    let run = covey(&["rehearse", &p, "--out", &o, "--record", &f, "-q"], dir.path());
    assert!(matches!(run.status.code(), Some(0 | 1)), "a verdict: {:?}\n{}", run.status.code(), stderr(&run));
    let report = read_json(&out.join("rehearsal.json"));
    let requested = &report["settings_requested"]["recorder"];
    assert_eq!(*requested, serde_json::json!({"cpus": [0], "priority": {"fifo": 35}, "lock_memory": false}));
    // Read back by the recorder's receiving loop itself, and the same in its counters.
    let applied = &report["settings_applied"]["recorder"];
    assert_eq!(applied["cpus"], serde_json::json!([0]), "{applied}");
    let root = covey_tests::is_root();
    if root {
        assert_eq!(applied["scheduler"], "SCHED_FIFO 35", "{applied}");
    } else {
        assert!(applied["priority_error"].is_string(), "{applied}");
    }
    assert_eq!(read_json(&out.join("processes/recorder.json"))["rt"], *applied);
    // One machine: no bridge ran.
    assert!(report["settings_applied"]["bridge"].is_null(), "{}", report["settings_applied"]);
    let md = std::fs::read_to_string(out.join("rehearsal.md")).unwrap();
    assert!(md.contains("- recorder: {"), "{md}");
    assert!(file.exists(), "the recording was written");
    covey_tests::assert_run_cleaned_up(&out);
}
