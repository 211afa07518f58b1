//! A run's history in memory: the swarm metrics at each recorded step (the rows of
//! `metrics.csv`), kept for the summary, the figures and comparisons between runs.

use covey_core::SwarmMetrics;

/// The swarm metrics at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    pub step: u64,
    pub t: f64,
    pub metrics: SwarmMetrics,
}
