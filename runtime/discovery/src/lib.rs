//! covey-discovery: the discovery process. It subscribes to every robot's state, keeps the
//! Delaunay graph of the current positions and publishes it with its epoch; it notices robots
//! that leave (a dead process, or a robot silent past its heartbeat deadline) and join.
//!
//! Lockstep: graph epoch k is published once every live robot's state of step k is in, then every
//! robot is woken. Realtime: the graph of the newest positions is republished once a period of
//! the run's rate (the robots' `rate_hz`).
//!
//! - `process`: [`serve_graph`], the start-up (the spec, the ports, one member per robot) and the end;
//! - `state`: what discovery holds (each robot's recent states and membership, the ports);
//! - `membership`: taking the robots' samples, joins, leaves and the liveness check;
//! - `graph`: building, publishing the graph, and the heartbeat that reports it;
//! - `loops`: the lockstep and realtime loops, and the realtime gathering before the first graph.
//!
//! It depends on covey-node, covey-core and covey-wire (and iceoryx2), never on the orchestrator
//! (covey-runtime) or on another role.

mod error;
mod graph;
mod loops;
mod membership;
mod process;
mod state;

pub use error::DiscoveryError;
pub use process::serve_graph;
