//! The paper's experiment (section VI) reproduced by `covey simulate` with exact integrals:
//! 20 robots, 30 s, dt = 0.01, the paper's gains.

use covey_tests::{covey, final_metric, read_json, stderr, Scratch};

fn run_preset(name: &str, dir: &Scratch) -> serde_json::Value {
    let out = dir.join(name);
    let o = covey(
        &["simulate", "--preset", name, "--out", out.to_str().unwrap(), "--no-figures", "--quiet"],
        dir.path(),
    );
    assert!(o.status.success(), "covey simulate --preset {name} failed: {}", stderr(&o));
    read_json(&out.join("summary.json"))
}

#[test]
fn paper_presets_reproduce_section_vi() {
    let dir = Scratch::new("reproduction");
    let consensus = run_preset("paper-consensus", &dir);
    let basic = run_preset("paper-basic", &dir);
    assert_eq!(consensus["steps"], 3000);
    assert_eq!(basic["steps"], 3000);

    // Consensus: parameters converge to the truth, robots reach the true centroids, and the
    // robots agree (Theorem 2 and Figs. 4a, 6, 7).
    let c_param = final_metric(&consensus, "param_err");
    let c_true = final_metric(&consensus, "true_pos_err");
    let c_dis = final_metric(&consensus, "disagreement");
    assert!(c_param < 1e-2, "consensus param_err {c_param}");
    assert!(c_true < 1e-3, "consensus true_pos_err {c_true}");
    assert!(c_dis.abs() < 1e-3, "consensus disagreement {c_dis}");

    // Basic: the parameters do not converge, and the robots sit at their estimated centroids but
    // not at the true ones (Theorem 1, Remark 1, Fig. 4).
    let b_param = final_metric(&basic, "param_err");
    let b_true = final_metric(&basic, "true_pos_err");
    let b_est = final_metric(&basic, "est_pos_err");
    assert!(b_param > 10.0, "basic param_err {b_param}");
    // How far apart the two are at t = 30 s depends on the placement (docs/REPRODUCTION.md: over
    // 60 seeds the ratio is 1.1 to 16, median 2.4; the preset's seed 47 gives 4.8), so the test
    // asks for the ordering with room, not for one placement's factor.
    assert!(b_true >= 2.0 * b_est, "basic true_pos_err {b_true} is not 2x est_pos_err {b_est}");

    // Fig. 5: the consensus controller ends orders of magnitude lower in V.
    let (c_v, b_v) = (final_metric(&consensus, "lyapunov"), final_metric(&basic, "lyapunov"));
    assert!(c_v < 1e-3 * b_v, "V consensus {c_v} vs basic {b_v}");
}
