//! `covey rehearse MANIFEST --record FILE.mcap`: a short rehearsal of the example manifest (6
//! robots, robot 5 killed by the fault plan and restarted) recorded: the file is a covey
//! recording of a realtime run that `covey replay` opens, robot 5's channel holds the states of
//! both its processes, the supervisor's kill is on `/covey/log`, and a frame of its scene draws.

use covey_tests::{covey, stderr, stdout, Scratch};
use std::collections::BTreeSet;

const EXAMPLE: &str = include_str!("../../manifests/rehearsal-20.toml");

#[test]
fn a_recorded_rehearsal_holds_the_killed_robot_s_two_processes() {
    let dir = Scratch::new("rehearse-record");
    // Smaller and shorter; the budgets are not what this test is about (the verdict may be
    // either on a busy machine), the recording is.
    let manifest = EXAMPLE
        .replacen("robots = 20", "robots = 6", 1)
        .replacen("duration_s = 60.0", "duration_s = 6.0", 1)
        .replacen("at_s = 20.0", "at_s = 2.5", 1);
    let path = dir.join("small.toml");
    std::fs::write(&path, manifest).unwrap();
    let out = dir.join("out");
    let file = dir.join("rehearsal.mcap");
    let (p, o, f) = (path.display().to_string(), out.display().to_string(), file.display().to_string());
    let run = covey(&["rehearse", &p, "--out", &o, "--record", &f, "-q"], dir.path());
    assert!(
        matches!(run.status.code(), Some(0 | 1)),
        "a verdict (go or no-go): {:?}\n{}\n{}",
        run.status.code(),
        stdout(&run),
        stderr(&run)
    );
    let recorder: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("processes/recorder.json")).unwrap()).unwrap();
    assert!(recorder["states"].as_u64().unwrap() > 6 * 100, "{recorder}");

    let buf = std::fs::read(&file).expect("the recording exists");
    let mut pids = BTreeSet::new();
    let mut kill_logged = false;
    let mut mode = None;
    for rec in mcap::read::LinearReader::new(&buf).unwrap() {
        if let mcap::records::Record::Metadata(m) = rec.unwrap() {
            mode = m.metadata.get("mode").cloned();
        }
    }
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/covey/robot/5/state" {
            let s = covey_wire::bytes::state_from(&m.data).expect("a whole state sample");
            assert_eq!(s.robot_id, 5);
            pids.insert(s.pid);
        } else if m.channel.topic == "/covey/log" {
            kill_logged |= String::from_utf8_lossy(&m.data).contains("kill robot-5");
        }
    }
    assert_eq!(mode.as_deref(), Some("realtime"));
    assert_eq!(pids.len(), 2, "robot 5 before and after its restart: {pids:?}");
    assert!(kill_logged, "the fault plan's kill is on /covey/log");

    let png = dir.join("end.png");
    let o = covey(&["replay", &f, "--frame", "end", "--png", &png.display().to_string()], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("5 entities"), "{}", stdout(&o));
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
}
