//! Where a realtime robot's tick goes, phase by phase: every robot's `tick_phases` (timed by the
//! robot itself in fixed histograms) pooled into one row per phase for a cell, and the report's
//! table of them.

use covey_node::counters::ProcessCounters;
use serde::Serialize;
use std::fmt::Write as _;

/// One phase of a tick over a cell's robots (wall time, ns).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PhaseShare {
    pub phase: String,
    /// Every robot's time in the phase over every robot's ticks.
    pub mean_ns: f64,
    /// The median robot's p99 and the largest robot's p99 (a robot's p99 is within 9% of the
    /// true value: its histogram has 8 buckets an octave).
    pub p99_median_ns: u64,
    pub p99_max_ns: u64,
}

/// The robots' phases pooled, in the robots' order of phases (the first robot that timed them
/// names them); empty when no robot timed its ticks.
pub fn pool(counters: &[ProcessCounters]) -> Vec<PhaseShare> {
    let robots: Vec<&ProcessCounters> =
        counters.iter().filter(|c| c.role == "robot" && !c.tick_phases.is_empty()).collect();
    let Some(first) = robots.first() else { return Vec::new() };
    first
        .tick_phases
        .iter()
        .map(|p| {
            let of_robots = robots.iter().filter_map(|c| c.tick_phases.iter().find(|q| q.phase == p.phase));
            let (mut total, mut count, mut p99s) = (0u64, 0u64, Vec::new());
            for q in of_robots {
                total += q.total_ns;
                count += q.count;
                p99s.push(q.p99_ns);
            }
            p99s.sort_unstable();
            PhaseShare {
                phase: p.phase.clone(),
                mean_ns: if count == 0 { 0.0 } else { total as f64 / count as f64 },
                p99_median_ns: p99s.get(p99s.len() / 2).copied().unwrap_or(0),
                p99_max_ns: p99s.last().copied().unwrap_or(0),
            }
        })
        .collect()
}

/// The report's section: per cell, each phase's mean microseconds per tick and its share of the
/// tick's work (the phases after the wake-up), then the robots' p99s.
pub fn markdown(cells: &[(usize, f64, &[PhaseShare])]) -> String {
    let mut md = String::from(
        "\n## A robot's tick by phase\n\nWall time per tick, timed by each robot in its loop (one clock read per phase into fixed histograms; nothing allocated), pooled over the robots: the mean over every robot's ticks, its share of the tick's work (every phase but the wake-up, which is the lateness: the kernel's wake-up and the wait for a CPU), and the median and largest robot's p99. Wall time includes time preempted inside a phase.\n\n| robots | rate | phase | mean (us) | share of the work | p99 median / max robot (us) |\n|---:|---:|---|---:|---:|---|\n",
    );
    for (robots, rate, phases) in cells {
        let work: f64 = phases.iter().filter(|p| p.phase != "wake-up").map(|p| p.mean_ns).sum();
        for p in phases.iter() {
            let share = if p.phase == "wake-up" || work <= 0.0 {
                "-".to_string()
            } else {
                format!("{:.1}%", 100.0 * p.mean_ns / work)
            };
            let _ = writeln!(
                md,
                "| {robots} | {rate} | {} | {:.1} | {share} | {:.1} / {:.1} |",
                p.phase,
                p.mean_ns / 1e3,
                p.p99_median_ns as f64 / 1e3,
                p.p99_max_ns as f64 / 1e3
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_node::counters::PhaseTime;

    fn robot(id: u32, phases: &[(&str, u64, u64, u64)]) -> ProcessCounters {
        ProcessCounters {
            tick_phases: phases
                .iter()
                .map(|&(phase, count, total_ns, p99_ns)| PhaseTime {
                    phase: phase.to_string(),
                    count,
                    total_ns,
                    p99_ns,
                    ..Default::default()
                })
                .collect(),
            ..ProcessCounters::new("robot", Some(id))
        }
    }

    #[test]
    fn the_robots_phases_pool_by_name_in_their_order() {
        let counters = [
            robot(0, &[("wake-up", 100, 5_000_000, 90_000), ("controller", 100, 1_000_000, 20_000)]),
            robot(1, &[("wake-up", 300, 3_000_000, 30_000), ("controller", 300, 3_000_000, 12_000)]),
            robot(2, &[]),
            ProcessCounters::new("oracle", None),
        ];
        let p = pool(&counters);
        assert_eq!(p.iter().map(|s| s.phase.as_str()).collect::<Vec<_>>(), ["wake-up", "controller"]);
        assert!((p[0].mean_ns - 8e6 / 400.0).abs() < 1e-9 && (p[1].mean_ns - 1e4).abs() < 1e-9);
        assert_eq!((p[0].p99_median_ns, p[0].p99_max_ns), (90_000, 90_000));
        assert_eq!((p[1].p99_median_ns, p[1].p99_max_ns), (20_000, 20_000));
        assert!(pool(&counters[2..]).is_empty(), "no robot timed its ticks");
        let md = markdown(&[(2, 50.0, &p)]);
        assert!(md.contains("| 2 | 50 | controller | 10.0 | 100.0% | 20.0 / 20.0 |"), "{md}");
        assert!(md.contains("| 2 | 50 | wake-up | 20.0 | - |"), "{md}");
    }
}
