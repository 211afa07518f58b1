//! covey-runtime: the orchestrator. It runs swarms, in process or as processes, and reports on
//! them; it plays no role in a swarm itself.
//!
//! - [`simulate`]: the in-process simulator (the step every process reproduces);
//! - [`convergence`]: `covey convergence`, the law's convergence in dt;
//! - [`swarm`]: a swarm of processes: the launcher, the supervisor (restarts, the fault plan in
//!   `swarm::faults`) and the gathering of the robots' records;
//! - [`soak`]: `covey soak`, a long supervised run with faults, sampled and judged by invariants;
//! - [`hosts`]: across hosts, one host's part (`covey host`), N hosts emulated in network
//!   namespaces or on loopback ports (`covey run --hosts N`), and the merge of their records;
//! - [`rehearse`]: `covey rehearse`, a deployment manifest's soak and budgets, and the MCU check;
//! - [`replay`]: `covey replay`, a recording republished into a fresh iceoryx2 domain, or
//!   rebuilt into a run's outputs;
//! - reports and figures: [`report`] (`covey simulate` and `covey paper`), [`output`] (the
//!   outputs' files), [`history`] (the metric rows a run keeps), [`plot`] (the figures), [`progress`].
//!
//! It may depend on covey-node, covey-core and covey-wire (and plotting, TOML, terminal crates;
//! iceoryx2 and mcap for `replay`). The roles (covey-robot, covey-oracle, covey-discovery) are
//! started as `covey` processes, never linked: the orchestrator reads what they write through
//! covey-node's file formats.

pub mod convergence;
pub mod history;
pub mod hosts;
pub mod output;
pub mod plot;
pub mod progress;
pub mod rehearse;
pub mod replay;
pub mod report;
pub mod simulate;
pub mod soak;
pub mod swarm;
