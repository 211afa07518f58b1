//! Helpers for the end-to-end tests: find the built `covey` binary, run it, and give each test its
//! own scratch folder that is removed afterwards.

use covey_node::procfs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The `covey` binary built beside this test executable (`target/<profile>/covey`).
///
/// # Panics
/// If it has not been built: run the tests through `cargo test --workspace` or
/// `cargo nextest run --workspace`, which build it (the `covey` package has integration tests).
pub fn covey_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows its own path");
    let profile_dir = exe.parent().and_then(Path::parent).expect("tests run from target/<profile>/deps");
    let bin = profile_dir.join(format!("covey{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} is missing: run the tests with `cargo nextest run --workspace` (or `cargo test --workspace`), which builds it",
        bin.display()
    );
    bin
}

/// Runs `covey` with `args` in `cwd`.
///
/// # Panics
/// If the process cannot be started.
pub fn covey(args: &[&str], cwd: &Path) -> Output {
    Command::new(covey_bin()).args(args).current_dir(cwd).output().expect("covey starts")
}

/// A scratch folder unique to one test, removed on drop.
#[derive(Debug)]
pub struct Scratch {
    path: PathBuf,
}

impl Scratch {
    /// # Panics
    /// If the folder cannot be created.
    pub fn new(label: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("covey-test-{label}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("scratch folder");
        Scratch { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn join(&self, p: &str) -> PathBuf {
        self.path.join(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Reads a JSON file.
///
/// # Panics
/// If it is missing or not JSON.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A final metric from a `summary.json`.
///
/// # Panics
/// If the field is missing.
pub fn final_metric(summary: &serde_json::Value, name: &str) -> f64 {
    summary["final_metrics"][name].as_f64().unwrap_or_else(|| panic!("summary has no final_metrics.{name}"))
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Starts `covey` with `args` in `cwd` without waiting for it.
///
/// # Panics
/// If the process cannot be started.
pub fn spawn_covey(args: &[&str], cwd: &Path) -> std::process::Child {
    Command::new(covey_bin())
        .args(args)
        .current_dir(cwd)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("covey starts")
}

/// The processes whose parent is `pid`, with their command lines (each argument followed by a
/// space).
pub fn children_of(pid: u32) -> Vec<(u32, String)> {
    procfs::children(pid)
        .into_iter()
        .map(|child| (child, procfs::cmdline(child).unwrap_or_default()))
        .collect()
}

/// Processes on the machine whose command line contains `needle`.
pub fn processes_matching(needle: &str) -> Vec<u32> {
    procfs::pids()
        .into_iter()
        .filter(|&pid| procfs::cmdline(pid).unwrap_or_default().contains(needle))
        .collect()
}

/// CLOCK_MONOTONIC in nanoseconds (the clock covey's processes stamp events with).
pub fn monotonic_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("monotonic clock");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Files in /dev/shm whose name starts with `prefix`.
pub fn shm_files_with_prefix(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// After a run in `out`: no process of it is left and no shared-memory file of its prefix.
///
/// # Panics
/// If something of the run is left.
pub fn assert_run_cleaned_up(out: &Path) {
    let summary = read_json(&out.join("summary.json"));
    let prefix = summary["iceoryx2_prefix"].as_str().expect("summary names the run's prefix").to_string();
    assert!(prefix.starts_with("cvy"), "unexpected prefix {prefix}");
    let left = shm_files_with_prefix(&prefix);
    assert!(left.is_empty(), "shared memory of the run is left in /dev/shm: {left:?}");
    assert_eq!(summary["leftover_resources"].as_array().map(Vec::len), Some(0), "the run reports leftovers");
    let spec = out.join("processes").join("run.json");
    let procs = processes_matching(&spec.display().to_string());
    assert!(procs.is_empty(), "processes of the run are still alive: {procs:?}");
}

/// Kills and reaps `child` if it still runs (a test's own child, by its PID).
pub fn reap(child: &mut std::process::Child) {
    if child.try_wait().ok().flatten().is_none() {
        let _ = child.kill();
    }
    let _ = child.wait();
}

/// Waits until robot `robot`'s record in the run folder `out` holds `bytes` bytes (it is stepping).
///
/// # Panics
/// If that takes more than 30 s or the run ends first.
pub fn wait_until_stepping(child: &mut std::process::Child, out: &Path, robot: u32, bytes: u64) {
    let record = out.join("processes").join(format!("robot-{robot}.csv"));
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::fs::metadata(&record).map_or(0, |m| m.len()) < bytes {
        assert!(std::time::Instant::now() < deadline, "robot {robot} never got going");
        assert!(child.try_wait().expect("the run can be polled").is_none(), "the run ended early");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The process of robot `robot` among the children of the launcher `launcher`.
///
/// # Panics
/// If the launcher has no such child.
pub fn robot_pid(launcher: &std::process::Child, robot: u32) -> nix::unistd::Pid {
    let suffix = format!("--id {robot} ");
    children_of(launcher.id())
        .into_iter()
        .find(|(_, cmd)| cmd.contains(" robot ") && cmd.ends_with(&suffix))
        .map(|(pid, _)| nix::unistd::Pid::from_raw(pid as i32))
        .unwrap_or_else(|| panic!("robot {robot} is not a child of the launcher"))
}
