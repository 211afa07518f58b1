//! The cross-process transports of the messaging cases, behind one sender ([`Tx`]) and one
//! receiver ([`Rx`]) so that every transport runs the same pattern with the same payload.
//!
//! Robots are numbered as in a swarm: the bench process is robot 0, its peers robots 1..=N.
//!
//! - `covey`: [`Links`] of the case's run prefix (the single-threaded variant [`Local`], as a
//!   robot's control loop opens its own ports and the subscriptions it holds before the run),
//!   robot `s`'s state publisher (a sample built and
//!   sent as a robot's publish does), a subscription per receiver, and the receiver's
//!   `covey_wire` checks (`to_state`); woken, the sender notifies each receiver's own wake event
//!   (`covey/robot/<r>/wake`).
//! - `iceoryx2-raw`: a bare node (same prefix, signals left to the process) and one pub/sub
//!   service per sender with iceoryx2's defaults (limits raised only for 12 receivers); woken, one
//!   event service per sender whose listeners are its receivers, notified once per sample.
//! - `uds`: one unbound Unix datagram socket sends to each receiver's bound socket.
//! - `udp`: one UDP socket on 127.0.0.1 sends to each receiver's socket.

use crate::case::{Transport, WakeMode};
use crate::error::BenchError;
use crate::payload::{self, BASIS_LEN, WIRE_BYTES};
use covey_core::Region;
use covey_node::clock::monotonic_ns;
use covey_node::links::{Links, Local, StatePublisher, StateSubscriber, Wake, WakeNotifier};
use covey_node::transport::RunPrefix;
use covey_wire::RobotStateSample;
use iceoryx2::prelude::*;
use std::net::{SocketAddr, UdpSocket};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long one blocking wait lasts before the caller checks its deadline again.
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// Where a case's endpoints live.
#[derive(Clone, Debug)]
pub struct Place {
    /// The case's iceoryx2 run prefix.
    pub prefix: RunPrefix,
    /// The folder of the Unix sockets.
    pub sock_dir: PathBuf,
}

impl Place {
    fn uds_path(&self, robot: u32) -> PathBuf {
        self.sock_dir.join(format!("r{robot}.sock"))
    }
}

/// A receiver's address, as its ready line reports it (UDP: the port; others: nothing).
pub type RxAddr = Option<u16>;

type RawPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, RobotStateSample, ()>;
type RawSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, RobotStateSample, ()>;
type RawNotifier = iceoryx2::port::notifier::Notifier<ipc::Service>;
type RawListener = iceoryx2::port::listener::Listener<ipc::Service>;

fn raw_node(place: &Place, name: &str) -> Result<Node<ipc::Service>, BenchError> {
    let mut config = iceoryx2::config::Config::default();
    let prefix = place.prefix.as_str();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(BenchError::transport("a prefix"))?;
    let root = format!("{}/", place.prefix.root_dir().display());
    config.global.set_root_path(
        &iceoryx2::prelude::Path::new(root.as_bytes()).map_err(BenchError::transport("a root"))?,
    );
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(BenchError::transport("a node name"))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(BenchError::transport("a bare iceoryx2 node"))
}

fn raw_name(what: &str, robot: u32) -> Result<ServiceName, BenchError> {
    ServiceName::new(&format!("bench/raw/{robot}/{what}")).map_err(BenchError::transport("a service name"))
}

fn raw_pubsub(
    node: &Node<ipc::Service>,
    sender: u32,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, RobotStateSample, ()>,
    BenchError,
> {
    node.service_builder(&raw_name("state", sender)?)
        .publish_subscribe::<RobotStateSample>()
        .max_subscribers(16)
        .max_nodes(20)
        .open_or_create()
        .map_err(BenchError::transport("a bare pub/sub service"))
}

fn raw_event(
    node: &Node<ipc::Service>,
    sender: u32,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BenchError> {
    node.service_builder(&raw_name("wake", sender)?)
        .event()
        .max_listeners(16)
        .max_nodes(20)
        .open_or_create()
        .map_err(BenchError::transport("a bare event service"))
}

enum TxKind {
    Covey { _links: Links<Local>, publisher: StatePublisher<Local>, wakers: Vec<WakeNotifier<Local>> },
    Raw { _node: Box<Node<ipc::Service>>, publisher: Box<RawPublisher>, notifier: Option<Box<RawNotifier>> },
    Uds { socket: UnixDatagram, dests: Vec<PathBuf> },
    Udp { socket: UdpSocket, dests: Vec<SocketAddr> },
}

/// Robot `own`'s sender to its receivers.
pub struct Tx {
    own: u32,
    kind: TxKind,
    state: covey_core::RobotState,
    buf: [u8; WIRE_BYTES],
}

/// What a sender needs to know.
#[derive(Clone, Debug)]
pub struct TxSpec<'a> {
    pub transport: Transport,
    pub wake: WakeMode,
    pub own: u32,
    /// The receivers' robot ids and addresses.
    pub receivers: &'a [(u32, RxAddr)],
}

impl Tx {
    /// # Errors
    /// A port or socket cannot be opened.
    pub fn open(place: &Place, spec: &TxSpec<'_>) -> Result<Tx, BenchError> {
        let event = spec.wake == WakeMode::Event;
        let kind = match spec.transport {
            Transport::Covey => {
                let links = Links::<Local>::open_as(&place.prefix, 16, &format!("bench-tx-{}", spec.own))?;
                let publisher = links.state_publisher(spec.own)?;
                let wakers = if event {
                    spec.receivers.iter().map(|(r, _)| links.robot_waker(*r)).collect::<Result<_, _>>()?
                } else {
                    Vec::new()
                };
                TxKind::Covey { _links: links, publisher, wakers }
            }
            Transport::Iceoryx2Raw => {
                let node = raw_node(place, &format!("raw-tx-{}", spec.own))?;
                let publisher = raw_pubsub(&node, spec.own)?
                    .publisher_builder()
                    .create()
                    .map_err(BenchError::transport("a bare publisher"))?;
                let notifier = if event {
                    Some(
                        raw_event(&node, spec.own)?
                            .notifier_builder()
                            .create()
                            .map_err(BenchError::transport("a bare notifier"))?,
                    )
                } else {
                    None
                };
                TxKind::Raw {
                    _node: Box::new(node),
                    publisher: Box::new(publisher),
                    notifier: notifier.map(Box::new),
                }
            }
            Transport::Uds => TxKind::Uds {
                socket: UnixDatagram::unbound().map_err(BenchError::transport("a Unix datagram socket"))?,
                dests: spec.receivers.iter().map(|(r, _)| place.uds_path(*r)).collect(),
            },
            Transport::Udp => {
                let socket = UdpSocket::bind("127.0.0.1:0").map_err(BenchError::transport("a UDP socket"))?;
                let dests = spec
                    .receivers
                    .iter()
                    .map(|(r, a)| {
                        a.map(|p| SocketAddr::from(([127, 0, 0, 1], p))).ok_or_else(|| {
                            BenchError::Transport {
                                what: format!("UDP to robot {r}"),
                                detail: "its port is unknown".into(),
                            }
                        })
                    })
                    .collect::<Result<_, _>>()?;
                TxKind::Udp { socket, dests }
            }
            other => {
                return Err(BenchError::Transport {
                    what: other.label().into(),
                    detail: "not a cross-process transport".into(),
                })
            }
        };
        Ok(Tx { own: spec.own, kind, state: payload::state(spec.own), buf: [0; WIRE_BYTES] })
    }

    /// Publishes sample number `sequence` to every receiver, stamped just before it leaves, and
    /// wakes them (event mode). Returns the stamp.
    ///
    /// # Errors
    /// The transport refused the sample.
    pub fn send(&mut self, sequence: u64) -> Result<u64, BenchError> {
        let s = payload::stamped(self.own, &self.state, sequence);
        match &mut self.kind {
            TxKind::Covey { publisher, wakers, .. } => {
                let sample = publisher.loan_uninit().map_err(BenchError::transport("a covey sample"))?;
                sample.write_payload(s).send().map_err(BenchError::transport("a covey sample"))?;
                for w in wakers.iter() {
                    w.notify().map_err(BenchError::transport("a covey wake event"))?;
                }
            }
            TxKind::Raw { publisher, notifier, .. } => {
                let sample = publisher.loan_uninit().map_err(BenchError::transport("a bare sample"))?;
                sample.write_payload(s).send().map_err(BenchError::transport("a bare sample"))?;
                if let Some(n) = notifier {
                    n.notify().map_err(BenchError::transport("a bare event"))?;
                }
            }
            TxKind::Uds { socket, dests } => {
                payload::encode(&s, &mut self.buf);
                for d in dests.iter() {
                    // A receiver that is gone or full loses the datagram, as UDP would.
                    let _ = socket.send_to(&self.buf, d);
                }
            }
            TxKind::Udp { socket, dests } => {
                payload::encode(&s, &mut self.buf);
                for d in dests.iter() {
                    let _ = socket.send_to(&self.buf, d);
                }
            }
        }
        Ok(s.publish_time_ns)
    }
}

enum RxKind {
    Covey {
        _links: Links<Local>,
        subscriber: Box<StateSubscriber<Local>>,
        wake: Option<Box<Wake<Local>>>,
        region: Region,
    },
    Raw {
        _node: Box<Node<ipc::Service>>,
        subscriber: Box<RawSubscriber>,
        listener: Option<Box<RawListener>>,
    },
    Uds {
        socket: UnixDatagram,
        path: PathBuf,
    },
    Udp {
        socket: UdpSocket,
    },
}

/// Robot `own`'s receiver of robot `from`'s samples.
pub struct Rx {
    kind: RxKind,
    from: u32,
    wake: WakeMode,
    /// Yield the CPU after a miss while polling (more pollers than cores).
    yield_on_miss: bool,
    buf: [u8; WIRE_BYTES + 1],
    /// Samples dropped by the covey checks.
    pub rejected: u64,
}

/// What a receiver needs to know.
#[derive(Clone, Copy, Debug)]
pub struct RxSpec {
    pub transport: Transport,
    pub wake: WakeMode,
    pub own: u32,
    pub from: u32,
    pub yield_on_miss: bool,
}

impl Rx {
    /// # Errors
    /// A port or socket cannot be opened.
    pub fn open(place: &Place, spec: &RxSpec) -> Result<Rx, BenchError> {
        let event = spec.wake == WakeMode::Event;
        let kind = match spec.transport {
            Transport::Covey => {
                let links = Links::<Local>::open_as(&place.prefix, 16, &format!("bench-rx-{}", spec.own))?;
                let subscriber = links.state_subscriber(spec.from)?;
                let wake = if event { Some(Box::new(links.robot_wake(spec.own)?)) } else { None };
                RxKind::Covey {
                    _links: links,
                    subscriber: Box::new(subscriber),
                    wake,
                    region: payload::region(),
                }
            }
            Transport::Iceoryx2Raw => {
                let node = raw_node(place, &format!("raw-rx-{}", spec.own))?;
                let subscriber = raw_pubsub(&node, spec.from)?
                    .subscriber_builder()
                    .create()
                    .map_err(BenchError::transport("a bare subscriber"))?;
                let listener = if event {
                    Some(
                        raw_event(&node, spec.from)?
                            .listener_builder()
                            .create()
                            .map_err(BenchError::transport("a bare listener"))?,
                    )
                } else {
                    None
                };
                RxKind::Raw {
                    _node: Box::new(node),
                    subscriber: Box::new(subscriber),
                    listener: listener.map(Box::new),
                }
            }
            Transport::Uds => {
                let path = place.uds_path(spec.own);
                let _ = std::fs::remove_file(&path);
                let socket = UnixDatagram::bind(&path).map_err(BenchError::transport("a Unix socket"))?;
                set_blocking_uds(&socket, event)?;
                RxKind::Uds { socket, path }
            }
            Transport::Udp => {
                let socket = UdpSocket::bind("127.0.0.1:0").map_err(BenchError::transport("a UDP socket"))?;
                if event {
                    socket
                        .set_read_timeout(Some(WAIT_SLICE))
                        .map_err(BenchError::transport("a UDP socket"))?;
                } else {
                    socket.set_nonblocking(true).map_err(BenchError::transport("a UDP socket"))?;
                }
                RxKind::Udp { socket }
            }
            other => {
                return Err(BenchError::Transport {
                    what: other.label().into(),
                    detail: "not a cross-process transport".into(),
                })
            }
        };
        Ok(Rx {
            kind,
            from: spec.from,
            wake: spec.wake,
            yield_on_miss: spec.yield_on_miss,
            buf: [0; WIRE_BYTES + 1],
            rejected: 0,
        })
    }

    /// The address senders use (UDP: the port).
    pub fn addr(&self) -> RxAddr {
        match &self.kind {
            RxKind::Udp { socket } => socket.local_addr().ok().map(|a| a.port()),
            _ => None,
        }
    }

    /// One non-blocking receive (event-mode sockets block for up to a wait slice).
    fn take(&mut self) -> Result<Option<RobotStateSample>, BenchError> {
        match &mut self.kind {
            RxKind::Covey { subscriber, region, .. } => loop {
                let Some(sample) = subscriber.receive().map_err(BenchError::transport("a covey receive"))?
                else {
                    return Ok(None);
                };
                let s = *sample.payload();
                match s.to_state(self.from, region, BASIS_LEN) {
                    // Kept, as a robot keeps the state it received (not optimised away).
                    Ok(state) => {
                        std::hint::black_box(&state);
                        return Ok(Some(s));
                    }
                    Err(_) => self.rejected += 1,
                }
            },
            RxKind::Raw { subscriber, .. } => Ok(subscriber
                .receive()
                .map_err(BenchError::transport("a bare receive"))?
                .map(|s| *s.payload())),
            RxKind::Uds { socket, .. } => {
                Ok(socket.recv(&mut self.buf).ok().and_then(|n| payload::decode(&self.buf[..n])))
            }
            RxKind::Udp { socket } => {
                Ok(socket.recv(&mut self.buf).ok().and_then(|n| payload::decode(&self.buf[..n])))
            }
        }
    }

    /// The next sample, waiting until `deadline_ns` (CLOCK_MONOTONIC) at most: polled, spinning on
    /// the non-blocking receive; woken, blocking on the event or the socket.
    ///
    /// # Errors
    /// The transport failed.
    pub fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RobotStateSample>, BenchError> {
        let mut spins = 0u32;
        loop {
            if let Some(s) = self.take()? {
                return Ok(Some(s));
            }
            if self.wake == WakeMode::Event {
                match &self.kind {
                    RxKind::Covey { wake: Some(l), .. } => {
                        l.timed_wait(|_| {}, WAIT_SLICE)
                            .map_err(BenchError::transport("a covey wake event"))?;
                    }
                    RxKind::Raw { listener: Some(l), .. } => {
                        l.timed_wait(|_| {}, WAIT_SLICE).map_err(BenchError::transport("a bare listener"))?;
                    }
                    _ => {}
                }
                if self.wake == WakeMode::Event && monotonic_ns() >= deadline_ns {
                    return Ok(None);
                }
                continue;
            }
            if self.yield_on_miss {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
            spins = spins.wrapping_add(1);
            if spins % 256 == 0 && monotonic_ns() >= deadline_ns {
                return Ok(None);
            }
        }
    }
}

impl Drop for Rx {
    fn drop(&mut self) {
        if let RxKind::Uds { path, .. } = &self.kind {
            let _ = std::fs::remove_file(path);
        }
    }
}

fn set_blocking_uds(socket: &UnixDatagram, blocking: bool) -> Result<(), BenchError> {
    if blocking {
        socket.set_read_timeout(Some(WAIT_SLICE)).map_err(BenchError::transport("a Unix socket"))
    } else {
        socket.set_nonblocking(true).map_err(BenchError::transport("a Unix socket"))
    }
}

/// Whether `path` could hold a Unix socket path (at most 107 bytes on Linux).
pub fn socket_path_fits(path: &Path) -> bool {
    path.as_os_str().len() + "/r9999.sock".len() < 108
}
