//! The robot's control step on a microcontroller: `covey rehearse manifests/mcu-crazyflie.toml`
//! exports robot steps from a host run, builds the no_std firmware (robot_node/mcu) for the
//! Cortex-M4F with them, runs it in QEMU's netduinoplus2 and judges its budgets. Here the
//! firmware's printed bits are also checked against this test's own host computation of the same
//! steps (exported afresh, so the firmware cannot have run stale inputs).
//!
//! Needs `rustup target add thumbv7em-none-eabihf` and qemu-system-arm (.ci/run installs both);
//! without them the rehearsal fails with a message naming what is missing, and so does this test.

use covey_runtime::rehearse::{mcu_export, mcu_target, Manifest};
use covey_tests::{assert_edits_refused, assert_refused, covey, read_json, stderr, stdout, Scratch};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ is in the repository").to_path_buf()
}

fn manifest() -> PathBuf {
    repo().join("manifests/mcu-crazyflie.toml")
}

#[test]
fn the_robot_step_on_a_cortex_m4f_has_the_hosts_bits_and_fits_its_budgets() {
    let dir = Scratch::new("mcu");
    let out = dir.join("out");
    let o = covey(&["rehearse", manifest().to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"], &repo());
    assert_eq!(o.status.code(), Some(0), "not a go: stdout {} stderr {}", stdout(&o), stderr(&o));
    let report = read_json(&out.join("rehearsal.json"));
    assert_eq!(report["go"], true, "{report:#}");
    let names: Vec<&str> =
        report["budgets"].as_array().unwrap().iter().filter_map(|b| b["name"].as_str()).collect();
    for needed in [
        "mcu-bits-identical",
        "mcu-flash-kb",
        "mcu-ram-kb",
        "mcu-stack-kb",
        "mcu-heap-kb",
        "mcu-step-us",
        "mcu-loop-allocations",
    ] {
        assert!(names.contains(&needed), "no budget {needed}: {names:?}");
    }
    // No swarm was run for an [mcu]-only manifest.
    assert!(report["machine"].is_null() && report["checks"].as_array().unwrap().is_empty(), "{report:#}");

    // The test's own export of the same steps, from the code under test.
    let d = Manifest::load(&manifest()).expect("the shipped manifest is valid");
    let mcu = d.manifest.mcu.clone().expect("it has [mcu]");
    let export = mcu_export::export(&d.scenario, mcu.robot, &mcu.steps).expect("the host run");
    assert_eq!(export.steps.len(), mcu.steps.len());
    let printed = std::fs::read_to_string(out.join("mcu/firmware.txt")).unwrap();
    let fw = mcu_target::parse(&printed);
    assert!(fw.finished && fw.errors.is_empty(), "{printed}");
    assert_eq!(
        fw.inputs_digest,
        mcu_export::digest(&export.to_bytes()),
        "the firmware ran inputs other than a fresh export of this code's run"
    );
    assert_eq!(fw.steps.len(), export.steps.len(), "{printed}");
    for (host, mcu) in export.steps.iter().zip(&fw.steps) {
        assert_eq!(host.step, mcu.step);
        let bits: Vec<u64> = host.expected.iter().map(|v| v.to_bits()).collect();
        assert_eq!(bits, mcu.bits, "step {}: the MCU's result differs from the host's", host.step);
        assert_eq!(mcu.allocations, 0, "step {} allocated on the MCU", host.step);
        assert!(mcu.ticks_evaluate > 0 && mcu.ticks_advance > 0, "step {} was not timed", host.step);
        assert!(mcu.stack > 0, "step {}: no stack measured", host.step);
    }
    // The steps moved the robot and changed its estimate: the comparison is not of a no-op.
    let first = &export.steps[0];
    let m = export.m;
    assert_ne!(first.expected[0].to_bits(), first.own.position.x.to_bits());
    assert!(first.expected[2..2 + m].iter().zip(first.own.estimate.as_slice()).any(|(a, b)| a != b));
    // -icount makes the clock count instructions: the calibration loop says how many per tick.
    let per_tick = fw.instructions_per_tick().expect("calibrated");
    assert!((1.0..100.0).contains(&per_tick), "{per_tick} instructions per SysTick tick");
    let mcu_json = &report["mcu"];
    assert!(mcu_json["sections"]["flash"].as_u64().unwrap() > 0, "{mcu_json:#}");
    assert!(mcu_json["heap"]["controller"].as_u64().unwrap() > 0, "{mcu_json:#}");
    let md = std::fs::read_to_string(out.join("rehearsal.md")).unwrap();
    assert!(md.contains("GO") && md.contains("## On the microcontroller"), "{md}");
}

#[test]
fn an_impossible_step_time_is_a_no_go_that_names_it() {
    let dir = Scratch::new("mcu-no-go");
    let text = std::fs::read_to_string(manifest()).unwrap();
    let firmware = repo().join("robot_node/mcu");
    let edited = text
        .replacen("\"../robot_node/mcu\"", &format!("{:?}", firmware.to_str().unwrap()), 1)
        .replacen("step_us = 40000.0", "step_us = 1.0", 1)
        .replacen("steps = [0, 1, 10, 100, 1000, 2999]", "steps = [0, 50]", 1);
    assert_ne!(edited, text);
    let path = dir.join("impossible.toml");
    std::fs::write(&path, edited).unwrap();
    let out = dir.join("out");
    let o = covey(&["rehearse", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"], dir.path());
    assert_eq!(o.status.code(), Some(1), "stdout {} stderr {}", stdout(&o), stderr(&o));
    let report = read_json(&out.join("rehearsal.json"));
    assert_eq!(report["failing"], serde_json::json!(["mcu-step-us"]), "{report:#}");
    let step = report["budgets"].as_array().unwrap().iter().find(|b| b["name"] == "mcu-step-us").unwrap();
    assert!(step["measured"].as_f64().unwrap() > 1.0, "{step}");
    assert!(stderr(&o).contains("no-go: mcu-step-us"), "{}", stderr(&o));
}

/// (case, edit of the shipped manifest (find, replace), text the one-line error must contain)
const BAD: &[(&str, (&str, &str), &str)] = &[
    ("robot out of range", ("robot = 2 ", "robot = 20 "), "mcu.robot"),
    ("step past the end", ("steps = [0, 1, 10, 100, 1000, 2999]", "steps = [0, 3000]"), "mcu.steps"),
    ("steps out of order", ("steps = [0, 1, 10, 100, 1000, 2999]", "steps = [10, 1]"), "mcu.steps"),
    ("no steps", ("steps = [0, 1, 10, 100, 1000, 2999]", "steps = []"), "mcu.steps"),
    ("zero clock", ("clock_mhz = 168.0", "clock_mhz = 0.0"), "mcu.clock_mhz"),
    ("negative budget", ("flash_kb = 256.0", "flash_kb = -1.0"), "mcu.budgets.flash_kb"),
    ("unknown key", ("clock_mhz = 168.0", "clock_mhz = 168.0\nvoltage = 3.3"), "unknown field `voltage`"),
    (
        "not the paper's controller",
        ("preset = \"paper-consensus\"", "preset = \"paper-basic\""),
        "controller parameters",
    ),
    ("swarm budgets without a duration", ("[mcu]\n", "[budgets]\nstartup_s = 1.0\n\n[mcu]\n"), "duration_s"),
];

#[test]
fn invalid_mcu_sections_fail_with_one_line_naming_the_field() {
    let dir = Scratch::new("mcu-bad");
    let text = std::fs::read_to_string(manifest()).unwrap();
    assert_edits_refused(&dir, "rehearse", &text, BAD);
    // Without [mcu] and without [budgets] there is nothing to rehearse.
    let path = dir.join("nothing.toml");
    std::fs::write(&path, text.split("[mcu]").next().unwrap()).unwrap();
    let o = covey(&["rehearse", path.to_str().unwrap(), "-q"], dir.path());
    assert_refused("neither [mcu] nor [budgets]", &o, "`budgets` is missing");
}
