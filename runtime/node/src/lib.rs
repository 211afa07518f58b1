//! covey-node: what every process of a swarm shares, whichever role it plays.
//!
//! - [`scenario`]: the TOML scenario, its validation into the core's types, the presets;
//! - [`spec`]: the run spec the launcher writes for its children ([`RunSpec`], [`Mode`]),
//!   with the real-time settings per role;
//! - [`transport`]: the run's iceoryx2 prefix and config, and the sweep of what runs left;
//! - [`hosts`]: across hosts, the host plan (which host runs which robots, the Zenoh endpoints,
//!   each host's prefix and namespace) and the assignment rule;
//! - [`links`]: every iceoryx2 port, opened one way everywhere;
//! - [`clock`], [`rt`]: CLOCK_MONOTONIC, the periodic loop, affinity, priority, mlockall;
//! - [`procfs`]: the one reader of /proc (a process's stat, status, memory, descriptors,
//!   command line and children; the machine's CPU times and facts);
//! - [`counters`], [`heartbeat`], [`membership`]: what a process counts, beats and logs into the
//!   run folder (the roles write them, the orchestrator reads them);
//! - [`measure`]: the sensor model the oracle and the simulator share;
//! - [`csv_text`]: numbers in CSV as `{}` writes them, and the line of a robot's record (the
//!   robot writes it, the orchestrator reads it);
//! - [`check`]: a verdict on one requirement and the markdown table of verdicts (the bench's
//!   targets; the form for the soak's invariants and the rehearsal's budgets).
//!
//! It may depend on covey-core, covey-wire, iceoryx2 and small system crates. It must not depend
//! on any role (covey-robot, covey-oracle, covey-discovery) or on the orchestrator
//! (covey-runtime): they all build on it.

pub mod check;
pub mod clock;
pub mod counters;
pub mod csv_text;
pub mod heartbeat;
pub mod hosts;
pub mod links;
pub mod measure;
pub mod membership;
pub mod procfs;
pub mod rt;
pub mod scenario;
pub mod spec;
pub mod transport;

pub use spec::{Mode, RunSpec};
