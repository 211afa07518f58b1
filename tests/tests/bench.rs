//! `covey bench`: a quick run completes and writes what the issue asks for (the JSON schema,
//! ordered percentiles, every baseline, .hgrm files, the plot), leaves no process or shared memory
//! behind; bad input is refused with exit code 2. The speed itself is not tested.

use covey_tests::*;
use std::collections::BTreeSet;

const METRICS: [&str; 5] = ["latency-oneway", "latency-rtt", "jitter", "data-age", "tick-rate"];
const TRANSPORTS: [&str; 7] =
    ["covey", "iceoryx2-raw", "uds", "udp", "crossbeam", "bare-thread", "cyclictest"];
const WAKES: [&str; 3] = ["poll", "event", "timer"];
const COMMON: [&str; 6] = ["metric", "transport", "wake", "fanout", "load_robots", "rate_hz"];
const PERCENTILES: [&str; 7] = ["count", "p50_ns", "p90_ns", "p99_ns", "p999_ns", "p9999_ns", "max_ns"];
/// bench.json's fields in the documented order, and a target's.
const DOCUMENT: [&str; 9] =
    ["covey_version", "command", "cases", "machine", "settings", "loads", "targets", "failures", "notes"];
const TARGET: [&str; 8] = ["name", "measured", "limit", "ok", "detail", "load_robots", "covey", "baseline"];

/// The fields of a pretty-printed JSON document, in the file's order (they alone are indented by
/// two spaces).
fn top_level_fields(text: &str) -> Vec<&str> {
    text.lines().filter_map(|l| l.strip_prefix("  \"")?.split_once("\":").map(|(k, _)| k)).collect()
}

/// Every target is a check (name, measured ratio, limit, verdict, detail) with its load and both
/// figures, and its verdict agrees with its figures.
fn check_targets(doc: &serde_json::Value) {
    let targets = doc["targets"].as_array().expect("a list of targets");
    assert!(!targets.is_empty(), "no target was judged");
    for t in targets {
        assert_eq!(keys(t), TARGET.iter().map(|s| s.to_string()).collect(), "the fields of {t}");
        let f = |k: &str| t[k].as_f64().unwrap_or_else(|| panic!("{k} is not a number in {t}"));
        let (measured, limit) = (f("measured"), f("limit"));
        assert!((measured - f("covey") / f("baseline").max(1.0)).abs() <= 1e-9 * measured.abs(), "{t}");
        let lockstep = t["name"].as_str().expect("a name").starts_with("lockstep");
        let holds = if lockstep { measured >= limit } else { measured <= limit };
        assert_eq!(t["ok"].as_bool(), Some(holds), "the verdict of {t}");
        assert!(t["detail"].as_str().is_some_and(|d| d.starts_with("load ")), "{t}");
    }
}

fn cyclictest_installed() -> bool {
    std::process::Command::new("cyclictest").arg("--help").output().is_ok()
}

fn keys(case: &serde_json::Value) -> BTreeSet<String> {
    case.as_object().expect("a case is an object").keys().cloned().collect()
}

fn check_case(case: &serde_json::Value) {
    let metric = case["metric"].as_str().expect("metric");
    assert!(METRICS.contains(&metric), "unknown metric in {case}");
    assert!(TRANSPORTS.contains(&case["transport"].as_str().expect("transport")), "{case}");
    assert!(WAKES.contains(&case["wake"].as_str().expect("wake")), "{case}");
    assert!(case["fanout"].as_u64().is_some_and(|f| f >= 1), "{case}");
    assert!(case["load_robots"].as_u64().is_some(), "{case}");
    assert!(case["rate_hz"].is_null() || case["rate_hz"].as_f64().is_some(), "{case}");
    let mut expected: BTreeSet<String> = COMMON.iter().map(|s| s.to_string()).collect();
    if metric == "tick-rate" {
        expected.extend(["count", "ticks_per_s", "robots"].map(String::from));
        assert!(case["ticks_per_s"].as_f64().is_some_and(|t| t > 0.0), "{case}");
    } else {
        expected.extend(PERCENTILES.map(String::from));
        let p: Vec<u64> =
            PERCENTILES[1..].iter().map(|k| case[k].as_u64().expect("integer percentile")).collect();
        assert!(p.windows(2).all(|w| w[0] <= w[1]), "percentiles out of order in {case}");
    }
    assert_eq!(keys(case), expected, "the fields of {case}");
    assert!(case["count"].as_u64().is_some_and(|c| c > 0), "an empty case: {case}");
}

#[test]
fn a_quick_run_writes_every_case_and_baseline_and_cleans_up() {
    let dir = Scratch::new("bench");
    let out = dir.join("bench");
    let child = spawn_covey(&["bench", "--quick", "--out", out.to_str().unwrap(), "--quiet"], dir.path());
    let pid = child.id();
    let o = child.wait_with_output().expect("covey bench runs");
    assert!(o.status.success(), "covey bench failed: {}\n{}", stderr(&o), stdout(&o));

    let doc = read_json(&out.join("bench.json"));
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    assert_eq!(top_level_fields(&text), DOCUMENT, "bench.json's fields in the documented order");
    check_targets(&doc);
    assert!(doc["machine"]["cpus"].as_u64().is_some_and(|c| c >= 1), "machine block: {}", doc["machine"]);
    let settings = &doc["settings"];
    assert!(settings["scheduler"].as_str().is_some_and(|s| s.starts_with("SCHED_")), "{settings}");
    assert!(settings["mlockall"].is_boolean(), "{settings}");
    assert!(settings["affinity"].is_array(), "{settings}");
    if !cyclictest_installed() {
        assert!(settings["cyclictest"]["skipped"].is_string(), "{settings}");
    }
    let cases = doc["cases"].as_array().expect("a list of cases");
    for c in cases {
        check_case(c);
    }
    let present: BTreeSet<&str> = cases.iter().filter_map(|c| c["transport"].as_str()).collect();
    let mut baselines = vec!["covey", "iceoryx2-raw", "uds", "udp", "crossbeam", "bare-thread"];
    if cyclictest_installed() {
        baselines.push("cyclictest");
    }
    for b in baselines {
        assert!(present.contains(b), "no case of {b}: {present:?}");
    }
    let metrics: BTreeSet<&str> = cases.iter().filter_map(|c| c["metric"].as_str()).collect();
    assert_eq!(metrics, METRICS.into_iter().collect(), "every metric is measured");
    let loads: BTreeSet<u64> = cases.iter().filter_map(|c| c["load_robots"].as_u64()).collect();
    assert_eq!(loads, [0, 20].into_iter().collect(), "quick: idle and 20 robots");
    for wake in ["poll", "event"] {
        let fanned = cases.iter().any(|c| c["fanout"] == 6 && c["transport"] == "covey" && c["wake"] == wake);
        assert!(fanned, "no covey fan-out to 6 ({wake})");
    }

    let hgrm: Vec<_> =
        std::fs::read_dir(out.join("hgrm")).expect("hgrm folder").filter_map(Result::ok).collect();
    let with_percentiles = cases.iter().filter(|c| c["metric"] != "tick-rate").count();
    assert_eq!(hgrm.len(), with_percentiles, "one .hgrm file per case with percentiles");
    let text = std::fs::read_to_string(hgrm[0].path()).unwrap();
    assert!(text.contains("Percentile") && text.contains("#[Max"), "{text}");
    let png = std::fs::metadata(out.join("percentiles.png")).expect("the plot");
    assert!(png.len() > 10_000, "the plot is nearly empty");
    let md = std::fs::read_to_string(out.join("bench.md")).expect("the markdown table");
    assert!(md.contains("| metric | transport |") && md.contains("## Targets"), "{md}");

    // Nothing left: no shared memory of the bench's own prefixes or of its load swarm, no process.
    let mut prefixes = vec![format!("cvy{pid}x")];
    for l in doc["loads"].as_array().expect("the loads' facts") {
        prefixes.push(l["prefix"].as_str().expect("a load prefix").to_string());
    }
    for p in prefixes {
        let left = shm_files_with_prefix(&p);
        assert!(left.is_empty(), "shared memory of {p} left in /dev/shm: {left:?}");
    }
    let procs = processes_matching(&format!("covey-bench-{pid}"));
    assert!(procs.is_empty(), "processes of the bench are still alive: {procs:?}");
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let dir = Scratch::new("bench-bad");
    for args in [
        vec!["bench", "--quick", "--out", "/proc/covey-bench-cannot-write"],
        vec!["bench", "--loads", "twenty"],
        vec!["bench", "--loads", "5000", "--out", dir.join("o").to_str().unwrap()],
        vec!["bench", "--no-such-flag"],
    ] {
        let o = covey(&args, dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: not one line: {err}");
        assert!(err.starts_with("error"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
