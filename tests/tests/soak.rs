//! The soak and fault campaign of the real binaries: a realtime swarm of 100 robots for 60 s while
//! ten robots, the oracle and discovery are killed and restarted and a robot is frozen; every
//! invariant must hold, and nothing of the run may be left.

use covey_tests::{covey, read_json, shm_files_with_prefix, stderr, stdout, Scratch};

#[test]
fn a_swarm_survives_kills_restarts_and_a_freeze() {
    let dir = Scratch::new("soak");
    let out = dir.join("out");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "seed = 5\n\
         [restart]\npolicy = \"on-failure\"\ndelay_s = 1.0\nbackoff = 2.0\n\
         [kill_robots]\nfraction = 0.1\nfrom_s = 10\nto_s = 50\n\
         [[fault]]\nat_s = 20\naction = \"kill\"\nprocess = \"oracle\"\n\
         [[fault]]\nat_s = 32\naction = \"kill\"\nprocess = \"discovery\"\n\
         [[fault]]\nat_s = 42\naction = \"stop\"\nprocess = \"random-robot\"\nfor_s = 2\n",
    )
    .unwrap();
    let o = covey(
        &[
            "soak",
            "--preset",
            "paper-consensus",
            "--robots",
            "100",
            "--duration",
            "60s",
            "--rate-hz",
            "10",
            "--faults",
            plan.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    let report = read_json(&out.join("soak.json"));
    let invariants = report["invariants"].as_array().expect("soak.json lists its invariants");
    let failed: Vec<String> = invariants
        .iter()
        .filter(|i| i["ok"] != true)
        .map(|i| format!("{} = {} (limit {}): {}", i["name"], i["measured"], i["limit"], i["detail"]))
        .collect();
    assert!(
        failed.is_empty(),
        "failed invariants: {failed:#?}\nstdout: {}\nstderr: {}",
        stdout(&o),
        stderr(&o)
    );
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    assert_eq!(report["ok"], true);
    for i in invariants {
        for field in ["name", "measured", "limit", "ok", "detail"] {
            assert!(i.get(field).is_some(), "invariant without `{field}`: {i}");
        }
    }
    let names: Vec<&str> = invariants.iter().filter_map(|i| i["name"].as_str()).collect();
    for needed in [
        "samples-lost-on-live-links",
        "dead-robot-out-of-graph-s",
        "restarted-robots-not-rejoined",
        "oracle-recovery-s",
        "discovery-recovery-s",
        "rss-growth-kb",
        "fd-growth",
        "shm-files-open-growth",
        "shared-memory-left-after-exit",
        "unexpected-exits",
        "robots-finished",
    ] {
        assert!(names.contains(&needed), "no invariant {needed}: {names:?}");
    }

    // The faults happened and the swarm recovered from each.
    let events = report["supervisor_events"].as_array().unwrap();
    let count = |kind: &str, process: &str| {
        events
            .iter()
            .filter(|e| e["kind"] == kind && e["process"].as_str().unwrap().starts_with(process))
            .count()
    };
    assert_eq!(count("kill", "robot-"), 10);
    assert_eq!(count("kill", "oracle"), 1);
    assert_eq!(count("kill", "discovery"), 1);
    assert_eq!(count("stop", "robot-"), 1);
    assert_eq!(count("cont", "robot-"), 1);
    assert_eq!(count("restart", "robot-"), 10, "every killed robot is restarted");
    assert_eq!(count("restart", "oracle"), 1);
    assert_eq!(count("restart", "discovery"), 1);
    let recoveries = report["recoveries"].as_array().unwrap();
    assert_eq!(recoveries.len(), 13);
    for r in recoveries {
        assert!(r["recovered_after_s"].is_number(), "a fault without recovery: {r}");
    }
    let accounts = &report["accounts"];
    assert!(accounts["samples_received"].as_u64().unwrap() > 100 * 10 * 40, "{accounts}");
    assert_eq!(accounts["samples_rejected"], 0);

    // No churn of subscriptions after the faults: a robot holds about its Delaunay degree (6 on
    // average, 11 seen), not the dozens of transient neighbours that a graph refilled robot by
    // robot, or robots stepping on a partial view, once gave it.
    let series = std::fs::read_to_string(out.join("soak-process-series.csv")).unwrap();
    let most = series
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("robot-"))
        .filter_map(|l| l.rsplit(',').next()?.parse::<u64>().ok())
        .max()
        .expect("the series has the robots' subscriptions");
    assert!((1..=20).contains(&most), "a robot held {most} subscriptions at once");

    // The report, its figure and the time series are written; nothing of the run is left.
    for f in ["soak.md", "soak_timeline.png", "soak-timeline.csv", "soak-processes.csv", "summary.json"] {
        assert!(out.join(f).exists(), "{f} is missing");
    }
    let md = std::fs::read_to_string(out.join("soak.md")).unwrap();
    assert!(md.contains("every invariant holds"), "{md}");
    let prefix = report["iceoryx2_prefix"].as_str().unwrap();
    assert!(shm_files_with_prefix(prefix).is_empty(), "shared memory left");
    covey_tests::assert_run_cleaned_up(&out);
}

#[test]
fn a_robot_whose_heartbeat_stops_is_killed_and_restarted_by_the_policy() {
    let dir = Scratch::new("soak-watchdog");
    let out = dir.join("out");
    let mut child = covey_tests::spawn_covey(
        &[
            "soak",
            "--preset",
            "paper-consensus",
            "--robots",
            "10",
            "--duration",
            "25s",
            "--rate-hz",
            "20",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    covey_tests::wait_until_stepping(&mut child, &out, 3, 2000);
    // Frozen behind the supervisor's back (not by the plan): its heartbeat stops.
    let robot = covey_tests::robot_pid(&child, 3);
    nix::sys::signal::kill(robot, nix::sys::signal::SIGSTOP).unwrap();
    let status = child.wait().unwrap();
    let report = read_json(&out.join("soak.json"));
    let events = report["supervisor_events"].as_array().unwrap();
    let pid = robot.as_raw() as u64;
    let watchdog = events.iter().find(|e| e["kind"] == "watchdog" && e["pid"] == pid);
    assert!(
        watchdog.is_some_and(|e| e["detail"].as_str().unwrap().contains("heartbeat stopped")),
        "{events:#?}"
    );
    let restarted = events.iter().any(|e| e["kind"] == "restart" && e["process"] == "robot-3");
    assert!(restarted, "robot-3 was not restarted: {events:#?}");
    let finished =
        report["invariants"].as_array().unwrap().iter().find(|i| i["name"] == "robots-finished").unwrap();
    assert_eq!(finished["ok"], true, "{finished}");
    assert!(status.code().is_some(), "the soak ended by a signal");
    covey_tests::assert_run_cleaned_up(&out);
}
