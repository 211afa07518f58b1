//! What a bridge receives from other hosts: the checks every state passes (the batch's header,
//! the host-ownership rule, covey_wire's receiver checks, newer than what was mirrored), the
//! link faults, and the hand-over to the local publishers (a [`Sink`]).
//!
//! A host may speak only for the robots the plan assigns to it: a batch arrives on its sender's
//! key expression (`covey/state/<h>`, which Zenoh's access control lets only host h publish), its
//! header must name the same host, and every state in it must be of a robot that host owns.

use crate::faults::{Fate, LinkDice, LinkFaults};
use crate::gaps::{unix_ms, Gap, Gaps, Holes, Seen, Ticks};
use crate::wire::{self, Header, WireError};
use covey_core::Region;
use covey_node::counters::{NanosHistogram, Percentiles, ProcessCounters};
use covey_wire::{Rejection, RobotStateSample};
use serde::Serialize;
use std::collections::BinaryHeap;

/// The key expression host `h` publishes its robots' states on.
pub fn state_key(host: u32) -> String {
    format!("covey/state/{host}")
}

/// The key expression every bridge subscribes to.
pub const ALL_STATES: &str = "covey/state/*";

/// The host a state key belongs to.
pub fn key_host(key: &str) -> Option<u32> {
    key.strip_prefix("covey/state/")?.parse().ok()
}

/// Why a received batch or state was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("{0}")]
    Wire(WireError),
    #[error("the batch arrived on a key expression that is not a host's state key")]
    BadKey,
    #[error("the batch's header names another host than its key expression")]
    HeaderHost,
    #[error("the batch comes from a host that is not in the plan")]
    UnknownHost,
    #[error("the batch comes from this host itself")]
    Echo,
    #[error("a host spoke for a robot the plan does not give it")]
    NotOwner,
    #[error("{0}")]
    Rejected(Rejection),
}

/// The rules a received state must pass, from the run's plan and scenario.
#[derive(Debug, Clone)]
pub struct Admission {
    pub me: u32,
    /// The owning host of each robot (index: robot id).
    pub owners: Vec<u32>,
    pub hosts: usize,
    pub region: Region,
    pub basis_len: usize,
}

impl Admission {
    /// The sender of a batch that arrived on `key` with `header`.
    ///
    /// # Errors
    /// The key, the header's host or the host itself is not acceptable.
    pub fn sender(&self, key: &str, header: &Header) -> Result<u32, Refusal> {
        let from = key_host(key).ok_or(Refusal::BadKey)?;
        if header.host != from {
            return Err(Refusal::HeaderHost);
        }
        if from as usize >= self.hosts {
            return Err(Refusal::UnknownHost);
        }
        if from == self.me {
            return Err(Refusal::Echo);
        }
        Ok(from)
    }

    /// A state host `from` sent.
    ///
    /// # Errors
    /// The robot is not `from`'s, or the state fails a receiver check.
    pub fn state(&self, from: u32, s: &RobotStateSample) -> Result<(), Refusal> {
        if self.owners.get(s.robot_id as usize) != Some(&from) {
            return Err(Refusal::NotOwner);
        }
        s.to_state(s.robot_id, &self.region, self.basis_len).map(|_| ()).map_err(Refusal::Rejected)
    }
}

/// Where admitted states go: the local publisher of each remote robot.
pub trait Sink {
    /// Publishes `s` as robot `s.robot_id`'s state in this host's domain.
    ///
    /// # Errors
    /// The local transport refused it (a sentence).
    fn publish(&mut self, s: &RobotStateSample) -> Result<(), String>;

    /// Keeps the local publishers' connections fresh, so that a robot that subscribes to a
    /// mirrored neighbour late gets its history (a lockstep robot waits for it).
    fn refresh(&mut self) {}
}

/// What happened on one incoming link (from another host to this one).
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkCounters {
    pub from: u32,
    pub to: u32,
    pub batches: u64,
    pub states: u64,
    /// Published into this host's domain.
    pub delivered: u64,
    /// Gaps in a robot's sequence numbers among the states that arrived (lost in transit or by
    /// the sender), counted per robot, less those that arrived after all (`recovered`).
    pub lost: u64,
    /// States counted lost when a newer one of the robot came, that arrived after all
    /// (reordered, or lockstep's resend): taken off `lost` (delivered or superseded instead).
    pub recovered: u64,
    /// The sender's batches that did not arrive (gaps in the header's tick): Zenoh messages lost
    /// between the bridges, as opposed to states the sender never put in a batch.
    pub batches_missed: u64,
    /// Each gap with its times (the first [`crate::gaps::KEPT_GAPS`]).
    pub gaps: Gaps,
    /// Delivered, but older than one period of the run when published here (the robot's
    /// publish to this publish; emulated hosts share the clock): a neighbour ticking at the run's
    /// rate had a period of its own to use a fresher state. Always 0 without a period.
    pub late: u64,
    /// Arrived after a newer state of the same robot was mirrored (reordered, duplicated or
    /// delayed past it): not published.
    pub superseded: u64,
    /// Still waiting out a fault's delay or held for reordering when the bridge stopped.
    pub pending: u64,
    pub refused: u64,
    pub dropped_fault: u64,
    pub dropped_partition: u64,
    pub duplicated: u64,
    pub reordered: u64,
    /// Publish by the robot to publish here (emulated hosts share the clock), ns.
    pub age: Percentiles,
    #[serde(skip)]
    age_hist: NanosHistogram,
    #[serde(skip)]
    dice: Option<LinkDice>,
    #[serde(skip)]
    held: Option<RobotStateSample>,
    #[serde(skip)]
    ticks: Ticks,
}

impl LinkCounters {
    pub fn settle(&mut self, start_ns: u64) {
        self.age = self.age_hist.summary();
        self.gaps.settle(start_ns);
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    due_ns: u64,
    order: u64,
    link: usize,
    sample: RobotStateSample,
}

impl Eq for Pending {}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // The earliest first out of a max-heap.
        (other.due_ns, other.order).cmp(&(self.due_ns, self.order))
    }
}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// The inbound side of a bridge: admission, faults, ordering, publishing.
pub struct Inbound<S: Sink> {
    pub admission: Admission,
    pub sink: S,
    faults: LinkFaults,
    pub links: Vec<LinkCounters>,
    /// (step, sequence) of the newest state mirrored per robot.
    newest: Vec<Option<(u64, u64)>>,
    /// Lockstep (`backfill`): the step mirrored per robot before its newest.
    before: Vec<Option<u64>>,
    /// Lockstep: a state one step older than the robot's newest mirrored one, and not mirrored
    /// itself, is still published (a peer one step ahead resends it: see
    /// `outbound::Outbound`'s `before`); this host's robots and discovery wait for it.
    pub backfill: bool,
    /// Each robot's sequence numbers as they arrived (a robot comes over one link only).
    sequences: Vec<Holes>,
    queue: BinaryHeap<Pending>,
    order: u64,
    scratch: Vec<RobotStateSample>,
    /// The run's start (CLOCK_MONOTONIC ns): partitions are timed from it.
    pub start_ns: u64,
    /// The run's period (ns): a delivered state older than this is late (0: none is).
    pub period_ns: u64,
    /// Realtime: the age of the neighbour data this host holds, sampled (told of each
    /// mirrored state here, of each local one by the loop).
    pub freshness: Option<crate::freshness::Freshness>,
    pub counters: ProcessCounters,
    /// Receipt of a batch to the last of its states published (the bridge's own time).
    pub work: NanosHistogram,
    /// The sender's send time to receipt here (emulated hosts only), ns.
    pub transit: NanosHistogram,
}

impl<S: Sink> Inbound<S> {
    pub fn new(admission: Admission, faults: LinkFaults, sink: S) -> Self {
        let seed = faults.seed.unwrap_or(1);
        let links = (0..admission.hosts as u32)
            .map(|from| {
                let dice = LinkDice::new(faults.on(from, admission.me), seed, from, admission.me);
                LinkCounters { from, to: admission.me, dice: Some(dice), ..Default::default() }
            })
            .collect();
        let robots = admission.owners.len();
        Inbound {
            admission,
            sink,
            faults,
            links,
            newest: vec![None; robots],
            before: vec![None; robots],
            backfill: false,
            sequences: vec![Holes::default(); robots],
            queue: BinaryHeap::with_capacity(4 * robots),
            order: 0,
            scratch: Vec::with_capacity(robots),
            start_ns: 0,
            period_ns: 0,
            freshness: None,
            counters: ProcessCounters::new("bridge", None),
            work: NanosHistogram::default(),
            transit: NanosHistogram::default(),
        }
    }

    /// Takes one message that arrived on `key` at `now_ns` (CLOCK_MONOTONIC).
    pub fn receive(&mut self, key: &str, msg: &[u8], now_ns: u64) {
        let header = match wire::read_header(msg) {
            Ok(h) => h,
            Err(e) => return self.refuse(None, Refusal::Wire(e), 1),
        };
        let from = match self.admission.sender(key, &header) {
            Ok(f) => f,
            Err(e) => return self.refuse(key_host(key), e, u64::from(header.count)),
        };
        let link = from as usize;
        self.links[link].batches += 1;
        let batches_missed = self.links[link].ticks.observe(header.tick);
        self.links[link].batches_missed += batches_missed;
        let mut states = std::mem::take(&mut self.scratch);
        if let Err(e) = wire::states(msg, &header, &mut states) {
            self.scratch = states;
            return self.refuse(Some(from), Refusal::Wire(e), u64::from(header.count));
        }
        self.transit.record(u64::from(crate::us32(now_ns).wrapping_sub(header.sent_us)) * 1000);
        let cut = self.faults.partitioned(from, self.admission.me, self.elapsed_s(now_ns));
        for s in &states {
            self.links[link].states += 1;
            if let Err(e) = self.admission.state(from, s) {
                self.refuse(Some(from), e, 1);
                continue;
            }
            // Before the partition's drop: a state it dropped is counted there, not again as a
            // gap when the next one comes through.
            let l = &mut self.links[link];
            match self.sequences[s.robot_id as usize].observe(s.sequence) {
                Seen::Newer(missed) if missed > 0 => {
                    l.lost += missed;
                    self.counters.samples_missed += missed;
                    let (robot, tick, unix_ms) = (s.robot_id, header.tick, unix_ms());
                    l.gaps.note(Gap {
                        at_ns: now_ns,
                        unix_ms,
                        robot,
                        missed,
                        tick,
                        batches_missed,
                        at_s: 0.0,
                    });
                }
                Seen::Filled => {
                    l.lost = l.lost.saturating_sub(1);
                    l.recovered += 1;
                    self.counters.samples_missed = self.counters.samples_missed.saturating_sub(1);
                }
                Seen::Newer(_) | Seen::Again => {}
            }
            if cut {
                l.dropped_partition += 1;
                continue;
            }
            self.counters.samples_received += 1;
            self.schedule(link, *s, now_ns);
        }
        self.scratch = states;
        // Not `release`: the loop refreshes the publishers' connections; a publish connects
        // its own publisher's new subscribers.
        self.publish_due(now_ns);
        self.work.record(crate::now_ns().saturating_sub(now_ns));
    }

    fn elapsed_s(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    fn refuse(&mut self, from: Option<u32>, why: Refusal, n: u64) {
        for _ in 0..n.max(1) {
            self.counters.reject(why);
        }
        if let Some(l) = from.and_then(|f| self.links.get_mut(f as usize)) {
            l.refused += n.max(1);
        }
    }

    fn push(&mut self, link: usize, sample: RobotStateSample, due_ns: u64) {
        self.order += 1;
        self.queue.push(Pending { due_ns, order: self.order, link, sample });
    }

    fn schedule(&mut self, link: usize, s: RobotStateSample, now_ns: u64) {
        let l = &mut self.links[link];
        let dice = l.dice.as_mut().expect("every link has its dice");
        if dice.is_clean() {
            // Nothing held back: published at once, in the batch's order, as the queue would
            // have (its order is the arrival order for equal times), without the queue's two
            // copies of the sample.
            if self.queue.is_empty() {
                self.deliver(link, &s);
                return;
            }
            return self.push(link, s, now_ns);
        }
        match dice.roll() {
            Fate::Dropped => l.dropped_fault += 1,
            Fate::Delivered { delay_ns, copy_ns, held } => {
                if let Some(c) = copy_ns {
                    l.duplicated += 1;
                    self.push(link, s, now_ns + c);
                }
                let l = &mut self.links[link];
                if held && l.held.is_none() {
                    l.reordered += 1;
                    l.held = Some(s);
                } else {
                    let before = l.held.take();
                    self.push(link, s, now_ns + delay_ns);
                    if let Some(h) = before {
                        // Released behind the state that overtook it.
                        self.push(link, h, now_ns + delay_ns);
                    }
                }
            }
        }
    }

    /// Settles every link's summaries, with what still waits in the queue or is held back
    /// counted as pending (at the bridge's end).
    pub fn settle(&mut self) {
        for l in &mut self.links {
            l.pending = u64::from(l.held.is_some());
        }
        for p in &self.queue {
            self.links[p.link].pending += 1;
        }
        for l in &mut self.links {
            l.settle(self.start_ns);
        }
    }

    /// When the next delayed state is due (None: nothing waits).
    pub fn next_due(&self) -> Option<u64> {
        self.queue.peek().map(|p| p.due_ns)
    }

    /// Publishes every state due by `now_ns` (oldest first), skipping those older than what
    /// was already mirrored of their robot. Returns how many were published.
    pub fn release(&mut self, now_ns: u64) -> usize {
        self.sink.refresh();
        self.publish_due(now_ns)
    }

    fn publish_due(&mut self, now_ns: u64) -> usize {
        let mut published = 0;
        while self.queue.peek().is_some_and(|p| p.due_ns <= now_ns) {
            let p = self.queue.pop().expect("peeked");
            published += usize::from(self.deliver(p.link, &p.sample));
        }
        published
    }

    /// Publishes `s` (from link `link`) unless it is older than what was mirrored of its
    /// robot. True if it was published.
    fn deliver(&mut self, link: usize, s: &RobotStateSample) -> bool {
        let id = s.robot_id as usize;
        let key = (s.step, s.sequence);
        let backfill = self.backfill
            && self.newest[id].is_some_and(|n| s.step + 1 == n.0)
            && self.before[id] != Some(s.step);
        if !backfill && self.newest[id].is_some_and(|n| key <= n) {
            self.links[link].superseded += 1;
            return false;
        }
        if self.sink.publish(s).is_err() {
            self.counters.reject("the local publisher refused a mirrored state");
            return false;
        }
        if backfill {
            self.before[id] = Some(s.step);
        } else {
            self.before[id] = self.newest[id].map(|n| n.0);
            self.newest[id] = Some(key);
        }
        let l = &mut self.links[link];
        l.delivered += 1;
        let age = crate::now_ns().saturating_sub(s.publish_time_ns);
        l.age_hist.record(age);
        if self.period_ns > 0 && age > self.period_ns {
            l.late += 1;
        }
        if let Some(f) = &mut self.freshness {
            f.saw(s.robot_id, s.step, s.publish_time_ns);
        }
        self.counters.samples_sent += 1;
        true
    }
}

#[cfg(test)]
#[path = "inbound_tests.rs"]
mod tests;
