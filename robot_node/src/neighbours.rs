//! A robot's subscriptions to other robots and the states it has received from them.

use covey_core::{Region, RobotState};
use covey_runtime::swarm::counters::{NanosHistogram, ProcessCounters, SequenceTracker};
use covey_runtime::swarm::links::{LinkError, Links, StateSubscriber};
use std::collections::BTreeMap;

/// A state received from a neighbour and accepted by the checks.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub step: u64,
    pub state: RobotState,
    pub publish_ns: u64,
}

/// The last few samples of one subscription (a neighbour may run one step ahead in lockstep).
struct Link {
    subscriber: StateSubscriber,
    /// The last step at which this robot was a neighbour.
    last_needed: u64,
    sequence: SequenceTracker,
    recent: [Option<Received>; 3],
}

/// Subscriptions by robot id.
pub struct NeighbourTable {
    links: BTreeMap<u32, Link>,
    /// How long opening a subscription took.
    pub subscribe_time: NanosHistogram,
    region: Region,
    basis_len: usize,
}

impl std::fmt::Debug for NeighbourTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NeighbourTable").field("subscribed", &self.links.keys().collect::<Vec<_>>()).finish()
    }
}

impl NeighbourTable {
    pub fn new(region: Region, basis_len: usize) -> Self {
        NeighbourTable {
            links: BTreeMap::new(),
            subscribe_time: NanosHistogram::default(),
            region,
            basis_len,
        }
    }

    pub fn is_subscribed(&self, id: u32) -> bool {
        self.links.contains_key(&id)
    }

    /// Subscribes to robot `id` if not yet subscribed (costs milliseconds: callers keep it off
    /// the timed part of a step where they can).
    ///
    /// # Errors
    /// The subscription cannot be created.
    pub fn ensure(
        &mut self,
        links: &Links,
        id: u32,
        counters: &mut ProcessCounters,
    ) -> Result<(), LinkError> {
        if self.links.contains_key(&id) {
            return Ok(());
        }
        let started = covey_runtime::swarm::clock::monotonic_ns();
        let subscriber = links.state_subscriber(id)?;
        self.subscribe_time.record(covey_runtime::swarm::clock::monotonic_ns() - started);
        counters.subscriptions += 1;
        self.links.insert(
            id,
            Link { subscriber, last_needed: 0, sequence: SequenceTracker::default(), recent: [None; 3] },
        );
        Ok(())
    }

    /// Notes that `ids` are the neighbours at `step`, and drops the subscriptions to robots that
    /// have not been neighbours for `keep` steps: a robot's subscriptions (and the memory and file
    /// descriptors they hold, on both sides) stay about its degree, not everyone it ever met.
    pub fn retain_recent(&mut self, ids: &[u32], step: u64, keep: u64) -> usize {
        for id in ids {
            if let Some(l) = self.links.get_mut(id) {
                l.last_needed = step;
            }
        }
        let before = self.links.len();
        self.links.retain(|_, l| l.last_needed + keep >= step);
        before - self.links.len()
    }

    /// Takes every waiting sample of every subscription; checks each (dropped and counted if it
    /// fails) and keeps the accepted ones by step.
    pub fn drain(&mut self, counters: &mut ProcessCounters) {
        for (&id, link) in &mut self.links {
            loop {
                let sample = match link.subscriber.receive() {
                    Ok(Some(s)) => *s.payload(),
                    Ok(None) => break,
                    Err(_) => break,
                };
                counters.samples_received += 1;
                match sample.to_state(id, &self.region, self.basis_len) {
                    Ok(state) => {
                        counters.samples_missed += link.sequence.observe(sample.sequence);
                        let r = Received { step: sample.step, state, publish_ns: sample.publish_time_ns };
                        // Replace the oldest (or the same step).
                        let slot = link
                            .recent
                            .iter()
                            .position(|s| s.is_none_or(|s| s.step == r.step))
                            .unwrap_or_else(|| {
                                let mut oldest = 0;
                                for (k, s) in link.recent.iter().enumerate() {
                                    if s.map(|s| s.step) < link.recent[oldest].map(|s| s.step) {
                                        oldest = k;
                                    }
                                }
                                oldest
                            });
                        link.recent[slot] = Some(r);
                    }
                    Err(why) => counters.reject(why),
                }
            }
        }
    }

    /// Robot `id`'s state of step `step`, if received.
    pub fn at_step(&self, id: u32, step: u64) -> Option<&Received> {
        self.links.get(&id)?.recent.iter().flatten().find(|r| r.step == step)
    }

    /// Robot `id`'s newest state.
    pub fn newest(&self, id: u32) -> Option<&Received> {
        self.links.get(&id)?.recent.iter().flatten().max_by_key(|r| r.step)
    }
}
