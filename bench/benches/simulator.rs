//! A whole simulator step ([`Simulator::run`] on the paper-consensus preset with `--robots`
//! overrides): Delaunay graph, every robot's cell, moments and metrics, then every robot's advance.
//!
//! Each iteration builds a fresh simulator (not timed) and runs a few steps; the time from the
//! observer's call at step 0 to the end of the run covers exactly `steps` whole steps (the initial
//! evaluation of step 0 is left out), and criterion is given that time divided by `steps`: the
//! reported figure is the time of one step. `threads = 0` is one worker per available core (the
//! simulator parallelises only from 256 robots up).
//!
//! The measurement times are kept short so that the whole suite fits in a few minutes; for
//! 10,000 robots criterion then warns that it cannot complete 10 samples in the target time and
//! takes one run per sample (10 runs), which is what is wanted.

use covey_bench::paper_scenario;
use covey_runtime::simulate::Simulator;
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode};
use std::time::{Duration, Instant};

/// (robots, worker threads, steps per run, warm-up, measurement time).
const CASES: [(usize, usize, u64, u64, u64); 7] = [
    (20, 1, 50, 500, 2000),
    (20, 0, 50, 500, 2000),
    (100, 0, 20, 500, 2000),
    (1000, 0, 5, 300, 1500),
    (1000, 1, 5, 300, 1500),
    (10_000, 0, 3, 100, 500),
    (10_000, 1, 3, 100, 500),
];

fn simulator(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulator");
    group.sample_size(10).sampling_mode(SamplingMode::Flat);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("simulator: threads = 0 means {cores} workers on this machine");

    for (robots, threads, steps, warm_up_ms, measure_ms) in CASES {
        let sc = paper_scenario(Some(robots), Some(steps as f64 * 0.01));
        assert_eq!(sc.steps, steps, "duration override gives {steps} steps");
        assert_eq!(sc.robots(), robots);
        group
            .warm_up_time(Duration::from_millis(warm_up_ms))
            .measurement_time(Duration::from_millis(measure_ms));
        let id = format!("step/n{robots}-threads{threads}");
        group.bench_function(id, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let mut sim = Simulator::new(&sc, threads);
                    let mut start = None;
                    sim.run(|snap| {
                        if snap.step == 0 {
                            start = Some(Instant::now());
                        }
                    })
                    .expect("the paper preset runs");
                    total += start.expect("step 0 was observed").elapsed();
                }
                total / steps as u32
            });
        });
    }
    group.finish();
}

criterion_group!(benches, simulator);
criterion_main!(benches);
