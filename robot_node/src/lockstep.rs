//! The lockstep loop: step k+1 from the states of step k and the graph of epoch k, exactly as the
//! simulator computes it. A lockstep robot never holds: it waits for what its step needs.
//!
//! One wake-up a step: the robot sends its request for phi(p(k)), publishes its state of step k
//! and announces it at the barrier (covey-node's `links::lockstep`), then sleeps. Graph k goes out
//! only once every live robot's state k is in and the oracle has answered step k, so when
//! discovery's notification wakes the robot, its neighbours' states and its measurement are
//! already there: the waits below return at their first look. They still wait, for the paths
//! where something failed (a neighbour died after the graph was built, the oracle is down).
//!
//! Nothing in it allocates per step: every phase is charged to the allocation meter, so that a
//! step that does allocate says where.

use crate::accounts::TickPhase;
use crate::error::RobotError;
use crate::robot::Robot;
use crate::watch::{charged, Phase};
use covey_core::{Point, RobotState};
use covey_node::clock::monotonic_ns;
use std::time::Duration;

/// How long a lockstep robot waits for its graph and subscriptions before giving up.
const LOCKSTEP_WAIT: Duration = Duration::from_secs(20);
/// The longest sleep between looks at what a step waits for.
const LOCKSTEP_POLL: Duration = Duration::from_millis(5);
/// How long to wait for one missing neighbour sample before stepping without it (it died), and
/// for a measurement discovery's graph did not wait for (the oracle is down: discovery waited).
const NEIGHBOUR_WAIT: Duration = Duration::from_secs(2);
/// The sleep between looks while a step waits for what nobody signals: a subscription the
/// opener thread is opening (a few hundred microseconds), a late subscription's history. The
/// whole swarm waits for this robot meanwhile, so a [`LOCKSTEP_POLL`] here cost it milliseconds
/// for each new neighbour.
const SHORT_POLL: Duration = Duration::from_micros(100);
/// How long a missing neighbour state is looked for every [`SHORT_POLL`], the neighbour nudged
/// every [`NUDGE_EVERY`] looks, before the looks slow to [`LOCKSTEP_POLL`] (it died, most likely).
const SHORT_WAIT: Duration = Duration::from_millis(10);
const NUDGE_EVERY: u32 = 10;

impl Robot {
    /// Runs every step of the scenario from `state` (step 0).
    pub(crate) fn lockstep(&mut self, mut state: RobotState) -> Result<(), RobotError> {
        let steps = self.scenario.steps;
        // The request first: discovery and the oracle take a counted state as proof that its
        // request is sent.
        self.ports.request(0, state.position, &mut self.acc)?;
        self.publish(0, &state, Point::ORIGIN, true)?;
        self.ports.announce(0);
        self.beat(0, true);
        self.connect_all();
        self.acc.meter.start();
        // Each phase is timed as in realtime (`tick_phases`); "wake-up" is the wait for graph k:
        // asleep until the swarm's last state and discovery's graph, then taking it.
        self.acc.phases.start(monotonic_ns());
        // Discovery's graph signal when the last graph was taken (none yet).
        let mut taken = None;
        for k in 0..steps {
            // 1. The graph of epoch k (built from everyone's positions of step k).
            charged!(self.acc.meter, Phase::Graph, self.await_graph(k, taken))?;
            taken = Some(self.ports.graph_signal());
            self.acc.lap(TickPhase::WakeUp);
            // 2. A subscription to each neighbour it names (new ones from the opener thread).
            charged!(self.acc.meter, Phase::Subscriptions, self.await_subscriptions(k))?;
            self.acc.lap(TickPhase::Subscriptions);
            // 3. Their states of step k; one that died after the graph was built is left out.
            if !charged!(self.acc.meter, Phase::Neighbours, self.await_neighbours(k))? {
                self.acc.counters.samples_missed += 1;
            }
            self.acc.lap(TickPhase::Receive);
            // 4. phi(p(k)) from the oracle.
            let measurement = charged!(self.acc.meter, Phase::Oracle, self.await_measurement(k))?;
            self.acc.lap(TickPhase::Oracle);
            // 5. The step.
            let out = charged!(self.acc.meter, Phase::Controller, {
                let t = self.scenario.time_of(k);
                let neighbours = self.hood.take_states(Some(k));
                self.law.step(self.id, t, &state, neighbours, measurement)
            })?;
            self.acc.lap(TickPhase::Controller);
            charged!(self.acc.meter, Phase::Record, self.record.write(k, &state))?;
            self.acc.lap(TickPhase::Record);
            self.acc.counters.steps += 1;
            state = out.next;
            // 6. Step k+1 out: the next question to the oracle, the state, its announcement.
            let next = k + 1;
            charged!(self.acc.meter, Phase::Oracle, {
                if next < steps {
                    self.ports.request(next, state.position, &mut self.acc)?;
                }
            });
            self.acc.lap(TickPhase::Oracle);
            charged!(
                self.acc.meter,
                Phase::Publish,
                self.publish(next, &state, out.control, measurement.is_some())
            )?;
            charged!(self.acc.meter, Phase::Notify, self.ports.announce(next));
            self.acc.lap(TickPhase::Publish);
            charged!(self.acc.meter, Phase::Watch, self.beat(next, false));
            self.acc.lap(TickPhase::Heartbeats);
            self.acc.phases.end_tick();
        }
        self.end(steps, &state)
    }

    /// Waits for the graph of epoch `k`; lockstep needs this robot's list whole. `taken` is
    /// discovery's graph signal read after the last graph was taken: while it has not moved,
    /// graph `k` is not out (it needs this robot's state `k`, just announced), so the robot
    /// sleeps before its first look.
    fn await_graph(&mut self, k: u64, taken: Option<u32>) -> Result<(), RobotError> {
        if let Some(seen) = taken.filter(|&s| s == self.ports.graph_signal()) {
            self.ports.sleep(seen, LOCKSTEP_POLL);
            charged!(self.acc.meter, Phase::Iceoryx2Connections, self.ports.refresh_publisher());
        }
        let got = self.wait_until(LOCKSTEP_WAIT, LOCKSTEP_POLL, |r| {
            r.ports.receive_graphs(&mut r.graph, &mut r.acc);
            r.graph.epoch().is_some_and(|e| e >= k)
        })?;
        if !got {
            return Err(RobotError::Timeout(format!("the graph of step {k} from discovery")));
        }
        if self.graph.overflowed(self.id) {
            self.acc.counters.graph_overflows += 1;
            return Err(RobotError::GraphOverflow);
        }
        self.hood.take_ids(&self.graph, self.id, &mut self.acc.counters);
        Ok(())
    }

    /// Asks for the subscriptions the graph of step `k` needs, drops unused ones, and waits until
    /// every neighbour's is open.
    fn await_subscriptions(&mut self, k: u64) -> Result<(), RobotError> {
        self.hood.ask_for_missing(&mut self.acc.counters);
        self.hood.drop_unused(k, usize::MAX, &mut self.acc.meter);
        let subscribed = self.wait_until(LOCKSTEP_WAIT, SHORT_POLL, |r| {
            r.hood.collect(&mut r.acc.counters);
            r.hood.all_subscribed()
        })?;
        if !subscribed {
            return Err(RobotError::Timeout(format!("the subscriptions to the neighbours of step {k}")));
        }
        Ok(())
    }

    /// Waits until every neighbour's state of step `k` is in; false if one did not come in time.
    /// They are all in at the first look, but for a neighbour subscribed to in this step: its
    /// publisher hands over the history when it looks again, so a sleeping one is nudged.
    fn await_neighbours(&mut self, k: u64) -> Result<bool, RobotError> {
        let mut looks = 0u32;
        let mut look = |r: &mut Self| {
            charged!(r.acc.meter, Phase::Iceoryx2Connections, r.hood.update_connections());
            r.hood.drain_up_to(k, &mut r.acc.counters);
            if r.hood.all_at(k) {
                return true;
            }
            if looks % NUDGE_EVERY == 0 {
                for j in r.hood.missing_at(k) {
                    r.ports.nudge(j);
                }
            }
            looks += 1;
            false
        };
        if self.wait_until(SHORT_WAIT, SHORT_POLL, &mut look)? {
            return Ok(true);
        }
        self.wait_until(NEIGHBOUR_WAIT, LOCKSTEP_POLL, look)
    }

    /// Waits for the oracle's answer for step `k` and gives the measurement to use (none after
    /// the wait, or for an error status: counted).
    fn await_measurement(&mut self, k: u64) -> Result<Option<f64>, RobotError> {
        let mut answer = None;
        self.wait_until(NEIGHBOUR_WAIT, LOCKSTEP_POLL, |r| {
            answer = r.ports.poll_measurement(k, &mut r.acc);
            answer.is_some()
        })?;
        Ok(self.acc.measurement(answer))
    }

    /// Sleeps on discovery's graph signal (or a nudge) until `ready` holds (false after
    /// `limit`), at most `poll` at a time, keeping the publisher's connections fresh (so late
    /// subscribers get its history) and watching for a stop request.
    ///
    /// # Errors
    /// A stop was requested.
    fn wait_until(
        &mut self,
        limit: Duration,
        poll: Duration,
        mut ready: impl FnMut(&mut Self) -> bool,
    ) -> Result<bool, RobotError> {
        let deadline = monotonic_ns() + limit.as_nanos() as u64;
        loop {
            // Read before the look, so that a graph signalled after it ends the sleep at once.
            let seen = self.ports.graph_signal();
            if ready(self) {
                return Ok(true);
            }
            if self.stopped() {
                return Err(RobotError::Interrupted);
            }
            if monotonic_ns() > deadline {
                return Ok(false);
            }
            // Discovery's graph wakes the robot; the timeout is for the paths where something
            // failed (a robot that stepped a graph it needs is not woken again).
            self.ports.sleep(seen, poll);
            // Lets a neighbour that subscribed late receive this robot's history (setting up its
            // connection allocates inside iceoryx2).
            charged!(self.acc.meter, Phase::Iceoryx2Connections, self.ports.refresh_publisher());
        }
    }
}
