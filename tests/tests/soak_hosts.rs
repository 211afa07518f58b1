//! The soak across hosts of the real binaries (`covey soak --hosts 3`): a realtime swarm on three
//! emulated hosts (network namespaces as root, loopback ports otherwise) while one host is cut
//! off for 5 s and healed, its bridge is killed and restarted, and its discovery is killed and
//! restarted. Every invariant must hold, the faults must show in the report, and nothing of the
//! run may be left: no namespace, no shared memory, no child.
//!
//! nextest's `heavy` test group (.config/nextest.toml) runs it one test at a time with the other
//! runs across hosts (two at once on two cores starve each other).

use covey_tests::{covey, read_json, shm_files_with_prefix, stderr, stdout, Scratch};
use serde_json::Value;

fn soak_across_hosts(label: &str, extra: &[&str]) -> (Value, std::process::Output) {
    let dir = Scratch::new(label);
    let out = dir.join("out");
    let mut args = vec![
        "soak",
        "--preset",
        "paper-consensus",
        "--robots",
        "12",
        "--duration",
        "30s",
        "--rate-hz",
        "10",
        "--hosts",
        "3",
        "--partition-at",
        "8",
        "--partition-for",
        "5",
        "--kill-bridge-at",
        "18",
        "--kill-discovery-at",
        "23",
        "--restart-delay",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = covey(&args, dir.path());
    let report = read_json(&out.join("soak.json"));
    (report, o)
}

fn check_report(report: &Value, o: &std::process::Output) {
    let invariants = report["invariants"].as_array().expect("soak.json lists its invariants");
    let failed: Vec<String> = invariants
        .iter()
        .filter(|i| i["ok"] != true)
        .map(|i| format!("{} = {} (limit {}): {}", i["name"], i["measured"], i["limit"], i["detail"]))
        .collect();
    assert!(
        failed.is_empty(),
        "failed invariants: {failed:#?}\nstdout: {}\nstderr: {}",
        stdout(o),
        stderr(o)
    );
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(o));
    let names: Vec<&str> = invariants.iter().filter_map(|i| i["name"].as_str()).collect();
    for needed in [
        "partition-graphs-wrong",
        "robots-stalled-in-partition",
        "graph-whole-after-heal-s",
        "bridge-recovery-s",
        "host-discovery-recovery-s",
        "samples-lost-on-live-links",
        "namespaces-left-after-exit",
        "children-left-after-exit",
        "shared-memory-left-after-exit",
        "unexpected-exits",
        "robots-finished",
    ] {
        assert!(names.contains(&needed), "no invariant {needed}: {names:?}");
    }
    let get = |name: &str| invariants.iter().find(|i| i["name"] == name).unwrap();
    assert_eq!(get("robots-finished")["measured"], 12);
    assert!(get("graph-whole-after-heal-s")["measured"].as_f64().unwrap() <= 2.0);

    // The partition was carried out for its 5 s, and its losses are counted apart.
    let hosts = &report["hosts"];
    let parts = hosts["partitions"].as_array().unwrap();
    assert_eq!(parts.len(), 1, "{hosts}");
    assert_eq!(parts[0]["host"], 2);
    let cut = parts[0]["up_s"].as_f64().unwrap() - parts[0]["down_s"].as_f64().unwrap();
    // On loopback each bridge times the cut from its own host's start.
    let spread =
        hosts["start_offsets_s"].as_array().unwrap().iter().filter_map(Value::as_f64).fold(0.0, f64::max);
    assert!(cut >= 4.9 && cut < 5.5 + spread, "the cut lasted {cut} s (hosts started within {spread} s)");
    assert!(parts[0].get("failed").is_none(), "{parts:?}");
    let windows = hosts["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 2, "a partition and a bridge kill: {windows:?}");
    assert_eq!(hosts["samples_lost_outside_windows"], 0);
    assert_eq!(hosts["children_left"], 0);
    assert!(hosts["namespaces_left"].as_array().unwrap().is_empty());

    // The bridge and the discovery of host 2 were killed, restarted and ready again.
    let events = report["supervisor_events"].as_array().unwrap();
    let count = |kind: &str, process: &str| {
        events.iter().filter(|e| e["kind"] == kind && e["process"] == process).count()
    };
    for p in ["host-2/bridge-2", "host-2/discovery"] {
        assert_eq!((count("kill", p), count("restart", p)), (1, 1), "{p}: {events:?}");
    }
    assert_eq!(count("ready", "host-2/bridge-2"), 1);

    // Nothing of any host is left: shared memory of every prefix, namespaces.
    for h in hosts["plan"]["hosts"].as_array().unwrap() {
        let prefix = h["prefix"].as_str().unwrap();
        assert!(shm_files_with_prefix(prefix).is_empty(), "{prefix} left files in /dev/shm");
        if let Some(ns) = h["netns"].as_str() {
            assert!(!std::path::Path::new("/var/run/netns").join(ns).exists(), "namespace {ns} left");
        }
    }
}

#[test]
fn a_swarm_across_hosts_survives_a_partition_a_bridge_kill_and_a_discovery_kill() {
    let (report, o) = soak_across_hosts("soak-hosts", &[]);
    check_report(&report, &o);
    let net = report["hosts"]["network"].as_str().unwrap();
    let root = std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"));
    assert_eq!(net, if root { "namespaces" } else { "loopback" }, "stderr: {}", stderr(&o));
}

#[test]
fn without_namespaces_the_bridges_cut_the_partition() {
    let (report, o) = soak_across_hosts("soak-hosts-loopback", &["--loopback"]);
    check_report(&report, &o);
    assert_eq!(report["hosts"]["network"], "loopback");
    // Every bridge dropped what crossed the cut, and counted it.
    let dropped: u64 = report["hosts"]["bridge_links"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|links| links.as_array().cloned().unwrap_or_default())
        .filter_map(|l| l["dropped_partition"].as_u64())
        .sum();
    assert!(dropped > 0, "no bridge dropped anything for the partition: {}", report["hosts"]["bridge_links"]);
}
