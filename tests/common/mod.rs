//! Scenes and checks shared by the integration tests.
#![allow(dead_code)]

use fiat::glam::{DVec3, Vec3};
use fiat::{Budget, Material, Scene, Solver};

/// Relative difference of two vectors, scaled by the larger magnitude of `b`.
pub fn rel(a: DVec3, b: DVec3) -> f64 {
    let scale = a.abs().max(b.abs()).max_element().max(1e-300);
    (a - b).abs().max_element() / scale
}

/// Asserts the global and per-cell invariants, and that the tracked unprocessed power is what
/// the field actually holds (measured independently by summing every beam).
pub fn assert_balanced(solver: &Solver, what: &str) {
    let b: &Budget = solver.budget();
    let e = b.emitted.max_element();
    assert!(
        b.relative_imbalance() < 1e-6,
        "{what}: imbalance {:?} of emitted {:?}",
        b.imbalance(),
        b.emitted
    );
    let measured = solver.field().pending_total();
    assert!(
        (measured - b.unprocessed).abs().max_element() <= 1e-6 * e,
        "{what}: field holds {measured:?}, budget says {:?}",
        b.unprocessed
    );
    // Absorption net of f32 storage rounding (which may go either way) is never negative.
    let physical = b.absorbed - b.rounding;
    assert!(
        physical.min_element() >= -1e-9 * e,
        "{what}: negative absorption {physical:?}"
    );
    assert!(
        b.rounding.abs().max_element() <= 1e-6 * e,
        "{what}: f32 rounding {:?} too large",
        b.rounding
    );
    assert!(b.escaped.min_element() >= 0.0, "{what}: negative escape");
    assert!(
        b.normalisation_loss.min_element() >= -1e-9 * e,
        "{what}: negative normalisation loss {:?}",
        b.normalisation_loss
    );
    for (i, c) in solver.cells().iter().enumerate() {
        assert!(
            c.imbalance().abs().max_element() <= 1e-6 * e,
            "{what}: cell {i} imbalance {:?}",
            c.imbalance()
        );
    }
}

/// A closed box [0,1]^3 of 12 inward-facing triangles of diffuse albedo `rho`; the wall z = 1
/// also emits radiance `le` into the box.
pub fn closed_box(rho: f32, le: f32) -> Scene {
    let mut s = Scene::new("closed box");
    let wall = s.add_material(Material::diffuse("wall", Vec3::splat(rho)));
    let lamp =
        s.add_material(Material::diffuse("lamp", Vec3::splat(rho)).with_emission(Vec3::splat(le)));
    let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    // Counter-clockwise seen from inside.
    s.add_quad(
        p(0., 0., 0.),
        p(0., 0., 1.),
        p(1., 0., 1.),
        p(1., 0., 0.),
        wall,
    ); // floor, +y
    s.add_quad(
        p(0., 1., 0.),
        p(1., 1., 0.),
        p(1., 1., 1.),
        p(0., 1., 1.),
        wall,
    ); // ceiling, -y
    s.add_quad(
        p(0., 0., 0.),
        p(1., 0., 0.),
        p(1., 1., 0.),
        p(0., 1., 0.),
        wall,
    ); // back, +z
    s.add_quad(
        p(0., 0., 0.),
        p(0., 1., 0.),
        p(0., 1., 1.),
        p(0., 0., 1.),
        wall,
    ); // left, +x
    s.add_quad(
        p(1., 0., 0.),
        p(1., 0., 1.),
        p(1., 1., 1.),
        p(1., 1., 0.),
        wall,
    ); // right, -x
    s.add_quad(
        p(0., 0., 1.),
        p(0., 1., 1.),
        p(1., 1., 1.),
        p(1., 0., 1.),
        lamp,
    ); // front, -z
    for t in &s.triangles {
        let n = t.triangle.normal();
        let c = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
        assert!(
            n.dot(Vec3::splat(0.5) - c) > 0.0,
            "closed_box: a wall faces outwards"
        );
    }
    s
}
