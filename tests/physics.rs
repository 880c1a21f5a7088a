//! Analytic cases and laws of light transport that the serial solver must obey.

mod common;

use common::{assert_balanced, closed_box, rel};
use fiat::glam::{DVec3, Vec3};
use fiat::{scenes, DirectionalLight, Material, Normalisation, Scene, SolveOptions, Solver};

fn small() -> SolveOptions {
    SolveOptions {
        directions: 48,
        sexels: 2,
        max_depth: 2,
        max_objects: 2,
        threshold: 1e-4,
        ..SolveOptions::default()
    }
}

#[test]
fn linearity_scaling_the_emitters_scales_everything() {
    let k = 3.7f32;
    let base = scenes::scene2a();
    let mut scaled = base.clone();
    for m in &mut scaled.materials {
        m.ke *= k;
    }
    for options in [
        small(),
        SolveOptions {
            normalisation: Normalisation::UpperBound,
            ..small()
        },
    ] {
        let mut a = Solver::new(&base, options).unwrap();
        let mut b = Solver::new(&scaled, options).unwrap();
        let (ra, rb) = (a.solve(), b.solve());
        assert_eq!(ra.balances, rb.balances, "the same cells in the same order");
        let k = k as f64;
        assert!(rel(ra.budget.absorbed * k, rb.budget.absorbed) < 1e-5);
        assert!(rel(ra.budget.escaped * k, rb.budget.escaped) < 1e-5);
        // Every beam to 1e-5 of itself, or of 1e-4 of the largest beam: the patches' emission
        // points are power-weighted means, which the f32 rounding of the scaled powers moves
        // by about 1e-8 of a patch, enough to shift a sliver of a faint beam's light between
        // sexels (2.7e-5 of a beam 1e-6 W, seen).
        let largest = b
            .field()
            .gathered()
            .iter()
            .map(|y| y.max_element() as f64)
            .fold(0.0, f64::max);
        for (x, y) in a.field().gathered().iter().zip(b.field().gathered()) {
            let (x, y) = (x.as_dvec3() * k, y.as_dvec3());
            let scale = y.abs().max_element().max(1e-4 * largest);
            assert!((x - y).abs().max_element() <= 1e-5 * scale, "{x} vs {y}");
        }
    }
}

#[test]
fn closed_box_nothing_escapes_and_arrivals_sum_to_the_geometric_series() {
    for rho in [0.3f32, 0.6] {
        let scene = closed_box(rho, 1.0);
        let options = SolveOptions {
            directions: 48,
            sexels: 2,
            max_depth: 2,
            max_objects: 2,
            threshold: 1e-4,
            ..SolveOptions::default()
        };
        let mut solver = Solver::new(&scene, options).unwrap();
        let report = solver.solve();
        assert_balanced(&solver, "closed box");
        let b = report.budget;
        let e = b.emitted.x;
        assert!((e - std::f64::consts::PI).abs() < 1e-9, "emitted {e}");
        assert!(
            b.escaped.max_element() < 1e-9 * e,
            "escaped {:?}",
            b.escaped
        );
        // Every watt that arrives reflects rho of itself: total arrivals E / (1 - rho), less what
        // is still unprocessed (it has yet to arrive).
        let expect = e / (1.0 - rho as f64);
        let got = b.incident.x + b.unprocessed.x / (1.0 - rho as f64);
        assert!(
            (got - expect).abs() < 0.01 * expect,
            "rho {rho}: arrivals {got}, expected {expect}"
        );
        assert!(b.truncation_loss.x < 1e-6 * e);
    }
}

/// A black square of side 0.8, centred at the origin, tilted by `theta` about z.
fn black_square(theta_deg: f32, direction: Vec3) -> Scene {
    let mut s = Scene::new("black square");
    let m = s.add_material(Material::diffuse("black", Vec3::ZERO));
    let t = theta_deg.to_radians();
    let u = Vec3::new(t.cos(), t.sin(), 0.0) * 0.4; // in-plane, tilted
    let w = Vec3::new(0.0, 0.0, 0.4);
    s.add_quad(-u - w, -u + w, u + w, u - w, m);
    s.directional_lights.push(DirectionalLight {
        direction,
        irradiance: Vec3::new(1.0, 0.5, 2.0),
    });
    s
}

/// Solves a black-square scene finely enough for 1% (32 x 32 sexels, 4 x 4 rays a beam, the
/// root cell only) and returns its budget, checked for balance.
fn solve_square(scene: &Scene, directions: usize) -> fiat::Budget {
    let options = SolveOptions {
        directions,
        sexels: 32,
        beam_rays: 4,
        max_depth: 0,
        threshold: 1e-6,
        ..SolveOptions::default()
    };
    let mut solver = Solver::new(scene, options).unwrap();
    let b = solver.solve().budget;
    assert_balanced(&solver, &scene.name);
    b
}

#[test]
fn black_square_absorbs_irradiance_times_projected_area() {
    for theta in [0.0f32, 30.0, 60.0] {
        let b = solve_square(&black_square(theta, -Vec3::Y), 192);
        let area = 0.8f64 * 0.8;
        let expect = DVec3::new(1.0, 0.5, 2.0) * area * (theta as f64).to_radians().cos();
        assert!(
            rel(b.absorbed, expect) < 0.01,
            "theta {theta}: absorbed {:?}, expected {expect:?}",
            b.absorbed
        );
        // Light that does not meet the square leaves the root cube.
        assert!(rel(b.absorbed + b.escaped + b.unprocessed, b.emitted) < 1e-9);
    }
}

#[test]
fn directional_light_off_the_direction_set_keeps_its_irradiance() {
    // A light direction far from any of the 48 directions: splitting it keeps the irradiance on
    // a plane exact, where snapping to the nearest direction would be off by several percent.
    let d = Vec3::new(0.37, -1.0, 0.21).normalize();
    let b = solve_square(&black_square(0.0, d), 48);
    let expect = DVec3::new(1.0, 0.5, 2.0) * 0.64 * (-d.y as f64);
    assert!(
        rel(b.absorbed, expect) < 0.01,
        "absorbed {:?}, expected {expect:?}",
        b.absorbed
    );
    let dirs = fiat::DirectionSet::new(48).unwrap();
    let snapped = dirs.get(dirs.nearest(d));
    let snapped_error = ((-snapped.y) as f64 / (-d.y) as f64 - 1.0).abs();
    assert!(
        snapped_error > 0.01,
        "this case should be one where snapping fails ({snapped_error})"
    );
}

#[test]
fn order_independence_two_orders_reach_the_same_budget() {
    let scene = scenes::scene3a();
    let options = SolveOptions {
        threshold: 1e-6,
        ..small()
    };
    let mut a = Solver::new(&scene, options).unwrap();
    a.solve();
    // Order B: sweep the leaves from last to first, balancing any that holds power.
    let mut b = Solver::new(&scene, options).unwrap();
    let leaves = b.octree().leaves().len();
    while !b.is_converged() {
        for leaf in (0..leaves).rev() {
            if b.cells()[leaf].unprocessed.element_sum() > 0.0 {
                b.balance(leaf);
            }
        }
    }
    assert_balanced(&b, "order B");
    let (ba, bb) = (a.budget(), b.budget());
    assert!(a.balances() != b.balances(), "the orders should differ");
    assert!(
        rel(ba.absorbed, bb.absorbed) < 1e-4,
        "{:?} vs {:?}",
        ba.absorbed,
        bb.absorbed
    );
    assert!(
        rel(ba.escaped, bb.escaped) < 1e-4,
        "{:?} vs {:?}",
        ba.escaped,
        bb.escaped
    );
}

#[test]
fn scene2_room_is_closed_and_balanced() {
    let mut solver = Solver::new(&scenes::scene2(), small()).unwrap();
    let b = solver.solve().budget;
    assert_balanced(&solver, "scene2");
    assert!(
        b.escaped.max_element() < 1e-9,
        "light leaked out of the closed room: {:?}",
        b.escaped
    );
    // Exact normalisation loses nothing.
    assert!(b.normalisation_loss.abs().max_element() < 1e-9);
}

#[test]
fn upper_bound_loses_power_and_reports_it() {
    let scene = scenes::scene3();
    let exact = Solver::new(&scene, small()).unwrap().solve().budget;
    let ub = Solver::new(
        &scene,
        SolveOptions {
            normalisation: Normalisation::UpperBound,
            ..small()
        },
    )
    .unwrap()
    .solve()
    .budget;
    assert!(exact.normalisation_loss.abs().max_element() < 1e-9);
    assert!(
        ub.normalisation_loss.min_element() > 1e-4,
        "Pu withholds power: {:?}",
        ub.normalisation_loss
    );
    assert!(ub.normalisation_loss.max_element() < 0.2 * ub.emitted.max_element());
}
