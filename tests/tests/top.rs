//! `covey top` on a running swarm of the real binaries: a realtime soak whose robot is killed by
//! its pid and restarted by the supervisor; `covey top --once --json` on the run folder (and on
//! the run's prefix) shows it restarted and every process with a pid; bad targets are refused.

use covey_node::heartbeat::Heartbeat;
use covey_tests::{
    assert_refused, assert_run_cleaned_up, covey, read_json, robot_pid, spawn_covey, stderr, stdout,
    wait_for, wait_until_stepping, Scratch,
};
use serde_json::Value;
use std::path::Path;
use std::process::Child;
use std::time::Duration;

/// The soak's launcher; on a failed assertion it is asked to stop (SIGTERM, which it forwards to
/// the swarm and then tears down) and reaped, so no process or shared memory is left.
struct Launcher(Child);

impl Drop for Launcher {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::SIGTERM);
        }
        let _ = self.0.wait();
    }
}

fn top_json(target: &str, cwd: &Path) -> Value {
    let o = covey(&["top", target, "--once", "--json"], cwd);
    assert!(o.status.success(), "covey top failed: {}", stderr(&o));
    assert!(o.stderr.is_empty(), "covey top wrote to stderr: {}", stderr(&o));
    serde_json::from_str(&stdout(&o)).unwrap_or_else(|e| panic!("not JSON ({e}): {}", stdout(&o)))
}

fn process<'a>(snap: &'a Value, name: &str) -> &'a Value {
    let all = snap["processes"].as_array().expect("a process list");
    all.iter().find(|p| p["name"] == name).unwrap_or_else(|| panic!("no {name} in {all:#?}"))
}

#[test]
fn top_shows_a_killed_robot_restarted_and_every_process_with_a_pid() {
    let dir = Scratch::new("top");
    let out = dir.join("soak");
    let robots = 6;
    let mut launcher = Launcher(spawn_covey(
        &[
            "soak",
            "--preset",
            "paper-consensus",
            "--robots",
            &robots.to_string(),
            "--duration",
            "30s",
            "--rate-hz",
            "50",
            "--restart",
            "on-failure",
            "--restart-delay",
            "0.5",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    ));
    let victim_id = 2;
    wait_until_stepping(&mut launcher.0, &out, victim_id, 2000);
    let victim = robot_pid(&launcher.0, victim_id);
    nix::sys::signal::kill(victim, nix::sys::signal::SIGKILL).unwrap();
    // The supervisor restarts it: a new pid beats, incarnation 1.
    let beat = out.join("processes").join(format!("robot-{victim_id}.beat"));
    let old_pid = victim.as_raw() as u32;
    wait_for("the restarted robot's beat", Duration::from_secs(60), || {
        assert!(launcher.0.try_wait().unwrap().is_none(), "the soak ended early");
        Heartbeat::read(&beat).is_some_and(|b| b.pid != old_pid && b.incarnation >= 1)
    });

    let snap = top_json(out.to_str().unwrap(), dir.path());
    assert_eq!(snap["run"]["live"], true, "{:#}", snap["run"]);
    assert_eq!(snap["run"]["mode"], "realtime");
    let all = snap["processes"].as_array().unwrap();
    assert_eq!(all.len(), robots + 2, "the robots, the oracle and discovery");
    for p in all {
        assert!(p["pid"].as_u64().is_some_and(|pid| pid > 0), "a process without a pid: {p:#}");
        assert!(p["rss_kb"].as_u64().is_some_and(|kb| kb > 0), "{p:#}");
    }
    let restarted = process(&snap, &format!("robot-{victim_id}"));
    assert!(restarted["restarts"].as_u64() >= Some(1), "{restarted:#}");
    assert!(restarted["incarnation"].as_u64() >= Some(1), "{restarted:#}");
    assert_ne!(restarted["pid"].as_u64(), Some(u64::from(old_pid)), "the new incarnation's pid");
    let other = process(&snap, "robot-0");
    assert_eq!((other["restarts"].as_u64(), other["incarnation"].as_u64()), (Some(0), Some(0)));
    assert!(snap["totals"]["restarts"].as_u64() >= Some(1));
    let events = snap["events"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e["kind"] == "restart" && e["process"] == format!("robot-{victim_id}")),
        "{events:#?}"
    );
    // The map: every robot that beat, inside Q's box, and the graph discovery published.
    let map = &snap["map"];
    assert_eq!(map["robots"].as_array().unwrap().len(), robots);
    let region = map["region"].as_array().unwrap();
    let (xs, ys): (Vec<f64>, Vec<f64>) =
        region.iter().map(|v| (v[0].as_f64().unwrap(), v[1].as_f64().unwrap())).unzip();
    let inside = |v: f64, vs: &[f64]| {
        let (lo, hi) = vs.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        v >= lo - 1e-6 && v <= hi + 1e-6
    };
    for r in map["robots"].as_array().unwrap() {
        assert!(inside(r["x"].as_f64().unwrap(), &xs) && inside(r["y"].as_f64().unwrap(), &ys), "{r}");
    }
    assert!(snap["totals"]["graph_members"].as_u64().is_some_and(|m| m > 0), "{:#}", snap["totals"]);
    assert!(!map["edges"].as_array().unwrap().is_empty(), "the graph's edges");

    // The same run by its prefix; and the screen as text.
    let prefix = read_json(&out.join("processes").join("run.json"))["prefix"].as_str().unwrap().to_string();
    let by_prefix = top_json(&prefix, dir.path());
    assert_eq!(by_prefix["run"]["prefix"], prefix.as_str());
    assert_eq!(by_prefix["run"]["folder"], snap["run"]["folder"]);
    let text = covey(&["top", out.to_str().unwrap(), "--once"], dir.path());
    assert!(text.status.success(), "{}", stderr(&text));
    let screen = stdout(&text);
    assert!(screen.starts_with("covey top ") && screen.contains(&format!("│robot-{victim_id} ")), "{screen}");

    let status = launcher.0.wait().unwrap();
    assert!(status.code().is_some(), "the soak ended by a signal");
    // Watching took nothing of the run's shared memory with it, and left nothing behind.
    assert_run_cleaned_up(&out);
    // After the run: the folder still reads, every process exited, no graph.
    let after = top_json(out.to_str().unwrap(), dir.path());
    assert_eq!(after["run"]["live"], false);
    assert!(after["processes"].as_array().unwrap().iter().all(|p| p["state"] == "exited"), "{after:#}");
    assert!(after["totals"]["graph_members"].is_null());
}

#[test]
fn a_folder_that_is_not_a_run_is_refused_in_one_line() {
    let dir = Scratch::new("top-bad");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = covey(&["top", empty.to_str().unwrap(), "--once", "--json"], dir.path());
    assert_refused("an empty folder", &o, "is not a covey run");
    assert!(stdout(&o).is_empty());
    let o = covey(&["top", dir.join("missing").to_str().unwrap(), "--once"], dir.path());
    assert_refused("a missing folder", &o, "no such folder");
    let o = covey(&["top", "cvy4194999x00000000_", "--once"], dir.path());
    assert_refused("a prefix whose launcher is gone", &o, "cvy4194999x00000000_");
    let o = covey(&["top", empty.to_str().unwrap(), "--json"], dir.path());
    assert_refused("--json without --once", &o, "--once");
}

/// `covey top` on a terminal: a pseudo-terminal from util-linux's `script` (120 x 40), the
/// screen's bytes collected as they come, keys written to it.
struct Screen {
    child: Child,
    bytes: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
}

impl Screen {
    fn start(run: &Path, cwd: &Path) -> Screen {
        let cmd = format!(
            "stty cols 120 rows 40; exec '{}' top '{}'",
            covey_tests::covey_bin().display(),
            run.display()
        );
        let mut child = std::process::Command::new("script")
            .args(["-qfec", &cmd, "/dev/null"])
            .current_dir(cwd)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("util-linux's script starts");
        let bytes = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut out = child.stdout.take().unwrap();
        let sink = bytes.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = std::io::Read::read(&mut out, &mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock().unwrap().extend_from_slice(&buf[..n]);
            }
        });
        Screen { child, bytes }
    }

    fn shown(&self, what: &str) -> bool {
        let bytes = self.bytes.lock().unwrap();
        bytes.windows(what.len()).any(|w| w == what.as_bytes())
    }

    fn wait_shown(&mut self, what: &str) {
        wait_for(&format!("`{what}` on the screen"), Duration::from_secs(30), || {
            assert!(self.child.try_wait().unwrap().is_none(), "covey top ended before showing {what}");
            self.shown(what)
        });
    }

    fn keys(&mut self, keys: &[u8]) {
        use std::io::Write;
        let stdin = self.child.stdin.as_mut().unwrap();
        stdin.write_all(keys).unwrap();
        stdin.flush().unwrap();
    }

    fn exit_code(&mut self) -> Option<i32> {
        wait_for("covey top to quit", Duration::from_secs(30), || self.child.try_wait().unwrap().is_some());
        self.child.wait().unwrap().code()
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        covey_tests::reap(&mut self.child);
    }
}

/// Entering and leaving the alternate screen (crossterm's EnterAlternateScreen and
/// LeaveAlternateScreen).
const ENTER: &str = "\x1b[?1049h";
const LEAVE: &str = "\x1b[?1049l";

#[test]
fn on_a_terminal_keys_sort_and_q_ctrl_c_or_sigterm_quit_restoring_the_screen() {
    let dir = Scratch::new("top-tty");
    let out = dir.join("run");
    covey_tests::Covey::run("paper-consensus", &out).duration(0.5).flag("robots", 4).succeeds(dir.path());
    for (quit, how) in [(Some(&b"q"[..]), "q"), (Some(&b"\x03"[..]), "Ctrl-C"), (None, "SIGTERM")] {
        let mut screen = Screen::start(&out, dir.path());
        // (Blank cells are skipped by cursor moves, so words are looked for one by one.)
        screen.wait_shown("swarm:");
        assert!(screen.shown(ENTER), "{how}: the alternate screen was not entered");
        assert!(screen.shown("state▼"), "{how}: sorted by state at first");
        screen.keys(b"\x1b[C"); // right arrow: the next column
        screen.wait_shown("steps▼");
        screen.keys(b"r");
        screen.wait_shown("▲");
        assert!(!screen.shown(LEAVE), "{how}: left the screen before quitting");
        match quit {
            Some(keys) => screen.keys(keys),
            None => {
                // `script` runs `covey top` as its child (the shell exec'd it).
                let top = covey_node::procfs::children(screen.child.id());
                assert_eq!(top.len(), 1, "{top:?}");
                let pid = nix::unistd::Pid::from_raw(top[0] as i32);
                nix::sys::signal::kill(pid, nix::sys::signal::SIGTERM).unwrap();
            }
        }
        // Raw mode makes Ctrl-C a key (not SIGINT); SIGTERM is taken: a clean exit each time,
        // the terminal given back.
        assert_eq!(screen.exit_code(), Some(0), "{how}: exit code");
        assert!(screen.shown(LEAVE), "{how}: the alternate screen was not left");
    }
}
