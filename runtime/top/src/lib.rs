//! # covey-top
//!
//! `covey top`: a live view of a running covey run, read from its heartbeats, its supervisor's
//! events and the graph discovery publishes.
