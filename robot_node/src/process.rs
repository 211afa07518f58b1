//! The robot process: set-up, the helpers both loops share, shutdown. The loops are in `loops`.
//!
//! Memory: everything the loops use is allocated here, before the loop starts (the neighbour
//! table and the opener's mailboxes at their fixed capacity, the graph buffer, the neighbour
//! lists at the wire's maximum degree, the cell buffers of the controller, the record's buffer),
//! so that a step allocates nothing; the counting allocator of the `covey` executable checks it
//! (`loop_allocations` in the counters).

use crate::error::{link_err, RobotError};
use crate::neighbours::NeighbourTable;
use crate::opener::Opener;
use crate::record::{self, Record};
use crate::startup::{self, Deadline};
use crate::watch::{AllocMeter, Beats, Part, Watchdog};
use arrayvec::ArrayVec;
use covey_core::{Adaptation, Controller, NeighbourState, Point, RobotState};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{LoopHistograms, NanosHistogram, ProcessCounters, WorstWakes};
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::links::{
    robot_node_name, GraphSubscriber, Ipc, Links, OracleClient, StatePublisher, Wake, WakeNotifier,
};
use covey_node::scenario::Scenario;
use covey_node::{rt, Mode, RunSpec};
use covey_wire::MAX_DEGREE;
use covey_wire::{GraphSample, MeasurementRequest, MeasurementResponse, MeasurementStatus, RobotStateSample};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::update_connections::UpdateConnections;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How the launcher or a supervisor starts a robot (`covey robot --spec RUN.json --id I
/// [--incarnation N]`).
#[derive(Debug, Clone, Copy)]
pub struct RobotArgs<'a> {
    /// The run's `run.json`.
    pub spec: &'a Path,
    pub id: u32,
    /// 0 for the first start; a supervisor that restarts a dead robot counts up. A restarted
    /// robot appends to its record instead of starting it afresh, waits for its dead
    /// predecessor's publisher slot to be freed, and — if the run spec says `resume` — starts
    /// from the last whole line of its record (position and estimate, as a physical robot keeps
    /// its position and would keep its estimate in non-volatile memory; its private integrators
    /// Lambda_i, lambda_i start again from zero, as they are not recorded). Without `resume` it
    /// starts from the scenario's initial state. Realtime runs only: it then skips to the
    /// current tick of the run's clock.
    pub incarnation: u64,
}

type Pending = PendingResponse<Ipc, MeasurementRequest, (), MeasurementResponse, ()>;

/// Heartbeats of a lockstep robot: every this many steps.
const LOCKSTEP_BEAT_STEPS: u64 = 100;

/// Everything one robot process holds.
pub(crate) struct Robot {
    pub id: u32,
    pub scenario: Scenario,
    pub controller: Controller,
    pub adaptation: Adaptation,
    pub links: Arc<Links>,
    pub publisher: StatePublisher,
    pub discovery: WakeNotifier,
    pub wake: Wake,
    pub graph_sub: GraphSubscriber,
    /// The newest graph (valid once `have_graph`); allocated once, overwritten in place.
    pub graph: Box<GraphSample>,
    pub have_graph: bool,
    /// When (this process's CLOCK_MONOTONIC) the newest graph came.
    pub graph_received_ns: u64,
    pub oracle: OracleClient,
    pub oracle_wake: WakeNotifier,
    pub pending: Option<(u64, Pending)>,
    pub table: NeighbourTable,
    pub opener: Opener,
    /// The neighbours of the current step, by ascending id (at most the wire's degree).
    pub ids: ArrayVec<u32, MAX_DEGREE>,
    /// Their states as the controller takes them.
    pub nbs: Box<ArrayVec<NeighbourState, MAX_DEGREE>>,
    pub counters: ProcessCounters,
    pub lateness: NanosHistogram,
    pub worst_wakes: WorstWakes,
    pub data_age: NanosHistogram,
    pub tick_work: NanosHistogram,
    pub meter: AllocMeter,
    pub watchdog: Watchdog,
    pub beats: Beats,
    pub sequence: u64,
    pub record: Record,
    stop: Arc<AtomicBool>,
    /// Lockstep wakes its peers with events; realtime processes poll at their own rate instead
    /// of paying two system calls per message.
    pub lockstep: bool,
}

/// Runs robot `args.id` of the run described by `args.spec` until its last step or a stop
/// request.
///
/// # Errors
/// The spec is unusable, a port cannot be opened, the oracle or discovery cannot be reached
/// within the connect timeout, the handshake fails, or a step fails.
pub fn run(args: &RobotArgs<'_>) -> Result<(), RobotError> {
    let id = args.id;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let spec = RunSpec::load(args.spec).map_err(RobotError::Spec)?;
    // First, so that mlockall(MCL_FUTURE) covers everything allocated after it.
    let applied = rt::apply(&spec.settings.robot);
    if !applied.complete() {
        eprintln!("robot {id}: real-time settings partly refused: {}", applied.describe());
    }
    if args.incarnation > 0 && spec.mode == Mode::Lockstep {
        return Err(RobotError::RestartInLockstep);
    }
    let scenario = spec.scenario().map_err(|e| RobotError::Spec(e.to_string()))?;
    let n = scenario.robots();
    if id as usize >= n {
        return Err(RobotError::Spec(format!("robot id {id} is not below the robot count {n}")));
    }
    let mut controller =
        Controller::new(scenario.region.clone(), scenario.basis.clone(), scenario.params, scenario.method)
            .map_err(|e| RobotError::Spec(e.to_string()))?;
    controller.reserve_neighbours(covey_wire::MAX_DEGREE);
    let deadline = Deadline::after(spec.connect_timeout_s);
    let links = Arc::new(Links::open(&spec.prefix(), n, &robot_node_name(id))?);
    let publisher = match startup::own_publisher(&links, id, deadline, &stop)
        .and_then(|p| startup::wait_for_peers(&links, deadline, &stop).map(|()| p))
    {
        Ok(p) => p,
        Err(e) => {
            drop(links);
            startup::leave_no_trace(&spec.prefix(), n);
            return Err(e);
        }
    };
    let m = scenario.basis.len();
    let record_path = spec.robot_record(id);
    let (record, resumed) = if args.incarnation == 0 {
        (Record::create(&record_path, m)?, None)
    } else {
        let last = if spec.resume { record::last_state(&record_path, m) } else { None };
        (Record::append(&record_path, m)?, last)
    };
    let mut counters = ProcessCounters::new("robot", Some(id));
    counters.rt = Some(applied);
    counters.incarnation = args.incarnation;
    counters.resumed_from_step = resumed.map(|(k, _)| k);
    let beat_every = match spec.mode {
        Mode::Lockstep => LOCKSTEP_BEAT_STEPS,
        Mode::Realtime => spec.rate_hz.round().max(1.0) as u64,
    };
    let beat_writer = HeartbeatWriter::create(&beat_path(&spec.dir, &format!("robot-{id}")));
    if let Err(e) = &beat_writer {
        eprintln!("robot {id}: no heartbeat file: {e}");
    }
    let mut robot = Robot {
        id,
        adaptation: Adaptation::new(m),
        table: NeighbourTable::new(scenario.region.clone(), m, n),
        opener: Opener::spawn(Arc::clone(&links))?,
        controller,
        links: Arc::clone(&links),
        publisher,
        discovery: links.discovery_waker()?,
        wake: links.robot_wake(id)?,
        graph_sub: links.graph_subscriber()?,
        graph: Box::new(GraphSample::empty(n as u32)),
        have_graph: false,
        graph_received_ns: 0,
        oracle: links.oracle_client()?,
        oracle_wake: links.oracle_waker()?,
        pending: None,
        ids: ArrayVec::new(),
        nbs: Box::default(),
        counters,
        lateness: NanosHistogram::default(),
        worst_wakes: WorstWakes::default(),
        data_age: NanosHistogram::default(),
        tick_work: NanosHistogram::default(),
        meter: AllocMeter::default(),
        watchdog: Watchdog::new(spec.watchdog_overruns),
        beats: Beats::new(beat_writer.ok().map(|w| record.spool(w)), beat_every),
        sequence: 0,
        record,
        stop,
        lockstep: spec.mode == Mode::Lockstep,
        scenario,
    };
    // A restarted robot's neighbours are not those of the initial placement: it subscribes to
    // the ones discovery's graph names once it is readmitted.
    if robot.counters.incarnation == 0 {
        robot.subscribe_initial_neighbours()?;
    }
    let start_ns = spec.handshake(&format!("robot-{id}")).map_err(RobotError::Handshake)?;
    let initial = match resumed {
        Some((_, state)) => state,
        None => robot.controller.initial_state(robot.scenario.initial_positions[id as usize]),
    };
    let result = match spec.mode {
        Mode::Lockstep => robot.lockstep(initial),
        Mode::Realtime => robot.realtime(start_ns, spec.rate_hz, initial),
    };
    robot.meter.stop();
    robot.record.flush()?;
    robot.finish_counters();
    robot.counters.save(&spec.counters_path(&format!("robot-{id}")))?;
    if spec.mode == Mode::Realtime {
        let hist = LoopHistograms {
            wake_lateness: robot.lateness.to_counts(),
            data_age: robot.data_age.to_counts(),
        };
        hist.save(&LoopHistograms::path(&spec.dir, &format!("robot-{id}")))?;
    }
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

    fn finish_counters(&mut self) {
        let c = &mut self.counters;
        c.wake_lateness = self.lateness.summary();
        c.worst_wakes = self.worst_wakes.sorted();
        c.data_age = self.data_age.summary();
        c.subscribe_time = self.table.subscribe_time.summary();
        c.tick_work = self.tick_work.summary();
        self.watchdog.report(c);
        self.meter.report(c);
        c.sample_resources();
    }

    /// Sets up every port's connections to the ports that exist now, so that the loop's first
    /// send and receive do not (iceoryx2 does it lazily, allocating).
    pub fn connect_all(&mut self) {
        self.table.update_connections();
        let _ = self.graph_sub.update_connections();
        let _ = self.publisher.update_connections();
        let _ = self.oracle.update_connections();
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The heartbeat of the robot at `tick`.
    pub fn heartbeat(&self, tick: u64) -> Heartbeat {
        let c = &self.counters;
        Heartbeat {
            time_ns: monotonic_ns(),
            pid: c.pid,
            steps: c.steps,
            tick,
            deadline_misses: c.deadline_misses,
            overrun_streak: self.watchdog.streak(),
            flagged: u64::from(self.watchdog.flagged()),
            ticks_skipped: c.ticks_skipped,
            samples_sent: c.samples_sent,
            samples_received: c.samples_received,
            samples_missed: c.samples_missed,
            samples_rejected: c.rejected_total(),
            measurements_missing: c.measurements_missing,
            neighbours: self.ids.len() as u64,
            edges: 0,
            subscriptions: self.table.len() as u64,
        }
    }

    /// Beats if one is due at `tick` (or `force`).
    pub fn maybe_beat(&mut self, tick: u64, force: bool) {
        if force || self.beats.due(tick) {
            let beat = self.heartbeat(tick);
            self.beats.beat(tick, &beat);
        }
    }

    pub fn publish(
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
        let mark = self.meter.mark();
        let _ = self.publisher.update_connections();
        self.meter.charge(Part::Iceoryx2Connections, mark);
        let mark = self.meter.mark();
        let sample = self.publisher.loan_uninit().map_err(|e| link_err("a state sample", e))?;
        self.meter.charge(Part::Iceoryx2Loan, mark);
        s.publish_time_ns = monotonic_ns();
        let sample = sample.write_payload(s);
        // `send` connects, inside iceoryx2, a subscriber that appeared since the call above.
        let mark = self.meter.mark();
        let sent = sample.send();
        self.meter.charge(Part::Iceoryx2Connections, mark);
        sent.map_err(|e| link_err("a state sample", e))?;
        self.counters.samples_sent += 1;
        Ok(())
    }

    pub fn request(&mut self, step: u64, p: Point) -> Result<(), RobotError> {
        // The previous request, if still unanswered, is given up first (its answer would be
        // for a step already taken).
        self.pending = None;
        let mark = self.meter.mark();
        let _ = self.oracle.update_connections();
        self.meter.charge(Part::Iceoryx2Connections, mark);
        let mark = self.meter.mark();
        let request = self.oracle.loan_uninit().map_err(|e| link_err("a measurement request", e))?;
        self.meter.charge(Part::Iceoryx2Loan, mark);
        let request = request.write_payload(MeasurementRequest::new(self.id, step, [p.x, p.y]));
        let mark = self.meter.mark();
        let sent = request.send();
        self.meter.charge(Part::Iceoryx2Connections, mark);
        let pending = sent.map_err(|e| link_err("a measurement request", e))?;
        if self.lockstep {
            let _ = self.oracle_wake.notify();
        }
        self.pending = Some((step, pending));
        Ok(())
    }

    /// The oracle's answer for `step`, if it has arrived.
    pub fn poll_measurement(&mut self, step: u64) -> Option<Result<f64, MeasurementStatus>> {
        let (s, pending) = self.pending.as_ref()?;
        if *s != step {
            return None;
        }
        // iceoryx2's: after the oracle was restarted, taking a response sets up the connection
        // to the new server (and allocates).
        let mark = self.meter.mark();
        let r = pending.receive().ok().flatten().map(|response| *response.payload());
        self.meter.charge(Part::Iceoryx2Connections, mark);
        let r = r?;
        self.pending = None;
        match MeasurementStatus::from_code(r.status) {
            Some(MeasurementStatus::Ok) if r.step == step && r.value.is_finite() => Some(Ok(r.value)),
            Some(status) => Some(Err(status)),
            None => Some(Err(MeasurementStatus::BadHeader)),
        }
    }

    /// Takes the newest graph into the robot's buffer; a graph that cut this robot's neighbour
    /// list is counted.
    pub fn drain_graph(&mut self) {
        let mark = self.meter.mark();
        let _ = self.graph_sub.update_connections();
        self.meter.charge(Part::Iceoryx2Connections, mark);
        while let Ok(Some(sample)) = self.graph_sub.receive() {
            let g = sample.payload();
            if g.magic == covey_wire::MAGIC && g.version == covey_wire::LAYOUT_VERSION {
                // Newer by sequence, or from a restarted discovery (its sequence starts again,
                // its publish time does not go back).
                let newer =
                    g.sequence > self.graph.sequence || g.publish_time_ns > self.graph.publish_time_ns;
                if !self.have_graph || newer {
                    *self.graph = *g;
                    self.have_graph = true;
                    self.graph_received_ns = monotonic_ns();
                    if self.graph.overflow.get(self.id as usize).is_some_and(|&o| o != 0) {
                        self.counters.graph_overflows += 1;
                    }
                }
            } else {
                self.counters.reject("bad graph header");
            }
        }
    }

    /// Fills `ids` with this robot's neighbours in the current graph (none without a graph).
    pub fn take_neighbour_ids(&mut self) {
        self.ids.clear();
        if self.have_graph {
            for &j in self.graph.neighbours_of(self.id as usize) {
                // The wire cuts lists at MAX_DEGREE, the capacity of `ids`.
                if self.ids.try_push(u32::from(j)).is_err() {
                    self.counters.graph_overflows += 1;
                    break;
                }
            }
        }
    }

    /// Fills `nbs` with the states of `ids` at `step` (`None`: the newest of each).
    pub fn take_neighbour_states(&mut self, step: Option<u64>) {
        self.nbs.clear();
        for &j in self.ids.iter() {
            let r = match step {
                Some(k) => self.table.at_step(j, k),
                None => self.table.newest(j),
            };
            if let Some(r) = r {
                let _ = self.nbs.try_push(NeighbourState { id: j, state: r.state });
            }
        }
    }

    /// Sleeps on the wake event until `ready` holds, keeping the publisher's connections fresh
    /// (so late subscribers get its history) and watching for a stop request.
    pub fn wait_until(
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

    /// Counts what the oracle's answer (or its absence) means and gives the measurement to use.
    pub fn account(&mut self, answer: Option<Result<f64, MeasurementStatus>>) -> Option<f64> {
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

    /// One controller step at step `k` from `state` with the neighbours in `nbs`.
    pub fn step(
        &mut self,
        k: u64,
        state: &RobotState,
        measurement: Option<f64>,
    ) -> Result<covey_core::StepOutput, RobotError> {
        let eval = self.controller.evaluate(self.id, state, &self.nbs)?;
        let t = self.scenario.time_of(k);
        Ok(self.controller.advance_with(
            self.id,
            t,
            state,
            &eval,
            &mut self.adaptation,
            &self.nbs,
            measurement,
        )?)
    }
}
