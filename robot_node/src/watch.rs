//! What a robot watches about itself while it runs: deadline overruns in a row (the watchdog),
//! its heartbeat file, and where its control thread allocates (it should not, anywhere).

use crate::alloc_count::thread_allocations;
use covey_node::counters::ProcessCounters;
use covey_node::heartbeat::Heartbeat;
use std::collections::BTreeMap;

/// Counts deadline overruns in a row; a streak that reaches the limit flags the process.
#[derive(Debug, Clone, Copy, Default)]
pub struct Watchdog {
    /// Overruns in a row that flag (0: never).
    limit: u64,
    streak: u64,
    longest: u64,
    flagged: bool,
    /// Times a streak reached the limit.
    flags: u64,
}

/// What one observation did to the watchdog.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    Fine,
    /// This overrun made the streak reach the limit.
    Flagged {
        first: bool,
    },
}

impl Watchdog {
    pub fn new(limit: u64) -> Self {
        Watchdog { limit, ..Default::default() }
    }

    /// Notes one wake-up: `overrun` if it came later than one period after its deadline.
    pub fn observe(&mut self, overrun: bool) -> Watch {
        if !overrun {
            self.streak = 0;
            return Watch::Fine;
        }
        self.streak += 1;
        self.longest = self.longest.max(self.streak);
        if self.limit > 0 && self.streak == self.limit {
            let first = !self.flagged;
            self.flagged = true;
            self.flags += 1;
            return Watch::Flagged { first };
        }
        Watch::Fine
    }

    pub fn streak(&self) -> u64 {
        self.streak
    }

    pub fn flagged(&self) -> bool {
        self.flagged
    }

    /// Writes the watchdog's totals into the process counters.
    pub fn report(&self, counters: &mut ProcessCounters) {
        counters.watchdog_flags = self.flags;
        counters.longest_overrun_streak = self.longest;
    }
}

/// The phases of a control step whose allocations are told apart (the iceoryx2 ones nest inside
/// the others); `loop_allocations_by_part` in the counters, by their names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for the deadline, the wake event or the next sample (clock, iceoryx2 event).
    Wait,
    /// Receiving the graph (iceoryx2 subscriber).
    Graph,
    /// Receiving and checking the neighbours' states (iceoryx2 subscribers).
    Neighbours,
    /// Asking the oracle and taking its answer (iceoryx2 client, pending response).
    Oracle,
    /// `covey-core`: the cell, its moments and the adaptation step.
    Controller,
    /// Writing the record line.
    Record,
    /// Loaning, writing and sending the state sample (iceoryx2 publisher).
    Publish,
    /// Notifying discovery (iceoryx2 event, lockstep).
    Notify,
    /// Asking for, taking and closing subscriptions (the opener's mailboxes).
    Subscriptions,
    /// The heartbeat and the watchdog.
    Watch,
    /// Inside iceoryx2 0.10: every loan of a sample or request (`Publisher::loan_uninit`,
    /// `Client::loan_uninit`) allocates the sample's reference-counted shared state
    /// (`ChunkMutSharedState::new` -> `ArcThreadSafetyPolicy::new`, an `Arc` or `Rc`): one
    /// allocation per loan, with no public way around it.
    Iceoryx2Loan,
    /// Inside iceoryx2 0.10: setting up a connection to a port that appeared (a neighbour that
    /// subscribed to this robot, a restarted publisher): `update_connections`, called
    /// explicitly before sending and receiving so that it is charged here, and `send`, which
    /// connects a port that appeared in between (on a loaded machine that window is long).
    /// Only when a connection changes, never per step.
    Iceoryx2Connections,
}

/// Phases whose allocations happen inside iceoryx2, reported apart from `loop_allocations`.
const ICEORYX2: [Phase; 2] = [Phase::Iceoryx2Loan, Phase::Iceoryx2Connections];

const PHASES: [(Phase, &str); 12] = [
    (Phase::Wait, "wait"),
    (Phase::Graph, "graph"),
    (Phase::Neighbours, "neighbours"),
    (Phase::Oracle, "oracle"),
    (Phase::Controller, "controller"),
    (Phase::Record, "record"),
    (Phase::Publish, "publish"),
    (Phase::Notify, "notify"),
    (Phase::Subscriptions, "subscriptions"),
    (Phase::Watch, "watch"),
    (Phase::Iceoryx2Loan, "iceoryx2 loan"),
    (Phase::Iceoryx2Connections, "iceoryx2 connections"),
];

/// Evaluates `$body` and charges what it allocated (and no phase inside it claimed) to `$phase` on
/// the meter `$meter`: `charged!(acc.meter, Phase::Record, record.write(k, &state))`.
macro_rules! charged {
    ($meter:expr, $phase:expr, $body:expr) => {{
        let mark = $meter.mark();
        let out = $body;
        $meter.charge($phase, mark);
        out
    }};
}
pub(crate) use charged;

/// A point in the count, for [`AllocMeter::charge`].
#[derive(Debug, Clone, Copy)]
pub struct Mark {
    at: u64,
    charged: u64,
}

/// Counts the control thread's allocations over the loop and charges them to the phases of the
/// step (one thread-local read per phase; nothing if the process does not count). Charges nest:
/// a phase charged inside another is not charged to the outer one as well.
#[derive(Debug, Clone, Default)]
pub struct AllocMeter {
    start: Option<u64>,
    end: Option<u64>,
    by_phase: [u64; PHASES.len()],
    charged: u64,
}

impl AllocMeter {
    /// The control thread's count now (0 without a counting allocator).
    #[inline]
    pub fn mark(&self) -> Mark {
        Mark { at: thread_allocations().unwrap_or(0), charged: self.charged }
    }

    /// Starts the counted region (what was charged before is forgotten).
    pub fn start(&mut self) {
        self.by_phase = [0; PHASES.len()];
        self.charged = 0;
        self.start = thread_allocations();
    }

    /// Charges what was allocated since `mark` (and not charged to a phase inside) to `phase`.
    #[inline]
    pub fn charge(&mut self, phase: Phase, mark: Mark) {
        let now = thread_allocations().unwrap_or(0);
        let inner = self.charged - mark.charged;
        let own = (now - mark.at).saturating_sub(inner);
        if own > 0 {
            let i = PHASES.iter().position(|(p, _)| *p == phase).unwrap_or(0);
            self.by_phase[i] += own;
            self.charged += own;
        }
    }

    /// Ends the counted region.
    pub fn stop(&mut self) {
        if self.end.is_none() {
            self.end = thread_allocations();
        }
    }

    /// Writes the loop's allocations into `counters`: `loop_allocations` (covey's own, everything
    /// but the iceoryx2 phases), `loop_allocations_iceoryx2`, and by phase where any.
    pub fn report(&self, counters: &mut ProcessCounters) {
        let (Some(start), Some(end)) = (self.start, self.end) else { return };
        let total = end - start;
        let inside: u64 = ICEORYX2
            .iter()
            .map(|phase| self.by_phase[PHASES.iter().position(|(p, _)| p == phase).unwrap_or(0)])
            .sum();
        counters.loop_allocations = Some(total - inside);
        counters.loop_allocations_iceoryx2 = Some(inside);
        counters.startup_allocations = Some(start);
        let mut by: BTreeMap<String, u64> = BTreeMap::new();
        for (i, (_, name)) in PHASES.iter().enumerate() {
            if self.by_phase[i] > 0 {
                by.insert((*name).to_string(), self.by_phase[i]);
            }
        }
        let charged: u64 = self.by_phase.iter().sum();
        if total > charged {
            by.insert("other".to_string(), total - charged);
        }
        counters.loop_allocations_by_part = by;
    }
}

/// The robot's heartbeat file and the cadence of its beats.
#[derive(Debug)]
pub struct Beats {
    /// To the record's writer thread (the loop never writes a file itself).
    writer: Option<crate::record::Spool>,
    /// Beat when this many steps or ticks passed since the last beat.
    every: u64,
    last: Option<u64>,
    /// Failed writes (the beat file is gone or the disk is full): counted, never fatal.
    pub failures: u64,
}

impl Beats {
    /// Beats into `writer` every `every` ticks (a missing writer: never).
    pub fn new(writer: Option<crate::record::Spool>, every: u64) -> Self {
        Beats { writer, every: every.max(1), last: None, failures: 0 }
    }

    /// Whether a beat is due at `tick`.
    pub fn due(&self, tick: u64) -> bool {
        self.last.is_none_or(|last| tick >= last + self.every)
    }

    /// Writes `beat` now and notes `tick` as the time of the last beat.
    pub fn beat(&mut self, tick: u64, beat: &Heartbeat) {
        self.last = Some(tick);
        if let Some(w) = &self.writer {
            // Never waits: a beat that does not fit is dropped and counted.
            if w.try_send(crate::record::Spooled::Beat(*beat)).is_err() {
                self.failures += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_streak_of_overruns_flags_once_per_streak() {
        let mut w = Watchdog::new(3);
        assert_eq!(w.observe(true), Watch::Fine);
        assert_eq!(w.observe(true), Watch::Fine);
        assert_eq!(w.observe(true), Watch::Flagged { first: true });
        assert_eq!(w.observe(true), Watch::Fine, "the same streak flags once");
        assert_eq!(w.streak(), 4);
        assert_eq!(w.observe(false), Watch::Fine);
        assert_eq!(w.streak(), 0);
        assert!(w.flagged(), "the flag stays");
        for _ in 0..2 {
            w.observe(true);
        }
        assert_eq!(w.observe(true), Watch::Flagged { first: false });
        let mut c = ProcessCounters::default();
        w.report(&mut c);
        assert_eq!((c.watchdog_flags, c.longest_overrun_streak), (2, 4));
    }

    #[test]
    fn a_limit_of_zero_never_flags() {
        let mut w = Watchdog::new(0);
        for _ in 0..1000 {
            assert_eq!(w.observe(true), Watch::Fine);
        }
        assert!(!w.flagged());
    }

    #[test]
    fn beats_come_at_their_cadence() {
        let mut b = Beats::new(None, 100);
        assert!(b.due(0));
        b.beat(0, &Heartbeat::default());
        assert!(!b.due(99));
        assert!(b.due(100));
        b.beat(250, &Heartbeat::default());
        assert!(!b.due(300) && b.due(350));
    }

    #[test]
    fn the_meter_charges_allocations_to_their_phase() {
        let mut m = AllocMeter::default();
        m.start();
        let outer = m.mark();
        let v = std::hint::black_box(vec![1u8; 16]);
        let inner = m.mark();
        let w = std::hint::black_box(vec![2u8; 16]);
        m.charge(Phase::Iceoryx2Loan, inner);
        m.charge(Phase::Publish, outer);
        m.stop();
        drop((v, w));
        let mut c = ProcessCounters::default();
        m.report(&mut c);
        let by = &c.loop_allocations_by_part;
        assert_eq!(by.get("iceoryx2 loan"), Some(&1), "{by:?}");
        assert_eq!(by.get("publish"), Some(&1), "the inner phase is not charged twice: {by:?}");
        assert_eq!(c.loop_allocations, Some(1), "covey's own: the outer vec");
        assert_eq!(c.loop_allocations_iceoryx2, Some(1));
    }
}
