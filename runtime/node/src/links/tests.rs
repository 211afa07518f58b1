//! The links' slot and buffer rules, in one process.
use super::*;

#[test]
fn three_watchers_join_the_state_service_of_a_full_swarm() {
    // More robots than a state service admits neighbours: every ordinary slot can be taken.
    let robots = 4 * covey_wire::MAX_DEGREE;
    let prefix = RunPrefix::generate();
    let links = Links::open(&prefix, robots, "robot-0").unwrap();
    let _publisher = links.state_publisher(0).unwrap();
    let ordinary = 2 * covey_wire::MAX_DEGREE + STATE_DISCOVERY_SLOTS + STATE_SPARE_SLOTS;
    let mut held: Vec<StateSubscriber> = (0..ordinary).map(|_| links.state_subscriber(0).unwrap()).collect();
    assert_eq!(links.state_subscriber_count(0), ordinary);
    for watcher in ["the recorder", "covey top", "an outside tool"] {
        held.push(links.state_subscriber(0).unwrap_or_else(|e| panic!("{watcher} cannot join: {e}")));
    }
    assert_eq!(STATE_WATCHER_SLOTS, 3);
    assert!(links.state_subscriber(0).is_err(), "the service admits no more than it reserves");
    drop(held);
    drop(_publisher);
    drop(links);
    prefix.remove_resources();
    assert!(prefix.resources().is_empty());
}

#[test]
fn the_recorders_graphs_outlast_a_stall_the_robots_subscriptions_do_not() {
    let prefix = RunPrefix::generate();
    let links = Links::open(&prefix, 4, "discovery").unwrap();
    let (robots, tap) = (links.graph_publisher().unwrap(), links.graph_tap_publisher().unwrap());
    let (robot, recorder) = (links.graph_subscriber().unwrap(), links.graph_tap_subscriber().unwrap());
    // A stall of 20 graphs, then a look: the robot keeps the newest 2, the recorder all 20.
    let sent = 20u64;
    for epoch in 0..sent {
        let mut g = GraphSample::empty(4);
        g.epoch = epoch;
        for p in [&robots, &tap] {
            p.loan_uninit().unwrap().write_payload(g).send().unwrap();
        }
    }
    let drain = |s: &GraphSubscriber| {
        let mut epochs = Vec::new();
        while let Some(g) = s.receive().unwrap() {
            epochs.push(g.payload().epoch);
        }
        epochs
    };
    assert_eq!(drain(&robot), vec![sent - 2, sent - 1]);
    assert_eq!(drain(&recorder), (0..sent).collect::<Vec<_>>());
    assert!(sent as usize <= GRAPH_TAP_BUFFER);
    drop((robots, tap, robot, recorder, links));
    prefix.remove_resources();
    assert!(prefix.resources().is_empty());
}
