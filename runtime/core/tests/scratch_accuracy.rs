use covey_core::integrals::reference;
use covey_core::*;

#[test]
fn scratch() {
    let basis = GaussianBasis::paper();
    let cells: Vec<Vec<Point>> = vec![
        Region::unit_square().vertices().to_vec(),
        vec![Point::new(0.1, 0.1), Point::new(0.35, 0.12), Point::new(0.3, 0.4), Point::new(0.05, 0.3)],
        vec![Point::new(0.6, 0.6), Point::new(0.62, 0.6), Point::new(0.61, 0.63)],
        vec![Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(0.0, 1.0)],
    ];
    for cell in &cells {
        let origin = cell[0] * 0.5 + cell[1] * 0.5;
        let r1 = reference::moments(&basis, cell, origin, 4, 24);
        let r2 = reference::moments(&basis, cell, origin, 5, 24);
        let mut ex = CellMoments::zeros(9);
        Integrator::new(IntegrationMethod::Exact, &basis).integrate(&basis, cell, origin, &mut ex);
        let mut gr = CellMoments::zeros(9);
        Integrator::new(IntegrationMethod::PAPER_GRID, &basis).integrate(&basis, cell, origin, &mut gr);
        eprintln!("ref conv {:e} exact {:e} grid {:e}", r1.relative_error(&r2), ex.relative_error(&r2), gr.relative_error(&r2));
        let ig = Integrator::new(IntegrationMethod::Exact, &basis);
        let t = std::time::Instant::now();
        for _ in 0..10000 { ig.integrate(&basis, cell, origin, &mut ex); }
        eprintln!("  {:?} per cell", t.elapsed() / 10000);
    }
}
