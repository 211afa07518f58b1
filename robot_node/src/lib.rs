//! # covey-robot
//!
//! One robot as its own OS process (`covey robot --spec RUN.json --id I [--incarnation N]`): it
//! publishes its state on its own iceoryx2 service, follows the neighbour graph from discovery,
//! subscribes to its neighbours, asks the sensor oracle for phi at its position, and steps the
//! controller of `covey-core` — the same code the in-process simulator runs.
//!
//! Start-up: the robot applies the run's real-time settings for robots (affinity, priority,
//! mlockall), creates its publisher (a restarted robot waits for its dead predecessor's slot),
//! waits at most `connect_timeout_s` for the oracle and discovery, writes its ready file once
//! its ports are open, then waits for a line `go <start_ns>` on stdin (the common start time on
//! CLOCK_MONOTONIC for realtime loops; a start in the past skips to the current tick). SIGTERM or
//! SIGINT ends it cleanly: records flushed, counters written, ports closed.
//!
//! While it runs: no heap allocation in the loop (counted by [`CountingAllocator`] and
//! reported as `loop_allocations`), a watchdog on deadline overruns in a row, and a heartbeat
//! file (`robot-<id>.beat`) about once a second.
//!
//! It depends on covey-node (spec, ports, clock, counters, heartbeats), covey-core and covey-wire,
//! never on the orchestrator (covey-runtime) or on another role (covey-oracle, covey-discovery).
//!
//! Where to look: one tick top to bottom in `lockstep` and `realtime`; its decisions (which tick
//! after a late wake-up, hold or step) in [`decide`], which graph to take in `graph`, the step
//! and the sample it publishes in `law`: pure, tested without processes. `Robot` (`robot`) is
//! the ports (`ports`), the neighbourhood (`neighbours`, with the `opener` thread), the law and
//! the accounts (`accounts`, `watch`); `process` sets it up and shuts it down, `startup` bounds
//! the wait for the peers, `record` writes the trajectory on its own thread.

mod accounts;
mod alloc_count;
pub mod decide;
mod error;
mod graph;
mod law;
mod lockstep;
mod neighbours;
mod opener;
mod ports;
mod process;
mod realtime;
mod record;
mod robot;
mod startup;
mod watch;

pub use alloc_count::{thread_allocations, CountingAllocator};
pub use error::RobotError;
pub use process::{join_run, RobotArgs};
pub use realtime::{tick_instants, tick_phase_ns};
