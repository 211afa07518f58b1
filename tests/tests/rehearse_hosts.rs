//! `covey rehearse` across hosts, of the real binaries: manifests/rehearsal-hosts.toml (nine
//! robots on three emulated hosts, in network namespaces as root, else on loopback ports) is
//! rehearsed end to end and every directed link between the hosts is judged against its host's
//! link budget; a latency budget no link can meet is a no-go (exit 1) naming those links; bad
//! `[[host]]` tables are refused on one line (exit 2). Nothing of a run may be left: no
//! namespace, no shared memory, no child.
//!
//! nextest's `heavy` test group (.config/nextest.toml) runs these one at a time with the other
//! runs across hosts (two at once on two cores starve each other).

use covey_tests::{
    assert_edits_refused, assert_refused, covey, read_json, shm_files_with_prefix, stderr, stdout, Scratch,
};
use serde_json::Value;
use std::path::Path;

const EXAMPLE: &str = include_str!("../../manifests/rehearsal-hosts.toml");

/// What a rehearsal left: rehearsal.json, soak.json, summary.json, rehearsal.md and its output.
struct Rehearsed {
    report: Value,
    soak: Value,
    summary: Value,
    md: String,
    o: std::process::Output,
}

/// Rehearses `manifest` (written into a scratch folder), after checking that nothing of the run
/// is left.
fn rehearse(label: &str, manifest: &str) -> Rehearsed {
    let dir = Scratch::new(label);
    let path = dir.join("hosts.toml");
    std::fs::write(&path, manifest).unwrap();
    let out = dir.join("out");
    let o = covey(&["rehearse", path.to_str().unwrap(), "--out", out.to_str().unwrap()], dir.path());
    let report = read_json(&out.join("rehearsal.json"));
    let soak = read_json(&out.join("soak.json"));
    let summary = read_json(&out.join("summary.json"));
    let md = std::fs::read_to_string(out.join("rehearsal.md")).unwrap();
    for h in soak["hosts"]["plan"]["hosts"].as_array().expect("soak.json has the host plan") {
        let prefix = h["prefix"].as_str().unwrap();
        assert!(shm_files_with_prefix(prefix).is_empty(), "{prefix} left files in /dev/shm");
        if let Some(ns) = h["netns"].as_str() {
            assert!(!Path::new("/var/run/netns").join(ns).exists(), "namespace {ns} left");
        }
    }
    assert_eq!(soak["hosts"]["children_left"], 0, "children of the rehearsal left");
    Rehearsed { report, soak, summary, md, o }
}

/// The directed links of three hosts, as the checks name them.
fn links() -> Vec<(u32, u32)> {
    (0..3).flat_map(|to| (0..3).filter(move |&from| from != to).map(move |from| (from, to))).collect()
}

fn budget<'a>(report: &'a Value, name: &str) -> &'a Value {
    let budgets = report["budgets"].as_array().expect("rehearsal.json has budgets");
    budgets.iter().find(|b| b["name"] == name).unwrap_or_else(|| panic!("no budget {name}: {report:#}"))
}

#[test]
fn the_hosts_example_judges_every_link_against_its_hosts_budget() {
    let Rehearsed { report, soak, summary, md, o } = rehearse("rehearse-hosts", EXAMPLE);
    // The verdict is the budgets' and checks' (whether this machine meets them is its business),
    // and the exit code is the verdict's.
    let failing: Vec<String> = report["budgets"]
        .as_array()
        .unwrap()
        .iter()
        .chain(report["checks"].as_array().unwrap())
        .filter(|c| c["ok"] != true)
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(report["failing"], serde_json::json!(failing));
    assert_eq!(report["go"], failing.is_empty());
    assert_eq!(o.status.code(), Some(if failing.is_empty() { 0 } else { 1 }), "stderr: {}", stderr(&o));
    // Every directed link has its latency and loss judged, against host 2's own latency
    // budget or the manifest's [link_budget].
    for (from, to) in links() {
        for (what, limit) in [("latency-p99-ms", if to == 2 { 40.0 } else { 50.0 }), ("loss-pct", 1.0)] {
            let name = format!("link-{from}->{to}-{what}");
            let b = budget(&report, &name);
            assert_eq!(b["limit"].as_f64(), Some(limit), "{b}");
            let measured = b["measured"].as_f64().unwrap_or_else(|| panic!("{name} not measured: {b}"));
            assert_eq!(b["ok"], measured <= limit, "{b}");
            assert!(b["detail"].as_str().unwrap().contains(&format!("host {from}")), "{b}");
            assert!(md.contains(&format!("| {name} |")), "rehearsal.md has no row {name}");
            assert!(stdout(&o).contains(&name), "the output does not name {name}: {}", stdout(&o));
        }
        let hop = budget(&report, &format!("link-{from}->{to}-latency-p99-ms"));
        assert!(hop["measured"].as_f64().unwrap() > 0.0, "a hop takes time: {hop}");
    }
    // The links' own report agrees: the states were carried, and the figures are its figures.
    let rows = summary["across_hosts"]["links"].as_array().expect("summary.json has the links");
    assert_eq!(rows.len(), 6, "{rows:?}");
    for r in rows {
        assert!(r["delivered"].as_u64().unwrap() > 0, "{r}");
        let name = format!("link-{}->{}-latency-p99-ms", r["from"], r["to"]);
        let ms = r["hop_age"]["p99_ns"].as_f64().unwrap() / 1e6;
        assert!((budget(&report, &name)["measured"].as_f64().unwrap() - ms).abs() < 1e-9, "{name}: {r}");
    }
    // Each host ran its own robots on its own CPUs; the plan is the manifest's.
    let root = covey_tests::is_root();
    let hosts = report["hosts"]["hosts"].as_array().expect("rehearsal.json has the hosts");
    let plan = soak["hosts"]["plan"]["hosts"].as_array().unwrap();
    for (h, (robots, cpus)) in
        [(vec![0, 1, 2], vec![0]), (vec![3, 4, 5], vec![1]), (vec![6, 7, 8], vec![0, 1])]
            .into_iter()
            .enumerate()
    {
        assert_eq!(hosts[h]["robots"], serde_json::json!(robots));
        assert_eq!(plan[h]["robots"], serde_json::json!(robots));
        assert_eq!(hosts[h]["cpus"], serde_json::json!(cpus));
        let applied = &hosts[h]["settings_applied"];
        let roles =
            ["oracle".to_string(), "discovery".into(), format!("bridge-{h}"), format!("robot-{}", robots[0])];
        for role in roles {
            assert_eq!(applied[&role]["cpus"], serde_json::json!(cpus), "host {h} {role}: {applied}");
        }
        // The bridge's own priority and memory ([process.bridge]) as read back by the bridge, or
        // where this machine refuses them, said so.
        let bridge = &applied[&format!("bridge-{h}")];
        if root {
            assert_eq!(bridge["scheduler"], "SCHED_FIFO 22", "host {h}: {bridge}");
            assert_eq!(bridge["memory_locked"], true, "host {h}: {bridge}");
        } else {
            assert!(bridge["priority_error"].is_string(), "host {h}: {bridge}");
        }
    }
    assert_eq!(report["settings_applied"]["bridge"], hosts[0]["settings_applied"]["bridge-0"]);
    assert_eq!(report["settings_requested"]["bridge"]["priority"], serde_json::json!({"fifo": 22}));
    // The network as it was, said in the report and the output.
    let network = report["hosts"]["network"].as_str().unwrap();
    if network == "loopback" {
        let why = report["hosts"]["why_loopback"].as_str().expect("why the hosts are on loopback");
        assert!(md.contains(why) && md.contains("not in network namespaces"), "{md}");
        assert!(stderr(&o).contains("not in network namespaces"), "{}", stderr(&o));
    } else {
        assert_eq!(network, "namespaces");
        assert!(md.contains("network namespace"), "{md}");
    }
    if root && std::process::Command::new("ip").arg("-V").output().is_ok() {
        assert_eq!(network, "namespaces", "as root with `ip`, the hosts are namespaces");
    }
    for check in ["namespaces-left-after-exit", "children-left-after-exit", "shared-memory-left-after-exit"] {
        let c = report["checks"].as_array().unwrap().iter().find(|c| c["name"] == check).unwrap();
        assert_eq!(c["ok"], true, "{c}");
    }
}

#[test]
fn a_link_budget_no_link_can_meet_is_a_no_go_naming_the_links() {
    // Host 2's links must carry a state in a microsecond; every other budget is generous.
    let manifest = EXAMPLE
        .replacen("duration_s = 15.0", "duration_s = 10.0", 1)
        .replacen("link_budget = { latency_p99_ms = 40.0 }", "link_budget = { latency_p99_ms = 0.001 }", 1)
        .replacen("jitter_p99_us = 5000.0", "jitter_p99_us = 10000000.0", 1)
        .replacen("jitter_max_us = 200000.0", "jitter_max_us = 10000000.0", 1)
        .replacen("data_age_p99_ms = 150.0", "data_age_p99_ms = 100000.0", 1)
        .replacen("deadline_miss_ratio = 0.01", "deadline_miss_ratio = 1.0", 1)
        .replacen("latency_p99_ms = 50.0", "latency_p99_ms = 100000.0", 1)
        .replacen("loss_pct = 1.0", "loss_pct = 100.0", 1);
    let Rehearsed { report, md, o, .. } = rehearse("rehearse-hosts-no-go", &manifest);
    assert_eq!(o.status.code(), Some(1), "a no-go exits 1; stdout {} stderr {}", stdout(&o), stderr(&o));
    assert_eq!(report["go"], false);
    let failing: Vec<&str> = report["failing"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    for name in ["link-0->2-latency-p99-ms", "link-1->2-latency-p99-ms"] {
        assert!(failing.contains(&name), "{name} is not failing: {failing:?}");
        let b = budget(&report, name);
        assert!(b["measured"].as_f64().unwrap() > 0.001, "{b}");
        assert!(md.contains(&format!("| {name} |")) && md.contains("NO-GO"), "{md}");
    }
    assert!(
        stderr(&o).contains("no-go: ") && stderr(&o).contains("link-0->2-latency-p99-ms"),
        "{}",
        stderr(&o)
    );
    // The links into the other hosts were judged by the generous default, and met it.
    for (from, to) in links().into_iter().filter(|&(_, to)| to != 2) {
        let b = budget(&report, &format!("link-{from}->{to}-latency-p99-ms"));
        assert_eq!((b["limit"].as_f64(), &b["ok"]), (Some(100000.0), &Value::Bool(true)), "{b}");
    }
}

/// (case, edit of the example (find, replace), text the error must contain)
const BAD: &[(&str, (&str, &str), &str)] = &[
    ("unknown host key", ("cpus = [1]", "cpus = [1]\ncores = 2"), "unknown field `cores`"),
    ("overlapping robots", ("robots = [3, 4, 5]", "robots = [2, 3, 4, 5]"), "`host[1].robots` names robot 2"),
    ("robot out of range", ("robots = [6, 7, 8]", "robots = [6, 7, 8, 9]"), "`host[2].robots` names robot 9"),
    ("a robot on no host", ("robots = [6, 7, 8]", "robots = [6, 7]"), "leaves robot 8 on no host"),
    ("unknown cpu", ("cpus = [0, 1]", "cpus = [0, 4096]"), "`host[2].cpus`"),
    ("negative loss budget", ("loss_pct = 1.0", "loss_pct = -1.0"), "`link_budget.loss_pct`"),
];

#[test]
fn bad_host_tables_are_refused_with_one_line_naming_the_key() {
    let dir = Scratch::new("bad-hosts");
    assert_edits_refused(&dir, "rehearse", EXAMPLE, BAD);
    // One [[host]] is refused too: one machine is the manifest without [[host]].
    let one = &EXAMPLE[..EXAMPLE.find("[[host]]\nrobots = [3, 4, 5]").unwrap()];
    let one = one.replacen("robots = [0, 1, 2]", "robots = 9", 1);
    assert_edits_refused(
        &dir,
        "rehearse",
        &one,
        &[("one host", ("robots = 9\ncpus", "robots = 9\ncpus"), "`host` names one host")],
    );
    // One recorder hears one host: a recording across hosts is refused before anything starts.
    let path = dir.join("hosts.toml");
    std::fs::write(&path, EXAMPLE).unwrap();
    let (out, mcap) = (dir.join("recorded"), dir.join("run.mcap"));
    let args = [
        "rehearse",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--record",
        mcap.to_str().unwrap(),
    ];
    let o = covey(&args, dir.path());
    assert_refused("--record beside [[host]]", &o, "not a rehearsal across hosts ([[host]])");
    assert!(!out.exists(), "an output folder was created");
}
