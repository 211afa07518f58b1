//! Convergence in dt of the whole paper experiment: the presets at the preset's step (0.01) and at
//! a tenth of it give the same mean parameter error, within 20%, at t = 1, 2, 3, 5, 8, 10, 15 s.
//! This is what makes Figs. 4-7 the law's curves rather than the step's. With the old step
//! (`integration.projection = "clamp"`) the consensus curves are not (asserted too, so the test
//! keeps telling the two apart); the basic law's are off by only a few percent up to 15 s.

use covey_node::scenario::{load_preset, ProjectionName};
use covey_runtime::convergence::{run_at, Curve};

const TIMES: [f64; 7] = [1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 15.0];

/// The largest relative distance of `coarse` from `fine` over [`TIMES`].
fn worst_distance(coarse: &Curve, fine: &Curve) -> (f64, f64) {
    TIMES
        .iter()
        .map(|&t| {
            let (c, f) = (coarse.parameter_error_at(t).unwrap(), fine.parameter_error_at(t).unwrap());
            ((c - f).abs() / f, t)
        })
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

fn check(preset: &str, clamp_is_off: bool) {
    let file = load_preset(preset).unwrap();
    let duration = Some(15.0);
    let coarse = run_at(&file, 0.01, ProjectionName::Box, duration).unwrap();
    let fine = run_at(&file, 0.001, ProjectionName::Box, duration).unwrap();
    for &t in &TIMES {
        let (c, f) = (coarse.parameter_error_at(t).unwrap(), fine.parameter_error_at(t).unwrap());
        eprintln!("{preset} t = {t}: dt 0.01 {c:.4e}, dt 0.001 {f:.4e}");
        assert!((c - f).abs() <= 0.2 * f, "{preset} at t = {t} s: {c:e} at dt = 0.01, {f:e} at dt = 0.001");
    }
    if !clamp_is_off {
        return;
    }
    let clamp = run_at(&file, 0.01, ProjectionName::Clamp, duration).unwrap();
    let (far, at) = worst_distance(&clamp, &fine);
    eprintln!("{preset}: the clamp at dt = 0.01 is {:.0}% off at t = {at}", 100.0 * far);
    assert!(
        far > 0.5,
        "{preset}: the clamp is within {far} of the law everywhere: the test no longer tells them apart"
    );
}

#[test]
fn paper_consensus_is_converged_in_dt() {
    check("paper-consensus", true);
}

#[test]
fn paper_basic_is_converged_in_dt() {
    check("paper-basic", false);
}
