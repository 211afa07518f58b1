//! What a run records: metric rows and trajectory samples, in memory and as CSV.

use covey_core::{Point, SwarmMetrics};

/// The swarm metrics at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    pub step: u64,
    pub t: f64,
    pub metrics: SwarmMetrics,
}

/// One robot's path: its positions at the recorded steps, in step order.
pub type Path2 = Vec<Point>;
