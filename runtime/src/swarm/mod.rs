//! The swarm as processes, seen from the orchestrator: the launcher, the supervisor (restarts,
//! the fault plan) and the gathering of the robots' records into the outputs.

pub mod faults;
pub mod gather;
pub mod launcher;
pub mod supervisor;
