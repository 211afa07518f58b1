//! Why discovery stopped with an error.

use covey_node::links::LinkError;
use covey_wire::MAX_ROBOTS;
use std::fmt;

/// Why discovery stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DiscoveryError {
    #[error("bad run spec: {0}")]
    Spec(String),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("discovery I/O failed: {0}")]
    Io(#[from] std::io::Error),
    #[error("start-up handshake failed: {0}")]
    Handshake(String),
    /// A live robot sent nothing for too long in lockstep.
    #[error("robot {robot} is alive but sent no state for step {step} in time")]
    Stalled { step: u64, robot: u32 },
    #[error("{robots} robots are more than a graph sample holds ({MAX_ROBOTS})")]
    TooManyRobots { robots: usize },
}

/// A port operation that failed, as a link error naming what it was for.
pub(crate) fn link(what: &str, e: impl fmt::Debug) -> DiscoveryError {
    DiscoveryError::Link(LinkError { what: what.to_string(), detail: format!("{e:?}") })
}
