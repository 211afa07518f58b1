//! The lockstep robot loop as an embedded loop, like the realtime one (tests/tests/embedded.rs):
//! no heap allocation of covey's own once it steps (what iceoryx2 0.10 allocates inside is
//! accounted apart), and every step timed by phase.

use covey_tests::*;

#[test]
fn a_lockstep_swarm_allocates_nothing_in_its_control_loops_and_times_each_step() {
    let dir = Scratch::new("lockstep-loop");
    let out = dir.join("run");
    let robots = 10;
    Covey::run("paper-consensus", &out)
        .mode("lockstep")
        .duration(3)
        .flag("robots", robots)
        .succeeds(dir.path());
    for id in 0..robots {
        let c = read_json(&out.join("processes").join(format!("robot-{id}.json")));
        let steps = c["steps"].as_u64().unwrap();
        assert_eq!(steps, 300, "robot {id}: 3 s at dt = 0.01: {c}");
        assert_loop_allocates_nothing_of_its_own(id, &c, steps);
        // Every step is timed, each phase once a step; the wait for the graph and the
        // controller took time.
        let phases = c["tick_phases"].as_array().expect("tick_phases");
        assert!(phases.iter().all(|p| p["count"].as_u64() == Some(steps)), "robot {id}: {phases:?}");
        let total = |name: &str| {
            let p =
                phases.iter().find(|p| p["phase"] == name).unwrap_or_else(|| panic!("{name}: {phases:?}"));
            p["total_ns"].as_u64().unwrap()
        };
        assert!(total("wake-up") > 0 && total("controller") > 0, "robot {id}: {phases:?}");
    }
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["steps"].as_u64(), Some(300));
    assert_run_cleaned_up(&out);
}
