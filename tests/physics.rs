//! Analytic cases and laws of light transport that the serial solver must obey.

mod common;

use common::{assert_balanced, closed_box, rel};
use fiat::glam::{DVec3, Vec3};
use fiat::{scenes, DirectionalLight, Material, Normalisation, Scene, SolveOptions, Solver};

fn small() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_max_objects(2)
        .with_threshold(1e-4)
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
        small().with_normalisation(Normalisation::UpperBound),
    ] {
        let mut a = Solver::new(&base, options).unwrap();
        let mut b = Solver::new(&scaled, options).unwrap();
        let (ra, rb) = (a.solve(), b.solve());
        assert_eq!(ra.balances, rb.balances, "the same cells in the same order");
        let k = k as f64;
        assert!(rel(ra.budget.absorbed * k, rb.budget.absorbed) < 1e-5);
        assert!(rel(ra.budget.escaped * k, rb.budget.escaped) < 1e-5);
        // Every beam to 5e-5 of itself, or of 1e-4 of the largest beam: the patches' emission
        // points are power-weighted means, which the f32 rounding of the scaled powers moves
        // by about 1e-8 of a patch, enough to shift a sliver of a faint beam's light between
        // sexels (2.7e-5 of a beam 1e-6 W, seen; 1.05e-5 of one 1.6e-5 W once the beams held
        // no direct light, with the first flight shot, and the largest beam was smaller).
        let largest = b
            .field()
            .gathered()
            .iter()
            .map(|y| y.max_element() as f64)
            .fold(0.0, f64::max);
        for (x, y) in a.field().gathered().iter().zip(b.field().gathered()) {
            let (x, y) = (x.as_dvec3() * k, y.as_dvec3());
            let scale = y.abs().max_element().max(1e-4 * largest);
            assert!((x - y).abs().max_element() <= 5e-5 * scale, "{x} vs {y}");
        }
    }
}

#[test]
fn closed_box_nothing_escapes_and_arrivals_sum_to_the_geometric_series() {
    for rho in [0.3f32, 0.6] {
        let scene = closed_box(rho, 1.0);
        let options = SolveOptions::default()
            .with_directions(48)
            .with_sexels(2)
            .with_max_depth(2)
            .with_max_objects(2)
            .with_threshold(1e-4);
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
    let options = SolveOptions::default()
        .with_directions(directions)
        .with_sexels(32)
        .with_beam_rays(4)
        .with_max_depth(0)
        .with_threshold(1e-6);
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
    let options = small().with_threshold(1e-6);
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
        small().with_normalisation(Normalisation::UpperBound),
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

/// The view factor from a square to a perpendicular square sharing an edge (the two of side 1):
/// the closed form of Hottel's crossed strings for perpendicular rectangles, at W = H = 1.
fn perpendicular_squares_view_factor() -> f64 {
    let (w, h) = (1.0f64, 1.0f64);
    let (w2, h2) = (w * w, h * h);
    let s = (w2 + h2).sqrt();
    let a = (1.0 + w2) * (1.0 + h2) / (1.0 + w2 + h2);
    let b = (w2 * (1.0 + w2 + h2) / ((1.0 + w2) * (w2 + h2))).powf(w2);
    let c = (h2 * (1.0 + h2 + w2) / ((1.0 + h2) * (h2 + w2))).powf(h2);
    (w * (1.0 / w).atan() + h * (1.0 / h).atan() - s * (1.0 / s).atan() + 0.25 * (a * b * c).ln())
        / (std::f64::consts::PI * w)
}

/// An emitting black square (side 0.3, Le = 1) on the floor and a black square wall standing on
/// one of its edges, the pair turned by `theta` about y; two black specks fix the root cube.
fn emitter_and_wall(theta_deg: f32) -> Scene {
    let t = theta_deg.to_radians();
    let e = Vec3::new(t.cos(), 0.0, t.sin()) * 0.3; // the common edge
    let n = Vec3::new(-t.sin(), 0.0, t.cos()) * 0.3; // the wall's side
    let o = Vec3::new(0.31, 0.0, 0.27);
    let mut s = Scene::new("emitter and wall");
    let lamp = s.add_material(Material::diffuse("lamp", Vec3::ZERO).with_emission(Vec3::ONE));
    let black = s.add_material(Material::diffuse("black", Vec3::ZERO));
    // Both counter-clockwise seen from the side that faces the other.
    s.add_quad(o, o + e, o + e - n, o - n, lamp);
    s.add_quad(o, o + Vec3::Y * 0.3, o + e + Vec3::Y * 0.3, o + e, black);
    s.add_triangle(
        Vec3::ZERO,
        Vec3::new(1e-3, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 1e-3),
        black,
    );
    let top = Vec3::splat(0.56);
    s.add_triangle(top, top - Vec3::Z * 1e-3, top - Vec3::X * 1e-3, black);
    s
}

/// The shot first flight ([`SolveOptions::emission_rays`]) meets the wall where it is, however
/// the pair sits in the octree's grid; sent along the 192 directions, the wall got 0.86-1.03.
#[test]
fn emitter_beside_a_wall_gives_it_the_view_factor_at_every_turn() {
    let f = perpendicular_squares_view_factor();
    assert!((f - 0.20004).abs() < 1e-4, "closed form {f}");
    for theta in [0.0f32, 17.0, 30.0, 45.0] {
        let scene = emitter_and_wall(theta);
        assert!(scene.triangles[0].triangle.normal().y > 0.99);
        assert!(
            scene.triangles[2].triangle.normal().dot(Vec3::new(
                theta.to_radians().sin(),
                0.0,
                -theta.to_radians().cos()
            )) > 0.99
        );
        let mut solver = Solver::new(&scene, SolveOptions::default()).unwrap();
        let b = solver.solve().budget;
        assert_balanced(&solver, "emitter and wall");
        // Everything black: what the wall absorbs is what reached it.
        let expect = std::f64::consts::PI * 0.09 * f;
        let got = b.absorbed.x;
        println!("theta {theta}: wall / view factor {:.4}", got / expect);
        assert!(
            (got / expect - 1.0).abs() < 0.01,
            "theta {theta}: the wall absorbed {got:.5}, the view factor says {expect:.5}"
        );
    }
}

/// The unit square `y = 0`, `x, z` in `[0, 1]`, facing up, of `material`.
fn unit_floor(s: &mut Scene, material: u32) {
    s.add_quad(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 0.0),
        material,
    );
}

/// A closed box of black walls and a white floor, its black roof holed by a 0.4 m square, lit
/// by the sun off the direction set: the floor receives exactly what the hole passes,
/// `E |w . n| 0.16` (nothing it reflects comes back to it). Returns (what the floor received:
/// the beams' deposits and the intra-cell light on its triangles, that figure).
fn floor_under_a_hole(sun_rays: usize) -> (f64, f64) {
    let mut s = Scene::new("floor under a hole");
    let white = s.add_material(Material::diffuse("white", Vec3::splat(0.5)));
    let black = s.add_material(Material::diffuse("black", Vec3::ZERO));
    let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    let h = 0.6;
    unit_floor(&mut s, white);
    for (a, b, c, d) in [
        (
            p(0.0, 0.0, 0.0),
            p(1.0, 0.0, 0.0),
            p(1.0, h, 0.0),
            p(0.0, h, 0.0),
        ),
        (
            p(0.0, 0.0, 1.0),
            p(0.0, h, 1.0),
            p(1.0, h, 1.0),
            p(1.0, 0.0, 1.0),
        ),
        (
            p(0.0, 0.0, 0.0),
            p(0.0, h, 0.0),
            p(0.0, h, 1.0),
            p(0.0, 0.0, 1.0),
        ),
        (
            p(1.0, 0.0, 0.0),
            p(1.0, 0.0, 1.0),
            p(1.0, h, 1.0),
            p(1.0, h, 0.0),
        ),
    ] {
        s.add_quad(a, b, c, d, black);
    }
    // The roof around the hole [0.3, 0.7] x [0.3, 0.7].
    for (x0, x1, z0, z1) in [
        (0.0, 1.0, 0.0, 0.3),
        (0.0, 1.0, 0.7, 1.0),
        (0.0, 0.3, 0.3, 0.7),
        (0.7, 1.0, 0.3, 0.7),
    ] {
        s.add_quad(
            p(x0, h, z0),
            p(x1, h, z0),
            p(x1, h, z1),
            p(x0, h, z1),
            black,
        );
    }
    let w = Vec3::new(0.3, -1.0, 0.2).normalize();
    s.directional_lights.push(DirectionalLight {
        direction: w,
        irradiance: Vec3::ONE,
    });
    let options = SolveOptions::default().with_sun_rays(sun_rays);
    let mut solver = Solver::new(&s, options).unwrap();
    solver.solve();
    assert_balanced(&solver, &s.name);
    let on_floor = |tri: u32| s.triangles[tri as usize].material == white;
    let (tr, field) = (solver.transport(), solver.field());
    let (pending, gathered) = (field.pending(), field.gathered());
    let surface =
        fiat::kernel::SurfaceLight::build(&tr, |k| pending[k] + gathered[k], tr.layout.sexels());
    let deposited: f64 = surface
        .planes()
        .filter(|&(_, plane, ..)| on_floor(plane))
        .map(|(.., p)| p.x)
        .sum();
    let intra: f64 = solver
        .intra_light()
        .iter()
        .filter(|((_, key), _)| on_floor(key.triangle))
        .map(|(_, p)| p.x)
        .sum();
    (deposited + intra, f64::from(-w.y) * 0.16)
}

#[test]
fn the_sun_through_a_hole_lights_the_floor_with_what_the_hole_passes() {
    // Readings: 0.07% low at the default 256 rays a side; 0.4% low at 64, 1.7% high at 16, and
    // 6.1% high as beams (`sun_rays` 0, 4 sexels: the hole read by the beams' central rays).
    let (received, expect) = floor_under_a_hole(SolveOptions::default().sun_rays);
    assert!(
        (received - expect).abs() < 0.005 * expect,
        "the floor received {received:.5}, expected {expect:.5}"
    );
}

/// A directional light's emitted power is what its shot rays bring to the scene's surfaces,
/// not what crosses the root cube's faces: a unit square under the sun, with a speck far off
/// that makes the cube three times as wide, emits `E |w . n|` (the square's share) within 1%,
/// as it would alone. The stop threshold is a fraction of the emitted power, so before, the
/// empty part of the cube loosened it: the window room turned 30 degrees, its cube 1.37 times
/// as wide, booked 6.70 W of sun where 3.04 W meets the room, and stopped with its walls 1%
/// dark.
/// Readings: 0.9403 against the expected 0.9407, and 13.22 before.
#[test]
fn a_suns_emitted_power_is_what_lands_on_the_scene_not_what_fills_its_cube() {
    let mut s = Scene::new("a square and a speck");
    let white = s.add_material(Material::diffuse("white", Vec3::splat(0.5)));
    let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    unit_floor(&mut s, white);
    // A speck of 1e-6 m^2 at the far corner of the cube: its share of the sun is negligible.
    s.add_triangle(
        p(3.0, 3.0, 3.0),
        p(3.0, 3.0, 2.999),
        p(2.998, 3.0, 3.0),
        white,
    );
    let w = Vec3::new(0.3, -1.0, 0.2).normalize();
    s.directional_lights.push(DirectionalLight {
        direction: w,
        irradiance: Vec3::ONE,
    });
    let mut solver = Solver::new(&s, SolveOptions::default().with_sexels(2)).unwrap();
    let report = solver.solve();
    assert_balanced(&solver, "a square and a speck");
    println!("emitted {:.4}", report.budget.emitted.x);
    let (emitted, expect) = (report.budget.emitted.x, f64::from(w.y.abs()));
    assert!(
        (emitted / expect - 1.0).abs() < 0.01,
        "emitted {emitted:.4}, the square takes {expect:.4}"
    );
}

/// The first flight (the scene solved black, [`Solver::first_flight`]) bins its arrivals
/// under the same keys as the solve, so that shading's subtraction of it bin by bin leaves
/// the bounced light, never less than nothing: scene 1's ashtray is a glossy mesh of small
/// facets lit by the sun's shot rays, and black, its facets would group
/// ([`fiat::core::facet_groups`]) where the glossy solve's do not (then its first flight's
/// bins lay under other keys, and the ashtray read 6% bright).
#[test]
fn the_first_flight_bins_its_light_as_the_solve_does() {
    let scene = scenes::by_name("scene1").unwrap();
    let options = SolveOptions::default().with_directions(48).with_sexels(2);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let first = solver.first_flight().unwrap();
    let total: f64 = first.intra_light().values().map(|p| p.x).sum();
    assert!(
        total > 0.1,
        "the sun's first flight arrives as intra-cell light: {total}"
    );
    for (key, p) in first.intra_light() {
        let solved = solver.intra_light().get(key).copied().unwrap_or_default();
        assert!(
            solved.x >= p.x - 1e-9 * total,
            "{key:?}: the solve holds {} of the first flight's {}",
            solved.x,
            p.x
        );
    }
}
