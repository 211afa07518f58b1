//! The bridge process: its ports (a subscriber to each local robot, the one publisher of each
//! remote robot, the Zenoh session), the handshake, the loop, and the counters at exit.

use crate::error::BridgeError;
use crate::faults::{LinkFault, LinkFaults};
use crate::freshness::Freshness;
use crate::inbound::{Admission, Inbound, ALL_STATES};
use crate::liveness::{gone_path, LocalTokens, RemoteTokens, ALIVE_ALL};
use crate::now_ns;
use crate::outbound::{Mirror, Outbound};
use crate::report::BridgeCounters;
use crate::session::{self, SessionPlan};
use crate::tls::HostFiles;
use covey_node::heartbeat::{beat_path, Heartbeat, HeartbeatWriter};
use covey_node::hosts::HostPlan;
use covey_node::links::Links;
use covey_node::{Mode, RunSpec};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use zenoh::Wait;

/// What `covey bridge` is given.
#[derive(Clone, Debug, Default)]
pub struct BridgeOptions {
    pub spec: PathBuf,
    pub host: u32,
    pub incarnation: u64,
    /// The run's certificate folder (`covey bridge-certs`); None: plain TCP.
    pub tls: Option<PathBuf>,
    /// A fault plan TOML whose `[[link]]` and `[[partition]]` tables apply.
    pub link_faults: Option<PathBuf>,
    /// Faults on every incoming link, from flags (after the file's: they win).
    pub every_link: Option<LinkFault>,
    pub seed: Option<u64>,
    /// How often the bridge looks for new local states besides being woken (0: the default;
    /// realtime every millisecond, its robots wake it when they publish; lockstep a fiftieth of
    /// the period within 50 us..1 ms).
    pub poll_us: u64,
}

/// The process name of host `h`'s bridge (its ready, beat and counters files).
pub fn process_name(h: u32) -> String {
    format!("bridge-{h}")
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The plan, the link faults and the spec, checked.
fn inputs(o: &BridgeOptions) -> Result<(RunSpec, HostPlan, LinkFaults), BridgeError> {
    let spec = RunSpec::load(&o.spec).map_err(BridgeError::Spec)?;
    let plan = spec.hosts.clone().ok_or(BridgeError::NoPlan)?;
    if let Some(h) = spec.host.filter(|&h| h != o.host) {
        return Err(BridgeError::WrongHost { given: o.host, spec: h });
    }
    let scenario = spec.scenario().map_err(|e| BridgeError::Spec(e.to_string()))?;
    plan.validate(scenario.robots())?;
    plan.host(o.host)?;
    let mut faults = match &o.link_faults {
        Some(p) => LinkFaults::load(p)?,
        None => LinkFaults::default(),
    };
    faults.links.extend(o.every_link);
    if o.seed.is_some() {
        faults.seed = o.seed;
    }
    faults.validate(plan.hosts.len())?;
    Ok((spec, plan, faults))
}

/// Serves host `o.host`'s side of a run across hosts until SIGTERM or SIGINT.
///
/// # Errors
/// Bad input (see [`BridgeError::is_bad_input`]), a port or the session cannot be opened, or
/// the handshake fails.
pub fn serve_bridge(o: &BridgeOptions) -> Result<(), BridgeError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let (spec, plan, faults) = inputs(o)?;
    // The run's settings for its bridges (a rehearsal's `[process.bridge]`, its host's CPUs), on
    // this thread, the loop's, before the Zenoh session exists: its threads, which receive the
    // other hosts' states and mirror them, start with them too.
    let applied = covey_node::rt::apply(&spec.settings.bridge);
    if !applied.complete() {
        eprintln!("bridge-{}: real-time settings partly refused: {}", o.host, applied.describe());
    }
    let scenario = spec.scenario().map_err(|e| BridgeError::Spec(e.to_string()))?;
    let me = plan.host(o.host)?.clone();
    let n = scenario.robots();
    let tls = o.tls.as_ref().map(|d| HostFiles::in_dir(d, o.host));
    if let Some(f) = &tls {
        f.check()?;
    }
    let lockstep = spec.mode == Mode::Lockstep;
    let links = Links::open(&spec.prefix(), n, &process_name(o.host))?;
    let mut owners = vec![0u32; n];
    for h in &plan.hosts {
        for &r in &h.robots {
            owners[r as usize] = h.id;
        }
    }
    let remote: Vec<u32> = (0..n as u32).filter(|r| owners[*r as usize] != o.host).collect();
    let mirror = open_mirror(&links, n, &remote, lockstep, &spec, &stop)?;
    // Lockstep: the remote robots known gone, for discovery (see `liveness`).
    let remote_tokens = if lockstep {
        let path = gone_path(&spec.dir, o.host);
        Some(Arc::new(Mutex::new(RemoteTokens::new(o.host, owners.clone(), path)?)))
    } else {
        None
    };
    let admission = Admission {
        me: o.host,
        owners,
        hosts: plan.hosts.len(),
        region: scenario.region.clone(),
        basis_len: scenario.basis.len(),
    };
    let inbound = Arc::new(Mutex::new(Inbound::new(admission, faults, mirror)));
    let mut out = Outbound::open(&links, &me.robots, lockstep)?;
    let zplan = SessionPlan {
        me: o.host,
        hosts: plan.hosts.len(),
        listen: me.listen.clone(),
        connect: me.connect.clone(),
        tls,
    };
    let zsession = session::open(&zplan)?;
    let publisher = session::state_publisher(&zsession, o.host, lockstep)?;
    let sink = Arc::clone(&inbound);
    let _subscriber = zsession
        .declare_subscriber(ALL_STATES)
        .allowed_origin(zenoh::sample::Locality::Remote)
        .callback(move |sample| {
            let now = now_ns();
            let bytes = sample.payload().to_bytes();
            lock(&sink).receive(sample.key_expr().as_str(), &bytes, now);
        })
        .wait()
        .map_err(|e| session::SessionError::Declare { what: "subscriber", detail: e.to_string() })?;
    let _alive = match &remote_tokens {
        Some(tokens) => Some(follow_tokens(&zsession, Arc::clone(tokens), Arc::clone(&inbound))?),
        None => None,
    };
    let mut local_tokens =
        if lockstep { Some(LocalTokens::declare(&zsession, o.host, &me.robots)?) } else { None };
    let name = process_name(o.host);
    let mut beat = HeartbeatWriter::create(&beat_path(&spec.dir, &name))?;
    let start_ns = spec.handshake(&name).map_err(BridgeError::Handshake)?;
    {
        let mut i = lock(&inbound);
        i.start_ns = start_ns;
        // Late means older than a period only where there is one (realtime).
        i.period_ns = if lockstep { 0 } else { spec.rate.ns() };
        i.backfill = lockstep;
        if !lockstep {
            let owners = i.admission.owners.clone();
            i.freshness = Some(Freshness::new(owners, plan.hosts.len(), o.host, scenario.steps));
        }
    }
    // Realtime: a local robot's publish wakes the loop (`PublishWake`); it looks on its own only
    // every millisecond, for the freshness samples' sake (delayed states set their own time).
    let poll_ns = match o.poll_us {
        0 if lockstep => (spec.rate.ns() / 50).clamp(50_000, 1_000_000),
        0 => 1_000_000,
        us => us * 1000,
    };
    let mut last_beat = 0u64;
    let mut failure = None;
    while !stop.load(Ordering::Relaxed) {
        let now = now_ns();
        let next_due = {
            let mut i = lock(&inbound);
            i.release(now);
            i.next_due()
        };
        if let Err(e) = out.drain_and_send(&publisher, o.host, now) {
            failure = Some(e);
            break;
        }
        if let Some(t) = &mut local_tokens {
            t.look(out.newest(), now);
        }
        if let Some(tokens) = &remote_tokens {
            // Discovery logs a robot that leaves for it (finished robots' tokens go too at the
            // end, and change nothing there).
            let mut t = lock(tokens);
            if t.settle(now) {
                if let Err(e) = t.write() {
                    eprintln!("bridge-{}: cannot write the list of gone robots: {e}", o.host);
                }
            }
        }
        if !lockstep {
            let mut i = lock(&inbound);
            if let Some(f) = &mut i.freshness {
                for (&r, s) in me.robots.iter().zip(out.newest()) {
                    if let Some(s) = s {
                        f.saw(r, s.step, s.publish_time_ns);
                    }
                }
                f.sample(now_ns());
            }
        }
        if now > last_beat + 1_000_000_000 {
            last_beat = now;
            let _ = beat.write(&heartbeat(&lock(&inbound), &out, o.incarnation, now));
        }
        let mut wait = out.wait_hint(now).map_or(poll_ns, |w| w.min(poll_ns));
        if let Some(due) = next_due {
            wait = wait.min(due.saturating_sub(now_ns()));
        }
        out.wait(Duration::from_nanos(wait.max(1_000)));
    }
    // What the bridge recorded goes to disk first, then Zenoh is let go within a bound: its
    // close can be slow (`CLOSE_WAIT`), and the callbacks that still run meanwhile change
    // nothing that was saved.
    let mut counters = {
        let mut i = lock(&inbound);
        BridgeCounters::gather(&mut i, &out, o.host, o.incarnation)
    };
    counters.process.rt = Some(applied);
    let _ = beat.write(&heartbeat(&lock(&inbound), &out, o.incarnation, now_ns()));
    let saved = counters.save(&spec.counters_path(&name));
    close_within(CLOSE_WAIT, o.host, move || {
        drop((_subscriber, _alive, local_tokens, publisher));
        zsession.close().wait()
    });
    saved?;
    failure.map_or(Ok(()), Err)
}

/// How long the bridge waits for its Zenoh session to close at exit. Zenoh's close first waits
/// for its connection attempts to end and only then says goodbye on the links; an attempt over
/// QUIC to a host whose bridge is already gone waits out Zenoh's 10 s open timeout (nothing
/// answers or refuses a UDP datagram there, where a TCP connect is refused at once), so a
/// secured bridge whose peer ended first outlived its launcher's 5 s grace and was SIGKILLed.
pub const CLOSE_WAIT: Duration = Duration::from_secs(2);

/// Runs `close` (the undeclarations and the session's close) on a thread of its own and waits
/// for it at most `wait`; a close still under way then is left to the process's exit (the
/// peers' leases end those links), said on stderr.
fn close_within(wait: Duration, host: u32, close: impl FnOnce() -> zenoh::Result<()> + Send + 'static) {
    let started = std::time::Instant::now();
    let (done, closed) = std::sync::mpsc::channel();
    let spawned = std::thread::Builder::new().name("zenoh-close".into()).spawn(move || {
        let _ = done.send(close().map_err(|e| e.to_string()));
    });
    if let Err(e) = spawned {
        // The closure went with the failed spawn, and dropping the session closed it.
        eprintln!("bridge-{host}: no thread to close the Zenoh session on ({e}); it was dropped");
        return;
    }
    match closed.recv_timeout(wait) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => eprintln!("bridge-{host}: the Zenoh session did not close cleanly: {e}"),
        Err(_) => eprintln!(
            "bridge-{host}: the Zenoh session was still closing after {:.1} s (a connection \
             attempt to a host that is gone); exiting without waiting for it",
            started.elapsed().as_secs_f64()
        ),
    }
}

/// The one publisher of each remote robot's service. A restarted bridge finds its killed
/// predecessor's publishers there until that dead node is cleaned up (the supervisor does it off
/// its loop; under load it was not done by the restart, 1 s later: "cannot open the publisher of
/// robot 0: ExceedsMaxSupportedPublishers", exit 1), so, as a restarted robot or discovery does,
/// it removes dead nodes and tries again until the run's connect timeout.
fn open_mirror(
    links: &Links,
    robots: usize,
    remote: &[u32],
    lockstep: bool,
    spec: &RunSpec,
    stop: &AtomicBool,
) -> Result<Mirror, BridgeError> {
    let until = now_ns() + (spec.connect_timeout_s * 1e9) as u64;
    loop {
        match Mirror::open(links, robots, remote, lockstep) {
            Ok(m) => return Ok(m),
            Err(e) if now_ns() > until || stop.load(Ordering::Relaxed) => return Err(e),
            Err(_) => {
                links.cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// Follows the other hosts' robots' liveliness tokens into `tokens` (the loop settles the list
/// file); refusals are counted with the states' (`counts`).
fn follow_tokens<S: crate::inbound::Sink + Send + 'static>(
    zsession: &zenoh::Session,
    tokens: Arc<Mutex<RemoteTokens>>,
    counts: Arc<Mutex<Inbound<S>>>,
) -> Result<zenoh::pubsub::Subscriber<()>, session::SessionError> {
    zsession
        .liveliness()
        .declare_subscriber(ALIVE_ALL)
        .history(true)
        .callback(move |sample| {
            let alive = sample.kind() == zenoh::sample::SampleKind::Put;
            if let Err(why) = lock(&tokens).saw(sample.key_expr().as_str(), alive, now_ns()) {
                lock(&counts).counters.reject(why);
            }
        })
        .wait()
        .map_err(|e| session::SessionError::Declare { what: "liveliness subscriber", detail: e.to_string() })
}

fn heartbeat<S: crate::inbound::Sink>(
    i: &Inbound<S>,
    out: &Outbound,
    incarnation: u64,
    now: u64,
) -> Heartbeat {
    Heartbeat {
        time_ns: now,
        pid: std::process::id(),
        steps: out.batches,
        tick: out.batches,
        samples_sent: out.states,
        samples_received: i.counters.samples_received,
        samples_missed: i.counters.samples_missed,
        samples_rejected: i.counters.rejected_total(),
        subscriptions: out.subscriptions() as u64,
        neighbours: i.links.iter().filter(|l| l.batches > 0).count() as u64,
        incarnation,
        ..Heartbeat::default()
    }
}

/// `covey bridge-certs`: the run's certificates for every host of the plan in `spec`.
///
/// # Errors
/// The spec has no plan, the folder exists, or a file cannot be written.
pub fn make_certs(spec: &std::path::Path, dir: &std::path::Path) -> Result<(), BridgeError> {
    let spec = RunSpec::load(spec).map_err(BridgeError::Spec)?;
    let plan = spec.hosts.ok_or(BridgeError::NoPlan)?;
    crate::tls::make_run_certificates(&plan, dir)?;
    Ok(())
}
