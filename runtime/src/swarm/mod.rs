//! The swarm as processes, seen from the orchestrator: the launcher, the supervisor (restarts,
//! the fault plan), the gathering of the records into outputs, and (until it moves) discovery.

pub mod discovery;
pub mod faults;
pub mod gather;
pub mod launcher;
pub mod supervisor;
