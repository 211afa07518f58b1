//! A cell's CPU: /proc read twice inside the run (schedstat of every thread, stat's user/system
//! split, context switches, private memory), and what that costs per robot tick due.

use covey_node::heartbeat::{beat_path, Heartbeat};
use covey_node::procfs;
use covey_runtime::swarm::running::Swarm;
use covey_runtime::swarm::supervisor::{Observer, SupervisorEvent};
use serde::Serialize;

/// CPU of the swarm's processes, per robot tick due in the window, in microseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CpuPerTick {
    /// The /proc window: seconds, and the robot ticks due in it (robots x rate x seconds).
    pub window_s: f64,
    pub robot_ticks: f64,
    /// Everything: time on a CPU (schedstat) of every robot, the oracle and discovery.
    pub total_us: f64,
    /// The robots' time, split into user and system by the ratio of their stat clock ticks.
    pub robots_user_us: f64,
    pub robots_system_us: f64,
    /// Of the robots' time, their control loops' (the main thread; the rest is the record
    /// writer and the subscription opener).
    pub robots_loop_us: f64,
    /// Time the robots were runnable but waited for a CPU (schedstat), per tick.
    pub robots_run_queue_us: f64,
    pub oracle_us: f64,
    pub discovery_us: f64,
    /// Cores the whole swarm kept busy over the window (CPU seconds / wall seconds).
    pub cores_busy: f64,
    /// Cores the oracle and discovery each kept busy (1.0: one core, saturated).
    pub oracle_cores: f64,
    pub discovery_cores: f64,
    /// The robots' control loops' context switches per tick (main thread): voluntary (sleeping
    /// for the deadline, a lock) and involuntary (preempted).
    pub robot_voluntary_switches: f64,
    pub robot_involuntary_switches: f64,
}

/// One process at one instant: its CPU ticks and context switches.
#[derive(Clone, Debug)]
struct ProcSample {
    role: &'static str,
    /// User and system CPU time, clock ticks (stat: coarse, for the split only).
    user: u64,
    system: u64,
    /// Time on a CPU and time runnable waiting for one, ns (schedstat, every thread).
    run_ns: u64,
    wait_ns: u64,
    /// Time on a CPU of the main thread alone (a robot's control loop), ns.
    main_run_ns: u64,
    voluntary: u64,
    involuntary: u64,
    private_kb: u64,
}

#[derive(Clone, Debug)]
pub(super) struct Snapshot {
    at_ns: u64,
    procs: Vec<Option<ProcSample>>,
    /// The robots' heartbeats, by robot id.
    pub(super) beats: Vec<(u32, Heartbeat)>,
}

fn snapshot(swarm: &Swarm, at_ns: u64, memory: bool) -> Snapshot {
    let procs = swarm
        .procs
        .all
        .iter()
        .map(|p| {
            let pid = p.pid();
            let stat = procfs::stat(pid)?;
            let status = procfs::status(pid)?;
            let sched = procfs::schedstat_all_threads(pid)?;
            let main = procfs::schedstat(pid)?;
            let role = if p.name == "oracle" {
                "oracle"
            } else if p.name == "discovery" {
                "discovery"
            } else {
                "robot"
            };
            Some(ProcSample {
                role,
                user: stat.utime,
                system: stat.stime,
                run_ns: sched.run_ns,
                wait_ns: sched.wait_ns,
                main_run_ns: main.run_ns,
                voluntary: status.count("voluntary_ctxt_switches").unwrap_or(0),
                involuntary: status.count("nonvoluntary_ctxt_switches").unwrap_or(0),
                private_kb: if memory { procfs::statm(pid).map_or(0, |m| m.private_kb()) } else { 0 },
            })
        })
        .collect();
    let beats = swarm
        .procs
        .all
        .iter()
        .filter_map(|p| Some((p.robot_id()?, Heartbeat::read(&beat_path(&swarm.spec.dir, &p.name))?)))
        .collect();
    Snapshot { at_ns, procs, beats }
}

/// After discovery's first beat that counts a graph, the window starts this much later: its
/// first graph comes after it gathered for 2 s at least, and the moves that graph starts open
/// about two subscriptions per robot within about 1.5 s (500 robots at 20 Hz, measured), a storm
/// of late ticks that is the start-up's, not the steady swarm's. The beat (once a second) comes
/// up to a second after the graph.
pub(super) const AFTER_FIRST_GRAPH_NS: u64 = 2_000_000_000;

/// Reads /proc twice: once the swarm is past its start-up (`from_ns` after the common start and
/// [`AFTER_FIRST_GRAPH_NS`] after discovery's first beat that counts a graph, but no later than
/// halfway to `to_ns`), once at `to_ns` before the planned end (while every process still runs);
/// nothing in between, so that the reading itself (two files per process) takes no CPU from the
/// swarm during the window.
pub(super) struct CpuWindow {
    pub(super) from_ns: u64,
    pub(super) to_ns: u64,
    /// When a discovery beat that counts a graph was first seen.
    pub(super) graph_seen_ns: Option<u64>,
    pub(super) first: Option<Snapshot>,
    pub(super) last: Option<Snapshot>,
}

impl CpuWindow {
    pub(super) fn new(from_ns: u64, to_ns: u64) -> Self {
        CpuWindow { from_ns, to_ns, graph_seen_ns: None, first: None, last: None }
    }

    /// Whether the first reading is due at `now_ns`.
    pub(super) fn starts_at(&self, now_ns: u64) -> bool {
        let latest = self.from_ns + self.to_ns.saturating_sub(self.from_ns) / 2;
        let settled = self.graph_seen_ns.is_some_and(|g| now_ns >= g + AFTER_FIRST_GRAPH_NS);
        now_ns >= self.from_ns && (settled || now_ns >= latest) && now_ns < self.to_ns
    }
}

impl Observer for CpuWindow {
    fn observe(&mut self, swarm: &Swarm, _: &[SupervisorEvent], now_ns: u64) {
        if self.graph_seen_ns.is_none() {
            let beat = Heartbeat::read(&beat_path(&swarm.spec.dir, "discovery"));
            if beat.is_some_and(|b| b.steps > 0) {
                self.graph_seen_ns = Some(now_ns);
            }
        }
        if self.first.is_none() && self.starts_at(now_ns) {
            self.first = Some(snapshot(swarm, now_ns, false));
        } else if self.first.is_some()
            && self.last.is_none()
            && now_ns >= self.to_ns
            && now_ns < swarm.end_ns()
        {
            self.last = Some(snapshot(swarm, now_ns, true));
        }
    }
}

impl CpuWindow {
    /// CPU per robot tick, and each robot's private memory at the end, from the two readings
    /// (processes missing from either, restarted or gone, are left out).
    pub(super) fn per_tick(&self, robots: usize, rate_hz: f64) -> Option<(CpuPerTick, Vec<u64>)> {
        let (a, b) = (self.first.as_ref()?, self.last.as_ref()?);
        let window_s = (b.at_ns - a.at_ns) as f64 / 1e9;
        let ticks = robots as f64 * rate_hz * window_s;
        if ticks <= 0.0 {
            return None;
        }
        let mut c = CpuPerTick { window_s, robot_ticks: ticks, ..Default::default() };
        let mut private = Vec::new();
        // ns on a CPU: robots, the oracle, discovery; the robots' run-queue wait; the robots'
        // user and system clock ticks (for the split of their time).
        let (mut run, mut wait, mut user, mut system, mut main) = ([0u64; 3], 0u64, 0u64, 0u64, 0u64);
        for (x, y) in a.procs.iter().zip(&b.procs) {
            let (Some(x), Some(y)) = (x, y) else { continue };
            let d = y.run_ns.saturating_sub(x.run_ns);
            match y.role {
                "oracle" => run[1] += d,
                "discovery" => run[2] += d,
                _ => {
                    run[0] += d;
                    main += y.main_run_ns.saturating_sub(x.main_run_ns);
                    wait += y.wait_ns.saturating_sub(x.wait_ns);
                    user += y.user.saturating_sub(x.user);
                    system += y.system.saturating_sub(x.system);
                    c.robot_voluntary_switches += y.voluntary.saturating_sub(x.voluntary) as f64;
                    c.robot_involuntary_switches += y.involuntary.saturating_sub(x.involuntary) as f64;
                    private.push(y.private_kb);
                }
            }
        }
        let per_tick = |ns: u64| ns as f64 / 1e3 / ticks;
        let cores = |ns: u64| ns as f64 / 1e9 / window_s;
        let robots_us = per_tick(run[0]);
        let user_share = if user + system > 0 { user as f64 / (user + system) as f64 } else { 0.0 };
        c.robots_user_us = robots_us * user_share;
        c.robots_system_us = robots_us - c.robots_user_us;
        c.robots_run_queue_us = per_tick(wait);
        c.robots_loop_us = per_tick(main);
        c.oracle_us = per_tick(run[1]);
        c.discovery_us = per_tick(run[2]);
        c.total_us = per_tick(run.iter().sum());
        c.cores_busy = cores(run.iter().sum());
        c.oracle_cores = cores(run[1]);
        c.discovery_cores = cores(run[2]);
        c.robot_voluntary_switches /= ticks;
        c.robot_involuntary_switches /= ticks;
        Some((c, private))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_starts_after_the_first_graph_has_settled_or_halfway_at_the_latest() {
        let s = 1_000_000_000;
        let mut w = CpuWindow::new(2 * s, 19 * s);
        assert!(!w.starts_at(2 * s), "no graph seen yet");
        assert!(w.starts_at(10 * s + 500_000_000), "halfway to the end without a graph");
        w.graph_seen_ns = Some(3 * s);
        assert!(!w.starts_at(3 * s) && !w.starts_at(4 * s));
        assert!(w.starts_at(3 * s + AFTER_FIRST_GRAPH_NS));
        assert!(!w.starts_at(19 * s), "never at or after the end");
        // A graph seen before the first quarter is over: the quarter still counts.
        w.graph_seen_ns = Some(0);
        assert!(!w.starts_at(s) && w.starts_at(2 * s));
    }

    #[test]
    fn cpu_per_tick_is_the_difference_of_two_readings_over_the_ticks_due() {
        let p = |role, user, system, run_ns, wait_ns| {
            Some(ProcSample {
                role,
                user,
                system,
                run_ns,
                wait_ns,
                main_run_ns: run_ns / 2,
                voluntary: run_ns / 1000,
                involuntary: 0,
                private_kb: 900,
            })
        };
        let first = Snapshot {
            at_ns: 1_000_000_000,
            procs: vec![
                p("oracle", 0, 0, 0, 0),
                p("discovery", 0, 0, 0, 0),
                p("robot", 1, 1, 0, 0),
                p("robot", 0, 0, 0, 0),
            ],
            beats: Vec::new(),
        };
        // Two seconds later: 2 robots at 10 Hz are 40 ticks.
        let last = Snapshot {
            at_ns: 3_000_000_000,
            procs: vec![
                p("oracle", 0, 0, 4_000_000, 0),
                p("discovery", 0, 0, 2_000_000, 0),
                p("robot", 4, 2, 3_000_000, 400_000),
                p("robot", 1, 2, 1_000_000, 0),
            ],
            beats: Vec::new(),
        };
        let w = CpuWindow { first: Some(first), last: Some(last), ..CpuWindow::new(0, 0) };
        let (c, private) = w.per_tick(2, 10.0).expect("both readings");
        assert_eq!((c.window_s, c.robot_ticks), (2.0, 40.0));
        assert!((c.total_us - 10_000.0 / 40.0).abs() < 1e-9, "{}", c.total_us);
        assert!((c.oracle_us - 100.0).abs() < 1e-9 && (c.discovery_us - 50.0).abs() < 1e-9);
        // Robots: 4 ms over 40 ticks, user 4 of 7 clock ticks.
        assert!((c.robots_user_us - 100.0 * 4.0 / 7.0).abs() < 1e-9, "{}", c.robots_user_us);
        assert!((c.robots_user_us + c.robots_system_us - 100.0).abs() < 1e-9);
        assert!((c.robots_run_queue_us - 10.0).abs() < 1e-9);
        assert!((c.robots_loop_us - 50.0).abs() < 1e-9, "half of it on the main thread");
        assert!((c.cores_busy - 0.005).abs() < 1e-12 && (c.oracle_cores - 0.002).abs() < 1e-12);
        assert!((c.robot_voluntary_switches - 100.0).abs() < 1e-9);
        assert_eq!(private, [900, 900]);
        let missing = CpuWindow::new(0, 0);
        assert!(missing.per_tick(2, 10.0).is_none());
    }
}
