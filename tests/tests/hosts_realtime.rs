//! Realtime across emulated hosts with link faults (`covey run --hosts 3 --mode realtime` with
//! 2 ms +- 1 ms delay and 1% loss on every link): the consensus run converges, and the merged
//! report (summary.json's `across_hosts`, links.md, the printed table) gives every link's
//! counts, consistent with what its sender sent and with the configured faults, and the age of
//! remote neighbour data against local. A shorter run and looser bounds than the figures in
//! docs/HOSTS.md; once in network namespaces (root), once on loopback ports.
//!
//! nextest's `heavy` test group (.config/nextest.toml) runs it one test at a time with the other
//! runs across hosts (two at once on two cores starve each other).

use covey_tests::{
    assert_link_faults_refused, assert_refused, covey, processes_matching, read_json, shm_files_with_prefix,
    stderr, stdout, Scratch,
};
use serde_json::Value;
use std::path::Path;

const NETNS_DIR: &str = "/var/run/netns";
const HOSTS: usize = 3;
const LOSS: f64 = 0.01;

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

fn assert_hosts_cleaned_up(out: &Path) {
    let plan = read_json(&out.join("hosts").join("run.json"))["plan"].clone();
    for h in plan["hosts"].as_array().expect("the plan lists its hosts") {
        let left = shm_files_with_prefix(h["prefix"].as_str().expect("a host has a prefix"));
        assert!(left.is_empty(), "shared memory of host {} is left: {left:?}", h["id"]);
        if let Some(ns) = h["netns"].as_str() {
            assert!(!Path::new(NETNS_DIR).join(ns).exists(), "namespace {ns} is left");
        }
    }
    let procs = processes_matching(&out.display().to_string());
    assert!(procs.is_empty(), "processes of the run are still alive: {procs:?}");
}

fn u(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("`{key}` is not a count in {v}"))
}

/// Runs the faulty realtime swarm on three hosts and checks what the issue asks of it.
fn faulty_realtime_run(sub: &str, extra: &[&str]) {
    let dir = Scratch::new(sub);
    let out = dir.join("run");
    let mut line: Vec<String> = [
        "run",
        "--preset",
        "paper-consensus",
        "--hosts",
        "3",
        "--mode",
        "realtime",
        "--rate-hz",
        "50",
        "--duration",
        "15",
        "--delay-ms",
        "2",
        "--jitter-ms",
        "1",
        "--loss",
        "0.01",
        "--link-seed",
        "5",
        "--no-figures",
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect();
    line.extend(["--out".into(), out.display().to_string()]);
    let o = covey(&line, dir.path());
    assert!(o.status.success(), "covey {} failed: {}", line.join(" "), stderr(&o));
    assert_hosts_cleaned_up(&out);
    let printed = stdout(&o);
    assert!(printed.contains("| 0 -> 1 |") && printed.contains("neighbour data age"), "{printed}");
    assert!(out.join("links.md").exists());

    let summary = read_json(&out.join("summary.json"));
    // Converged: looser than the 30 s figures (param error below 1e-2, disagreement below
    // 1e-3); the fault-free run of 15 s ends near 1e-4 and 1e-6.
    let m = &summary["final_metrics"];
    let (param, disagreement) = (m["param_err"].as_f64().unwrap(), m["disagreement"].as_f64().unwrap());
    assert!(param < 3e-2, "parameter error {param} at the end");
    assert!(disagreement < 3e-3, "disagreement {disagreement} at the end");
    let initial = summary["initial_metrics"]["param_err"].as_f64().unwrap();
    assert!(param < initial / 100.0, "the estimate did not improve: {initial} -> {param}");

    let across = &summary["across_hosts"];
    assert_eq!(u(across, "late_after_ns"), 20_000_000, "late: older than one period of 50 Hz");
    let links = across["links"].as_array().expect("across_hosts lists the links");
    let mut pairs: Vec<(u64, u64)> = links.iter().map(|l| (u(l, "from"), u(l, "to"))).collect();
    pairs.sort_unstable();
    let want: Vec<(u64, u64)> = (0..HOSTS as u64)
        .flat_map(|i| (0..HOSTS as u64).filter(move |&j| j != i).map(move |j| (i, j)))
        .collect();
    assert_eq!(pairs, want, "every directed link once");
    let (mut fault, mut all) = (0u64, 0u64);
    for l in links {
        let (sent, delivered, lost) = (u(l, "sent"), u(l, "delivered"), u(l, "lost"));
        // 6 or 7 robots at 50 Hz for 15 s: about 5,000 states a link (fewer on a starved
        // machine, whose robots skip ticks).
        assert!(sent > 1_500, "{l}");
        assert_eq!(u(l, "refused"), 0, "{l}");
        assert_eq!(lost, u(l, "lost_fault") + u(l, "lost_in_transit") + u(l, "lost_partition"), "{l}");
        assert_eq!(u(l, "lost_partition"), 0, "no partition was asked: {l}");
        // Sent = delivered + lost + superseded (two states of a robot in one batch, after a
        // stall of its host, draw their delays apart and the older can come second), up to the
        // few pending or sent before the receiver heard the sender or after it stopped. (A
        // state the sender's bridge missed in its own domain is a gap at the receiver but was
        // never sent: a little more can be accounted for than was sent.)
        let superseded = u(l, "superseded");
        let unaccounted = l["unaccounted"].as_i64().unwrap();
        assert!(unaccounted.unsigned_abs() <= sent / 20, "{l}");
        assert!((delivered + lost + superseded).abs_diff(sent) <= sent / 20, "{l}");
        // The fault draws' share near the configured loss; transit losses (Zenoh drops on
        // congestion: 0.1% on a calm machine, 11% measured under a load of 200) come on top.
        let through = delivered + superseded + u(l, "pending") + lost - u(l, "duplicated");
        let drawn = u(l, "lost_fault") as f64 / through as f64;
        assert!((0.25 * LOSS..=3.0 * LOSS).contains(&drawn), "fault loss {drawn} against {LOSS}: {l}");
        let ratio = l["loss_ratio"].as_f64().unwrap();
        // (serde_json reads a float back to within an ulp.)
        assert!(ratio >= drawn - 1e-12 && ratio < 0.5, "loss ratio {ratio}: {l}");
        assert!(u(l, "late") <= delivered, "{l}");
        // Every delivered state waited out 1..3 ms of delay.
        assert!(u(&l["hop_age"], "p50_ns") >= 1_000_000, "{l}");
        assert!(u(&l["data_age"], "count") > 0, "{l}");
        fault += u(l, "lost_fault");
        all += through;
    }
    let pooled = fault as f64 / all as f64;
    assert!((0.5 * LOSS..=2.0 * LOSS).contains(&pooled), "the faults dropped {pooled} of {all}");

    let age = &across["neighbour_age"];
    let (local, remote) = (&age["local"], &age["remote"]);
    assert!(u(local, "count") > 10_000 && u(remote, "count") > 10_000, "{age}");
    assert!(u(remote, "p50_ns") > u(local, "p50_ns"), "remote data is older than local: {age}");
    assert!(u(remote, "p99_ns") >= u(remote, "p50_ns") && u(local, "p99_ns") >= u(local, "p50_ns"), "{age}");
}

#[test]
fn three_hosts_in_namespaces_converge_through_delay_and_loss_and_report_each_link() {
    if !namespaces_available() {
        eprintln!("skipped: network namespaces need root and `ip`");
        return;
    }
    faulty_realtime_run("hosts-rt-netns", &[]);
}

#[test]
fn three_hosts_on_loopback_ports_do_the_same() {
    faulty_realtime_run("hosts-rt-loopback", &["--loopback"]);
}

#[test]
fn bad_link_faults_are_refused_in_one_line() {
    let dir = Scratch::new("hosts-rt-bad");
    let out = dir.join("x").display().to_string();
    let run = |flags: &[&str]| {
        let mut line =
            vec!["run", "--preset", "paper-consensus", "--hosts", "2", "--loopback", "--out", &out];
        line.extend(flags);
        covey(&line, dir.path())
    };
    assert_link_faults_refused(&dir, run);
    let plan = dir.join("plan.toml");
    let plan_arg = plan.display().to_string();
    std::fs::write(&plan, "[[link]]\nlatency = 3\n").unwrap();
    assert_refused("an unknown key", &run(&["--link-faults", &plan_arg]), "plan.toml");
    let missing = dir.join("none.toml").display().to_string();
    assert_refused("a missing plan", &run(&["--link-faults", &missing]), "none.toml");
    assert!(!Path::new(&out).exists(), "nothing was started");
}
