//! `covey bridge` and `covey bridge-certs` (hidden roles of a run across hosts): the command
//! lines; covey-bridge does the work.

use crate::Failure;
use clap::Args;
use covey_bridge::faults::LinkFault;
use covey_bridge::{BridgeError, BridgeOptions};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BridgeArgs {
    /// This host's run spec (its processes/run.json, with the host plan).
    #[arg(long)]
    spec: PathBuf,
    /// This host's id in the plan.
    #[arg(long)]
    host: u32,
    /// Which start of this bridge this is (a supervisor restarting it counts up).
    #[arg(long, default_value_t = 0)]
    incarnation: u64,
    /// The run's certificate folder (from `covey bridge-certs`): Zenoh over TLS with mutual
    /// authentication and access control. Without it: plain TCP.
    #[arg(long)]
    tls: Option<PathBuf>,
    /// A fault plan TOML: its `[[link]]` and `[[partition]]` tables apply to what this bridge
    /// receives.
    #[arg(long)]
    link_faults: Option<PathBuf>,
    /// Delay every received state by this many milliseconds (fixed part).
    #[arg(long, allow_negative_numbers = true)]
    delay_ms: Option<f64>,
    /// Plus a uniform draw in [-jitter, +jitter] milliseconds.
    #[arg(long, allow_negative_numbers = true)]
    jitter_ms: Option<f64>,
    /// Drop a received state with this probability.
    #[arg(long, allow_negative_numbers = true)]
    loss: Option<f64>,
    /// Deliver a received state twice with this probability.
    #[arg(long, allow_negative_numbers = true)]
    duplicate: Option<f64>,
    /// Hold a received state back behind the link's next one with this probability.
    #[arg(long, allow_negative_numbers = true)]
    reorder: Option<f64>,
    /// Seed of the fault draws (default: the fault plan's, else 1).
    #[arg(long)]
    seed: Option<u64>,
    /// How often to look for new local states besides being woken, microseconds (default:
    /// realtime 1000, its robots wake it when they publish; lockstep a fiftieth of the period,
    /// within 50..1000).
    #[arg(long, default_value_t = 0)]
    poll_us: u64,
}

#[derive(Args, Debug)]
pub struct CertsArgs {
    /// A run spec with the host plan (any host's).
    #[arg(long)]
    spec: PathBuf,
    /// The folder to create (it must not exist) for the CA's and the hosts' certificates.
    #[arg(long)]
    dir: PathBuf,
}

fn failure(e: BridgeError) -> Failure {
    if e.is_bad_input() {
        Failure::BadInput(e.to_string())
    } else {
        Failure::Run(e.to_string())
    }
}

/// What the bridge is told by its command line.
fn options(a: BridgeArgs) -> BridgeOptions {
    let flags = [a.delay_ms, a.jitter_ms, a.loss, a.duplicate, a.reorder];
    let every_link = flags.iter().any(Option::is_some).then(|| LinkFault {
        delay_ms: a.delay_ms.unwrap_or(0.0),
        jitter_ms: a.jitter_ms.unwrap_or(0.0),
        loss: a.loss.unwrap_or(0.0),
        duplicate: a.duplicate.unwrap_or(0.0),
        reorder: a.reorder.unwrap_or(0.0),
        ..LinkFault::default()
    });
    BridgeOptions {
        spec: a.spec,
        host: a.host,
        incarnation: a.incarnation,
        tls: a.tls,
        link_faults: a.link_faults,
        every_link,
        seed: a.seed,
        poll_us: a.poll_us,
    }
}

pub fn run(a: BridgeArgs) -> Result<(), Failure> {
    covey_bridge::serve_bridge(&options(a)).map_err(failure)
}

/// Checks `extra`, the arguments `covey host --bridge-arg` hands to host `host`'s bridge in a
/// run of `hosts` hosts, before anything starts: read as the bridge reads its command line, its
/// link faults valid for the run, a `--tls` folder holding the host's certificate files. A bad
/// one would otherwise stop the bridge at its start and the host with it.
///
/// # Errors
/// One of them is bad input (one line naming it).
pub(crate) fn check_extra_args(host: u32, hosts: usize, extra: &[String]) -> Result<(), Failure> {
    use clap::Parser;
    use covey_bridge::faults::LinkFaults;
    #[derive(Parser)]
    #[command(name = "covey bridge", no_binary_name = true)]
    struct Line {
        #[command(flatten)]
        args: BridgeArgs,
    }
    if extra.is_empty() {
        return Ok(());
    }
    let bad = |e: &dyn std::fmt::Display| Failure::BadInput(format!("--bridge-arg: {e}"));
    let mut line = vec!["--spec".to_string(), "run.json".into(), "--host".into(), host.to_string()];
    line.extend(extra.iter().cloned());
    let o = options(Line::try_parse_from(&line).map_err(|e| bad(&crate::clap_line(&e)))?.args);
    let mut faults = match &o.link_faults {
        Some(p) => LinkFaults::load(p).map_err(|e| bad(&e))?,
        None => LinkFaults::default(),
    };
    faults.links.extend(o.every_link);
    faults.validate(hosts).map_err(|e| bad(&e))?;
    if let Some(dir) = &o.tls {
        covey_bridge::tls::HostFiles::in_dir(dir, host).check().map_err(|e| bad(&e))?;
    }
    Ok(())
}

pub fn certs(a: CertsArgs) -> Result<(), Failure> {
    covey_bridge::make_certs(&a.spec, &a.dir).map_err(failure)
}

/// `covey bridge-probe`: a Zenoh or UDP peer for the tests and `covey bench --hosts`.
#[derive(clap::Subcommand, Debug)]
pub enum ProbeArgs {
    /// Try to join a run as host `as_host` and publish forged batches (security tests).
    Rogue {
        #[arg(long)]
        connect: String,
        #[arg(long)]
        tls: Option<PathBuf>,
        #[arg(long)]
        as_host: u32,
        #[arg(long)]
        key_host: u32,
        #[arg(long)]
        header_host: u32,
        #[arg(long)]
        robot: u32,
        #[arg(long, default_value_t = 9)]
        basis_len: usize,
        #[arg(long, default_value_t = 10)]
        count: u32,
    },
    /// Raw Zenoh publisher of one-state batches with the bridge's QoS.
    ZenohPub {
        /// A receiver's endpoint; repeatable (each message goes to every receiver).
        #[arg(long, required = true)]
        connect: Vec<String>,
        #[arg(long)]
        count: u32,
        #[arg(long)]
        interval_us: u64,
        #[arg(long, default_value_t = 9)]
        basis_len: usize,
        /// States per message (a host's batch).
        #[arg(long, default_value_t = 1)]
        states: u32,
    },
    /// Raw Zenoh subscriber: one-way latency of what the publisher sends.
    ZenohSub {
        #[arg(long)]
        listen: String,
        #[arg(long)]
        count: u32,
        #[arg(long)]
        out: PathBuf,
    },
    /// UDP sender of the same bytes.
    UdpPub {
        /// A receiver's address; repeatable (each datagram goes to every receiver, in order).
        #[arg(long, required = true)]
        to: Vec<String>,
        #[arg(long)]
        count: u32,
        #[arg(long)]
        interval_us: u64,
        #[arg(long, default_value_t = 9)]
        basis_len: usize,
        /// States per datagram (a host's batch).
        #[arg(long, default_value_t = 1)]
        states: u32,
    },
    /// UDP receiver: one-way latency.
    UdpSub {
        #[arg(long)]
        bind: String,
        #[arg(long)]
        count: u32,
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn probe(a: ProbeArgs) -> Result<(), Failure> {
    use covey_bridge::probe::Probe;
    let p = match a {
        ProbeArgs::Rogue { connect, tls, as_host, key_host, header_host, robot, basis_len, count } => {
            Probe::Rogue { connect, tls, as_host, key_host, header_host, robot, basis_len, count }
        }
        ProbeArgs::ZenohPub { connect, count, interval_us, basis_len, states } => {
            Probe::ZenohPub { connect, count, interval_us, basis_len, states }
        }
        ProbeArgs::ZenohSub { listen, count, out } => Probe::ZenohSub { listen, count, out },
        ProbeArgs::UdpPub { to, count, interval_us, basis_len, states } => {
            Probe::UdpPub { to, count, interval_us, basis_len, states }
        }
        ProbeArgs::UdpSub { bind, count, out } => Probe::UdpSub { bind, count, out },
    };
    covey_bridge::probe::run(&p).map_err(failure)
}
