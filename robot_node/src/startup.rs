//! Bounded start-up: a robot waits at most the run's connect timeout for its own publisher slot,
//! the oracle and discovery, then gives up with an error that names what it could not reach.

use crate::error::RobotError;
use covey_node::clock::monotonic_ns;
use covey_node::links::{Ipc, Links, PublisherRefusal, StatePublisher};
use covey_node::transport::RunPrefix;
use iceoryx2::node::{Node, NodeState};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::service::Service;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often a waiting robot looks again.
const RETRY: Duration = Duration::from_millis(20);

/// The end of the start-up window.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    at_ns: u64,
    timeout_s: f64,
}

impl Deadline {
    /// `timeout_s` from now (negative or non-finite: no waiting).
    pub fn after(timeout_s: f64) -> Self {
        let timeout_s = if timeout_s.is_finite() { timeout_s.max(0.0) } else { 0.0 };
        Deadline { at_ns: monotonic_ns() + (timeout_s * 1e9) as u64, timeout_s }
    }

    fn passed(&self) -> bool {
        monotonic_ns() >= self.at_ns
    }
}

/// Creates robot `id`'s publisher. The service allows one publisher: a restarted robot finds the
/// slot held by its killed predecessor until that dead node's resources are cleaned up, so it
/// cleans up dead nodes and tries again until the deadline.
///
/// # Errors
/// The slot stays taken, the service cannot be opened, or a stop was requested.
pub fn own_publisher<S: Service>(
    links: &Links<S>,
    id: u32,
    deadline: Deadline,
    stop: &AtomicBool,
) -> Result<StatePublisher<S>, RobotError> {
    loop {
        match links.try_state_publisher(id) {
            Ok(p) => return Ok(p),
            Err((PublisherRefusal::Other, e)) => return Err(e.into()),
            Err((PublisherRefusal::SlotTaken, e)) => {
                if deadline.passed() {
                    return Err(RobotError::PublisherTaken {
                        id,
                        timeout_s: deadline.timeout_s,
                        detail: e.detail,
                    });
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Err(RobotError::Interrupted);
        }
        links.cleanup_dead_nodes();
        std::thread::sleep(RETRY);
    }
}

/// Waits until the oracle has its server and discovery its graph publisher.
///
/// # Errors
/// One of them is not up by the deadline (named in the error), or a stop was requested.
pub fn wait_for_peers<S: Service>(
    links: &Links<S>,
    deadline: Deadline,
    stop: &AtomicBool,
) -> Result<(), RobotError> {
    type Probe<S> = fn(&Links<S>) -> bool;
    let peers: [(&'static str, Probe<S>); 2] = [
        ("the sensor oracle (no server on its service)", Links::oracle_server_present),
        ("the discovery service (no publisher of the graph)", Links::graph_publisher_present),
    ];
    for (what, present) in peers {
        while !present(links) {
            if stop.load(Ordering::Relaxed) {
                return Err(RobotError::Interrupted);
            }
            if deadline.passed() {
                return Err(RobotError::Unreachable { what, timeout_s: deadline.timeout_s });
            }
            std::thread::sleep(RETRY);
        }
    }
    Ok(())
}

/// After a failed start-up, with this robot's node closed: if no live node of the run is left
/// (the robot was started alone, or everyone else is gone), removes the run's iceoryx2 leftovers
/// (the files iceoryx2 keeps after its last node, the run's root folder), as a launcher would.
/// With other nodes alive nothing is touched: they own the run.
pub fn leave_no_trace(prefix: &RunPrefix, robots: usize) {
    let mut others = 0usize;
    let listed = Node::<Ipc>::list(&prefix.config(robots), |state| {
        if !matches!(state, NodeState::Dead(_)) {
            others += 1;
        }
        CallbackProgression::Continue
    });
    if listed.is_ok() && others == 0 {
        prefix.remove_resources();
    }
}
