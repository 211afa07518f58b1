//! covey's bridge: one process per host (hidden role `covey bridge`). It carries the robots'
//! states between hosts over Zenoh and mirrors the remote robots into the local iceoryx2 domain,
//! so that a robot subscribes to a remote neighbour exactly as to a local one.
//!
//! # The interface with the launcher (proposed; the hosts launcher spawns it)
//!
//! ```text
//! covey bridge --spec <host h's processes/run.json> --host <h> [--incarnation N]
//!              [--tls <dir>] [--link-faults <plan.toml>]
//!              [--delay-ms F] [--jitter-ms F] [--loss P] [--duplicate P] [--reorder P] [--seed S]
//! covey bridge-certs --spec <run.json> --dir <dir>      # one-shot, before the first bridge
//! ```
//!
//! - It reads from the spec: `prefix` (this host's iceoryx2 prefix), `dir` (this host's process
//!   folder), `mode`, `rate_hz`, the scenario (region, basis, robot count: the receiver checks),
//!   and the host plan (`covey_node::hosts::HostPlan`): which robots each host owns (the
//!   ownership rule), this host's `listen` and `connect` endpoints. `--host` must equal the
//!   spec's own host id when the spec has one.
//! - Like the other roles: it opens its ports (a subscriber to each local robot's state, the one
//!   publisher of each remote robot's state, the Zenoh session), writes `bridge-<h>.ready`, waits
//!   for `go <start_ns>` on stdin, beats into `bridge-<h>.beat`, and writes its counters to
//!   `bridge-<h>.json` at exit (`covey_node::counters::ProcessCounters`, role `bridge`, with the
//!   refusals by reason, plus `links`: per incoming link delivered / lost / late / superseded /
//!   dropped by fault / duplicated / refused / pending counts and the age of the remote data;
//!   late: delivered older than one period, realtime only). It runs until SIGTERM
//!   or SIGINT (exit 0): the launcher ends it after the host's robots and discovery are done,
//!   since its publishers must outlive the last mirrored state. Exit 1 on a failure after start,
//!   2 on bad input (one line).
//! - `--tls <dir>`: the run's certificates (made by `covey bridge-certs`: `ca.pem`,
//!   `host-<h>.pem`, `host-<h>.key`, all 0600 in a 0700 folder; the CA's key is never written).
//!   With it, Zenoh runs over QUIC (TLS 1.3) with mutual authentication and access control, and
//!   `tcp/` (or `tls/`) endpoints of the plan are taken as `quic/` at the same address: Zenoh
//!   1.10's TLS-over-TCP link reads and writes one rustls connection from two threads at once and
//!   drops (once aborted) under load (docs/HOSTS.md, "Losses on live links"). The launcher removes the
//!   folder at teardown. Without it: plain TCP, no authentication (loopback tests).
//! - Link faults apply to what this bridge receives, per incoming link (from host j): flags apply
//!   to every link; `--link-faults` reads the `[[link]]` and `[[partition]]` tables of a fault
//!   plan TOML (other keys are ignored, so the run's one fault plan file can be passed as is).
//!   A partition of host h drops everything h's bridge receives and everything the others
//!   receive from h during the window (the no-namespace form); with namespaces the launcher sets
//!   the veth down instead, and the bridge needs no partition.
//! - Mirrored samples carry the bridge's pid, not the remote robot's (that pid means nothing on
//!   this host): discovery's liveness check of a remote robot is the bridge's.
//! - Lockstep: a remote robot is gone only when Zenoh says so (`liveness`: its liveliness
//!   token withdrawn by its host's bridge, or all of a host's with its session), never after a
//!   silence; the bridge lists the gone ones in `bridge-<h>.gone` for this host's discovery.

mod error;
pub mod faults;
pub mod freshness;
pub mod gaps;
pub mod inbound;
pub mod liveness;
pub mod outbound;
pub mod probe;
pub mod process;
pub mod report;
pub mod session;
pub mod tls;
pub mod wire;

pub use error::BridgeError;
pub use process::{make_certs, serve_bridge, BridgeOptions};

/// CLOCK_MONOTONIC, ns.
pub fn now_ns() -> u64 {
    covey_node::clock::monotonic_ns()
}

/// The low 32 bits of a CLOCK_MONOTONIC time in microseconds (a batch's send time).
pub fn us32(ns: u64) -> u32 {
    ((ns / 1000) & 0xffff_ffff) as u32
}
