use covey_robot::{thread_allocations, CountingAllocator};
use covey_runtime::swarm::links::Links;
use covey_runtime::transport::RunPrefix;
use covey_wire::{MeasurementRequest, RobotStateSample};
use iceoryx2::port::update_connections::UpdateConnections;

#[global_allocator]
static A: CountingAllocator = CountingAllocator::new();

fn c() -> u64 { thread_allocations().unwrap() }

#[test]
fn probe() {
    let prefix = RunPrefix::generate();
    let links = Links::open(&prefix, 4, "probe").unwrap();
    let p = links.state_publisher(0).unwrap();
    let s = links.state_subscriber(0).unwrap();
    let server = links.oracle_server().unwrap();
    let client = links.oracle_client().unwrap();
    let g = links.graph_subscriber().unwrap();
    for round in 0..5 {
        let a = c();
        let sample = p.loan_uninit().unwrap();
        let b = c();
        sample.write_payload(RobotStateSample::new(0, 9)).send().unwrap();
        let d = c();
        let r = s.receive().unwrap();
        let e = c();
        drop(r);
        let f = c();
        let _ = g.receive();
        let f2 = c();
        let pending = client.send_copy(MeasurementRequest::new(0, 1, [0.5, 0.5])).unwrap();
        let h = c();
        let req = server.receive().unwrap().unwrap();
        let h2 = c();
        req.send_copy(covey_wire::MeasurementResponse::new(req.payload(), covey_wire::MeasurementStatus::Ok, 1.0)).unwrap();
        drop(req);
        let i = c();
        let resp = pending.receive().unwrap();
        let j = c();
        drop(resp);
        drop(pending);
        let k = c();
        let pending2 = client.send_copy(MeasurementRequest::new(0, 1, [0.5, 0.5])).unwrap();
        let l = c();
        drop(pending2);
        let m = c();
        let _ = p.update_connections();
        let n = c();
        println!("round {round}: loan {} send {} recv {} droprecv {} graphrecv {} req {} srvrecv {} srvsend {} resp {} dropresp {} req2 {} dropunanswered {} upd {}",
          b-a, d-b, e-d, f-e, f2-f, h-f2, h2-h, i-h2, j-i, k-j, l-k, m-l, n-m);
    }
    drop((p, s, server, client, g, links));
    prefix.remove_resources();
}
