//! # covey-top
//!
//! `covey top`: a live view of a running covey run, attached by its output folder or its
//! iceoryx2 prefix. It reads what the run already writes — every process's heartbeat
//! (`processes/<name>.beat`), /proc of each beat's pid through `covey_node::procfs`, the
//! supervisor's `supervisor-events.jsonl` — and subscribes to one service, the graph discovery
//! publishes (`covey/graph`), never to a robot's state. The map's positions come from the
//! robots' beats (the graph carries none).
//!
//! - [`run`]: finding the run and reading its folder;
//! - [`graph`]: the graph subscription;
//! - [`snapshot`]: one look as typed data (what `--once --json` prints), built by a pure function;
//! - [`sort`]: the table's columns as sort keys, worst first;
//! - [`view`]: drawing a snapshot with ratatui (the live screen and `--once` as text);
//! - [`app`]: the look-and-draw loop, keys, `--once`.
//!
//! It depends on covey-node, covey-wire and covey-core only: no role and not the orchestrator.

pub mod app;
pub mod graph;
mod row;
pub mod run;
pub mod snapshot;
pub mod sort;
pub mod view;

pub use app::{interactive, once, Monitor};
pub use snapshot::Snapshot;
pub use sort::SortKey;

/// Why `covey top` cannot show a run.
#[derive(Debug, thiserror::Error)]
pub enum TopError {
    #[error("`{target}` is not a covey run: {why}")]
    NotARun { target: String, why: String },
    #[error("the terminal failed: {0}")]
    Terminal(std::io::Error),
    #[error("cannot take SIGTERM and SIGHUP: {0}")]
    Signals(std::io::Error),
}
