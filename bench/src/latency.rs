//! The messaging cases, driven from the bench process (robot 0).
//!
//! - Ping-pong: robot 0 publishes sample i stamped t0; its peer (robot 1, another process) receives
//!   it, notes the one-way time, and answers with sample i stamped t2; robot 0 receives it at t3
//!   and notes the one-way time t3 - t2 and the round trip t3 - t0. The one-way figures of both
//!   directions go into one histogram. The next ping leaves as soon as the pong is in.
//! - Fan-out: robot 0 publishes one sample every millisecond to N receiver processes; the figure
//!   per sample is the latency to the last receiver (the stamp is taken before the first send).
//! - crossbeam: the ping-pong between two threads of this process over two bounded channels.

use crate::case::{Transport, WakeMode};
use crate::children::Peer;
use crate::env::Env;
use crate::error::BenchError;
use crate::payload;
use crate::peer::{PeerSpec, Role};
use crate::transport::{Place, Rx, RxSpec, Tx, TxSpec};
use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::counters::NanosHistogram;
use covey_node::rt::{self, RtApplied};
use covey_wire::RobotStateSample;
use std::time::Duration;

/// How long a sender waits for an answer before counting the sample lost.
const ANSWER_TIMEOUT_NS: u64 = 200_000_000;
const READY_TIMEOUT: Duration = Duration::from_secs(20);
const FINISH_TIMEOUT: Duration = Duration::from_secs(10);

/// A ping-pong's budget: how many round trips, for how long at most, after how many warm-up
/// ones (`settings.ping_pong` of `bench.json`).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct PingPongBudget {
    pub samples: u64,
    pub max_seconds: f64,
    /// Round trips before measuring (connections set up, caches warm).
    pub warmup: u64,
}

/// A ping-pong's results.
#[derive(Debug, Default)]
pub struct PingPong {
    pub oneway: NanosHistogram,
    pub rtt: NanosHistogram,
    pub lost: u64,
    pub settings: Vec<RtApplied>,
}

/// A fan-out's results.
#[derive(Debug, Default)]
pub struct Fanout {
    pub to_last: NanosHistogram,
    /// Samples that some receiver missed.
    pub incomplete: u64,
}

/// Ping-pong over a cross-process `transport`.
///
/// # Errors
/// A port, the peer or the transport failed, or the run was interrupted.
pub fn ping_pong(
    env: &Env,
    transport: Transport,
    wake: WakeMode,
    budget: PingPongBudget,
) -> Result<PingPong, BenchError> {
    let prefix = env.prefix();
    let place = Place { prefix: prefix.clone(), sock_dir: env.sock_dir.clone() };
    let result = std::thread::scope(|s| {
        s.spawn(|| {
            let applied = rt::apply(&env.endpoint(0));
            let mut r = ping_pong_on(env, &place, transport, wake, budget)?;
            r.settings.insert(0, applied);
            Ok(r)
        })
        .join()
        .unwrap_or_else(|_| {
            Err(BenchError::Peer { what: "ping-pong thread".into(), detail: "it panicked".into() })
        })
    });
    env.release(&prefix);
    result
}

fn ping_pong_on(
    env: &Env,
    place: &Place,
    transport: Transport,
    wake: WakeMode,
    budget: PingPongBudget,
) -> Result<PingPong, BenchError> {
    let mut rx = Rx::open(place, &RxSpec { transport, wake, own: 0, from: 1, yield_on_miss: false })?;
    let spec = PeerSpec {
        role: Role::Pong { transport, wake, main_port: rx.addr() },
        prefix: place.prefix.as_str().to_string(),
        sock_dir: place.sock_dir.clone(),
        rt: env.endpoint(1),
    };
    let mut peer = Peer::spawn(&env.exe, &format!("{} pong peer", transport.label()), &spec)?;
    let port = peer.ready(READY_TIMEOUT)?;
    let mut tx = Tx::open(place, &TxSpec { transport, wake, own: 0, receivers: &[(1, port)] })?;
    let mut out = PingPong::default();
    let mut seq = 0u64;
    // Warm-up: until `warmup` round trips succeeded (the first samples may find no connection).
    let warm_deadline = monotonic_ns() + 10_000_000_000;
    let mut warm = 0;
    while warm < budget.warmup && monotonic_ns() < warm_deadline {
        env.check()?;
        tx.send(seq)?;
        if answer(&mut rx, seq, monotonic_ns() + 20_000_000)?.is_some() {
            warm += 1;
        }
        seq += 1;
    }
    // A loaded machine may not finish the warm-up in time; one round trip proves the connection.
    if warm == 0 {
        return Err(BenchError::Peer {
            what: format!("{} pong peer", transport.label()),
            detail: "no warm-up round trip came back in 10 s".into(),
        });
    }
    let end = monotonic_ns() + (budget.max_seconds * 1e9) as u64;
    for _ in 0..budget.samples {
        if monotonic_ns() >= end || env.stopped() {
            break;
        }
        let t0 = tx.send(seq)?;
        match answer(&mut rx, seq, t0 + ANSWER_TIMEOUT_NS)? {
            Some((t3, pong)) => {
                out.rtt.record(t3 - t0);
                out.oneway.record(t3.saturating_sub(pong.publish_time_ns));
            }
            None => out.lost += 1,
        }
        seq += 1;
    }
    env.check()?;
    let report = peer.finish(FINISH_TIMEOUT)?;
    out.oneway.add(&NanosHistogram::from_counts(&report.oneway));
    out.settings.extend(report.rt);
    Ok(out)
}

/// The answer to `seq` and when it arrived; older answers are skipped.
fn answer(rx: &mut Rx, seq: u64, deadline: u64) -> Result<Option<(u64, RobotStateSample)>, BenchError> {
    loop {
        match rx.recv_until(deadline)? {
            Some(s) if s.sequence == seq => return Ok(Some((monotonic_ns(), s))),
            Some(_) => continue,
            None => return Ok(None),
        }
    }
}

/// One publish of robot 0 reaching `receivers` processes, one every `interval_ns`.
///
/// # Errors
/// A port, a receiver or the transport failed, or the run was interrupted.
pub fn fanout(
    env: &Env,
    transport: Transport,
    wake: WakeMode,
    receivers: u32,
    samples: u64,
    interval_ns: u64,
) -> Result<Fanout, BenchError> {
    let prefix = env.prefix();
    let place = Place { prefix: prefix.clone(), sock_dir: env.sock_dir.clone() };
    let result = fanout_on(env, &place, transport, wake, receivers, samples, interval_ns);
    env.release(&prefix);
    result
}

fn fanout_on(
    env: &Env,
    place: &Place,
    transport: Transport,
    wake: WakeMode,
    receivers: u32,
    samples: u64,
    interval_ns: u64,
) -> Result<Fanout, BenchError> {
    let mut peers = Vec::new();
    for r in 1..=receivers {
        let spec = PeerSpec {
            role: Role::FanoutRx { transport, wake, robot: r, count: samples },
            prefix: place.prefix.as_str().to_string(),
            sock_dir: place.sock_dir.clone(),
            rt: Default::default(),
        };
        peers.push(Peer::spawn(&env.exe, &format!("{} fan-out receiver {r}", transport.label()), &spec)?);
    }
    let mut addrs = Vec::new();
    for (i, p) in peers.iter_mut().enumerate() {
        addrs.push((i as u32 + 1, p.ready(READY_TIMEOUT)?));
    }
    let mut tx = Tx::open(place, &TxSpec { transport, wake, own: 0, receivers: &addrs })?;
    // Warm-up: 100 ms of samples numbered past the measured ones (the receivers ignore them).
    let warm = Periodic { start_ns: monotonic_ns(), period_ns: 1_000_000 };
    for k in 0..100 {
        warm.wait(k);
        tx.send(samples + k)?;
    }
    let clock = Periodic { start_ns: monotonic_ns() + interval_ns, period_ns: interval_ns };
    for i in 0..samples {
        env.check()?;
        clock.wait(i);
        tx.send(i)?;
    }
    std::thread::sleep(Duration::from_millis(50));
    let mut last = vec![0u64; samples as usize];
    let mut missing = vec![false; samples as usize];
    for p in peers {
        let report = p.finish(FINISH_TIMEOUT)?;
        for (i, &v) in report.per_sequence.iter().enumerate().take(samples as usize) {
            if v == 0 {
                missing[i] = true;
            }
            last[i] = last[i].max(v);
        }
    }
    let mut out = Fanout::default();
    for (v, m) in last.iter().zip(&missing) {
        if *m {
            out.incomplete += 1;
        } else {
            out.to_last.record(*v);
        }
    }
    Ok(out)
}

/// Ping-pong between two threads over crossbeam channels (the in-process floor).
///
/// # Errors
/// The run was interrupted.
pub fn crossbeam(env: &Env, wake: WakeMode, budget: PingPongBudget) -> Result<PingPong, BenchError> {
    use crossbeam_channel::{bounded, TryRecvError};
    let (ping_tx, ping_rx) = bounded::<RobotStateSample>(16);
    let (pong_tx, pong_rx) = bounded::<RobotStateSample>(16);
    let recv = move |rx: &crossbeam_channel::Receiver<RobotStateSample>,
                     deadline: u64|
          -> Option<RobotStateSample> {
        match wake {
            WakeMode::Event => {
                rx.recv_timeout(Duration::from_nanos(deadline.saturating_sub(monotonic_ns()))).ok()
            }
            _ => loop {
                match rx.try_recv() {
                    Ok(s) => return Some(s),
                    Err(TryRecvError::Disconnected) => return None,
                    Err(TryRecvError::Empty) => {
                        std::hint::spin_loop();
                        if monotonic_ns() >= deadline {
                            return None;
                        }
                    }
                }
            },
        }
    };
    let total = budget.samples + budget.warmup;
    let end = monotonic_ns() + (budget.max_seconds * 1e9) as u64;
    std::thread::scope(|s| {
        let echo = s.spawn(|| {
            // The echo owns its ends: when it gives up (a second without a ping), the pinger's
            // next send fails instead of blocking on a full channel for ever.
            let (ping_rx, pong_tx) = (ping_rx, pong_tx);
            let applied = rt::apply(&env.endpoint(1));
            let st = payload::state(1);
            let mut oneway = NanosHistogram::default();
            while let Some(ping) = recv(&ping_rx, monotonic_ns() + 1_000_000_000) {
                let now = monotonic_ns();
                if ping.step >= budget.warmup {
                    oneway.record(now.saturating_sub(ping.publish_time_ns));
                }
                if pong_tx.send(payload::stamped(1, &st, ping.sequence)).is_err() {
                    break;
                }
            }
            (oneway, applied)
        });
        let pinger = s.spawn(|| {
            let applied = rt::apply(&env.endpoint(0));
            let st = payload::state(0);
            let mut out = PingPong { settings: vec![applied], ..Default::default() };
            for seq in 0..total {
                if (seq >= budget.warmup && monotonic_ns() >= end) || env.stopped() {
                    break;
                }
                let ping = payload::stamped(0, &st, seq);
                let t0 = ping.publish_time_ns;
                if ping_tx.send(ping).is_err() {
                    break;
                }
                match recv(&pong_rx, t0 + ANSWER_TIMEOUT_NS) {
                    Some(pong) if seq >= budget.warmup => {
                        let t3 = monotonic_ns();
                        out.rtt.record(t3 - t0);
                        out.oneway.record(t3.saturating_sub(pong.publish_time_ns));
                    }
                    Some(_) => {}
                    None => out.lost += 1,
                }
            }
            drop(ping_tx);
            out
        });
        let mut out = pinger.join().unwrap_or_default();
        let (oneway, echo_applied) = echo.join().unwrap_or_default();
        out.oneway.add(&oneway);
        out.settings.push(echo_applied);
        env.check()?;
        Ok(out)
    })
}
