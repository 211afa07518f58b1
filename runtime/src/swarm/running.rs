//! A swarm that is up: its processes, its spec and scenario, the common start; finishing it
//! (every process stopped, the run's resources removed, the records gathered).

use super::gather::{self, GatherError, RunOutcome};
use super::processes::{ProcessGroup, Processes};
use covey_node::scenario::Scenario;
use covey_node::transport::RunPrefix;
use covey_node::RunSpec;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A swarm that has been brought up: every process ready and told to go.
#[derive(Debug)]
pub struct Swarm {
    pub spec: RunSpec,
    /// The scenario the processes run (realtime: dt is the loop period).
    pub scenario: Scenario,
    pub prefix: RunPrefix,
    pub procs: Processes,
    /// The common start (CLOCK_MONOTONIC, ns) every loop counts its deadlines from.
    pub start_ns: u64,
    /// Seconds from the first spawn until every process was ready.
    pub connected_s: f64,
    /// Seconds from the first spawn until each start-up step was ready.
    pub ready_after: Vec<(ProcessGroup, f64)>,
    /// A SIGTERM or SIGINT arrived.
    pub stop: Arc<AtomicBool>,
    pub exe: PathBuf,
    pub quiet: bool,
}

impl Swarm {
    /// The planned end of a realtime run (CLOCK_MONOTONIC, ns).
    pub fn end_ns(&self) -> u64 {
        self.start_ns + self.scenario.steps * self.spec.rate.ns()
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Index of the process called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.procs.all.iter().position(|p| p.name == name)
    }

    /// Stops what still runs, removes the run's iceoryx2 resources and gathers the outputs.
    ///
    /// # Errors
    /// The results cannot be gathered or written.
    pub fn finish(mut self, wall_s: f64, out: &Path, figures: bool) -> Result<RunOutcome, GatherError> {
        self.procs.shutdown(Duration::from_secs(5));
        let removed = self.prefix.remove_resources();
        let leftover: Vec<String> = self.prefix.resources().iter().map(|p| p.display().to_string()).collect();
        let facts = gather::RunFacts {
            mode: self.spec.mode,
            rate_hz: self.spec.rate.hz(),
            prefix: self.prefix.as_str().to_string(),
            connected_s: self.connected_s,
            wall_s,
            exits: self.procs.exits(),
            resources_removed: removed,
            leftover_resources: leftover,
            interrupted: self.stopped(),
        };
        gather::gather(&self.scenario, &self.spec, out, figures, facts)
    }
}
