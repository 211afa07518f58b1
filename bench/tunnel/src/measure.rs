//! `covey-tunnel-bench run`: the one-way latency of robot states through iceoryx2's Zenoh
//! tunnel, between two network namespaces, the way `covey bench --hosts` measures covey's path
//! (bench/src/hosts.rs): this process publishes `robots` real state samples a tick in host 0's
//! iceoryx2 domain (covey's state service settings, `covey_node::links`), 2 ms apart; host 0's
//! tunnel (in namespace h0) sends them over Zenoh to host 1's (in h1), which publishes them in
//! host 1's domain; this process, as a neighbour there looking every 20 us, reads them. One way
//! = the read's CLOCK_MONOTONIC minus the publish time in the sample (the namespaces share the
//! clock, so no round trip is halved). The processes' iceoryx2 domains are told apart by prefix;
//! only the tunnels cross the namespaces.

use crate::args::Args;
use crate::error::Error;
use crate::pair::Pair;
use crate::tunnel::{TunnelStats, Wake};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, Percentiles};
use covey_node::links::{Links, Local, StatePublisher, StateSubscriber, WakeNotifier, STATE_BUFFER};
use covey_node::transport::RunPrefix;
use covey_wire::{RobotStateSample, ServiceNames};
use nix::sys::signal::Signal;
use nix::unistd::Pid;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// What every case runs.
#[derive(Clone, Copy, Debug)]
struct Plan {
    ticks: u32,
    interval_us: u64,
    robots: u32,
    /// Publisher slots of each robot's state service (covey's is 1; the tunnel needs one).
    max_publishers: usize,
}

/// What one case (one way of waking the tunnels) measured.
#[derive(Clone, Debug, Serialize)]
pub struct TunnelReport {
    pub wake: &'static str,
    pub date_utc_s: u64,
    pub load_start: String,
    pub load_end: String,
    pub robots: u32,
    pub ticks: u32,
    pub interval_us: u64,
    pub max_publishers: usize,
    /// The tick's last robot's state (as `covey bench --hosts`' covey case reads it).
    pub last_robot: Percentiles,
    /// Every robot's state.
    pub every_state: Percentiles,
    /// States that had not arrived 100 ms after their tick.
    pub missing: u64,
    /// Bytes of one state sample in shared memory (what the tunnel carries per state).
    pub sample_bytes: usize,
    /// Bytes host 0's veth sent per robot per tick (Zenoh, TCP and IP headers included).
    pub wire_bytes_per_robot_step: f64,
    /// Host 0's and host 1's tunnel: how long their discoveries and propagations took.
    pub tunnels: Vec<TunnelStats>,
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

fn state(id: u32, tick: u64) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, 9);
    s.position = [0.5, 0.5];
    s.estimate[..9].fill(0.1);
    s.step = tick;
    s.sequence = tick;
    s
}

/// The tunnels and the domains of one case; dropping it stops the tunnels (SIGTERM, then
/// SIGKILL after 5 s, by pid) and removes both prefixes' shared memory.
struct Case {
    children: Vec<(String, Child)>,
    prefixes: [RunPrefix; 2],
}

impl Case {
    fn stop(&mut self) -> Result<(), Error> {
        let mut failed = None;
        for (_, c) in &self.children {
            let _ = signal(c.id(), Signal::SIGTERM);
        }
        for (what, mut c) in self.children.drain(..) {
            let until = monotonic_ns() + 5_000_000_000;
            let status = loop {
                match c.try_wait() {
                    Ok(Some(s)) => break Some(s),
                    Ok(None) if monotonic_ns() < until => std::thread::sleep(Duration::from_millis(20)),
                    _ => {
                        let _ = c.kill();
                        let _ = c.wait();
                        break None;
                    }
                }
            };
            if !status.is_some_and(|s| s.success()) && failed.is_none() {
                failed = Some(Error::Peer { what, detail: format!("ended with {status:?} (see its log)") });
            }
        }
        failed.map_or(Ok(()), Err)
    }
}

impl Drop for Case {
    fn drop(&mut self) {
        let _ = self.stop();
        for p in &self.prefixes {
            p.remove_resources();
        }
    }
}

fn signal(pid: u32, sig: Signal) -> nix::Result<()> {
    nix::sys::signal::kill(Pid::from_raw(pid as i32), sig)
}

fn stats_path(out: &Path, h: usize) -> PathBuf {
    out.join(format!("tunnel-{h}.stats.json"))
}

/// Starts `covey-tunnel-bench tunnel` in namespace `ns` and waits for its ready file.
fn start_tunnel(case: &mut Case, ns: &str, args: Vec<String>, out: &Path, h: usize) -> Result<(), Error> {
    let exe = std::env::current_exe().map_err(Error::setup("this program's path"))?;
    let ready = out.join(format!("tunnel-{h}.ready"));
    let _ = std::fs::remove_file(&ready);
    let log_path = out.join(format!("tunnel-{h}.log"));
    let log = std::fs::File::create(&log_path)
        .map_err(|source| Error::Output { path: log_path.display().to_string(), source })?;
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(&exe).arg("tunnel").args(&args);
    c.args(["--stats".to_string(), stats_path(out, h).display().to_string()]);
    c.args(["--ready".to_string(), ready.display().to_string()]);
    c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    let what = format!("host {h}'s tunnel");
    let child = c.spawn().map_err(|e| Error::Peer { what: what.clone(), detail: e.to_string() })?;
    case.children.push((what.clone(), child));
    let until = monotonic_ns() + 30_000_000_000;
    while !ready.exists() {
        let (_, child) = case.children.last_mut().expect("just pushed");
        if monotonic_ns() > until || child.try_wait().ok().flatten().is_some() {
            let _ = std::fs::remove_file(&ready);
            return Err(Error::Peer {
                what,
                detail: format!("not ready in 30 s (see {})", log_path.display()),
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = std::fs::remove_file(&ready);
    Ok(())
}

/// Opens robot `r`'s state service in host 1's domain once host 1's tunnel has mirrored it
/// (opened as it is, so the mirror's settings, the tunnel's defaults, are not contested).
fn mirrored(there: &Links<Local>, r: u32, stop: &AtomicBool) -> Result<StateSubscriber<Local>, Error> {
    let name = ServiceNames::robot_state(r).map_err(Error::setup("a state service's name"))?;
    let until = monotonic_ns() + 30_000_000_000;
    loop {
        let opened = there.node.service_builder(&name).publish_subscribe::<RobotStateSample>().open();
        if let Ok(service) = opened {
            return service
                .subscriber_builder()
                .create()
                .map_err(Error::setup("a mirrored state's subscriber"));
        }
        if stop.load(Ordering::Relaxed) {
            return Err(Error::Interrupted);
        }
        if monotonic_ns() > until {
            return Err(Error::Peer {
                what: "host 1's tunnel".into(),
                detail: format!(
                    "robot {r}'s state service was not mirrored in 30 s (see tunnel-*.log; with one \
                     publisher slot the tunnel cannot open its own publisher and bridges nothing)"
                ),
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Robot `r`'s state service in host 0's domain with covey's settings (`covey_node::links`:
/// history 2, a buffer of 8, covey's subscriber and node slots), but `max_publishers`
/// publishers: the tunnel opens a publisher of its own on every service it bridges (its ports
/// go both ways), so covey's one publisher a robot (1, the robot's ownership of its service)
/// leaves the tunnel none and the service is not bridged (`--max-publishers 1` shows it).
fn state_publisher(here: &Links<Local>, r: u32, plan: &Plan) -> Result<StatePublisher<Local>, Error> {
    let name = ServiceNames::robot_state(r).map_err(Error::setup("a state service's name"))?;
    let ports = plan.robots as usize + 8;
    here.node
        .service_builder(&name)
        .publish_subscribe::<RobotStateSample>()
        .max_publishers(plan.max_publishers)
        .max_subscribers(here.state_subscribers())
        .max_nodes(2 * ports + 4)
        .history_size(2)
        .subscriber_max_buffer_size(STATE_BUFFER)
        .create()
        .map_err(Error::setup(format!("robot {r}'s state service")))?
        .publisher_builder()
        .create()
        .map_err(Error::setup(format!("robot {r}'s publisher")))
}

struct Ports {
    publishers: Vec<StatePublisher<Local>>,
    wakers: Vec<WakeNotifier<Local>>,
    subscribers: Vec<StateSubscriber<Local>>,
}

impl Ports {
    /// Publishes every robot's state of `tick` (and wakes the tunnel, when it is reactive).
    fn publish(&self, tick: u64) -> Result<(), Error> {
        for (r, p) in self.publishers.iter().enumerate() {
            let mut s = state(r as u32, tick);
            s.publish_time_ns = monotonic_ns();
            p.send_copy(s).map_err(Error::setup("a robot's publish"))?;
            if let Some(w) = self.wakers.get(r) {
                w.notify().map_err(Error::setup("a robot's wake"))?;
            }
        }
        Ok(())
    }

    /// Looks every 20 us for up to 100 ms until every robot's state of `tick` is in; returns
    /// each robot's one way (None: not in).
    fn read(&self, tick: u64) -> Vec<Option<u64>> {
        let mut got = vec![None; self.subscribers.len()];
        let until = monotonic_ns() + 100_000_000;
        while monotonic_ns() < until && got.iter().any(Option::is_none) {
            std::thread::sleep(Duration::from_micros(20));
            for (r, s) in self.subscribers.iter().enumerate() {
                while let Ok(Some(sample)) = s.receive() {
                    if sample.payload().step == tick && got[r].is_none() {
                        got[r] = Some(monotonic_ns().saturating_sub(sample.payload().publish_time_ns));
                    }
                }
            }
        }
        got
    }
}

/// One case: fresh namespaces, domains and tunnels woken by `wake`.
fn measure(wake: Wake, plan: &Plan, out: &Path, stop: &AtomicBool) -> Result<TunnelReport, Error> {
    let Plan { ticks, interval_us, robots, max_publishers } = *plan;
    let load_start = load();
    let stem = format!("cvy{}xt{:05}", std::process::id(), monotonic_ns() % 100_000);
    let pair = Pair::new(&stem)?;
    let prefixes = [0, 1].map(|h| RunPrefix::parse(&format!("{stem}h{h}_")).expect("a covey prefix"));
    let mut case = Case { children: Vec::new(), prefixes: prefixes.clone() };
    let n = robots as usize;
    let common = |h: usize| {
        let mut v =
            vec!["--prefix".into(), prefixes[h].as_str().into(), "--robots".into(), robots.to_string()];
        v.extend(["--wake".into(), wake.name().into()]);
        v
    };
    let endpoint = format!("tcp/{}:7447", pair.addresses[1]);
    // A woken tunnel that misses its wake-up sleeps until its idle limit: host 0's 100 ms and
    // host 1's 70 ms tell from a stall's length which one it was.
    let mut b = common(1);
    b.extend(["--listen".into(), endpoint.clone(), "--idle-ms".into(), "70".into()]);
    start_tunnel(&mut case, &pair.ns[1], b, out, 1)?;
    let mut a = common(0);
    a.extend(["--connect".into(), endpoint, "--idle-ms".into(), "100".into()]);
    if wake != Wake::Poll {
        a.extend(["--wakes".into(), robots.to_string()]);
    }
    start_tunnel(&mut case, &pair.ns[0], a, out, 0)?;

    let here =
        Links::<Local>::open_as(&prefixes[0], n, "bench-robots").map_err(Error::setup("host 0's node"))?;
    let there =
        Links::<Local>::open_as(&prefixes[1], n, "bench-neighbour").map_err(Error::setup("host 1's node"))?;
    let publishers = (0..robots).map(|r| state_publisher(&here, r, plan)).collect::<Result<Vec<_>, _>>();
    let wakers = match wake {
        Wake::Reactive | Wake::Woken => {
            (0..robots).map(|r| here.robot_waker(r)).collect::<Result<Vec<_>, _>>()
        }
        Wake::Poll => Ok(Vec::new()),
    };
    let mut ports = Ports {
        publishers: publishers?,
        wakers: wakers.map_err(Error::setup("a robot's wake"))?,
        subscribers: Vec::new(),
    };
    // Host 0's tunnel finds the services at its next discovery; tick 0 wakes it.
    ports.publish(0)?;
    for r in 0..robots {
        ports.subscribers.push(mirrored(&there, r, stop)?);
    }
    // Until the first state comes through: Zenoh's channel subscriber is declared after the
    // mirror, and puts made before host 0 heard of it reach nobody.
    let until = monotonic_ns() + 30_000_000_000;
    while ports.read(0).iter().any(Option::is_none) {
        if stop.load(Ordering::Relaxed) {
            return Err(Error::Interrupted);
        }
        if monotonic_ns() > until {
            return Err(Error::Peer {
                what: "the tunnel".into(),
                detail: "no state came through in 30 s".into(),
            });
        }
        ports.publish(0)?;
    }
    std::thread::sleep(Duration::from_millis(300));
    let _ = ports.read(u64::MAX);

    let tx_before = pair.tx_bytes(0);
    let (mut last, mut every, mut missing) = (NanosHistogram::default(), NanosHistogram::default(), 0);
    // Every state's one way (empty: not in after 100 ms), to see when losses and stalls happen.
    let mut csv = String::from("tick,robot,one_way_ns\n");
    for tick in 1..=u64::from(ticks) {
        if stop.load(Ordering::Relaxed) {
            return Err(Error::Interrupted);
        }
        ports.publish(tick)?;
        let got = ports.read(tick);
        for (r, g) in got.iter().enumerate() {
            csv += &format!("{tick},{r},{}\n", g.map_or(String::new(), |ns| ns.to_string()));
            match g {
                Some(ns) => {
                    every.record(*ns);
                    if r + 1 == n {
                        last.record(*ns);
                    }
                }
                None => missing += 1,
            }
        }
        std::thread::sleep(Duration::from_micros(interval_us));
    }
    let tx_bytes = pair.tx_bytes(0).saturating_sub(tx_before);
    let csv_path = out.join(format!("{}-states.csv", wake.name()));
    std::fs::write(&csv_path, csv)
        .map_err(|source| Error::Output { path: csv_path.display().to_string(), source })?;
    drop(ports);
    drop((here, there));
    case.stop()?;
    drop(case);
    drop(pair);
    let mut tunnels = Vec::new();
    for h in 0..2 {
        let path = stats_path(out, h);
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let _ = std::fs::remove_file(&path);
        tunnels.push(serde_json::from_str(&text).map_err(|e| Error::Peer {
            what: format!("host {h}'s tunnel"),
            detail: format!("no stats in {}: {e}", path.display()),
        })?);
    }
    Ok(TunnelReport {
        wake: wake.name(),
        date_utc_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        load_start,
        load_end: load(),
        robots,
        ticks,
        interval_us,
        max_publishers,
        last_robot: last.summary(),
        every_state: every.summary(),
        missing,
        sample_bytes: std::mem::size_of::<RobotStateSample>(),
        wire_bytes_per_robot_step: tx_bytes as f64 / (f64::from(ticks) * f64::from(robots)),
        tunnels,
    })
}

/// The reports as a markdown table (microseconds).
pub fn markdown(reports: &[TunnelReport]) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
    let mut s = String::from("| one way, µs | p50 | p99 | p99.9 | max | n | missing | wire B/robot/step |\n");
    s += "|---|---|---|---|---|---|---|---|\n";
    for r in reports {
        for (what, p) in [("last robot", &r.last_robot), ("every state", &r.every_state)] {
            s += &format!(
                "| iceoryx2 tunnel ({}), {what} | {} | {} | {} | {} | {} | {} | {:.0} |\n",
                r.wake,
                us(p.p50_ns),
                us(p.p99_ns),
                us(p.p999_ns),
                us(p.max_ns),
                p.count,
                r.missing,
                r.wire_bytes_per_robot_step
            );
        }
    }
    s += "\n| the tunnels' calls, µs | discover p50 | discover p99 | propagate p50 | propagate p99 | calls |\n";
    s += "|---|---|---|---|---|---|\n";
    for r in reports {
        for (h, t) in r.tunnels.iter().enumerate() {
            s += &format!(
                "| {} host {h} | {} | {} | {} | {} | {} + {} |\n",
                r.wake,
                us(t.discover.p50_ns),
                us(t.discover.p99_ns),
                us(t.propagate.p50_ns),
                us(t.propagate.p99_ns),
                t.discover.count,
                t.propagate.count
            );
        }
    }
    if let Some(r) = reports.first() {
        s += &format!(
            "\n{} robots, {} ticks {} us apart, {} bytes a state, {} publisher slots a state service; \
             load {} at the start, {} at the end\n",
            r.robots,
            r.ticks,
            r.interval_us,
            r.sample_bytes,
            r.max_publishers,
            r.load_start,
            reports.last().map_or("", |l| l.load_end.as_str())
        );
    }
    s
}

/// `covey-tunnel-bench run`.
pub fn main(argv: &[String]) -> Result<(), Error> {
    let a = Args::parse(argv, &["out", "ticks", "interval-us", "robots", "wake", "max-publishers"])?;
    let out = PathBuf::from(a.required("out")?);
    let ticks: u32 = a.number("ticks", 2000)?;
    let interval_us: u64 = a.number("interval-us", 2000)?;
    let robots: u32 = a.number("robots", 10)?;
    let max_publishers: usize = a.number("max-publishers", 2)?;
    if ticks == 0 || robots == 0 || max_publishers == 0 {
        return Err(Error::Usage("--ticks, --robots and --max-publishers must be at least 1".into()));
    }
    let wakes = match a.text("wake").unwrap_or("all") {
        "all" => Wake::ALL.to_vec(),
        w => vec![Wake::parse(w)
            .map_err(|_| Error::Usage(format!("--wake `{w}` is none of reactive, woken, poll, all")))?],
    };
    std::fs::create_dir_all(&out)
        .map_err(|source| Error::Output { path: out.display().to_string(), source })?;
    let stop = Arc::new(AtomicBool::new(false));
    for s in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(s, Arc::clone(&stop)).map_err(Error::setup("the signal handlers"))?;
    }
    let mut reports = Vec::new();
    for w in wakes {
        let plan = Plan { ticks, interval_us, robots, max_publishers };
        reports.push(measure(w, &plan, &out, &stop)?);
    }
    let write = |name: &str, text: String| {
        let path = out.join(name);
        std::fs::write(&path, text)
            .map_err(|source| Error::Output { path: path.display().to_string(), source })
    };
    write("tunnel.json", serde_json::to_string_pretty(&reports).expect("a report serialises"))?;
    let md = markdown(&reports);
    write("tunnel.md", md.clone())?;
    print!("{md}");
    Ok(())
}
