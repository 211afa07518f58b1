//! One robot's controller step for the paper preset: [`Controller::evaluate`] (cell and moments)
//! followed by [`Controller::advance`] (control input, integrators, implicit adaptation, projection),
//! for the typical interior robot of the initial and the converged 20-robot configuration, and the
//! two halves on their own.
//!
//! The measurement phi(p) is computed once outside the timed loop (in the runtime it comes from the
//! sensor oracle). In the whole steps the robot's integrators keep accumulating across iterations;
//! `advance` alone starts every iteration from the robot's own integrators at that configuration
//! (the swarm's real next step, warm start included). `advance` is timed
//! with the projected step (the box-constrained solve: one Cholesky pass when no entry binds, a
//! few when some do) and beside it with the old clamp (one Cholesky pass always), at the initial
//! state (every estimate at a_min: entries bind) and the converged one.

use covey_bench::{controller, method_label, neighbourhoods, typical_interior, Configuration};
use covey_core::{Adaptation, Controller, IntegrationMethod, Projection};
use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use std::time::Duration;

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller");
    group.sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));

    for config in Configuration::ALL {
        let (sc, states, integrators) = config.paper_with_integrators();
        let hoods = neighbourhoods(&sc.region, &states);
        let hood = typical_interior(&sc.region, &hoods);
        let phi = sc.basis.phi(hood.own.position, &sc.truth);
        let t = 0.0;
        let methods = match config {
            Configuration::Converged => {
                vec![IntegrationMethod::Exact, IntegrationMethod::PAPER_GRID]
            }
            Configuration::Initial => vec![IntegrationMethod::Exact],
        };
        for method in methods {
            let mut ctl = controller(&sc, method);
            let mut adaptation = Adaptation::new(sc.basis.len());
            let id = format!("step/{}/{}-interior", method_label(method), config.label());
            group.bench_function(id, |b| {
                b.iter(|| {
                    let eval = ctl
                        .evaluate(hood.id, black_box(&hood.own), black_box(&hood.neighbours))
                        .expect("inside Q");
                    ctl.advance(
                        hood.id,
                        t,
                        &hood.own,
                        &eval,
                        &mut adaptation,
                        &hood.neighbours,
                        black_box(phi),
                    )
                    .expect("the step is regular")
                });
            });
        }
        let mut ctl = controller(&sc, IntegrationMethod::Exact);
        if config == Configuration::Converged {
            group.bench_function("evaluate/exact/converged-interior", |b| {
                b.iter(|| {
                    ctl.evaluate(hood.id, black_box(&hood.own), black_box(&hood.neighbours))
                        .expect("inside Q")
                });
            });
        }
        let eval = ctl.evaluate(hood.id, &hood.own, &hood.neighbours).expect("inside Q");
        // The robot's own integrators at this configuration, fresh for every timed step (the copy
        // is set-up, not timed), so that each step is the swarm's real next step: at the converged
        // configuration its estimate's bound entries are those of the step, as in a running swarm.
        let integrators = integrators[hood.id as usize].clone();
        for (projection, suffix) in [(Projection::BoxConstrained, ""), (Projection::Clamp, "-clamp")] {
            let mut params = sc.params;
            params.projection = projection;
            let ctl = Controller::new(sc.region.clone(), sc.basis.clone(), params, IntegrationMethod::Exact)
                .expect("valid parameters");
            group.bench_function(format!("advance/{}-interior{suffix}", config.label()), |b| {
                b.iter_batched_ref(
                    || integrators.clone(),
                    |adaptation| {
                        ctl.advance(
                            hood.id,
                            t,
                            black_box(&hood.own),
                            black_box(&eval),
                            adaptation,
                            black_box(&hood.neighbours),
                            black_box(phi),
                        )
                        .expect("the step is regular")
                    },
                    BatchSize::SmallInput,
                );
            });
        }
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
