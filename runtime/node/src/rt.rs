//! Real-time settings of a process: CPU affinity, scheduling priority (SCHED_FIFO or nice) and
//! locked memory. Each is applied when the system permits it; what took effect is reported, never
//! assumed.

use serde::{Deserialize, Serialize};

/// How a process is scheduled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Priority {
    /// Leave the scheduler as inherited.
    #[default]
    Inherit,
    /// SCHED_OTHER with this nice value (-20 ..= 19).
    Nice(i32),
    /// SCHED_FIFO at this level (1 ..= 99).
    Fifo(i32),
}

/// What to ask for.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtSettings {
    /// CPUs the process may run on; empty: any.
    #[serde(default)]
    pub cpus: Vec<usize>,
    #[serde(default)]
    pub priority: Priority,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` at start-up.
    #[serde(default)]
    pub lock_memory: bool,
}

/// What took effect; each `*_error` says why a request did not.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtApplied {
    /// The CPUs the process is allowed on after applying (read back from the kernel).
    pub cpus: Vec<usize>,
    pub cpus_error: Option<String>,
    /// `SCHED_FIFO <n>`, `SCHED_OTHER nice <n>`, ...: read back after applying.
    pub scheduler: String,
    pub priority_error: Option<String>,
    pub memory_locked: bool,
    pub lock_error: Option<String>,
}

impl RtApplied {
    /// Whether everything that was asked for took effect.
    pub fn complete(&self) -> bool {
        self.cpus_error.is_none() && self.priority_error.is_none() && self.lock_error.is_none()
    }

    /// One line for a log: what was refused, or `as requested`.
    pub fn describe(&self) -> String {
        let refused: Vec<&str> = [&self.cpus_error, &self.priority_error, &self.lock_error]
            .into_iter()
            .filter_map(|e| e.as_deref())
            .collect();
        let base = format!(
            "{}, cpus {:?}, memory {}",
            self.scheduler,
            self.cpus,
            if self.memory_locked { "locked" } else { "not locked" }
        );
        if refused.is_empty() {
            base
        } else {
            format!("{base} (refused: {})", refused.join("; "))
        }
    }
}

/// Applies `settings` to the calling process (affinity and priority to the calling thread, which
/// threads created later inherit) and reports what took effect.
pub fn apply(settings: &RtSettings) -> RtApplied {
    let mut applied = RtApplied::default();
    if !settings.cpus.is_empty() {
        applied.cpus_error = set_affinity(&settings.cpus).err();
    }
    match settings.priority {
        Priority::Inherit => {}
        Priority::Nice(n) => applied.priority_error = set_nice(n).err(),
        Priority::Fifo(level) => applied.priority_error = set_fifo(level).err(),
    }
    if settings.lock_memory {
        use nix::sys::mman::{mlockall, MlockAllFlags};
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => applied.memory_locked = true,
            Err(e) => applied.lock_error = Some(format!("mlockall: {e}")),
        }
    }
    applied.cpus = current_cpus();
    applied.scheduler = current_scheduler();
    applied
}

fn set_affinity(cpus: &[usize]) -> Result<(), String> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    for &c in cpus {
        set.set(c).map_err(|e| format!("cpu {c}: {e}"))?;
    }
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .map_err(|e| format!("sched_setaffinity {cpus:?}: {e}"))
}

/// The CPUs the calling thread may run on.
pub fn current_cpus() -> Vec<usize> {
    use nix::sched::{sched_getaffinity, CpuSet};
    match sched_getaffinity(nix::unistd::Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count()).filter(|&c| set.is_set(c).unwrap_or(false)).collect(),
        Err(_) => Vec::new(),
    }
}

#[allow(unsafe_code)]
fn set_fifo(level: i32) -> Result<(), String> {
    let param = libc::sched_param { sched_priority: level };
    // SAFETY: plain system call on the calling thread with a valid, initialised parameter.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!("SCHED_FIFO {level}: {}", std::io::Error::last_os_error()))
    }
}

#[allow(unsafe_code)]
fn set_nice(nice: i32) -> Result<(), String> {
    // SAFETY: plain system call on the calling process.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!("nice {nice}: {}", std::io::Error::last_os_error()))
    }
}

/// The size of a memory page, bytes.
#[allow(unsafe_code)]
pub fn page_size() -> u64 {
    // SAFETY: sysconf reads a constant of the system.
    let size = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(size).unwrap_or(4096)
}

/// The calling thread's scheduling policy, as text.
#[allow(unsafe_code)]
pub fn current_scheduler() -> String {
    // SAFETY: plain system calls on the calling thread; `param` is written by the kernel.
    let (policy, level, nice) = unsafe {
        let policy = libc::sched_getscheduler(0);
        let mut param = libc::sched_param { sched_priority: 0 };
        libc::sched_getparam(0, &mut param);
        (policy, param.sched_priority, libc::getpriority(libc::PRIO_PROCESS, 0))
    };
    match policy {
        libc::SCHED_FIFO => format!("SCHED_FIFO {level}"),
        libc::SCHED_RR => format!("SCHED_RR {level}"),
        libc::SCHED_OTHER => format!("SCHED_OTHER nice {nice}"),
        libc::SCHED_BATCH => format!("SCHED_BATCH nice {nice}"),
        libc::SCHED_IDLE => "SCHED_IDLE".to_string(),
        other => format!("policy {other}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_nothing_refused() {
        let applied = apply(&RtSettings::default());
        assert!(applied.complete(), "{applied:?}");
        assert!(!applied.memory_locked);
        assert!(!applied.cpus.is_empty());
        assert!(applied.scheduler.starts_with("SCHED_"), "{}", applied.scheduler);
    }

    #[test]
    fn an_impossible_cpu_is_reported_not_applied() {
        let applied = apply(&RtSettings { cpus: vec![100_000], ..Default::default() });
        assert!(applied.cpus_error.is_some(), "{applied:?}");
        assert!(!applied.complete());
        assert!(applied.describe().contains("refused"));
    }

    #[test]
    fn affinity_to_the_first_allowed_cpu_reads_back() {
        // In a thread of its own, so the test runner's other threads keep their affinity.
        std::thread::spawn(|| {
            let first = current_cpus()[0];
            let applied = apply(&RtSettings { cpus: vec![first], ..Default::default() });
            assert_eq!(applied.cpus, vec![first], "{applied:?}");
        })
        .join()
        .unwrap();
    }
}
