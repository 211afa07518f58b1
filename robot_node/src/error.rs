//! Why a robot process stops with an error.

use covey_core::StepError;
use covey_node::links::LinkError;
use std::fmt;

/// Why a robot process stopped with an error.
#[derive(Debug)]
pub enum RobotError {
    Spec(String),
    Link(LinkError),
    /// The oracle or discovery was not up within the run's connect timeout.
    Unreachable {
        what: &'static str,
        timeout_s: f64,
    },
    /// The robot's one publisher slot stayed taken (by a live process, or a dead one that could
    /// not be cleaned up) for the whole connect timeout.
    PublisherTaken {
        id: u32,
        timeout_s: f64,
        detail: String,
    },
    /// A restart was asked of a lockstep run, whose peers cannot wait for a robot that lost its
    /// place.
    RestartInLockstep,
    /// The launcher closed stdin before `go`, or sent something else.
    Handshake(String),
    /// Something the robot waits for did not come in time.
    Timeout(String),
    Step(StepError),
    Io(std::io::Error),
    /// The graph cut this robot's neighbour list; lockstep needs it whole.
    GraphOverflow,
    /// A SIGTERM or SIGINT arrived (not an error for the exit code).
    Interrupted,
}

impl fmt::Display for RobotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobotError::Spec(e) => write!(f, "bad run spec: {e}"),
            RobotError::Link(e) => e.fmt(f),
            RobotError::Unreachable { what, timeout_s } => {
                write!(f, "could not reach {what} within the connect timeout of {timeout_s} s")
            }
            RobotError::PublisherTaken { id, timeout_s, detail } => write!(
                f,
                "the publisher slot of robot {id} was still taken after {timeout_s} s (another live process publishes as this robot): {detail}"
            ),
            RobotError::RestartInLockstep => write!(
                f,
                "a lockstep run cannot take a restarted robot (its peers wait for every step of every robot)"
            ),
            RobotError::Handshake(e) => write!(f, "start-up handshake failed: {e}"),
            RobotError::Timeout(e) => write!(f, "timed out waiting for {e}"),
            RobotError::Step(e) => e.fmt(f),
            RobotError::Io(e) => write!(f, "cannot write the robot's record: {e}"),
            RobotError::GraphOverflow => {
                write!(f, "the graph cut this robot's neighbour list (more than the wire's maximum degree)")
            }
            RobotError::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for RobotError {}

impl From<LinkError> for RobotError {
    fn from(e: LinkError) -> Self {
        RobotError::Link(e)
    }
}
impl From<StepError> for RobotError {
    fn from(e: StepError) -> Self {
        RobotError::Step(e)
    }
}
impl From<std::io::Error> for RobotError {
    fn from(e: std::io::Error) -> Self {
        RobotError::Io(e)
    }
}

/// A transport failure while sending, as a link error.
pub fn link_err(what: &str, e: impl fmt::Debug) -> LinkError {
    LinkError { what: format!("the transport to send {what}"), detail: format!("{e:?}") }
}
