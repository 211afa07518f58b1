//! Across hosts, emulated on this machine (`covey run --hosts N`): lockstep in network
//! namespaces and on loopback ports gives `covey simulate`'s bytes, also when one host is
//! stopped for longer than a host was once allowed to be silent; nothing is left after the
//! end, after SIGINT, and after a crash of the launcher (the next start sweeps it); bad input
//! is refused in one line.
//!
//! The namespaces are named by the run's launcher (`cvy<pid>x<nonce>h<h>`), so each test's are
//! its own; every test checks that they are gone.
//!
//! Two swarms across hosts at once on two cores starve each other: nextest's `heavy` test group
//! (.config/nextest.toml) runs this binary, hosts_realtime and soak_hosts one test at a time.

use covey_tests::{
    assert_refused, children_of, covey, processes_matching, read_json, reap, shm_files_with_prefix,
    spawn_covey, stderr, wait_for, Covey, Scratch,
};
use std::path::Path;
use std::time::Duration;

const NETNS_DIR: &str = "/var/run/netns";

fn namespaces_available() -> bool {
    let root = std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("Uid:").map(|r| r.split_whitespace().nth(1) == Some("0")))
        .unwrap_or(false);
    root && std::process::Command::new("ip")
        .args(["netns", "list"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Every host of the run in `out` has left nothing: no namespace, no shared memory of its
/// prefix, no process of its folder.
fn assert_hosts_cleaned_up(out: &Path) {
    let plan = read_json(&out.join("hosts").join("run.json"))["plan"].clone();
    let hosts = plan["hosts"].as_array().expect("the plan lists its hosts");
    for h in hosts {
        let prefix = h["prefix"].as_str().expect("a host has a prefix");
        let left = shm_files_with_prefix(prefix);
        assert!(left.is_empty(), "shared memory of host {} is left: {left:?}", h["id"]);
        if let Some(ns) = h["netns"].as_str() {
            assert!(!Path::new(NETNS_DIR).join(ns).exists(), "namespace {ns} is left");
        }
    }
    let procs = processes_matching(&out.display().to_string());
    assert!(procs.is_empty(), "processes of the run are still alive: {procs:?}");
}

fn simulated(dir: &Scratch, duration: f64) -> Vec<u8> {
    let out = dir.join("sim");
    Covey::simulate("paper-consensus", &out).duration(duration).succeeds(dir.path());
    std::fs::read(out.join("trajectory.csv")).expect("simulate wrote trajectory.csv")
}

fn lockstep_on_hosts(dir: &Scratch, sub: &str, flags: &[&str]) -> Vec<u8> {
    let out = dir.join(sub);
    let mut line: Vec<String> =
        ["run", "--preset", "paper-consensus", "--duration", "2", "--mode", "lockstep"]
            .iter()
            .chain(flags)
            .map(|s| s.to_string())
            .collect();
    line.extend(["--out".into(), out.display().to_string(), "--no-figures".into(), "--quiet".into()]);
    let o = covey(&line, dir.path());
    assert!(o.status.success(), "covey {} failed: {}", line.join(" "), stderr(&o));
    assert_hosts_cleaned_up(&out);
    let n: usize = flags.iter().skip_while(|f| **f != "--hosts").nth(1).map_or(1, |v| v.parse().unwrap());
    assert_eq!(
        read_json(&out.join("hosts.json")).as_array().map(Vec::len),
        Some(n),
        "hosts.json has every host"
    );
    std::fs::read(out.join("trajectory.csv")).expect("the merge wrote trajectory.csv")
}

#[test]
fn two_and_three_hosts_in_namespaces_give_the_simulators_bytes() {
    if !namespaces_available() {
        eprintln!("skipped: network namespaces need root and `ip`");
        return;
    }
    let dir = Scratch::new("hosts-netns");
    let want = simulated(&dir, 2.0);
    let two = lockstep_on_hosts(&dir, "two", &["--hosts", "2"]);
    assert!(two == want, "2 hosts: trajectory.csv differs from covey simulate's");
    let three = lockstep_on_hosts(&dir, "three", &["--hosts", "3", "--assign", "region"]);
    assert!(three == want, "3 hosts by region: trajectory.csv differs from covey simulate's");
}

#[test]
fn without_namespaces_loopback_ports_give_the_same_bytes() {
    let dir = Scratch::new("hosts-loopback");
    let want = simulated(&dir, 2.0);
    let got = lockstep_on_hosts(&dir, "lo", &["--hosts", "2", "--loopback"]);
    assert!(got == want, "loopback hosts: trajectory.csv differs from covey simulate's");
}

/// The processes of host `host`'s part of the run in `out` among the descendants of `launcher`
/// (the `covey host` child and everything it started: their command lines name the host's
/// folder), the part first.
fn host_processes(launcher: &std::process::Child, out: &Path, host: u32) -> Vec<nix::unistd::Pid> {
    let folder = out.join("hosts").join(format!("host-{host}")).display().to_string();
    let (own, inside) = (format!("{folder} "), format!("{folder}/"));
    let mut found = Vec::new();
    let mut next = vec![launcher.id()];
    while let Some(pid) = next.pop() {
        for (child, cmd) in children_of(pid) {
            if cmd.contains(&own) || cmd.contains(&inside) {
                found.push(nix::unistd::Pid::from_raw(child as i32));
            }
            next.push(child);
        }
    }
    found
}

/// Processes this test stopped; continued when dropped (also when an assertion fails, so that
/// the run can end and be reaped).
struct Stopped(Vec<nix::unistd::Pid>);

impl Stopped {
    /// Stops each of `pids` that is still there.
    fn stop(pids: Vec<nix::unistd::Pid>) -> Stopped {
        let mut stopped = Stopped(Vec::new());
        for p in pids {
            if nix::sys::signal::kill(p, nix::sys::signal::SIGSTOP).is_ok() {
                stopped.0.push(p);
            }
        }
        stopped
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        for &p in self.0.iter().rev() {
            let _ = nix::sys::signal::kill(p, nix::sys::signal::SIGCONT);
        }
    }
}

/// The test's run, ended and reaped however the test ends: a run still going when an assertion
/// failed gets SIGINT, as from a user (the launcher then removes its namespaces and memory).
struct Run(std::process::Child);

impl Drop for Run {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::SIGINT);
            let until = std::time::Instant::now() + Duration::from_secs(30);
            while std::time::Instant::now() < until && self.0.try_wait().ok().flatten().is_none() {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        reap(&mut self.0);
    }
}

fn file_len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// Lockstep moves by step: a host that is stopped (SIGSTOP, all its processes) for 7 s, longer
/// than discovery once let a mirrored robot be silent before it took the robot's host as lost
/// (5 s), holds every other host at its step until it is continued, and the run still gives
/// `covey simulate`'s bytes.
#[test]
fn a_host_stopped_for_seconds_holds_the_lockstep_swarm_and_changes_no_byte() {
    if !namespaces_available() {
        eprintln!("skipped: network namespaces need root and `ip`");
        return;
    }
    let dir = Scratch::new("hosts-stopped");
    let duration = 10.0;
    let want = simulated(&dir, duration);
    let out = dir.join("stopped");
    let line: Vec<String> = [
        "run",
        "--preset",
        "paper-consensus",
        "--mode",
        "lockstep",
        "--hosts",
        "2",
        "--no-figures",
        "--quiet",
        "--duration",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([duration.to_string(), "--out".into(), out.display().to_string()])
    .collect();
    let mut run = Run(spawn_covey(&line, dir.path()));
    let record = out.join("hosts").join("host-0").join("processes").join("robot-0.csv");
    wait_for("host 0's robot 0 to step", Duration::from_secs(60), || {
        assert!(run.0.try_wait().unwrap().is_none(), "the run ended early");
        file_len(&record) > 2000
    });
    let stopped = Stopped::stop(host_processes(&run.0, &out, 1));
    assert!(stopped.0.len() >= 4, "host 1's part, oracle, discovery, bridge and robots: {:?}", stopped.0);
    // Host 0 finishes the step in hand and its record writer (every 50 ms) catches up.
    std::thread::sleep(Duration::from_secs(1));
    let held_at = file_len(&record);
    std::thread::sleep(Duration::from_secs(6));
    assert_eq!(file_len(&record), held_at, "host 0 stepped on while host 1 was stopped");
    assert!(run.0.try_wait().unwrap().is_none(), "the run ended while host 1 was stopped");
    drop(stopped);
    let status = run.0.wait().expect("the run can be waited for");
    let mut err = String::new();
    if let Some(mut pipe) = run.0.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut pipe, &mut err);
    }
    assert!(status.success(), "covey {} failed: {err}", line.join(" "));
    let merged = out.join("processes").join("robot-0.csv");
    assert!(file_len(&merged) > held_at, "host 0 stepped on once host 1 was continued");
    assert_hosts_cleaned_up(&out);
    let got = std::fs::read(out.join("trajectory.csv")).expect("the merge wrote trajectory.csv");
    assert!(got == want, "a host stopped for 7 s: trajectory.csv differs from covey simulate's");
}

/// Starts a long realtime run on two hosts and waits until host 0's first robot records.
fn start_long_run(dir: &Scratch, out: &Path) -> std::process::Child {
    let args = [
        "run",
        "--preset",
        "paper-consensus",
        "--hosts",
        "2",
        "--mode",
        "realtime",
        "--rate-hz",
        "50",
        "--duration",
        "60",
        "--no-figures",
        "--quiet",
        "--out",
    ];
    let mut line: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    line.push(out.display().to_string());
    let mut child = spawn_covey(&line, dir.path());
    let record = out.join("hosts").join("host-0").join("processes").join("robot-0.csv");
    wait_for("host 0's robot 0 to step", Duration::from_secs(60), || {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::fs::metadata(&record).map_or(0, |m| m.len()) > 200
    });
    child
}

#[test]
fn sigint_leaves_no_namespace_veth_shared_memory_or_child() {
    let dir = Scratch::new("hosts-sigint");
    let out = dir.join("run");
    let mut child = start_long_run(&dir, &out);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), nix::sys::signal::SIGINT).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "an interrupted run exits 1");
    assert_hosts_cleaned_up(&out);
    assert!(out.join("trajectory.csv").exists(), "what was recorded is merged");
}

#[test]
fn a_crashed_launchers_namespaces_and_memory_are_swept_at_the_next_start() {
    if !namespaces_available() {
        eprintln!("skipped: network namespaces need root and `ip`");
        return;
    }
    let dir = Scratch::new("hosts-crash");
    let out = dir.join("run");
    let mut child = start_long_run(&dir, &out);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), nix::sys::signal::SIGKILL).unwrap();
    reap(&mut child);
    // The host parts get SIGTERM when their launcher dies and stop their processes.
    wait_for("the host parts to stop", Duration::from_secs(60), || {
        processes_matching(&out.display().to_string()).is_empty()
    });
    let plan = read_json(&out.join("hosts").join("run.json"))["plan"].clone();
    let names: Vec<String> =
        plan["hosts"].as_array().unwrap().iter().map(|h| h["netns"].as_str().unwrap().to_string()).collect();
    assert!(
        names.iter().all(|n| Path::new(NETNS_DIR).join(n).exists()),
        "a killed launcher leaves its namespaces"
    );
    // The next start removes them.
    let next = dir.join("next");
    let o = covey(
        &[
            "run",
            "--preset",
            "paper-consensus",
            "--hosts",
            "2",
            "--duration",
            "0.05",
            "--no-figures",
            "--quiet",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([next.display().to_string()])
        .collect::<Vec<_>>(),
        dir.path(),
    );
    assert!(o.status.success(), "the next run failed: {}", stderr(&o));
    assert_hosts_cleaned_up(&out);
    assert_hosts_cleaned_up(&next);
}

#[test]
fn bad_host_counts_are_refused_in_one_line() {
    let dir = Scratch::new("hosts-bad");
    let out = dir.join("x").display().to_string();
    let run = |hosts: &str| {
        covey(
            &["run", "--preset", "paper-consensus", "--hosts", hosts, "--loopback", "--out", &out],
            dir.path(),
        )
    };
    assert_refused("no hosts", &run("0"), "at least one host");
    assert_refused("more hosts than robots", &run("21"), "every host needs at least one robot");
    let o = covey(
        &["host", "--preset", "paper-consensus", "--hosts", "2", "--host", "2", "--out", &out],
        dir.path(),
    );
    assert_refused("a host beyond the run", &o, "--host 2");
    let o = covey(&["merge", "--out", &out, &dir.join("nothing").display().to_string()], dir.path());
    assert_eq!(o.status.code(), Some(1), "merging a missing folder fails: {}", stderr(&o));
}
