//! # covey-oracle
//!
//! The world as the robots sense it: one process holds the scenario's true weights a and answers
//! each measurement request with phi(p) = K(p)^T a (plus the scenario's seeded noise, the same
//! function of robot and step the simulator uses). A request with a bad header, non-finite numbers,
//! an unknown robot or a position outside Q gets an error response, and the oracle keeps serving.
//! The requests come on shards of the service (`covey/oracle/<s>`, robots dealt round them by
//! id), realtime ones answered by worker threads that share the shards ([`serve`]).
//!
//! Start-up as the robots: the run's real-time settings for the oracle (recorded in its counters
//! as `rt`), a ready file, then `go <start_ns>` on stdin. It serves until SIGTERM or SIGINT, and
//! rewrites its heartbeat file `oracle.beat` about once a second (`steps`: requests answered).
//!
//! It depends on covey-node, covey-core and covey-wire, never on the orchestrator (covey-runtime)
//! or on another role.

use covey_node::clock::monotonic_ns;
use covey_node::counters::ProcessCounters;
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::links::{oracle_shards, LinkError, Links, Local, ORACLE_REQUESTS_REALTIME};
use covey_node::measure::SensorModel;
use covey_node::{rt, RunSpec};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub mod serve;

/// Why the oracle stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum OracleError {
    #[error("bad run spec: {0}")]
    Spec(String),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("oracle I/O failed: {0}")]
    Io(#[from] std::io::Error),
    #[error("start-up handshake failed: {0}")]
    Handshake(String),
}

/// Serves measurements for the run described by `spec_path` until told to stop.
///
/// # Errors
/// The spec cannot be read or the server cannot be opened.
pub fn serve_measurements(spec_path: &Path) -> Result<(), OracleError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let spec = RunSpec::load(spec_path).map_err(OracleError::Spec)?;
    let applied = rt::apply(&spec.settings.oracle);
    if !applied.complete() {
        eprintln!("oracle: real-time settings partly refused: {}", applied.describe());
    }
    let scenario = spec.scenario().map_err(|e| OracleError::Spec(e.to_string()))?;
    let robots = scenario.robots();
    let answerer = serve::Answerer {
        sensor: SensorModel {
            basis: &scenario.basis,
            truth: &scenario.truth,
            noise: scenario.noise,
            seed: scenario.seed,
        },
        region: &scenario.region,
        robots,
    };
    let workers = serve::threads(oracle_shards(robots)).map_err(OracleError::Spec)?;
    let mut counters = ProcessCounters::new("oracle", None);
    counters.rt = Some(applied);
    let mut beats = HeartbeatWriter::create(&beat_path(&spec.dir, "oracle"))
        .map_err(|e| eprintln!("oracle: no heartbeat file: {e}"))
        .ok();
    let mut last_beat = 0u64;

    if spec.mode == covey_node::Mode::Realtime {
        // The worker threads share the servers: the thread-safe variant.
        let links = Links::open(&spec.prefix(), robots, "oracle")?;
        let servers = serve::open_servers(&links, robots, ORACLE_REQUESTS_REALTIME)?;
        spec.handshake("oracle").map_err(OracleError::Handshake)?;
        let polling = serve::Polling { workers, poll_ns: serve::poll_ns(spec.rate.ns()) };
        serve::realtime(&servers, &answerer, polling, &stop, &mut counters, beats.as_mut());
        counters.sample_resources();
        counters.save(&spec.counters_path("oracle"))?;
        return Ok(());
    }
    // Lockstep: one thread owns every port, so the single-threaded variant (no mutex per call);
    // a robot has one request in flight, and every response walks each client's channels, about
    // two per request it may have in flight (measured: a third of the oracle's time went there).
    let links = Links::<Local>::open_as(&spec.prefix(), robots, "oracle")?;
    let servers = serve::open_servers(&links, robots, 1)?;
    let barrier = links.lockstep_barrier()?;
    spec.handshake("oracle").map_err(OracleError::Handshake)?;
    let tally = serve::Tally::default();

    // Lockstep: the last robot of a step (or discovery) wakes the oracle once for the whole step
    // at the barrier (covey_node::links::lockstep: a futex on its page); the oracle answers every
    // request and marks the step answered, which discovery waits for before its graph wakes the
    // robots. Realtime robots poll, so the oracle polls too (at a tenth of their period, above)
    // rather than pay two system calls per measurement.
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
        if now >= last_beat + BEAT_NS {
            last_beat = now;
            if let Some(w) = &mut beats {
                let _ = w.write(&beat(&counters, now));
            }
        }
        // Read before the look, so that a step asked after it ends the sleep at once.
        let seen = barrier.ask_signal();
        let asked = barrier.asked();
        if asked == 0 || barrier.answered(asked - 1) {
            barrier.sleep_unless_asked(seen, LOCKSTEP_POLL);
        }
        // Read before taking the requests: every request of the steps asked is queued by now.
        let asked = barrier.asked();
        for server in &servers {
            answerer.drain(server, &mut counters, &tally, |_| {});
        }
        if asked > 0 && !barrier.answered(asked - 1) {
            barrier.mark_answered(asked);
            // Keeps this core out of its idle halt for the robots the graph wakes.
            barrier.linger_until_graph(covey_node::links::lockstep::Barrier::linger_limit());
        }
    }
    if let Some(w) = &mut beats {
        let _ = w.write(&beat(&counters, monotonic_ns()));
    }
    counters.sample_resources();
    counters.save(&spec.counters_path("oracle"))?;
    Ok(())
}

use serve::BEAT_NS;

/// Lockstep: the longest sleep between looks (requests of a robot whose step nobody asked, a
/// stop request).
const LOCKSTEP_POLL: Duration = Duration::from_millis(50);

fn beat(c: &ProcessCounters, now: u64) -> Heartbeat {
    Heartbeat {
        time_ns: now,
        pid: c.pid,
        steps: c.steps,
        tick: c.steps,
        samples_sent: c.samples_sent,
        samples_received: c.samples_received,
        samples_rejected: c.rejected_total(),
        ..Default::default()
    }
}
