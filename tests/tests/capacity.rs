//! `covey capacity`: a tiny sweep through the real binary writes capacity.json with every field
//! in the documented order, a verdict per cell that agrees with its checks, the figure and the
//! report, and leaves no process or shared memory; bad flags are refused in one line with exit
//! code 2. Which cells hold depends on the machine, so no verdict is asserted.

use covey_tests::*;

/// capacity.json's fields in the documented order, and a cell's.
const DOCUMENT: [&str; 9] = [
    "covey_version",
    "command",
    "machine",
    "loadavg_end",
    "settings",
    "cells",
    "largest_holding",
    "targets",
    "interrupted",
];
const CELL: [&str; 8] = ["robots", "rate_hz", "product", "verdict", "checks", "measured", "note", "wall_s"];
const CHECKS: [&str; 5] = [
    "deadline misses",
    "lateness p99 / period",
    "samples lost",
    "steps without measurement",
    "every process ended well",
];

/// The keys of a pretty-printed JSON object at `indent` spaces, in the file's order.
fn fields_at(text: &str, indent: usize) -> Vec<&str> {
    let lead = " ".repeat(indent);
    text.lines()
        .filter_map(|l| l.strip_prefix(lead.as_str())?.strip_prefix('"')?.split_once("\":").map(|(k, _)| k))
        .collect()
}

fn check_cell(c: &serde_json::Value, rate: f64) {
    let keys: Vec<&str> = c.as_object().expect("a cell is an object").keys().map(String::as_str).collect();
    let mut sorted = CELL.to_vec();
    sorted.sort_unstable();
    assert_eq!(keys, sorted, "the fields of {c}");
    assert_eq!(c["rate_hz"].as_f64(), Some(rate), "{c}");
    let robots = c["robots"].as_u64().expect("robots");
    assert_eq!(c["product"].as_f64(), Some(robots as f64 * rate), "{c}");
    let verdict = c["verdict"].as_str().expect("every cell has a verdict");
    assert!(["holds", "fails", "skipped"].contains(&verdict), "{c}");
    if verdict == "skipped" {
        assert!(c["measured"].is_null() && c["note"].as_str().is_some(), "{c}");
        return;
    }
    let checks = c["checks"].as_array().expect("checks");
    if checks.is_empty() {
        // A swarm that did not start fails with a note saying why.
        assert_eq!(verdict, "fails", "{c}");
        assert!(c["note"].as_str().is_some_and(|n| !n.is_empty()), "{c}");
        return;
    }
    let names: Vec<&str> = checks.iter().filter_map(|k| k["name"].as_str()).collect();
    assert_eq!(names, CHECKS, "{c}");
    let all_ok = checks.iter().all(|k| k["ok"].as_bool() == Some(true));
    assert_eq!(verdict == "holds", all_ok, "the verdict agrees with the checks: {c}");
    let m = &c["measured"];
    let steady = &m["steady"];
    assert_eq!(steady["robots_with_beat"].as_u64(), Some(robots), "every robot's beat was read: {m}");
    let ticks = steady["robot_ticks"].as_u64().expect("steady ticks");
    assert!(ticks > 0 && ticks <= m["robot_ticks"].as_u64().expect("ticks"), "{m}");
    assert_eq!(checks[0]["measured"].as_f64(), steady["miss_ratio"].as_f64(), "{c}");
    assert_eq!(checks[2]["measured"].as_u64(), steady["samples_lost"].as_u64(), "{c}");
    assert_eq!(m["robots_reporting"].as_u64(), Some(robots), "{m}");
    let cpu = &m["cpu"];
    for k in ["total_us", "robots_user_us", "robots_system_us", "oracle_us", "discovery_us", "cores_busy"] {
        assert!(cpu[k].as_f64().is_some_and(|v| v >= 0.0), "{k} in {cpu}");
    }
    assert!(cpu["total_us"].as_f64().is_some_and(|v| v > 0.0), "the swarm used CPU: {cpu}");
    assert!(m["rss_median_kb"].as_u64().is_some_and(|kb| kb > 0), "{m}");
    assert!(m["lateness_p99_ns"].as_u64().is_some() && m["data_age_p99_ns"].as_u64().is_some(), "{m}");
    // The robots' own phase timing, pooled: every phase of the tick, the controller's time > 0.
    let phases = m["tick_phases"].as_array().expect("tick_phases");
    let names: Vec<&str> = phases.iter().filter_map(|p| p["phase"].as_str()).collect();
    for want in ["wake-up", "receive and checks", "controller", "publish", "heartbeats", "graph handling"] {
        assert!(names.contains(&want), "{want} in {names:?}");
    }
    let controller = phases.iter().find(|p| p["phase"] == "controller").unwrap();
    assert!(controller["mean_ns"].as_f64().is_some_and(|v| v > 0.0), "{controller}");
}

#[test]
fn a_tiny_sweep_judges_every_cell_and_writes_the_json_the_report_and_the_figure() {
    let dir = Scratch::new("capacity");
    let out = dir.join("cap");
    let args = [
        "capacity",
        "--robots",
        "2,4",
        "--rates",
        "20",
        "--seconds",
        "2",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ];
    let o = covey(&args, dir.path());
    assert!(o.status.success(), "covey capacity failed: {}\n{}", stderr(&o), stdout(&o));
    assert!(stdout(&o).contains("cells hold the budget"), "{}", stdout(&o));

    let text = std::fs::read_to_string(out.join("capacity.json")).expect("capacity.json");
    assert_eq!(fields_at(&text, 2), DOCUMENT, "capacity.json's fields in the documented order");
    let doc = read_json(&out.join("capacity.json"));
    assert_eq!(doc["command"], "capacity");
    assert_eq!(doc["interrupted"], false);
    let settings = &doc["settings"];
    assert_eq!(settings["robots"], serde_json::json!([2, 4]));
    assert_eq!(settings["seconds_per_cell"].as_f64(), Some(2.0));
    assert_eq!(settings["budget"]["max_miss_ratio"].as_f64(), Some(0.001));
    let cells = doc["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 2, "2 sizes x 1 rate");
    assert_eq!(cells.iter().map(|c| c["robots"].as_u64().unwrap()).collect::<Vec<_>>(), [2, 4]);
    for c in cells {
        check_cell(c, 20.0);
    }
    // The largest holding product is one of the holding cells, and the largest of them.
    let holding: Vec<f64> =
        cells.iter().filter(|c| c["verdict"] == "holds").map(|c| c["product"].as_f64().unwrap()).collect();
    match doc["largest_holding"]["product"].as_f64() {
        Some(p) => assert_eq!(Some(p), holding.iter().copied().reduce(f64::max), "{doc}"),
        None => assert!(holding.is_empty(), "{doc}"),
    }
    let targets = doc["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 2);
    assert!(
        targets.iter().all(|t| t["ok"] == false && t["measured"].is_null()),
        "not in this grid: {targets:?}"
    );

    let png = std::fs::metadata(out.join("capacity.png")).expect("the figure");
    assert!(png.len() > 5_000, "the figure is nearly empty");
    let md = std::fs::read_to_string(out.join("capacity.md")).expect("the report");
    for part in [
        "## Verdicts",
        "| robots \\ rate |",
        "## Targets",
        "## Every cell",
        "## Where a robot tick's CPU goes",
        "## A robot's tick by phase",
    ] {
        assert!(md.contains(part), "the report lacks {part}: {md}");
    }
    // Each cell keeps its run's summary; nothing of the runs is left behind.
    for c in cells.iter().filter(|c| c["measured"].is_object()) {
        let run = out.join(format!("runs/r{}-20hz", c["robots"]));
        assert!(run.join("processes.csv").exists(), "{}", run.display());
        assert!(!run.join("trajectory.csv").exists(), "the trajectory is pruned");
        assert_run_cleaned_up(&run);
    }
}

#[test]
fn bad_flags_are_one_line_and_exit_code_2() {
    let dir = Scratch::new("capacity-bad");
    let out = dir.join("cap");
    let o = out.to_str().unwrap();
    for (case, args, expect) in [
        ("zero robots", vec!["--robots", "0,20"], "--robots"),
        ("negative robots", vec!["--robots", "-5"], "--robots"),
        ("falling sizes", vec!["--robots", "50,20"], "rise strictly"),
        ("a negative rate", vec!["--rates", "-10"], "--rates"),
        ("a rate that is not a number", vec!["--rates", "fast"], "--rates"),
        ("too short a cell", vec!["--seconds", "0.1"], "--seconds"),
        ("a miss budget over 100%", vec!["--max-miss-pct", "150"], "--max-miss-pct"),
        ("a negative lateness budget", vec!["--max-lateness-pct", "-1"], "--max-lateness-pct"),
        ("an unknown flag", vec!["--capacity-of", "9"], "--capacity-of"),
    ] {
        let mut full = vec!["capacity", "--out", o, "-q"];
        full.extend(args);
        let result = covey(&full, dir.path());
        assert_refused(case, &result, expect);
        assert!(!out.join("capacity.json").exists(), "{case}: nothing is written");
    }
}
