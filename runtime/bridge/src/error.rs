//! Why a bridge stopped with an error.

use crate::faults::FaultError;
use crate::session::SessionError;
use crate::tls::TlsError;
use covey_node::links::LinkError;

/// Why a bridge (or `covey bridge-certs`) stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("bad run spec: {0}")]
    Spec(String),
    #[error("the run spec has no host plan: a bridge belongs to a run across hosts")]
    NoPlan,
    #[error("--host {given} does not match the spec's host {spec}")]
    WrongHost { given: u32, spec: u32 },
    #[error(transparent)]
    Hosts(#[from] covey_node::hosts::HostsError),
    #[error(transparent)]
    Faults(#[from] FaultError),
    #[error(transparent)]
    Tls(#[from] TlsError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("bridge I/O failed: {0}")]
    Io(#[from] std::io::Error),
    #[error("start-up handshake failed: {0}")]
    Handshake(String),
    #[error("cannot send a batch over Zenoh: {0}")]
    Send(String),
}

impl BridgeError {
    /// Whether the error is the caller's input (exit 2) rather than a failure of the run (1).
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            BridgeError::Spec(_)
                | BridgeError::NoPlan
                | BridgeError::WrongHost { .. }
                | BridgeError::Hosts(_)
                | BridgeError::Faults(_)
                | BridgeError::Tls(TlsError::Missing(_))
        )
    }
}
