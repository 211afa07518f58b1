//! A robot's subscriptions to other robots and the states it has received from them, in storage
//! fixed at start-up: the table holds at most [`LINK_CAPACITY`] subscriptions, and the opener
//! thread that opens (and closes) them talks to the control loop through bounded channels made
//! at start-up (`opener`), so nothing here allocates on the control thread once the run is going.

use crate::opener::{Opened, Opener};
use arrayvec::ArrayVec;
use covey_core::{Region, RobotState};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, ProcessCounters, SequenceTracker};
use covey_node::links::{LinkError, Links, StateSubscriber};
use iceoryx2::port::update_connections::UpdateConnections;

/// Subscriptions a robot holds at most: its current neighbours (at most the wire's
/// [`covey_wire::MAX_DEGREE`]) and those of the last steps it has not yet dropped.
pub const LINK_CAPACITY: usize = 2 * covey_wire::MAX_DEGREE;

/// A state received from a neighbour and accepted by the checks.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub step: u64,
    pub state: RobotState,
    pub publish_ns: u64,
}

/// The last few samples of one subscription (a neighbour may run one step ahead in lockstep).
struct Link {
    id: u32,
    subscriber: StateSubscriber,
    /// The last step at which this robot was a neighbour.
    last_needed: u64,
    sequence: SequenceTracker,
    recent: [Option<Received>; 3],
}

/// Subscriptions by robot id.
pub struct NeighbourTable {
    /// Boxed: a hundred-odd links of three states each.
    links: Box<ArrayVec<Link, LINK_CAPACITY>>,
    /// By robot id: a subscription asked of the opener thread and not yet back.
    pending: Vec<bool>,
    pending_count: usize,
    /// How long opening a subscription took.
    pub subscribe_time: NanosHistogram,
    region: Region,
    basis_len: usize,
}

impl std::fmt::Debug for NeighbourTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NeighbourTable").field("subscribed", &self.links.len()).finish()
    }
}

impl NeighbourTable {
    /// A table for a run of `robots` robots.
    pub fn new(region: Region, basis_len: usize, robots: usize) -> Self {
        NeighbourTable {
            links: Box::default(),
            pending: vec![false; robots],
            pending_count: 0,
            subscribe_time: NanosHistogram::default(),
            region,
            basis_len,
        }
    }

    /// Subscriptions open now.
    pub fn len(&self) -> usize {
        self.links.len()
    }

    fn find(&self, id: u32) -> Option<&Link> {
        self.links.iter().find(|l| l.id == id)
    }

    pub fn contains(&self, id: u32) -> bool {
        self.find(id).is_some()
    }

    /// Subscribes to robot `id` on the calling thread if not yet subscribed (costs milliseconds:
    /// for set-up, before the run).
    ///
    /// # Errors
    /// The subscription cannot be created.
    pub fn ensure(
        &mut self,
        links: &Links,
        id: u32,
        counters: &mut ProcessCounters,
    ) -> Result<(), LinkError> {
        if self.contains(id) {
            return Ok(());
        }
        let started = monotonic_ns();
        let subscriber = links.state_subscriber(id)?;
        let took_ns = monotonic_ns() - started;
        self.insert(Opened { id, subscriber: Ok(subscriber), took_ns }, counters, None);
        Ok(())
    }

    /// Asks the opener thread for a subscription to `id` unless one exists or is on its way;
    /// a request that does not fit the table is refused and counted.
    pub fn request(&mut self, opener: &Opener, id: u32, counters: &mut ProcessCounters) {
        let i = id as usize;
        if i >= self.pending.len() || self.pending[i] || self.contains(id) {
            return;
        }
        if self.links.len() + self.pending_count >= LINK_CAPACITY || !opener.ask(id) {
            counters.subscriptions_refused += 1;
            return;
        }
        self.pending[i] = true;
        self.pending_count += 1;
    }

    /// Takes the subscriptions the opener thread has finished (never blocks on the opening).
    pub fn collect(&mut self, opener: &Opener, counters: &mut ProcessCounters) {
        while let Some(opened) = opener.take_done() {
            self.insert(opened, counters, Some(opener));
        }
    }

    fn insert(&mut self, opened: Opened, counters: &mut ProcessCounters, opener: Option<&Opener>) {
        let i = opened.id as usize;
        if i < self.pending.len() && self.pending[i] {
            self.pending[i] = false;
            self.pending_count -= 1;
        }
        self.subscribe_time.record(opened.took_ns);
        let subscriber = match opened.subscriber {
            Ok(s) => s,
            Err(_) => {
                counters.reject("a neighbour subscription could not be opened");
                return;
            }
        };
        let link = Link {
            id: opened.id,
            subscriber,
            last_needed: 0,
            sequence: SequenceTracker::default(),
            recent: [None; 3],
        };
        if let Err(full) = self.links.try_push(link) {
            counters.subscriptions_refused += 1;
            retire(opener, full.element().subscriber);
        } else {
            counters.subscriptions += 1;
        }
    }

    /// Notes that `ids` are the neighbours at `step`, and closes the subscriptions to robots that
    /// have not been neighbours for `keep` steps (on the opener thread, if given): a robot's
    /// subscriptions (and the memory and file descriptors they hold, on both sides) stay about
    /// its degree, not everyone it ever met. Returns how many were closed.
    pub fn retain_recent(
        &mut self,
        ids: &[u32],
        step: u64,
        keep: u64,
        opener: Option<&Opener>,
        limit: usize,
    ) -> usize {
        for l in self.links.as_mut_slice() {
            if ids.contains(&l.id) {
                l.last_needed = step;
            }
        }
        let mut closed = 0;
        let mut i = 0;
        while i < self.links.len() && closed < limit {
            if self.links[i].last_needed + keep < step {
                let link = self.links.swap_remove(i);
                retire(opener, link.subscriber);
                closed += 1;
            } else {
                i += 1;
            }
        }
        closed
    }

    /// Sets up the connections of every subscription to publishers that appeared (iceoryx2 does
    /// it inside `receive` otherwise; called apart so that its cost is accounted apart).
    pub fn update_connections(&self) {
        for link in self.links.iter() {
            let _ = link.subscriber.update_connections();
        }
    }

    /// Takes every waiting sample of every subscription; checks each (dropped and counted if it
    /// fails) and keeps the accepted ones by step.
    pub fn drain(&mut self, counters: &mut ProcessCounters) {
        for link in self.links.as_mut_slice() {
            loop {
                let sample = match link.subscriber.receive() {
                    Ok(Some(s)) => *s.payload(),
                    Ok(None) | Err(_) => break,
                };
                counters.samples_received += 1;
                match sample.to_state(link.id, &self.region, self.basis_len) {
                    Ok(state) => {
                        counters.samples_missed += link.sequence.observe(sample.sequence);
                        let r = Received { step: sample.step, state, publish_ns: sample.publish_time_ns };
                        // Replace the same step, else an empty slot, else the oldest.
                        let slot = link
                            .recent
                            .iter()
                            .position(|s| s.is_some_and(|s| s.step == r.step))
                            .or_else(|| link.recent.iter().position(Option::is_none))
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
        self.find(id)?.recent.iter().flatten().find(|r| r.step == step)
    }

    /// Robot `id`'s newest state.
    pub fn newest(&self, id: u32) -> Option<&Received> {
        self.find(id)?.recent.iter().flatten().max_by_key(|r| r.step)
    }
}

/// Hands a subscription to the opener thread to close (closing one touches shared memory and may
/// allocate); without an opener (or a full mailbox) it is closed here.
fn retire(opener: Option<&Opener>, subscriber: StateSubscriber) {
    if let Some(o) = opener {
        o.retire(subscriber);
    }
}
