//! What a robot counts about itself while it runs: the process counters, the realtime loop's
//! histograms (wake-up lateness, the age of its neighbours' data, the work of a tick), where its
//! control thread allocates, the watchdog and the heartbeat. All of it is sized at start-up.

use crate::watch::{AllocMeter, Beats, Watch, Watchdog};
use covey_node::clock::monotonic_ns;
use covey_node::counters::{
    CoarseHistogram, LoopHistograms, NanosHistogram, PhaseClock, ProcessCounters, WorstWakes,
};
use covey_node::heartbeat::Heartbeat;
use covey_wire::MeasurementStatus;

/// The oracle's answer to a request, if one came: the measurement or the status it gave.
pub type Answer = Option<Result<f64, MeasurementStatus>>;

/// The phases of a realtime tick that are timed, in the loop's order; `tick_phases` in the
/// counters by the names of [`TICK_PHASES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickPhase {
    /// From the deadline to running again (the wake-up's lateness: the kernel's wake-up and the
    /// wait for a CPU).
    WakeUp,
    /// Taking the newest graph, the ids it names, and iceoryx2's connection upkeep.
    Graph,
    /// Draining the neighbours' state subscribers and checking each sample.
    Receive,
    /// Taking the oracle's answer and sending the next request.
    Oracle,
    /// Handing the record line to the writer thread.
    Record,
    /// Hold or step: covey-core's cell, moments and adaptation step.
    Controller,
    /// Loaning, writing and sending the state sample.
    Publish,
    /// Asking for, taking and closing neighbour subscriptions.
    Subscriptions,
    /// The watchdog and the heartbeat.
    Heartbeats,
}

/// The names of the [`TickPhase`]s, by their index.
pub const TICK_PHASES: [&str; 9] = [
    "wake-up",
    "graph handling",
    "receive and checks",
    "oracle",
    "record",
    "controller",
    "publish",
    "subscriptions",
    "heartbeats",
];

/// A robot's accounts.
pub struct Accounts {
    pub counters: ProcessCounters,
    /// Charges the loop's allocations to the phases of a step.
    pub meter: AllocMeter,
    /// Times the phases of a realtime tick.
    pub phases: PhaseClock<9>,
    lateness: NanosHistogram,
    /// The heartbeat's lateness p99 and data age p50, from 296 buckets rather than the
    /// 28,000 of a [`NanosHistogram`] (a scan of those once a second in every robot was 2% of
    /// a 500-robot swarm's CPU, measured with perf).
    beat_lateness: CoarseHistogram,
    beat_age: CoarseHistogram,
    worst_wakes: WorstWakes,
    data_age: NanosHistogram,
    tick_work: NanosHistogram,
    watchdog: Watchdog,
    beats: Beats,
    /// The position last published, for the heartbeat (`covey top` draws the swarm from it).
    pub position: covey_core::Point,
}

impl Accounts {
    /// Fresh accounts over `counters`, with a watchdog that flags `watchdog_overruns` deadline
    /// overruns in a row.
    pub fn new(counters: ProcessCounters, watchdog_overruns: u64, beats: Beats) -> Self {
        Accounts {
            counters,
            meter: AllocMeter::default(),
            phases: PhaseClock::default(),
            lateness: NanosHistogram::default(),
            beat_lateness: CoarseHistogram::default(),
            beat_age: CoarseHistogram::default(),
            worst_wakes: WorstWakes::default(),
            data_age: NanosHistogram::default(),
            tick_work: NanosHistogram::default(),
            watchdog: Watchdog::new(watchdog_overruns),
            beats,
            position: covey_core::Point::ORIGIN,
        }
    }

    /// A wake-up `late_ns` after its deadline `due_ns`.
    pub fn woke(&mut self, due_ns: u64, late_ns: u64) {
        self.lateness.record(late_ns);
        self.beat_lateness.record(late_ns);
        self.worst_wakes.observe(due_ns, late_ns);
    }

    /// Tells the watchdog whether this wake-up overran; says so once when robot `id` is flagged.
    pub fn watch(&mut self, overrun: bool, id: u32, tick: u64) {
        if let Watch::Flagged { first: true } = self.watchdog.observe(overrun) {
            eprintln!(
                "robot {id}: watchdog: {} deadline overruns in a row at tick {tick}",
                self.watchdog.streak()
            );
        }
    }

    /// The age of a neighbour's state when a tick took it.
    pub fn data_age(&mut self, age_ns: u64) {
        self.data_age.record(age_ns);
        self.beat_age.record(age_ns);
    }

    /// Charges the time since the last lap to `phase`; returns the time now.
    #[inline]
    pub fn lap(&mut self, phase: TickPhase) -> u64 {
        let now = monotonic_ns();
        self.phases.lap_at(phase as usize, now);
        now
    }

    /// How long a tick worked, from its deadline plus its lateness to its last send.
    pub fn tick_work(&mut self, ns: u64) {
        self.tick_work.record(ns);
    }

    /// Counts what the oracle's answer (or its absence) means and gives the measurement to use.
    pub fn measurement(&mut self, answer: Answer) -> Option<f64> {
        match answer {
            Some(Ok(v)) => Some(v),
            Some(Err(_)) => {
                self.counters.oracle_errors += 1;
                None
            }
            None => {
                self.counters.measurements_missing += 1;
                None
            }
        }
    }

    /// Beats at `tick` if a beat is due (or `force`), with the robot's `neighbours` and
    /// `subscriptions` now.
    pub fn beat(&mut self, tick: u64, force: bool, neighbours: usize, subscriptions: usize) {
        if force || self.beats.due(tick) {
            let beat = self.heartbeat(tick, neighbours, subscriptions);
            self.beats.beat(tick, &beat);
        }
    }

    fn heartbeat(&self, tick: u64, neighbours: usize, subscriptions: usize) -> Heartbeat {
        let c = &self.counters;
        Heartbeat {
            time_ns: monotonic_ns(),
            pid: c.pid,
            steps: c.steps,
            tick,
            deadline_misses: c.deadline_misses,
            overrun_streak: self.watchdog.streak(),
            flagged: u64::from(self.watchdog.flagged()),
            ticks_skipped: c.ticks_skipped,
            samples_sent: c.samples_sent,
            samples_received: c.samples_received,
            samples_missed: c.samples_missed,
            samples_rejected: c.rejected_total(),
            measurements_missing: c.measurements_missing,
            neighbours: neighbours as u64,
            edges: 0,
            subscriptions: subscriptions as u64,
            incarnation: c.incarnation,
            // A scan of 296 buckets, no allocation; once a second.
            lateness_p99_ns: self.beat_lateness.quantile(0.99),
            data_age_p50_ns: self.beat_age.quantile(0.5),
            x_micro: Heartbeat::micro(self.position.x),
            y_micro: Heartbeat::micro(self.position.y),
        }
    }

    /// Ends the loop's accounts: its allocations and the summaries of its histograms (with
    /// `subscribe_time`, how long opening subscriptions took) go into the counters.
    pub fn finish(&mut self, subscribe_time: &NanosHistogram) {
        self.meter.stop();
        let c = &mut self.counters;
        c.wake_lateness = self.lateness.summary();
        c.worst_wakes = self.worst_wakes.sorted();
        c.data_age = self.data_age.summary();
        c.subscribe_time = subscribe_time.summary();
        c.tick_work = self.tick_work.summary();
        if !self.phases.phase(TickPhase::Controller as usize).is_empty() {
            c.tick_phases = self.phases.report(&TICK_PHASES);
        }
        self.watchdog.report(c);
        self.meter.report(c);
        c.sample_resources();
    }

    /// The whole lateness and data-age histograms, for merging a run's robots.
    pub fn histograms(&self) -> LoopHistograms {
        LoopHistograms { wake_lateness: self.lateness.to_counts(), data_age: self.data_age.to_counts() }
    }
}
