//! A robot's iceoryx2 ports apart from its neighbour subscriptions: its state publisher, the
//! oracle's client, the graph subscriber and the wake events. Each call charges what iceoryx2
//! allocates inside it to the meter's iceoryx2 phases, so that covey's own count stays at zero.
//!
//! They are opened and used by the control thread only, so they are of the single-threaded
//! variant ([`Local`]); the lockstep announcer's notifiers come from the thread-safe node the
//! opener thread shares.

use crate::accounts::{Accounts, Answer};
use crate::error::{link_err, RobotError};
use crate::graph::{GraphView, Offer};
use crate::watch::{charged, Phase};
use covey_core::Point;
use covey_node::clock::monotonic_ns;
use covey_node::links::lockstep::Announcer;
use covey_node::links::publish_wake::PublishWake;
use covey_node::links::{GraphSubscriber, Links, Local, OracleClient, StatePublisher};
use covey_wire::{MeasurementRequest, MeasurementResponse, MeasurementStatus, RobotStateSample};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Duration;

type Pending = PendingResponse<Local, MeasurementRequest, (), MeasurementResponse, ()>;

/// The ports of robot `id`.
pub struct Ports {
    id: u32,
    publisher: StatePublisher<Local>,
    /// The sequence number of the next state sample.
    sequence: u64,
    graph: GraphSubscriber<Local>,
    oracle: OracleClient<Local>,
    /// The request in flight: its step and its pending response.
    pending: Option<(u64, Pending)>,
    /// Lockstep only: the barrier its states are announced at and it sleeps on until discovery
    /// signals a graph (realtime processes poll at their own rate instead of paying system
    /// calls per message).
    announcer: Option<Announcer>,
    /// Realtime across hosts: the page this host's bridge sleeps on; each publish wakes it.
    bridge: Option<PublishWake>,
}

impl Ports {
    /// Opens the ports of robot `id` around its own `publisher` (the lockstep announcer on
    /// `shared`).
    ///
    /// # Errors
    /// A port cannot be opened.
    pub fn open(
        links: &Links<Local>,
        shared: &Links,
        id: u32,
        publisher: StatePublisher<Local>,
        lockstep: bool,
    ) -> Result<Self, RobotError> {
        Ok(Ports {
            id,
            publisher,
            sequence: 0,
            graph: links.graph_subscriber()?,
            oracle: links.oracle_client(id)?,
            pending: None,
            announcer: if lockstep { Some(Announcer::open(shared)?) } else { None },
            // The bridge makes the page before the robots start; a run without one has none.
            bridge: if lockstep { None } else { links.existing_publish_wake()? },
        })
    }

    /// Sets up every port's connections to the ports that exist now, so that the loop's first
    /// send and receive do not (iceoryx2 does it lazily, allocating).
    pub fn connect_all(&self) {
        let _ = self.graph.update_connections();
        let _ = self.publisher.update_connections();
        let _ = self.oracle.update_connections();
    }

    /// Publishes `sample` (its sequence and publish time are set here).
    ///
    /// # Errors
    /// The transport refused the sample.
    pub fn publish(&mut self, mut sample: RobotStateSample, acc: &mut Accounts) -> Result<(), RobotError> {
        sample.sequence = self.sequence;
        self.sequence += 1;
        charged!(acc.meter, Phase::Iceoryx2Connections, {
            let _ = self.publisher.update_connections();
        });
        let loaned = charged!(acc.meter, Phase::Iceoryx2Loan, self.publisher.loan_uninit());
        let loaned = loaned.map_err(|e| link_err("a state sample", e))?;
        sample.publish_time_ns = monotonic_ns();
        let sample = loaned.write_payload(sample);
        // `send` connects, inside iceoryx2, a subscriber that appeared since the call above.
        let sent = charged!(acc.meter, Phase::Iceoryx2Connections, sample.send());
        sent.map_err(|e| link_err("a state sample", e))?;
        if let Some(b) = &self.bridge {
            b.published();
        }
        acc.counters.samples_sent += 1;
        Ok(())
    }

    /// Lockstep: announces this robot's state of `step`, published after its request of `step`
    /// ([`Announcer::announce_published_state`]: the last robot of the step wakes discovery and
    /// the oracle).
    pub fn announce(&self, step: u64) {
        if let Some(a) = &self.announcer {
            a.announce_published_state(step);
        }
    }

    /// Asks the oracle for phi at `p` for `step`; a request still unanswered is given up first
    /// (its answer would be for a step already taken).
    ///
    /// # Errors
    /// The transport refused the request.
    pub fn request(&mut self, step: u64, p: Point, acc: &mut Accounts) -> Result<(), RobotError> {
        self.pending = None;
        charged!(acc.meter, Phase::Iceoryx2Connections, {
            let _ = self.oracle.update_connections();
        });
        let loaned = charged!(acc.meter, Phase::Iceoryx2Loan, self.oracle.loan_uninit());
        let request = loaned.map_err(|e| link_err("a measurement request", e))?;
        let request = request.write_payload(MeasurementRequest::new(self.id, step, [p.x, p.y]));
        let sent = charged!(acc.meter, Phase::Iceoryx2Connections, request.send());
        let pending = sent.map_err(|e| link_err("a measurement request", e))?;
        self.pending = Some((step, pending));
        Ok(())
    }

    /// The oracle's answer for `step`, if it has arrived.
    pub fn poll_measurement(&mut self, step: u64, acc: &mut Accounts) -> Answer {
        let Some((_, pending)) = self.pending.as_ref().filter(|(s, _)| *s == step) else {
            acc.counters.measurements_not_asked += 1;
            return None;
        };
        // iceoryx2's: after the oracle was restarted, taking a response sets up the connection
        // to the new server (and allocates).
        let r = charged!(acc.meter, Phase::Iceoryx2Connections, {
            pending.receive().ok().flatten().map(|response| *response.payload())
        });
        let Some(r) = r else {
            acc.counters.measurements_unanswered += 1;
            return None;
        };
        self.pending = None;
        match MeasurementStatus::from_code(r.status) {
            Some(MeasurementStatus::Ok) if r.step == step && r.value.is_finite() => Some(Ok(r.value)),
            Some(status) => Some(Err(status)),
            None => Some(Err(MeasurementStatus::BadHeader)),
        }
    }

    /// Offers every graph that arrived to `view`; a bad header is counted, and so is a taken
    /// graph that cut this robot's neighbour list.
    pub fn receive_graphs(&mut self, view: &mut GraphView, acc: &mut Accounts) {
        charged!(acc.meter, Phase::Iceoryx2Connections, {
            let _ = self.graph.update_connections();
        });
        while let Ok(Some(sample)) = self.graph.receive() {
            match view.offer(sample.payload(), self.id, monotonic_ns()) {
                Offer::Taken if view.overflowed(self.id) => acc.counters.graph_overflows += 1,
                Offer::Taken | Offer::Older => {}
                Offer::BadHeader => acc.counters.reject("bad graph header"),
            }
        }
    }

    /// Lockstep: discovery's graph signal, read before looking for a graph (0 in realtime).
    pub fn graph_signal(&self) -> u32 {
        self.announcer.as_ref().map_or(0, |a| a.barrier().graph_signal())
    }

    /// Lockstep: sleeps until discovery signals a graph after `seen` (as
    /// [`Ports::graph_signal`] gave it) or a robot nudges this one, for at most `limit`.
    pub fn sleep(&self, seen: u32, limit: Duration) {
        if let Some(a) = &self.announcer {
            a.barrier().sleep_unless_signalled_as(self.id, seen, limit);
        }
    }

    /// Lockstep: wakes robot `id` for it to look again (a publisher hands a late subscriber its
    /// history only then).
    pub fn nudge(&self, id: u32) {
        if let Some(a) = &self.announcer {
            a.barrier().nudge(id);
        }
    }

    /// Connects a neighbour that subscribed late, so that it receives this robot's history.
    pub fn refresh_publisher(&self) {
        let _ = self.publisher.update_connections();
    }
}
