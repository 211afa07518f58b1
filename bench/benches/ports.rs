//! What covey's port settings cost per call against bare iceoryx2, in one process and one thread
//! (no wake-up, no second CPU: the layer's own work, which the cross-process ping-pong of `covey
//! bench` measures only with the transport's latency around it).
//!
//! Each `pair` iteration is one state sample as a robot publishes it (`loan_uninit`,
//! `write_payload`, `send`) and its receive by a subscriber (`receive`, the 336-byte payload
//! copied, the sample released); `empty` is one receive that finds nothing (what a polling loop
//! spins on). Variants, one factor at a time:
//! - `ipc` / `threadsafe`: `ipc::Service` against `ipc_threadsafe::Service` (a mutex per port).
//! - `defaults`: iceoryx2's service defaults (history 0, buffer 2, 2 publishers);
//!   `covey-settings`: covey's state service settings (1 publisher, history 2, buffer
//!   [`STATE_BUFFER`], the subscriber slots of [`Links::state_subscribers`] for a 16-robot run).
//! - `links`: the ports `covey_node::links::Links` builds for a robot's control loop (`Local`).
//! - `checks`: `RobotStateSample::to_state` alone (the receiver's `covey_wire` checks), and its
//!   two costly parts alone: `checks/region` (`Region::contains`, four edges) and
//!   `checks/estimate` (the estimate copied into a `ParamVector` and tested finite).

use covey_bench::payload::{region, stamped, state, BASIS_LEN};
use covey_node::links::{Links, Local, STATE_BUFFER};
use covey_node::transport::RunPrefix;
use covey_wire::RobotStateSample;
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use std::time::Duration;

/// Robots of the run whose settings `covey-settings` copies (as `covey bench`'s transports).
const ROBOTS: usize = 16;

fn pair<S: Service>(
    c: &mut Criterion,
    id: &str,
    publisher: &Publisher<S, RobotStateSample, ()>,
    subscriber: &Subscriber<S, RobotStateSample, ()>,
) {
    let st = state(1);
    let mut sequence = 0u64;
    c.bench_function(&format!("ports/pair/{id}"), |b| {
        b.iter(|| {
            sequence += 1;
            let s = stamped(1, &st, sequence);
            publisher.loan_uninit().unwrap().write_payload(s).send().unwrap();
            let got = subscriber.receive().unwrap().unwrap();
            black_box(*got.payload());
        });
    });
    c.bench_function(&format!("ports/empty/{id}"), |b| {
        b.iter(|| black_box(subscriber.receive().unwrap().is_none()));
    });
}

fn variant<S: Service>(c: &mut Criterion, id: &str, covey_settings: bool, links: &Links<Local>) {
    let prefix = RunPrefix::generate();
    let node = NodeBuilder::new()
        .config(&prefix.config(ROBOTS))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .unwrap();
    let name = ServiceName::new("bench/ports/state").unwrap();
    let builder = node.service_builder(&name).publish_subscribe::<RobotStateSample>();
    let service = if covey_settings {
        builder
            .max_publishers(1)
            .max_subscribers(links.state_subscribers())
            .history_size(2)
            .subscriber_max_buffer_size(STATE_BUFFER)
            .open_or_create()
    } else {
        builder.max_subscribers(16).open_or_create()
    }
    .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    pair(c, id, &publisher, &subscriber);
    drop((subscriber, publisher, service, node));
    prefix.remove_resources();
}

fn ports(c: &mut Criterion) {
    let prefix = RunPrefix::generate();
    let links = Links::<Local>::open_as(&prefix, ROBOTS, "bench-ports").unwrap();
    variant::<ipc::Service>(c, "ipc/defaults", false, &links);
    variant::<ipc_threadsafe::Service>(c, "threadsafe/defaults", false, &links);
    variant::<ipc::Service>(c, "ipc/covey-settings", true, &links);
    variant::<ipc_threadsafe::Service>(c, "threadsafe/covey-settings", true, &links);
    {
        let publisher = links.state_publisher(1).unwrap();
        let subscriber = links.state_subscriber(1).unwrap();
        pair(c, "links", &publisher, &subscriber);
    }
    drop(links);
    prefix.remove_resources();

    let r = region();
    let sample = stamped(1, &state(1), 1);
    c.bench_function("ports/checks", |b| {
        b.iter(|| black_box(black_box(&sample).to_state(1, &r, BASIS_LEN).is_ok()))
    });
    let p = covey_core::Point::new(sample.position[0], sample.position[1]);
    c.bench_function("ports/checks/region", |b| b.iter(|| black_box(r.contains(black_box(p)))));
    c.bench_function("ports/checks/estimate", |b| {
        b.iter(|| {
            let s = black_box(&sample);
            black_box(covey_core::ParamVector::from_slice(&s.estimate[..BASIS_LEN]).is_finite())
        })
    });
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
}

criterion_group! { name = benches; config = config(); targets = ports }
criterion_main!(benches);
