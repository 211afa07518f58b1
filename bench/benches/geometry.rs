//! One cell's geometry: a robot's Voronoi cell ([`CellBuilder::build`]) for the typical interior
//! robot of the 20-robot paper configuration (initial and converged), and the Delaunay graph of
//! 20, 1000 and 10,000 robots (uniform placement of the paper preset, or the 20 converged robots).

use covey_bench::{neighbourhoods, paper_scenario, typical_interior, Configuration};
use covey_core::geometry::CellBuilder;
use covey_core::{NeighbourGraph, Point};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::Duration;

fn cells(c: &mut Criterion) {
    let mut group = c.benchmark_group("geometry");
    group.sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));

    for config in Configuration::ALL {
        let (sc, states) = config.paper();
        let hoods = neighbourhoods(&sc.region, &states);
        let hood = typical_interior(&sc.region, &hoods);
        let interior = hoods.iter().filter(|h| h.is_interior(&sc.region)).count();
        println!(
            "geometry: {} configuration: robot {} ({} of 20 cells interior), {} neighbours, \
             cell of {} vertices, area {:.4}",
            config.label(),
            hood.id,
            interior,
            hood.neighbours.len(),
            hood.cell.len(),
            hood.area()
        );
        let mut builder = CellBuilder::with_capacity(32);
        group.bench_function(format!("cell/{}-interior", config.label()), |b| {
            b.iter(|| {
                let cell = builder.build(
                    black_box(&sc.region),
                    black_box(hood.id),
                    black_box(hood.own.position),
                    black_box(hood).cell_neighbours(),
                );
                cell.len()
            });
        });
        let positions: Vec<Point> = states.iter().map(|s| s.position).collect();
        group.bench_function(format!("delaunay/20-{}", config.label()), |b| {
            b.iter(|| NeighbourGraph::delaunay(black_box(&positions)).expect("triangulates"));
        });
    }

    // The graph is the serial part of a simulator step: 10,000 robots show its share there.
    group.sample_size(10);
    for robots in [1000, 10_000] {
        let large = paper_scenario(Some(robots), None);
        let positions = &large.initial_positions;
        group.bench_function(format!("delaunay/{robots}-initial"), |b| {
            b.iter(|| NeighbourGraph::delaunay(black_box(positions)).expect("triangulates"));
        });
    }
    group.finish();
}

criterion_group!(benches, cells);
criterion_main!(benches);
