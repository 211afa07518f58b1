//! A robot's subscriptions to other robots and the states it has received from them.

use covey_core::{Region, RobotState};
use covey_runtime::swarm::counters::{NanosHistogram, ProcessCounters, SequenceTracker};
use covey_runtime::swarm::links::{LinkError, Links, StateSubscriber};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;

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
    /// Subscriptions asked of the opener thread and not yet back.
    pending: BTreeSet<u32>,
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
            pending: BTreeSet::new(),
            subscribe_time: NanosHistogram::default(),
            region,
            basis_len,
        }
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
        let took = covey_runtime::swarm::clock::monotonic_ns() - started;
        self.insert(Opened { id, subscriber: Ok(subscriber), took_ns: took }, counters);
        Ok(())
    }

    /// Asks the opener thread for a subscription to `id` unless one exists or is on its way.
    pub fn request(&mut self, opener: &Opener, id: u32) {
        if !self.links.contains_key(&id) && self.pending.insert(id) && opener.ask.send(id).is_err() {
            self.pending.remove(&id);
        }
    }

    /// Takes the subscriptions the opener thread has finished (never blocks).
    pub fn collect(&mut self, opener: &Opener, counters: &mut ProcessCounters) {
        while let Ok(opened) = opener.done.try_recv() {
            self.insert(opened, counters);
        }
    }

    fn insert(&mut self, opened: Opened, counters: &mut ProcessCounters) {
        self.pending.remove(&opened.id);
        self.subscribe_time.record(opened.took_ns);
        match opened.subscriber {
            Ok(subscriber) => {
                counters.subscriptions += 1;
                self.links.insert(
                    opened.id,
                    Link {
                        subscriber,
                        last_needed: 0,
                        sequence: SequenceTracker::default(),
                        recent: [None; 3],
                    },
                );
            }
            Err(_) => counters.reject("a neighbour subscription could not be opened"),
        }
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

/// A subscription opened by the opener thread.
pub struct Opened {
    pub id: u32,
    pub subscriber: Result<StateSubscriber, LinkError>,
    pub took_ns: u64,
}

/// A thread that opens subscriptions, so that their cost (milliseconds, far more when hundreds
/// of processes open at once) never falls on the control loop.
pub struct Opener {
    ask: Sender<u32>,
    done: Receiver<Opened>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Opener {
    /// Starts the thread; it opens through `links` and ends when the opener is dropped.
    pub fn spawn(links: Arc<Links>) -> Self {
        let (ask, asked) = channel::<u32>();
        let (finished, done) = channel::<Opened>();
        let thread = std::thread::Builder::new()
            .name("subscription-opener".into())
            .spawn(move || {
                for id in asked {
                    let started = covey_runtime::swarm::clock::monotonic_ns();
                    let subscriber = links.state_subscriber(id);
                    let took_ns = covey_runtime::swarm::clock::monotonic_ns() - started;
                    if finished.send(Opened { id, subscriber, took_ns }).is_err() {
                        break;
                    }
                }
            })
            .ok();
        Opener { ask, done, thread }
    }
}

impl Drop for Opener {
    fn drop(&mut self) {
        // Closing the request channel ends the thread's loop.
        let (closed, _) = channel();
        self.ask = closed;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl std::fmt::Debug for Opener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Opener")
    }
}
