//! Why discovery stopped with an error.

use covey_node::links::LinkError;
use covey_wire::MAX_ROBOTS;
use std::fmt;

/// Why discovery stopped with an error.
#[derive(Debug)]
pub enum DiscoveryError {
    Spec(String),
    Link(LinkError),
    Io(std::io::Error),
    Handshake(String),
    /// A live robot sent nothing for too long in lockstep.
    Stalled {
        step: u64,
        robot: u32,
    },
    TooManyRobots {
        robots: usize,
    },
}

impl fmt::Display for DiscoveryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DiscoveryError::Spec(e) => write!(f, "bad run spec: {e}"),
            DiscoveryError::Link(e) => e.fmt(f),
            DiscoveryError::Io(e) => write!(f, "discovery I/O failed: {e}"),
            DiscoveryError::Handshake(e) => write!(f, "start-up handshake failed: {e}"),
            DiscoveryError::Stalled { step, robot } => {
                write!(f, "robot {robot} is alive but sent no state for step {step} in time")
            }
            DiscoveryError::TooManyRobots { robots } => {
                write!(f, "{robots} robots are more than a graph sample holds ({MAX_ROBOTS})")
            }
        }
    }
}

impl std::error::Error for DiscoveryError {}

impl From<LinkError> for DiscoveryError {
    fn from(e: LinkError) -> Self {
        DiscoveryError::Link(e)
    }
}
impl From<std::io::Error> for DiscoveryError {
    fn from(e: std::io::Error) -> Self {
        DiscoveryError::Io(e)
    }
}

/// A port operation that failed, as a link error naming what it was for.
pub(crate) fn link(what: &str, e: impl fmt::Debug) -> DiscoveryError {
    DiscoveryError::Link(LinkError { what: what.to_string(), detail: format!("{e:?}") })
}
