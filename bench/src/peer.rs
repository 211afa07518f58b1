//! The peer processes of the bench (`covey bench-peer --spec <json>`): the other end of a
//! ping-pong, one receiver of a fanned-out publish, or a covey robot loop measuring its own
//! jitter and the age of its neighbours' data.
//!
//! Protocol: the peer applies its real-time settings, opens its ports and prints `ready <port>`
//! (`ready -` without a UDP port) on stdout; it stops when its work is done or its stdin closes,
//! and prints its [`PeerReport`] as one JSON line.

use crate::case::{Transport, WakeMode};
use crate::error::BenchError;
use crate::payload::{self, BASIS_LEN};
use crate::transport::{Place, Rx, RxSpec, Tx, TxSpec};
use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::counters::NanosHistogram;
use covey_node::links::{Links, Local};
use covey_node::rt::{self, RtApplied, RtSettings};
use covey_node::spec::Period;
use covey_node::transport::RunPrefix;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What a peer does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Role {
    /// Robot 1 of a ping-pong: answers every sample of robot 0 with one of its own.
    Pong { transport: Transport, wake: WakeMode, main_port: Option<u16> },
    /// Robot `robot` among the receivers of robot 0's fanned-out samples `0..count`.
    FanoutRx { transport: Transport, wake: WakeMode, robot: u32, count: u64 },
    /// A covey robot loop.
    RobotLoop(LoopSpec),
    /// Idle machine: publishes robots `ids` at `rate_hz` (phase spread), for a robot loop to drain.
    Neighbours { ids: Vec<u32>, robots: usize, rate_hz: f64 },
    /// A subscriber of robot `robot`'s mirrored state behind a bridge (`covey bench --hosts`'s
    /// fan-out), looking every `poll_us`.
    MirrorRx { robot: u32, robots: usize, count: u64, poll_us: u64 },
}

/// A covey robot loop: on absolute deadlines at `rate_hz`, drain the neighbours' subscriptions
/// (with the receiver's checks), note how old the newest sample of each is, publish its own state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopSpec {
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Its robot id (its own state service); beyond the load swarm's ids.
    pub own: u32,
    pub neighbours: Vec<u32>,
    /// The robot count the run's services are sized for.
    pub robots: usize,
}

/// Everything a peer is told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeerSpec {
    pub role: Role,
    pub prefix: String,
    pub sock_dir: PathBuf,
    pub rt: RtSettings,
}

/// What a peer reports when it ends.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PeerReport {
    /// One-way latencies it received (ping-pong), as histogram counts.
    pub oneway: Vec<(u64, u64)>,
    /// Fan-out: the latency of each sequence number (0: not received).
    pub per_sequence: Vec<u64>,
    /// Robot loop: wake-up lateness, corrected for coordinated omission.
    pub lateness: Vec<(u64, u64)>,
    /// Robot loop: age of the newest sample of each neighbour when the step used it.
    pub data_age: Vec<(u64, u64)>,
    pub received: u64,
    pub rejected: u64,
    /// Robot loop: its steps.
    pub ticks: u64,
    pub rt: Option<RtApplied>,
    pub error: Option<String>,
}

/// Plays the role its JSON spec names (pong, fan-out receiver, robot loop, idle neighbours) until
/// it is done or stopped; the report goes to stdout.
///
/// # Errors
/// The spec is not valid JSON of a [`PeerSpec`], or stdout is closed.
pub fn play_role(spec_json: &str) -> Result<(), BenchError> {
    let spec: PeerSpec = serde_json::from_str(spec_json)
        .map_err(|e| BenchError::BadSetting(format!("the peer spec is not valid: {e}")))?;
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let applied = rt::apply(&spec.rt);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        let _ = signal_hook::flag::register(sig, Arc::clone(&stop));
    }
    watch_stdin(Arc::clone(&stop));
    let mut report = match serve(&spec, &stop) {
        Ok(r) => r,
        Err(e) => {
            // Say ready anyway, so the bench does not wait for a peer that gave up.
            say("ready -");
            PeerReport { error: Some(e.to_string()), ..Default::default() }
        }
    };
    report.rt = Some(applied);
    let line = serde_json::to_string(&report).expect("a report serialises");
    say(&line);
    Ok(())
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// Sets `stop` when stdin closes (the bench dropped its end).
fn watch_stdin(stop: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        let mut line = String::new();
        let stdin = std::io::stdin();
        let mut lock = stdin.lock();
        while lock.read_line(&mut line).is_ok_and(|n| n > 0) {
            line.clear();
        }
        stop.store(true, Ordering::Relaxed);
    });
}

fn place_of(spec: &PeerSpec) -> Result<Place, BenchError> {
    let prefix = RunPrefix::parse(&spec.prefix).map_err(BenchError::BadSetting)?;
    Ok(Place { prefix, sock_dir: spec.sock_dir.clone() })
}

fn serve(spec: &PeerSpec, stop: &AtomicBool) -> Result<PeerReport, BenchError> {
    let place = place_of(spec)?;
    match &spec.role {
        Role::Pong { transport, wake, main_port } => pong(&place, *transport, *wake, *main_port, stop),
        Role::FanoutRx { transport, wake, robot, count } => {
            fanout_rx(&place, *transport, *wake, *robot, *count, stop)
        }
        Role::RobotLoop(l) => robot_loop(&place, l, stop),
        Role::Neighbours { ids, robots, rate_hz } => neighbours(&place, ids, *robots, *rate_hz, stop),
        Role::MirrorRx { robot, robots, count, poll_us } => {
            crate::hosts_fanout::mirror_rx(&place, *robot, *robots, *count, *poll_us, stop)
        }
    }
}

fn ready(port: Option<u16>) {
    say(&format!("ready {}", port.map_or("-".to_string(), |p| p.to_string())));
}

fn pong(
    place: &Place,
    transport: Transport,
    wake: WakeMode,
    main_port: Option<u16>,
    stop: &AtomicBool,
) -> Result<PeerReport, BenchError> {
    let mut rx = Rx::open(place, &RxSpec { transport, wake, own: 1, from: 0, yield_on_miss: false })?;
    let mut tx = Tx::open(place, &TxSpec { transport, wake, own: 1, receivers: &[(0, main_port)] })?;
    ready(rx.addr());
    let mut oneway = NanosHistogram::default();
    let mut received = 0;
    while !stop.load(Ordering::Relaxed) {
        if let Some(ping) = rx.recv_until(monotonic_ns() + 100_000_000)? {
            let now = monotonic_ns();
            oneway.record(now.saturating_sub(ping.publish_time_ns));
            received += 1;
            tx.send(ping.sequence)?;
        }
    }
    Ok(PeerReport { oneway: oneway.to_counts(), received, rejected: rx.rejected, ..Default::default() })
}

fn fanout_rx(
    place: &Place,
    transport: Transport,
    wake: WakeMode,
    robot: u32,
    count: u64,
    stop: &AtomicBool,
) -> Result<PeerReport, BenchError> {
    // More polling receivers than cores: each yields after a miss so the others can run.
    let mut rx = Rx::open(place, &RxSpec { transport, wake, own: robot, from: 0, yield_on_miss: true })?;
    ready(rx.addr());
    let mut per_sequence = vec![0u64; count as usize];
    let mut received = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some(s) = rx.recv_until(monotonic_ns() + 100_000_000)? else { continue };
        let now = monotonic_ns();
        if let Some(slot) = per_sequence.get_mut(s.sequence as usize) {
            *slot = now.saturating_sub(s.publish_time_ns).max(1);
            received += 1;
            if s.sequence + 1 == count {
                break;
            }
        }
    }
    Ok(PeerReport { per_sequence, received, rejected: rx.rejected, ..Default::default() })
}

/// Publishes robot `id`'s state at `rate_hz` (phase spread by id) until `stop`.
fn neighbour_publisher(
    prefix: RunPrefix,
    robots: usize,
    id: u32,
    rate_hz: f64,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>, BenchError> {
    let period = Period::from_hz(rate_hz)?.ns();
    let links = Links::open(&prefix, robots, &format!("bench-neighbour-{id}"))?;
    let publisher = links.state_publisher(id)?;
    Ok(std::thread::spawn(move || {
        let _links = links;
        let clock = Periodic { start_ns: monotonic_ns() + period * u64::from(id % 8) / 8, period_ns: period };
        let st = payload::state(id);
        let mut tick = 0;
        while !stop.load(Ordering::Relaxed) {
            clock.wait(tick);
            let s = payload::stamped(id, &st, tick);
            if let Ok(sample) = publisher.loan_uninit() {
                let _ = sample.write_payload(s).send();
            }
            tick += 1;
        }
    }))
}

fn neighbours(
    place: &Place,
    ids: &[u32],
    robots: usize,
    rate_hz: f64,
    stop: &AtomicBool,
) -> Result<PeerReport, BenchError> {
    let hosted_stop = Arc::new(AtomicBool::new(false));
    let mut hosted = Vec::new();
    for &j in ids {
        hosted.push(neighbour_publisher(place.prefix.clone(), robots, j, rate_hz, Arc::clone(&hosted_stop))?);
    }
    ready(None);
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    hosted_stop.store(true, Ordering::Relaxed);
    for h in hosted {
        let _ = h.join();
    }
    Ok(PeerReport::default())
}

fn robot_loop(place: &Place, spec: &LoopSpec, stop: &AtomicBool) -> Result<PeerReport, BenchError> {
    let period = Period::from_hz(spec.rate_hz)?.ns();
    // Single-threaded ports, as a robot's control loop owns them.
    let links = Links::<Local>::open_as(&place.prefix, spec.robots, &format!("bench-loop-{}", spec.own))?;
    let publisher = links.state_publisher(spec.own)?;
    let subs = spec
        .neighbours
        .iter()
        .map(|&j| links.state_subscriber(j).map(|s| (j, s)))
        .collect::<Result<Vec<_>, _>>()?;
    let region = payload::region();
    let own_state = payload::state(spec.own);
    ready(None);
    let clock = Periodic { start_ns: monotonic_ns() + 20_000_000, period_ns: period };
    let end = clock.start_ns + (spec.duration_s * 1e9) as u64;
    let (mut lateness, mut data_age) = (NanosHistogram::default(), NanosHistogram::default());
    let mut newest = vec![None::<u64>; subs.len()];
    let (mut tick, mut ticks, mut received, mut rejected) = (0u64, 0u64, 0u64, 0u64);
    while !stop.load(Ordering::Relaxed) && clock.deadline(tick) < end {
        let late = clock.wait(tick);
        // A late wake-up delayed the ones after it: count them (coordinated omission), then go on
        // from the next deadline still ahead, as a robot skips the periods that passed.
        lateness.record_correct(late, period);
        tick += late / period;
        for ((j, sub), slot) in subs.iter().zip(newest.iter_mut()) {
            while let Ok(Some(sample)) = sub.receive() {
                received += 1;
                let s = *sample.payload();
                if let Ok(state) = s.to_state(*j, &region, BASIS_LEN) {
                    // Kept, as a robot keeps it (not optimised away).
                    std::hint::black_box(&state);
                    *slot = Some(slot.map_or(s.publish_time_ns, |t| t.max(s.publish_time_ns)));
                } else {
                    rejected += 1;
                }
            }
        }
        let now = monotonic_ns();
        for t in newest.iter().flatten() {
            data_age.record(now.saturating_sub(*t));
        }
        let s = payload::stamped(spec.own, &own_state, tick);
        let sample = publisher.loan_uninit().map_err(BenchError::transport("a covey sample"))?;
        sample.write_payload(s).send().map_err(BenchError::transport("a covey sample"))?;
        ticks += 1;
        tick += 1;
    }
    Ok(PeerReport {
        lateness: lateness.to_counts(),
        data_age: data_age.to_counts(),
        received,
        rejected,
        ticks,
        ..Default::default()
    })
}
