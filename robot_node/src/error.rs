//! Why a robot process stops with an error.

use covey_core::StepError;
use covey_node::links::LinkError;
use std::fmt;

/// Why a robot process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("bad run spec: {0}")]
    Spec(String),
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The oracle or discovery was not up within the run's connect timeout.
    #[error("could not reach {what} within the connect timeout of {timeout_s} s")]
    Unreachable { what: &'static str, timeout_s: f64 },
    /// The robot's one publisher slot stayed taken (by a live process, or a dead one that could
    /// not be cleaned up) for the whole connect timeout.
    #[error(
        "the publisher slot of robot {id} was still taken after {timeout_s} s (another live process publishes as this robot): {detail}"
    )]
    PublisherTaken { id: u32, timeout_s: f64, detail: String },
    /// A restart was asked of a lockstep run, whose peers cannot wait for a robot that lost its
    /// place.
    #[error("a lockstep run cannot take a restarted robot (its peers wait for every step of every robot)")]
    RestartInLockstep,
    /// The launcher closed stdin before `go`, or sent something else.
    #[error("start-up handshake failed: {0}")]
    Handshake(String),
    /// Something the robot waits for did not come in time.
    #[error("timed out waiting for {0}")]
    Timeout(String),
    #[error(transparent)]
    Step(#[from] StepError),
    #[error("cannot write the robot's record: {0}")]
    Io(#[from] std::io::Error),
    /// The graph cut this robot's neighbour list; lockstep needs it whole.
    #[error("the graph cut this robot's neighbour list (more than the wire's maximum degree)")]
    GraphOverflow,
    /// A SIGTERM or SIGINT arrived (not an error for the exit code).
    #[error("interrupted")]
    Interrupted,
}

/// A transport failure while sending, as a link error.
pub fn link_err(what: &str, e: impl fmt::Debug) -> LinkError {
    LinkError { what: format!("the transport to send {what}"), detail: format!("{e:?}") }
}
