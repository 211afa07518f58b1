//! The deterministic in-process simulator: the reference the multi-process runtime reproduces.
//!
//! # One step, from k to k+1
//! 1. The Delaunay graph of all positions p(k) ([`NeighbourGraph::delaunay`]).
//! 2. For every robot i: its cell from p_i(k) and its neighbours' p_j(k), by ascending neighbour
//!    id, and the cell moments ([`Controller::evaluate`]). The metrics of step k follow from these.
//! 3. For every robot i, independently: the measurement phi(p_i(k)) and
//!    [`Controller::advance`] with the neighbours' states of step k (a^_j(k), never k+1), at
//!    t = k dt. The order in which robots are advanced does not matter: no robot sees another's
//!    step k+1, which is why a lockstep swarm of processes computes the same bits.
//! 4. All robots switch to step k+1 together.

use covey_core::{
    Adaptation, CellEvaluation, Controller, GraphError, NeighbourGraph, NeighbourState, Point, RobotMetrics,
    RobotState, StepError, SwarmMetrics,
};
use covey_node::measure::SensorModel;
use covey_node::scenario::Scenario;

/// Why a simulation stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    #[error("at step {step}: {source}")]
    Graph { step: u64, source: GraphError },
    #[error("at step {step}: {source}")]
    Step { step: u64, source: StepError },
}

/// The state of the swarm at one step, as an observer sees it.
#[derive(Debug)]
pub struct Snapshot<'a> {
    pub step: u64,
    pub t: f64,
    pub states: &'a [RobotState],
    pub graph: &'a NeighbourGraph,
    pub metrics: SwarmMetrics,
}

/// The simulator. Robots are split over worker threads for large swarms; each worker has its own
/// controller buffers and results do not depend on the split.
#[derive(Debug)]
pub struct Simulator<'s> {
    scenario: &'s Scenario,
    workers: Vec<Controller>,
    states: Vec<RobotState>,
    next: Vec<RobotState>,
    adaptation: Vec<Adaptation>,
    evaluations: Vec<Option<CellEvaluation>>,
    robot_metrics: Vec<RobotMetrics>,
    graph: NeighbourGraph,
    step: u64,
}

/// Below this many robots a step runs on one thread (spawning costs more than it saves).
const PARALLEL_THRESHOLD: usize = 256;

impl<'s> Simulator<'s> {
    /// A simulator at step 0, with `threads` workers (0: one per available core).
    ///
    /// # Panics
    /// Never for a validated scenario (its parameters were checked when it was built).
    pub fn new(scenario: &'s Scenario, threads: usize) -> Self {
        let threads =
            if threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { threads };
        let controller = Controller::new(
            scenario.region.clone(),
            scenario.basis.clone(),
            scenario.params,
            scenario.method,
        )
        .expect("a validated scenario has valid controller parameters");
        let n = scenario.robots();
        let m = scenario.basis.len();
        let states: Vec<RobotState> =
            scenario.initial_positions.iter().map(|p| controller.initial_state(*p)).collect();
        Simulator {
            scenario,
            workers: vec![controller; threads.max(1)],
            next: states.clone(),
            states,
            adaptation: vec![Adaptation::new(m); n],
            evaluations: vec![None; n],
            robot_metrics: Vec::with_capacity(n),
            graph: NeighbourGraph::default(),
            step: 0,
        }
    }

    /// Runs all steps of the scenario, calling `observe` with the state of every step 0..=steps
    /// (the observer decides what to record).
    ///
    /// # Errors
    /// A robot left the region or the graph could not be built.
    pub fn run(&mut self, mut observe: impl FnMut(&Snapshot<'_>)) -> Result<(), SimulationError> {
        loop {
            let metrics = self.evaluate()?;
            observe(&Snapshot {
                step: self.step,
                t: self.scenario.time_of(self.step),
                states: &self.states,
                graph: &self.graph,
                metrics,
            });
            if self.step >= self.scenario.steps {
                return Ok(());
            }
            self.advance()?;
        }
    }

    /// The current states.
    pub fn states(&self) -> &[RobotState] {
        &self.states
    }

    /// Every robot's integrators Lambda_i, lambda_i at the current step.
    pub fn adaptations(&self) -> &[Adaptation] {
        &self.adaptation
    }

    /// The current step.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Every robot's Voronoi cell at the current state.
    ///
    /// # Errors
    /// A robot outside Q (not for states the simulator produced).
    pub fn cells(&mut self) -> Result<Vec<Vec<Point>>, SimulationError> {
        let ids: Vec<u32> = (0..self.states.len() as u32).collect();
        cells_of(&mut self.workers[0], &ids, &self.states).map_err(|e| self.at_step(e))
    }

    fn at_step(&self, e: SimulationError) -> SimulationError {
        match e {
            SimulationError::Graph { source, .. } => SimulationError::Graph { step: self.step, source },
            SimulationError::Step { source, .. } => SimulationError::Step { step: self.step, source },
        }
    }

    /// Steps 1-2: graph, cells, moments and the metrics of the current step.
    fn evaluate(&mut self) -> Result<SwarmMetrics, SimulationError> {
        let step = self.step;
        let positions: Vec<Point> = self.states.iter().map(|s| s.position).collect();
        self.graph =
            NeighbourGraph::delaunay(&positions).map_err(|source| SimulationError::Graph { step, source })?;
        let (graph, states, truth) = (&self.graph, &self.states, &self.scenario.truth);
        let n = states.len();
        let chunk = chunk_len(n, self.workers.len());
        let mut metrics = vec![None; n];
        let jobs = self
            .workers
            .iter_mut()
            .zip(self.evaluations.chunks_mut(chunk).zip(metrics.chunks_mut(chunk)))
            .enumerate()
            .map(move |(w, (ctl, (evals, mets)))| {
                move || -> Result<(), StepError> {
                    let mut nbs = Vec::new();
                    for (off, (e, mt)) in evals.iter_mut().zip(mets.iter_mut()).enumerate() {
                        let i = w * chunk + off;
                        gather(graph, states, i, &mut nbs);
                        let eval = ctl.evaluate(i as u32, &states[i], &nbs)?;
                        *mt = Some(ctl.metrics(&states[i], &eval, &nbs, truth));
                        *e = Some(eval);
                    }
                    Ok(())
                }
            });
        fork_join(jobs).map_err(|source| SimulationError::Step { step, source })?;
        self.robot_metrics.clear();
        self.robot_metrics.extend(metrics.into_iter().map(|m| m.expect("every robot was evaluated")));
        Ok(SwarmMetrics::from_robots(&self.robot_metrics))
    }

    /// Steps 3-4: every robot advances from the states of step k.
    fn advance(&mut self) -> Result<(), SimulationError> {
        let step = self.step;
        let t = self.scenario.time_of(step);
        let sc = self.scenario;
        let sensor = SensorModel { basis: &sc.basis, truth: &sc.truth, noise: sc.noise, seed: sc.seed };
        let (graph, states) = (&self.graph, &self.states);
        let n = states.len();
        let chunk = chunk_len(n, self.workers.len());
        let jobs = self
            .workers
            .iter_mut()
            .zip(
                self.next
                    .chunks_mut(chunk)
                    .zip(self.adaptation.chunks_mut(chunk).zip(self.evaluations.chunks(chunk))),
            )
            .enumerate()
            .map(move |(w, (ctl, (next, (adapt, evals))))| {
                move || -> Result<(), StepError> {
                    let mut nbs = Vec::new();
                    for (off, ((nx, ad), ev)) in next.iter_mut().zip(adapt.iter_mut()).zip(evals).enumerate()
                    {
                        let i = w * chunk + off;
                        gather(graph, states, i, &mut nbs);
                        let own = &states[i];
                        let phi = sensor.measure(own.position, i as u32, step);
                        let eval = ev.as_ref().expect("evaluated before advancing");
                        *nx = ctl.advance(i as u32, t, own, eval, ad, &nbs, phi)?.next;
                    }
                    Ok(())
                }
            });
        fork_join(jobs).map_err(|source| SimulationError::Step { step, source })?;
        std::mem::swap(&mut self.states, &mut self.next);
        self.step += 1;
        Ok(())
    }
}

/// The scoped fork-join of a step's two passes: the first job (worker 0's chunk) runs on this
/// thread once the others are started on threads of their own, and every job is joined before it
/// returns. The first error wins: this thread's, then the others' in worker order.
fn fork_join<J>(jobs: impl IntoIterator<Item = J>) -> Result<(), StepError>
where
    J: FnOnce() -> Result<(), StepError> + Send,
{
    std::thread::scope(|scope| {
        let mut jobs = jobs.into_iter();
        let Some(mine) = jobs.next() else { return Ok(()) };
        let others: Vec<_> = jobs.map(|job| scope.spawn(job)).collect();
        let mine = mine();
        let others = others.into_iter().try_for_each(|h| h.join().expect("a simulator worker panicked"));
        mine.and(others)
    })
}

/// Robots per worker: all of them in one chunk (one job, on this thread) below
/// [`PARALLEL_THRESHOLD`].
fn chunk_len(n: usize, workers: usize) -> usize {
    if n < PARALLEL_THRESHOLD {
        n.max(1)
    } else {
        n.div_ceil(workers).max(1)
    }
}

/// Robot i's neighbours' states, by ascending id.
fn gather(graph: &NeighbourGraph, states: &[RobotState], i: usize, out: &mut Vec<NeighbourState>) {
    out.clear();
    out.extend(graph.neighbours(i).iter().map(|&j| NeighbourState { id: j, state: states[j as usize] }));
}

/// Calls `visit` for every robot `ids[a]` at `states[a]` with its neighbours (by the Delaunay
/// graph of `states`, ascending) and its cell evaluation.
fn for_each_cell(
    ctl: &mut Controller,
    ids: &[u32],
    states: &[RobotState],
    mut visit: impl FnMut(&Controller, &RobotState, &[NeighbourState], &CellEvaluation),
) -> Result<(), SimulationError> {
    let positions: Vec<Point> = states.iter().map(|s| s.position).collect();
    let graph =
        NeighbourGraph::delaunay(&positions).map_err(|source| SimulationError::Graph { step: 0, source })?;
    let mut nbs = Vec::new();
    for (a, st) in states.iter().enumerate() {
        nbs.clear();
        nbs.extend(
            graph
                .neighbours(a)
                .iter()
                .map(|&b| NeighbourState { id: ids[b as usize], state: states[b as usize] }),
        );
        let eval =
            ctl.evaluate(ids[a], st, &nbs).map_err(|source| SimulationError::Step { step: 0, source })?;
        visit(ctl, st, &nbs, &eval);
    }
    Ok(())
}

/// The metrics of robots `ids` at `states` (graph, cells and moments computed afresh, robots in the
/// order given): what the launcher computes offline from the records of a run of processes. With
/// every robot present, in id order, it gives the same bits as the simulator.
///
/// # Errors
/// A position that cannot be triangulated or lies outside Q.
pub fn swarm_metrics(
    ctl: &mut Controller,
    ids: &[u32],
    states: &[RobotState],
    truth: &covey_core::ParamVector,
) -> Result<SwarmMetrics, SimulationError> {
    let mut robots = Vec::with_capacity(states.len());
    for_each_cell(ctl, ids, states, |ctl, st, nbs, eval| robots.push(ctl.metrics(st, eval, nbs, truth)))?;
    Ok(SwarmMetrics::from_robots(&robots))
}

/// Every robot's Voronoi cell at `states` (robots `ids`).
///
/// # Errors
/// As [`swarm_metrics`].
pub fn cells_of(
    ctl: &mut Controller,
    ids: &[u32],
    states: &[RobotState],
) -> Result<Vec<Vec<Point>>, SimulationError> {
    let mut cells = Vec::with_capacity(states.len());
    for_each_cell(ctl, ids, states, |ctl, _, _, _| cells.push(ctl.last_cell().to_vec()))?;
    Ok(cells)
}
