//! The two control loops. Neither allocates per step: what they touch was allocated at set-up
//! (see `process`), and every part of a step is charged to the allocation meter so that a step
//! that does allocate says where.

use crate::decide::{hold_or_step, stale_after_ns, Decision, GraphSeen, View};
use crate::error::RobotError;
use crate::process::Robot;
use crate::watch::{Part, Watch};
use covey_core::{Point, RobotState};
use covey_node::clock::{monotonic_ns, Periodic};
use covey_wire::{STATE_FINISHED, STATE_NO_MEASUREMENT};
use iceoryx2::prelude::EventId;
use std::time::Duration;

/// How long a lockstep robot waits for its graph, neighbours and measurement before giving up.
const LOCKSTEP_WAIT: Duration = Duration::from_secs(20);
/// A subscription to a robot that has not been a neighbour for this many steps is dropped.
const KEEP_UNUSED_STEPS: u64 = 100;
/// How long to wait for one missing neighbour sample before stepping without it (it died).
const NEIGHBOUR_WAIT: Duration = Duration::from_secs(2);

fn flags(measured: bool, last: bool) -> u16 {
    (if measured { 0 } else { STATE_NO_MEASUREMENT }) | if last { STATE_FINISHED } else { 0 }
}

impl Robot {
    /// Lockstep: step k+1 from the states of step k and the graph of epoch k.
    pub(crate) fn lockstep(&mut self, mut state: RobotState) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        let mut k = 0u64;
        self.publish(0, &state, Point::ORIGIN, flags(true, steps == 0))?;
        let _ = self.discovery.notify_with_custom_event_id(EventId::new(self.id as usize));
        self.request(0, state.position)?;
        self.maybe_beat(0, true);
        self.connect_all();
        self.meter.start();
        while k < steps {
            let mark = self.meter.mark();
            let got = self.wait_until(LOCKSTEP_WAIT, |r| {
                r.drain_graph();
                r.have_graph && r.graph.epoch >= k
            })?;
            self.meter.charge(Part::Graph, mark);
            if !got {
                return Err(RobotError::Timeout(format!("the graph of step {k} from discovery")));
            }
            if self.graph.overflow[self.id as usize] != 0 {
                self.counters.graph_overflows += 1;
                return Err(RobotError::GraphOverflow);
            }
            self.take_neighbour_ids();
            // Subscriptions to new neighbours come from the opener thread; the step waits for
            // them (it needs their states of step k).
            let mark = self.meter.mark();
            for &j in self.ids.iter() {
                self.table.request(&self.opener, j, &mut self.counters);
            }
            self.table.retain_recent(&self.ids, k, KEEP_UNUSED_STEPS, Some(&self.opener), usize::MAX);
            let subscribed = self.wait_until(LOCKSTEP_WAIT, |r| {
                r.table.collect(&r.opener, &mut r.counters);
                r.ids.iter().all(|&j| r.table.contains(j))
            })?;
            self.meter.charge(Part::Subscriptions, mark);
            if !subscribed {
                return Err(RobotError::Timeout(format!("the subscriptions to the neighbours of step {k}")));
            }
            let mark = self.meter.mark();
            let complete = self.wait_until(NEIGHBOUR_WAIT, |r| {
                let inner = r.meter.mark();
                r.table.update_connections();
                r.meter.charge(Part::Iceoryx2Connections, inner);
                r.table.drain(&mut r.counters);
                r.ids.iter().all(|&j| r.table.at_step(j, k).is_some())
            })?;
            self.meter.charge(Part::Neighbours, mark);
            if !complete {
                // A neighbour died after the graph was built: step without it.
                self.counters.samples_missed += 1;
            }
            let mark = self.meter.mark();
            let mut phi = None;
            self.wait_until(LOCKSTEP_WAIT, |r| {
                phi = r.poll_measurement(k);
                phi.is_some()
            })?;
            let measurement = self.account(phi);
            self.meter.charge(Part::Oracle, mark);
            let mark = self.meter.mark();
            self.take_neighbour_states(Some(k));
            let out = self.step(k, &state, measurement)?;
            self.meter.charge(Part::Controller, mark);
            let mark = self.meter.mark();
            self.record.write(k, &state)?;
            self.meter.charge(Part::Record, mark);
            self.counters.steps += 1;
            state = out.next;
            k += 1;
            let mark = self.meter.mark();
            self.publish(k, &state, out.control, flags(measurement.is_some(), k == steps))?;
            self.meter.charge(Part::Publish, mark);
            let mark = self.meter.mark();
            let _ = self.discovery.notify_with_custom_event_id(EventId::new(self.id as usize));
            self.meter.charge(Part::Notify, mark);
            let mark = self.meter.mark();
            if k < steps {
                self.request(k, state.position)?;
            }
            self.meter.charge(Part::Oracle, mark);
            let mark = self.meter.mark();
            self.maybe_beat(k, false);
            self.meter.charge(Part::Watch, mark);
        }
        self.record.write(steps, &state)?;
        self.maybe_beat(steps, true);
        Ok(())
    }

    /// Realtime: a periodic loop on absolute deadlines with the newest data.
    pub(crate) fn realtime(
        &mut self,
        start_ns: u64,
        rate_hz: f64,
        mut state: RobotState,
    ) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        let period_ns = (1e9 / rate_hz).round() as u64;
        // Robots are spread over the period by id (a phase offset), so that hundreds of them do
        // not all wake on the same instant and queue for two cores.
        let robots = self.scenario.robots() as u64;
        let phase = period_ns * u64::from(self.id) / robots.max(1);
        let clock = Periodic { start_ns: start_ns + phase, period_ns };
        self.request(0, state.position)?;
        self.maybe_beat(0, true);
        self.connect_all();
        self.meter.start();
        // A restarted robot joins a running run at its next tick: the ticks that passed before
        // it existed are neither missed deadlines nor late wake-ups.
        let mut tick = if self.counters.incarnation > 0 {
            let next = monotonic_ns().saturating_sub(clock.start_ns) / period_ns + 1;
            self.counters.ticks_skipped += next.min(steps);
            next.min(steps.saturating_sub(1))
        } else {
            0
        };
        while tick < steps {
            if self.stopped() {
                self.record.write(tick, &state)?;
                self.maybe_beat(tick, true);
                return Err(RobotError::Interrupted);
            }
            let mark = self.meter.mark();
            let mut late = clock.wait(tick);
            self.lateness.record(late);
            self.worst_wakes.observe(clock.deadline(tick), late);
            let overrun = late > period_ns;
            if overrun {
                self.counters.deadline_misses += 1;
                // Whole periods already past (the process was frozen or starved, or restarted
                // into a running run) are skipped, not replayed in a burst: a robot that could
                // not run did not move.
                let skip = (late / period_ns).min(steps - 1 - tick);
                tick += skip;
                late -= skip * period_ns;
                self.counters.ticks_skipped += skip;
            }
            self.meter.charge(Part::Wait, mark);
            let mark = self.meter.mark();
            if let Watch::Flagged { first } = self.watchdog.observe(overrun) {
                if first {
                    eprintln!(
                        "robot {}: watchdog: {} deadline overruns in a row at tick {tick}",
                        self.id,
                        self.watchdog.streak()
                    );
                }
            }
            self.meter.charge(Part::Watch, mark);
            let mark = self.meter.mark();
            self.drain_graph();
            self.take_neighbour_ids();
            self.meter.charge(Part::Graph, mark);
            let mark = self.meter.mark();
            self.table.update_connections();
            self.meter.charge(Part::Iceoryx2Connections, mark);
            let mark = self.meter.mark();
            self.table.drain(&mut self.counters);
            let now = monotonic_ns();
            for &j in self.ids.iter() {
                if let Some(r) = self.table.newest(j) {
                    self.data_age.record(now.saturating_sub(r.publish_ns));
                }
            }
            self.meter.charge(Part::Neighbours, mark);
            // The request went out a period ago; a late answer is not waited for (that would
            // make a late tick later still): the step runs without it and it is counted.
            let mark = self.meter.mark();
            let polled = self.poll_measurement(tick);
            let measurement = self.account(polled);
            self.meter.charge(Part::Oracle, mark);
            let mark = self.meter.mark();
            self.record.write(tick, &state)?;
            self.meter.charge(Part::Record, mark);
            let mark = self.meter.mark();
            // Hold rather than step on a partial view (see `decide`).
            self.take_neighbour_states(None);
            let view = View {
                graph: self.have_graph.then(|| GraphSeen {
                    age_ns: now.saturating_sub(self.graph_received_ns),
                    names_me: self.graph.member[self.id as usize] != 0,
                }),
                stale_after_ns: stale_after_ns(period_ns),
                named: self.ids.len(),
                heard: self.nbs.len(),
            };
            let (next, control) = match hold_or_step(&view) {
                Decision::Step => {
                    let out = self.step(tick, &state, measurement)?;
                    (out.next, out.control)
                }
                Decision::Hold(why) => {
                    self.counters.steps_held += u64::from(why.counted());
                    (state, Point::ORIGIN)
                }
            };
            state = next;
            self.counters.steps += 1;
            self.meter.charge(Part::Controller, mark);
            let mark = self.meter.mark();
            self.publish(tick + 1, &state, control, flags(measurement.is_some(), tick + 1 == steps))?;
            self.meter.charge(Part::Publish, mark);
            let mark = self.meter.mark();
            self.request(tick + 1, state.position)?;
            self.meter.charge(Part::Oracle, mark);
            self.tick_work.record(monotonic_ns().saturating_sub(clock.deadline(tick) + late));
            // Off the control path: drop stale subscriptions; missing ones are opened by the
            // opener thread and taken when ready.
            let mark = self.meter.mark();
            // At most two subscriptions closed per robot every other tick, staggered by id: robots
            // that stop needing many subscriptions at once (after a swarm-wide change) would
            // otherwise all unlink their shared-memory files in the same instant, and those
            // contend for the one /dev/shm directory, stalling every process of the run.
            let close = if (tick + u64::from(self.id)) % 2 == 0 { 2 } else { 0 };
            self.table.retain_recent(&self.ids, tick, KEEP_UNUSED_STEPS, Some(&self.opener), close);
            for &j in self.ids.iter() {
                self.table.request(&self.opener, j, &mut self.counters);
            }
            self.table.collect(&self.opener, &mut self.counters);
            self.meter.charge(Part::Subscriptions, mark);
            let mark = self.meter.mark();
            self.maybe_beat(tick, false);
            self.meter.charge(Part::Watch, mark);
            tick += 1;
        }
        self.record.write(steps, &state)?;
        self.maybe_beat(steps, true);
        Ok(())
    }
}
