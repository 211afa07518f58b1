//! One cell's integrals: [`Integrator::integrate`] with [`IntegrationMethod::Exact`] and with the
//! paper's 7 x 7 grid ([`IntegrationMethod::PAPER_GRID`]) on cells of the paper preset (20 robots in
//! the unit square, 9 Gaussians of sigma 0.18), initial and converged.
//!
//! Two kinds of case per configuration and method: the typical interior robot's cell
//! (`.../interior`), and the mean over all 20 cells (`.../mean-of-20`; the reported time is per
//! cell). Under `cargo bench` the run first prints each method's relative error against the
//! reference integrals (level 5, order 24) for the same cells, so that accuracy sits next to time.

use covey_bench::{
    median, method_label, neighbourhoods, relative_error, typical_interior, Configuration, Neighbourhood,
    REFERENCE_LEVEL, REFERENCE_ORDER,
};
use covey_core::{CellMoments, GaussianBasis, IntegrationMethod, Integrator};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};

const METHODS: [IntegrationMethod; 2] = [IntegrationMethod::Exact, IntegrationMethod::PAPER_GRID];

/// Prints, once, each method's relative error on the interior cell and over all cells.
fn report_accuracy(
    config: Configuration,
    basis: &GaussianBasis,
    interior: &Neighbourhood,
    hoods: &[Neighbourhood],
) {
    for method in METHODS {
        let label = method_label(method);
        let on_interior = relative_error(basis, method, &interior.cell, interior.own.position);
        let errors: Vec<f64> = hoods
            .iter()
            .filter(|h| h.cell.len() >= 3)
            .map(|h| relative_error(basis, method, &h.cell, h.own.position))
            .collect();
        let worst = errors.iter().copied().fold(0.0, f64::max);
        println!(
            "accuracy: integrals/{label}/{config}: relative error vs reference (level \
             {REFERENCE_LEVEL}, order {REFERENCE_ORDER}): interior cell (robot {id}) {on_interior:.2e}; \
             over {n} cells median {med:.2e}, max {worst:.2e}",
            config = config.label(),
            id = interior.id,
            n = errors.len(),
            med = median(&errors),
        );
    }
}

fn integrals(c: &mut Criterion) {
    let mut group = c.benchmark_group("integrals");
    group.sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));

    for config in Configuration::ALL {
        let (sc, states) = config.paper();
        let basis = &sc.basis;
        let hoods = neighbourhoods(&sc.region, &states);
        let interior = typical_interior(&sc.region, &hoods);
        if covey_bench::is_bench_run() {
            report_accuracy(config, basis, interior, &hoods);
        }
        for method in METHODS {
            let integrator = Integrator::new(method, basis);
            let mut out = CellMoments::zeros(basis.len());
            let name = format!("{}/{}", method_label(method), config.label());
            group.bench_function(format!("{name}/interior"), |b| {
                b.iter(|| {
                    integrator.integrate(
                        black_box(basis),
                        black_box(&interior.cell),
                        black_box(interior.own.position),
                        &mut out,
                    );
                    black_box(&out);
                });
            });
            let cells = hoods.len() as u32;
            group.bench_function(format!("{name}/mean-of-20"), |b| {
                b.iter_custom(|iters| {
                    let start = Instant::now();
                    for _ in 0..iters {
                        for h in &hoods {
                            integrator.integrate(
                                black_box(basis),
                                black_box(&h.cell),
                                black_box(h.own.position),
                                &mut out,
                            );
                            black_box(&out);
                        }
                    }
                    start.elapsed() / cells
                });
            });
        }
    }
    group.finish();
}

criterion_group!(benches, integrals);
criterion_main!(benches);
