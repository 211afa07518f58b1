//! Bad input on the wire: a rogue process stands in for one robot of a realtime swarm and
//! publishes malformed samples among good ones, tries to speak for another robot, and sends the
//! oracle malformed requests. Every bad sample is dropped and counted; no controller uses one;
//! the oracle answers errors and keeps serving.

use covey_core::{GaussianBasis, ParamVector, RobotState};
use covey_node::links::Links;
use covey_node::RunSpec;
use covey_tests::*;
use covey_wire::{MeasurementRequest, MeasurementStatus, RobotStateSample, STATE_FINISHED};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

const ROGUE: u32 = 3;

#[test]
fn malformed_samples_and_requests_are_refused_and_counted() {
    let dir = Scratch::new("rogue");
    let out = dir.join("run");
    let mut child = Covey::run("paper-consensus", &out)
        .mode("realtime")
        .duration(4)
        .flag("external-robots", ROGUE)
        .spawn(dir.path());
    let spec_path = out.join("processes").join("run.json");
    let started = Instant::now();
    wait_for("the run's discovery service to be ready", Duration::from_secs(20), || {
        assert!(child.try_wait().unwrap().is_none(), "the run ended during start-up");
        out.join("processes").join("discovery.ready").exists()
    });
    let spec = RunSpec::load(&spec_path).unwrap();
    let scenario = spec.scenario().unwrap();
    let links = Links::open(&spec.prefix(), scenario.robots(), "robot-3").unwrap();
    let publisher = links.state_publisher(ROGUE).unwrap();
    // No second publisher on any robot's service: the rogue cannot speak for robot 5 once it runs.
    let ready5 = out.join("processes").join("robot-5.ready");
    let left = Duration::from_secs(20).saturating_sub(started.elapsed());
    wait_for("robot 5 to be ready", left, || ready5.exists());
    assert!(links.state_publisher(5).is_err(), "a second publisher was allowed on robot 5's service");
    let client = links.oracle_client(ROGUE).unwrap();
    let oracle_wake = links.oracle_waker().unwrap();
    std::fs::write(spec.ready_path("robot-3"), "ready\n").unwrap();

    let home = scenario.initial_positions[ROGUE as usize];
    let good = RobotState { position: home, estimate: ParamVector::filled(9, 0.1) };
    type Edit = fn(&mut RobotStateSample);
    let bad: [(&str, Edit); 6] = [
        ("magic", |s| s.magic = 0xDEAD_BEEF),
        ("version", |s| s.version = 999),
        ("nan", |s| s.position[0] = f64::NAN),
        ("inf", |s| s.estimate[4] = f64::INFINITY),
        ("outside", |s| s.position = [3.0, -2.0]),
        ("robot", |s| s.robot_id = 11),
    ];
    let mut sequence = 0u64;
    let mut send = |edit: Option<Edit>, step: u64, flags: u16| {
        let mut s = RobotStateSample::new(ROGUE, 9);
        s.set_state(&good);
        s.step = step;
        s.sequence = sequence;
        s.flags = flags;
        sequence += 1;
        s.publish_time_ns = monotonic_ns();
        if let Some(e) = edit {
            e(&mut s);
        }
        publisher.loan_uninit().unwrap().write_payload(s).send().unwrap();
    };
    let sending = Instant::now();
    let mut step = 0;
    while sending.elapsed() < Duration::from_secs(3) {
        send(None, step, 0);
        let (_, edit) = bad[(step % 6) as usize];
        send(Some(edit), step, 0);
        step += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    send(None, step, STATE_FINISHED);

    // Malformed requests get error answers; a good one still gets phi.
    let ask = |req: MeasurementRequest| {
        let pending = client.send_copy(req).unwrap();
        oracle_wake.notify().unwrap();
        let until = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(r) = pending.receive().unwrap() {
                return *r.payload();
            }
            assert!(Instant::now() < until, "the oracle did not answer {req:?}");
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    let mut wrong = MeasurementRequest::new(ROGUE, 0, [0.5, 0.5]);
    wrong.magic = 1;
    let cases = [
        (wrong, MeasurementStatus::BadHeader),
        (MeasurementRequest::new(ROGUE, 0, [f64::NAN, 0.5]), MeasurementStatus::NonFinite),
        (MeasurementRequest::new(ROGUE, 0, [0.5, 7.0]), MeasurementStatus::OutsideRegion),
        (MeasurementRequest::new(500, 0, [0.5, 0.5]), MeasurementStatus::UnknownRobot),
    ];
    for (req, status) in cases {
        assert_eq!(ask(req).status, status as u16, "request {req:?}");
    }
    let ok = ask(MeasurementRequest::new(ROGUE, 1, [home.x, home.y]));
    assert_eq!(ok.status, MeasurementStatus::Ok as u16);
    let truth = ParamVector::from_slice(&[100.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 100.0]);
    assert_eq!(ok.value, GaussianBasis::paper().phi(home, &truth));
    drop((client, publisher, links));

    let run = child.wait_with_output().unwrap();
    assert!(run.status.success(), "the run failed: {}", stderr(&run));

    // Discovery and the rogue's neighbours dropped every bad sample, by reason.
    let summary = read_json(&out.join("summary.json"));
    let mut reasons: BTreeMap<String, u64> = BTreeMap::new();
    for p in summary["processes"].as_array().unwrap() {
        for (k, v) in p["samples_rejected"].as_object().unwrap() {
            *reasons.entry(k.clone()).or_default() += v.as_u64().unwrap();
        }
    }
    for why in [
        "the sample's magic number is wrong",
        "the sample's layout version is unsupported",
        "the sample holds a non-finite number",
        "the sample's position is outside the region",
        "the sample names another robot than its service",
    ] {
        assert!(reasons.get(why).copied().unwrap_or(0) > 0, "no rejection counted for `{why}`: {reasons:?}");
    }
    let oracle = summary["processes"].as_array().unwrap().iter().find(|p| p["role"] == "oracle").unwrap();
    assert!(oracle["oracle_errors"].as_u64().unwrap() >= 4);
    // No controller ever used a bad sample: every recorded state is finite and in Q.
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    for line in traj.lines().skip(1) {
        let f: Vec<f64> = line.split(',').skip(3).map(|v| v.parse().unwrap()).collect();
        assert!(f.iter().all(|v| v.is_finite()), "non-finite state recorded: {line}");
        assert!((0.0..=1.0).contains(&f[0]) && (0.0..=1.0).contains(&f[1]), "position outside Q: {line}");
    }
    assert_run_cleaned_up(&out);
}
