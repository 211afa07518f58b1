//! The swarm as processes: what the launcher tells every process ([`RunSpec`]), the periodic
//! clock, per-process counters, the discovery service and the launcher itself.

pub mod clock;
pub mod counters;
pub mod discovery;
pub mod faults;
pub mod gather;
pub mod heartbeat;
pub mod launcher;
pub mod links;
pub mod rt;
pub mod spec;
pub mod supervisor;

pub use spec::{Mode, RunSpec};
