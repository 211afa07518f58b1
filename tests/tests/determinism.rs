//! The same scenario and seed give the same bytes; another seed gives other bytes.

use covey_tests::{Covey, Scratch};

fn simulate(dir: &Scratch, sub: &str, seed: &str) -> (Vec<u8>, Vec<u8>) {
    let out = dir.join(sub);
    Covey::simulate("paper-consensus", &out).duration(2).seed(seed).succeeds(dir.path());
    (std::fs::read(out.join("trajectory.csv")).unwrap(), std::fs::read(out.join("metrics.csv")).unwrap())
}

#[test]
fn same_seed_gives_identical_bytes() {
    let dir = Scratch::new("determinism");
    let (t1, m1) = simulate(&dir, "a", "7");
    let (t2, m2) = simulate(&dir, "b", "7");
    assert!(t1 == t2, "trajectory.csv differs between two runs of the same scenario");
    assert!(m1 == m2, "metrics.csv differs between two runs of the same scenario");
    let (t3, _) = simulate(&dir, "c", "8");
    assert!(t1 != t3, "another seed gave the same trajectory");
}

#[test]
fn thread_count_does_not_change_the_result() {
    // 300 robots: above the size at which the simulator splits robots over threads.
    let dir = Scratch::new("threads");
    let mut outputs = Vec::new();
    for threads in ["1", "2", "3"] {
        let out = dir.join(threads);
        Covey::simulate("paper-consensus", &out)
            .flag("robots", 300)
            .duration(0.1)
            .flag("threads", threads)
            .succeeds(dir.path());
        outputs.push(std::fs::read(out.join("trajectory.csv")).unwrap());
    }
    assert!(outputs[0] == outputs[1] && outputs[1] == outputs[2], "results depend on the thread count");
}
