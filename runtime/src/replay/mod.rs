//! `covey replay FILE.mcap`: a recording (docs/RECORDING.md) seen again.
//!
//! - [`recording`]: the file opened and checked (MCAP, summary, `covey.run`, schemas, layout
//!   version), its samples streamed;
//! - [`publish`]: the recorded states and graphs republished into a fresh iceoryx2 domain at the
//!   recorded timing, replay being the one publisher of every robot's state service and of
//!   `covey/graph` with a run's service settings, and a run folder `covey top` attaches to
//!   ([`folder`]);
//! - `--frame T --png OUT` ([`frame`], reading [`scene`]): the recorded scene at T drawn
//!   top-down from the `foxglove.SceneUpdate` messages alone;
//! - `--to DIR` ([`rebuild`]): trajectory.csv, metrics.csv and the figures rebuilt from the
//!   recorded states by gather's own step loop (`swarm::gather::write_outputs`).
//!
//! A sample's recorded bytes are covey_wire's byte form (`covey_wire::bytes`).

pub mod folder;
pub mod frame;
pub mod publish;
pub mod recording;
pub mod scene;

pub use publish::{republish, Pace, ReplayOptions, ReplayOutcome};
pub use recording::{RecordedMode, Recording};

use crate::swarm::gather::{write_outputs, GatherError};
use std::path::Path;

/// Why a recording cannot be replayed. Each reads as one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}: {why}")]
    Read { path: String, why: String },
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic)")]
    NotMcap { path: String },
    #[error("{path} is not a readable MCAP file: {why}")]
    BadMcap { path: String, why: String },
    #[error("{path} has no MCAP summary (was the recording cut short?)")]
    NoSummary { path: String },
    #[error("{path} is not a covey recording: it has no `covey.run` metadata")]
    NotCovey { path: String },
    #[error("{path}: the `covey.run` metadata's `{key}` {why}")]
    Metadata { path: String, key: &'static str, why: String },
    #[error(
        "{path} was recorded with sample layout version {found}; this covey reads version {}",
        covey_wire::LAYOUT_VERSION
    )]
    Layout { path: String, found: u16 },
    #[error("{path}: channel `{topic}` {why}")]
    Channel { path: String, topic: String, why: String },
    #[error("{path} has no robot state channels")]
    NoStates { path: String },
    #[error("{path}: message {message} on `{topic}` is {why}")]
    Sample { path: String, message: u64, topic: String, why: String },
    #[error("{path} {why}")]
    Frame { path: String, why: String },
    #[error("cannot {what}: {why}")]
    Replay { what: String, why: String },
    #[error(transparent)]
    Rebuild(#[from] GatherError),
}

/// `covey replay FILE --to DIR`: the run's trajectory.csv and metrics.csv (and the figures if
/// `figures`) rebuilt in `out` from the recorded states, exactly as gather builds them from the
/// robots' records.
///
/// # Errors
/// A sample is not one of the run's states, or an output cannot be written.
pub fn rebuild(
    rec: &Recording,
    out: &Path,
    figures: bool,
) -> Result<crate::report::SimulationReport, ReplayError> {
    let started = std::time::Instant::now();
    let states = rec.robot_states()?;
    Ok(write_outputs(&rec.scenario, &states, out, figures, started.elapsed().as_secs_f64())?)
}

/// A flag raised by SIGINT or SIGTERM, which the replay polls between samples.
///
/// # Errors
/// The handlers cannot be installed.
pub fn stop_on_signals() -> std::io::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&stop))?;
    }
    Ok(stop)
}

#[cfg(test)]
mod tests;
