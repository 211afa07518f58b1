//! The bridge's counters file (`bridge-<h>.json`): a process's counters (role `bridge`, the
//! refusals by reason) and, beside them, each incoming link's accounts and the bridge's own
//! times.

use crate::freshness::HostAges;
use crate::inbound::{Inbound, LinkCounters, Sink};
use crate::outbound::Outbound;
use covey_node::counters::{Percentiles, ProcessCounters};
use serde::Serialize;

/// What the bridge sent.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Sent {
    pub batches: u64,
    pub states: u64,
    /// Lockstep: states sent again after a quiet 50 ms (a receiver drops them as not newer).
    pub resent: u64,
    /// Zenoh payload bytes (headers and states; Zenoh's and TCP's framing come on top).
    pub payload_bytes: u64,
    /// States a local robot published that this bridge never picked up (its subscription
    /// overflowed while the bridge did not run): missing on every link, before any batch.
    pub pickup_missed: u64,
    pub pickup_gaps: crate::gaps::Gaps,
}

/// `bridge-<h>.json`.
#[derive(Clone, Debug, Serialize)]
pub struct BridgeCounters {
    #[serde(flatten)]
    pub process: ProcessCounters,
    pub host: u32,
    pub sent: Sent,
    /// Every incoming link (the one from this host to itself stays empty).
    pub links: Vec<LinkCounters>,
    /// A local robot's publish to its state in the bridge's hand (the wake-up or the poll).
    pub pickup: Percentiles,
    /// A batch's first state in hand to Zenoh's put returned.
    pub send_work: Percentiles,
    /// Of `send_work`, the bridge's own part (the look's start to the put called).
    pub send_own: Percentiles,
    /// Of `send_work`, Zenoh's put call (raw Zenoh pays it too).
    pub send_put: Percentiles,
    /// A batch's arrival to its last state published here (the bridge's own time).
    pub receive_work: Percentiles,
    /// The sender's put to the arrival here (emulated hosts share the clock).
    pub transit: Percentiles,
    /// Realtime: the age of the neighbour data this host holds, by the host that runs the
    /// robots (this host's own: local data), sampled every millisecond (`freshness`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub neighbour_age: Vec<HostAges>,
}

impl BridgeCounters {
    pub fn gather<S: Sink>(
        i: &mut Inbound<S>,
        out: &Outbound,
        host: u32,
        incarnation: u64,
    ) -> BridgeCounters {
        let mut process = i.counters.clone();
        process.settle_rejections();
        process.incarnation = incarnation;
        process.steps = out.batches;
        process.sample_resources();
        i.settle();
        let mut pickup_gaps = out.pickup_gaps.clone();
        pickup_gaps.settle(i.start_ns);
        BridgeCounters {
            process,
            host,
            sent: Sent {
                batches: out.batches,
                states: out.states,
                resent: out.resent,
                payload_bytes: out.bytes,
                pickup_missed: out.pickup_missed,
                pickup_gaps,
            },
            links: i.links.clone(),
            pickup: out.pickup.summary(),
            send_work: out.work.summary(),
            send_own: out.own.summary(),
            send_put: out.put.summary(),
            receive_work: i.work.summary(),
            transit: i.transit.summary(),
            neighbour_age: i.freshness.as_mut().map(|f| f.settle()).unwrap_or_default(),
        }
    }

    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self).expect("counters serialise"))
    }
}
