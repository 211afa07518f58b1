//! Input validation (requirement 8, error side): Region::new, GaussianBasis::new and
//! ControllerParams::validate reject bad input with the right error, and accept what they promise
//! to accept.

mod common;

use common::{random_region, Rng};
use covey_core::geometry::polygon;
use covey_core::{
    BasisError, Controller, ControllerParams, Gaussian, GaussianBasis, IntegrationMethod, Law, ParamVector,
    ParamsError, Point, Region, RegionError, Weighting, MAX_BASIS,
};
use proptest::prelude::*;

fn pts(v: &[(f64, f64)]) -> Vec<Point> {
    v.iter().map(|&(x, y)| Point::new(x, y)).collect()
}

fn reversed(v: &[Point]) -> Vec<Point> {
    v.iter().rev().copied().collect()
}

#[test]
fn region_rejects_too_few_vertices() {
    assert_eq!(Region::new(&[]), Err(RegionError::TooFewVertices { count: 0 }));
    assert_eq!(Region::new(&pts(&[(0.0, 0.0), (1.0, 0.0)])), Err(RegionError::TooFewVertices { count: 2 }));
}

#[test]
fn region_rejects_non_finite_vertices() {
    let v = pts(&[(0.0, 0.0), (1.0, 0.0), (f64::NAN, 1.0), (0.0, 1.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::NonFinite { index: 2 }));
    let v = pts(&[(0.0, f64::INFINITY), (1.0, 0.0), (1.0, 1.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::NonFinite { index: 0 }));
}

#[test]
fn region_rejects_repeated_vertices() {
    let v = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::RepeatedVertex { index: 2 }));
    // The last vertex repeating the first (a closed ring) repeats across the wrap.
    let v = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::RepeatedVertex { index: 0 }));
    // All vertices equal.
    let v = pts(&[(2.0, 2.0), (2.0, 2.0), (2.0, 2.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::Degenerate));
}

#[test]
fn region_rejects_collinear_vertices() {
    let v = pts(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::Degenerate));
    let v = pts(&[(0.0, 0.0), (1.0, 1.0), (3.0, 3.0), (2.0, 2.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::Degenerate));
}

#[test]
fn region_rejects_a_reflex_vertex_in_either_orientation() {
    // A square with a notch at (1, 1) (index 3 counter-clockwise).
    let ccw = pts(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (1.0, 1.0), (0.0, 2.0)]);
    assert_eq!(Region::new(&ccw), Err(RegionError::NotConvex { index: 3 }));
    let cw = reversed(&ccw);
    assert_eq!(Region::new(&cw), Err(RegionError::NotConvex { index: 1 }));
    // A barely reflex corner is still reflex.
    let v = pts(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (1.0, 2.0 - 1e-6), (0.0, 2.0)]);
    assert_eq!(Region::new(&v), Err(RegionError::NotConvex { index: 3 }));
}

#[test]
fn region_rejects_a_pentagram() {
    // The vertices of a regular pentagon visited in the order 0, 2, 4, 1, 3: every corner turns
    // left, but the outline winds twice.
    let star: Vec<Point> = [0usize, 2, 4, 1, 3]
        .iter()
        .map(|&k| {
            let t = std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::TAU / 5.0;
            Point::new(t.cos(), t.sin())
        })
        .collect();
    assert_eq!(Region::new(&star), Err(RegionError::SelfIntersecting));
    assert_eq!(Region::new(&reversed(&star)), Err(RegionError::SelfIntersecting));
}

#[test]
fn region_accepts_clockwise_input_and_drops_collinear_vertices() {
    let square = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
    let cw = Region::new(&reversed(&square)).unwrap();
    assert!(polygon::twice_signed_area(cw.vertices()) > 0.0);
    assert_eq!(cw.area(), 1.0);
    let mut stored = cw.vertices().to_vec();
    stored.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    assert_eq!(stored, pts(&[(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]));

    // Mid-edge points (and several on one edge) are dropped, in both orientations.
    let with_mid =
        pts(&[(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.25), (1.0, 0.75), (1.0, 1.0), (0.0, 1.0)]);
    for v in [with_mid.clone(), reversed(&with_mid)] {
        let r = Region::new(&v).unwrap();
        assert_eq!(r.vertices().len(), 4, "{:?}", r.vertices());
        assert_eq!(r.area(), 1.0);
        assert!(same_cycle(r.vertices(), Region::unit_square().vertices()), "{:?}", r.vertices());
    }
    assert_eq!(Region::unit_square().diameter(), 2f64.sqrt());
}

/// Whether two vertex lists are the same cycle (a region has no distinguished first vertex).
fn same_cycle(a: &[Point], b: &[Point]) -> bool {
    a.len() == b.len() && (0..a.len()).any(|s| (0..a.len()).all(|k| a[(k + s) % a.len()] == b[k]))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Random convex polygons in either orientation are accepted and stored counter-clockwise
    /// with the same area and vertex set (hull vertices are strictly convex here); the same
    /// polygon given the other way round gives the same region up to the starting vertex.
    #[test]
    fn random_convex_polygons_are_accepted(seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let case = random_region(&mut rng);
        let r = &case.region;
        prop_assert!(polygon::twice_signed_area(r.vertices()) > 0.0);
        let input_area = polygon::twice_signed_area(&case.input).abs() / 2.0;
        prop_assert!((r.area() - input_area).abs() <= 1e-13 * input_area);
        for v in r.vertices() {
            prop_assert!(case.input.contains(v));
        }
        let other = Region::new(&reversed(&case.input)).unwrap();
        prop_assert!(same_cycle(other.vertices(), r.vertices()));
        prop_assert_eq!(case.clockwise, polygon::twice_signed_area(&case.input) < 0.0);
    }
}

#[test]
fn basis_rejects_bad_gaussians() {
    let g = Gaussian { centre: Point::new(0.5, 0.5), sigma: 0.2 };
    assert_eq!(GaussianBasis::new(&[]), Err(BasisError::Empty));
    assert_eq!(GaussianBasis::new(&vec![g; MAX_BASIS]).map(|b| b.len()), Ok(MAX_BASIS));
    assert_eq!(
        GaussianBasis::new(&vec![g; MAX_BASIS + 1]),
        Err(BasisError::TooMany { count: MAX_BASIS + 1, max: MAX_BASIS })
    );
    for (index, sigma) in [(0usize, 0.0), (1, -0.1), (2, f64::INFINITY)] {
        let mut gs = vec![g; 3];
        gs[index].sigma = sigma;
        assert_eq!(GaussianBasis::new(&gs), Err(BasisError::BadSigma { index, sigma }));
    }
    let mut gs = vec![g; 2];
    gs[1].sigma = f64::NAN;
    assert!(
        matches!(GaussianBasis::new(&gs), Err(BasisError::BadSigma { index: 1, sigma }) if sigma.is_nan())
    );
    let mut gs = vec![g; 2];
    gs[1].centre = Point::new(f64::NAN, 0.0);
    assert_eq!(GaussianBasis::new(&gs), Err(BasisError::NonFiniteCentre { index: 1 }));
    gs[1].centre = Point::new(0.0, f64::NEG_INFINITY);
    assert_eq!(GaussianBasis::new(&gs), Err(BasisError::NonFiniteCentre { index: 1 }));
}

#[test]
fn the_paper_basis_is_the_printed_one() {
    let b = GaussianBasis::paper();
    assert_eq!(b.len(), 9);
    assert_eq!(b.min_sigma(), 0.18);
    assert_eq!(b.gaussians()[0].centre, Point::new(1.0 / 6.0, 1.0 / 6.0));
    assert_eq!(b.gaussians()[4].centre, Point::new(0.5, 0.5));
    assert_eq!(b.gaussians()[8].centre, Point::new(5.0 / 6.0, 5.0 / 6.0));
    // Normalised as printed: the peak is 1 / (sigma sqrt(2 pi)).
    let peak = b.gaussians()[4].eval(Point::new(0.5, 0.5));
    assert!((peak - 1.0 / (0.18 * (2.0 * std::f64::consts::PI).sqrt())).abs() < 1e-15);
    let k = b.eval(Point::new(0.5, 0.5));
    assert_eq!(k.as_slice()[4], peak);
    let phi = b.phi(Point::new(0.2, 0.9), &common::paper_truth());
    let by_hand: f64 = b
        .gaussians()
        .iter()
        .zip(common::paper_truth().as_slice())
        .map(|(g, a)| a * g.eval(Point::new(0.2, 0.9)))
        .sum();
    assert!((phi - by_hand).abs() <= 1e-14 * by_hand);
}

#[test]
fn params_validation() {
    let m = 9;
    let ok = ControllerParams::paper_consensus(m);
    assert_eq!(ok.validate(m), Ok(()));
    assert_eq!(ControllerParams::paper_basic(m).validate(m), Ok(()));
    assert_eq!(ControllerParams::paper_basic(m).gains.gamma, 1000.0);
    assert_eq!(ControllerParams::paper_basic(m).gains.law, Law::Basic);

    let mut p = ok;
    p.gains.k = -3.0;
    assert_eq!(p.validate(m), Err(ParamsError::NotPositive { name: "k", value: -3.0 }));
    let mut p = ok;
    p.dt = 0.0;
    assert_eq!(p.validate(m), Err(ParamsError::NotPositive { name: "dt", value: 0.0 }));
    let mut p = ok;
    p.gains.gamma = f64::INFINITY;
    assert_eq!(p.validate(m), Err(ParamsError::NotPositive { name: "gamma", value: f64::INFINITY }));
    let mut p = ok;
    p.gains.a_min = 0.0;
    assert_eq!(p.validate(m), Err(ParamsError::NotPositive { name: "a_min", value: 0.0 }));
    let mut p = ok;
    p.gains.law = Law::Consensus { zeta: 0.0 };
    assert_eq!(p.validate(m), Err(ParamsError::NotPositive { name: "zeta", value: 0.0 }));
    // zeta is irrelevant to the basic law.
    let mut p = ok;
    p.gains.law = Law::Basic;
    assert_eq!(p.validate(m), Ok(()));

    // k dt > 1 could overshoot the centroid; exactly 1 is allowed.
    let mut p = ok;
    p.dt = 0.5;
    assert_eq!(p.validate(m), Err(ParamsError::StepTooLong { k_dt: 1.5 }));
    p.gains.k = 2.0;
    assert_eq!(p.validate(m), Ok(()));

    assert_eq!(ok.validate(8), Err(ParamsError::GainDimension { expected: 8, got: 9 }));
    let mut p = ok;
    p.gains.adaptation_gain.as_mut_slice()[4] = 0.0;
    assert_eq!(p.validate(m), Err(ParamsError::GainEntry { index: 4, value: 0.0 }));

    let mut p = ok;
    p.weighting = Weighting::Forgetting { rate: -1.0 };
    assert_eq!(p.validate(m), Err(ParamsError::Negative { name: "the forgetting rate", value: -1.0 }));
    p.weighting = Weighting::SquareWave { until: 0.0 };
    assert_eq!(p.validate(m), Ok(()));

    // Controller::new validates against its basis.
    let basis = GaussianBasis::paper();
    let wrong = ControllerParams::paper_consensus(4);
    let r = Controller::new(Region::unit_square(), basis.clone(), wrong, IntegrationMethod::Exact);
    assert_eq!(r.err(), Some(ParamsError::GainDimension { expected: 9, got: 4 }));
    let mut gain = ParamVector::filled(9, 2.0);
    gain.as_mut_slice()[0] = 0.5;
    let mut p = ok;
    p.gains.adaptation_gain = gain;
    assert!(Controller::new(Region::unit_square(), basis, p, IntegrationMethod::Exact).is_ok());
}

#[test]
fn errors_read_as_sentences() {
    let texts = [
        RegionError::NotConvex { index: 3 }.to_string(),
        BasisError::TooMany { count: 40, max: 32 }.to_string(),
        ParamsError::StepTooLong { k_dt: 1.5 }.to_string(),
        covey_core::StepError::OutsideRegion { robot: 2, x: 1.5, y: 0.0 }.to_string(),
        covey_core::GraphError::OutOfRange { robot: 1 }.to_string(),
    ];
    for t in &texts {
        assert!(t.len() > 20 && !t.ends_with('.'), "{t}");
    }
    assert!(texts[0].contains('3') && texts[1].contains("40") && texts[2].contains("1.5"));
}

#[test]
fn a_spike_vertex_is_not_convex() {
    // The outline runs out to (2, 0) and back to (1, 0): not a convex polygon's outline.
    let spike = [Point::new(0.0, 0.0), Point::new(2.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 1.0)];
    assert!(matches!(Region::new(&spike), Err(RegionError::NotConvex { .. })), "{:?}", Region::new(&spike));
}
