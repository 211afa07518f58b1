//! The timing cases: lateness of periodic wake-ups against their absolute deadlines, and the age
//! of the neighbour data a robot loop uses.
//!
//! At each rate, three loops run at the same time under the same load:
//! - `covey`: a robot loop in its own process (`bench-peer`, [`crate::peer::LoopSpec`]) built on
//!   covey's layers: `Periodic` (clock_nanosleep, TIMER_ABSTIME), drain its 6 neighbours'
//!   subscriptions with the receiver's checks, publish its own state. Under load its neighbours are
//!   robots of the load swarm (it joins the load's run prefix with an id past the swarm's); idle,
//!   another process publishes 6 neighbours at 50 Hz.
//! - `bare-thread`: a thread of the bench process that only sleeps to absolute deadlines.
//! - `cyclictest` (1 kHz, when installed): rt-tests' own measurement, as a cross-check.
//!
//! Lateness is recorded with coordinated-omission correction (a wake-up late by L with period T
//! also counts L - T, L - 2T, ... for the wake-ups it delayed), and whole periods that passed are
//! skipped, as the robots do.

use crate::children::Peer;
use crate::env::{Env, FIFO_LEVEL};
use crate::error::BenchError;
use crate::peer::{LoopSpec, PeerReport, PeerSpec, Role};
use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::counters::NanosHistogram;
use covey_node::rt::{self, Priority, RtApplied};
use covey_node::spec::Period;
use covey_node::transport::RunPrefix;
use std::process::Command;
use std::time::Duration;

/// Neighbours of the measuring robot loop (a typical Delaunay degree).
pub const NEIGHBOURS: u32 = 6;

/// Where the robot loop runs.
#[derive(Clone, Debug)]
pub struct Swarm {
    /// The run prefix: the load's, or one of the bench's own when idle.
    pub prefix: RunPrefix,
    /// The load's robot count (0: idle).
    pub robots: usize,
    /// The load's loop rate (idle: the rate the hosted neighbours publish at).
    pub rate_hz: f64,
}

/// One loop's results.
#[derive(Debug, Default)]
pub struct LoopResult {
    pub lateness: NanosHistogram,
    pub data_age: NanosHistogram,
    pub settings: Option<RtApplied>,
}

/// The results at one rate.
#[derive(Debug, Default)]
pub struct RateResult {
    pub rate_hz: f64,
    pub covey: LoopResult,
    pub bare: LoopResult,
}

/// Runs the covey robot loop and the bare thread at every rate in `rates`, all at once, for
/// `seconds`.
///
/// # Errors
/// A rate is not a loop rate, a robot loop failed, or the run was interrupted.
pub fn periodic(
    env: &Env,
    swarm: &Swarm,
    rates: &[f64],
    seconds: f64,
) -> Result<Vec<RateResult>, BenchError> {
    let periods = rates.iter().map(|&rate| Period::from_hz(rate)).collect::<Result<Vec<_>, _>>()?;
    // Idle: the neighbours are robots 0..6 of the bench's own prefix, published by a process of
    // their own at the load rate.
    let mut hosts = Vec::new();
    if swarm.robots == 0 {
        let spec = PeerSpec {
            role: Role::Neighbours { ids: (0..NEIGHBOURS).collect(), robots: 16, rate_hz: swarm.rate_hz },
            prefix: swarm.prefix.as_str().to_string(),
            sock_dir: env.sock_dir.clone(),
            rt: Default::default(),
        };
        let mut p = Peer::spawn(&env.exe, "idle neighbours", &spec)?;
        p.ready(Duration::from_secs(30))?;
        hosts.push(p);
    }
    let mut peers = Vec::new();
    for (k, &rate) in rates.iter().enumerate() {
        let first = swarm.robots as u32;
        let spec = PeerSpec {
            role: Role::RobotLoop(LoopSpec {
                rate_hz: rate,
                duration_s: seconds,
                own: first + NEIGHBOURS + k as u32 + 1,
                neighbours: (0..NEIGHBOURS).collect(),
                robots: if swarm.robots == 0 { 16 } else { swarm.robots },
            }),
            prefix: swarm.prefix.as_str().to_string(),
            sock_dir: env.sock_dir.clone(),
            rt: env.periodic(),
        };
        peers.push(Peer::spawn(&env.exe, &format!("robot loop at {rate} Hz"), &spec)?);
    }
    for p in &mut peers {
        p.ready(Duration::from_secs(30))?;
    }
    let bare: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> =
            periods.iter().map(|&period| s.spawn(move || bare_thread(env, period, seconds))).collect();
        handles.into_iter().map(|h| h.join().unwrap_or_default()).collect()
    });
    env.check()?;
    let mut out = Vec::new();
    for ((peer, rate), bare) in peers.into_iter().zip(rates).zip(bare) {
        let report: PeerReport = peer.finish(Duration::from_secs(10 + seconds as u64))?;
        out.push(RateResult {
            rate_hz: *rate,
            covey: LoopResult {
                lateness: NanosHistogram::from_counts(&report.lateness),
                data_age: NanosHistogram::from_counts(&report.data_age),
                settings: report.rt,
            },
            bare,
        });
    }
    for h in hosts {
        h.finish(Duration::from_secs(10))?;
    }
    Ok(out)
}

/// A thread that sleeps to absolute deadlines every `period` for `seconds` and records how late
/// it woke (the operating system's floor).
fn bare_thread(env: &Env, period: Period, seconds: f64) -> LoopResult {
    let clock = Periodic { start_ns: monotonic_ns() + 20_000_000, period_ns: period.ns() };
    bare_thread_on(env, clock, clock.start_ns + (seconds * 1e9) as u64)
}

/// The bare thread on a given schedule until `end_ns`, with `env.periodic()`'s real-time
/// settings applied to the calling thread first; it starts at the first deadline at least 1 ms
/// after that (locking memory may take a while). Run it on a thread of its own, beside what it is
/// the floor of (`covey demo` runs it beside its realtime swarm, in a phase no robot uses).
pub fn bare_thread_on(env: &Env, clock: Periodic, end_ns: u64) -> LoopResult {
    let applied = rt::apply(&env.periodic());
    let period = clock.period_ns;
    let mut lateness = NanosHistogram::default();
    let mut tick = (monotonic_ns() + 1_000_000).saturating_sub(clock.start_ns).div_ceil(period);
    while !env.stopped() && clock.deadline(tick) < end_ns {
        let late = clock.wait(tick);
        lateness.record_correct(late, period);
        tick += late / period + 1;
    }
    LoopResult { lateness, data_age: NanosHistogram::default(), settings: Some(applied) }
}

/// Whether `cyclictest` is on PATH.
pub fn cyclictest_available() -> bool {
    Command::new("cyclictest").arg("--help").output().is_ok()
}

/// cyclictest's figures at `interval_us` for `loops` wake-ups, its histogram turned into ours
/// (1 us buckets; overflows past 20 ms are counted at its reported maximum).
///
/// # Errors
/// It could not be started or its output is not understood.
pub fn cyclictest(
    env: &Env,
    interval_us: u64,
    loops: u64,
) -> Result<(NanosHistogram, Vec<String>), BenchError> {
    let mut args =
        vec!["-q".to_string(), "-i".into(), interval_us.to_string(), "-l".into(), loops.to_string()];
    args.extend(["-h".into(), "20000".into()]);
    if let Priority::Fifo(level) = env.periodic().priority {
        args.extend(["-m".into(), "-p".into(), level.max(FIFO_LEVEL).to_string()]);
    }
    let out = Command::new("cyclictest")
        .args(&args)
        .output()
        .map_err(|source| BenchError::Spawn { what: "cyclictest".into(), source })?;
    let text = String::from_utf8_lossy(&out.stdout);
    let hist = parse_cyclictest(&text).ok_or_else(|| BenchError::Peer {
        what: "cyclictest".into(),
        detail: format!(
            "its output has no histogram (exit {}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ),
    })?;
    Ok((hist, args))
}

/// Parses cyclictest's `-h` histogram output.
pub fn parse_cyclictest(text: &str) -> Option<NanosHistogram> {
    let mut hist = NanosHistogram::default();
    let mut seen = false;
    let (mut overflows, mut max_us) = (0u64, 0u64);
    for line in text.lines() {
        if let Some(v) = line.strip_prefix("# Max Latencies:") {
            max_us = v.split_whitespace().filter_map(|x| x.parse::<u64>().ok()).max().unwrap_or(0);
        } else if let Some(v) = line.strip_prefix("# Histogram Overflows:") {
            overflows = v.split_whitespace().filter_map(|x| x.parse::<u64>().ok()).sum();
        } else if !line.starts_with('#') {
            let mut f = line.split_whitespace();
            let (Some(us), Some(n)) = (f.next(), f.next()) else { continue };
            let (Ok(us), Ok(n)) = (us.parse::<u64>(), n.parse::<u64>()) else { continue };
            seen = true;
            hist.record_n(us * 1000, n);
        }
    }
    hist.record_n(max_us * 1000, overflows);
    seen.then_some(hist)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_histograms_parse() {
        let text = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000000 000000\n000001 000003\n000002 000001\n\
                    # Total: 000000004\n# Min Latencies: 00001\n# Avg Latencies: 00001\n# Max Latencies: 00900\n\
                    # Histogram Overflows: 00002\n";
        let h = parse_cyclictest(text).expect("a histogram");
        assert_eq!(h.len(), 6);
        assert_eq!(h.summary().max_ns / 1000, 900);
        assert!(parse_cyclictest("nothing here").is_none());
    }
}
