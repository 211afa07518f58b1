//! The children of a run: each process with its arguments, how every incarnation of it ended,
//! and the table of them all: start, restart, `go`, signals, reaping and the shutdown.

use covey_node::RunSpec;
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Why a process could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot {what}: {source}")]
pub struct SpawnError {
    /// What was being done, e.g. `start robot-3 (/path/to/covey)`.
    pub what: String,
    pub source: std::io::Error,
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SpawnError {
    let what = what.into();
    move |source| SpawnError { what, source }
}

/// A part of the swarm that is started as one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcessGroup {
    Oracle,
    Discovery,
    Robots,
}

impl ProcessGroup {
    pub fn name(self) -> &'static str {
        match self {
            ProcessGroup::Oracle => "oracle",
            ProcessGroup::Discovery => "discovery",
            ProcessGroup::Robots => "robots",
        }
    }
}

/// How a process ended.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ExitRecord {
    pub name: String,
    pub pid: u32,
    pub incarnation: u32,
    pub code: Option<i32>,
    pub signal: Option<i32>,
}

/// One child process (its current incarnation; earlier ones are in `history`).
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    /// The arguments it was started with (a restart adds `--incarnation <n>`).
    pub args: Vec<String>,
    pub child: Child,
    pub status: Option<ExitStatus>,
    /// 0 for the first start, n after n restarts.
    pub incarnation: u32,
    /// How its earlier incarnations ended.
    pub history: Vec<ExitRecord>,
}

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has exited (reaping it if so).
    pub fn poll(&mut self) -> bool {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status.is_some()
    }

    /// Whether it has exited: asks the kernel (reaping it if so) only when `look`, else answers
    /// what the last look found (see [`Processes::any_exited`]).
    pub fn poll_if(&mut self, look: bool) -> bool {
        if look {
            self.poll()
        } else {
            self.status.is_some()
        }
    }

    /// `robot-3` -> `Some(3)`.
    pub fn robot_id(&self) -> Option<u32> {
        self.name.strip_prefix("robot-").and_then(|i| i.parse().ok())
    }

    /// Sends `signal` if it still runs. Only processes this launcher started, by their PID.
    pub fn signal(&mut self, signal: nix::sys::signal::Signal) -> bool {
        !self.poll() && nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid() as i32), signal).is_ok()
    }

    fn terminate(&mut self) {
        self.signal(nix::sys::signal::SIGTERM);
    }

    fn kill(&mut self) {
        if self.status.is_none() {
            // A stopped process must be continued to act on anything but SIGKILL; SIGKILL works.
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// How the current incarnation ended (`None` while it runs).
    pub fn exit_record(&self) -> Option<ExitRecord> {
        use std::os::unix::process::ExitStatusExt;
        let s = self.status?;
        Some(ExitRecord {
            name: self.name.clone(),
            pid: self.pid(),
            incarnation: self.incarnation,
            code: s.code(),
            signal: s.signal(),
        })
    }
}

/// The robot role's own executable (`covey-robot`, built beside `covey`): a robot started from
/// it maps none of the code of the other roles (the bridge's Zenoh, the recorder's Foxglove),
/// which a robot that locks its memory would otherwise hold resident.
pub const ROBOT_EXE: &str = "covey-robot";

/// What runs `exe args`: `covey robot ...` as `covey-robot ...` where that sits beside `exe`,
/// everything else as given.
fn program<'a>(exe: &Path, args: &'a [String]) -> (std::path::PathBuf, &'a [String]) {
    if args.first().is_some_and(|a| a == "robot") {
        let lean = exe.with_file_name(ROBOT_EXE);
        if lean.is_file() {
            return (lean, &args[1..]);
        }
    }
    (exe.to_path_buf(), args)
}

/// How long the recorder may take past the others' grace to finish its file.
const RECORDER_GRACE: Duration = Duration::from_secs(60);

/// Every process of a run; dropping it stops and reaps whatever still runs.
#[derive(Debug, Default)]
pub struct Processes {
    pub all: Vec<Proc>,
}

impl Processes {
    /// Whether some child of this process has exited and is not reaped yet: one
    /// `waitid(P_ALL, WEXITED | WNOHANG | WNOWAIT)`, which reaps nothing, in place of a `waitpid`
    /// per child (the supervisor looks every 5 ms: at 500 robots, twice over, that was 200,000
    /// system calls a second). An error (no child left) answers yes, so each child is asked.
    pub fn any_exited() -> bool {
        use nix::sys::wait::{waitid, Id, WaitPidFlag, WaitStatus};
        let flags = WaitPidFlag::WEXITED | WaitPidFlag::WNOHANG | WaitPidFlag::WNOWAIT;
        !matches!(waitid(Id::All, flags), Ok(WaitStatus::StillAlive))
    }

    fn start(spec: &RunSpec, exe: &Path, name: &str, args: &[String]) -> Result<Child, SpawnError> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(spec.dir.join(format!("{name}.log")))
            .map_err(io(format!("open the log of {name}")))?;
        let (exe, args) = program(exe, args);
        Command::new(&exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(io(format!("start {name} ({})", exe.display())))
    }

    /// Starts process `name` (`exe` with `args`; its stderr goes to `<name>.log` in the run folder).
    ///
    /// # Errors
    /// The log cannot be opened or the process cannot be started.
    pub fn spawn(
        &mut self,
        spec: &RunSpec,
        exe: &Path,
        name: &str,
        args: &[String],
    ) -> Result<(), SpawnError> {
        let child = Self::start(spec, exe, name, args)?;
        self.all.push(Proc {
            name: name.to_string(),
            args: args.to_vec(),
            child,
            status: None,
            incarnation: 0,
            history: Vec::new(),
        });
        Ok(())
    }

    /// Starts the next incarnation of the exited process `index`; its ready file is removed
    /// first, so readiness means the new one is ready.
    ///
    /// # Errors
    /// The process cannot be started.
    pub fn respawn(&mut self, index: usize, spec: &RunSpec, exe: &Path) -> Result<(), SpawnError> {
        let p = &mut self.all[index];
        debug_assert!(p.status.is_some(), "only an exited process is restarted");
        if let Some(record) = p.exit_record() {
            p.history.push(record);
        }
        let _ = std::fs::remove_file(spec.ready_path(&p.name));
        let incarnation = p.incarnation + 1;
        let mut args = p.args.clone();
        // The oracle keeps no state worth telling it about.
        if p.name != "oracle" {
            args.extend(["--incarnation".to_string(), incarnation.to_string()]);
        }
        p.child = Self::start(spec, exe, &p.name, &args)?;
        p.status = None;
        p.incarnation = incarnation;
        Ok(())
    }

    /// Sends `go <start_ns>` to process `index` (once; its stdin is closed after).
    pub fn go(&mut self, index: usize, start_ns: u64) {
        if let Some(mut stdin) = self.all[index].child.stdin.take() {
            let _ = writeln!(stdin, "go {start_ns}");
        }
    }

    /// Every incarnation of every process, in start order.
    pub fn exits(&self) -> Vec<ExitRecord> {
        let mut out = Vec::new();
        for p in &self.all {
            out.extend(p.history.iter().cloned());
            out.push(p.exit_record().unwrap_or(ExitRecord {
                name: p.name.clone(),
                pid: p.pid(),
                incarnation: p.incarnation,
                code: None,
                signal: None,
            }));
        }
        out
    }

    /// Stops everything still running: SIGTERM (and SIGCONT for a stopped one), a grace period,
    /// then SIGKILL; all reaped.
    pub fn shutdown(&mut self, grace: Duration) {
        for p in &mut self.all {
            p.terminate();
            p.signal(nix::sys::signal::SIGCONT);
        }
        let until = Instant::now() + grace;
        while Instant::now() < until && !self.all.iter_mut().all(Proc::poll) {
            std::thread::sleep(Duration::from_millis(10));
        }
        // The recorder writes what it still holds, then the file's index and summary: killed,
        // the file would be unreadable, so it gets longer.
        let until = Instant::now() + RECORDER_GRACE;
        while Instant::now() < until && self.all.iter_mut().any(|p| p.name == "recorder" && !p.poll()) {
            std::thread::sleep(Duration::from_millis(10));
        }
        for p in &mut self.all {
            p.kill();
        }
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(2));
    }
}
