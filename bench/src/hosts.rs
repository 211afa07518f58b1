//! `covey bench --hosts`: the cross-host hop, between two network namespaces joined by a veth
//! pair (root and `ip netns`), so every byte goes through the kernel's network stack.
//!
//! - covey: host 0's robots 0..R publish a real state each tick in host 0's iceoryx2 domain
//!   (realtime mode: the control data's QoS, drop on congestion), each waking host 0's bridge
//!   as a robot does (`covey_node::links::publish_wake`); the bridge sends what it found as one
//!   batch over Zenoh; host 1's bridge publishes each state as the robot's in host 1's domain;
//!   this process, as a neighbour in host 1 sleeping 20 us between looks (with the default
//!   timer slack of 50 us, so a look every 70 us or so), reads the last robot's state. One way =
//!   its read minus the robot's publish time (the namespaces share CLOCK_MONOTONIC). Beside it,
//!   *published in host 1*: host 1's bridge's own age of each state just after publishing it (no
//!   neighbour's look in it), the figure that corresponds to raw Zenoh's, taken at the
//!   receiver's callback.
//! - raw Zenoh: `covey bridge-probe zenoh-pub` in host 0's namespace to `zenoh-sub` in host 1's,
//!   the same bytes (a batch of R states) and the bridge's QoS;
//! - UDP: the same bytes as one datagram each.
//! - fan-out: one state published in host 0 reaching 6 subscribers in host 1, for each of the
//!   three (see [`crate::hosts_fanout`]).
//!
//! The bridges' counters give their own time apart from the wake-ups (a state in hand to the
//! put called, the put itself, an arrival to the last state published), and the veth's byte
//! counters give the bytes on the wire per robot per step (headers of Zenoh, TCP and IP
//! included). What the bridge adds is covey's one way less raw Zenoh's (both pay one put and
//! one Zenoh hop); its own work is the send's own part plus the receive work.

use crate::error::BenchError;
use covey_core::Point;
use covey_node::counters::{NanosHistogram, Percentiles};
use covey_node::hosts::{Assignment, HostPlan, Network};
use covey_node::links::Links;
use covey_node::scenario::{self, Overrides, Scenario};
use covey_wire::RobotStateSample;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

#[path = "hosts_baseline.rs"]
mod baseline;
use baseline::{baseline, Traffic};

/// What one run of the hosts bench measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct HostsReport {
    pub date_utc_s: u64,
    pub load_average: String,
    /// States per batch (the robots of host 0).
    pub robots_per_host: u32,
    pub ticks: u32,
    pub interval_us: u64,
    pub covey: Percentiles,
    pub zenoh: Percentiles,
    pub udp: Percentiles,
    /// Host 0's bridge: a robot's publish to its state in the bridge's hand (the wake-up).
    pub bridge_pickup: Percentiles,
    /// Host 0's bridge: a batch's first state in hand to Zenoh's put returned.
    pub bridge_send_work: Percentiles,
    /// Of the send work, the bridge's own part (the look's start to the put called).
    pub bridge_send_own: Percentiles,
    /// Of the send work, Zenoh's put call (raw Zenoh pays it too).
    pub bridge_send_put: Percentiles,
    /// Host 1's bridge: a batch's arrival to its last state published and announced.
    pub bridge_receive_work: Percentiles,
    /// Host 0's put to host 1's arrival (Zenoh and the kernel).
    pub bridge_transit: Percentiles,
    /// A robot's publish in host 0 to its state published in host 1 (host 1's bridge's age of
    /// every state it mirrored, just after publishing it).
    pub covey_published: Percentiles,
    /// covey's one way (the neighbour's read) less raw Zenoh's, p50, µs.
    pub covey_minus_zenoh_p50_us: f64,
    /// The same with covey published in host 1, p50, µs.
    pub published_minus_zenoh_p50_us: f64,
    /// The bridges' own work at p50 (host 0's own send part plus host 1's receive work), µs.
    pub bridge_own_work_p50_us: f64,
    pub payload_bytes: u64,
    /// Bytes host 0's veth sent per robot per tick (Zenoh, TCP and IP headers included).
    pub wire_bytes_per_robot_step: f64,
    pub covey_over_zenoh_p50: f64,
    /// One state to 6 subscribers of host 1: covey, raw Zenoh, UDP.
    pub fanout: crate::hosts_fanout::FanoutReport,
}

fn ip(args: &[&str]) -> Result<(), BenchError> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|source| BenchError::Spawn { what: "ip".into(), source })?;
    if o.status.success() {
        Ok(())
    } else {
        Err(BenchError::Peer {
            what: format!("`ip {}`", args.join(" ")),
            detail: String::from_utf8_lossy(&o.stderr).trim().to_string(),
        })
    }
}

/// Two namespaces joined by one veth pair, removed on drop.
pub(crate) struct Pair {
    pub(crate) ns: [String; 2],
}

impl Pair {
    fn new(plan: &HostPlan) -> Result<Pair, BenchError> {
        let ns = [0, 1].map(|h| plan.hosts[h].netns.clone().expect("a namespace plan"));
        let pair = Pair { ns: ns.clone() };
        let link = covey_node::hosts::links(2)[0];
        let (a, b) = link.addresses();
        let (ia, ib) = link.interfaces();
        for n in &ns {
            ip(&["netns", "add", n])?;
            ip(&["-n", n, "link", "set", "lo", "up"])?;
        }
        ip(&["link", "add", &ia, "netns", &ns[0], "type", "veth", "peer", "name", &ib, "netns", &ns[1]])?;
        for (n, i, addr) in [(&ns[0], &ia, &a), (&ns[1], &ib, &b)] {
            ip(&["-n", n, "addr", "add", &format!("{addr}/30"), "dev", i])?;
            ip(&["-n", n, "link", "set", i, "up"])?;
        }
        Ok(pair)
    }

    pub(crate) fn tx_bytes(&self, h: usize) -> u64 {
        let iface = covey_node::hosts::links(2)[0].interfaces();
        let i = if h == 0 { iface.0 } else { iface.1 };
        let o = Command::new("ip").args(["netns", "exec", &self.ns[h], "cat", "/proc/net/dev"]).output();
        let text = o.map(|o| String::from_utf8_lossy(&o.stdout).into_owned()).unwrap_or_default();
        text.lines()
            .find_map(|l| l.trim().strip_prefix(&format!("{i}:")).map(str::to_string))
            .and_then(|rest| rest.split_whitespace().nth(8).and_then(|v| v.parse().ok()))
            .unwrap_or(0)
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        for n in &self.ns {
            let _ = ip(&["netns", "del", n]);
        }
    }
}

pub(crate) fn in_ns(exe: &Path, ns: &str, args: &[String]) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(exe).args(args);
    c
}

pub(crate) fn spawn(mut c: Command, what: &str) -> Result<Child, BenchError> {
    c.stdin(Stdio::piped()).stdout(Stdio::null()).stderr(Stdio::piped());
    c.spawn().map_err(|source| BenchError::Spawn { what: what.into(), source })
}

pub(crate) fn finish(child: Child, what: &str) -> Result<(), BenchError> {
    let out = child.wait_with_output().map_err(|source| BenchError::Spawn { what: what.into(), source })?;
    if out.status.success() {
        Ok(())
    } else {
        Err(BenchError::Peer {
            what: what.into(),
            detail: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        })
    }
}

pub(crate) fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, BenchError> {
    let text = std::fs::read_to_string(path).map_err(BenchError::output(path))?;
    serde_json::from_str(&text)
        .map_err(|e| BenchError::Peer { what: path.display().to_string(), detail: e.to_string() })
}

#[derive(serde::Deserialize)]
struct BridgeOut {
    pickup: Percentiles,
    send_work: Percentiles,
    #[serde(default)]
    send_own: Percentiles,
    #[serde(default)]
    send_put: Percentiles,
    receive_work: Percentiles,
    transit: Percentiles,
    links: Vec<LinkOut>,
}

#[derive(serde::Deserialize)]
struct LinkOut {
    from: u32,
    age: Percentiles,
}

pub(crate) fn write_spec(
    dir: &Path,
    file: &scenario::ScenarioFile,
    plan: &HostPlan,
    h: u32,
) -> Result<PathBuf, BenchError> {
    #[derive(Serialize)]
    struct Spec<'a> {
        scenario: &'a scenario::ScenarioFile,
        mode: &'static str,
        rate_hz: f64,
        prefix: &'a str,
        dir: &'a Path,
        hosts: &'a HostPlan,
        host: u32,
    }
    let d = dir.join(format!("host-{h}"));
    std::fs::create_dir_all(&d).map_err(BenchError::output(&d))?;
    let spec = Spec {
        scenario: file,
        mode: "realtime",
        rate_hz: 100.0,
        prefix: &plan.hosts[h as usize].prefix,
        dir: &d,
        hosts: plan,
        host: h,
    };
    let path = d.join("run.json");
    std::fs::write(&path, serde_json::to_string(&spec).expect("a spec serialises"))
        .map_err(BenchError::output(&path))?;
    Ok(path)
}

pub(crate) fn state(id: u32, tick: u64) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, 9);
    s.position = [0.5, 0.5];
    s.estimate[..9].fill(0.1);
    s.step = tick;
    s.sequence = tick;
    s
}

/// Runs the hosts bench: `n` ticks `interval_us` apart, host 0 with `robots` robots.
///
/// # Errors
/// Not root, `ip netns` refused, or a process failed.
pub fn measure(
    exe: &Path,
    out: &Path,
    n: u32,
    interval_us: u64,
    robots: u32,
) -> Result<HostsReport, BenchError> {
    std::fs::create_dir_all(out).map_err(BenchError::output(out))?;
    let file =
        scenario::load_preset(crate::PAPER_PRESET).map_err(|e| BenchError::BadSetting(e.to_string()))?;
    let sc = Scenario::new(file.clone(), Overrides::default())
        .map_err(|e| BenchError::BadSetting(e.to_string()))?;
    let total = sc.robots() as u32;
    let listed = Assignment::Listed(vec![(0..robots).collect(), (robots..total).collect()]);
    let stem = format!("cvy{}xb{}", std::process::id(), covey_node::clock::monotonic_ns() % 100_000);
    let initial: Vec<Point> = sc.initial_positions.clone();
    let plan = HostPlan::emulated(Network::Namespaces, &listed, 2, &initial, &stem, &[])
        .map_err(|e| BenchError::BadSetting(e.to_string()))?;
    let pair = Pair::new(&plan)?;
    let at_1 = covey_node::hosts::links(2)[0].addresses().1;
    let traffic = Traffic { n, interval_us, states: robots };
    let zenoh = baseline(exe, &pair, "zenoh", &at_1, traffic, out)?;
    let udp = baseline(exe, &pair, "udp", &at_1, traffic, out)?;
    let specs = [write_spec(out, &file, &plan, 0)?, write_spec(out, &file, &plan, 1)?];
    let prefixes = plan.prefixes().map_err(BenchError::BadSetting)?;
    let here = Links::open(&prefixes[0], total as usize, "bench-robots")?;
    let there = Links::open(&prefixes[1], total as usize, "bench-discovery")?;
    let publishers = (0..robots).map(|r| here.state_publisher(r)).collect::<Result<Vec<_>, _>>()?;
    let last = robots - 1;
    let sub = there.state_subscriber(last)?;
    let bridges = Bridges::start(exe, &pair, &specs)?;
    // Host 0's bridge made its wake page; the robots here wake it as a robot process does.
    let wake = here.existing_publish_wake()?;
    std::thread::sleep(Duration::from_secs(1));
    let tx_before = pair.tx_bytes(0);
    let mut one_way = NanosHistogram::default();
    for tick in 1..=u64::from(n) {
        for (r, p) in publishers.iter().enumerate() {
            let mut s = state(r as u32, tick);
            s.publish_time_ns = covey_node::clock::monotonic_ns();
            p.send_copy(s).map_err(BenchError::transport("a robot's state"))?;
            if let Some(w) = &wake {
                w.published();
            }
        }
        let until = covey_node::clock::monotonic_ns() + 100_000_000;
        'wait: while covey_node::clock::monotonic_ns() < until {
            std::thread::sleep(Duration::from_micros(20));
            while let Ok(Some(got)) = sub.receive() {
                if got.payload().step == tick {
                    one_way.record(
                        covey_node::clock::monotonic_ns().saturating_sub(got.payload().publish_time_ns),
                    );
                    break 'wait;
                }
            }
        }
        std::thread::sleep(Duration::from_micros(interval_us));
    }
    let tx_bytes = pair.tx_bytes(0).saturating_sub(tx_before);
    bridges.stop()?;
    drop((publishers, sub, wake));
    drop((here, there));
    for p in &prefixes {
        p.remove_resources();
    }
    let b0: BridgeOut = read(&specs[0].with_file_name("bridge-0.json"))?;
    let b1: BridgeOut = read(&specs[1].with_file_name("bridge-1.json"))?;
    let setup = crate::hosts_fanout::Setup { exe, pair: &pair, file: &file, plan: &plan, out };
    let fanout = crate::hosts_fanout::measure(&setup, n, interval_us, crate::hosts_fanout::SUBSCRIBERS)?;
    let covey = one_way.summary();
    let ratio = covey.p50_ns as f64 / zenoh.one_way.p50_ns.max(1) as f64;
    let published = b1.links.iter().find(|l| l.from == 0).map(|l| l.age.clone()).unwrap_or_default();
    let us = |ns: u64| ns as f64 / 1000.0;
    let zenoh_p50 = zenoh.one_way.p50_ns;
    let minus_zenoh = |p: &Percentiles| us(p.p50_ns) - us(zenoh_p50);
    let (covey_minus_zenoh_p50_us, published_minus_zenoh_p50_us) =
        (minus_zenoh(&covey), minus_zenoh(&published));
    Ok(HostsReport {
        date_utc_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        load_average: std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string(),
        robots_per_host: robots,
        ticks: n,
        interval_us,
        covey,
        zenoh: zenoh.one_way,
        udp: udp.one_way,
        bridge_pickup: b0.pickup,
        covey_minus_zenoh_p50_us,
        published_minus_zenoh_p50_us,
        bridge_own_work_p50_us: us(b0.send_own.p50_ns) + us(b1.receive_work.p50_ns),
        bridge_send_work: b0.send_work,
        bridge_send_own: b0.send_own,
        bridge_send_put: b0.send_put,
        bridge_receive_work: b1.receive_work,
        bridge_transit: b1.transit,
        covey_published: published,
        payload_bytes: zenoh.payload_bytes,
        wire_bytes_per_robot_step: tx_bytes as f64 / (f64::from(n) * f64::from(robots)),
        covey_over_zenoh_p50: ratio,
        fanout,
    })
}

/// Both hosts' bridges, each in its namespace (realtime: woken by host 0's robots' publishes,
/// looking every millisecond besides); ended and reaped on drop if [`Bridges::stop`] was not
/// reached.
pub(crate) struct Bridges(Vec<Child>);

impl Bridges {
    /// Starts host 0's and host 1's bridges of `specs`, each ready and told to go.
    pub(crate) fn start(exe: &Path, pair: &Pair, specs: &[PathBuf; 2]) -> Result<Bridges, BenchError> {
        let mut bridges = Bridges(Vec::new());
        for h in 0..2u32 {
            let args = vec![
                "bridge".into(),
                "--spec".into(),
                specs[h as usize].display().to_string(),
                "--host".into(),
                h.to_string(),
            ];
            bridges.0.push(spawn(in_ns(exe, &pair.ns[h as usize], &args), "a bridge")?);
            let child = bridges.0.last_mut().expect("just pushed");
            let ready = specs[h as usize].with_file_name(format!("bridge-{h}.ready"));
            let until = covey_node::clock::monotonic_ns() + 30_000_000_000;
            while !ready.exists() {
                if covey_node::clock::monotonic_ns() > until || child.try_wait().ok().flatten().is_some() {
                    return Err(BenchError::Peer {
                        what: format!("bridge {h}"),
                        detail: "not ready in 30 s".into(),
                    });
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let now = covey_node::clock::monotonic_ns();
            let _ = writeln!(child.stdin.as_mut().expect("piped"), "go {now}");
        }
        Ok(bridges)
    }

    /// SIGTERM (each writes its counters), then reaped; a bridge that failed is an error.
    pub(crate) fn stop(mut self) -> Result<(), BenchError> {
        let bridges = std::mem::take(&mut self.0);
        for b in &bridges {
            let _ =
                nix::sys::signal::kill(nix::unistd::Pid::from_raw(b.id() as i32), nix::sys::signal::SIGTERM);
        }
        for b in bridges {
            finish(b, "a bridge")?;
        }
        Ok(())
    }
}

impl Drop for Bridges {
    fn drop(&mut self) {
        for b in &mut self.0 {
            crate::children::end_child(b, Duration::from_secs(2));
        }
    }
}

/// The report as a markdown table.
pub fn markdown(r: &HostsReport) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
    let row = |name: &str, p: &Percentiles| {
        format!(
            "| {name} | {} | {} | {} | {} | {} |\n",
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.p999_ns),
            us(p.max_ns),
            p.count
        )
    };
    let mut s = String::from("| one way, µs | p50 | p99 | p99.9 | max | n |\n|---|---|---|---|---|---|\n");
    s += &row("covey (robot -> bridge -> Zenoh -> bridge -> subscriber)", &r.covey);
    s += &row("covey, published in host 1 (bridge 1's age of each state)", &r.covey_published);
    s += &row("raw Zenoh, same bytes and QoS", &r.zenoh);
    s += &row("UDP, same bytes", &r.udp);
    s += &row("bridge 0: robot's publish to state in hand (wake-up)", &r.bridge_pickup);
    s += &row("bridge 0: in hand to put returned", &r.bridge_send_work);
    s += &row("bridge 0: of which its own (look to put called)", &r.bridge_send_own);
    s += &row("bridge 0: of which Zenoh's put call", &r.bridge_send_put);
    s += &row("bridge 0 put to bridge 1 arrival", &r.bridge_transit);
    s += &row("bridge 1: arrival to published and announced", &r.bridge_receive_work);
    s += &format!(
        "\ncovey / raw Zenoh p50: {:.2}; covey less raw Zenoh p50: {:.1} µs (published in host 1: {:.1} µs); \
         the bridges' own work p50: {:.1} µs; payload {} bytes for {} states; {:.0} bytes on the wire per robot per step; load {}\n",
        r.covey_over_zenoh_p50,
        r.covey_minus_zenoh_p50_us,
        r.published_minus_zenoh_p50_us,
        r.bridge_own_work_p50_us,
        r.payload_bytes,
        r.robots_per_host,
        r.wire_bytes_per_robot_step,
        r.load_average
    );
    s + &crate::hosts_fanout::markdown(&r.fanout)
}
