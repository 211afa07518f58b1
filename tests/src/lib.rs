//! Helpers for the end-to-end tests: find the built `covey` binary, run it ([`covey`],
//! [`spawn_covey`], or the usual form of a run through [`Covey`]), give each test its own scratch
//! folder that is removed afterwards, judge refusals of bad input ([`assert_refused`],
//! [`assert_edits_refused`]), find a run's processes and check that nothing of it is left.

use covey_node::procfs;
use std::ffi::OsStr;
use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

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
pub fn covey<S: AsRef<OsStr>>(args: &[S], cwd: &Path) -> Output {
    Command::new(covey_bin()).args(args).current_dir(cwd).output().expect("covey starts")
}

/// `covey run` or `covey simulate` of a preset into an output folder, without figures or
/// progress output: the form most tests start from. Flags are added by name
/// (`.flag("rate-hz", 100)`) or by the shorthands for the common ones.
#[derive(Debug, Clone)]
pub struct Covey {
    command: &'static str,
    preset: String,
    out: PathBuf,
    flags: Vec<String>,
}

impl Covey {
    /// `covey run`: the swarm as processes (lockstep unless [`Covey::mode`] says otherwise).
    pub fn run(preset: &str, out: &Path) -> Covey {
        Covey::new("run", preset, out)
    }

    /// `covey simulate`: the in-process simulator.
    pub fn simulate(preset: &str, out: &Path) -> Covey {
        Covey::new("simulate", preset, out)
    }

    fn new(command: &'static str, preset: &str, out: &Path) -> Covey {
        Covey { command, preset: preset.to_string(), out: out.to_path_buf(), flags: Vec::new() }
    }

    /// Adds `--<name> <value>`.
    pub fn flag(mut self, name: &str, value: impl Display) -> Covey {
        self.flags.extend([format!("--{name}"), value.to_string()]);
        self
    }

    /// `--mode lockstep|realtime`.
    pub fn mode(self, mode: &str) -> Covey {
        self.flag("mode", mode)
    }

    /// `--duration <seconds>`.
    pub fn duration(self, seconds: impl Display) -> Covey {
        self.flag("duration", seconds)
    }

    /// `--seed <seed>`.
    pub fn seed(self, seed: impl Display) -> Covey {
        self.flag("seed", seed)
    }

    fn args(&self) -> Vec<String> {
        let mut args = vec![self.command.to_string(), "--preset".into(), self.preset.clone()];
        args.extend(self.flags.iter().cloned());
        args.extend([
            "--out".into(),
            self.out.display().to_string(),
            "--no-figures".into(),
            "--quiet".into(),
        ]);
        args
    }

    /// Runs it in `cwd` to the end.
    ///
    /// # Panics
    /// If the process cannot be started.
    pub fn output(&self, cwd: &Path) -> Output {
        covey(&self.args(), cwd)
    }

    /// Runs it in `cwd` to the end and requires it to succeed.
    ///
    /// # Panics
    /// If it cannot be started or fails (with its stderr).
    pub fn succeeds(&self, cwd: &Path) -> Output {
        let o = self.output(cwd);
        assert!(o.status.success(), "covey {} failed: {}", self.command, stderr(&o));
        o
    }

    /// Starts it in `cwd` without waiting for it (stdout and stderr piped).
    ///
    /// # Panics
    /// If the process cannot be started.
    pub fn spawn(&self, cwd: &Path) -> std::process::Child {
        spawn_covey(&self.args(), cwd)
    }
}

/// `o` is how covey refuses bad input: exit code 2, no panic, and one line on stderr,
/// `error: ...`, that contains `expect` (the field, flag or file at fault).
///
/// # Panics
/// If it is not; the message starts with `case`.
pub fn assert_refused(case: &str, o: &Output, expect: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{case}: exit code {:?}, stderr: {err}", o.status.code());
    assert!(!err.contains("panicked"), "{case}: panicked: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{case}: error is not one line: {err}");
    assert!(err.starts_with("error: "), "{case}: {err}");
    assert!(err.contains(expect), "{case}: error does not name `{expect}`: {err}");
}

/// Each case `(name, (find, replace), expect)` edits `text` (its first `find` becomes
/// `replace`), writes it into `dir` and gives it to `covey <command> <file> --out <out> --quiet`:
/// every edit must be refused ([`assert_refused`]) without creating the output folder.
///
/// # Panics
/// If `text` lacks a case's `find`, or a case is not refused so.
pub fn assert_edits_refused(dir: &Scratch, command: &str, text: &str, cases: &[(&str, (&str, &str), &str)]) {
    for (i, (case, (find, replace), expect)) in cases.iter().enumerate() {
        assert!(text.contains(find), "{case}: the text to edit has no `{find}`");
        let path = dir.join(&format!("case{i}.toml"));
        std::fs::write(&path, text.replacen(find, replace, 1)).expect("the edited file is written");
        let out = dir.join(&format!("out{i}"));
        let args = [
            OsStr::new(command),
            path.as_os_str(),
            OsStr::new("--out"),
            out.as_os_str(),
            OsStr::new("--quiet"),
        ];
        let o = covey(&args, dir.path());
        assert_refused(case, &o, expect);
        assert!(!out.exists(), "{case}: an output folder was created");
    }
}

/// Waits until `ready()`, polling every 20 ms.
///
/// # Panics
/// If that takes longer than `limit` (naming `what`), or `ready` panics.
pub fn wait_for(what: &str, limit: Duration, mut ready: impl FnMut() -> bool) {
    let until = Instant::now() + limit;
    while !ready() {
        assert!(Instant::now() < until, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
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
pub fn spawn_covey<S: AsRef<OsStr>>(args: &[S], cwd: &Path) -> std::process::Child {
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
    wait_for(&format!("robot {robot} to get going"), Duration::from_secs(30), || {
        let stepping = std::fs::metadata(&record).map_or(0, |m| m.len()) >= bytes;
        assert!(
            stepping || child.try_wait().expect("the run can be polled").is_none(),
            "the run ended early"
        );
        stepping
    });
}

/// Whether a command line (arguments each followed by a space) starts a robot: the robot role's
/// own executable (`covey-robot`, which the launcher uses where it is built) or `covey robot`.
pub fn is_robot_command(cmd: &str) -> bool {
    cmd.split(' ').next().is_some_and(|exe| exe.ends_with("/covey-robot")) || cmd.contains(" robot ")
}

/// The process of robot `robot` among the children of the launcher `launcher`.
///
/// # Panics
/// If the launcher has no such child.
pub fn robot_pid(launcher: &std::process::Child, robot: u32) -> nix::unistd::Pid {
    let suffix = format!("--id {robot} ");
    children_of(launcher.id())
        .into_iter()
        .find(|(_, cmd)| is_robot_command(cmd) && cmd.ends_with(&suffix))
        .map(|(pid, _)| nix::unistd::Pid::from_raw(pid as i32))
        .unwrap_or_else(|| panic!("robot {robot} is not a child of the launcher"))
}

/// Whether the tests run as root (then runs across hosts are network namespaces, and SCHED_FIFO
/// and locked memory are permitted).
pub fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"))
}

/// The link-fault flags of `covey run --hosts` and `covey host` (one clap struct) refused in one
/// line before anything starts: `run` gives the command line with the flags appended; `dir`
/// holds the plan files it writes.
///
/// # Panics
/// If a bad value is not refused so.
pub fn assert_link_faults_refused(dir: &Scratch, run: impl Fn(&[&str]) -> Output) {
    assert_refused("loss above 1", &run(&["--loss", "1.5"]), "--loss must be a probability in [0, 1]");
    assert_refused("negative delay", &run(&["--delay-ms", "-2"]), "--delay-ms");
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, "[[link]]\nfrom = 5\nloss = 0.1\n").expect("the plan is written");
    let plan_arg = plan.display().to_string();
    assert_refused("a host beyond the run", &run(&["--link-faults", &plan_arg]), "host 5");
}

/// A test's own child, killed and reaped if the test ends (or fails) before it does.
#[derive(Debug)]
pub struct Reaped(pub Option<std::process::Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            reap(c);
        }
    }
}

/// The certificate folders (`--tls`) of launcher `pid`: `covey-tls-<pid>x<nonce>` in the temp
/// folder.
pub fn certificate_folders(pid: u32) -> Vec<PathBuf> {
    let stem = format!("covey-tls-{pid}x");
    std::fs::read_dir(std::env::temp_dir())
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// Asserts a robot's counters (`processes/robot-<id>.json`) say its loop allocated nothing of
/// its own over `steps` steps: the counter is real (the same thread allocated while it set up),
/// the loop's own count is 0, and what iceoryx2 0.10 allocates inside, accounted apart, is at
/// most one block per loaned sample or request (two loans a step) plus connection set-up.
pub fn assert_loop_allocates_nothing_of_its_own(id: impl Display, c: &serde_json::Value, steps: u64) {
    let startup = c["startup_allocations"].as_u64();
    assert!(startup.is_some_and(|n| n > 0), "robot {id}: no allocations counted at set-up: {c}");
    assert_eq!(
        c["loop_allocations"].as_u64(),
        Some(0),
        "robot {id} allocated in its loop, by part: {}",
        c["loop_allocations_by_part"]
    );
    let loans = c["loop_allocations_by_part"]["iceoryx2 loan"].as_u64().unwrap_or(0);
    assert!(loans <= 2 * steps, "robot {id}: {loans} loan allocations in {steps} steps");
    let by_part = c["loop_allocations_by_part"].as_object().unwrap();
    assert!(
        by_part.keys().all(|k| k.starts_with("iceoryx2 ")),
        "robot {id}: allocations outside iceoryx2: {by_part:?}"
    );
}
