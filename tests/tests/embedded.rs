//! The robot as an embedded process: no heap allocation in its realtime loop (counted by the
//! `covey` executable's counting allocator), heartbeats, bounded start-up when the oracle is not
//! there, and a restart of a killed robot into a running run.

use covey_tests::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn robot_counters(out: &Path, id: u32) -> serde_json::Value {
    read_json(&out.join("processes").join(format!("robot-{id}.json")))
}

fn beat_field(path: &Path, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let key = format!("{field}=");
    text.split_whitespace().find_map(|w| w.strip_prefix(key.as_str())?.parse().ok())
}

#[test]
fn a_realtime_swarm_allocates_nothing_in_its_control_loops() {
    let dir = Scratch::new("noalloc");
    let out = dir.join("rt");
    let robots = 10;
    // 125 Hz for 9 s: 1125 steps per robot.
    Covey::run("paper-consensus", &out)
        .mode("realtime")
        .flag("rate-hz", 125)
        .duration(9)
        .flag("robots", robots)
        .succeeds(dir.path());
    for id in 0..robots {
        let c = robot_counters(&out, id);
        let steps = c["steps"].as_u64().unwrap();
        assert!(steps >= 1000, "robot {id} ran only {steps} steps: {c}");
        assert_loop_allocates_nothing_of_its_own(id, &c, steps);
        // Every tick is timed by phase, in the loop's order, once per phase per tick, and the
        // controller's phase took time.
        let phases = c["tick_phases"].as_array().expect("tick_phases");
        let names: Vec<&str> = phases.iter().map(|p| p["phase"].as_str().unwrap()).collect();
        assert_eq!(
            names,
            [
                "wake-up",
                "graph handling",
                "receive and checks",
                "oracle",
                "record",
                "controller",
                "publish",
                "subscriptions",
                "heartbeats"
            ]
        );
        assert!(phases.iter().all(|p| p["count"].as_u64() == Some(steps)), "robot {id}: {phases:?}");
        let controller = &phases[5];
        assert!(controller["total_ns"].as_u64().unwrap() > 0, "robot {id}: {controller}");
        assert!(controller["p50_ns"].as_u64() <= controller["p99_ns"].as_u64());
        // Real-time settings are recorded (none asked: inherited scheduler, nothing refused).
        assert!(c["rt"]["scheduler"].as_str().is_some_and(|s| s.starts_with("SCHED_")), "{c}");
        assert_eq!(c["incarnation"], 0);
        // The last heartbeat carries the final count.
        let beat = out.join("processes").join(format!("robot-{id}.beat"));
        assert_eq!(beat_field(&beat, "steps"), Some(steps), "robot {id}'s last beat");
        assert_eq!(beat_field(&beat, "pid"), c["pid"].as_u64());
    }
    let oracle = read_json(&out.join("processes").join("oracle.json"));
    assert!(oracle["rt"].is_object(), "the oracle records its settings: {oracle}");
    let answered = beat_field(&out.join("processes").join("oracle.beat"), "steps").unwrap();
    assert!(answered > 0 && answered <= oracle["steps"].as_u64().unwrap());
    assert_run_cleaned_up(&out);
}

/// A run spec for a robot started alone: prefix of this test process (so no sweep takes it),
/// a short connect timeout.
fn lone_spec(dir: &Scratch, timeout_s: f64) -> (PathBuf, String) {
    let prefix = format!("cvy{}x{:08x}_", std::process::id(), 0x0e_b0_01u32);
    // Start from a real spec so the scenario is complete: one written by `covey run --duration 0.05`.
    let seed_out = dir.join("seed");
    Covey::run("paper-consensus", &seed_out).duration(0.05).flag("robots", 4).succeeds(dir.path());
    let mut spec = read_json(&seed_out.join("processes").join("run.json"));
    let lone = dir.join("lone");
    std::fs::create_dir_all(&lone).unwrap();
    spec["prefix"] = prefix.clone().into();
    spec["dir"] = lone.display().to_string().into();
    spec["connect_timeout_s"] = timeout_s.into();
    let path = lone.join("run.json");
    std::fs::write(&path, serde_json::to_string_pretty(&spec).unwrap()).unwrap();
    (path, prefix)
}

#[test]
fn a_robot_that_cannot_reach_the_oracle_gives_up_with_one_clear_line() {
    let dir = Scratch::new("unreachable");
    let (spec, prefix) = lone_spec(&dir, 1.5);
    let mut child = Command::new(covey_bin())
        .args(["robot", "--spec", spec.to_str().unwrap(), "--id", "0"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            reap(&mut child);
            panic!("a robot without an oracle did not give up within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let err = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
    assert_eq!(status.code(), Some(1), "a failed start-up exits 1: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {err}");
    assert!(lines[0].contains("could not reach the sensor oracle"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!spec.with_file_name("robot-0.ready").exists(), "it never claimed to be ready");
    let left = shm_files_with_prefix(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// The run's start time as robot 0 (phase 0) sees it: its beat's time minus the ticks passed.
fn start_estimate(out: &Path, rate_hz: f64) -> u64 {
    let beat = out.join("processes").join("robot-0.beat");
    let time = beat_field(&beat, "time_ns").unwrap();
    let tick = beat_field(&beat, "tick").unwrap();
    time - (tick as f64 * 1e9 / rate_hz) as u64
}

#[test]
fn a_killed_robot_restarted_with_a_new_incarnation_resumes_and_steps_again() {
    let dir = Scratch::new("restart");
    let out = dir.join("run");
    let rate = 50.0;
    let mut launcher = Covey::run("paper-consensus", &out)
        .mode("realtime")
        .flag("rate-hz", rate)
        .duration(14)
        .flag("robots", 8)
        .spawn(dir.path());
    let victim_id = 3;
    wait_until_stepping(&mut launcher, &out, victim_id, 5_000);
    let processes = out.join("processes");
    let beat = processes.join(format!("robot-{victim_id}.beat"));
    let victim = robot_pid(&launcher, victim_id);
    nix::sys::signal::kill(victim, nix::sys::signal::SIGKILL).unwrap();
    // Resume from the record: the restarted robot reads a spec that says so.
    let mut spec = read_json(&processes.join("run.json"));
    spec["resume"] = true.into();
    let resume_spec = processes.join("run-resume.json");
    std::fs::write(&resume_spec, serde_json::to_string_pretty(&spec).unwrap()).unwrap();
    std::fs::remove_file(processes.join(format!("robot-{victim_id}.ready"))).unwrap();
    let mut restarted = Command::new(covey_bin())
        .args([
            "robot",
            "--spec",
            resume_spec.to_str().unwrap(),
            "--id",
            &victim_id.to_string(),
            "--incarnation",
            "1",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let ready = processes.join(format!("robot-{victim_id}.ready"));
    wait_for("the restarted robot's ready file", Duration::from_secs(30), || {
        assert!(restarted.try_wait().unwrap().is_none(), "the restarted robot exited during start-up");
        ready.exists()
    });
    let start = start_estimate(&out, rate);
    writeln!(restarted.stdin.take().unwrap(), "go {start}").unwrap();
    // It beats with its own pid and its steps grow.
    let pid = u64::from(restarted.id());
    wait_for("the restarted robot to step", Duration::from_secs(20), || {
        beat_field(&beat, "pid") == Some(pid) && beat_field(&beat, "steps").is_some_and(|s| s >= 2)
    });
    let first = beat_field(&beat, "steps").unwrap();
    wait_for("its steps to grow", Duration::from_secs(20), || {
        beat_field(&beat, "steps").is_some_and(|s| s > first + 40)
    });
    let sent = beat_field(&beat, "samples_sent").unwrap();
    assert!(sent > first, "it publishes: {sent} samples sent");
    let tick = beat_field(&beat, "tick").unwrap();
    assert!(beat_field(&beat, "ticks_skipped").unwrap() > 0, "it joined the run's clock at tick {tick}");
    // End it cleanly before the run ends, then let the run finish.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(restarted.id() as i32), nix::sys::signal::SIGTERM)
        .unwrap();
    let status = restarted.wait().unwrap();
    let err = std::io::read_to_string(restarted.stderr.take().unwrap()).unwrap();
    assert!(status.success(), "the restarted robot failed: {err}");
    assert!(launcher.wait().unwrap().success(), "the run did not complete");
    let c = robot_counters(&out, victim_id);
    assert_eq!(c["incarnation"], 1);
    assert_eq!(c["loop_allocations"].as_u64(), Some(0), "{}", c["loop_allocations_by_part"]);
    let resumed = c["resumed_from_step"].as_u64().expect("it resumed from its record");
    assert!(resumed > 0);
    // One record: one header, whole lines, steps ascending across the restart, and the first
    // line of the new incarnation at the resumed position.
    let record = std::fs::read_to_string(processes.join(format!("robot-{victim_id}.csv"))).unwrap();
    assert_eq!(record.lines().filter(|l| l.starts_with("step")).count(), 1);
    let rows: Vec<Vec<f64>> =
        record.lines().skip(1).map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
    let at = rows.iter().position(|r| r[0] as u64 == resumed).expect("the resumed step is recorded");
    let next = &rows[at + 1];
    assert!(next[0] as u64 > resumed, "steps ascend across the restart");
    assert_eq!(&next[1..], &rows[at][1..], "the restart begins where the record ended");
    assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]), "steps ascend");
    let summary = read_json(&out.join("summary.json"));
    let failed = summary["failed_processes"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "only the killed incarnation failed: {failed:?}");
    assert_run_cleaned_up(&out);
}
