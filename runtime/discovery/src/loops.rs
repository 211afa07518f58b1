//! The loops: lockstep publishes graph epoch k once every live robot's state of step k is in;
//! realtime republishes the graph of the newest positions at its own rate, after gathering the
//! robots for its first graph.

use crate::error::DiscoveryError;
use crate::state::Discovery;
use covey_core::Point;
use covey_node::clock::{monotonic_ns, Periodic};
use covey_node::spec::Period;
use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Duration;

/// Realtime: a robot silent this long leaves the graph (it rejoins when it speaks again).
const HEARTBEAT_TIMEOUT_NS: u64 = 500_000_000;
/// How often discovery rewrites its heartbeat.
const BEAT_PERIOD_NS: u64 = 1_000_000_000;
/// Lockstep: how long a live robot may take to send its state of a step.
const LOCKSTEP_STALL_NS: u64 = 30_000_000_000;
/// Lockstep: the longest sleep between looks (a robot that died before announcing, or an oracle
/// that is down, wakes nobody).
const LOCKSTEP_POLL: Duration = Duration::from_millis(10);
/// Lockstep: how long graph k waits for the oracle to answer step k.
const ORACLE_WAIT_NS: u64 = 20_000_000_000;
/// Lockstep with a recorder: how long graph k waits for the recorder to take graph k-1 before
/// graphs stop waiting for it (a recorder that died or stalls must not stop the swarm).
pub(crate) const RECORDER_WAIT_NS: u64 = 5_000_000_000;
/// Lockstep with a recorder: the sleep between looks at its mark (it polls every 200 us).
const RECORDER_POLL: Duration = Duration::from_micros(20);
/// Realtime: a starting (or restarted) discovery gathers robots before its first graph until
/// every robot has spoken, or no new robot has for `GATHER_QUIET_NS` (and at least
/// `GATHER_MIN_NS` passed), and at most `GATHER_MAX_NS`, from the first robot heard. Hundreds of
/// robots connecting to a new discovery at once take seconds.
const GATHER_MIN_NS: u64 = 2_000_000_000;
const GATHER_QUIET_NS: u64 = 1_000_000_000;
const GATHER_MAX_NS: u64 = 10_000_000_000;

impl Discovery {
    /// Lockstep, one wake-up a step: sleeps until the last live robot's announcement of step k
    /// (`covey_node::links::lockstep`), takes every state of step k, asks the oracle if the
    /// announcements did not (a robot died), builds graph k while the oracle answers, waits for
    /// the oracle's mark and publishes graph k, which wakes each robot once. Before it goes out,
    /// the barrier is told how many robots step k+1 has: those in graph k.
    pub(crate) fn lockstep(&mut self) -> Result<(), DiscoveryError> {
        let steps = self.scenario.steps;
        for k in 0..=steps {
            if !self.await_states(k)? {
                return Ok(()); // stopped
            }
            if k == steps {
                break; // every robot has sent its final state; nobody needs a graph of it
            }
            let positions: Vec<(usize, Point)> = self
                .members
                .iter()
                .enumerate()
                .filter(|(_, m)| !m.dead)
                .filter_map(|(id, m)| m.at_step(k).map(|s| (id, s.position)))
                .collect();
            for &(id, _) in &positions {
                self.join(id);
            }
            if let Some(barrier) = &self.lockstep {
                // A no-op if the last robot's announcement asked already; else it wakes the oracle.
                barrier.ask(k);
            }
            self.build(k, &positions)?;
            self.await_oracle(k);
            self.await_recorder(k);
            if let Some(barrier) = &self.lockstep {
                barrier.expect(k + 1, positions.len());
            }
            self.send()?;
        }
        Ok(())
    }

    /// Waits until every live robot's state of step `k` is in; false if stopped first.
    ///
    /// # Errors
    /// A live robot sent nothing for [`LOCKSTEP_STALL_NS`].
    fn await_states(&mut self, k: u64) -> Result<bool, DiscoveryError> {
        let started = monotonic_ns();
        // On one host the barrier says how many robots of step k are still to come, and
        // discovery sleeps on its prompts; across hosts on its event (the last local
        // announcement and the bridge's mirrored states notify it).
        let one_host = self.lockstep.as_ref().is_some_and(|b| !b.discovery_on_event());
        let many_to_come =
            |d: &Self| d.lockstep.as_ref().and_then(|b| b.left(k)).is_some_and(|left| left > 1);
        // Whether the last sleep lasted its whole limit (then the states are looked at whatever
        // the count says: a robot may have died).
        let mut polled = false;
        let mut spun = false;
        loop {
            // With the last-robot spin on, discovery sleeps on the prompts; else, as the oracle,
            // on the asks (the last robot wakes both in one system call).
            let prompted = one_host && self.near_spin_ns > 0;
            // Read before the look, so that an announcement after it ends the sleep at once.
            let seen = match &self.lockstep {
                Some(b) if prompted => b.near_signal(),
                Some(b) => b.ask_signal(),
                None => 0,
            };
            // While more than one robot is to come the states are not looked at (each robot's
            // subscription would be received from in vain). Decided after `seen` is read: the
            // last announcement, if it comes after, ends the sleep below at once.
            let look = polled || !(one_host && many_to_come(self));
            if look {
                self.drain();
                self.check_liveness();
                let missing = self.members.iter().position(|m| !m.dead && m.at_step(k).is_none());
                match missing {
                    None => return Ok(true),
                    Some(robot) if monotonic_ns() > started + LOCKSTEP_STALL_NS => {
                        return Err(DiscoveryError::Stalled { step: k, robot: robot as u32 })
                    }
                    Some(_) => {}
                }
            }
            if self.stopped() {
                return Ok(false);
            }
            match &self.lockstep {
                Some(b) if one_host => {
                    // One robot of the step to come: its core is busy and every other robot
                    // is asleep, so discovery spins for its announcement on the free core
                    // rather than sleep and be woken (on this VM a woken process waits for its
                    // CPU to come out of its idle halt). Once a step: a robot that died
                    // before announcing is found by the liveness check, asleep.
                    if !spun && self.near_spin_ns > 0 && b.left(k) == Some(1) {
                        spun = true;
                        let until = monotonic_ns() + self.near_spin_ns;
                        while b.left(k) == Some(1) && monotonic_ns() < until {
                            // Yields, not a bare spin: the last robot may be queued on this
                            // very CPU (the prompt's wake-up put discovery where the kernel
                            // chose), and it must not wait for the spin to end.
                            std::thread::yield_now();
                        }
                        continue;
                    }
                    // The last announcement wakes discovery, and the one that leaves one robot
                    // to come if discovery spins for the last; the timeout is for a robot that
                    // died before announcing. Two separate wake-ups by the last robot (the
                    // oracle's, then discovery's) were slower on a busy machine: the first
                    // woken can preempt the waker before its second call.
                    let woken = if prompted {
                        b.sleep_unless_prompted(seen, LOCKSTEP_POLL)
                    } else {
                        b.sleep_unless_asked(seen, LOCKSTEP_POLL)
                    };
                    polled = !woken;
                }
                _ => {
                    let _ = self.wake.timed_wait(|_| {}, LOCKSTEP_POLL);
                }
            }
            let _ = self.publisher.update_connections();
        }
    }

    /// Waits until the oracle marked step `k` answered: a bounded spin first (the robots are all
    /// asleep, the oracle answers on the other core), then sleeps on the barrier until the
    /// oracle's mark. Gives up after [`ORACLE_WAIT_NS`] (the oracle is down; the robots then wait
    /// for their answers on their own and step without them).
    fn await_oracle(&mut self, k: u64) {
        let Some(barrier) = &self.lockstep else { return };
        let started = monotonic_ns();
        loop {
            // Read before the look, so that a mark after it ends the sleep at once.
            let seen = barrier.answer_signal();
            if barrier.answered(k) {
                return;
            }
            let now = monotonic_ns();
            if self.stopped() || now > started + ORACLE_WAIT_NS {
                return;
            }
            if now < started + self.oracle_spin_ns {
                std::hint::spin_loop();
                continue;
            }
            barrier.sleep_unless_answered(seen, LOCKSTEP_POLL);
        }
    }

    /// Holds graph `k` until a recorder that records the run has taken graph k-1: a lockstep
    /// swarm runs as fast as its slowest process, and the recorder's graph buffer holds two.
    /// A recorder behind by [`RECORDER_WAIT_NS`] is let go: graphs stop waiting for it.
    fn await_recorder(&mut self, k: u64) {
        let Some(barrier) = &self.lockstep else { return };
        if !self.recorder_waits || barrier.recorder_ready_for(k) {
            return;
        }
        let started = monotonic_ns();
        while !barrier.recorder_ready_for(k) {
            if self.stopped() {
                return;
            }
            if monotonic_ns() > started + RECORDER_WAIT_NS {
                eprintln!(
                    "discovery: the recorder did not take graph {} in 5 s; graphs no longer wait for it",
                    k - 1
                );
                self.recorder_waits = false;
                return;
            }
            std::thread::sleep(RECORDER_POLL);
        }
    }

    pub(crate) fn realtime(&mut self, rate: Period) -> Result<(), DiscoveryError> {
        let clock = Periodic { start_ns: monotonic_ns(), period_ns: rate.ns() };
        let mut tick = 0u64;
        while !self.stopped() {
            let late_ns = clock.wait(tick);
            // A wake-up late by whole periods publishes one graph of now, not one per missed
            // tick back to back: a burst of stale graphs overflows the watchers' buffers (the
            // recorder's holds two) and no robot uses any but the newest.
            tick += 1 + late_ns / clock.period_ns;
            self.drain();
            self.check_liveness();
            let now = monotonic_ns();
            if now > self.last_beat_ns + BEAT_PERIOD_NS {
                self.last_beat_ns = now;
                self.heartbeat(now);
            }
            if self.gathering(now) {
                let _ = self.publisher.update_connections();
                continue;
            }
            let mut positions = Vec::new();
            for id in 0..self.members.len() {
                let m = &self.members[id];
                let fresh = m.newest().is_some() && now.saturating_sub(m.last_seen_ns) < HEARTBEAT_TIMEOUT_NS;
                let (dead, was) = (m.dead, m.member);
                if dead {
                    continue;
                }
                if fresh && !was {
                    self.join(id);
                } else if !fresh && was {
                    self.members[id].member = false;
                    self.log(id, "silent");
                }
                if self.members[id].member {
                    positions.push((id, self.members[id].newest().expect("a member has a state").position));
                }
            }
            let all_done = self.members.iter().all(|m| m.dead || m.finished());
            if all_done {
                break;
            }
            if !positions.is_empty() {
                let epoch = positions
                    .iter()
                    .map(|(id, _)| self.members[*id].newest().map_or(0, |s| s.step))
                    .max()
                    .unwrap_or(0);
                self.publish(epoch, &positions)?;
            }
            let _ = self.publisher.update_connections();
        }
        Ok(())
    }

    /// Realtime: true while the first graph is held back. A graph of the few robots heard first
    /// gives each of them far-away neighbours; as the rest are heard the graph would change at
    /// every tick, and every robot would subscribe to (and later drop) dozens of transient
    /// neighbours, hundreds of descriptors and megabytes each. Robots keep their last graph (or
    /// hold position) meanwhile, so the first graph waits until every robot not known dead has
    /// spoken, or until the robots stop coming (see [`GATHER_MIN_NS`]).
    fn gathering(&mut self, now: u64) -> bool {
        if self.epoch_sequence > 0 {
            return false;
        }
        let heard = self.members.iter().filter(|m| m.dead || m.newest().is_some()).count();
        if heard == 0 {
            return true;
        }
        if heard > self.heard.0 {
            self.heard = (heard, now);
        }
        let first = *self.first_heard_ns.get_or_insert(now);
        let settled = now >= first + GATHER_MIN_NS && now >= self.heard.1 + GATHER_QUIET_NS;
        heard < self.members.len() && !settled && now < first + GATHER_MAX_NS
    }
}
