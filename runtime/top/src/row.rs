//! One process's row of the table: what the snapshot builds and the sort orders (apart from
//! both, so that neither depends on the other).

use serde::Serialize;

/// What a process is doing, by /proc and its beat.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcState {
    Running,
    Sleeping,
    /// No whole beat yet (just started, or never got that far).
    Starting,
    /// Its watchdog flagged it (deadline overruns in a row).
    Flagged,
    /// SIGSTOP (a fault plan's freeze, or a debugger).
    Stopped,
    /// Alive, but its beat is older than the snapshot's `STALE_BEAT_NS`: hung.
    Stale,
    /// Dead, not yet reaped.
    Zombie,
    /// Its pid is gone.
    Exited,
}

impl ProcState {
    /// The state /proc gives as a letter (`None`: no such process).
    pub fn from_proc(letter: Option<char>) -> ProcState {
        match letter {
            None => ProcState::Exited,
            Some('Z' | 'X' | 'x') => ProcState::Zombie,
            Some('T' | 't') => ProcState::Stopped,
            Some('R') => ProcState::Running,
            Some(_) => ProcState::Sleeping,
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            ProcState::Running => "running",
            ProcState::Sleeping => "sleeping",
            ProcState::Starting => "starting",
            ProcState::Flagged => "flagged",
            ProcState::Stopped => "stopped",
            ProcState::Stale => "stale",
            ProcState::Zombie => "zombie",
            ProcState::Exited => "exited",
        }
    }

    /// How bad it is, for sorting worst first: running and sleeping are the same (fine).
    pub fn severity(self) -> u8 {
        match self {
            ProcState::Running | ProcState::Sleeping => 0,
            ProcState::Starting => 1,
            ProcState::Flagged => 2,
            ProcState::Stopped => 3,
            ProcState::Stale => 4,
            ProcState::Zombie => 5,
            ProcState::Exited => 6,
        }
    }

    /// Up: the process exists and is not dead.
    pub fn is_up(self) -> bool {
        !matches!(self, ProcState::Zombie | ProcState::Exited)
    }
}

/// One process of the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProcessRow {
    pub name: String,
    pub role: String,
    /// Robots: the id.
    pub id: Option<u32>,
    pub pid: Option<u32>,
    pub incarnation: u64,
    pub state: ProcState,
    pub steps: u64,
    /// Steps per second between its last two beats.
    pub rate_hz: Option<f64>,
    pub deadline_misses: u64,
    pub lateness_p99_ns: Option<u64>,
    pub data_age_p50_ns: Option<u64>,
    /// Robots: neighbours in the graph; discovery: robots in the graph.
    pub neighbours: Option<u64>,
    /// Gaps in the sequence numbers of what it received.
    pub samples_lost: u64,
    pub rss_kb: Option<u64>,
    pub descriptors: Option<u64>,
    /// Times the supervisor restarted it.
    pub restarts: u64,
    /// Seconds since its beat was written.
    pub beat_age_s: Option<f64>,
}
