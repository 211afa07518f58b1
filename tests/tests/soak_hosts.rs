//! The soak across hosts of the real binaries (`covey soak --hosts 3`): a realtime swarm on three
//! emulated hosts (network namespaces as root, loopback ports otherwise) while one host is cut
//! off for 5 s and healed, its bridge is killed and restarted, and its discovery is killed and
//! restarted. Every invariant must hold, the faults must show in the report, and nothing of the
//! run may be left: no namespace, no shared memory, no child.
//!
//! nextest's `heavy` test group (.config/nextest.toml) runs it one test at a time with the other
//! runs across hosts (two at once on two cores starve each other).

use covey_tests::{
    certificate_folders, children_of, covey, read_json, shm_files_with_prefix, spawn_covey, stderr, stdout,
    wait_for, Reaped, Scratch,
};
use serde_json::Value;
use std::time::Duration;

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

/// Every invariant of `report` held and the soak exited 0; the invariants.
fn all_held<'a>(report: &'a Value, o: &std::process::Output) -> &'a Vec<Value> {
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
    invariants
}

/// Nothing of any host is left: shared memory of every prefix, namespaces.
fn nothing_left(hosts: &Value) {
    for h in hosts["plan"]["hosts"].as_array().unwrap() {
        let prefix = h["prefix"].as_str().unwrap();
        assert!(shm_files_with_prefix(prefix).is_empty(), "{prefix} left files in /dev/shm");
        if let Some(ns) = h["netns"].as_str() {
            assert!(!std::path::Path::new("/var/run/netns").join(ns).exists(), "namespace {ns} left");
        }
    }
    assert_eq!(hosts["children_left"], 0);
}

fn check_report(report: &Value, o: &std::process::Output) {
    let invariants = all_held(report, o);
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
    nothing_left(hosts);
}

#[test]
fn a_swarm_across_hosts_survives_a_partition_a_bridge_kill_and_a_discovery_kill() {
    let (report, o) = soak_across_hosts("soak-hosts", &[]);
    check_report(&report, &o);
    let net = report["hosts"]["network"].as_str().unwrap();
    let root = covey_tests::is_root();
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

/// `--tls`: the bridges of a soak across two hosts talk over TLS with the soak's own
/// certificates, every bridge given the folder (the one restarted after its kill too, which
/// rejoins), every bridge ends within its teardown grace (`unexpected-exits`), and after the
/// soak nothing of the folder is left, as its invariant says.
#[test]
fn over_tls_a_killed_bridge_rejoins_and_the_certificates_are_removed() {
    let dir = Scratch::new("soak-hosts-tls");
    let out = dir.join("out");
    let out_arg = out.display().to_string();
    let args = [
        "soak",
        "--preset",
        "paper-consensus",
        "--robots",
        "8",
        "--duration",
        "24s",
        "--rate-hz",
        "10",
        "--hosts",
        "2",
        // Over QUIC the surviving bridge hears the restarted one only when Zenoh's 10 s lease
        // ends its connection to the killed one (docs/SOAK.md): 18 s leave room for that.
        "--kill-bridge-at",
        "6",
        "--restart-delay",
        "1",
        "--tls",
        "--quiet",
        "--out",
        &out_arg,
    ];
    let mut guard = Reaped(Some(spawn_covey(&args, dir.path())));
    let soak = guard.0.as_mut().expect("just started");
    let pid = soak.id();
    // While it runs: the soak's certificate folder, and each bridge process started with it.
    let mut folder = None;
    let mut bridges_over_tls = Vec::new();
    wait_for("the soak to end", Duration::from_secs(240), || {
        if folder.is_none() {
            folder = certificate_folders(pid).into_iter().next();
        }
        if let Some(f) = &folder {
            let needle = format!("--tls {} ", f.display());
            for (child, cmd) in children_of(pid) {
                if cmd.contains(" bridge --spec ")
                    && cmd.contains(&needle)
                    && !bridges_over_tls.contains(&child)
                {
                    bridges_over_tls.push(child);
                }
            }
        }
        soak.try_wait().ok().flatten().is_some()
    });
    let o = guard.0.take().expect("the soak").wait_with_output().expect("the soak ends");
    let report = read_json(&out.join("soak.json"));
    let invariants = all_held(&report, &o);
    let folder = folder.expect("the soak made its certificate folder");
    assert_eq!(
        bridges_over_tls.len(),
        3,
        "both hosts' bridges and the restarted one over TLS: {bridges_over_tls:?}"
    );
    let left =
        invariants.iter().find(|i| i["name"] == "certificates-left-after-exit").expect("the invariant");
    assert_eq!(left["measured"], 0, "{left}");
    let hosts = &report["hosts"];
    assert_eq!(hosts["certificates"].as_str(), Some(folder.to_str().unwrap()), "{hosts}");
    assert_eq!(hosts["certificates_left"], 0);
    assert!(!folder.exists(), "{} is left", folder.display());
    assert!(certificate_folders(pid).is_empty(), "a certificate folder of the soak is left");
    let recovered = invariants.iter().find(|i| i["name"] == "bridge-recovery-s").expect("the invariant");
    assert!(recovered["measured"].is_number(), "the restarted bridge over TLS rejoined: {recovered}");
    nothing_left(hosts);
}
