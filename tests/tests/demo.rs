//! The README's main job, shortened: `covey demo` runs the swarm as processes, checks it against
//! the simulator, runs it again in realtime beside the machine's floor, and writes its report and
//! figures.

use covey_tests::*;

/// The realtime phase's length in the test: the demo's default.
const REALTIME_SECONDS: &str = "15";

/// The realtime run must end with its mean parameter error below this fraction of its start.
///
/// Why 1e-4: the consensus law brings the parameter error down exponentially, by about an order
/// of magnitude every 2 s at the paper's gains (measured with the demo on 2026-12-16: 141 at the
/// start; at t = 15 s 1.3e-5 in lockstep and 2.3e-6 in realtime, seven orders of magnitude). Four
/// orders, about 0.014, are reached near t = 9 s, so the bound holds with some 6 s of slack (a
/// loaded machine whose robots skip a third of their ticks still passes) and fails for a law that
/// does not converge (the basic law stays near 93) or a consensus that stalls.
const CONVERGED_FRACTION: f64 = 1e-4;

fn is_png(path: &std::path::Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", path.display());
}

#[test]
fn the_demo_writes_its_report_with_a_passing_bit_for_bit_check_and_what_realtime_costs() {
    let dir = Scratch::new("demo");
    let out = dir.join("demo");
    let args = [
        "demo",
        "--duration",
        "1",
        "--realtime-seconds",
        REALTIME_SECONDS,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    let o = covey(&args, dir.path());
    assert!(o.status.success(), "covey demo failed: {}", stderr(&o));
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(report.contains("is byte-identical to the in-process simulator"), "{report}");
    assert!(report.contains("| mean parameter error"), "the report has the results table");
    for fig in [
        "swarm/fig3_trajectories.png",
        "simulate-basic/fig3_trajectories.png",
        "fig4a_true_position_error.png",
        "fig5_lyapunov.png",
        "fig6_parameter_error.png",
        "fig7_disagreement.png",
        "cost.png",
        "convergence/fig_dt_convergence.png",
    ] {
        is_png(&out.join(fig));
        assert!(report.contains(fig), "the report links {fig}");
    }
    // The time-step section: both steps of both projections, in the table and the CSV.
    let steps = report.split("## Convergence in the time step").nth(1).expect("the report has the section");
    for run in ["| box dt=0.01 |", "| box dt=0.001 |", "| clamp dt=0.01 |", "| clamp dt=0.001 |"] {
        assert!(steps.contains(run), "the time-step table has {run}");
    }
    let csv = std::fs::read_to_string(out.join("convergence/convergence.csv")).expect("convergence.csv");
    assert!(csv.starts_with("projection,dt,step,t,param_err"), "{}", &csv[..80.min(csv.len())]);
    assert!(csv.lines().any(|l| l.starts_with("clamp,0.001,")), "the CSV holds the clamp's fine run");
    let summary = read_json(&out.join("swarm").join("summary.json"));
    assert_eq!(summary["robots"], 20);
    assert_eq!(summary["mode"], "lockstep");
    assert!(stdout(&o).contains("report:"), "the command names its report");
    assert!(stdout(&o).contains("| wake-up lateness"), "the command prints what it costs");
    assert_run_cleaned_up(&out.join("swarm"));

    // The section: every figure beside its baseline, with a ratio, and the machine named.
    let section = report.split("## What it costs").nth(1).expect("the report has the section");
    for row in [
        "| wake-up lateness |",
        "| | floor: bare thread",
        "| data age of neighbour states |",
        "| | perfect schedule |",
        "| one-way latency, polled |",
        "| | bare iceoryx2",
        "| one-way latency, woken by an event |",
        "| wake-ups later than one period",
        "| samples lost",
    ] {
        assert!(section.contains(row), "the section has the row {row}: {section}");
    }
    assert_eq!(section.matches("| | ratio |").count(), 4, "a ratio row under each comparison");
    assert!(section.contains("**Machine:**") && section.contains("CPUs"), "the machine is named");
    assert!(section.contains("What took effect"), "the real-time settings that took effect are named");

    let cost = read_json(&out.join("cost.json"));
    let comparisons = cost["comparisons"].as_array().expect("cost.json lists the comparisons");
    assert_eq!(comparisons.len(), 4, "{comparisons:?}");
    for c in comparisons {
        for side in ["measured", "baseline"] {
            let n = c[side]["percentiles"]["count"].as_u64().unwrap_or(0);
            assert!(n > 0, "{} has {side} values: {c}", c["what"]);
        }
        assert!(c["ratio"]["p50"].as_f64().is_some_and(|r| r > 0.0), "{c}");
    }
    assert!(cost["machine"]["cpus"].as_u64().is_some_and(|n| n > 0));
    assert_eq!(
        cost["settings"]["applied"]["robots"]
            .as_array()
            .map(|a| a.iter().map(|g| g["processes"].as_u64().unwrap()).sum::<u64>()),
        Some(20),
        "every robot reported its settings"
    );
    assert!(cost["failures"].as_array().is_some_and(Vec::is_empty), "{}", cost["failures"]);

    // The realtime run converged and lost nothing.
    let rt_dir = out.join("realtime");
    let rt = read_json(&rt_dir.join("summary.json"));
    assert_eq!(rt["mode"], "realtime");
    assert_eq!(rt["robots"], 20);
    let start = rt["initial_metrics"]["param_err"].as_f64().expect("the run's initial parameter error");
    let end = final_metric(&rt, "param_err");
    assert!(start > 1.0, "the preset starts far from the truth: {start}");
    assert!(
        end < CONVERGED_FRACTION * start,
        "the realtime run did not converge: parameter error {start:.3e} -> {end:.3e}, bound {:.3e}",
        CONVERGED_FRACTION * start
    );
    let totals = &rt["robot_totals"];
    assert!(totals["samples_received"].as_u64().unwrap() > 10_000, "the robots heard each other: {totals}");
    assert_eq!(totals["samples_missed"], 0, "no sample lost: {totals}");
    assert_eq!(totals["samples_rejected"], 0, "no sample rejected: {totals}");
    assert_eq!(rt["failed_processes"].as_array().map(Vec::len), Some(0), "{}", rt["failed_processes"]);
    assert_run_cleaned_up(&rt_dir);
}

#[test]
fn the_demo_can_skip_the_realtime_phase() {
    let dir = Scratch::new("demo-quick");
    let out = dir.join("demo");
    let o = covey(
        &["demo", "--duration", "1", "--no-realtime", "--out", out.to_str().unwrap(), "--quiet"],
        dir.path(),
    );
    assert!(o.status.success(), "covey demo --no-realtime failed: {}", stderr(&o));
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(report.contains("is byte-identical to the in-process simulator"), "{report}");
    assert!(report.contains("The realtime phase was skipped (`--no-realtime`)"), "{report}");
    assert!(!out.join("realtime").exists() && !out.join("cost.png").exists(), "nothing of a realtime run");
    assert_run_cleaned_up(&out.join("swarm"));
}

#[test]
fn bad_demo_flags_are_one_line_and_exit_2() {
    let dir = Scratch::new("demo-bad");
    for args in [
        vec!["demo", "--realtime-seconds", "0"],
        vec!["demo", "--realtime-seconds", "nan"],
        vec!["demo", "--no-realtime", "--realtime-seconds", "5"],
    ] {
        let o = covey(&args, dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert_eq!(stderr(&o).trim().lines().count(), 1, "{args:?}: {}", stderr(&o));
        assert!(!dir.join("covey-out").exists(), "{args:?} wrote nothing");
    }
}
