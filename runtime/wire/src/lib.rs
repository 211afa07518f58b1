//! # covey-wire
//!
//! The one contract between covey's processes: fixed-layout `#[repr(C)]` samples that travel
//! through iceoryx2 shared memory without copies or serialisation, the names of the services they
//! travel on, and the checks a receiver applies before a sample may reach a controller.
//!
//! Every sample starts with [`MAGIC`] and [`LAYOUT_VERSION`]; a receiver drops (and counts) a
//! sample whose header, numbers or position are not acceptable ([`Rejection`]).

#![deny(unsafe_code)]

pub mod bytes;
mod names;
mod samples;
mod validate;

pub use names::ServiceNames;
pub use samples::{
    GraphSample, MeasurementRequest, MeasurementResponse, MeasurementStatus, RobotStateSample,
    GRAPH_OVERFLOW, LAYOUT_VERSION, MAGIC, MAX_BASIS, MAX_DEGREE, MAX_GRAPH_ENTRIES, MAX_ROBOTS,
    STATE_FINISHED, STATE_NO_MEASUREMENT,
};
pub use validate::Rejection;
