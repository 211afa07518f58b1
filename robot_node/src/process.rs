//! The robot process: set-up, the lockstep and realtime loops, shutdown.

use crate::neighbours::{NeighbourTable, Opener};
use covey_core::{Adaptation, Controller, NeighbourState, Point, RobotState, StepError};
use covey_runtime::scenario::Scenario;
use covey_runtime::swarm::clock::{monotonic_ns, Periodic};
use covey_runtime::swarm::counters::{NanosHistogram, ProcessCounters};
use covey_runtime::swarm::links::{
    robot_node_name, GraphSubscriber, Ipc, LinkError, Links, OracleClient, StatePublisher, Wake, WakeNotifier,
};
use covey_runtime::swarm::{Mode, RunSpec};
use covey_wire::{
    GraphSample, MeasurementRequest, MeasurementResponse, MeasurementStatus, RobotStateSample,
    STATE_FINISHED, STATE_NO_MEASUREMENT,
};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::EventId;
use std::fmt;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Why a robot process stopped with an error.
#[derive(Debug)]
pub enum RobotError {
    Spec(String),
    Link(LinkError),
    /// The launcher closed stdin before `go`, or sent something else.
    Handshake(String),
    /// Something the robot waits for did not come in time.
    Timeout(String),
    Step(StepError),
    Io(std::io::Error),
    /// The graph cut this robot's neighbour list; lockstep needs it whole.
    GraphOverflow,
    /// A SIGTERM or SIGINT arrived (not an error for the exit code).
    Interrupted,
}

impl fmt::Display for RobotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobotError::Spec(e) => write!(f, "bad run spec: {e}"),
            RobotError::Link(e) => e.fmt(f),
            RobotError::Handshake(e) => write!(f, "start-up handshake failed: {e}"),
            RobotError::Timeout(e) => write!(f, "timed out waiting for {e}"),
            RobotError::Step(e) => e.fmt(f),
            RobotError::Io(e) => write!(f, "cannot write the robot's record: {e}"),
            RobotError::GraphOverflow => {
                write!(f, "the graph cut this robot's neighbour list (more than the wire's maximum degree)")
            }
            RobotError::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for RobotError {}

impl From<LinkError> for RobotError {
    fn from(e: LinkError) -> Self {
        RobotError::Link(e)
    }
}
impl From<StepError> for RobotError {
    fn from(e: StepError) -> Self {
        RobotError::Step(e)
    }
}
impl From<std::io::Error> for RobotError {
    fn from(e: std::io::Error) -> Self {
        RobotError::Io(e)
    }
}

/// How long a lockstep robot waits for its graph, neighbours and measurement before giving up.
const LOCKSTEP_WAIT: Duration = Duration::from_secs(20);
/// A subscription to a robot that has not been a neighbour for this many steps is dropped.
const KEEP_UNUSED_STEPS: u64 = 100;
/// How long to wait for one missing neighbour sample before stepping without it (it died).
const NEIGHBOUR_WAIT: Duration = Duration::from_secs(2);

type Pending = PendingResponse<Ipc, MeasurementRequest, (), MeasurementResponse, ()>;

/// Everything one robot process holds.
struct Robot {
    id: u32,
    scenario: Scenario,
    controller: Controller,
    adaptation: Adaptation,
    links: Arc<Links>,
    publisher: StatePublisher,
    discovery: WakeNotifier,
    wake: Wake,
    graph_sub: GraphSubscriber,
    graph: Option<Box<GraphSample>>,
    oracle: OracleClient,
    oracle_wake: WakeNotifier,
    pending: Option<(u64, Pending)>,
    table: NeighbourTable,
    counters: ProcessCounters,
    lateness: NanosHistogram,
    data_age: NanosHistogram,
    tick_work: NanosHistogram,
    sequence: u64,
    record: BufWriter<std::fs::File>,
    stop: Arc<AtomicBool>,
    /// Lockstep wakes its peers with events; realtime processes poll at their own rate instead
    /// (an event per sample would cost a system call each, at hundreds of robots).
    lockstep: bool,
}

/// Runs robot `id` of the run described by `spec_path` until its run ends or it is told to stop.
///
/// # Errors
/// The spec cannot be read, a port cannot be opened, a wait times out or the controller fails.
pub fn run(spec_path: &Path, id: u32) -> Result<(), RobotError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(RobotError::Io)?;
    }
    let spec = RunSpec::load(spec_path).map_err(RobotError::Spec)?;
    let scenario = spec.scenario().map_err(|e| RobotError::Spec(e.to_string()))?;
    let n = scenario.robots();
    if id as usize >= n {
        return Err(RobotError::Spec(format!("robot id {id} is not below the robot count {n}")));
    }
    let controller =
        Controller::new(scenario.region.clone(), scenario.basis.clone(), scenario.params, scenario.method)
            .map_err(|e| RobotError::Spec(e.to_string()))?;
    let links = Arc::new(Links::open(&spec.prefix(), n, &robot_node_name(id))?);
    let publisher = links.state_publisher(id)?;
    let wake = links.robot_wake(id)?;
    let discovery = links.discovery_waker()?;
    let graph_sub = links.graph_subscriber()?;
    let oracle = links.oracle_client()?;
    let oracle_wake = links.oracle_waker()?;
    let m = scenario.basis.len();
    let mut header = String::from("step,x,y");
    for j in 0..m {
        header.push_str(&format!(",a{j}"));
    }
    let mut record = BufWriter::new(std::fs::File::create(spec.robot_record(id))?);
    writeln!(record, "{header}")?;
    let mut robot = Robot {
        id,
        adaptation: Adaptation::new(m),
        table: NeighbourTable::new(scenario.region.clone(), m),
        controller,
        scenario,
        links,
        publisher,
        discovery,
        wake,
        graph_sub,
        graph: None,
        oracle,
        oracle_wake,
        pending: None,
        counters: ProcessCounters::new("robot", Some(id)),
        lateness: NanosHistogram::default(),
        data_age: NanosHistogram::default(),
        tick_work: NanosHistogram::default(),
        sequence: 0,
        record,
        stop,
        lockstep: spec.mode == Mode::Lockstep,
    };
    robot.subscribe_initial_neighbours()?;
    let start_ns = spec.handshake(&format!("robot-{id}")).map_err(RobotError::Handshake)?;
    let result = match spec.mode {
        Mode::Lockstep => robot.lockstep(),
        Mode::Realtime => robot.realtime(start_ns, spec.rate_hz),
    };
    robot.record.flush()?;
    robot.counters.wake_lateness = robot.lateness.summary();
    robot.counters.data_age = robot.data_age.summary();
    robot.counters.subscribe_time = robot.table.subscribe_time.summary();
    robot.counters.tick_work = robot.tick_work.summary();
    robot.counters.sample_resources();
    robot.counters.save(&spec.counters_path(&format!("robot-{id}")))?;
    match result {
        Err(RobotError::Interrupted) => Ok(()),
        other => other,
    }
}

impl Robot {
    /// Subscribes, before the run starts, to the neighbours of the initial placement (every
    /// process knows it from the scenario): opening a subscription costs milliseconds, and tens of
    /// milliseconds when hundreds of processes do it at once, which must not happen in the loop.
    fn subscribe_initial_neighbours(&mut self) -> Result<(), RobotError> {
        let graph = covey_core::NeighbourGraph::delaunay(&self.scenario.initial_positions)
            .map_err(|e| RobotError::Spec(e.to_string()))?;
        for &j in graph.neighbours(self.id as usize) {
            self.table.ensure(&self.links, j, &mut self.counters)?;
        }
        Ok(())
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn publish(
        &mut self,
        step: u64,
        state: &RobotState,
        control: Point,
        flags: u16,
    ) -> Result<(), RobotError> {
        let mut s = RobotStateSample::new(self.id, state.estimate.len());
        s.set_state(state);
        s.control = [control.x, control.y];
        s.step = step;
        s.flags = flags;
        s.sequence = self.sequence;
        self.sequence += 1;
        s.publish_time_ns = monotonic_ns();
        let sample = self.publisher.loan_uninit().map_err(|e| link_err("a state sample", e))?;
        sample.write_payload(s).send().map_err(|e| link_err("a state sample", e))?;
        self.counters.samples_sent += 1;
        Ok(())
    }

    fn request(&mut self, step: u64, p: Point) -> Result<(), RobotError> {
        let pending = self
            .oracle
            .send_copy(MeasurementRequest::new(self.id, step, [p.x, p.y]))
            .map_err(|e| link_err("a measurement request", e))?;
        if self.lockstep {
            let _ = self.oracle_wake.notify();
        }
        self.pending = Some((step, pending));
        Ok(())
    }

    /// The oracle's answer for `step`, if it has arrived.
    fn poll_measurement(&mut self, step: u64) -> Option<Result<f64, MeasurementStatus>> {
        let (s, pending) = self.pending.as_ref()?;
        if *s != step {
            return None;
        }
        let response = pending.receive().ok()??;
        let r = *response.payload();
        drop(response);
        self.pending = None;
        match MeasurementStatus::from_code(r.status) {
            Some(MeasurementStatus::Ok) if r.step == step && r.value.is_finite() => Some(Ok(r.value)),
            Some(status) => Some(Err(status)),
            None => Some(Err(MeasurementStatus::BadHeader)),
        }
    }

    fn drain_graph(&mut self) {
        while let Ok(Some(sample)) = self.graph_sub.receive() {
            let g = sample.payload();
            if g.magic == covey_wire::MAGIC && g.version == covey_wire::LAYOUT_VERSION {
                match &mut self.graph {
                    Some(old) if g.sequence > old.sequence => **old = *g,
                    Some(_) => {}
                    None => self.graph = Some(Box::new(*g)),
                }
            } else {
                self.counters.reject("bad graph header");
            }
        }
    }

    /// Sleeps on the wake event until `ready` holds, keeping the publisher's connections fresh
    /// (so late subscribers get its history) and watching for a stop request.
    fn wait_until(
        &mut self,
        limit: Duration,
        mut ready: impl FnMut(&mut Self) -> bool,
    ) -> Result<bool, RobotError> {
        let deadline = monotonic_ns() + limit.as_nanos() as u64;
        let mut rounds = 0u32;
        loop {
            if ready(self) {
                return Ok(true);
            }
            if self.stopped() {
                return Err(RobotError::Interrupted);
            }
            if monotonic_ns() > deadline {
                return Ok(false);
            }
            let _ = self.wake.timed_wait(|_| {}, Duration::from_millis(2));
            rounds += 1;
            if self.lockstep && rounds % 8 == 0 {
                // Lets a neighbour that subscribed late receive this robot's history.
                let _ = self.publisher.update_connections();
            }
        }
    }

    fn neighbour_states(&self, ids: &[u32], step: Option<u64>) -> Vec<NeighbourState> {
        ids.iter()
            .filter_map(|&j| {
                let r = match step {
                    Some(k) => self.table.at_step(j, k),
                    None => self.table.newest(j),
                }?;
                Some(NeighbourState { id: j, state: r.state })
            })
            .collect()
    }

    /// Counts what the oracle's answer (or its absence) means and gives the measurement to use.
    fn account(&mut self, answer: Option<Result<f64, MeasurementStatus>>) -> Option<f64> {
        match answer {
            Some(Ok(v)) => Some(v),
            Some(Err(_)) => {
                self.counters.oracle_errors += 1;
                None
            }
            None => {
                self.counters.measurements_missing += 1;
                None
            }
        }
    }

    /// One controller step at step `k` from `state` with the neighbours `nbs`.
    fn step(
        &mut self,
        k: u64,
        state: &RobotState,
        nbs: &[NeighbourState],
        measurement: Option<f64>,
    ) -> Result<covey_core::StepOutput, RobotError> {
        let eval = self.controller.evaluate(self.id, state, nbs)?;
        let t = self.scenario.time_of(k);
        Ok(self.controller.advance_with(self.id, t, state, &eval, &mut self.adaptation, nbs, measurement)?)
    }

    fn write_record(&mut self, step: u64, s: &RobotState) -> Result<(), RobotError> {
        use std::fmt::Write as _;
        let mut line = format!("{step},{},{}", s.position.x, s.position.y);
        for a in s.estimate.as_slice() {
            let _ = write!(line, ",{a}");
        }
        writeln!(self.record, "{line}")?;
        Ok(())
    }

    /// Lockstep: step k+1 from the states of step k and the graph of epoch k.
    fn lockstep(&mut self) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        let mut state = self.controller.initial_state(self.scenario.initial_positions[self.id as usize]);
        let mut k = 0u64;
        self.publish(0, &state, Point::ORIGIN, if steps == 0 { STATE_FINISHED } else { 0 })?;
        let _ = self.discovery.notify_with_custom_event_id(EventId::new(self.id as usize));
        self.request(0, state.position)?;
        while k < steps {
            let got = self.wait_until(LOCKSTEP_WAIT, |r| {
                r.drain_graph();
                r.graph.as_ref().is_some_and(|g| g.epoch >= k)
            })?;
            if !got {
                return Err(RobotError::Timeout(format!("the graph of step {k} from discovery")));
            }
            let graph = self.graph.as_ref().expect("waited for it");
            if graph.overflow[self.id as usize] != 0 {
                self.counters.graph_overflows += 1;
                return Err(RobotError::GraphOverflow);
            }
            let ids: Vec<u32> = graph.neighbours_of(self.id as usize).iter().map(|&j| u32::from(j)).collect();
            for &j in &ids {
                self.table.ensure(&self.links, j, &mut self.counters)?;
            }
            self.table.retain_recent(&ids, k, KEEP_UNUSED_STEPS);
            let complete = self.wait_until(NEIGHBOUR_WAIT, |r| {
                r.table.drain(&mut r.counters);
                ids.iter().all(|&j| r.table.at_step(j, k).is_some())
            })?;
            if !complete {
                // A neighbour died after the graph was built: step without it.
                self.counters.samples_missed += 1;
            }
            let mut phi = None;
            let measured = self.wait_until(LOCKSTEP_WAIT, |r| {
                phi = r.poll_measurement(k);
                phi.is_some()
            })?;
            debug_assert!(measured == phi.is_some());
            let measurement = self.account(phi);
            let nbs = self.neighbour_states(&ids, Some(k));
            let out = self.step(k, &state, &nbs, measurement)?;
            self.write_record(k, &state)?;
            self.counters.steps += 1;
            state = out.next;
            k += 1;
            let flags = if measurement.is_none() { STATE_NO_MEASUREMENT } else { 0 }
                | if k == steps { STATE_FINISHED } else { 0 };
            self.publish(k, &state, out.control, flags)?;
            let _ = self.discovery.notify_with_custom_event_id(EventId::new(self.id as usize));
            if k < steps {
                self.request(k, state.position)?;
            }
        }
        self.write_record(steps, &state)
    }

    /// Realtime: a periodic loop on absolute deadlines with the newest data.
    fn realtime(&mut self, start_ns: u64, rate_hz: f64) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        let period_ns = (1e9 / rate_hz).round() as u64;
        // Robots are spread over the period by id (a phase offset), so that hundreds of them do
        // not all wake on the same instant and queue for two cores.
        let robots = self.scenario.robots() as u64;
        let phase = period_ns * u64::from(self.id) / robots.max(1);
        let clock = Periodic { start_ns: start_ns + phase, period_ns };
        let opener = Opener::spawn(Arc::clone(&self.links));
        let mut state = self.controller.initial_state(self.scenario.initial_positions[self.id as usize]);
        self.request(0, state.position)?;
        let mut tick = 0u64;
        while tick < steps {
            if self.stopped() {
                self.write_record(tick, &state)?;
                return Err(RobotError::Interrupted);
            }
            let mut late = clock.wait(tick);
            self.lateness.record(late);
            if late > period_ns {
                self.counters.deadline_misses += 1;
                // Whole periods already past (the process was frozen or starved) are skipped, not
                // replayed in a burst: a robot that could not run did not move.
                let skip = (late / period_ns).min(steps - 1 - tick);
                tick += skip;
                late -= skip * period_ns;
                self.counters.ticks_skipped += skip;
            }
            self.drain_graph();
            self.table.drain(&mut self.counters);
            let ids: Vec<u32> = self
                .graph
                .as_ref()
                .map(|g| g.neighbours_of(self.id as usize).iter().map(|&j| u32::from(j)).collect())
                .unwrap_or_default();
            let now = monotonic_ns();
            for &j in &ids {
                if let Some(r) = self.table.newest(j) {
                    self.data_age.record(now.saturating_sub(r.publish_ns));
                }
            }
            // The request went out a period ago; a late answer is not waited for (that would
            // make a late tick later still): the step runs without it and it is counted.
            let polled = self.poll_measurement(tick);
            let measurement = self.account(polled);
            self.write_record(tick, &state)?;
            let (next, control) = if self.graph.is_some() {
                let nbs = self.neighbour_states(&ids, None);
                let out = self.step(tick, &state, &nbs, measurement)?;
                (out.next, out.control)
            } else {
                // No graph yet: hold position rather than treat the whole region as this cell.
                (state, Point::ORIGIN)
            };
            state = next;
            self.counters.steps += 1;
            let flags = if measurement.is_none() { STATE_NO_MEASUREMENT } else { 0 }
                | if tick + 1 == steps { STATE_FINISHED } else { 0 };
            self.publish(tick + 1, &state, control, flags)?;
            self.request(tick + 1, state.position)?;
            self.tick_work.record(monotonic_ns().saturating_sub(clock.deadline(tick) + late));
            // Off the control path: drop stale subscriptions; missing ones are opened by the
            // opener thread and taken when ready.
            self.table.retain_recent(&ids, tick, KEEP_UNUSED_STEPS);
            for &j in &ids {
                self.table.request(&opener, j);
            }
            self.table.collect(&opener, &mut self.counters);
            tick += 1;
        }
        self.write_record(steps, &state)
    }
}

fn link_err(what: &str, e: impl fmt::Debug) -> LinkError {
    LinkError { what: format!("the transport to send {what}"), detail: format!("{e:?}") }
}
