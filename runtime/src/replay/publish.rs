//! The recorded states and graphs republished into a fresh iceoryx2 domain: replay opens every
//! robot's state service and `covey/graph` through `covey_node::links`, with the settings a run
//! opens them with, and is their one publisher; each sample goes out at its recorded time (its
//! log_time after the first, divided by the speed), with its recorded bytes.

use super::folder::RunFolder;
use super::recording::{Recording, Topic};
use super::ReplayError;
use covey_node::clock::monotonic_ns;
use covey_node::links::{GraphPublisher, Links, StatePublisher};
use covey_node::transport::{sweep_stale_runs, RunPrefix};
use covey_wire::bytes::{graph_from, state_from};
use iceoryx2::port::update_connections::UpdateConnections;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How fast the samples go out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// At the recorded timing, `speed` times as fast (2: twice as fast).
    Recorded { speed: f64 },
    /// One after the other, without waiting (a subscriber that drains slower than the replay
    /// loses what overflows its buffer, as in a run).
    AsFastAsPossible,
}

/// How to replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The run folder `covey top` attaches to.
    pub out: PathBuf,
    pub pace: Pace,
    /// Hold the first sample until every robot's state service has this many subscribers (a
    /// viewer attached), or a stop is asked.
    pub wait_subscribers: usize,
}

/// What a replay did.
#[derive(Clone, Debug, Default)]
pub struct ReplayOutcome {
    pub prefix: String,
    pub states: u64,
    pub graphs: u64,
    /// Recorded seconds replayed (from the first sample's log_time to the last one sent).
    pub recorded_s: f64,
    pub wall_s: f64,
    pub interrupted: bool,
    pub resources_removed: usize,
    /// Shared memory of the replay still there after it removed its resources.
    pub leftover: Vec<String>,
}

/// Progress as the replay goes: seconds replayed so far, and states and graphs sent.
pub type Report<'a> = &'a mut dyn FnMut(&ReplayOutcome);

fn link(what: &str) -> impl FnOnce(covey_node::links::LinkError) -> ReplayError + '_ {
    move |e| ReplayError::Replay { what: what.to_string(), why: e.to_string() }
}

/// The replay's ports: every state publisher, the graph publisher, then the node (dropped last).
struct Ports {
    states: Vec<StatePublisher>,
    graph: GraphPublisher,
    /// The graphs' copy a recorder reads, as discovery publishes it.
    tap: GraphPublisher,
    links: Links,
}

impl Ports {
    fn open(prefix: &RunPrefix, robots: usize) -> Result<Ports, ReplayError> {
        let links = Links::open(prefix, robots, "replay").map_err(link("create the replay's node"))?;
        let states = (0..robots as u32)
            .map(|id| links.state_publisher(id).map_err(link("open a state publisher")))
            .collect::<Result<_, _>>()?;
        let graph = links.graph_publisher().map_err(link("open the graph publisher"))?;
        let tap = links.graph_tap_publisher().map_err(link("open the recorder's graph publisher"))?;
        Ok(Ports { states, graph, tap, links })
    }

    fn send(&mut self, topic: Topic, data: &[u8], folder: &mut RunFolder) -> Result<(), ReplayError> {
        let sent = |e: &dyn std::fmt::Debug| ReplayError::Replay {
            what: "send a sample".into(),
            why: format!("{e:?}"),
        };
        match topic {
            Topic::State(id) => {
                let s = state_from(data).expect("checked to be a state");
                let p = &self.states[id as usize];
                let _ = p.update_connections();
                p.loan_uninit().map_err(|e| sent(&e))?.write_payload(s).send().map_err(|e| sent(&e))?;
                folder.state(&s);
            }
            Topic::Graph => {
                let g = graph_from(data).expect("checked to be a graph");
                for p in [&self.graph, &self.tap] {
                    let _ = p.update_connections();
                    p.loan_uninit().map_err(|e| sent(&e))?.write_payload(*g).send().map_err(|e| sent(&e))?;
                }
                folder.graph(&g);
            }
            Topic::Counters => folder.counters(data),
        }
        Ok(())
    }
}

/// Sleeps until `until` in slices short enough to see `stop`; false if stopped.
fn sleep_until(until: Instant, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        if now >= until {
            return true;
        }
        std::thread::sleep((until - now).min(Duration::from_millis(50)));
    }
}

/// Republishes `rec` under a new prefix until its end or `stop`, calling `started` with the
/// prefix once every port is open and `report` about once a second; every shared-memory
/// resource of the replay is removed before it returns, also on error.
///
/// # Errors
/// A port cannot be opened, a sample sent, the run folder written, or the recording read.
pub fn republish(
    rec: &Recording,
    opts: &ReplayOptions,
    stop: &AtomicBool,
    started: &mut dyn FnMut(&str, &std::path::Path),
    report: Report<'_>,
) -> Result<ReplayOutcome, ReplayError> {
    sweep_stale_runs();
    let prefix = RunPrefix::generate();
    let mut outcome = ReplayOutcome { prefix: prefix.as_str().to_string(), ..ReplayOutcome::default() };
    let result = (|| {
        let mut folder = RunFolder::create(rec, &prefix, &opts.out)?;
        let mut ports = Ports::open(&prefix, rec.scenario.robots())?;
        started(prefix.as_str(), &folder.dir);
        if opts.wait_subscribers > 0 {
            let robots = rec.scenario.robots() as u32;
            while (0..robots).any(|id| ports.links.state_subscriber_count(id) < opts.wait_subscribers) {
                if !sleep_until(Instant::now() + Duration::from_millis(20), stop) {
                    outcome.interrupted = true;
                    return Ok(());
                }
            }
        }
        let began = Instant::now();
        folder.started(monotonic_ns())?;
        let mut first: Option<u64> = None;
        let (mut next_beat, mut next_report) = (began, began + Duration::from_secs(1));
        for sample in rec.samples()? {
            let sample = sample?;
            let first = *first.get_or_insert(sample.log_time);
            let since = sample.log_time.saturating_sub(first);
            if let Pace::Recorded { speed } = opts.pace {
                let due = began + Duration::from_secs_f64(since as f64 * 1e-9 / speed);
                if !sleep_until(due, stop) {
                    outcome.interrupted = true;
                    break;
                }
            } else if stop.load(Ordering::Relaxed) {
                outcome.interrupted = true;
                break;
            }
            ports.send(sample.topic, &sample.data, &mut folder)?;
            match sample.topic {
                Topic::State(_) => outcome.states += 1,
                Topic::Graph => outcome.graphs += 1,
                Topic::Counters => {}
            }
            outcome.recorded_s = since as f64 * 1e-9;
            let now = Instant::now();
            if now >= next_beat {
                folder.beat();
                next_beat = now + Duration::from_secs(1);
            }
            if now >= next_report {
                outcome.wall_s = began.elapsed().as_secs_f64();
                report(&outcome);
                next_report = now + Duration::from_secs(1);
            }
        }
        folder.beat();
        outcome.wall_s = began.elapsed().as_secs_f64();
        drop(ports);
        Ok(())
    })();
    // The ports are dropped (inside, or by the error's unwinding of the closure) before the
    // resources go.
    outcome.resources_removed = prefix.remove_resources();
    outcome.leftover = prefix.resources().iter().map(|p| p.display().to_string()).collect();
    result.map(|()| outcome)
}
