//! The graph services: `covey/graph`, discovery's graph for every robot (2 deep), and
//! `covey/graph/tap`, its copy for the recorder (32 deep, 2 subscribers).

use super::{fail, name, GraphPublisher, GraphSubscriber, LinkError, Links, Opening};
use covey_wire::{GraphSample, ServiceNames};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::Service;

/// Subscribers of the recorder's graphs: the recorder and one outside tool.
const GRAPH_TAP_SUBSCRIBERS: usize = 2;
/// Graphs the recorder's subscription holds: 1.6 s at 20 Hz, 0.32 s at 100 Hz (2 x 32 x 18.5 kB
/// of shared memory; the robots' graph subscriptions hold 2).
pub const GRAPH_TAP_BUFFER: usize = 32;

impl<S: Service> Links<S> {
    fn graph_service(
        &self,
        how: Opening,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, GraphSample, ()>, LinkError>
    {
        let what = "the graph service";
        let builder = self
            .node
            .service_builder(&name(ServiceNames::graph(), what)?)
            .publish_subscribe::<GraphSample>()
            .max_publishers(1)
            .max_subscribers(self.ports())
            .max_nodes(self.ports() + 4)
            .history_size(1)
            .subscriber_max_buffer_size(2);
        match how {
            Opening::OrCreate => builder.open_or_create().map_err(|e| fail(what)(&e)),
            Opening::Existing => builder.open().map_err(|e| fail(what)(&e)),
        }
    }

    /// Whether the graph service exists and has its publisher (discovery is up). Opens the
    /// service to look (milliseconds): for start-up, not for a loop.
    pub fn graph_publisher_present(&self) -> bool {
        self.graph_service(Opening::Existing).is_ok_and(|f| f.dynamic_config().number_of_publishers() > 0)
    }

    /// # Errors
    /// The service cannot be opened or already has its publisher.
    pub fn graph_publisher(&self) -> Result<GraphPublisher<S>, LinkError> {
        self.graph_service(Opening::OrCreate)?
            .publisher_builder()
            .create()
            .map_err(|e| fail("the graph publisher")(&e))
    }

    /// # Errors
    /// The service cannot be opened.
    pub fn graph_subscriber(&self) -> Result<GraphSubscriber<S>, LinkError> {
        self.graph_service(Opening::OrCreate)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("a graph subscription")(&e))
    }

    /// The recorder's copy of the graphs ([`ServiceNames::graph_tap`]): few subscribers, a deep
    /// buffer.
    fn graph_tap_service(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, GraphSample, ()>, LinkError>
    {
        let what = "the recorder's graph service";
        self.node
            .service_builder(&name(ServiceNames::graph_tap(), what)?)
            .publish_subscribe::<GraphSample>()
            .max_publishers(1)
            .max_subscribers(GRAPH_TAP_SUBSCRIBERS)
            .max_nodes(GRAPH_TAP_SUBSCRIBERS + 4)
            .history_size(0)
            .subscriber_max_buffer_size(GRAPH_TAP_BUFFER)
            .open_or_create()
            .map_err(|e| fail(what)(&e))
    }

    /// Discovery's publisher of the recorder's copy of the graphs.
    ///
    /// # Errors
    /// The service cannot be opened or already has its publisher.
    pub fn graph_tap_publisher(&self) -> Result<GraphPublisher<S>, LinkError> {
        self.graph_tap_service()?
            .publisher_builder()
            .create()
            .map_err(|e| fail("the recorder's graph publisher")(&e))
    }

    /// The recorder's subscription to its copy of the graphs.
    ///
    /// # Errors
    /// The service cannot be opened or has no room for another subscriber.
    pub fn graph_tap_subscriber(&self) -> Result<GraphSubscriber<S>, LinkError> {
        self.graph_tap_service()?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("the recorder's graph subscription")(&e))
    }
}
