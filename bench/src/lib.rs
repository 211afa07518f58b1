//! # covey-bench
//!
//! Shared set-up for covey's criterion benchmarks (`bench/benches/`): the paper's configuration,
//! the swarm states the benchmarks start from, each robot's neighbourhood as the simulator gathers
//! it, a typical interior robot, and the accuracy check of the cell integrals.
//!
//! Run the benchmarks with `cargo bench -p covey-bench`; the figures and the machine they were
//! measured on are in `docs/BENCHMARKS.md`.
//!
//! The crate is also `covey bench` ([`suite::measure_all`]): consensus-messaging latency (one
//! way, round trip, fanned out), timestep jitter, data age and the lockstep tick rate, idle and
//! under a realtime swarm, side by side with baselines (bare iceoryx2, Unix and UDP sockets, a
//! crossbeam channel, a bare periodic thread, cyclictest). Its peer processes are
//! [`peer::play_role`] (`covey bench-peer`).

pub mod capacity;
pub mod case;
pub mod children;
pub mod env;
pub mod error;
pub mod hosts;
pub mod hosts_fanout;
pub mod jitter;
pub mod latency;
pub mod load;
pub mod payload;
pub mod peer;
pub mod plot;
pub mod report;
pub mod schema;
pub mod stats;
pub mod suite;
pub mod transport;

use covey_core::geometry::{polygon, CellBuilder, Neighbour};
use covey_core::integrals::reference;
use covey_core::{
    Adaptation, CellMoments, Controller, GaussianBasis, IntegrationMethod, Integrator, NeighbourGraph,
    NeighbourState, Point, Region, RobotState,
};
use covey_node::scenario::{self, Overrides, Scenario};
use covey_runtime::simulate::Simulator;

/// The preset every benchmark starts from: the paper's 20 robots in the unit square, 9 Gaussians
/// of sigma 0.18, the consensus law.
pub const PAPER_PRESET: &str = "paper-consensus";

/// Simulated seconds after which the paper configuration counts as converged (the paper's run).
pub const CONVERGED_SECONDS: f64 = 30.0;

/// Subdivision level of the reference integrals ([`reference::moments`]).
pub const REFERENCE_LEVEL: u32 = 5;

/// Gauss-Legendre order of the reference integrals ([`reference::moments`]).
pub const REFERENCE_ORDER: usize = 24;

/// The paper preset, validated, with optional overrides of the robot count (uniform placement from
/// the preset's seed) and of the simulated duration in seconds.
///
/// # Panics
/// If the overrides make the preset invalid (for example a duration shorter than one step).
pub fn paper_scenario(robots: Option<usize>, duration: Option<f64>) -> Scenario {
    let file = scenario::load_preset(PAPER_PRESET).expect("the paper preset is shipped");
    Scenario::new(file, Overrides { robots, duration, seed: None })
        .expect("the paper preset with these overrides is valid")
}

/// A controller for `scenario`'s region, basis and gains, integrating with `method`.
///
/// # Panics
/// Never for a validated scenario.
pub fn controller(scenario: &Scenario, method: IntegrationMethod) -> Controller {
    Controller::new(scenario.region.clone(), scenario.basis.clone(), scenario.params, method)
        .expect("a validated scenario has valid controller parameters")
}

/// Which state of the 20-robot paper swarm a benchmark starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Configuration {
    /// The preset's seeded uniform placement, every estimate at a_min (step 0).
    Initial,
    /// After [`CONVERGED_SECONDS`] of the paper run: near a centroidal Voronoi configuration, with
    /// learned estimates.
    Converged,
}

impl Configuration {
    /// Both configurations, initial first.
    pub const ALL: [Configuration; 2] = [Configuration::Initial, Configuration::Converged];

    /// A short name for benchmark ids.
    pub fn label(self) -> &'static str {
        match self {
            Configuration::Initial => "initial",
            Configuration::Converged => "converged",
        }
    }

    /// The paper preset (20 robots) and the robot states of this configuration.
    ///
    /// # Panics
    /// If the paper run fails, which would be a bug of the simulator.
    pub fn paper(self) -> (Scenario, Vec<RobotState>) {
        let (sc, states, _) = self.paper_with_integrators();
        (sc, states)
    }

    /// As [`Configuration::paper`], with every robot's integrators Lambda_i, lambda_i at that
    /// configuration (zero initially), so that a benchmarked step is the swarm's real next step.
    ///
    /// # Panics
    /// If the paper run fails, which would be a bug of the simulator.
    pub fn paper_with_integrators(self) -> (Scenario, Vec<RobotState>, Vec<Adaptation>) {
        match self {
            Configuration::Initial => {
                let sc = paper_scenario(None, None);
                let ctl = controller(&sc, sc.method);
                let states = sc.initial_positions.iter().map(|p| ctl.initial_state(*p)).collect();
                let integrators = vec![Adaptation::new(sc.basis.len()); sc.robots()];
                (sc, states, integrators)
            }
            Configuration::Converged => {
                let sc = paper_scenario(None, Some(CONVERGED_SECONDS));
                let (states, integrators) = {
                    let mut sim = Simulator::new(&sc, 1);
                    sim.run(|_| {}).expect("the paper run completes");
                    (sim.states().to_vec(), sim.adaptations().to_vec())
                };
                (sc, states, integrators)
            }
        }
    }
}

/// One robot as it sees the swarm at one step: its state, its Delaunay neighbours' states by
/// ascending id (as the simulator gathers them), and its Voronoi cell.
#[derive(Clone, Debug)]
pub struct Neighbourhood {
    pub id: u32,
    pub own: RobotState,
    pub neighbours: Vec<NeighbourState>,
    /// The cell, counter-clockwise, clipped to Q.
    pub cell: Vec<Point>,
}

impl Neighbourhood {
    /// The neighbours as [`CellBuilder::build`] takes them.
    pub fn cell_neighbours(&self) -> impl Iterator<Item = Neighbour> + '_ {
        self.neighbours.iter().map(|n| Neighbour { id: n.id, position: n.state.position })
    }

    /// The cell's area.
    pub fn area(&self) -> f64 {
        polygon::area(&self.cell)
    }

    /// Whether the cell lies strictly inside Q (no vertex on Q's boundary), that is every edge of
    /// the cell is a bisector with a neighbour.
    pub fn is_interior(&self, region: &Region) -> bool {
        self.cell.len() >= 3
            && self.cell.iter().all(|v| polygon::contains(region.vertices(), *v, -region.tolerance()))
    }
}

/// Every robot's neighbourhood in `states`, from their Delaunay graph.
///
/// # Panics
/// If the positions cannot be triangulated (non-finite).
pub fn neighbourhoods(region: &Region, states: &[RobotState]) -> Vec<Neighbourhood> {
    let positions: Vec<Point> = states.iter().map(|s| s.position).collect();
    let graph = NeighbourGraph::delaunay(&positions).expect("finite positions triangulate");
    let mut builder = CellBuilder::new();
    (0..states.len())
        .map(|i| {
            let neighbours: Vec<NeighbourState> = graph
                .neighbours(i)
                .iter()
                .map(|&j| NeighbourState { id: j, state: states[j as usize] })
                .collect();
            let mut hood = Neighbourhood { id: i as u32, own: states[i], neighbours, cell: Vec::new() };
            hood.cell = builder.build(region, hood.id, hood.own.position, hood.cell_neighbours()).to_vec();
            hood
        })
        .collect()
}

/// The typical interior robot: among the robots whose cell does not touch Q's boundary (all robots
/// if none is interior), one with the median neighbour count, and among those the one whose cell
/// area is closest to the median area of the candidates.
///
/// # Panics
/// If `hoods` is empty.
pub fn typical_interior<'h>(region: &Region, hoods: &'h [Neighbourhood]) -> &'h Neighbourhood {
    assert!(!hoods.is_empty(), "no robots");
    let mut candidates: Vec<&Neighbourhood> = hoods.iter().filter(|h| h.is_interior(region)).collect();
    if candidates.is_empty() {
        candidates = hoods.iter().collect();
    }
    let mut degrees: Vec<usize> = candidates.iter().map(|h| h.neighbours.len()).collect();
    degrees.sort_unstable();
    let degree = degrees[degrees.len() / 2];
    let areas: Vec<f64> = candidates.iter().map(|h| h.area()).collect();
    let median_area = median(&areas);
    candidates
        .into_iter()
        .filter(|h| h.neighbours.len() == degree)
        .min_by(|a, b| {
            let (da, db) = ((a.area() - median_area).abs(), (b.area() - median_area).abs());
            da.total_cmp(&db)
        })
        .expect("the median degree belongs to a candidate")
}

/// The median of `values` (the mean of the two middle ones for an even count; NaN when empty).
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_unstable_by(f64::total_cmp);
    let mid = v.len() / 2;
    if v.len() % 2 == 1 {
        v[mid]
    } else {
        0.5 * (v[mid - 1] + v[mid])
    }
}

/// The relative error ([`CellMoments::relative_error`]) of `method` on `cell` about `origin`,
/// against the reference integrals of level [`REFERENCE_LEVEL`] and order [`REFERENCE_ORDER`].
/// Slow (the reference takes a fraction of a second per cell).
pub fn relative_error(
    basis: &GaussianBasis,
    method: IntegrationMethod,
    cell: &[Point],
    origin: Point,
) -> f64 {
    let mut moments = CellMoments::zeros(basis.len());
    Integrator::new(method, basis).integrate(basis, cell, origin, &mut moments);
    let truth = reference::moments(basis, cell, origin, REFERENCE_LEVEL, REFERENCE_ORDER);
    moments.relative_error(&truth)
}

/// A short name of an integration method for benchmark ids: `exact`, or `gridN` for an N x N grid.
pub fn method_label(method: IntegrationMethod) -> String {
    match method {
        IntegrationMethod::Exact => "exact".to_string(),
        IntegrationMethod::Grid { points_per_side } => format!("grid{points_per_side}"),
    }
}

/// Whether this benchmark binary was started by `cargo bench` (criterion's `--bench` flag) rather
/// than in test mode (`cargo test --benches`), where slow one-off reports are skipped.
pub fn is_bench_run() -> bool {
    std::env::args().any(|a| a == "--bench")
}
