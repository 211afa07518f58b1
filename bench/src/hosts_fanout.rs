//! `covey bench --hosts`'s fan-out: one state published in host 0 reaching 6 subscribers in
//! host 1 (two network namespaces joined by a veth pair, as the single hop of
//! [`crate::hosts`]), the one-way latency to the last of the 6 and to each.
//!
//! - covey: robot 0, alone on host 0, publishes one state each tick (and wakes host 0's bridge,
//!   as a robot does); host 0's bridge sends it as a one-state batch; host 1's bridge checks it
//!   and publishes it once into host 1's domain as robot 0's; 6 subscriber processes (`covey bench-peer`, role `mirror-rx`) each poll their
//!   own subscription of that service every 20 us, as the single hop's neighbour does. One
//!   message crosses the wire; host 1's shared memory fans it out.
//! - raw Zenoh: 6 `covey bridge-probe zenoh-sub` processes in host 1's namespace, each its own
//!   session on its own port (as 6 robot processes speaking Zenoh would be), and a publisher in
//!   host 0's connected to all 6, with the bridge's QoS: peer to peer, no router, so each put
//!   crosses the wire 6 times.
//! - UDP: 6 `udp-sub` processes, each its own socket; the sender sends each tick's datagram to
//!   each in turn. That is what a point-to-point transport without a broker does for 6
//!   receivers, as raw Zenoh's 6 sessions; multicast (one datagram fanned out by host 1's
//!   kernel, the analogue of covey's one message) is not measured.
//!
//! The subscribers of shared memory run outside the namespaces, as the single hop's neighbour
//! does: iceoryx2's shared memory is not namespaced. Each subscriber notes its arrival of each
//! tick; a tick counts towards *to the last* only if all 6 got it (else it is *incomplete*).

use crate::children::{end_child, Peer};
use crate::error::BenchError;
use crate::hosts::{finish, in_ns, read, spawn, state, write_spec, Bridges, Pair};
use crate::peer::{PeerReport, PeerSpec, Role};
use crate::transport::Place;
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, Percentiles};
use covey_node::hosts::{Assignment, HostPlan};
use covey_node::links::{Links, Local};
use covey_node::scenario::ScenarioFile;
use serde::Serialize;
use std::path::Path;
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The remote subscribers of the fan-out (the 6).
pub const SUBSCRIBERS: u32 = 6;

/// How often covey's subscribers look (the single hop's neighbour's period).
const POLL_US: u64 = 20;

/// One transport's fan-out.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FanoutCase {
    /// Per tick that every subscriber got: the one way to the last of them.
    pub to_last: Percentiles,
    /// Each subscriber's one way, in subscriber order.
    pub per_subscriber: Vec<Percentiles>,
    /// Ticks some subscriber did not get (left out of `to_last`).
    pub incomplete: u64,
    /// Bytes host 0's veth sent per tick over the case (Zenoh, TCP, UDP and IP headers included).
    pub wire_bytes_per_tick: f64,
}

/// The fan-out of `covey bench --hosts`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FanoutReport {
    pub subscribers: u32,
    pub ticks: u32,
    pub interval_us: u64,
    /// The bytes of one message (a one-state batch).
    pub payload_bytes: u64,
    pub covey: FanoutCase,
    pub zenoh: FanoutCase,
    pub udp: FanoutCase,
    /// covey's p50 to the last over raw Zenoh's.
    pub covey_over_zenoh_p50: f64,
}

/// What the single hop set up and the fan-out reuses.
pub(crate) struct Setup<'a> {
    pub exe: &'a Path,
    pub pair: &'a Pair,
    pub file: &'a ScenarioFile,
    /// The single hop's plan: its namespaces, prefixes and endpoints.
    pub plan: &'a HostPlan,
    pub out: &'a Path,
}

/// The case from each subscriber's one way by tick (`None`: not received).
fn case_of(by_subscriber: &[Vec<Option<u64>>], wire_bytes_per_tick: f64) -> FanoutCase {
    let ticks = by_subscriber.iter().map(Vec::len).max().unwrap_or(0);
    let mut to_last = NanosHistogram::default();
    let mut incomplete = 0;
    for t in 0..ticks {
        let got: Option<Vec<u64>> = by_subscriber.iter().map(|s| s.get(t).copied().flatten()).collect();
        match got.and_then(|v| v.into_iter().max()) {
            Some(last) => to_last.record(last),
            None => incomplete += 1,
        }
    }
    let per_subscriber = by_subscriber
        .iter()
        .map(|s| {
            let mut h = NanosHistogram::default();
            s.iter().flatten().for_each(|&v| h.record(v));
            h.summary()
        })
        .collect();
    FanoutCase { to_last: to_last.summary(), per_subscriber, incomplete, wire_bytes_per_tick }
}

/// Children ended and reaped on drop (a case that failed half-way).
struct Reaped(Vec<Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        for c in &mut self.0 {
            end_child(c, Duration::from_secs(2));
        }
    }
}

#[derive(serde::Deserialize)]
struct ProbeOut {
    payload_bytes: u64,
    arrivals: Vec<[u64; 2]>,
}

/// Raw Zenoh (`zenoh`) or UDP (`udp`): `subs` receivers in host 1's namespace, one sender in
/// host 0's; `n` one-state messages `interval_us` apart, ticks 0..n.
fn probes(
    s: &Setup<'_>,
    kind: &str,
    n: u32,
    interval_us: u64,
    subs: u32,
) -> Result<(FanoutCase, u64), BenchError> {
    let at_1 = covey_node::hosts::links(2)[0].addresses().1;
    let zenoh = kind == "zenoh";
    let (port, scheme, sub_flag, pub_flag) =
        if zenoh { (7450, "tcp/", "--listen", "--connect") } else { (7460, "", "--bind", "--to") };
    let dir = s.out.join("fanout");
    std::fs::create_dir_all(&dir).map_err(BenchError::output(&dir))?;
    let text = |v: &str| v.to_string();
    let mut sender = vec![text("bridge-probe"), format!("{kind}-pub"), text("--count"), n.to_string()];
    sender.extend([text("--interval-us"), interval_us.to_string(), text("--states"), text("1")]);
    let mut receivers = Reaped(Vec::new());
    let mut files = Vec::new();
    for i in 0..subs {
        let addr = format!("{scheme}{at_1}:{}", port + i);
        let file = dir.join(format!("{kind}-{i}.json"));
        let args = [
            text("bridge-probe"),
            format!("{kind}-sub"),
            text(sub_flag),
            addr.clone(),
            text("--count"),
            n.to_string(),
            text("--out"),
            file.display().to_string(),
        ];
        receivers.0.push(spawn(in_ns(s.exe, &s.pair.ns[1], &args), &format!("the {kind} receiver {i}"))?);
        files.push(file);
        sender.extend([text(pub_flag), addr]);
    }
    std::thread::sleep(Duration::from_millis(500));
    let before = s.pair.tx_bytes(0);
    let sent =
        finish(spawn(in_ns(s.exe, &s.pair.ns[0], &sender), &format!("the {kind} sender"))?, "a sender");
    let bytes = s.pair.tx_bytes(0).saturating_sub(before);
    let mut first_error = sent.err();
    for (i, c) in std::mem::take(&mut receivers.0).into_iter().enumerate() {
        if let Err(e) = finish(c, &format!("the {kind} receiver {i}")) {
            first_error.get_or_insert(e);
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let mut by_subscriber = Vec::new();
    let mut payload = 0;
    for f in &files {
        let r: ProbeOut = read(f)?;
        payload = payload.max(r.payload_bytes);
        let mut by_tick = vec![None; n as usize];
        for [tick, ns] in r.arrivals {
            if let Some(slot) = by_tick.get_mut(tick as usize).filter(|s| s.is_none()) {
                *slot = Some(ns);
            }
        }
        by_subscriber.push(by_tick);
    }
    Ok((case_of(&by_subscriber, bytes as f64 / f64::from(n.max(1))), payload))
}

/// covey: robot 0 alone on host 0, `subs` subscriber processes of its mirrored state in host 1.
fn covey(s: &Setup<'_>, n: u32, interval_us: u64, subs: u32) -> Result<FanoutCase, BenchError> {
    let total: u32 = s.plan.hosts.iter().map(|h| h.robots.len() as u32).sum();
    let mut plan = s.plan.clone();
    plan.hosts[0].robots = vec![0];
    plan.hosts[1].robots = (1..total).collect();
    plan.assignment = Assignment::Listed(vec![plan.hosts[0].robots.clone(), plan.hosts[1].robots.clone()]);
    let dir = s.out.join("fanout");
    let specs = [write_spec(&dir, s.file, &plan, 0)?, write_spec(&dir, s.file, &plan, 1)?];
    let prefixes = plan.prefixes().map_err(BenchError::BadSetting)?;
    let result = covey_on(s, &specs, &prefixes, total as usize, (n, interval_us, subs));
    for p in &prefixes {
        p.remove_resources();
    }
    result
}

fn covey_on(
    s: &Setup<'_>,
    specs: &[std::path::PathBuf; 2],
    prefixes: &[covey_node::transport::RunPrefix],
    total: usize,
    (n, interval_us, subs): (u32, u64, u32),
) -> Result<FanoutCase, BenchError> {
    // The subscribers first, so that host 1's bridge connects its mirror to them at its start.
    let mut peers = Vec::new();
    for i in 0..subs {
        let spec = PeerSpec {
            role: Role::MirrorRx { robot: 0, robots: total, count: u64::from(n), poll_us: POLL_US },
            prefix: prefixes[1].as_str().to_string(),
            sock_dir: s.out.join("fanout"),
            rt: Default::default(),
        };
        peers.push(Peer::spawn(s.exe, &format!("fan-out subscriber {i}"), &spec)?);
    }
    for p in &mut peers {
        p.ready(Duration::from_secs(20))?;
    }
    let here = Links::open(&prefixes[0], total, "bench-robot-0")?;
    let publisher = here.state_publisher(0)?;
    let bridges = Bridges::start(s.exe, s.pair, specs)?;
    // Robot 0 wakes host 0's bridge as a robot process does.
    let wake = here.existing_publish_wake()?;
    std::thread::sleep(Duration::from_secs(1));
    let before = s.pair.tx_bytes(0);
    for tick in 1..=u64::from(n) {
        let mut st = state(0, tick);
        st.publish_time_ns = monotonic_ns();
        publisher.send_copy(st).map_err(BenchError::transport("robot 0's state"))?;
        if let Some(w) = &wake {
            w.published();
        }
        std::thread::sleep(Duration::from_micros(interval_us));
    }
    // The last states' way through both bridges.
    std::thread::sleep(Duration::from_millis(200));
    let bytes = s.pair.tx_bytes(0).saturating_sub(before);
    let mut by_subscriber = Vec::new();
    for p in peers {
        let r = p.finish(Duration::from_secs(10))?;
        by_subscriber.push(r.per_sequence.iter().map(|&v| (v > 0).then_some(v)).collect::<Vec<_>>());
    }
    bridges.stop()?;
    drop((publisher, wake, here));
    Ok(case_of(&by_subscriber, bytes as f64 / f64::from(n.max(1))))
}

/// The fan-out of `n` ticks `interval_us` apart to `subs` subscribers: raw Zenoh, UDP, covey.
///
/// # Errors
/// A process failed or a port could not be opened.
pub(crate) fn measure(
    s: &Setup<'_>,
    n: u32,
    interval_us: u64,
    subs: u32,
) -> Result<FanoutReport, BenchError> {
    let (zenoh, payload_bytes) = probes(s, "zenoh", n, interval_us, subs)?;
    let (udp, _) = probes(s, "udp", n, interval_us, subs)?;
    let covey = covey(s, n, interval_us, subs)?;
    let covey_over_zenoh_p50 = covey.to_last.p50_ns as f64 / zenoh.to_last.p50_ns.max(1) as f64;
    Ok(FanoutReport {
        subscribers: subs,
        ticks: n,
        interval_us,
        payload_bytes,
        covey,
        zenoh,
        udp,
        covey_over_zenoh_p50,
    })
}

/// A subscriber of robot `robot`'s state in another host's domain (the peer role
/// `mirror-rx`): looks every `poll_us`, notes the one way of each step 1..=count (the report's
/// `per_sequence`, step k at k - 1; 0: not received) and ends when it has them all or is told.
///
/// # Errors
/// The subscription cannot be opened or read.
pub fn mirror_rx(
    place: &Place,
    robot: u32,
    robots: usize,
    count: u64,
    poll_us: u64,
    stop: &AtomicBool,
) -> Result<PeerReport, BenchError> {
    let name = format!("bench-mirror-rx-{}", std::process::id());
    let links = Links::<Local>::open_as(&place.prefix, robots, &name)?;
    let sub = links.state_subscriber(robot)?;
    println!("ready -");
    let mut per_sequence = vec![0u64; count as usize];
    let mut received = 0;
    while !stop.load(Ordering::Relaxed) && received < count {
        std::thread::sleep(Duration::from_micros(poll_us));
        while let Some(sample) = sub.receive().map_err(BenchError::transport("a mirrored state"))? {
            let now = monotonic_ns();
            let st = sample.payload();
            if let Some(slot) = st.step.checked_sub(1).and_then(|i| per_sequence.get_mut(i as usize)) {
                if *slot == 0 {
                    *slot = now.saturating_sub(st.publish_time_ns).max(1);
                    received += 1;
                }
            }
        }
    }
    Ok(PeerReport { per_sequence, received, ..Default::default() })
}

/// The fan-out's tables.
pub fn markdown(r: &FanoutReport) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
    let cases = [("covey", &r.covey), ("raw Zenoh", &r.zenoh), ("UDP", &r.udp)];
    let mut s = format!(
        "\n| fan-out to {} in host 1, one way to the last, µs | p50 | p99 | p99.9 | max | ticks | incomplete | veth bytes per tick |\n|---|---|---|---|---|---|---|---|\n",
        r.subscribers
    );
    for (name, c) in cases {
        let p = &c.to_last;
        s += &format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {:.0} |\n",
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.p999_ns),
            us(p.max_ns),
            p.count,
            c.incomplete,
            c.wire_bytes_per_tick
        );
    }
    s += "\n| per subscriber, µs | subscriber | p50 | p99 | p99.9 | max | n |\n|---|---|---|---|---|---|---|\n";
    for (name, c) in cases {
        for (i, p) in c.per_subscriber.iter().enumerate() {
            s += &format!(
                "| {name} | {i} | {} | {} | {} | {} | {} |\n",
                us(p.p50_ns),
                us(p.p99_ns),
                us(p.p999_ns),
                us(p.max_ns),
                p.count
            );
        }
    }
    s += &format!(
        "\nfan-out: covey / raw Zenoh p50 to the last: {:.2}; {} bytes a message, {} ticks {} µs apart\n",
        r.covey_over_zenoh_p50, r.payload_bytes, r.ticks, r.interval_us
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_is_the_slowest_of_a_complete_tick_and_a_missed_tick_is_incomplete() {
        let subs = vec![vec![Some(10_000), Some(30_000), None], vec![Some(20_000), Some(5_000), Some(7_000)]];
        let c = case_of(&subs, 12.0);
        assert_eq!(c.to_last.count, 2);
        assert_eq!(c.incomplete, 1);
        assert_eq!(c.to_last.max_ns / 1000, 30);
        assert_eq!(c.per_subscriber.len(), 2);
        assert_eq!(c.per_subscriber[0].count, 2);
        assert_eq!(c.per_subscriber[1].count, 3);
        assert!(markdown(&FanoutReport { covey: c, ..Default::default() }).contains("| covey | 1 |"));
    }
}
