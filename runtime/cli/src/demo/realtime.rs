//! The demo's realtime phase: the same swarm on absolute deadlines with real-time settings where
//! permitted, the bench's bare periodic thread beside it (the machine's floor), then a short
//! ping-pong of covey's state sample against bare iceoryx2.

use covey_bench::case::{Transport, WakeMode};
use covey_bench::env::{Env, FIFO_LEVEL};
use covey_bench::jitter::{self, LoopResult};
use covey_bench::latency::{self, PingPong, PingPongBudget};
use covey_core::{NeighbourGraph, Point};
use covey_node::clock::Periodic;
use covey_node::counters::{LoopHistograms, NanosHistogram};
use covey_node::rt::{Priority, RtApplied, RtSettings};
use covey_node::scenario::Scenario;
use covey_node::spec::{Period, RoleSettings};
use covey_node::Mode;
use covey_runtime::swarm::gather::RunOutcome;
use covey_runtime::swarm::launcher::{self, LaunchSettings, RunOptions};
use covey_runtime::swarm::supervisor::{Supervisor, SupervisorOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// The loop rate of the realtime phase: one step of the presets' dt of 0.01 s per period.
pub const RATE_HZ: f64 = 100.0;

/// Each ping-pong: this many round trips or this long, whichever ends first, after a warm-up.
const PING_BUDGET: PingPongBudget = PingPongBudget { samples: 50_000, max_seconds: 1.0, warmup: 500 };

/// One ping-pong case of the phase.
#[derive(Debug)]
pub struct Latency {
    pub transport: Transport,
    pub wake: WakeMode,
    pub result: PingPong,
}

/// What the realtime phase measured.
#[derive(Debug)]
pub struct Realtime {
    pub outcome: RunOutcome,
    pub rate: Period,
    /// The settings asked for, per role (the floor thread asks for the robots').
    pub requested: RoleSettings,
    /// The robots' wake-up lateness, merged over robots and corrected for coordinated omission
    /// as the floor's is.
    pub lateness: NanosHistogram,
    /// The floor threads' wake-up lateness, merged.
    pub floor: NanosHistogram,
    /// What took effect in each floor thread.
    pub floor_settings: Vec<RtApplied>,
    /// The age of the neighbour data the robots' steps used, merged over robots.
    pub data_age: NanosHistogram,
    /// The age that data would have if every robot woke on time and messaging took no time.
    pub schedule_age: NanosHistogram,
    /// Robots whose histograms are missing (they did not finish).
    pub missing: Vec<u32>,
    pub latency: Vec<Latency>,
    /// Cases that could not be measured, each with why.
    pub failures: Vec<String>,
    /// The bench's description of the machine (CPUs, kernel, load, RT budget), at the start.
    pub machine: covey_bench::schema::Machine,
}

/// SCHED_FIFO at the bench's level with locked memory, any CPU: what the floor thread gets.
fn periodic_settings() -> RtSettings {
    RtSettings { cpus: Vec::new(), priority: Priority::Fifo(FIFO_LEVEL), lock_memory: true }
}

/// Measures the realtime phase: `scenario` in realtime into `out` with the floor beside it, then
/// the ping-pongs.
///
/// # Errors
/// The swarm could not be started or gathered, or the run was interrupted.
pub fn measure(
    scenario: &Scenario,
    out: &Path,
    exe: &Path,
    quiet: bool,
    before_latency: &dyn Fn(),
) -> Result<Realtime, String> {
    let machine = covey_bench::schema::Machine::now();
    // Every role at the floor's priority: the robots are compared with a thread scheduled
    // exactly as they are, and the oracle and discovery they wait on are not starved by them.
    let requested = RoleSettings {
        robot: periodic_settings(),
        oracle: periodic_settings(),
        discovery: periodic_settings(),
        ..RoleSettings::default()
    };
    let rate = Period::from_hz(RATE_HZ).map_err(|e| e.to_string())?;
    let opts = RunOptions {
        mode: Mode::Realtime,
        rate: Some(rate),
        out: out.to_path_buf(),
        figures: false,
        quiet,
        exe: exe.to_path_buf(),
        external_robots: Vec::new(),
    };
    let launch = LaunchSettings { settings: requested.clone(), ..Default::default() };
    let mut swarm = launcher::launch(scenario, &opts, &launch).map_err(|e| e.to_string())?;
    let dir = swarm.spec.dir.clone();
    let env = Env::new(exe.to_path_buf(), true, Arc::clone(&swarm.stop)).map_err(|e| e.to_string())?;
    let started = Instant::now();
    // The floor: one bare thread per robot, each half a slot after its robot (robot i wakes at
    // the instant `covey_robot::tick_phase_ns` gives it, which it may share with others; the
    // floor's thread half-way to the next instant), so it has as many wake-ups as the robots,
    // sharing instants as they do, each in a phase no robot uses, never queued behind a robot.
    let period_ns = rate.ns();
    let n = scenario.robots().max(1) as u64;
    let half_gap = period_ns / (2 * covey_robot::tick_instants(period_ns, n));
    let clocks: Vec<Periodic> = (0..n)
        .map(|i| Periodic {
            start_ns: swarm.start_ns + covey_robot::tick_phase_ns(period_ns, i as u32, n) + half_gap,
            period_ns,
        })
        .collect();
    let end_ns = swarm.end_ns();
    let sup_opts = SupervisorOptions { label: "covey demo, realtime".into(), ..Default::default() };
    let mut supervisor = Supervisor::new(sup_opts, &swarm);
    let floors: Vec<LoopResult> = std::thread::scope(|s| {
        let env = &env;
        let threads: Vec<_> =
            clocks.iter().map(|&clock| s.spawn(move || jitter::bare_thread_on(env, clock, end_ns))).collect();
        supervisor.supervise(&mut swarm, &mut ());
        threads.into_iter().map(|t| t.join().unwrap_or_default()).collect()
    });
    let mut floor = NanosHistogram::default();
    for f in &floors {
        floor.add(&f.lateness);
    }
    let floor_settings = floors.into_iter().filter_map(|f| f.settings).collect();
    let outcome = swarm.finish(started.elapsed().as_secs_f64(), out, false).map_err(|e| e.to_string())?;
    if outcome.facts.interrupted {
        return Err("the realtime run was interrupted; its outputs hold what was recorded".into());
    }
    let (lateness, data_age, missing) = merge_robots(&dir, scenario.robots(), period_ns);
    let schedule_age = schedule_age(&outcome.report.paths, period_ns);

    before_latency();
    let (mut latency, mut failures) = (Vec::new(), Vec::new());
    for wake in [WakeMode::Poll, WakeMode::Event] {
        for transport in [Transport::Covey, Transport::Iceoryx2Raw] {
            match latency::ping_pong(&env, transport, wake, PING_BUDGET) {
                Ok(result) => latency.push(Latency { transport, wake, result }),
                Err(covey_bench::error::BenchError::Interrupted) => {
                    return Err("interrupted during the latency measurement".into())
                }
                Err(e) => {
                    failures.push(format!("ping-pong over {} ({}): {e}", transport.label(), wake.label()))
                }
            }
        }
    }
    env.cleanup();
    Ok(Realtime {
        outcome,
        rate,
        requested,
        lateness,
        floor,
        floor_settings,
        data_age,
        schedule_age,
        missing,
        latency,
        failures,
        machine,
    })
}

/// The robots' histograms merged: lateness (corrected for coordinated omission: a wake-up late
/// by more than a period also counts the wake-ups it delayed, as the floor's does) and data age.
fn merge_robots(dir: &Path, robots: usize, period_ns: u64) -> (NanosHistogram, NanosHistogram, Vec<u32>) {
    let (mut lateness, mut age, mut missing) =
        (NanosHistogram::default(), NanosHistogram::default(), Vec::new());
    for id in 0..robots as u32 {
        let path: PathBuf = LoopHistograms::path(dir, &format!("robot-{id}"));
        let Some(h) = LoopHistograms::load(&path) else {
            missing.push(id);
            continue;
        };
        for &(ns, n) in &h.wake_lateness {
            if ns > period_ns {
                (0..n).for_each(|_| lateness.record_correct(ns, period_ns));
            } else {
                lateness.record_n(ns, n);
            }
        }
        age.add(&NanosHistogram::from_counts(&h.data_age));
    }
    (lateness, age, missing)
}

/// The data age of a perfect schedule: robot i wakes at its phase of the period
/// (`covey_robot::tick_phase_ns`, the robots' phase spread) and reads neighbour j's newest sample
/// published before it woke, each published instantly at its robot's wake-up, so the age is the
/// phase gap (phase_i - phase_j) mod the period, and a whole period for a neighbour that shares
/// robot i's instant (they step together, neither seeing the other's sample of that instant: a
/// gap of 0 would make the floor's median 0 and the ratio meaningless); taken over the Delaunay
/// neighbours of every recorded step of the run.
fn schedule_age(paths: &[Vec<Point>], period_ns: u64) -> NanosHistogram {
    let n = paths.len();
    let phase = |i: usize| covey_robot::tick_phase_ns(period_ns, i as u32, n as u64);
    let steps = paths.iter().map(Vec::len).min().unwrap_or(0);
    let mut hist = NanosHistogram::default();
    let mut positions = Vec::with_capacity(n);
    for k in 0..steps {
        positions.clear();
        positions.extend(paths.iter().map(|p| p[k]));
        let Ok(graph) = NeighbourGraph::delaunay(&positions) else { continue };
        for i in 0..n {
            for &j in graph.neighbours(i) {
                let gap = (phase(i) + period_ns - phase(j as usize)) % period_ns;
                hist.record(if gap == 0 { period_ns } else { gap });
            }
        }
    }
    hist
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_age_is_the_phase_gap() {
        // Three robots in a triangle: everyone neighbours everyone.
        let pts = [Point::new(0.1, 0.1), Point::new(0.9, 0.1), Point::new(0.5, 0.9)];
        let paths: Vec<Vec<Point>> = pts.iter().map(|p| vec![*p, *p]).collect();
        // Below a millisecond a period gives every robot its own instant, 1/3 apart.
        let h = schedule_age(&paths, 900_000);
        // Each of the 6 ordered pairs twice; gaps of 1/3 and 2/3 of the period, equally often.
        assert_eq!(h.len(), 12);
        assert!((h.quantile(0.25) as f64 - 3e5).abs() < 3e5 * 1e-3, "{}", h.quantile(0.25));
        assert!((h.quantile(1.0) as f64 - 6e5).abs() < 6e5 * 1e-3, "{}", h.quantile(1.0));
        // At 2 ms two robots an instant: robots 0 and 2 share one (a whole period: neither sees
        // the other's sample of that instant), robot 1 is half a period from both.
        let h = schedule_age(&paths, 2_000_000);
        assert_eq!(h.len(), 12);
        assert!((h.quantile(0.6) as f64 - 1e6).abs() < 1e6 * 1e-3, "{}", h.quantile(0.6));
        assert!(
            (h.quantile(0.7) as f64 - 2e6).abs() < 2e6 * 1e-3,
            "a third share an instant: {}",
            h.quantile(0.7)
        );
        assert!((h.quantile(1.0) as f64 - 2e6).abs() < 2e6 * 1e-3, "{}", h.quantile(1.0));
    }

    #[test]
    fn merged_lateness_is_corrected_like_the_floor() {
        let dir = std::env::temp_dir().join(format!("covey-demo-merge-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let h =
            LoopHistograms { wake_lateness: vec![(50_000, 9), (25_000_000, 1)], data_age: vec![(1000, 3)] };
        h.save(&LoopHistograms::path(&dir, "robot-0")).unwrap();
        let (late, age, missing) = merge_robots(&dir, 2, 10_000_000);
        // 25 ms late at a 10 ms period also counts the 15 ms wake-up it delayed.
        assert_eq!(late.len(), 11);
        assert_eq!(age.len(), 3);
        assert_eq!(missing, vec![1]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
