//! What the iceoryx2 0.10 calls of a robot's loop allocate, measured with the counting
//! allocator: receiving allocates nothing; every loan of a sample or request allocates exactly
//! one block (the sample's shared state, `ChunkMutSharedState::new`), which is why the robot
//! accounts loans apart (`iceoryx2 loan` in its counters). If an iceoryx2 upgrade stops
//! allocating per loan, this test says so.

use covey_node::links::Links;
use covey_node::transport::RunPrefix;
use covey_robot::{thread_allocations, CountingAllocator};
use covey_wire::{MeasurementRequest, MeasurementResponse, MeasurementStatus, RobotStateSample};
use iceoryx2::port::update_connections::UpdateConnections;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator::new();

fn count() -> u64 {
    thread_allocations().expect("this test binary counts")
}

#[test]
fn receiving_allocates_nothing_and_each_loan_allocates_once() {
    let prefix = RunPrefix::generate();
    let links = Links::open(&prefix, 4, "probe").unwrap();
    let publisher = links.state_publisher(0).unwrap();
    let subscriber = links.state_subscriber(0).unwrap();
    let server = links.oracle_server(0).unwrap();
    let client = links.oracle_client(0).unwrap();
    // Connections are set up once (this allocates): then the steady state.
    for _ in 0..2 {
        let _ = publisher.update_connections();
        let _ = subscriber.update_connections();
        let _ = client.update_connections();
        publisher.send_copy(RobotStateSample::new(0, 9)).unwrap();
        drop(subscriber.receive().unwrap());
        let pending = client.send_copy(MeasurementRequest::new(0, 1, [0.5, 0.5])).unwrap();
        let request = server.receive().unwrap().unwrap();
        request.send_copy(MeasurementResponse::new(request.payload(), MeasurementStatus::Ok, 1.0)).unwrap();
        drop(request);
        drop(pending.receive().unwrap());
    }
    for round in 0..5 {
        let a = count();
        let sample = publisher.loan_uninit().unwrap();
        let loaned = count();
        sample.write_payload(RobotStateSample::new(0, 9)).send().unwrap();
        let sent = count();
        let got = subscriber.receive().unwrap();
        assert!(got.is_some());
        drop(got);
        let received = count();
        let request = client.loan_uninit().unwrap();
        let request_loaned = count();
        let pending = request.write_payload(MeasurementRequest::new(0, 1, [0.5, 0.5])).send().unwrap();
        let requested = count();
        let served = server.receive().unwrap().unwrap();
        served.send_copy(MeasurementResponse::new(served.payload(), MeasurementStatus::Ok, 1.0)).unwrap();
        drop(served);
        let b = count();
        let response = pending.receive().unwrap();
        assert!(response.is_some());
        drop((response, pending));
        let answered = count();
        assert_eq!(loaned - a, 1, "round {round}: Publisher::loan_uninit");
        assert_eq!(sent - loaned, 0, "round {round}: SampleMut::send");
        assert_eq!(received - sent, 0, "round {round}: Subscriber::receive");
        assert_eq!(request_loaned - received, 1, "round {round}: Client::loan_uninit");
        assert_eq!(requested - request_loaned, 0, "round {round}: RequestMut::send");
        assert_eq!(answered - b, 0, "round {round}: PendingResponse::receive");
    }
    drop((publisher, subscriber, server, client, links));
    prefix.remove_resources();
}
