//! The raw baselines of `covey bench --hosts`'s single hop: raw Zenoh (`covey bridge-probe
//! zenoh-pub` in host 0's namespace to `zenoh-sub` in host 1's, the bridge's QoS) and UDP, the
//! same bytes as covey's batch.

use super::{finish, in_ns, read, spawn, Pair};
use crate::error::BenchError;
use covey_node::counters::Percentiles;
use std::path::Path;
use std::time::Duration;

#[derive(serde::Deserialize)]
pub(super) struct ProbeOut {
    pub(super) one_way: Percentiles,
    pub(super) payload_bytes: u64,
}

/// How much a case sends: `n` messages `interval_us` apart, `states` states in each.
#[derive(Clone, Copy)]
pub(super) struct Traffic {
    pub(super) n: u32,
    pub(super) interval_us: u64,
    pub(super) states: u32,
}

/// The raw baseline of `kind` (`zenoh` or `udp`) from host 0's namespace to host 1's.
pub(super) fn baseline(
    exe: &Path,
    pair: &Pair,
    kind: &str,
    at_1: &str,
    t: Traffic,
    out: &Path,
) -> Result<ProbeOut, BenchError> {
    let Traffic { n, interval_us, states } = t;
    let file = out.join(format!("{kind}.json"));
    let s = |v: &str| v.to_string();
    let (sub, publ) = if kind == "zenoh" {
        let ep = format!("tcp/{at_1}:7447");
        (
            vec![
                s("bridge-probe"),
                s("zenoh-sub"),
                s("--listen"),
                ep.clone(),
                s("--count"),
                n.to_string(),
                s("--out"),
                file.display().to_string(),
            ],
            vec![
                s("bridge-probe"),
                s("zenoh-pub"),
                s("--connect"),
                ep,
                s("--count"),
                n.to_string(),
                s("--interval-us"),
                interval_us.to_string(),
                s("--states"),
                states.to_string(),
            ],
        )
    } else {
        let to = format!("{at_1}:7448");
        (
            vec![
                s("bridge-probe"),
                s("udp-sub"),
                s("--bind"),
                to.clone(),
                s("--count"),
                n.to_string(),
                s("--out"),
                file.display().to_string(),
            ],
            vec![
                s("bridge-probe"),
                s("udp-pub"),
                s("--to"),
                to,
                s("--count"),
                n.to_string(),
                s("--interval-us"),
                interval_us.to_string(),
                s("--states"),
                states.to_string(),
            ],
        )
    };
    let receiver = spawn(in_ns(exe, &pair.ns[1], &sub), &format!("the {kind} receiver"))?;
    std::thread::sleep(Duration::from_millis(500));
    finish(
        spawn(in_ns(exe, &pair.ns[0], &publ), &format!("the {kind} sender"))?,
        &format!("the {kind} sender"),
    )?;
    finish(receiver, &format!("the {kind} receiver"))?;
    read(&file)
}
