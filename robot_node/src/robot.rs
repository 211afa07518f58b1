//! One robot process as its loops see it: a small struct of ports, views and accounts, and the
//! few things both loops do the same way. The loops are in `lockstep` and `realtime`, each tick
//! top to bottom; set-up and shutdown are in `process`.

use crate::accounts::Accounts;
use crate::error::RobotError;
use crate::graph::GraphView;
use crate::law::{state_sample, Law};
use crate::neighbours::Neighbourhood;
use crate::ports::Ports;
use crate::record::Record;
use covey_core::{Point, RobotState};
use covey_node::scenario::Scenario;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Everything one robot process holds. What the loops use was allocated at start-up.
pub(crate) struct Robot {
    pub id: u32,
    pub scenario: Scenario,
    /// The controller and the private integrators.
    pub law: Law,
    /// Publisher, oracle client, graph subscriber, wake events.
    pub ports: Ports,
    /// The newest graph from discovery.
    pub graph: GraphView,
    /// The neighbours the graph names, their subscriptions and states.
    pub hood: Neighbourhood,
    /// Counters, histograms, allocation meter, watchdog, heartbeat.
    pub acc: Accounts,
    /// The trajectory record (written by its own thread).
    pub record: Record,
    /// Set by SIGTERM or SIGINT.
    pub stop: Arc<AtomicBool>,
}

impl Robot {
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Sets up every port's connections to the ports that exist now, so that the loop's first
    /// send and receive do not (iceoryx2 does it lazily, allocating).
    pub fn connect_all(&mut self) {
        self.hood.update_connections();
        self.ports.connect_all();
    }

    /// Publishes `state` as this robot's state of `step`, reached with `control`.
    ///
    /// # Errors
    /// The transport refused the sample.
    pub fn publish(
        &mut self,
        step: u64,
        state: &RobotState,
        control: Point,
        measured: bool,
    ) -> Result<(), RobotError> {
        let last = step == self.scenario.steps;
        self.acc.position = state.position;
        self.ports.publish(state_sample(self.id, step, state, control, measured, last), &mut self.acc)
    }

    /// Beats if one is due at `tick` (or `force`).
    pub fn beat(&mut self, tick: u64, force: bool) {
        self.acc.beat(tick, force, self.hood.named(), self.hood.subscriptions());
    }

    /// The end of a loop: the final state in the record and a last beat.
    ///
    /// # Errors
    /// The record's writer stopped.
    pub fn end(&mut self, step: u64, state: &RobotState) -> Result<(), RobotError> {
        self.record.write(step, state)?;
        self.beat(step, true);
        Ok(())
    }
}
