//! covey-recorder: a run, recorded to MCAP and served live to Foxglove (docs/RECORDING.md).
//!
//! - `outputs`: the one foxglove context, its two sinks (the MCAP file, the WebSocket server)
//!   and the channels;
//! - `mcap_file`: the MCAP sink (zstd chunks, index, summary; the samples' own header fields);
//! - `schema`: the `covey-repr-c` schema text (a sample's bytes are covey_wire::bytes);
//! - `scene`: the swarm as a `foxglove.SceneUpdate` (a pure function);
//! - `metrics`: the metrics of Figs. 4-7 from states, as gather computes them;
//! - `watch`: counters from the beats, the event logs as `foxglove.Log`;
//! - `process`, `writer`: the `covey recorder` process, its receiving loop and writer thread;
//! - `simulated`: the same channels written from the in-process simulator.
//!
//! It depends on covey-node, covey-core and covey-wire, never on the orchestrator or a role.

pub mod mcap_file;
pub mod metrics;
pub mod outputs;
pub mod process;
pub mod scene;
pub mod schema;
pub mod simulated;
pub mod watch;
pub mod writer;

pub use outputs::{Recording, RunMetadata, Sinks};
pub use process::{record_run, RecorderError};
pub use simulated::SimulationRecording;

/// The display rate of the scene (and of realtime metrics), Hz.
pub const DISPLAY_HZ: f64 = 20.0;
