//! `covey bridge-probe`: small Zenoh and UDP peers for the tests and `covey bench --hosts`,
//! here because Zenoh stays in this crate.
//!
//! - `rogue`: a peer that tries to join a run and publish a forged batch (the security tests);
//! - `zenoh-pub` / `zenoh-sub`, `udp-pub` / `udp-sub`: the baselines of the cross-host latency,
//!   one way, with the bytes of a one-state batch and the bridge's QoS. Every message carries
//!   its send time (CLOCK_MONOTONIC, which network namespaces share), so the receiver measures
//!   one way without a round trip. A publisher given several receivers (repeated `--connect`
//!   or `--to`) sends each message to every one (the fan-out); each receiver lists its arrivals
//!   by tick, so the bench finds the latency to the last.

use crate::inbound::state_key;
use crate::session::{self, SessionPlan};
use crate::tls::HostFiles;
use crate::wire::{self, BatchWriter, HEADER_BYTES};
use crate::{now_ns, us32, BridgeError};
use covey_node::counters::{NanosHistogram, Percentiles};
use covey_wire::RobotStateSample;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

/// What a probe does.
#[derive(Clone, Debug)]
pub enum Probe {
    /// Joins as host `as_host` (with its certificate from `tls`, if given) through `connect`,
    /// and publishes `count` batches on host `key_host`'s key whose header names `header_host`
    /// and whose state is robot `robot`'s (position and estimate valid for a unit square and
    /// `basis_len` functions).
    Rogue {
        connect: String,
        tls: Option<PathBuf>,
        as_host: u32,
        key_host: u32,
        header_host: u32,
        robot: u32,
        basis_len: usize,
        count: u32,
    },
    ZenohPub {
        /// Every receiver's endpoint (the publisher waits for all of them).
        connect: Vec<String>,
        count: u32,
        interval_us: u64,
        basis_len: usize,
        /// States per message (a host's batch).
        states: u32,
    },
    ZenohSub {
        listen: String,
        count: u32,
        out: PathBuf,
    },
    UdpPub {
        /// Every receiver's address (each message goes to each, in order).
        to: Vec<String>,
        count: u32,
        interval_us: u64,
        basis_len: usize,
        /// States per message (a host's batch).
        states: u32,
    },
    UdpSub {
        bind: String,
        count: u32,
        out: PathBuf,
    },
}

/// What a receiving probe writes (and a rogue prints).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ProbeReport {
    pub connected: bool,
    pub sent: u64,
    pub received: u64,
    pub one_way: Percentiles,
    pub payload_bytes: usize,
    /// (tick, one way in ns) of every message received, in arrival order.
    pub arrivals: Vec<[u64; 2]>,
}

/// The steps a rogue's forged states carry (far ahead of any run, so a test can tell them).
pub const ROGUE_STEP: u64 = 1_000_000_000;

/// A batch of `states` states of robots `robot..` with their publish time set to now.
fn payload(w: &mut BatchWriter, host: u32, robot: u32, basis_len: usize, tick: u64, states: u32) -> Vec<u8> {
    w.begin();
    let now = now_ns();
    for r in robot..robot + states.max(1) {
        let mut s = RobotStateSample::new(r, basis_len);
        s.position = [0.5, 0.5];
        for e in &mut s.estimate[..basis_len] {
            *e = 0.1;
        }
        s.sequence = tick;
        s.step = tick;
        s.publish_time_ns = now;
        w.push(&s);
    }
    w.finish(host, tick, us32(now)).to_vec()
}

/// A batch's tick and the publish time of its first state (offset of `publish_time_ns` in a
/// state: 40).
fn sent_at(msg: &[u8]) -> Option<(u64, u64)> {
    let h = wire::read_header(msg).ok()?;
    let at = HEADER_BYTES + 40;
    (h.count >= 1 && msg.len() >= at + 8)
        .then(|| (h.tick, u64::from_le_bytes(msg[at..at + 8].try_into().expect("8 bytes"))))
}

fn plan(listen: Vec<String>, connect: Vec<String>, me: u32, tls: Option<HostFiles>) -> SessionPlan {
    SessionPlan { me, hosts: 3, listen, connect, tls }
}

fn peers(s: &zenoh::Session) -> usize {
    s.info().peers_zid().wait().count()
}

/// Waits until `n` peers are connected.
fn wait_for_peers(s: &zenoh::Session, n: usize, limit: Duration) -> bool {
    let until = now_ns() + limit.as_nanos() as u64;
    while now_ns() < until {
        if peers(s) >= n.max(1) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

/// Runs a probe.
///
/// # Errors
/// The session or socket cannot be opened, or the report cannot be written.
pub fn run(p: &Probe) -> Result<(), BridgeError> {
    match p {
        Probe::Rogue { connect, tls, as_host, key_host, header_host, robot, basis_len, count } => {
            let files = tls.as_ref().map(|d| HostFiles::in_dir(d, *as_host));
            let s = session::open(&plan(Vec::new(), vec![connect.clone()], *as_host, files))?;
            let connected = wait_for_peers(&s, 1, Duration::from_secs(3));
            // Give the peer's subscriber declaration time to arrive.
            std::thread::sleep(Duration::from_millis(300));
            let publisher = s
                .declare_publisher(state_key(*key_host))
                .wait()
                .map_err(|e| BridgeError::Send(e.to_string()))?;
            let mut w = BatchWriter::default();
            for k in 0..*count {
                let msg = payload(&mut w, *header_host, *robot, *basis_len, ROGUE_STEP + u64::from(k), 1);
                publisher.put(msg).wait().map_err(|e| BridgeError::Send(e.to_string()))?;
                std::thread::sleep(Duration::from_millis(20));
            }
            std::thread::sleep(Duration::from_millis(300));
            let r = ProbeReport { connected, sent: u64::from(*count), ..Default::default() };
            println!("{}", serde_json::to_string(&r).expect("a report serialises"));
            let _ = s.close().wait();
            Ok(())
        }
        Probe::ZenohPub { connect, count, interval_us, basis_len, states } => {
            let s = session::open(&plan(Vec::new(), connect.clone(), 0, None))?;
            wait_for_peers(&s, connect.len(), Duration::from_secs(10));
            std::thread::sleep(Duration::from_millis(300));
            let publisher = session::state_publisher(&s, 0, false)?;
            let mut w = BatchWriter::default();
            for k in 0..*count {
                let msg = payload(&mut w, 0, 0, *basis_len, u64::from(k), *states);
                publisher.put(msg).wait().map_err(|e| BridgeError::Send(e.to_string()))?;
                std::thread::sleep(Duration::from_micros(*interval_us));
            }
            std::thread::sleep(Duration::from_millis(300));
            let _ = s.close().wait();
            Ok(())
        }
        Probe::ZenohSub { listen, count, out } => {
            let s = session::open(&plan(vec![listen.clone()], Vec::new(), 1, None))?;
            let seen = Arc::new(Mutex::new((NanosHistogram::default(), 0usize, Vec::new())));
            let inside = Arc::clone(&seen);
            let _sub = s
                .declare_subscriber(state_key(0))
                .callback(move |sample| {
                    let now = now_ns();
                    let bytes = sample.payload().to_bytes();
                    if let Some((tick, t)) = sent_at(&bytes) {
                        let mut g = inside.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                        g.0.record(now.saturating_sub(t));
                        g.1 = bytes.len();
                        g.2.push([tick, now.saturating_sub(t)]);
                    }
                })
                .wait()
                .map_err(|e| BridgeError::Send(e.to_string()))?;
            let report = wait_and_report(&seen, *count, true)?;
            let _ = s.close().wait();
            save(out, &report)
        }
        Probe::UdpPub { to, count, interval_us, basis_len, states } => {
            let sock = std::net::UdpSocket::bind("0.0.0.0:0")?;
            let mut w = BatchWriter::default();
            for k in 0..*count {
                let msg = payload(&mut w, 0, 0, *basis_len, u64::from(k), *states);
                for t in to {
                    sock.send_to(&msg, t)?;
                }
                std::thread::sleep(Duration::from_micros(*interval_us));
            }
            Ok(())
        }
        Probe::UdpSub { bind, count, out } => {
            let sock = std::net::UdpSocket::bind(bind)?;
            sock.set_read_timeout(Some(Duration::from_secs(20)))?;
            let mut h = NanosHistogram::default();
            let mut buf = [0u8; 2048];
            let (mut size, mut arrivals) = (0, Vec::new());
            while h.len() < u64::from(*count) {
                let Ok(n) = sock.recv(&mut buf) else { break };
                let now = now_ns();
                if let Some((tick, t)) = sent_at(&buf[..n]) {
                    h.record(now.saturating_sub(t));
                    size = n;
                    arrivals.push([tick, now.saturating_sub(t)]);
                }
            }
            let r = ProbeReport {
                connected: true,
                received: h.len(),
                one_way: h.summary(),
                payload_bytes: size,
                arrivals,
                ..Default::default()
            };
            save(out, &r)
        }
    }
}

/// What a Zenoh receiver has seen: the one-way histogram, the message size, the arrivals.
type Seen = (NanosHistogram, usize, Vec<[u64; 2]>);

fn wait_and_report(seen: &Mutex<Seen>, count: u32, connected: bool) -> Result<ProbeReport, BridgeError> {
    let until = now_ns() + 30_000_000_000;
    loop {
        let g = seen.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if g.0.len() >= u64::from(count) || now_ns() > until {
            return Ok(ProbeReport {
                connected,
                received: g.0.len(),
                one_way: g.0.summary(),
                payload_bytes: g.1,
                arrivals: g.2.clone(),
                ..Default::default()
            });
        }
        drop(g);
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn save(out: &std::path::Path, r: &ProbeReport) -> Result<(), BridgeError> {
    std::fs::write(out, serde_json::to_string_pretty(r).expect("a report serialises"))?;
    Ok(())
}
