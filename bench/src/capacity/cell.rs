//! One cell of the sweep: a realtime swarm of `robots` at `rate_hz` for a few seconds, launched
//! and supervised in this process through covey-runtime's launcher (as `covey soak` does), its
//! processes' CPU read from /proc over a window inside the run, then its robots' counters and
//! histograms gathered.

use super::cpu::{CpuPerTick, CpuWindow};
use super::grid::{ratio, Judged};
use covey_node::counters::{LoopHistograms, NanosHistogram, ProcessCounters};
use covey_node::heartbeat::Heartbeat;
use covey_node::rt::{Priority, RtSettings};
use covey_node::scenario::{self, Overrides, Scenario};
use covey_node::spec::{Period, RoleSettings};
use covey_node::Mode;
use covey_runtime::swarm::launcher::{self, LaunchSettings, RunOptions};
use covey_runtime::swarm::supervisor::{Supervisor, SupervisorOptions};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How the cells are run.
#[derive(Clone, Debug)]
pub struct CellSettings {
    pub seconds: f64,
    /// SCHED_FIFO for every role (where permitted).
    pub fifo: bool,
    /// mlockall for every role.
    pub lock_memory: bool,
    pub exe: PathBuf,
}

/// The settings asked of every role: SCHED_FIFO at the bench's level (robots, the oracle and
/// discovery alike, so that the robots do not starve what they wait on), locked memory if asked.
pub fn role_settings(s: &CellSettings) -> RoleSettings {
    let one = RtSettings {
        cpus: Vec::new(),
        priority: if s.fifo { Priority::Fifo(crate::env::FIFO_LEVEL) } else { Priority::Inherit },
        lock_memory: s.lock_memory,
    };
    RoleSettings { robot: one.clone(), oracle: one.clone(), discovery: one, ..RoleSettings::default() }
}

/// Everything a cell measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Measured {
    pub connected_s: f64,
    pub robots_reporting: usize,
    pub robot_ticks: u64,
    pub deadline_misses: u64,
    pub miss_ratio: f64,
    pub ticks_skipped: u64,
    /// Every robot's wake-ups pooled (the robots' histograms merged).
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    pub data_age_p50_ns: u64,
    pub data_age_p99_ns: u64,
    pub samples_lost: u64,
    /// Gaps discovery saw in the robots' states (not in the budget: the graph uses the newest).
    pub discovery_samples_lost: u64,
    pub steps: u64,
    pub steps_without_measurement: u64,
    pub unmeasured_ratio: f64,
    pub steps_held: u64,
    /// A tick's work (wake-up to the last send), median over robots of each robot's p50 / p99.
    pub tick_work_p50_ns: u64,
    pub tick_work_p99_ns: u64,
    /// A tick's phases, timed by the robots and pooled over them.
    pub tick_phases: Vec<super::phases::PhaseShare>,
    pub oracle_requests_answered: u64,
    pub cpu: Option<CpuPerTick>,
    /// Peak RSS (VmHWM) per robot, median and largest, kB.
    pub rss_median_kb: u64,
    pub rss_max_kb: u64,
    /// Resident memory not shared (statm resident - shared) per robot near the run's end,
    /// median, kB: what one more robot costs beyond the shared mappings.
    pub private_median_kb: Option<u64>,
    /// Robots whose SCHED_FIFO request took effect, of those reporting.
    pub robots_fifo: usize,
    pub failed_processes: Vec<String>,
    /// The counts after the warm-up, which the verdict judges (the fields above are the whole
    /// run's); `None` if the window's first reading was not taken.
    pub steady: Option<Steady>,
}

impl Measured {
    /// What the budget judges: the steady counts and lateness where they were read, else the
    /// whole run's.
    pub fn judged(&self) -> Judged {
        match &self.steady {
            Some(s) => Judged {
                robot_ticks: s.robot_ticks,
                deadline_misses: s.deadline_misses,
                lateness_p99_ns: s.lateness_p99_ns,
                samples_lost: s.samples_lost,
                steps: s.steps,
                steps_without_measurement: s.steps_without_measurement,
            },
            None => Judged {
                robot_ticks: self.robot_ticks,
                deadline_misses: self.deadline_misses,
                lateness_p99_ns: self.lateness_p99_ns,
                samples_lost: self.samples_lost,
                steps: self.steps,
                steps_without_measurement: self.steps_without_measurement,
            },
        }
    }
}

/// The robots' counts in the steady part of the run: each robot's heartbeat read at the end of
/// the window less its heartbeat read at its start (a beat is a consistent snapshot of the robot
/// at one of its ticks), so that neither the start (the first graph, subscriptions and oracle
/// answers) nor the end (robots that finish first exit, unmap and write their files while the
/// rest still tick: measured, 50-225 ms stalls of the last ticks) is charged to the machine's
/// steady capacity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Steady {
    /// Robots with a heartbeat at both ends of the window (the others count from their start,
    /// or to their end, where a beat is missing).
    pub robots_with_beat: usize,
    pub robot_ticks: u64,
    pub deadline_misses: u64,
    pub miss_ratio: f64,
    pub steps: u64,
    pub steps_without_measurement: u64,
    pub unmeasured_ratio: f64,
    pub samples_lost: u64,
    /// Wake-up lateness p99 over the window: every robot's wake-ups pooled, less each robot's
    /// late wake-ups (of the 16 latest it keeps with their deadlines) that woke outside its
    /// beats; the whole run's where a robot had no beats.
    pub lateness_p99_ns: u64,
    /// How many late wake-ups were left out so.
    pub late_wakes_left_out: u64,
}

/// The window's lateness p99 and how many late wake-ups were left out (see
/// [`Steady::lateness_p99_ns`]). `hists` by robot id.
pub fn steady_lateness(
    counters: &[ProcessCounters],
    hists: &[(u32, LoopHistograms)],
    first: &[(u32, Heartbeat)],
    last: &[(u32, Heartbeat)],
) -> (u64, u64) {
    let (mut pooled, mut out) = (NanosHistogram::default(), NanosHistogram::default());
    for (id, h) in hists {
        pooled.add(&NanosHistogram::from_counts(&h.wake_lateness));
        let beat = |beats: &[(u32, Heartbeat)]| beats.iter().find(|(r, _)| r == id).map(|(_, b)| b.time_ns);
        let (Some(from), Some(to)) = (beat(first), beat(last)) else { continue };
        let Some(c) = counters.iter().find(|c| c.role == "robot" && c.robot == Some(*id)) else { continue };
        for w in c.worst_wakes.iter().filter(|w| w.woke_ns() < from || w.woke_ns() > to) {
            out.record(w.late_ns);
        }
    }
    let mut kept = pooled.hdr().clone();
    if kept.subtract(out.hdr()).is_err() || kept.is_empty() {
        return (pooled.quantile(0.99), 0);
    }
    (kept.value_at_quantile(0.99), out.len())
}

/// [`Steady`] from the robots' beats at the window's start and end (by robot id), a missing end
/// beat read as the robot's final counters and a missing start beat as zero.
pub fn steady(counters: &[ProcessCounters], first: &[(u32, Heartbeat)], last: &[(u32, Heartbeat)]) -> Steady {
    let beat_of = |beats: &[(u32, Heartbeat)], id: Option<u32>| {
        id.and_then(|id| beats.iter().find(|(r, _)| *r == id)).map(|(_, b)| *b)
    };
    let mut s = Steady::default();
    for c in counters.iter().filter(|c| c.role == "robot") {
        let (a, b) = (beat_of(first, c.robot), beat_of(last, c.robot));
        s.robots_with_beat += usize::from(a.is_some() && b.is_some());
        let a = a.unwrap_or_default();
        let b = b.unwrap_or(Heartbeat {
            steps: c.steps,
            ticks_skipped: c.ticks_skipped,
            deadline_misses: c.deadline_misses,
            measurements_missing: c.measurements_missing,
            samples_missed: c.samples_missed,
            ..Default::default()
        });
        s.robot_ticks += (b.steps + b.ticks_skipped).saturating_sub(a.steps + a.ticks_skipped);
        s.deadline_misses += b.deadline_misses.saturating_sub(a.deadline_misses);
        s.steps += b.steps.saturating_sub(a.steps);
        s.steps_without_measurement += b.measurements_missing.saturating_sub(a.measurements_missing);
        s.samples_lost += b.samples_missed.saturating_sub(a.samples_missed);
    }
    s.miss_ratio = ratio(s.deadline_misses, s.robot_ticks);
    s.unmeasured_ratio = ratio(s.steps_without_measurement, s.steps);
    s
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

/// The cell's figures from every process's counters and the robots' histograms (pure: the
/// files are read by the caller).
pub fn summarise(counters: &[ProcessCounters], hists: &[LoopHistograms]) -> Measured {
    let robots: Vec<&ProcessCounters> = counters.iter().filter(|c| c.role == "robot").collect();
    let sum = |f: fn(&ProcessCounters) -> u64| robots.iter().map(|c| f(c)).sum::<u64>();
    let (mut lateness, mut age) = (NanosHistogram::default(), NanosHistogram::default());
    for h in hists {
        lateness.add(&NanosHistogram::from_counts(&h.wake_lateness));
        age.add(&NanosHistogram::from_counts(&h.data_age));
    }
    let steps = sum(|c| c.steps);
    let skipped = sum(|c| c.ticks_skipped);
    let misses = sum(|c| c.deadline_misses);
    let unmeasured = sum(|c| c.measurements_missing);
    let fifo = |c: &&&ProcessCounters| c.rt.as_ref().is_some_and(|rt| rt.scheduler.starts_with("SCHED_FIFO"));
    Measured {
        robots_reporting: robots.len(),
        robot_ticks: steps + skipped,
        deadline_misses: misses,
        miss_ratio: ratio(misses, steps + skipped),
        ticks_skipped: skipped,
        lateness_p50_ns: lateness.quantile(0.5),
        lateness_p99_ns: lateness.quantile(0.99),
        lateness_max_ns: lateness.hdr().max(),
        data_age_p50_ns: age.quantile(0.5),
        data_age_p99_ns: age.quantile(0.99),
        samples_lost: sum(|c| c.samples_missed),
        discovery_samples_lost: counters
            .iter()
            .filter(|c| c.role == "discovery")
            .map(|c| c.samples_missed)
            .sum(),
        steps,
        steps_without_measurement: unmeasured,
        unmeasured_ratio: ratio(unmeasured, steps),
        steps_held: sum(|c| c.steps_held),
        tick_work_p50_ns: median(robots.iter().map(|c| c.tick_work.p50_ns).collect()),
        tick_work_p99_ns: median(robots.iter().map(|c| c.tick_work.p99_ns).collect()),
        tick_phases: super::phases::pool(counters),
        oracle_requests_answered: counters.iter().filter(|c| c.role == "oracle").map(|c| c.steps).sum(),
        rss_median_kb: median(robots.iter().map(|c| c.max_rss_kb).collect()),
        rss_max_kb: robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0),
        robots_fifo: robots.iter().filter(fifo).count(),
        ..Default::default()
    }
}

/// What running one cell gave.
#[derive(Debug)]
pub struct CellRun {
    pub measured: Measured,
    pub interrupted: bool,
    pub wall_s: f64,
    /// The run's folder (summary.json, processes.csv), if kept.
    pub folder: PathBuf,
}

/// Why a cell produced no figures.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    #[error("the swarm did not start: {0}")]
    Launch(String),
    #[error("the run could not be gathered: {0}")]
    Gather(String),
    #[error("interrupted during start-up")]
    Interrupted,
}

/// The paper preset with `robots` robots for `seconds`.
///
/// # Errors
/// The override is invalid (the message is the scenario's).
pub fn scenario_of(robots: usize, seconds: f64) -> Result<Scenario, String> {
    let file = scenario::load_preset(crate::PAPER_PRESET).map_err(|e| e.to_string())?;
    Scenario::new(file, Overrides { robots: Some(robots), duration: Some(seconds), seed: None })
        .map_err(|e| e.to_string())
}

/// Runs one cell into `folder`.
///
/// # Errors
/// The swarm did not start, or its results could not be gathered.
pub fn run(
    s: &CellSettings,
    robots: usize,
    rate_hz: f64,
    folder: &Path,
    label: &str,
) -> Result<CellRun, CellError> {
    let sc = scenario_of(robots, s.seconds).map_err(CellError::Launch)?;
    let rate = Period::from_hz(rate_hz).map_err(|e| CellError::Launch(e.to_string()))?;
    let opts = RunOptions {
        mode: Mode::Realtime,
        rate: Some(rate),
        out: folder.to_path_buf(),
        figures: false,
        quiet: true,
        exe: s.exe.clone(),
        external_robots: Vec::new(),
    };
    let extra = LaunchSettings { settings: role_settings(s), ..Default::default() };
    let mut swarm = launcher::launch(&sc, &opts, &extra).map_err(|e| match e {
        launcher::LaunchError::Interrupted => CellError::Interrupted,
        e => CellError::Launch(e.to_string()),
    })?;
    let connected_s = swarm.connected_s;
    let span = swarm.end_ns() - swarm.start_ns;
    // Leave out the first quarter (up to 2 s, and until the start-up is over: `CpuWindow` starts
    // after the first graph and the subscriptions it brings; the heartbeat read then is at least
    // a second into the run, beats come once a second) and the last tenth (up to 1 s: the second
    // reading must see every process still running, and its beats, up to two seconds old, come
    // before the first robots finish).
    let warm = (span / 4).min(2_000_000_000);
    let tail = (span / 10).min(1_000_000_000);
    let mut window = CpuWindow::new(swarm.start_ns + warm, swarm.end_ns() - tail);
    let sup_opts = SupervisorOptions {
        observe_every: Duration::from_millis(50),
        label: label.to_string(),
        ..Default::default()
    };
    let started = Instant::now();
    let mut supervisor = Supervisor::new(sup_opts, &swarm);
    supervisor.supervise(&mut swarm, &mut window);
    let interrupted = swarm.stopped();
    let wall_s = started.elapsed().as_secs_f64();
    let dir = swarm.spec.dir.clone();
    let outcome = swarm.finish(wall_s, folder, false).map_err(|e| CellError::Gather(e.to_string()))?;
    let hists: Vec<(u32, LoopHistograms)> = (0..robots as u32)
        .filter_map(|i| Some((i, LoopHistograms::load(&LoopHistograms::path(&dir, &format!("robot-{i}")))?)))
        .collect();
    let pooled: Vec<LoopHistograms> = hists.iter().map(|(_, h)| h.clone()).collect();
    let mut measured = summarise(&outcome.counters, &pooled);
    measured.connected_s = connected_s;
    measured.failed_processes = outcome.failed.clone();
    measured.steady = window.first.as_ref().map(|f| {
        let last = window.last.as_ref().map_or(&[][..], |l| &l.beats[..]);
        let mut s = steady(&outcome.counters, &f.beats, last);
        (s.lateness_p99_ns, s.late_wakes_left_out) =
            steady_lateness(&outcome.counters, &hists, &f.beats, last);
        s
    });
    if let Some((cpu, private)) = window.per_tick(robots, rate_hz) {
        measured.cpu = Some(cpu);
        measured.private_median_kb = (!private.is_empty()).then(|| median(private));
    }
    Ok(CellRun { measured, interrupted, wall_s, folder: folder.to_path_buf() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_node::counters::Percentiles;

    fn robot(id: u32, steps: u64, misses: u64, missing: u64, lost: u64, rss: u64) -> ProcessCounters {
        ProcessCounters {
            steps,
            deadline_misses: misses,
            ticks_skipped: misses,
            measurements_missing: missing,
            samples_missed: lost,
            max_rss_kb: rss,
            tick_work: Percentiles { p50_ns: 1000 * u64::from(id + 1), ..Default::default() },
            ..ProcessCounters::new("robot", Some(id))
        }
    }

    #[test]
    fn a_cells_figures_sum_the_robots_and_pool_their_histograms() {
        let counters = [
            robot(0, 1000, 2, 10, 0, 12_000),
            robot(1, 998, 0, 0, 3, 14_000),
            robot(2, 1000, 0, 5, 0, 13_000),
            ProcessCounters { steps: 2990, samples_missed: 7, ..ProcessCounters::new("oracle", None) },
            ProcessCounters { samples_missed: 4, ..ProcessCounters::new("discovery", None) },
        ];
        // Robot 0 woke 99 times 1 ms late and once 50 ms late; robot 1 100 times 2 ms late.
        let hists = [
            LoopHistograms {
                wake_lateness: vec![(1_000_000, 99), (50_000_000, 1)],
                data_age: vec![(10_000_000, 100)],
            },
            LoopHistograms { wake_lateness: vec![(2_000_000, 100)], data_age: vec![(20_000_000, 100)] },
        ];
        let m = summarise(&counters, &hists);
        assert_eq!((m.robots_reporting, m.steps, m.robot_ticks), (3, 2998, 3000));
        assert_eq!((m.deadline_misses, m.ticks_skipped), (2, 2));
        assert!((m.miss_ratio - 2.0 / 3000.0).abs() < 1e-12);
        assert_eq!((m.steps_without_measurement, m.samples_lost, m.discovery_samples_lost), (15, 3, 4));
        assert!((m.unmeasured_ratio - 15.0 / 2998.0).abs() < 1e-12);
        assert_eq!(m.oracle_requests_answered, 2990);
        assert_eq!((m.rss_median_kb, m.rss_max_kb), (13_000, 14_000));
        assert_eq!(m.tick_work_p50_ns, 2000, "the median robot's p50");
        // 200 wake-ups pooled: the p99 is 2 ms (the 198th), the maximum 50 ms.
        let near = |v: u64, want: u64| v.abs_diff(want) <= want / 500;
        assert!(near(m.lateness_p99_ns, 2_000_000), "{}", m.lateness_p99_ns);
        assert!(near(m.lateness_max_ns, 50_000_000), "{}", m.lateness_max_ns);
        assert!(near(m.data_age_p50_ns, 10_000_000) && near(m.data_age_p99_ns, 20_000_000));
        assert_eq!(m.judged().robot_ticks, 3000);
    }

    #[test]
    fn the_steady_counts_leave_out_what_each_robot_counted_before_its_beat() {
        let counters = [robot(0, 1000, 2, 10, 1, 0), robot(1, 1000, 0, 3, 0, 0), robot(2, 500, 0, 1, 0, 0)];
        let beat = |steps, misses, missing, lost| Heartbeat {
            steps,
            deadline_misses: misses,
            ticks_skipped: misses,
            measurements_missing: missing,
            samples_missed: lost,
            ..Default::default()
        };
        // Robot 2 has no beat: it counts from its start to its end. Robot 1 has no end beat: it
        // counts to its end.
        let first = [(0, beat(200, 2, 9, 1)), (1, beat(100, 0, 1, 0))];
        let s = steady(&counters, &first, &[(0, beat(900, 2, 10, 1))]);
        assert_eq!(s.robots_with_beat, 1);
        assert_eq!((s.robot_ticks, s.steps), (902 - 202 + 900 + 500, 700 + 900 + 500));
        assert_eq!((s.deadline_misses, s.steps_without_measurement, s.samples_lost), (0, 1 + 2 + 1, 0));
        assert!((s.unmeasured_ratio - 4.0 / 2100.0).abs() < 1e-12 && s.miss_ratio == 0.0);
        // Without end beats, every robot counts to its end.
        let to_end = steady(&counters, &first, &[]);
        assert_eq!((to_end.robot_ticks, to_end.deadline_misses), (1002 - 202 + 900 + 500, 0));
        let s = Steady { lateness_p99_ns: 7, ..s };
        let m = Measured { steady: Some(s), deadline_misses: 2, lateness_p99_ns: 9, ..Default::default() };
        assert_eq!((m.judged().deadline_misses, m.judged().steps, m.judged().lateness_p99_ns), (0, 2100, 7));
        assert_eq!(Measured { steady: None, deadline_misses: 2, ..m }.judged().deadline_misses, 2);
    }

    #[test]
    fn the_steady_lateness_leaves_out_late_wake_ups_outside_each_robots_beats() {
        use covey_node::counters::LateWake;
        // Robot 0: 99 wake-ups 1 ms late in its window and, after its last beat, one 200 ms late
        // (the end of the run); robot 1: 100 wake-ups 2 ms late, no beats.
        let mut r0 = robot(0, 100, 1, 0, 0, 0);
        r0.worst_wakes = vec![LateWake { due_ns: 9_800_000_000, late_ns: 200_000_000 }];
        let counters = [r0, robot(1, 100, 0, 0, 0, 0)];
        let hists = [
            (0, LoopHistograms { wake_lateness: vec![(1_000_000, 99), (200_000_000, 1)], data_age: vec![] }),
            (1, LoopHistograms { wake_lateness: vec![(2_000_000, 100)], data_age: vec![] }),
        ];
        let at = |t| Heartbeat { time_ns: t, ..Default::default() };
        let (p99, out) =
            steady_lateness(&counters, &hists, &[(0, at(1_000_000_000))], &[(0, at(9_000_000_000))]);
        assert_eq!(out, 1);
        assert!(p99.abs_diff(2_000_000) <= 4_000, "{p99}");
        // Without beats nothing is left out and the p99 is the whole run's.
        let (whole, none) = steady_lateness(&counters, &hists, &[], &[]);
        assert_eq!(none, 0);
        assert!(whole >= 2_000_000, "{whole}");
    }
}
