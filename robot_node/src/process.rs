//! The robot process's set-up and shutdown: everything the loops use is allocated here, before
//! the loop starts (the neighbour table and the opener's channels at their fixed capacity, the
//! graph buffer, the neighbour lists at the wire's maximum degree, the cell buffers of the
//! controller, the record's channel), so that a step allocates nothing; the counting allocator of
//! the `covey` executable checks it (`loop_allocations` in the counters).

use crate::accounts::Accounts;
use crate::error::RobotError;
use crate::graph::GraphView;
use crate::law::Law;
use crate::neighbours::{NeighbourTable, Neighbourhood};
use crate::opener::Opener;
use crate::ports::Ports;
use crate::record::{self, Record};
use crate::robot::Robot;
use crate::startup::{self, Deadline};
use crate::watch::Beats;
use covey_core::Controller;
use covey_node::counters::ProcessCounters;
use covey_node::heartbeat::{beat_path, HeartbeatWriter};
use covey_node::links::{robot_node_name, Links, Local};
use covey_node::{rt, Mode, RunSpec};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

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

/// Heartbeats of a lockstep robot: every this many steps.
const LOCKSTEP_BEAT_STEPS: u64 = 100;
/// A lockstep robot's record writer wakes at most this often (not once per step; a flush waits
/// up to this long).
const LOCKSTEP_RECORD_PERIOD: std::time::Duration = std::time::Duration::from_millis(50);

/// Joins the run described by `args.spec` as robot `args.id` and steps with it until its last
/// step or a stop request.
///
/// # Errors
/// The spec is unusable, a port cannot be opened, the oracle or discovery cannot be reached
/// within the connect timeout, the handshake fails, or a step fails.
pub fn join_run(args: &RobotArgs<'_>) -> Result<(), RobotError> {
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
    // Two nodes: the control thread's own ports (single-threaded: no mutex per call), and a
    // thread-safe one whose subscriptions the opener thread opens and hands to the loop.
    let links = Links::<Local>::open_as(&spec.prefix(), n, &robot_node_name(id))?;
    let shared = match Links::open(&spec.prefix(), n, &format!("{}-opener", robot_node_name(id))) {
        Ok(l) => Arc::new(l),
        Err(e) => {
            drop(links);
            startup::leave_no_trace(&spec.prefix(), n);
            return Err(e.into());
        }
    };
    let publisher = match startup::own_publisher(&links, id, deadline, &stop)
        .and_then(|p| startup::wait_for_peers(&links, deadline, &stop).map(|()| p))
    {
        Ok(p) => p,
        Err(e) => {
            drop((links, shared));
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
    if spec.mode == Mode::Lockstep {
        record.batch_writes(record::Batch::spread(LOCKSTEP_RECORD_PERIOD, id, n));
    }
    let mut counters = ProcessCounters::new("robot", Some(id));
    counters.rt = Some(applied);
    counters.incarnation = args.incarnation;
    counters.resumed_from_step = resumed.map(|(k, _)| k);
    let beat_every = match spec.mode {
        Mode::Lockstep => LOCKSTEP_BEAT_STEPS,
        Mode::Realtime => spec.rate.hz().round().max(1.0) as u64,
    };
    let beat_writer = HeartbeatWriter::create(&beat_path(&spec.dir, &format!("robot-{id}")));
    if let Err(e) = &beat_writer {
        eprintln!("robot {id}: no heartbeat file: {e}");
    }
    let beats = Beats::new(beat_writer.ok().map(|w| record.spool(w)), beat_every);
    let table = NeighbourTable::new(scenario.region.clone(), m, n, Opener::spawn(Arc::clone(&shared))?);
    let mut robot = Robot {
        id,
        law: Law::new(controller),
        ports: Ports::open(&links, &shared, id, publisher, spec.mode == Mode::Lockstep)?,
        graph: GraphView::new(n as u32),
        hood: Neighbourhood::new(table),
        acc: Accounts::new(counters, spec.watchdog_overruns, beats),
        record,
        stop,
        scenario,
    };
    // A restarted robot's neighbours are not those of the initial placement: it subscribes to
    // the ones discovery's graph names once it is readmitted.
    if robot.acc.counters.incarnation == 0 {
        subscribe_initial_neighbours(&mut robot, &links)?;
    }
    let start_ns = spec.handshake(&format!("robot-{id}")).map_err(RobotError::Handshake)?;
    let initial = match resumed {
        Some((_, state)) => state,
        None => robot.law.initial_state(robot.scenario.initial_positions[id as usize]),
    };
    let result = match spec.mode {
        Mode::Lockstep => robot.lockstep(initial),
        Mode::Realtime => robot.realtime(start_ns, spec.rate.ns(), initial),
    };
    // The loop's count ends before the flush (which makes a channel).
    robot.acc.meter.stop();
    robot.record.flush()?;
    robot.acc.finish(robot.hood.subscribe_time());
    robot.acc.counters.save(&spec.counters_path(&format!("robot-{id}")))?;
    if spec.mode == Mode::Realtime {
        robot
            .acc
            .histograms()
            .save(&covey_node::counters::LoopHistograms::path(&spec.dir, &format!("robot-{id}")))?;
    }
    match result {
        Err(RobotError::Interrupted) => Ok(()),
        other => other,
    }
}

/// Subscribes, before the run starts, to the neighbours of the initial placement (every process
/// knows it from the scenario): opening a subscription costs milliseconds, and tens of
/// milliseconds when hundreds of processes do it at once, which must not happen in the loop.
fn subscribe_initial_neighbours(robot: &mut Robot, links: &Links<Local>) -> Result<(), RobotError> {
    let graph = covey_core::NeighbourGraph::delaunay(&robot.scenario.initial_positions)
        .map_err(|e| RobotError::Spec(e.to_string()))?;
    for &j in graph.neighbours(robot.id as usize) {
        robot.hood.subscribe_now(links, j, &mut robot.acc.counters)?;
    }
    Ok(())
}
