//! The README's main job, shortened: `covey demo` runs the swarm as processes, checks it against
//! the simulator, and writes its report and figures.

use covey_tests::*;

#[test]
fn the_demo_writes_its_report_with_a_passing_bit_for_bit_check() {
    let dir = Scratch::new("demo");
    let out = dir.join("demo");
    let o = covey(&["demo", "--duration", "1", "--out", out.to_str().unwrap(), "--quiet"], dir.path());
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
    ] {
        let bytes = std::fs::read(out.join(fig)).unwrap_or_else(|e| panic!("{fig}: {e}"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{fig} is a PNG");
        assert!(report.contains(fig), "the report links {fig}");
    }
    let summary = read_json(&out.join("swarm").join("summary.json"));
    assert_eq!(summary["robots"], 20);
    assert_eq!(summary["mode"], "lockstep");
    assert!(stdout(&o).contains("report:"), "the command names its report");
    assert_run_cleaned_up(&out.join("swarm"));
}
