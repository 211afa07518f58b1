//! The swarm as processes (`covey run`): lockstep identity with the simulator, one process per
//! robot, realtime convergence, a robot killed mid-run, concurrent runs, clean teardown.

use covey_tests::*;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn run_and_simulate(dir: &Scratch, preset: &str, duration: &str, seed: &str) -> (PathBuf, PathBuf) {
    let run_out = dir.join(&format!("run-{preset}-{seed}"));
    let sim_out = dir.join(&format!("sim-{preset}-{seed}"));
    Covey::run(preset, &run_out).mode("lockstep").duration(duration).seed(seed).succeeds(dir.path());
    Covey::simulate(preset, &sim_out).duration(duration).seed(seed).succeeds(dir.path());
    (run_out, sim_out)
}

#[test]
fn lockstep_runs_are_byte_identical_to_the_simulator() {
    let dir = Scratch::new("lockstep");
    for preset in ["paper-consensus", "paper-basic"] {
        let (run, sim) = run_and_simulate(&dir, preset, "2", "47");
        let a = std::fs::read(run.join("trajectory.csv")).unwrap();
        let b = std::fs::read(sim.join("trajectory.csv")).unwrap();
        assert_eq!(a.len(), b.len(), "{preset}: trajectory.csv differs in length");
        assert!(a == b, "{preset}: trajectory.csv of covey run differs from covey simulate");
        let steps = read_json(&run.join("summary.json"))["steps"].as_u64();
        assert_eq!(steps, Some(200), "{preset}: 2 s at dt = 0.01");
        assert_run_cleaned_up(&run);
    }
}

#[test]
fn every_robot_is_its_own_process_and_realtime_converges() {
    let dir = Scratch::new("realtime");
    let out = dir.join("rt");
    let mut child = Covey::run("paper-consensus", &out)
        .mode("realtime")
        .flag("rate-hz", 100)
        .duration(8)
        .spawn(dir.path());
    // While the run is up, the launcher has one child per robot (plus oracle and discovery).
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut most = 0;
    while Instant::now() < deadline && child.try_wait().unwrap().is_none() {
        let robots: Vec<u32> = children_of(child.id())
            .into_iter()
            // Robots run the robot role's own executable, built beside covey.
            .filter(|(_, cmd)| {
                cmd.split(' ').next().is_some_and(|exe| exe.ends_with("/covey-robot")) && cmd.contains("--id")
            })
            .map(|(pid, _)| pid)
            .collect();
        most = most.max(robots.len());
        if most == 20 {
            let mut unique = robots.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), 20, "20 distinct robot PIDs");
            assert!(!unique.contains(&child.id()) && !unique.contains(&std::process::id()));
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(most, 20, "the launcher never had 20 robot processes at once");
    let status = child.wait().unwrap();
    assert!(status.success(), "covey run failed");
    let summary = read_json(&out.join("summary.json"));
    let first = summary["initial_metrics"]["param_err"].as_f64().unwrap();
    let last = final_metric(&summary, "param_err");
    assert!(last * 10.0 <= first, "realtime consensus did not converge 10x: {first} -> {last}");
    assert_eq!(summary["mode"], "realtime");
    assert_eq!(summary["robot_totals"]["samples_rejected"], 0);
    assert_run_cleaned_up(&out);
}

#[test]
fn a_robot_killed_mid_run_leaves_the_graph_within_a_second() {
    let dir = Scratch::new("fault");
    for mode in ["realtime", "lockstep"] {
        let out = dir.join(mode);
        let duration = if mode == "realtime" { "5" } else { "12" };
        let mut child = Covey::run("paper-consensus", &out).mode(mode).duration(duration).spawn(dir.path());
        // Wait until robot 7 is stepping, then kill it.
        wait_until_stepping(&mut child, &out, 7, 20_000);
        let victim = robot_pid(&child, 7);
        let killed_at = monotonic_ns();
        nix::sys::signal::kill(victim, nix::sys::signal::SIGKILL).unwrap();
        let status = child.wait().unwrap();
        assert!(status.success(), "{mode}: the run did not complete after the kill");
        let summary = read_json(&out.join("summary.json"));
        let events = summary["membership_events"].as_array().unwrap();
        let left = events
            .iter()
            .find(|e| e["robot"] == 7 && e["kind"] == "left")
            .unwrap_or_else(|| panic!("{mode}: discovery never noticed robot 7 leave: {events:?}"));
        let noticed = left["at_ns"].as_u64().unwrap();
        let after = noticed.saturating_sub(killed_at);
        assert!(after < 1_000_000_000, "{mode}: robot 7 left the graph {after} ns after the kill");
        let failed = summary["failed_processes"].as_array().unwrap();
        assert_eq!(failed.len(), 1, "{mode}: only the victim failed: {failed:?}");
        // The others ran to the end.
        let steps = summary["steps"].as_u64().unwrap();
        assert!(steps >= 400, "{mode}: the run stopped at step {steps}");
        assert_run_cleaned_up(&out);
    }
}

#[test]
fn two_runs_at_the_same_time_do_not_interfere() {
    let dir = Scratch::new("concurrent");
    let outs = [dir.join("a"), dir.join("b")];
    let seeds = ["5", "6"];
    let mut children: Vec<_> = outs
        .iter()
        .zip(seeds)
        .map(|(out, seed)| Covey::run("paper-consensus", out).duration(1.5).seed(seed).spawn(dir.path()))
        .collect();
    for c in &mut children {
        assert!(c.wait().unwrap().success(), "a concurrent run failed");
    }
    for (out, seed) in outs.iter().zip(seeds) {
        let sim = dir.join(&format!("sim-{seed}"));
        Covey::simulate("paper-consensus", &sim).duration(1.5).seed(seed).succeeds(dir.path());
        assert!(
            std::fs::read(out.join("trajectory.csv")).unwrap()
                == std::fs::read(sim.join("trajectory.csv")).unwrap(),
            "run with seed {seed} was disturbed by the other"
        );
        assert_run_cleaned_up(out);
    }
    let p: Vec<String> =
        outs.iter().map(|o| read_json(&o.join("summary.json"))["iceoryx2_prefix"].to_string()).collect();
    assert_ne!(p[0], p[1], "two runs shared a prefix");
}

#[test]
fn sigterm_to_the_launcher_shuts_everything_down_cleanly() {
    let dir = Scratch::new("sigterm");
    let out = dir.join("run");
    let mut child = Covey::run("paper-consensus", &out).mode("realtime").duration(60).spawn(dir.path());
    wait_until_stepping(&mut child, &out, 0, 10_000);
    let pids: Vec<u32> = children_of(child.id()).into_iter().map(|(p, _)| p).collect();
    assert_eq!(pids.len(), 22, "20 robots, the oracle and discovery");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), nix::sys::signal::SIGTERM).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "an interrupted run says so in its exit code");
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["interrupted"], true);
    assert_eq!(
        summary["failed_processes"].as_array().map(Vec::len),
        Some(0),
        "every child exited 0: {summary}"
    );
    let steps = summary["steps"].as_u64().unwrap();
    assert!(steps > 0 && steps < 6000, "the outputs hold what was recorded before the stop ({steps} steps)");
    let rows = std::fs::read_to_string(out.join("trajectory.csv")).unwrap().lines().count();
    assert!(rows > 20, "trajectory.csv holds the recorded steps");
    for pid in pids {
        assert!(!covey_node::procfs::exists(pid), "child {pid} is still alive");
    }
    assert_run_cleaned_up(&out);
}

#[test]
fn resources_of_a_crashed_earlier_run_are_removed_at_start() {
    // A file named like a covey run's shared memory whose launcher no longer exists.
    let dead_pid = (4_000_000..4_194_000u32).find(|&p| !covey_node::procfs::exists(p)).unwrap();
    let stale = std::path::PathBuf::from(format!("/dev/shm/cvy{dead_pid}x00000000_stale_test_file"));
    std::fs::write(&stale, b"left by a crash").unwrap();
    let dir = Scratch::new("stale");
    let out = dir.join("run");
    let o = covey(
        &[
            "run",
            "--preset",
            "paper-consensus",
            "--duration",
            "0.2",
            "--out",
            out.to_str().unwrap(),
            "--no-figures",
        ],
        dir.path(),
    );
    let gone = !stale.exists();
    let _ = std::fs::remove_file(&stale);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(gone, "the stale resource {} survived the start of a run", stale.display());
    // (Which run's sweep removed it is not asserted: tests run in parallel and every run sweeps.)
    assert_run_cleaned_up(&out);
}

#[test]
fn a_frozen_robot_goes_silent_rejoins_and_skips_the_periods_it_missed() {
    let dir = Scratch::new("sigstop");
    let out = dir.join("run");
    let mut child = Covey::run("paper-consensus", &out).mode("realtime").duration(6).spawn(dir.path());
    wait_until_stepping(&mut child, &out, 4, 10_000);
    let frozen = robot_pid(&child, 4);
    nix::sys::signal::kill(frozen, nix::sys::signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    nix::sys::signal::kill(frozen, nix::sys::signal::SIGCONT).unwrap();
    assert!(child.wait().unwrap().success(), "the run did not complete");
    let summary = read_json(&out.join("summary.json"));
    let events: Vec<(u64, String)> = summary["membership_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["robot"].as_u64().unwrap(), e["kind"].as_str().unwrap().to_string()))
        .collect();
    assert!(events.contains(&(4, "silent".into())), "robot 4 never went silent: {events:?}");
    assert!(events.contains(&(4, "joined".into())), "robot 4 never rejoined: {events:?}");
    let robot4 = summary["processes"].as_array().unwrap().iter().find(|p| p["robot"] == 4).unwrap();
    assert!(
        robot4["ticks_skipped"].as_u64().unwrap() >= 100,
        "the missed periods were not skipped: {robot4}"
    );
    assert!(summary["failed_processes"].as_array().unwrap().is_empty());
    assert_run_cleaned_up(&out);
}
