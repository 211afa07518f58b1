//! One host's tunnel: an iceoryx2 `Link` over iceoryx2's `Tunnel` backend with the Zenoh
//! carrier, in the host's iceoryx2 domain (its covey prefix), bridging the robots' state
//! services only. The library is embedded as its README shows (the `iox2` tunnel command runs
//! the same `Link`), so one build serves the bench.
//!
//! Three ways to run it (`--wake`):
//! - `reactive`: as `iox2-link-tunnel-zenoh --reactive --listener covey/robot/<i>/wake ...`: a
//!   WaitSet on the tunnel's own wake (Zenoh arrivals and offers) and on the robots' wake
//!   events (`--wakes R`: each robot notifies its event after publishing), and every wake-up
//!   runs one discovery and one propagation, as the command does;
//! - `woken`: the same wake-ups, each running a propagation only, and a discovery every 100 ms
//!   (what the library allows an embedding program; a discovery lists the local services);
//! - `poll`: a propagation every `--poll-us` (50, as covey's bridge looks in `covey bench
//!   --hosts`), a discovery every 100 ms.

use crate::args::Args;
use crate::error::Error;
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, Percentiles};
use covey_node::links::{Links, Local};
use covey_node::transport::RunPrefix;
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

type ZenohTunnel = Link<ipc::Service, Tunnel<ZenohCarrier>>;

/// How a tunnel is woken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// As the command: every wake-up runs a discovery and a propagation.
    Reactive,
    /// The same wake-ups, each a propagation only; a discovery every 100 ms.
    Woken,
    /// A propagation every `--poll-us`, a discovery every 100 ms.
    Poll,
}

impl Wake {
    pub const ALL: [Wake; 3] = [Wake::Reactive, Wake::Woken, Wake::Poll];

    pub fn parse(s: &str) -> Result<Wake, Error> {
        Wake::ALL
            .into_iter()
            .find(|w| w.name() == s)
            .ok_or_else(|| Error::Usage(format!("--wake `{s}` is none of reactive, woken, poll")))
    }

    pub fn name(self) -> &'static str {
        match self {
            Wake::Reactive => "reactive",
            Wake::Woken => "woken",
            Wake::Poll => "poll",
        }
    }
}

/// How long the tunnel's calls took, written at its end (`--stats FILE`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TunnelStats {
    /// `Link::discover` (lists the local services, the peers' offers; opens and closes bridges).
    pub discover: Percentiles,
    /// `Link::propagate` (every bridge both ways), empty calls included.
    pub propagate: Percentiles,
}

/// Times the tunnel's two calls.
#[derive(Default)]
struct Timed {
    discover: NanosHistogram,
    propagate: NanosHistogram,
}

impl Timed {
    fn discover(&mut self, tunnel: &mut ZenohTunnel) -> Result<(), Error> {
        let t = monotonic_ns();
        tunnel.discover().map_err(Error::setup("the tunnel's discovery"))?;
        self.discover.record(monotonic_ns().saturating_sub(t));
        Ok(())
    }

    fn propagate(&mut self, tunnel: &mut ZenohTunnel) -> Result<(), Error> {
        let t = monotonic_ns();
        tunnel.propagate().map_err(Error::setup("the tunnel's propagation"))?;
        self.propagate.record(monotonic_ns().saturating_sub(t));
        Ok(())
    }

    fn spin(&mut self, tunnel: &mut ZenohTunnel) -> Result<(), Error> {
        self.discover(tunnel)?;
        self.propagate(tunnel)
    }
}

/// How often a polled or `woken` tunnel (and an idle reactive one) runs a discovery.
const DISCOVERY_EVERY: Duration = Duration::from_millis(100);

/// The carrier's Zenoh session: peer mode on explicit endpoints, no scouting (the namespaces'
/// link is the only way between the hosts), retrying a connect as covey's bridge does.
fn zenoh_config(listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Config, Error> {
    let mut c = zenoh::Config::default();
    let endpoints = |e: Option<&str>| serde_json::to_string(&e.into_iter().collect::<Vec<_>>());
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", endpoints(listen).expect("strings serialise")),
        ("connect/endpoints", endpoints(connect).expect("strings serialise")),
        ("connect/timeout_ms", "-1".into()),
        ("connect/exit_on_failure", "false".into()),
        ("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("open/return_conditions/connect_scouted", "false".into()),
    ];
    for (key, value) in settings {
        c.insert_json5(key, &value)
            .map_err(|e| Error::Setup { what: format!("the Zenoh key {key}"), detail: e.to_string() })?;
    }
    Ok(c)
}

/// `covey-tunnel-bench tunnel`: runs until SIGTERM or SIGINT.
pub fn main(argv: &[String]) -> Result<(), Error> {
    let a = Args::parse(
        argv,
        &["prefix", "robots", "listen", "connect", "wake", "wakes", "poll-us", "ready", "stats", "idle-ms"],
    )?;
    let prefix = RunPrefix::parse(a.required("prefix")?).map_err(Error::Usage)?;
    let robots: usize = a.number("robots", 10)?;
    let wakes: u32 = a.number("wakes", 0)?;
    let wake = Wake::parse(a.text("wake").unwrap_or("reactive"))?;
    let poll = Duration::from_micros(a.number("poll-us", 50)?);
    // The longest a woken tunnel sleeps without a wake-up (then it runs as if woken).
    let idle = Duration::from_millis(a.number("idle-ms", 100)?);
    let stop = Arc::new(AtomicBool::new(false));
    for s in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(s, Arc::clone(&stop)).map_err(Error::setup("the signal handlers"))?;
    }

    let config = prefix.config(robots);
    let node = NodeBuilder::new()
        .name(&NodeName::new("tunnel").map_err(Error::setup("the node name"))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(Error::setup("the tunnel's node"))?;
    let carrier = ZenohCarrier::create(zenoh_config(a.text("listen"), a.text("connect"))?)
        .map_err(Error::setup("the Zenoh carrier"))?;
    // Only the robots' states: the wake events stay local.
    let mut tunnel = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(|name: &ServiceName| name.as_str().ends_with("/state"));

    // The robots' wake events, each created here with its one listener (covey's settings).
    let events =
        Links::<Local>::open_as(&prefix, robots, "tunnel-wakes").map_err(Error::setup("the wakes' node"))?;
    let robot_wakes = (0..wakes)
        .map(|r| events.robot_wake(r))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Error::setup("a robot's wake"))?;

    let mut timed = Timed::default();
    timed.spin(&mut tunnel)?;
    let ready = |path: Option<&str>| match path {
        Some(p) => std::fs::write(p, "ready\n").map_err(|source| Error::Output { path: p.into(), source }),
        None => Ok(()),
    };
    let mut discovered = Instant::now();
    match wake {
        Wake::Reactive | Wake::Woken => {
            let own = tunnel.listener().map_err(Error::setup("the tunnel's listener"))?;
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(Error::setup("the wait set"))?;
            let mut guards =
                vec![ws.attach_notification(&own).map_err(Error::setup("the tunnel's listener"))?];
            for w in &robot_wakes {
                guards.push(ws.attach_notification(w).map_err(Error::setup("a robot's wake"))?);
            }
            ready(a.text("ready"))?;
            while !stop.load(Ordering::Relaxed) {
                ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, idle)
                    .map_err(Error::setup("the wait set's wait"))?;
                let _ = own.try_wait(|_| {});
                for w in &robot_wakes {
                    let _ = w.try_wait(|_| {});
                }
                if wake == Wake::Reactive {
                    timed.spin(&mut tunnel)?;
                } else {
                    if discovered.elapsed() >= DISCOVERY_EVERY {
                        timed.discover(&mut tunnel)?;
                        discovered = Instant::now();
                    }
                    timed.propagate(&mut tunnel)?;
                }
            }
            drop(guards);
        }
        Wake::Poll => {
            ready(a.text("ready"))?;
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(poll);
                if discovered.elapsed() >= DISCOVERY_EVERY {
                    timed.discover(&mut tunnel)?;
                    discovered = Instant::now();
                }
                timed.propagate(&mut tunnel)?;
            }
        }
    }
    if let Some(p) = a.text("stats") {
        let stats = TunnelStats { discover: timed.discover.summary(), propagate: timed.propagate.summary() };
        let text = serde_json::to_string(&stats).expect("stats serialise");
        std::fs::write(p, text).map_err(|source| Error::Output { path: p.into(), source })?;
    }
    Ok(())
}
