//! The barrier page's counts, marks and futexes, between handles of one page (as processes
//! hold them) and threads.

use super::*;

fn scratch(name: &str) -> PathBuf {
    let p = Barrier::path(&format!("cvytest{}x{name}_", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

#[test]
fn only_the_announcement_that_completes_a_step_is_the_last_and_steps_do_not_mix() {
    let path = scratch("count");
    let discovery = Barrier::open(&path).unwrap();
    let robot = Barrier::open(&path).unwrap();
    // A zeroed page expects nobody: no announcement is the last until discovery says how
    // many, and one that came before counts once it does.
    assert!(!robot.arrive(0));
    discovery.expect(0, 3);
    assert_eq!([robot.arrive(0), robot.arrive(0)], [false, true]);
    // One robot died: step 1 expects two. A late announcement of step 0 counts in step 0's slot.
    discovery.expect(1, 2);
    assert!(!robot.arrive(1));
    assert!(!robot.arrive(0), "a fourth announcement of step 0 is not the last of anything");
    assert!(robot.arrive(1));
    // Slots repeat every four steps, each reset by discovery.
    discovery.expect(4, 1);
    assert!(robot.arrive(4));
    drop((discovery, robot));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_oracle_marks_what_it_was_asked_and_discovery_sees_it() {
    let path = scratch("oracle");
    let b = Barrier::open(&path).unwrap();
    assert_eq!(b.asked(), 0);
    assert!(!b.answered(0));
    assert!(b.ask(0));
    assert!(!b.ask(0), "asked twice (the last robot, then discovery after a death)");
    let asked = b.asked();
    assert!(b.ask(1));
    b.mark_answered(asked);
    assert!(b.answered(0) && !b.answered(1), "step 1 was asked after the oracle took the requests");
    b.mark_answered(b.asked());
    assert!(b.answered(1));
    drop(b);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn an_ask_wakes_the_sleeping_oracle_and_a_mark_wakes_discovery_waiting_for_it() {
    let path = scratch("asks");
    let (robot, oracle, discovery) =
        (Barrier::open(&path).unwrap(), Barrier::open(&path).unwrap(), Barrier::open(&path).unwrap());
    // Asked between the look and the sleep: neither sleep waits its limit.
    let (asks, answers) = (oracle.ask_signal(), discovery.answer_signal());
    assert!(robot.ask(0));
    oracle.mark_answered(oracle.asked());
    assert!(oracle.sleep_unless_asked(asks, Duration::from_secs(30)), "the oracle missed an ask");
    assert!(discovery.sleep_unless_answered(answers, Duration::from_secs(30)), "discovery missed a mark");
    // Nothing asked or marked since: the sleeps last their limits.
    assert!(!oracle.sleep_unless_asked(oracle.ask_signal(), Duration::from_millis(1)));
    assert!(!discovery.sleep_unless_answered(discovery.answer_signal(), Duration::from_millis(1)));
    // Sleepers are woken by the ask and the mark, not by their limits.
    let (asks, answers) = (oracle.ask_signal(), discovery.answer_signal());
    std::thread::scope(|s| {
        let o = s.spawn(|| {
            let woken = oracle.sleep_unless_asked(asks, Duration::from_secs(30));
            let asked = oracle.asked();
            oracle.mark_answered(asked);
            (woken, asked)
        });
        let d = s.spawn(|| discovery.sleep_unless_answered(answers, Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        assert!(!robot.ask(0), "step 0 was asked already: no wake-up");
        assert!(robot.ask(1));
        assert_eq!(o.join().unwrap(), (true, 2), "the ask woke the oracle, which took step 1");
        assert!(d.join().unwrap(), "the mark woke discovery");
        assert!(discovery.answered(1));
    });
    drop((robot, oracle, discovery));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_nudge_wakes_the_robot_nudged_and_not_the_others() {
    let path = scratch("nudge");
    let (a, b) = (Barrier::open(&path).unwrap(), Barrier::open(&path).unwrap());
    // Nothing signalled: the sleep lasts its limit.
    assert!(!a.sleep_unless_signalled_as(3, a.graph_signal(), Duration::from_millis(1)));
    let seen = a.graph_signal();
    std::thread::scope(|s| {
        let three = s.spawn(|| a.sleep_unless_signalled_as(3, seen, Duration::from_secs(30)));
        let four = s.spawn(|| a.sleep_unless_signalled_as(4, seen, Duration::from_millis(300)));
        // A nudge before the sleep is lost (it changes no word): nudge until it is taken.
        while !three.is_finished() {
            b.nudge(3);
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(three.join().unwrap(), "robot 3 was not woken by its nudge");
        assert!(!four.join().unwrap(), "robot 4 was woken by robot 3's nudge");
        // A graph wakes every robot, whatever its bit.
        let graph = s.spawn(|| a.sleep_unless_signalled_as(4, seen, Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        b.signal_graph();
        assert!(graph.join().unwrap(), "a graph did not wake robot 4");
    });
    drop((a, b));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn graphs_wait_for_an_attached_recorder_only() {
    let path = scratch("recorder");
    let b = Barrier::open(&path).unwrap();
    assert!(b.recorder_ready_for(5), "no recorder: nothing waits");
    b.attach_recorder();
    assert!(b.recorder_ready_for(0), "the first graph has nothing before it");
    assert!(!b.recorder_ready_for(1));
    b.recorded(0);
    assert!(b.recorder_ready_for(1) && !b.recorder_ready_for(2));
    b.recorded(3);
    b.recorded(1);
    assert!(b.recorder_ready_for(4), "a late report does not move the mark back");
    drop(b);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_signalled_graph_wakes_a_sleeper_and_one_signalled_before_the_sleep_is_not_missed() {
    let path = scratch("futex");
    let discovery = Barrier::open(&path).unwrap();
    let robot = Barrier::open(&path).unwrap();
    // Signalled between the look and the sleep: the sleep returns at once.
    let seen = robot.graph_signal();
    discovery.signal_graph();
    assert!(
        robot.sleep_unless_signalled(seen, Duration::from_secs(30)),
        "the sleep missed a signal before it"
    );
    // Nothing signalled: the sleep lasts its limit.
    assert!(!robot.sleep_unless_signalled(robot.graph_signal(), Duration::from_millis(1)));
    // A sleeper is woken by the signal, not by its limit.
    let seen = robot.graph_signal();
    std::thread::scope(|s| {
        let sleeper = s.spawn(|| robot.sleep_unless_signalled(seen, Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        discovery.signal_graph();
        assert!(sleeper.join().unwrap(), "the sleeper was not woken by the signal");
    });
    drop((discovery, robot));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_announcement_that_leaves_one_to_come_prompts_discovery_and_the_counts_say_who_is_left() {
    let path = scratch("near");
    let (robot, discovery) = (Barrier::open(&path).unwrap(), Barrier::open(&path).unwrap());
    // No expectation yet: nobody knows how many are left.
    assert_eq!(robot.arrive_leaving(0), None);
    assert_eq!(discovery.left(0), None);
    discovery.expect(0, 3);
    assert_eq!(discovery.left(0), Some(2), "the early announcement counts");
    assert_eq!(robot.arrive_leaving(0), Some(1));
    assert_eq!(discovery.left(0), Some(1));
    assert_eq!(robot.arrive_leaving(0), Some(0));
    assert_eq!(robot.arrive_leaving(0), None, "one more than expected is nobody's last");
    discovery.expect(1, 2);
    assert_eq!(discovery.left(1), Some(2), "step 1's slot holds nothing of step 0");
    // An ask before the sleep is not missed (it changes the word); nothing since: the sleeps
    // last their limits, and a prompt wakes only the sleep that asks for prompts.
    let seen = discovery.near_signal();
    assert!(robot.ask(0));
    assert!(discovery.sleep_unless_near(seen, Duration::from_secs(30)), "the sleep missed an ask");
    assert!(!discovery.sleep_unless_near(discovery.near_signal(), Duration::from_millis(1)));
    assert!(!discovery.sleep_unless_prompted(discovery.near_signal(), Duration::from_millis(1)));
    let seen = discovery.near_signal();
    std::thread::scope(|s| {
        let asked_only = s.spawn(|| discovery.sleep_unless_near(seen, Duration::from_millis(300)));
        std::thread::sleep(Duration::from_millis(20));
        robot.prompt_discovery();
        assert!(!asked_only.join().unwrap(), "a prompt woke a sleep for the ask only");
    });
    for (prompts, wake) in
        [(true, Barrier::prompt_discovery as fn(&Barrier)), (false, |b: &Barrier| assert!(b.ask(1)))]
    {
        let seen = discovery.near_signal();
        std::thread::scope(|s| {
            let sleeper = s.spawn(|| {
                if prompts {
                    discovery.sleep_unless_prompted(seen, Duration::from_secs(30))
                } else {
                    discovery.sleep_unless_near(seen, Duration::from_secs(30))
                }
            });
            // A prompt before the sleep is lost (it changes no word while nobody waits for
            // one): prompt until it is taken.
            while !sleeper.is_finished() {
                std::thread::sleep(Duration::from_millis(20));
                if prompts || seen == discovery.near_signal() {
                    wake(&robot);
                }
            }
            assert!(sleeper.join().unwrap(), "discovery was not woken");
        });
    }
    drop((robot, discovery));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_oracle_lingers_until_the_graph_or_a_new_ask_or_its_limit() {
    let path = scratch("linger");
    let (oracle, discovery) = (Barrier::open(&path).unwrap(), Barrier::open(&path).unwrap());
    assert!(discovery.ask(0));
    let started = std::time::Instant::now();
    assert!(!oracle.linger_until_graph(Duration::from_millis(2)), "nothing came");
    assert!(started.elapsed() >= Duration::from_millis(2), "it lingers its limit");
    discovery.signal_graph();
    assert!(oracle.linger_until_graph(Duration::from_secs(30)), "graph 0 came before");
    assert!(discovery.ask(1));
    std::thread::scope(|s| {
        let o = s.spawn(|| oracle.linger_until_graph(Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        discovery.signal_graph();
        assert!(o.join().unwrap(), "graph 1 did not end the linger");
        assert!(discovery.ask(2));
        let o = s.spawn(|| oracle.linger_until_graph(Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        assert!(discovery.ask(3));
        assert!(o.join().unwrap(), "the next ask did not end the linger");
    });
    drop((oracle, discovery));
    std::fs::remove_file(&path).unwrap();
}
