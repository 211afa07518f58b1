//! covey-runtime: scenarios, the in-process simulator, its outputs, figures and reports.

pub mod convergence;
pub mod output;
pub mod plot;
pub mod progress;
pub mod record;
pub mod rehearse;
pub mod report;
pub mod simulate;
pub mod soak;
pub mod swarm;
