//! A robot's subscriptions to other robots and the states it has received from them, in storage
//! fixed at start-up: the table holds at most [`LINK_CAPACITY`] subscriptions, and the opener
//! thread that opens (and closes) them talks to the control loop through fixed-capacity mailboxes,
//! so nothing here allocates on the control thread once the run is going.

use crate::bounded::Bounded;
use covey_core::{Region, RobotState};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{NanosHistogram, ProcessCounters, SequenceTracker};
use covey_node::links::{LinkError, Links, StateSubscriber};
use iceoryx2::port::update_connections::UpdateConnections;
use std::sync::{Arc, Condvar, Mutex, PoisonError};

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
    links: Bounded<Link>,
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
            links: Bounded::with_capacity(LINK_CAPACITY),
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
        if let Err(link) = self.links.push(link) {
            counters.subscriptions_refused += 1;
            retire(opener, link.subscriber);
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

/// A subscription opened by the opener thread.
pub struct Opened {
    pub id: u32,
    pub subscriber: Result<StateSubscriber, LinkError>,
    pub took_ns: u64,
}

/// The opener's mailboxes; each is preallocated to [`LINK_CAPACITY`] and the control thread
/// never pushes beyond it.
struct Mailbox {
    asked: Vec<u32>,
    done: Vec<Opened>,
    retired: Vec<StateSubscriber>,
    closed: bool,
}

struct Shared {
    mailbox: Mutex<Mailbox>,
    wake: Condvar,
}

/// A thread that opens and closes subscriptions, so that their cost (milliseconds, far more when
/// hundreds of processes open at once, and the allocations that come with it) never falls on the
/// control loop. It talks to the loop through a mutex and a condition variable (futexes: no
/// allocation) over fixed-capacity mailboxes.
pub struct Opener {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Opener {
    /// Starts the thread; it opens through `links` and ends when the opener is dropped.
    ///
    /// # Errors
    /// The thread cannot be started.
    pub fn spawn(links: Arc<Links>) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            mailbox: Mutex::new(Mailbox {
                asked: Vec::with_capacity(LINK_CAPACITY),
                done: Vec::with_capacity(LINK_CAPACITY),
                retired: Vec::with_capacity(LINK_CAPACITY),
                closed: false,
            }),
            wake: Condvar::new(),
        });
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("subscription-opener".into())
            .spawn(move || open_loop(&theirs, &links))?;
        Ok(Opener { shared, thread: Some(thread) })
    }

    fn mailbox(&self) -> std::sync::MutexGuard<'_, Mailbox> {
        self.shared.mailbox.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Asks for a subscription to `id`; false if the mailbox is full.
    fn ask(&self, id: u32) -> bool {
        let mut m = self.mailbox();
        if m.asked.len() >= LINK_CAPACITY {
            return false;
        }
        m.asked.push(id);
        drop(m);
        self.shared.wake.notify_one();
        true
    }

    fn take_done(&self) -> Option<Opened> {
        self.mailbox().done.pop()
    }

    fn retire(&self, subscriber: StateSubscriber) {
        let mut m = self.mailbox();
        if m.retired.len() < LINK_CAPACITY {
            m.retired.push(subscriber);
            drop(m);
            self.shared.wake.notify_one();
        } else {
            drop(m);
            drop(subscriber);
        }
    }
}

fn open_loop(shared: &Shared, links: &Links) {
    loop {
        let mut m = shared.mailbox.lock().unwrap_or_else(PoisonError::into_inner);
        while m.asked.is_empty() && m.retired.is_empty() && !m.closed {
            m = shared.wake.wait(m).unwrap_or_else(PoisonError::into_inner);
        }
        if let Some(old) = m.retired.pop() {
            drop(m);
            drop(old);
            continue;
        }
        let Some(id) = m.asked.pop() else {
            // Closed and nothing left to do.
            return;
        };
        drop(m);
        let started = monotonic_ns();
        let subscriber = links.state_subscriber(id);
        if let Ok(s) = &subscriber {
            // Connects to the publisher here, not in the control loop's first receive.
            let _ = s.update_connections();
        }
        let took_ns = monotonic_ns() - started;
        let mut m = shared.mailbox.lock().unwrap_or_else(PoisonError::into_inner);
        m.done.push(Opened { id, subscriber, took_ns });
    }
}

impl Drop for Opener {
    fn drop(&mut self) {
        self.mailbox().closed = true;
        self.shared.wake.notify_one();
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
