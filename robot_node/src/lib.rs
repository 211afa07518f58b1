//! # covey-robot
//!
//! One robot as its own OS process (`covey robot --spec RUN.json --id I`): it publishes its state
//! on its own iceoryx2 service, follows the neighbour graph from discovery, subscribes to its
//! neighbours, asks the sensor oracle for phi at its position, and steps the controller of
//! `covey-core` — the same code the in-process simulator runs.
//!
//! Start-up handshake with the launcher: the robot writes its ready file once its ports are
//! open, then waits for a line `go <start_ns>` on stdin (the common start time on
//! CLOCK_MONOTONIC for realtime loops). SIGTERM or SIGINT ends it cleanly: records flushed,
//! counters written, ports closed.

mod neighbours;
mod process;

pub use process::{run, RobotError};
