//! The bridge's Zenoh session: peer mode on explicit endpoints (no multicast scouting, no
//! gossip: a host talks to the hosts the plan names and to no one else), reconnecting in the
//! background, and with the run's certificates QUIC (TLS 1.3) with mutual authentication plus
//! access control: a peer may publish only on its own host's state key, and only a peer whose
//! certificate the run's CA signed gets a link at all.
//!
//! The QoS of the states (a control loop's data: the newest matters, a late one is worthless):
//! express (not held back to fill a batch), real-time priority, and in realtime mode dropped on
//! congestion rather than blocking the bridge. Lockstep blocks instead: a dropped state there
//! would stall every neighbour of the robot for its wait and change the run's bits.

use crate::inbound::{state_key, ALL_STATES};
use crate::liveness::ALIVE_ALL;
use crate::tls::{host_name, HostFiles};
use serde::Serialize;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// Why the Zenoh session could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("the Zenoh configuration key {key} was refused: {detail}")]
    Config { key: &'static str, detail: String },
    #[error("cannot open the Zenoh session: {0}")]
    Open(String),
    #[error("cannot declare the Zenoh {what}: {detail}")]
    Declare { what: &'static str, detail: String },
}

/// What the session needs from the plan.
#[derive(Clone, Debug)]
pub struct SessionPlan {
    pub me: u32,
    pub hosts: usize,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// The run's certificates for this host (None: plain TCP, no authentication).
    pub tls: Option<HostFiles>,
}

/// Zenoh's lease (its default): nothing heard from a host this long (not even a keep-alive) and
/// its session is gone, and in lockstep with it its robots' liveliness tokens (`liveness`).
pub const LEASE_MS: u64 = 10_000;
/// A keep-alive every 250 ms when a link is idle; also how long a closing transport waits to
/// flush what it still holds (Zenoh's default is a quarter of the lease: 2.5 s).
pub const KEEP_ALIVE_MS: u64 = 250;
/// The first reconnection after a link failed waits this long: past the flush above, so that the
/// failed transport is gone and the new link makes a transport of its own (see [`config`]).
pub const RECONNECT_FIRST_MS: i64 = 500;
/// Batches Zenoh's real-time priority may hold (its maximum; its default is 2).
pub const REAL_TIME_QUEUE: usize = 16;

/// `tcp/a:p` (or `tls/a:p`) as `quic/a:p` when the run is secured (see [`config`]).
pub fn secured(endpoint: &str, tls: bool) -> String {
    match endpoint.strip_prefix("tcp/").or_else(|| endpoint.strip_prefix("tls/")) {
        Some(rest) if tls => format!("quic/{rest}"),
        _ => endpoint.to_string(),
    }
}

fn set(c: &mut zenoh::Config, key: &'static str, value: &impl Serialize) -> Result<(), SessionError> {
    let text = serde_json::to_string(value).expect("config values serialise");
    c.insert_json5(key, &text).map_err(|e| SessionError::Config { key, detail: e.to_string() })
}

#[derive(Serialize)]
struct Rule {
    id: String,
    messages: Vec<&'static str>,
    flows: Vec<&'static str>,
    permission: &'static str,
    key_exprs: Vec<String>,
}

#[derive(Serialize)]
struct Subject {
    id: String,
    cert_common_names: Vec<String>,
}

#[derive(Serialize)]
struct Policy {
    rules: Vec<String>,
    subjects: Vec<String>,
}

/// The access-control rules of host `me`'s session: every other host may declare subscribers
/// to the states and publish on its own state key only, and hold liveliness tokens of its own
/// robots only; this host publishes its own key and tokens to them; everything else is denied.
fn access_control(c: &mut zenoh::Config, me: u32, hosts: usize) -> Result<(), SessionError> {
    let others: Vec<u32> = (0..hosts as u32).filter(|&h| h != me).collect();
    let mut rules = vec![
        Rule {
            id: "subscribe".into(),
            messages: vec!["declare_subscriber"],
            flows: vec!["ingress", "egress"],
            permission: "allow",
            key_exprs: vec![ALL_STATES.into()],
        },
        Rule {
            id: "publish-own".into(),
            messages: vec!["put"],
            flows: vec!["egress"],
            permission: "allow",
            key_exprs: vec![state_key(me)],
        },
        // Lockstep's robot tokens (`liveness`): everyone follows them, each host holds its own.
        Rule {
            id: "follow-alive".into(),
            messages: vec!["declare_liveliness_subscriber", "liveliness_query"],
            flows: vec!["ingress", "egress"],
            permission: "allow",
            key_exprs: vec![ALIVE_ALL.into()],
        },
        Rule {
            id: "alive-own".into(),
            messages: vec!["liveliness_token"],
            flows: vec!["egress"],
            permission: "allow",
            key_exprs: vec![format!("covey/alive/{me}/**")],
        },
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for &h in &others {
        rules.push(Rule {
            id: format!("from-{h}"),
            messages: vec!["put"],
            flows: vec!["ingress"],
            permission: "allow",
            key_exprs: vec![state_key(h)],
        });
        rules.push(Rule {
            id: format!("alive-from-{h}"),
            messages: vec!["liveliness_token"],
            flows: vec!["ingress"],
            permission: "allow",
            key_exprs: vec![format!("covey/alive/{h}/**")],
        });
        subjects.push(Subject { id: format!("host-{h}"), cert_common_names: vec![host_name(h)] });
        policies.push(Policy {
            rules: vec![
                "subscribe".into(),
                "publish-own".into(),
                format!("from-{h}"),
                "follow-alive".into(),
                "alive-own".into(),
                format!("alive-from-{h}"),
            ],
            subjects: vec![format!("host-{h}")],
        });
    }
    set(c, "access_control/enabled", &true)?;
    set(c, "access_control/default_permission", &"deny")?;
    set(c, "access_control/rules", &rules)?;
    set(c, "access_control/subjects", &subjects)?;
    set(c, "access_control/policies", &policies)
}

/// The session's configuration (the same for lockstep and realtime runs).
///
/// # Errors
/// Zenoh refused a key (a malformed endpoint).
pub fn config(plan: &SessionPlan) -> Result<zenoh::Config, SessionError> {
    let mut c = zenoh::Config::default();
    let tls = plan.tls.is_some();
    let listen: Vec<String> = plan.listen.iter().map(|e| secured(e, tls)).collect();
    let connect: Vec<String> = plan.connect.iter().map(|e| secured(e, tls)).collect();
    set(&mut c, "mode", &"peer")?;
    set(&mut c, "listen/endpoints", &listen)?;
    set(&mut c, "connect/endpoints", &connect)?;
    // Keep trying in the background (a peer that starts later, a restarted bridge, a healed
    // partition), soon: half a second first (see RECONNECT_FIRST_MS), a second at most.
    set(&mut c, "connect/timeout_ms", &-1)?;
    set(&mut c, "connect/exit_on_failure", &false)?;
    #[derive(Serialize)]
    struct Retry {
        period_init_ms: i64,
        period_max_ms: i64,
        period_increase_factor: f64,
    }
    set(
        &mut c,
        "connect/retry",
        &Retry { period_init_ms: RECONNECT_FIRST_MS, period_max_ms: 1000, period_increase_factor: 2.0 },
    )?;
    // Drop on congestion should mean the link cannot carry the states, not that Zenoh's sending
    // thread was held off for a millisecond: every put is a batch of its own (express), and with
    // Zenoh's 2 real-time batches the third put within such a stall was dropped (on a loaded
    // 2-core machine, a few a minute on live links; docs/HOSTS.md, "Losses on live links").
    set(&mut c, "transport/link/tx/queue/size/real_time", &REAL_TIME_QUEUE)?;
    // A transport whose lease ran out during a cut waits to flush its queue for a keep-alive
    // period before it closes (2.5 s by Zenoh's defaults), and Zenoh reconnects 0.1 s after the
    // failure: the new link joined the dying transport and was closed with it, the states on it
    // lost, and the transport opened next could stay unrouted (measured: a 10 s cut, the lease
    // running out at the heal). So the flush waits 250 ms and the first reconnection 500 ms.
    // (A shorter lease, closing a cut link long before its heal, left reconnections started
    // during the cut to come 2.5-3.5 s after the heal: measured too.)
    set(&mut c, "transport/link/tx/lease", &LEASE_MS)?;
    set(&mut c, "transport/link/tx/keep_alive", &(LEASE_MS / KEEP_ALIVE_MS))?;
    set(&mut c, "scouting/multicast/enabled", &false)?;
    set(&mut c, "scouting/gossip/enabled", &false)?;
    set(&mut c, "open/return_conditions/connect_scouted", &false)?;
    if let Some(f) = &plan.tls {
        let path = |p: &std::path::Path| p.display().to_string();
        set(&mut c, "transport/link/tls/root_ca_certificate", &path(&f.ca))?;
        set(&mut c, "transport/link/tls/listen_certificate", &path(&f.cert))?;
        set(&mut c, "transport/link/tls/listen_private_key", &path(&f.key))?;
        set(&mut c, "transport/link/tls/connect_certificate", &path(&f.cert))?;
        set(&mut c, "transport/link/tls/connect_private_key", &path(&f.key))?;
        set(&mut c, "transport/link/tls/enable_mtls", &true)?;
        set(&mut c, "transport/link/tls/verify_name_on_connect", &true)?;
        access_control(&mut c, plan.me, plan.hosts)?;
    }
    Ok(c)
}

/// Zenoh's own log on this process's stderr (`processes/bridge-<h>.log`; zenoh's helper writes
/// to stdout, which the launcher discards) when RUST_LOG asks for it, e.g.
/// `RUST_LOG=zenoh_transport=debug`: its links and transports opening and closing and why, to
/// lay beside the links' gaps (`gaps`). Nothing without RUST_LOG.
fn log_from_env() {
    if let Ok(filter) = tracing_subscriber::EnvFilter::try_from_default_env() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(false)
            .with_thread_names(true)
            .try_init();
    }
}

/// Opens the session.
///
/// # Errors
/// The configuration is refused or a listen endpoint cannot be bound.
pub fn open(plan: &SessionPlan) -> Result<zenoh::Session, SessionError> {
    log_from_env();
    let c = config(plan)?;
    zenoh::open(c).wait().map_err(|e| SessionError::Open(e.to_string()))
}

/// The publisher of this host's states with the QoS of control data (see the module docs).
///
/// # Errors
/// Zenoh refused the declaration.
pub fn state_publisher(
    session: &zenoh::Session,
    me: u32,
    block: bool,
) -> Result<zenoh::pubsub::Publisher<'static>, SessionError> {
    session
        .declare_publisher(state_key(me))
        .congestion_control(if block { CongestionControl::Block } else { CongestionControl::Drop })
        .priority(Priority::RealTime)
        .express(true)
        .allowed_destination(zenoh::sample::Locality::Remote)
        .wait()
        .map_err(|e| SessionError::Declare { what: "publisher", detail: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_secured_and_the_acl_names_every_other_host() {
        assert_eq!(secured("tcp/10.77.0.1:7447", true), "quic/10.77.0.1:7447");
        assert_eq!(secured("tls/10.77.0.1:7447", true), "quic/10.77.0.1:7447");
        assert_eq!(secured("tcp/10.77.0.1:7447", false), "tcp/10.77.0.1:7447");
        assert_eq!(secured("tls/1.2.3.4:1", false), "tls/1.2.3.4:1");
        let files = HostFiles::in_dir(std::path::Path::new("/nonexistent"), 1);
        let plan = SessionPlan {
            me: 1,
            hosts: 3,
            listen: vec!["tcp/127.0.0.1:7000".into()],
            connect: vec!["tcp/127.0.0.1:7001".into()],
            tls: Some(files),
        };
        let c = config(&plan).unwrap();
        let text = format!("{c}");
        assert!(text.contains("quic/127.0.0.1:7001"), "{text}");
        for want in ["covey-host-0", "covey-host-2", "covey/state/0", "covey/state/2"] {
            assert!(text.contains(want), "{want} missing from the ACL");
        }
        assert!(!text.contains("covey-host-1\""), "no rule lets a peer pass for this host");
        for want in ["keep_alive:40,lease:10000", "real_time:16", "period_init_ms:500"] {
            assert!(text.replace('"', "").contains(want), "{want} missing from {text}");
        }
    }
}
