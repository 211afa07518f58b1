//! The bench's child processes: peers (`covey bench-peer`) and `covey run` swarms. Every child is
//! ended by its own PID and reaped, also when the bench fails or is interrupted (on drop).

use crate::error::BenchError;
use crate::peer::{PeerReport, PeerSpec};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// A running peer, its stdin (closing it stops the peer) and its stdout lines.
pub struct Peer {
    name: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
}

impl Peer {
    /// Starts `exe bench-peer --spec <json>`.
    ///
    /// # Errors
    /// The process cannot be started.
    pub fn spawn(exe: &Path, name: &str, spec: &PeerSpec) -> Result<Peer, BenchError> {
        let json = serde_json::to_string(spec).expect("a peer spec serialises");
        let mut child = Command::new(exe)
            .args(["bench-peer", "--spec", &json])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| BenchError::Spawn { what: format!("the {name}"), source })?;
        let stdout = child.stdout.take().expect("stdout is piped");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stdin = child.stdin.take();
        Ok(Peer { name: name.to_string(), child, stdin, lines })
    }

    fn line(&mut self, timeout: Duration) -> Result<String, BenchError> {
        match self.lines.recv_timeout(timeout) {
            Ok(l) => Ok(l),
            Err(RecvTimeoutError::Timeout) => {
                Err(self.failed(format!("no answer within {:.0} s", timeout.as_secs_f64())))
            }
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
                Err(self.failed(format!("it exited ({status})")))
            }
        }
    }

    fn failed(&self, detail: String) -> BenchError {
        BenchError::Peer { what: self.name.clone(), detail }
    }

    /// Waits for the `ready` line; returns the UDP port it names.
    ///
    /// # Errors
    /// The peer did not get ready within `timeout`.
    pub fn ready(&mut self, timeout: Duration) -> Result<Option<u16>, BenchError> {
        let line = self.line(timeout)?;
        let rest = line
            .strip_prefix("ready ")
            .ok_or_else(|| self.failed(format!("it said `{line}` instead of `ready`")))?;
        Ok(rest.trim().parse().ok())
    }

    /// Closes its stdin (the peer stops), reads its report and reaps it.
    ///
    /// # Errors
    /// No report within `timeout`, or the peer reported an error.
    pub fn finish(mut self, timeout: Duration) -> Result<PeerReport, BenchError> {
        self.stdin = None;
        let deadline = Instant::now() + timeout;
        let report = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let line = self.line(left.max(Duration::from_millis(1)))?;
            if line.starts_with('{') {
                break serde_json::from_str::<PeerReport>(&line)
                    .map_err(|e| self.failed(format!("its report is not valid: {e}")))?;
            }
        };
        let _ = self.child.wait();
        match &report.error {
            Some(e) => Err(self.failed(e.clone())),
            None => Ok(report),
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        end_child(&mut self.child, Duration::from_millis(500));
    }
}

/// Ends `child` if it still runs: SIGTERM by its PID, then SIGKILL after `grace`; always reaps.
pub fn end_child(child: &mut Child, grace: Duration) {
    if child.try_wait().ok().flatten().is_some() {
        return;
    }
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}
