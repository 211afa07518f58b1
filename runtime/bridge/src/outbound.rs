//! The bridge's two ends in the local iceoryx2 domain: [`Outbound`] reads the local robots'
//! states and sends them as batches; [`Mirror`] publishes the remote robots' states as the one
//! publisher of each of their services, with a robot's settings (`covey_node::links`).
//!
//! Batches: lockstep sends one per step, once every local robot's state of the step is in (so a
//! host's step costs one Zenoh message however many robots it runs), or after [`LINGER_NS`] if
//! one is missing; realtime sends what one look found (robots are phase-spread over the period,
//! so holding a state for the host's last robot would age it by up to a period), and looks when
//! a local robot's publish wakes it ([`PublishWake`]) rather than every 50 us.

use crate::gaps::{unix_ms, Gap, Gaps};
use crate::inbound::Sink;
use crate::wire::BatchWriter;
use crate::{now_ns, us32};
use covey_node::counters::{NanosHistogram, SequenceTracker};
use covey_node::links::publish_wake::PublishWake;
use covey_node::links::{Links, StatePublisher, StateSubscriber, Wake, WakeNotifier};
use covey_wire::RobotStateSample;
use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Duration;
use zenoh::Wait;

/// Lockstep: how long a partial batch waits for the host's missing robots.
pub const LINGER_NS: u64 = 5_000_000;
/// Lockstep: the last batch is sent again after this long without a new one. A put made before
/// Zenoh knew a peer's subscriber reaches nobody, and lockstep never sends that step again: the
/// peer's robots would wait for it. The copy is dropped by the receiver as not newer.
pub const RESEND_NS: u64 = 50_000_000;
/// Lockstep: each further copy of the same batch waits twice as long as the one before, up to
/// this. A host that waits for a stopped or starved peer would otherwise put twenty copies a
/// second to a peer that reads none: they fill the link, the put blocks, and Zenoh closes a
/// link whose blocked put waited 5 s (the session ends, and the peer's robots are gone).
pub const RESEND_MAX_NS: u64 = 1_000_000_000;

/// The publishers of the remote robots in this host's domain.
pub struct Mirror {
    publishers: Vec<Option<StatePublisher>>,
    /// Lockstep: wakes this host's discovery after each mirrored state. Not the barrier's
    /// announcement: a mirrored state can come before this host's discovery set the step's
    /// count, and an early count could ask the oracle to answer a step before the local robots'
    /// requests are in; so the count is the local robots' only, never complete, and discovery
    /// asks the oracle itself once every state (local and mirrored) of the step is in.
    announce: Option<WakeNotifier>,
    pid: u32,
}

impl Mirror {
    /// The one publisher of each robot of `remote`; `lockstep` announces each mirrored state.
    ///
    /// # Errors
    /// A service cannot be opened or its publisher slot is taken.
    pub fn open(
        links: &Links,
        robots: usize,
        remote: &[u32],
        lockstep: bool,
    ) -> Result<Mirror, crate::BridgeError> {
        let mut publishers: Vec<Option<StatePublisher>> = (0..robots).map(|_| None).collect();
        for &r in remote {
            publishers[r as usize] = Some(links.state_publisher(r)?);
        }
        let announce = if lockstep { Some(links.discovery_waker()?) } else { None };
        Ok(Mirror { publishers, announce, pid: std::process::id() })
    }
}

impl Sink for Mirror {
    fn publish(&mut self, s: &RobotStateSample) -> Result<(), String> {
        let id = s.robot_id as usize;
        let p = self.publishers.get_mut(id).and_then(Option::as_mut).ok_or("no publisher for that robot")?;
        // No update_connections here: `send` connects a new subscriber itself (iceoryx2 0.10).
        let loaned = p.loan_uninit().map_err(|e| format!("{e:?}"))?;
        let mut sample = *s;
        // The remote robot's pid means nothing here: the process behind the state is this one.
        sample.pid = self.pid;
        loaned.write_payload(sample).send().map_err(|e| format!("{e:?}"))?;
        if let Some(n) = &self.announce {
            let _ = n.notify();
        }
        Ok(())
    }

    fn refresh(&mut self) {
        for p in self.publishers.iter_mut().flatten() {
            let _ = p.update_connections();
        }
    }
}

/// The local robots' states going out.
pub struct Outbound {
    subs: Vec<StateSubscriber>,
    /// The local robots' ids, in the order of `subs`.
    robots: Vec<u32>,
    /// Each local robot's sequence numbers as the bridge picked them up.
    picked: Vec<SequenceTracker>,
    /// States a local robot published that the bridge never picked up (its subscription's
    /// buffer overflowed while the bridge did not run): lost before any batch, on every link.
    pub pickup_missed: u64,
    pub pickup_gaps: Gaps,
    fresh: Vec<bool>,
    writer: BatchWriter,
    lockstep: bool,
    /// Lockstep: the robots announce on discovery's wake event; the bridge listens there too.
    wake: Option<Wake>,
    /// Realtime: the local robots wake the bridge when they publish; the count before the last
    /// look (see [`PublishWake`]).
    published: Option<PublishWake>,
    seen: u32,
    pending_since: Option<u64>,
    /// Lockstep: each local robot's newest state, and when a batch last went (see
    /// [`RESEND_NS`]).
    newest: Vec<Option<RobotStateSample>>,
    /// Lockstep: each local robot's state before its newest, resent with it. A host can be one
    /// step ahead of a peer that missed its batch of that step (a first put made before Zenoh
    /// here knew the peer's subscriber reaches nobody), and the peer waits for exactly it.
    before: Vec<Option<RobotStateSample>>,
    last_sent_ns: u64,
    /// Lockstep: how long after the last put the next copy goes (see [`RESEND_MAX_NS`]).
    resend_after_ns: u64,
    pub batches: u64,
    pub states: u64,
    /// Lockstep: states sent again (see [`RESEND_NS`]), not in `states`.
    pub resent: u64,
    pub bytes: u64,
    /// First state of a batch in hand to Zenoh's put returned (the bridge's own time).
    pub work: NanosHistogram,
    /// Of `work`, the bridge's own part: the look's start to the put called (draining the
    /// subscriptions, encoding the batch).
    pub own: NanosHistogram,
    /// Of `work`, Zenoh's put call (which raw Zenoh pays too).
    pub put: NanosHistogram,
    /// A local robot's publish to its state in the bridge's hand (the wake-up).
    pub pickup: NanosHistogram,
}

impl Outbound {
    /// # Errors
    /// A local robot's service cannot be opened.
    pub fn open(links: &Links, local: &[u32], lockstep: bool) -> Result<Outbound, crate::BridgeError> {
        let subs = local.iter().map(|&r| links.state_subscriber(r)).collect::<Result<Vec<_>, _>>()?;
        let wake = if lockstep { Some(links.discovery_wake()?) } else { None };
        let published = if lockstep { None } else { Some(links.publish_wake()?) };
        let mut writer = BatchWriter::default();
        writer.begin();
        Ok(Outbound {
            fresh: vec![false; subs.len()],
            robots: local.to_vec(),
            picked: vec![SequenceTracker::default(); local.len()],
            pickup_missed: 0,
            pickup_gaps: Gaps::default(),
            subs,
            writer,
            lockstep,
            wake,
            published,
            seen: 0,
            pending_since: None,
            newest: vec![None; local.len()],
            before: vec![None; local.len()],
            last_sent_ns: 0,
            resend_after_ns: RESEND_NS,
            batches: 0,
            states: 0,
            resent: 0,
            bytes: 0,
            work: NanosHistogram::default(),
            own: NanosHistogram::default(),
            put: NanosHistogram::default(),
            pickup: NanosHistogram::default(),
        })
    }

    /// Each local robot's newest state the bridge has picked up, in the order of the robots
    /// it was opened with.
    pub fn newest(&self) -> &[Option<RobotStateSample>] {
        &self.newest
    }

    pub fn subscriptions(&self) -> usize {
        self.subs.len()
    }

    /// Takes every new local state and sends a batch if one is due.
    ///
    /// # Errors
    /// Zenoh refused the put.
    pub fn drain_and_send(
        &mut self,
        publisher: &zenoh::pubsub::Publisher<'_>,
        host: u32,
        now: u64,
    ) -> Result<(), crate::BridgeError> {
        if let Some(p) = &self.published {
            // Before the look: a publish after it wakes the next sleep.
            self.seen = p.mark();
        }
        for (i, sub) in self.subs.iter().enumerate() {
            while let Ok(Some(sample)) = sub.receive() {
                let s = sample.payload();
                self.pickup.record(now.saturating_sub(s.publish_time_ns));
                let missed = self.picked[i].observe(s.sequence);
                if missed > 0 {
                    self.pickup_missed += missed;
                    let (robot, unix_ms) = (self.robots[i], unix_ms());
                    self.pickup_gaps.note(Gap { at_ns: now, unix_ms, robot, missed, ..Default::default() });
                }
                self.writer.push(s);
                self.before[i] = self.newest[i].replace(*s);
                self.fresh[i] = true;
                self.pending_since.get_or_insert(now);
            }
        }
        let Some(since) = self.pending_since else {
            if self.lockstep && self.last_sent_ns > 0 && now > self.last_sent_ns + self.resend_after_ns {
                // Every local robot's newest two states, so a lost partial batch is covered too.
                self.last_sent_ns = now;
                self.resend_after_ns = (2 * self.resend_after_ns).min(RESEND_MAX_NS);
                for st in self.before.iter().chain(&self.newest).flatten() {
                    self.writer.push(st);
                    self.resent += 1;
                }
                let msg = self.writer.finish(host, self.batches, us32(now_ns()));
                publisher.put(msg).wait().map_err(|e| crate::BridgeError::Send(e.to_string()))?;
                self.writer.begin();
            }
            return Ok(());
        };
        let whole = self.fresh.iter().all(|&f| f);
        if self.lockstep && !whole && now < since + LINGER_NS {
            return Ok(());
        }
        let count = u64::from(self.writer.count());
        let put_ns = now_ns();
        let msg = self.writer.finish(host, self.batches, us32(put_ns));
        self.bytes += msg.len() as u64;
        self.last_sent_ns = now;
        self.resend_after_ns = RESEND_NS;
        publisher.put(msg).wait().map_err(|e| crate::BridgeError::Send(e.to_string()))?;
        let done = now_ns();
        self.work.record(done.saturating_sub(now));
        self.own.record(put_ns.saturating_sub(now));
        self.put.record(done.saturating_sub(put_ns));
        self.batches += 1;
        self.states += count;
        self.writer.begin();
        self.fresh.fill(false);
        self.pending_since = None;
        Ok(())
    }

    /// Lockstep: how long until a partial batch must go.
    pub fn wait_hint(&self, now: u64) -> Option<u64> {
        self.pending_since.map(|s| (s + LINGER_NS).saturating_sub(now))
    }

    /// Sleeps up to `d` or until a local robot publishes (lockstep: announces) a state.
    pub fn wait(&self, d: Duration) {
        match (&self.wake, &self.published) {
            (Some(w), _) => {
                let _ = w.timed_wait(|_| {}, d);
            }
            (None, Some(p)) => {
                let _ = p.sleep_unless_published(self.seen, d);
            }
            (None, None) => std::thread::sleep(d),
        }
    }
}
