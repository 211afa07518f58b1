use super::*;
use crate::faults::{LinkFault, Partition};
use crate::wire::BatchWriter;
use covey_core::{ParamVector, Point, RobotState};

/// Robots 0, 3 on host 0; 1, 4 on host 1; 2 on host 2. This bridge is host 1.
fn admission() -> Admission {
    Admission { me: 1, owners: vec![0, 1, 2, 0, 1], hosts: 3, region: Region::unit_square(), basis_len: 9 }
}

#[derive(Default)]
struct Recorder(Vec<(u32, u64)>);

impl Sink for Recorder {
    fn publish(&mut self, s: &RobotStateSample) -> Result<(), String> {
        self.0.push((s.robot_id, s.sequence));
        Ok(())
    }
}

fn state(id: u32, seq: u64) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, 9);
    s.set_state(&RobotState { position: Point::new(0.5, 0.5), estimate: ParamVector::filled(9, 0.1) });
    s.sequence = seq;
    s.step = seq;
    s
}

fn batch(host: u32, states: &[RobotStateSample]) -> Vec<u8> {
    let mut w = BatchWriter::default();
    w.begin();
    for s in states {
        w.push(s);
    }
    w.finish(host, 0, 0).to_vec()
}

fn inbound(faults: LinkFaults) -> Inbound<Recorder> {
    Inbound::new(admission(), faults, Recorder::default())
}

fn reasons(i: &mut Inbound<Recorder>) -> Vec<(String, u64)> {
    i.counters.settle_rejections();
    i.counters.samples_rejected.iter().map(|(k, v)| (k.clone(), *v)).collect()
}

#[test]
fn states_of_the_senders_own_robots_are_mirrored_in_order() {
    let mut i = inbound(LinkFaults::default());
    i.receive("covey/state/0", &batch(0, &[state(0, 1), state(3, 1)]), 10);
    i.receive("covey/state/2", &batch(2, &[state(2, 5)]), 20);
    assert_eq!(i.sink.0, vec![(0, 1), (3, 1), (2, 5)]);
    assert_eq!((i.links[0].delivered, i.links[2].delivered, i.links[0].batches), (2, 1, 1));
    assert_eq!(i.counters.rejected_total(), 0);
}

#[test]
fn a_host_speaking_for_a_robot_it_does_not_own_is_refused_and_counted() {
    let mut i = inbound(LinkFaults::default());
    // Host 2 claims robot 0 (host 0's) and robot 4 (this host's own); its own robot 2 passes.
    i.receive("covey/state/2", &batch(2, &[state(0, 1), state(4, 1), state(2, 1)]), 10);
    assert_eq!(i.sink.0, vec![(2, 1)]);
    assert_eq!(i.links[2].refused, 2);
    assert_eq!(reasons(&mut i), vec![("a host spoke for a robot the plan does not give it".into(), 2)]);
}

#[test]
fn a_header_that_disagrees_with_its_key_or_an_echo_or_a_stranger_is_refused() {
    let mut i = inbound(LinkFaults::default());
    i.receive("covey/state/2", &batch(0, &[state(0, 1)]), 10);
    i.receive("covey/state/1", &batch(1, &[state(1, 1)]), 10);
    i.receive("covey/state/7", &batch(7, &[state(1, 1)]), 10);
    i.receive("covey/other", &batch(0, &[state(0, 1)]), 10);
    i.receive("covey/state/0", b"CVYB but short", 10);
    assert!(i.sink.0.is_empty());
    let got = reasons(&mut i);
    for why in [
        "the batch's header names another host than its key expression",
        "the batch comes from this host itself",
        "the batch comes from a host that is not in the plan",
        "the batch arrived on a key expression that is not a host's state key",
        "the message is shorter than a batch header",
    ] {
        assert!(got.iter().any(|(r, n)| r == why && *n == 1), "{why} missing from {got:?}");
    }
}

#[test]
fn every_state_passes_the_receivers_checks() {
    let mut i = inbound(LinkFaults::default());
    let mut outside = state(0, 1);
    outside.position = [1.5, 0.5];
    let mut nan = state(3, 1);
    nan.estimate[4] = f64::NAN;
    let mut short = state(0, 2);
    short.basis_len = 8;
    i.receive("covey/state/0", &batch(0, &[outside, nan, short, state(3, 2)]), 10);
    assert_eq!(i.sink.0, vec![(3, 2)]);
    let got = reasons(&mut i);
    assert_eq!(got.len(), 3, "{got:?}");
    assert!(got.iter().any(|(r, _)| r == &Rejection::OutsideRegion.to_string()));
    assert!(got.iter().any(|(r, _)| r == &Rejection::NonFinite.to_string()));
    assert!(got.iter().any(|(r, _)| r == &Rejection::WrongBasisLength.to_string()));
}

#[test]
fn gaps_are_lost_and_older_states_are_superseded() {
    let mut i = inbound(LinkFaults::default());
    i.receive("covey/state/0", &batch(0, &[state(0, 1)]), 10);
    i.receive("covey/state/0", &batch(0, &[state(0, 4)]), 20);
    i.receive("covey/state/0", &batch(0, &[state(0, 3), state(0, 4)]), 30);
    assert_eq!(i.sink.0, vec![(0, 1), (0, 4)]);
    // 2 and 3 were missing when 4 came; 3 came after all (superseded, not lost).
    let l = &i.links[0];
    assert_eq!((l.lost, l.recovered, l.superseded), (1, 1, 2));
    assert_eq!((l.gaps.count, l.gaps.first[0].robot, l.gaps.first[0].missed), (1, 0, 2));
    assert_eq!(i.counters.samples_missed, 1);
}

fn batch_at(host: u32, tick: u64, states: &[RobotStateSample]) -> Vec<u8> {
    let mut w = BatchWriter::default();
    w.begin();
    for s in states {
        w.push(s);
    }
    w.finish(host, tick, 0).to_vec()
}

#[test]
fn a_batch_that_never_came_is_told_from_a_state_never_sent() {
    let mut i = inbound(LinkFaults::default());
    i.start_ns = 5;
    i.receive("covey/state/0", &batch_at(0, 0, &[state(0, 1), state(3, 1)]), 10);
    // Tick 1 never came: both robots' state 2 with it.
    i.receive("covey/state/0", &batch_at(0, 2, &[state(0, 3), state(3, 3)]), 20);
    // Tick 3 came, but robot 0's state 4 was never in a batch (the sender's pickup missed it).
    i.receive("covey/state/0", &batch_at(0, 3, &[state(0, 5), state(3, 4)]), 30);
    let l = &mut i.links[0];
    l.settle(5);
    assert_eq!((l.lost, l.batches_missed, l.gaps.count), (3, 1, 3), "{l:?}");
    let seen: Vec<(u32, u64, u64, u64)> =
        l.gaps.first.iter().map(|g| (g.robot, g.missed, g.tick, g.batches_missed)).collect();
    assert_eq!(seen, vec![(0, 1, 2, 1), (3, 1, 2, 1), (0, 1, 3, 0)]);
    assert!(l.gaps.first[0].at_s > 0.0 && l.gaps.first[0].unix_ms > 0);
}

#[test]
fn a_state_a_partition_dropped_is_not_counted_again_as_a_gap() {
    let faults =
        LinkFaults { partitions: vec![Partition { host: 2, from_s: 1.0, for_s: 1.0 }], ..Default::default() };
    let mut i = inbound(faults);
    i.receive("covey/state/2", &batch(2, &[state(2, 1)]), 500_000_000);
    i.receive("covey/state/2", &batch(2, &[state(2, 2)]), 1_500_000_000);
    i.receive("covey/state/2", &batch(2, &[state(2, 3)]), 2_500_000_000);
    let l = &i.links[2];
    assert_eq!((l.delivered, l.dropped_partition, l.lost), (2, 1, 0), "{l:?}");
}

#[test]
fn delayed_states_wait_for_their_time_and_a_partition_drops_everything() {
    let faults = LinkFaults {
        seed: Some(1),
        links: vec![LinkFault { from: Some(0), delay_ms: 2.0, ..Default::default() }],
        partitions: vec![Partition { host: 2, from_s: 1.0, for_s: 1.0 }],
    };
    let mut i = inbound(faults);
    i.receive("covey/state/0", &batch(0, &[state(0, 1)]), 1_000);
    i.receive("covey/state/2", &batch(2, &[state(2, 1)]), 1_000);
    assert_eq!(i.sink.0, vec![(2, 1)], "host 2's link has no delay");
    assert_eq!(i.next_due(), Some(2_001_000));
    assert_eq!(i.release(2_000_999), 0);
    assert_eq!(i.release(2_001_000), 1);
    assert_eq!(i.sink.0, vec![(2, 1), (0, 1)]);
    i.receive("covey/state/2", &batch(2, &[state(2, 2)]), 1_500_000_000);
    assert_eq!(i.links[2].dropped_partition, 1);
    i.receive("covey/state/2", &batch(2, &[state(2, 3)]), 2_000_000_000);
    assert_eq!(i.sink.0.last(), Some(&(2, 3)), "healed at the window's end");
}

#[test]
fn loss_duplication_and_reordering_are_counted_on_their_link() {
    let fault = LinkFault { loss: 0.2, duplicate: 0.2, reorder: 0.2, delay_ms: 1.0, ..Default::default() };
    let mut i = inbound(LinkFaults { seed: Some(9), links: vec![fault], partitions: vec![] });
    for k in 0..2000u64 {
        i.receive("covey/state/0", &batch(0, &[state(0, k)]), k * 10_000_000);
        i.release(k * 10_000_000);
    }
    i.release(u64::MAX);
    let l = &i.links[0];
    assert!(l.dropped_fault > 300 && l.dropped_fault < 500, "{l:?}");
    assert!(l.duplicated > 250 && l.reordered > 200, "{l:?}");
    assert!(l.superseded >= l.duplicated, "a copy never overtakes its state's successor: {l:?}");
    assert_eq!(
        l.delivered + l.superseded + l.dropped_fault,
        2000 + l.duplicated - u64::from(l.held.is_some())
    );
    assert!(i.sink.0.windows(2).all(|w| w[0].1 < w[1].1), "never an older state after a newer one");
}

#[test]
fn a_state_older_than_a_period_is_late_and_what_still_waits_is_pending() {
    let faults = LinkFaults {
        seed: Some(1),
        links: vec![LinkFault { from: Some(2), delay_ms: 2.0, ..Default::default() }],
        partitions: vec![],
    };
    let mut i = inbound(faults);
    i.period_ns = 20_000_000;
    let now = crate::now_ns();
    let mut fresh = state(0, 1);
    fresh.publish_time_ns = now;
    let mut old = state(3, 1);
    old.publish_time_ns = now.saturating_sub(50_000_000);
    i.receive("covey/state/0", &batch(0, &[fresh, old]), now);
    assert_eq!((i.links[0].delivered, i.links[0].late), (2, 1), "{:?}", i.links[0]);
    i.receive("covey/state/2", &batch(2, &[state(2, 1)]), now);
    i.settle();
    assert_eq!((i.links[2].delivered, i.links[2].pending), (0, 1), "the delayed state still waits");
    assert_eq!(i.links[0].pending, 0);
    assert!(i.links[0].age.max_ns >= 50_000_000, "{:?}", i.links[0].age);
}

#[test]
fn in_lockstep_a_missed_state_one_step_older_is_still_mirrored_once() {
    // Host 0's batch of step 4 was missed; its step 5 came, then a resend of steps 4 and 5.
    let resend = batch(0, &[state(0, 4), state(0, 5)]);
    let mut lockstep = inbound(LinkFaults::default());
    lockstep.backfill = true;
    lockstep.receive("covey/state/0", &batch(0, &[state(0, 5)]), 10);
    lockstep.receive("covey/state/0", &resend, 20);
    lockstep.receive("covey/state/0", &resend, 30);
    lockstep.receive("covey/state/0", &batch(0, &[state(0, 3)]), 40);
    assert_eq!(lockstep.sink.0, vec![(0, 5), (0, 4)], "step 4 once; step 3 is two steps old");
    assert_eq!((lockstep.links[0].delivered, lockstep.links[0].superseded), (2, 4));
    assert_eq!((lockstep.links[0].lost, lockstep.links[0].recovered), (0, 0), "the first seen was 5");
    // A gap the resend fills is taken back off the lost.
    let mut filled = inbound(LinkFaults::default());
    filled.backfill = true;
    filled.receive("covey/state/0", &batch(0, &[state(0, 3)]), 10);
    filled.receive("covey/state/0", &batch(0, &[state(0, 5)]), 20);
    filled.receive("covey/state/0", &resend, 30);
    assert_eq!(filled.sink.0, vec![(0, 3), (0, 5), (0, 4)]);
    assert_eq!((filled.links[0].lost, filled.links[0].recovered, filled.links[0].gaps.count), (0, 1, 1));
    // Without backfill (realtime) an older state is superseded, as before.
    let mut realtime = inbound(LinkFaults::default());
    realtime.receive("covey/state/0", &batch(0, &[state(0, 5)]), 10);
    realtime.receive("covey/state/0", &resend, 20);
    assert_eq!(realtime.sink.0, vec![(0, 5)]);
}
