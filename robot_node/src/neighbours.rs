//! A robot's subscriptions to other robots and the states it has received from them, in storage
//! fixed at start-up: the table holds at most [`LINK_CAPACITY`] subscriptions, and the opener
//! thread that opens (and closes) them talks to the control loop through bounded channels made
//! at start-up (`opener`), so nothing here allocates on the control thread once the run is going.
//!
//! A subscription opened on the control thread before the run (the initial neighbours) is of the
//! single-threaded variant ([`Local`]: no mutex per receive); one the opener thread opened is
//! thread-safe, as it had to move to the control thread. Closing a `Local` one happens on the
//! control thread (it cannot move), charged to iceoryx2's connection phase.

use crate::graph::GraphView;
use crate::opener::{Opened, Opener, LINK_CAPACITY};
use crate::watch::{charged, AllocMeter, Phase};
use arrayvec::ArrayVec;
use covey_core::{NeighbourState, Region, RobotState};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, ProcessCounters, SequenceTracker};
use covey_node::links::{LinkError, Links, Local, StateSubscriber};
use covey_wire::MAX_DEGREE;
use iceoryx2::port::update_connections::UpdateConnections;

/// A state received from a neighbour and accepted by the checks.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub step: u64,
    pub state: RobotState,
    pub publish_ns: u64,
}

/// A subscription of either variant.
enum Subscription {
    /// Opened and owned by the control thread.
    Own(StateSubscriber<Local>),
    /// Opened by the opener thread.
    Moved(StateSubscriber),
}

impl Subscription {
    /// The next waiting sample, copied out (`None` also for a failed receive).
    fn take(&self) -> Option<covey_wire::RobotStateSample> {
        match self {
            Subscription::Own(s) => s.receive().ok().flatten().map(|s| *s.payload()),
            Subscription::Moved(s) => s.receive().ok().flatten().map(|s| *s.payload()),
        }
    }

    fn update_connections(&self) {
        let _ = match self {
            Subscription::Own(s) => s.update_connections(),
            Subscription::Moved(s) => s.update_connections(),
        };
    }
}

/// The last few samples of one subscription (a neighbour may run one step ahead in lockstep).
struct Link {
    id: u32,
    subscriber: Subscription,
    /// The last step at which this robot was a neighbour.
    last_needed: u64,
    sequence: SequenceTracker,
    recent: [Option<Received>; 3],
}

/// Subscriptions by robot id.
pub struct NeighbourTable {
    /// Boxed: a hundred-odd links of three states each.
    links: Box<ArrayVec<Link, LINK_CAPACITY>>,
    /// Opens and closes subscriptions off the control thread.
    opener: Opener,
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
    /// A table for a run of `robots` robots whose subscriptions `opener` opens.
    pub fn new(region: Region, basis_len: usize, robots: usize, opener: Opener) -> Self {
        NeighbourTable {
            links: Box::default(),
            opener,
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
        links: &Links<Local>,
        id: u32,
        counters: &mut ProcessCounters,
    ) -> Result<(), LinkError> {
        if self.contains(id) {
            return Ok(());
        }
        let started = monotonic_ns();
        let subscriber = links.state_subscriber(id)?;
        let _ = subscriber.update_connections();
        let took_ns = monotonic_ns() - started;
        self.subscribe_time.record(took_ns);
        self.push(id, Subscription::Own(subscriber), counters);
        Ok(())
    }

    /// Asks the opener thread for a subscription to `id` unless one exists or is on its way;
    /// a request that does not fit the table is refused and counted.
    pub fn request(&mut self, id: u32, counters: &mut ProcessCounters) {
        let i = id as usize;
        if i >= self.pending.len() || self.pending[i] || self.contains(id) {
            return;
        }
        if self.links.len() + self.pending_count >= LINK_CAPACITY || !self.opener.ask(id) {
            counters.subscriptions_refused += 1;
            return;
        }
        self.pending[i] = true;
        self.pending_count += 1;
    }

    /// Takes the subscriptions the opener thread has finished (never blocks on the opening).
    pub fn collect(&mut self, counters: &mut ProcessCounters) {
        while let Some(opened) = self.opener.take_done() {
            self.insert(opened, counters);
        }
    }

    fn insert(&mut self, opened: Opened, counters: &mut ProcessCounters) {
        let i = opened.id as usize;
        if i < self.pending.len() && self.pending[i] {
            self.pending[i] = false;
            self.pending_count -= 1;
        }
        self.subscribe_time.record(opened.took_ns);
        match opened.subscriber {
            Ok(s) => self.push(opened.id, Subscription::Moved(s), counters),
            Err(_) => counters.reject("a neighbour subscription could not be opened"),
        }
    }

    fn push(&mut self, id: u32, subscriber: Subscription, counters: &mut ProcessCounters) {
        let link =
            Link { id, subscriber, last_needed: 0, sequence: SequenceTracker::default(), recent: [None; 3] };
        if let Err(full) = self.links.try_push(link) {
            counters.subscriptions_refused += 1;
            match full.element().subscriber {
                Subscription::Moved(s) => self.opener.retire(s),
                Subscription::Own(s) => drop(s),
            }
        } else {
            counters.subscriptions += 1;
        }
    }

    /// Notes that `ids` are the neighbours at `step`, and closes the subscriptions to robots that
    /// have not been neighbours for `keep` steps (at most `limit`, on the opener thread): a robot's
    /// subscriptions (and the memory and file descriptors they hold, on both sides) stay about
    /// its degree, not everyone it ever met. Returns how many were closed.
    pub fn retain_recent(
        &mut self,
        ids: &[u32],
        step: u64,
        keep: u64,
        limit: usize,
        meter: &mut AllocMeter,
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
                match self.links.swap_remove(i).subscriber {
                    Subscription::Moved(s) => self.opener.retire(s),
                    Subscription::Own(s) => charged!(meter, Phase::Iceoryx2Connections, drop(s)),
                }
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
            link.subscriber.update_connections();
        }
    }

    /// Takes every waiting sample of every subscription; checks each (dropped and counted if it
    /// fails) and keeps the accepted ones by step.
    pub fn drain(&mut self, counters: &mut ProcessCounters) {
        self.drain_up_to(u64::MAX, counters);
    }

    /// As [`NeighbourTable::drain`], but a subscription is left once a sample of `step` or later
    /// came from it (lockstep: the rest is a later step's, taken then; the receive that would
    /// find nothing costs a walk of iceoryx2's connections).
    pub fn drain_up_to(&mut self, step: u64, counters: &mut ProcessCounters) {
        for link in self.links.as_mut_slice() {
            while let Some(sample) = link.subscriber.take() {
                let reached = sample.step >= step;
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
                if reached {
                    break;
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

/// A subscription to a robot that has not been a neighbour for this many steps is dropped.
const KEEP_UNUSED_STEPS: u64 = 100;

/// The neighbours of the current step: who the graph names, the table of subscriptions, and
/// their states as the controller takes them.
pub struct Neighbourhood {
    table: NeighbourTable,
    /// The neighbours the graph names, by ascending id (at most the wire's degree).
    ids: ArrayVec<u32, MAX_DEGREE>,
    /// Their states (boxed: 64 states of a 32-function basis).
    states: Box<ArrayVec<NeighbourState, MAX_DEGREE>>,
}

impl Neighbourhood {
    pub fn new(table: NeighbourTable) -> Self {
        Neighbourhood { table, ids: ArrayVec::new(), states: Box::default() }
    }

    /// Subscribes to robot `id` on the calling thread (for set-up, before the run).
    ///
    /// # Errors
    /// The subscription cannot be created.
    pub fn subscribe_now(
        &mut self,
        links: &Links<Local>,
        id: u32,
        counters: &mut ProcessCounters,
    ) -> Result<(), LinkError> {
        self.table.ensure(links, id, counters)
    }

    /// Takes robot `id`'s neighbours from `graph`; a list that did not fit is counted.
    pub fn take_ids(&mut self, graph: &GraphView, id: u32, counters: &mut ProcessCounters) {
        if !graph.neighbours_into(id, &mut self.ids) {
            counters.graph_overflows += 1;
        }
    }

    /// How many neighbours the graph names.
    pub fn named(&self) -> usize {
        self.ids.len()
    }

    /// Subscriptions open now.
    pub fn subscriptions(&self) -> usize {
        self.table.len()
    }

    /// Asks the opener thread for every named neighbour not yet subscribed or on its way.
    pub fn ask_for_missing(&mut self, counters: &mut ProcessCounters) {
        for &j in &self.ids {
            self.table.request(j, counters);
        }
    }

    /// Notes the named neighbours as needed at `step` and closes at most `limit` subscriptions
    /// unused for [`KEEP_UNUSED_STEPS`] steps.
    pub fn drop_unused(&mut self, step: u64, limit: usize, meter: &mut AllocMeter) {
        self.table.retain_recent(&self.ids, step, KEEP_UNUSED_STEPS, limit, meter);
    }

    /// Takes the subscriptions the opener thread has finished.
    pub fn collect(&mut self, counters: &mut ProcessCounters) {
        self.table.collect(counters);
    }

    /// Whether every named neighbour has a subscription.
    pub fn all_subscribed(&self) -> bool {
        self.ids.iter().all(|&j| self.table.contains(j))
    }

    /// Sets up the subscriptions' connections to publishers that appeared.
    pub fn update_connections(&self) {
        self.table.update_connections();
    }

    /// Takes and checks every waiting sample.
    pub fn drain(&mut self, counters: &mut ProcessCounters) {
        self.table.drain(counters);
    }

    /// Takes and checks the waiting samples of each subscription up to the first of `step` or
    /// later (lockstep).
    pub fn drain_up_to(&mut self, step: u64, counters: &mut ProcessCounters) {
        self.table.drain_up_to(step, counters);
    }

    /// Whether every named neighbour's state of `step` is in.
    pub fn all_at(&self, step: u64) -> bool {
        self.ids.iter().all(|&j| self.table.at_step(j, step).is_some())
    }

    /// The named neighbours whose state of `step` is not in.
    pub fn missing_at(&self, step: u64) -> impl Iterator<Item = u32> + '_ {
        self.ids.iter().copied().filter(move |&j| self.table.at_step(j, step).is_none())
    }

    /// The age at `now_ns` of each named neighbour's newest state, by neighbour.
    pub fn ages(&self, now_ns: u64) -> impl Iterator<Item = u64> + '_ {
        self.ids
            .iter()
            .filter_map(move |&j| self.table.newest(j).map(|r| now_ns.saturating_sub(r.publish_ns)))
    }

    /// The named neighbours' states of `step` (`None`: the newest of each), those that are in.
    pub fn take_states(&mut self, step: Option<u64>) -> &[NeighbourState] {
        self.states.clear();
        for &j in &self.ids {
            let r = match step {
                Some(k) => self.table.at_step(j, k),
                None => self.table.newest(j),
            };
            if let Some(r) = r {
                let _ = self.states.try_push(NeighbourState { id: j, state: r.state });
            }
        }
        &self.states
    }

    /// How long opening subscriptions took.
    pub fn subscribe_time(&self) -> &NanosHistogram {
        &self.table.subscribe_time
    }
}
