//! The iceoryx2 ports of covey's processes, built one way everywhere so that every process opens
//! every service with the same settings (builder values are minimums when a service exists).
//!
//! | service | pattern | writer | readers |
//! |---|---|---|---|
//! | `covey/robot/<i>/state` | pub/sub, 1 publisher, history 2, buffer 8 | robot i | its neighbours, discovery |
//! | `covey/graph` | pub/sub, 1 publisher, history 1 | discovery | every robot |
//! | `covey/oracle/<shard>` | request-response, 1 server | the shard's robots (clients) | the oracle |
//! | `covey/discovery/wake`, `covey/oracle/wake` | event (lockstep) | the last robot of a step; the oracle | the one listener |
//! | `covey/robot/<i>/wake` | event | covey bench's woken cases | the one listener |
//!
//! Lockstep counts its announcements on a barrier page beside the services ([`lockstep`]), so
//! that only the last robot of a step wakes discovery and the oracle; the robots sleep on the
//! page's futex, which discovery signals once per graph. Across hosts in realtime, each robot
//! wakes its host's bridge through another page's futex when it publishes ([`publish_wake`]).

mod graph;
pub mod lockstep;
pub mod publish_wake;
mod shm_page;

pub use graph::GRAPH_TAP_BUFFER;

use crate::transport::RunPrefix;
use covey_wire::{GraphSample, MeasurementRequest, MeasurementResponse, RobotStateSample, ServiceNames};
use iceoryx2::node::Node;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, ipc_threadsafe, NodeBuilder, NodeName, ServiceName, SignalHandlingMode};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::Service;
use std::fmt;

/// Samples a subscriber to a robot's state holds before the oldest is dropped (and counted as
/// missed): 8 periods, 160 ms at 50 Hz. A robot that cannot run for longer loses its neighbours'
/// samples; this VM's hypervisor was seen to stall a vCPU for up to 156 ms.
pub const STATE_BUFFER: usize = 8;

/// The largest event id of the wake events (they are told apart by service, not by id).
const WAKE_EVENT_IDS: usize = 1;

/// Subscriber slots of every robot's state service kept for discovery: its own subscription, and
/// a restarted discovery's beside its dead predecessor's until those are cleaned up.
pub const STATE_DISCOVERY_SLOTS: usize = 2;
/// Subscriber slots of every robot's state service kept for watchers from outside the swarm: the
/// recorder, `covey top` and one outside tool (`iox2`, a bridge). No robot takes them.
pub const STATE_WATCHER_SLOTS: usize = 3;
/// Subscriber slots of every robot's state service for ports of killed processes (a restarted
/// neighbour's dead predecessor), which hold their slot until dead-node clean-up.
pub const STATE_SPARE_SLOTS: usize = 3;

/// Robots one shard of the oracle's service serves at most. A server's every receive and send
/// walks all its clients' connections inside iceoryx2 0.10 (finding a request, reclaiming
/// returned responses, twice), so one service for 500 robots cost about 100 us per request;
/// shards of at most this many robots cut that to a few microseconds.
pub const ORACLE_SHARD_ROBOTS: usize = 32;

/// Requests a client may have in flight on a realtime oracle's service: a realtime robot drops
/// an unanswered request for the next, and the oracle may still hold the old ones. A lockstep
/// oracle allows one (see [`Links::oracle_server_for`]).
pub const ORACLE_REQUESTS_REALTIME: usize = 4;

/// The shards of the oracle's service in a run of `robots` (at least one).
pub fn oracle_shards(robots: usize) -> usize {
    robots.div_ceil(ORACLE_SHARD_ROBOTS).max(1)
}

/// The shard robot `id` asks in a run of `robots`: ids dealt round the shards, so that each
/// shard's requests spread over the period as the robots' phases do.
pub fn oracle_shard_of(id: u32, robots: usize) -> usize {
    id as usize % oracle_shards(robots)
}

/// The thread-safe variant (same shared memory as `ipc`, ports `Send` and `Sync`, a mutex
/// locked in every call): for ports that move between threads or are shared by them (the
/// oracle's workers; a subscription a robot's helper thread opens for its control loop).
pub type Ipc = ipc_threadsafe::Service;
/// The single-threaded variant, for ports one thread opens and owns (a robot's publisher, graph
/// subscription, oracle client and the subscriptions it opens before its run): no mutex per call
/// (measured in `bench/benches/ports.rs`: 30-80 ns less per receive, about 90 ns less per sample
/// sent and received, in one process).
pub type Local = ipc::Service;
/// The ports of [`Links`], by service variant ([`Ipc`] unless named).
pub type StatePublisher<S = Ipc> = Publisher<S, RobotStateSample, ()>;
pub type StateSubscriber<S = Ipc> = Subscriber<S, RobotStateSample, ()>;
pub type GraphPublisher<S = Ipc> = Publisher<S, GraphSample, ()>;
pub type GraphSubscriber<S = Ipc> = Subscriber<S, GraphSample, ()>;
pub type OracleServer<S = Ipc> = Server<S, MeasurementRequest, (), MeasurementResponse, ()>;
pub type OracleClient<S = Ipc> = Client<S, MeasurementRequest, (), MeasurementResponse, ()>;
pub type Wake<S = Ipc> = Listener<S>;
pub type WakeNotifier<S = Ipc> = Notifier<S>;

/// An iceoryx2 port or service could not be opened.
#[derive(Debug, Clone, thiserror::Error)]
#[error("cannot open {what}: {detail}")]
pub struct LinkError {
    pub what: String,
    pub detail: String,
}

fn fail(what: impl Into<String>) -> impl FnOnce(&dyn fmt::Debug) -> LinkError {
    let what = what.into();
    move |e| LinkError { what, detail: format!("{e:?}") }
}

fn name(n: Result<ServiceName, impl fmt::Debug>, what: &str) -> Result<ServiceName, LinkError> {
    n.map_err(|e| fail(what)(&e))
}

/// Whether a port builder may create its service or needs it to exist already.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Opening {
    OrCreate,
    Existing,
}

/// Why a publisher could not be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PublisherRefusal {
    /// The service's one publisher slot is taken (by a live process, or by a dead one whose
    /// resources are not cleaned up yet).
    SlotTaken,
    /// Anything else.
    Other,
}

/// One process's node in a run, and the builders of its ports, of the service variant `S`
/// ([`Ipc`], the thread-safe one, unless named: [`Links::open`]; [`Local`] through
/// [`Links::open_as`]).
pub struct Links<S: Service = Ipc> {
    pub node: Node<S>,
    robots: usize,
    prefix: RunPrefix,
}

impl<S: Service> fmt::Debug for Links<S> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Links").field("node", self.node.name()).field("robots", &self.robots).finish()
    }
}

impl Links {
    /// Creates the thread-safe node `node_name` in the run `prefix` sized for `robots` robots
    /// ([`Links::open_as`] of [`Ipc`]).
    ///
    /// # Errors
    /// The node cannot be created.
    pub fn open(prefix: &RunPrefix, robots: usize, node_name: &str) -> Result<Self, LinkError> {
        Self::open_as(prefix, robots, node_name)
    }
}

impl<S: Service> Links<S> {
    /// Creates the node `node_name` of the variant `S` in the run `prefix` sized for `robots`
    /// robots. Signals are left to the process (covey's processes handle SIGTERM and SIGINT
    /// themselves).
    ///
    /// # Errors
    /// The node cannot be created.
    pub fn open_as(prefix: &RunPrefix, robots: usize, node_name: &str) -> Result<Self, LinkError> {
        let config = prefix.config(robots);
        let nn = NodeName::new(node_name).map_err(|e| fail(format!("node name {node_name}"))(&e))?;
        let node = NodeBuilder::new()
            .name(&nn)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| fail(format!("iceoryx2 node {node_name}"))(&e))?;
        Ok(Links { node, robots, prefix: prefix.clone() })
    }

    fn ports(&self) -> usize {
        self.robots + 8
    }

    /// Subscribers a robot's state service admits: the robots that have it as a neighbour now
    /// or had it recently (a Delaunay degree is at most the wire's [`covey_wire::MAX_DEGREE`];
    /// twice that leaves room for a changing graph), then [`STATE_DISCOVERY_SLOTS`],
    /// [`STATE_WATCHER_SLOTS`] and [`STATE_SPARE_SLOTS`]. Not every robot of the run: the
    /// publisher's data segment holds `STATE_BUFFER` samples per admitted subscriber, every
    /// subscriber maps it, and a robot that locks its memory makes all of it resident.
    pub fn state_subscribers(&self) -> usize {
        self.robots.min(2 * covey_wire::MAX_DEGREE)
            + STATE_DISCOVERY_SLOTS
            + STATE_WATCHER_SLOTS
            + STATE_SPARE_SLOTS
    }

    /// Subscribers robot `id`'s state service has now (0 if it cannot be opened). Opens the
    /// service to look (milliseconds): for start-up, not for a loop.
    pub fn state_subscriber_count(&self, id: u32) -> usize {
        self.state_service(id).map_or(0, |f| f.dynamic_config().number_of_subscribers())
    }

    fn state_service(
        &self,
        id: u32,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, RobotStateSample, ()>,
        LinkError,
    > {
        let what = format!("the state service of robot {id}");
        self.node
            .service_builder(&name(ServiceNames::robot_state(id), &what)?)
            .publish_subscribe::<RobotStateSample>()
            .max_publishers(1)
            .max_subscribers(self.state_subscribers())
            // A robot may hold a subscription on each of its two nodes (links of its loop's
            // own and of its opener thread) while one replaces the other.
            .max_nodes(2 * self.ports() + 4)
            .history_size(2)
            .subscriber_max_buffer_size(STATE_BUFFER)
            .open_or_create()
            .map_err(|e| fail(what)(&e))
    }

    /// Robot `id`'s own publisher (the service allows one, so no other process can speak for it).
    ///
    /// # Errors
    /// The service cannot be opened, or it already has its publisher.
    pub fn state_publisher(&self, id: u32) -> Result<StatePublisher<S>, LinkError> {
        self.state_service(id)?
            .publisher_builder()
            .create()
            .map_err(|e| fail(format!("the publisher of robot {id}"))(&e))
    }

    /// As [`Links::state_publisher`], telling a taken publisher slot (which a restarted robot
    /// waits out while its dead predecessor is cleaned up) from other failures.
    ///
    /// # Errors
    /// The service cannot be opened, or its publisher cannot be created.
    pub fn try_state_publisher(&self, id: u32) -> Result<StatePublisher<S>, (PublisherRefusal, LinkError)> {
        use iceoryx2::port::publisher::PublisherCreateError;
        let factory = self.state_service(id).map_err(|e| (PublisherRefusal::Other, e))?;
        factory.publisher_builder().create().map_err(|e| {
            let why = if e == PublisherCreateError::ExceedsMaxSupportedPublishers {
                PublisherRefusal::SlotTaken
            } else {
                PublisherRefusal::Other
            };
            (why, fail(format!("the publisher of robot {id}"))(&e))
        })
    }

    /// Removes the resources of the run's dead nodes (killed processes), releasing the ports
    /// they held; returns how many nodes were cleaned up.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// A subscription to robot `id`'s state.
    ///
    /// # Errors
    /// The service cannot be opened or has no room for another subscriber.
    pub fn state_subscriber(&self, id: u32) -> Result<StateSubscriber<S>, LinkError> {
        self.state_service(id)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail(format!("a subscription to robot {id}"))(&e))
    }

    fn event_service(
        &self,
        service: Result<ServiceName, impl fmt::Debug>,
        what: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, LinkError> {
        self.node
            .service_builder(&name(service, what)?)
            .event()
            // Nobody tells notifiers apart by event id, and every wait scans the ids up to the
            // maximum (one atomic swap each: 1,025 ids cost microseconds per wake-up).
            .event_id_max_value(WAKE_EVENT_IDS)
            .max_notifiers(self.ports())
            .max_listeners(2)
            .max_nodes(self.ports() + 4)
            .open_or_create()
            .map_err(|e| fail(what)(&e))
    }

    /// The run's lockstep barrier page ([`lockstep::Barrier`]), created zeroed by whichever
    /// process opens it first.
    ///
    /// # Errors
    /// The page cannot be created or mapped.
    pub fn lockstep_barrier(&self) -> Result<lockstep::Barrier, LinkError> {
        lockstep::Barrier::open(&lockstep::Barrier::path(self.prefix.as_str()))
    }

    /// A listener on robot `id`'s wake event (covey bench's woken cases; a lockstep robot
    /// sleeps on the barrier page instead).
    ///
    /// # Errors
    /// The service cannot be opened.
    pub fn robot_wake(&self, id: u32) -> Result<Wake<S>, LinkError> {
        let what = format!("the wake event of robot {id}");
        self.event_service(ServiceNames::robot_wake(id), &what)?
            .listener_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// A notifier that wakes robot `id`.
    ///
    /// # Errors
    /// The service cannot be opened.
    pub fn robot_waker(&self, id: u32) -> Result<WakeNotifier<S>, LinkError> {
        let what = format!("a notifier of robot {id}");
        self.event_service(ServiceNames::robot_wake(id), &what)?
            .notifier_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// # Errors
    /// The service cannot be opened.
    pub fn discovery_wake(&self) -> Result<Wake<S>, LinkError> {
        let what = "the wake event of discovery";
        self.event_service(ServiceNames::discovery_wake(), what)?
            .listener_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// # Errors
    /// The service cannot be opened.
    pub fn discovery_waker(&self) -> Result<WakeNotifier<S>, LinkError> {
        let what = "a notifier of discovery";
        self.event_service(ServiceNames::discovery_wake(), what)?
            .notifier_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// # Errors
    /// The service cannot be opened.
    pub fn oracle_wake(&self) -> Result<Wake<S>, LinkError> {
        let what = "the wake event of the oracle";
        self.event_service(ServiceNames::oracle_wake(), what)?
            .listener_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// # Errors
    /// The service cannot be opened.
    pub fn oracle_waker(&self) -> Result<WakeNotifier<S>, LinkError> {
        let what = "a notifier of the oracle";
        self.event_service(ServiceNames::oracle_wake(), what)?
            .notifier_builder()
            .create()
            .map_err(|e| fail(what)(&e))
    }

    /// The oracle's service of `shard`. `requests` is the requests a client may have in flight,
    /// which the oracle (the service's creator: it starts before the robots) sets and clients
    /// leave unset (then any is accepted): every response the server sends walks each client's
    /// connection's channels, about two per request a client may have in flight, so a lockstep
    /// oracle, whose clients each keep one request in flight, asks for one.
    fn oracle_service(
        &self,
        shard: usize,
        how: Opening,
        requests: Option<usize>,
    ) -> Result<
        iceoryx2::service::port_factory::request_response::PortFactory<
            S,
            MeasurementRequest,
            (),
            MeasurementResponse,
            (),
        >,
        LinkError,
    > {
        let what = "the oracle service";
        // The shard's robots, and room for a restarted robot beside its dead predecessor's
        // client and a monitor.
        let clients = self.robots.div_ceil(oracle_shards(self.robots)) + 8;
        let builder = self
            .node
            .service_builder(&name(ServiceNames::oracle(shard), what)?)
            .request_response::<MeasurementRequest, MeasurementResponse>()
            .max_servers(1)
            .max_clients(clients)
            .max_nodes(self.ports() + 4);
        let builder = match requests {
            Some(n) => builder.max_active_requests_per_client(n).max_loaned_requests(n.min(2)),
            None => builder,
        };
        match how {
            Opening::OrCreate => builder.open_or_create().map_err(|e| fail(what)(&e)),
            Opening::Existing => builder.open().map_err(|e| fail(what)(&e)),
        }
    }

    /// Whether the oracle's service exists and has its server (the oracle is up): its last
    /// shard, which the oracle opens last. Opens the service to look (milliseconds): for
    /// start-up, not for a loop.
    pub fn oracle_server_present(&self) -> bool {
        let last = oracle_shards(self.robots) - 1;
        self.oracle_service(last, Opening::Existing, None)
            .is_ok_and(|f| f.dynamic_config().number_of_servers() > 0)
    }

    /// The oracle's server of `shard` (one per shard and run), its clients allowed
    /// [`ORACLE_REQUESTS_REALTIME`] requests in flight.
    ///
    /// # Errors
    /// The service cannot be opened or already has its server.
    pub fn oracle_server(&self, shard: usize) -> Result<OracleServer<S>, LinkError> {
        self.oracle_server_for(shard, ORACLE_REQUESTS_REALTIME)
    }

    /// The oracle's server of `shard`, its clients allowed `requests` in flight (lockstep: 1).
    ///
    /// # Errors
    /// The service cannot be opened or already has its server.
    pub fn oracle_server_for(&self, shard: usize, requests: usize) -> Result<OracleServer<S>, LinkError> {
        self.oracle_service(shard, Opening::OrCreate, Some(requests))?
            .server_builder()
            .create()
            .map_err(|e| fail("the oracle server")(&e))
    }

    /// Robot `id`'s client of the oracle, on its shard.
    ///
    /// # Errors
    /// The service cannot be opened.
    pub fn oracle_client(&self, id: u32) -> Result<OracleClient<S>, LinkError> {
        self.oracle_service(oracle_shard_of(id, self.robots), Opening::OrCreate, None)?
            .client_builder()
            .create()
            .map_err(|e| fail("an oracle client")(&e))
    }
}

/// The node name of a robot process.
pub fn robot_node_name(id: u32) -> String {
    format!("robot-{id}")
}

#[cfg(test)]
mod tests;
