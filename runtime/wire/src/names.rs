//! Service names. Every run has its own iceoryx2 prefix as well, so two runs never meet; the
//! names below are the same in every run.

use iceoryx2::prelude::ServiceName;
use iceoryx2::service::service_name::ServiceNameError;

/// The names of a run's services.
#[derive(Debug, Clone, Copy, Default)]
pub struct ServiceNames;

impl ServiceNames {
    /// Robot `id`'s state (pub/sub, one publisher: the robot).
    pub fn robot_state(id: u32) -> Result<ServiceName, ServiceNameError> {
        ServiceName::new(&format!("covey/robot/{id}/state"))
    }

    /// Robot `id`'s wake event (covey bench's woken cases; a lockstep robot sleeps on the run's
    /// barrier page, `covey_node::links::lockstep`).
    pub fn robot_wake(id: u32) -> Result<ServiceName, ServiceNameError> {
        ServiceName::new(&format!("covey/robot/{id}/wake"))
    }

    /// The neighbour graph (pub/sub, one publisher: discovery).
    pub fn graph() -> Result<ServiceName, ServiceNameError> {
        ServiceName::new("covey/graph")
    }

    /// The same graphs for the recorder (pub/sub, one publisher: discovery): a buffer deep enough
    /// that a recorder held off for most of a second loses none, without giving every robot's
    /// subscription of `graph` that depth (the publisher's segment grows with subscribers x
    /// buffer, and `graph` has one subscriber per robot).
    pub fn graph_tap() -> Result<ServiceName, ServiceNameError> {
        ServiceName::new("covey/graph/tap")
    }

    /// Wakes discovery (event, lockstep): the last robot of a step announced, or the oracle
    /// answered the step.
    pub fn discovery_wake() -> Result<ServiceName, ServiceNameError> {
        ServiceName::new("covey/discovery/wake")
    }

    /// Measurements of one shard of the robots (request-response, one server: the oracle's).
    pub fn oracle(shard: usize) -> Result<ServiceName, ServiceNameError> {
        ServiceName::new(&format!("covey/oracle/{shard}"))
    }

    /// Wakes the oracle (event, lockstep): every request of a step is sent.
    pub fn oracle_wake() -> Result<ServiceName, ServiceNameError> {
        ServiceName::new("covey/oracle/wake")
    }
}
