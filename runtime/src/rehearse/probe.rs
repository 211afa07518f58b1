//! The machine under the rehearsal: a bare periodic thread per robot CPU, at the robots'
//! priority and loop rate, doing nothing but waking up, plus the time the hypervisor took from
//! the CPUs (steal, from /proc/stat). When a robot loop is late, this tells whether the machine
//! stalled every thread at that moment (a VM's vCPU descheduled, say) or only covey's.

use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::counters::{LateWake, NanosHistogram};
use covey_node::procfs;
use covey_node::rt::{self, RtSettings};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// What one probe thread saw.
#[derive(Clone, Debug, Serialize)]
pub struct ProbeThread {
    /// The CPU it was pinned to (`None`: the robots have no affinity, neither has the probe).
    pub cpu: Option<usize>,
    /// The scheduling it ran with, read back (`SCHED_FIFO 20`, ...), and what was refused.
    pub scheduler: String,
    pub refused: Option<String>,
    pub wakes: u64,
    pub lateness_p99_us: f64,
    pub lateness_max_us: f64,
    /// When the latest wake-up happened, seconds after the probe started.
    pub lateness_max_at_s: f64,
    /// Wake-ups later than [`STALL_NS`], in order.
    #[serde(skip)]
    pub stalls: Vec<LateWake>,
    pub stall_count: usize,
}

/// A probe wake-up this late is a stall of the machine worth lining up with the robots'.
pub const STALL_NS: u64 = 1_000_000;
/// The probes wake at least this often, so that a short stall does not fall between two wakes.
const PROBE_MIN_RATE_HZ: f64 = 200.0;
/// Stalls a probe keeps (a machine that stalls more often than this is reported as such).
const STALLS_KEPT: usize = 100_000;

/// What the machine did during the rehearsal.
#[derive(Clone, Debug, Serialize)]
pub struct MachineReport {
    pub probes: Vec<ProbeThread>,
    /// How often each probe woke.
    pub rate_hz: f64,
    /// CPU time the hypervisor gave to others while this machine wanted it, summed over CPUs.
    pub steal_ms: Option<f64>,
    /// CLOCK_MONOTONIC ns when the probes started (to line their stalls up with the robots').
    pub started_ns: u64,
}

/// Probe threads running until [`MachineProbe::stop`].
pub struct MachineProbe {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<ProbeThread>>,
    steal_at_start: Option<u64>,
    started_ns: u64,
    rate_hz: f64,
}

impl MachineProbe {
    /// Starts one probe per CPU of `robots.cpus` (one unpinned probe if it is empty), each at
    /// `robots.priority` (memory locking is the process's business, not asked here), waking at
    /// `rate_hz` or 200 Hz, whichever is more often.
    pub fn start(robots: &RtSettings, rate_hz: f64) -> MachineProbe {
        let stop = Arc::new(AtomicBool::new(false));
        let started_ns = monotonic_ns();
        let rate_hz = rate_hz.max(PROBE_MIN_RATE_HZ);
        let period_ns = covey_node::spec::Period::from_hz(rate_hz).expect("a checked rate").ns();
        let cpus: Vec<Option<usize>> =
            if robots.cpus.is_empty() { vec![None] } else { robots.cpus.iter().copied().map(Some).collect() };
        let threads = cpus
            .into_iter()
            .map(|cpu| {
                let settings = RtSettings {
                    cpus: cpu.into_iter().collect(),
                    priority: robots.priority,
                    lock_memory: false,
                };
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || probe(cpu, &settings, period_ns, started_ns, &stop))
            })
            .collect();
        MachineProbe { stop, threads, steal_at_start: steal_ticks(), started_ns, rate_hz }
    }

    /// Stops the probes and reports.
    pub fn stop(self) -> MachineReport {
        self.stop.store(true, Ordering::Relaxed);
        let probes = self.threads.into_iter().filter_map(|t| t.join().ok()).collect();
        let steal_ms = match (self.steal_at_start, steal_ticks()) {
            (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 * 1e3 / procfs::clock_ticks_per_s()),
            _ => None,
        };
        MachineReport { probes, rate_hz: self.rate_hz, steal_ms, started_ns: self.started_ns }
    }
}

fn probe(
    cpu: Option<usize>,
    settings: &RtSettings,
    period_ns: u64,
    started_ns: u64,
    stop: &AtomicBool,
) -> ProbeThread {
    let applied = rt::apply(settings);
    let refused = (!applied.complete()).then(|| applied.describe());
    let clock = Periodic { start_ns: monotonic_ns(), period_ns };
    let mut lateness = NanosHistogram::default();
    let mut stalls = Vec::with_capacity(1024);
    let (mut worst, mut worst_at) = (0u64, 0u64);
    let mut tick = 1;
    while !stop.load(Ordering::Relaxed) {
        let late = clock.wait(tick);
        lateness.record(late);
        if late > STALL_NS && stalls.len() < STALLS_KEPT {
            stalls.push(LateWake { due_ns: clock.deadline(tick), late_ns: late });
        }
        if late > worst {
            worst = late;
            worst_at = monotonic_ns();
        }
        // Like a robot, a late probe skips the periods that passed rather than replaying them.
        tick += 1 + late / period_ns;
    }
    let summary = lateness.summary();
    ProbeThread {
        cpu,
        scheduler: applied.scheduler,
        refused,
        wakes: summary.count,
        lateness_p99_us: summary.p99_ns as f64 / 1e3,
        lateness_max_us: worst as f64 / 1e3,
        lateness_max_at_s: worst_at.saturating_sub(started_ns) as f64 / 1e9,
        stall_count: stalls.len(),
        stalls,
    }
}

impl MachineReport {
    /// Whether the machine stalled the probes through most of this robot wake-up's lateness:
    /// some probe was itself late over at least half of the span from the robot's deadline to
    /// its wake-up. Such a stall is the machine's (every thread waited), not the robot's.
    pub fn shared(&self, wake: &LateWake) -> bool {
        let (from, to) = (wake.due_ns, wake.woke_ns());
        self.probes.iter().flat_map(|p| &p.stalls).any(|s| {
            let overlap = to.min(s.woke_ns()).saturating_sub(from.max(s.due_ns));
            2 * overlap >= wake.late_ns
        })
    }

    /// Of the robots' latest wake-ups (for each robot, its
    /// [`WORST_WAKES`](covey_node::counters::WORST_WAKES) latest, latest first, and whether it
    /// kept as many as it could), the latest the machine did not share, as an upper bound: a robot whose kept wake-ups were all shared may have had an
    /// unshared one just below the least of them.
    pub fn own_lateness_ns(&self, robots: &[(Vec<LateWake>, bool)]) -> u64 {
        robots
            .iter()
            .map(|(wakes, full)| {
                let own = wakes.iter().filter(|w| !self.shared(w)).map(|w| w.late_ns).max().unwrap_or(0);
                let below = if *full { wakes.last().map_or(0, |w| w.late_ns) } else { 0 };
                own.max(below)
            })
            .max()
            .unwrap_or(0)
    }
}

/// The `steal` column of /proc/stat's `cpu` line (clock ticks, all CPUs).
fn steal_ticks() -> Option<u64> {
    procfs::cpu_times().map(|t| t.steal)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probe_with(stalls: Vec<LateWake>) -> MachineReport {
        let p = ProbeThread {
            cpu: Some(0),
            scheduler: "SCHED_FIFO 20".into(),
            refused: None,
            wakes: 100,
            lateness_p99_us: 1.0,
            lateness_max_us: 1.0,
            lateness_max_at_s: 0.0,
            stall_count: stalls.len(),
            stalls,
        };
        MachineReport { probes: vec![p], rate_hz: 200.0, steal_ms: None, started_ns: 0 }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_robot_stall_inside_a_machine_stall_is_the_machines() {
        // The machine stalled from 100 ms to 180 ms (a probe due at 105 woke at 180).
        let m = probe_with(vec![LateWake { due_ns: 105 * MS, late_ns: 75 * MS }]);
        // A robot due at 110 that woke at 182: shared.
        assert!(m.shared(&LateWake { due_ns: 110 * MS, late_ns: 72 * MS }));
        // A robot late from 170 to 250: mostly after the machine stall, its own.
        assert!(!m.shared(&LateWake { due_ns: 170 * MS, late_ns: 80 * MS }));
        // Another time altogether: its own.
        assert!(!m.shared(&LateWake { due_ns: 900 * MS, late_ns: 30 * MS }));
    }

    #[test]
    fn own_lateness_ignores_shared_stalls_but_bounds_what_was_not_kept() {
        let m = probe_with(vec![LateWake { due_ns: 100 * MS, late_ns: 100 * MS }]);
        let shared = LateWake { due_ns: 101 * MS, late_ns: 98 * MS };
        let own = LateWake { due_ns: 500 * MS, late_ns: 3 * MS };
        assert_eq!(m.own_lateness_ns(&[(vec![shared, own], false)]), 3 * MS);
        // Every kept wake-up shared and the list full: the least kept bounds the rest.
        assert_eq!(m.own_lateness_ns(&[(vec![shared], true)]), 98 * MS);
        assert_eq!(m.own_lateness_ns(&[(vec![shared], false), (vec![own], false)]), 3 * MS);
        assert_eq!(m.own_lateness_ns(&[]), 0);
    }

    #[test]
    fn a_probe_wakes_at_its_rate_and_reports_its_scheduler() {
        let probe = MachineProbe::start(&RtSettings::default(), 200.0);
        std::thread::sleep(std::time::Duration::from_millis(300));
        let report = probe.stop();
        assert_eq!(report.probes.len(), 1);
        let p = &report.probes[0];
        assert!(p.wakes > 0, "{p:?}");
        assert!(p.scheduler.starts_with("SCHED_"), "{p:?}");
        assert!(p.refused.is_none(), "{p:?}");
        assert!(p.lateness_max_us >= p.lateness_p99_us * 0.99, "{p:?}");
        assert!(report.steal_ms.is_none_or(|s| s >= 0.0));
    }
}
