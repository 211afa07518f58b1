//! The realtime loop: a periodic tick on absolute deadlines with the newest data. Each tick, top
//! to bottom: wake at its deadline, take what arrived (graph, neighbours' states, the oracle's
//! answer), record, hold or step (`decide`), publish and ask the oracle again, then tend the
//! subscriptions and the heartbeat off the control path.
//!
//! Nothing in it allocates per tick: every phase is charged to the allocation meter, so that a
//! tick that does allocate says where.

use crate::accounts::TickPhase;
use crate::decide::{catch_up, hold_or_step, joining_tick, stale_after_ns, Decision, View};
use crate::error::RobotError;
use crate::record::Batch;
use crate::robot::Robot;
use crate::watch::{charged, Phase};
use covey_core::{Point, RobotState};
use covey_node::clock::{monotonic_ns, Periodic};

/// How long the record's writer sleeps between batches. Heartbeats ride with the lines, so a
/// beat (formed once a second) reaches its file at most this late: at most 2 s old, against the
/// 3 s after which `covey top` calls a beat stale and the supervisor's 5 s. Each wake-up of a
/// writer cost about 50 us of CPU on this machine (200 robots x 20 Hz, /proc): at 4 a second
/// that was 10 us per tick.
const RECORD_BATCH: std::time::Duration = std::time::Duration::from_secs(1);

/// At most this many robots share a wake-up instant (see [`tick_phase_ns`]).
const ROBOTS_PER_INSTANT: u64 = 10;

/// When in each period robot `id` of `robots` wakes, ns after the period's start. The robots are
/// dealt round instants spread evenly over the period, by id, up to [`ROBOTS_PER_INSTANT`] an
/// instant and no more than one per millisecond of the period (so that an instant's robots,
/// about 100 us of work each on two cores, are done within a few percent of the period).
///
/// Why not every robot its own instant, as before: each timer expiry is an interrupt, and on this
/// nested guest an interrupt, the wake-up it makes and the idle exit or rescheduling IPI around it
/// cost tens of microseconds of CPU, much of it charged to whichever robot was running. Robots
/// that share an instant share one expiry per core and run back to back: at 500 robots x 20 Hz
/// a third of the timer interrupts and about a fifth less CPU per tick, the lateness p99 still
/// about a millisecond (docs/BENCHMARKS.md, "Capacity").
pub fn tick_phase_ns(period_ns: u64, id: u32, robots: u64) -> u64 {
    let instants = tick_instants(period_ns, robots);
    period_ns * (u64::from(id) % instants) / instants
}

/// How many wake-up instants the robots of a run share, spread evenly over each period (robot
/// `id` wakes at the `id mod instants`th; see [`tick_phase_ns`]).
pub fn tick_instants(period_ns: u64, robots: u64) -> u64 {
    let per_instant = (period_ns / 1_000_000).clamp(1, ROBOTS_PER_INSTANT);
    robots.div_ceil(per_instant).max(1)
}

impl Robot {
    /// Runs the scenario's ticks from `state`, tick 0 due at `start_ns` plus this robot's phase,
    /// one every `period_ns`.
    pub(crate) fn realtime(
        &mut self,
        start_ns: u64,
        period_ns: u64,
        mut state: RobotState,
    ) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        let phase = tick_phase_ns(period_ns, self.id, self.scenario.robots() as u64);
        let clock = Periodic { start_ns: start_ns + phase, period_ns };
        // The record's writer wakes on its own once a second and takes what queued: a writer
        // woken per line cost every tick two futex calls and four sched_yields (strace) and was
        // a third of a robot's CPU at 100 robots x 50 Hz. Its instants are spread by id like
        // the ticks, so that the swarm's writers do not wake together.
        self.record.batch_writes(Batch::spread(RECORD_BATCH, self.id, self.scenario.robots()));
        self.ports.request(0, state.position, &mut self.acc)?;
        self.beat(0, true);
        self.connect_all();
        self.acc.meter.start();
        let mut tick = 0;
        if self.acc.counters.incarnation > 0 {
            let (first, passed) =
                joining_tick(monotonic_ns().saturating_sub(clock.start_ns), period_ns, steps);
            tick = first;
            self.acc.counters.ticks_skipped += passed;
        }
        while tick < steps {
            if self.stopped() {
                self.end(tick, &state)?;
                return Err(RobotError::Interrupted);
            }
            // 1. Wake at the deadline; periods already past are skipped, not replayed.
            let wake = charged!(self.acc.meter, Phase::Wait, {
                let late = clock.wait(tick);
                self.acc.woke(clock.deadline(tick), late);
                let wake = catch_up(tick, late, period_ns, steps);
                if wake.overrun {
                    self.acc.counters.deadline_misses += 1;
                    self.acc.counters.ticks_skipped += wake.skipped;
                }
                wake
            });
            tick = wake.tick;
            // The tick's phases are timed from the wake-up on (one clock read per phase).
            self.acc.phases.charge(TickPhase::WakeUp as usize, wake.late_ns);
            self.acc.phases.start(clock.deadline(tick) + wake.late_ns);
            charged!(self.acc.meter, Phase::Watch, self.acc.watch(wake.overrun, self.id, tick));
            self.acc.lap(TickPhase::Heartbeats);
            // 2. What arrived: the newest graph and who it names, the neighbours' states.
            charged!(self.acc.meter, Phase::Graph, {
                self.ports.receive_graphs(&mut self.graph, &mut self.acc);
                self.hood.take_ids(&self.graph, self.id, &mut self.acc.counters);
            });
            charged!(self.acc.meter, Phase::Iceoryx2Connections, self.hood.update_connections());
            self.acc.lap(TickPhase::Graph);
            let now = charged!(self.acc.meter, Phase::Neighbours, {
                self.hood.drain(&mut self.acc.counters);
                let now = monotonic_ns();
                for age in self.hood.ages(now) {
                    self.acc.data_age(age);
                }
                now
            });
            self.acc.lap(TickPhase::Receive);
            // The request went out a tick ago; a late answer is not waited for (that would make
            // a late tick later still): the step runs without it and it is counted.
            let measurement = charged!(self.acc.meter, Phase::Oracle, {
                let answer = self.ports.poll_measurement(tick, &mut self.acc);
                self.acc.measurement(answer)
            });
            self.acc.lap(TickPhase::Oracle);
            charged!(self.acc.meter, Phase::Record, self.record.write(tick, &state))?;
            self.acc.lap(TickPhase::Record);
            // 3. Hold or step, on the newest states of the neighbours the graph names.
            let (next, control) = charged!(self.acc.meter, Phase::Controller, {
                let t = self.scenario.time_of(tick);
                let named = self.hood.named();
                let neighbours = self.hood.take_states(None);
                let view = View {
                    graph: self.graph.seen(self.id, now),
                    stale_after_ns: stale_after_ns(period_ns),
                    named,
                    heard: neighbours.len(),
                };
                match hold_or_step(&view) {
                    Decision::Step => {
                        let out = self.law.step(self.id, t, &state, neighbours, measurement)?;
                        (out.next, out.control)
                    }
                    Decision::Hold(why) => {
                        self.acc.counters.steps_held += u64::from(why.counted());
                        (state, Point::ORIGIN)
                    }
                }
            });
            state = next;
            self.acc.counters.steps += 1;
            self.acc.lap(TickPhase::Controller);
            // 4. Tick k+1 out: the state, and the question for phi(p(k+1)).
            let measured = measurement.is_some();
            charged!(self.acc.meter, Phase::Publish, self.publish(tick + 1, &state, control, measured))?;
            self.acc.lap(TickPhase::Publish);
            charged!(
                self.acc.meter,
                Phase::Oracle,
                self.ports.request(tick + 1, state.position, &mut self.acc)
            )?;
            let sent = self.acc.lap(TickPhase::Oracle);
            self.acc.tick_work(sent.saturating_sub(clock.deadline(tick) + wake.late_ns));
            // 5. Off the control path: subscriptions dropped, asked for and taken, the heartbeat.
            charged!(self.acc.meter, Phase::Subscriptions, self.tend_subscriptions(tick));
            self.acc.lap(TickPhase::Subscriptions);
            charged!(self.acc.meter, Phase::Watch, self.beat(tick, false));
            self.acc.lap(TickPhase::Heartbeats);
            self.acc.phases.end_tick();
            tick += 1;
        }
        self.end(steps, &state)
    }

    /// Drops subscriptions unused for long, asks for missing ones, takes those the opener
    /// thread opened. At most two are closed per robot every other tick, staggered by id:
    /// robots that stop needing many subscriptions at once (after a swarm-wide change) would
    /// otherwise all unlink their shared-memory files in the same instant, and those contend for
    /// the one /dev/shm directory, stalling every process of the run.
    fn tend_subscriptions(&mut self, tick: u64) {
        let close = if (tick + u64::from(self.id)) % 2 == 0 { 2 } else { 0 };
        self.hood.drop_unused(tick, close, &mut self.acc.meter);
        self.hood.ask_for_missing(&mut self.acc.counters);
        self.hood.collect(&mut self.acc.counters);
    }
}

#[cfg(test)]
mod tests {
    use super::{tick_instants, tick_phase_ns};

    fn instants(period_ns: u64, robots: u32) -> std::collections::BTreeMap<u64, usize> {
        let mut at = std::collections::BTreeMap::new();
        for id in 0..robots {
            *at.entry(tick_phase_ns(period_ns, id, u64::from(robots))).or_default() += 1;
        }
        at
    }

    #[test]
    fn robots_share_instants_spread_over_the_period() {
        // 500 robots at 20 Hz: 50 instants 1 ms apart, ten robots each.
        let at = instants(50_000_000, 500);
        assert_eq!((at.len(), tick_instants(50_000_000, 500)), (50, 50));
        assert!(at.values().all(|&n| n == 10), "{at:?}");
        assert_eq!(at.keys().copied().take(2).collect::<Vec<_>>(), [0, 1_000_000]);
        // 200 robots at 100 Hz: 20 instants 0.5 ms apart.
        let at = instants(10_000_000, 200);
        assert_eq!((at.len(), at.keys().nth(1).copied()), (20, Some(500_000)));
        // 200 Hz: five an instant; 1 kHz: every robot its own instant, as before.
        assert!(instants(5_000_000, 200).values().all(|&n| n == 5));
        assert_eq!(instants(1_000_000, 200).len(), 200);
        // Fewer robots than an instant holds: one instant; a remainder leaves instants short.
        assert_eq!(instants(50_000_000, 7).len(), 1);
        let at = instants(50_000_000, 25);
        assert_eq!((at.len(), at.values().max(), at.values().min()), (3, Some(&9), Some(&8)));
        assert!(at.keys().all(|&p| p < 50_000_000));
    }
}
