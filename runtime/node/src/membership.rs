//! The membership log: discovery appends a line to `discovery-events.jsonl` in the run folder for
//! every change of the graph's membership, as it happens; the launcher's gathering and the soak's
//! invariants read it back.

use crate::spec::RunSpec;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A change of the graph's membership, as logged (one JSON object per line, as it happens) in
/// `discovery-events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MembershipEvent {
    pub robot: u32,
    /// `joined`, `left` (its process is dead) or `silent` (no state within the heartbeat deadline).
    /// A restarted discovery logs every robot it finds as `joined` again.
    pub kind: String,
    /// CLOCK_MONOTONIC when discovery noticed, ns.
    pub at_ns: u64,
    /// CLOCK_MONOTONIC of the robot's last state, ns (0 if none).
    pub last_seen_ns: u64,
    /// The epoch of the first graph that reflects the change.
    pub epoch: u64,
}

/// The file discovery logs membership changes to.
pub fn events_path(spec: &RunSpec) -> PathBuf {
    spec.dir.join("discovery-events.jsonl")
}

/// Every event logged so far (also while discovery runs, and across its restarts); a torn last
/// line is skipped.
pub fn read_events(spec: &RunSpec) -> Vec<MembershipEvent> {
    std::fs::read_to_string(events_path(spec))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}
