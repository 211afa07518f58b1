//! What every case of a bench run shares: the executable its peers run, the socket folder, the
//! stop flag (SIGINT/SIGTERM), the real-time policy and the iceoryx2 prefixes to remove at the end.

use crate::error::BenchError;
use covey_node::rt::{Priority, RtSettings};
use covey_node::transport::RunPrefix;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// SCHED_FIFO level of the periodic loops (bare thread, robot loop, cyclictest) when permitted.
pub const FIFO_LEVEL: i32 = 80;

/// The shared state of one bench run. Dropping it removes every iceoryx2 resource of the run's
/// prefixes and the socket folder.
#[derive(Debug)]
pub struct Env {
    pub exe: PathBuf,
    pub sock_dir: PathBuf,
    pub stop: Arc<AtomicBool>,
    /// Ask for affinity, SCHED_FIFO and mlockall.
    pub rt: bool,
    pub cpus: Vec<usize>,
    prefixes: Mutex<Vec<RunPrefix>>,
}

impl Env {
    /// # Errors
    /// The socket folder cannot be created.
    pub fn new(exe: PathBuf, rt: bool, stop: Arc<AtomicBool>) -> Result<Env, BenchError> {
        let sock_dir = std::env::temp_dir().join(format!("covey-bench-{}", std::process::id()));
        std::fs::create_dir_all(&sock_dir).map_err(BenchError::output(&sock_dir))?;
        let cpus = covey_node::rt::current_cpus();
        Ok(Env { exe, sock_dir, stop, rt, cpus, prefixes: Mutex::new(Vec::new()) })
    }

    /// A fresh iceoryx2 prefix for one case, removed at the end of the run.
    pub fn prefix(&self) -> RunPrefix {
        // Two prefixes generated in the same nanosecond would collide: wait for a distinct one.
        let mut list = self.prefixes.lock().expect("the prefix list is not poisoned");
        let mut p = RunPrefix::generate();
        while list.contains(&p) {
            std::thread::yield_now();
            p = RunPrefix::generate();
        }
        list.push(p.clone());
        p
    }

    /// Removes the resources of `prefix` now (the end of its case).
    pub fn release(&self, prefix: &RunPrefix) {
        prefix.remove_resources();
    }

    /// `Err(Interrupted)` once SIGINT or SIGTERM has arrived.
    ///
    /// # Errors
    /// The run was interrupted.
    pub fn check(&self) -> Result<(), BenchError> {
        if self.stopped() {
            Err(BenchError::Interrupted)
        } else {
            Ok(())
        }
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The settings of a messaging endpoint: pinned to the `side`-th CPU (0 or 1) when there are two,
    /// normal scheduling (a spinning SCHED_FIFO process could starve the machine).
    pub fn endpoint(&self, side: usize) -> RtSettings {
        if !self.rt || self.cpus.len() < 2 {
            return RtSettings::default();
        }
        RtSettings {
            cpus: vec![self.cpus[side % self.cpus.len()]],
            priority: Priority::Inherit,
            lock_memory: true,
        }
    }

    /// The settings of a periodic loop: SCHED_FIFO and locked memory, any CPU.
    pub fn periodic(&self) -> RtSettings {
        if !self.rt {
            return RtSettings::default();
        }
        RtSettings { cpus: Vec::new(), priority: Priority::Fifo(FIFO_LEVEL), lock_memory: true }
    }

    /// Removes every resource of every prefix of the run, and the socket folder.
    pub fn cleanup(&self) {
        if let Ok(list) = self.prefixes.lock() {
            for p in list.iter() {
                p.remove_resources();
            }
        }
        let _ = std::fs::remove_dir_all(&self.sock_dir);
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        self.cleanup();
    }
}
