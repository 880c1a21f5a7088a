//! Scenes and checks shared by the integration tests.
#![allow(dead_code)]

pub mod cli;

use fiat::glam::{DVec3, Vec3};
use fiat::{Budget, DirectionalLight, Material, Normalisation, Scene, SolveOptions, Solver};
use proptest::prelude::*;

/// Relative difference of two vectors, scaled by the larger magnitude of `b`.
pub fn rel(a: DVec3, b: DVec3) -> f64 {
    let scale = a.abs().max(b.abs()).max_element().max(1e-300);
    (a - b).abs().max_element() / scale
}

/// How far apart two solves' budgets are: the largest difference of their physical absorption
/// (absorbed net of the booked f32 rounding) or their escaped power, relative to the larger
/// of the two terms but never to less than 0.1 of the emitted power. So a term of a scene that
/// absorbs (or lets escape) almost nothing is compared on the emitted power's scale: there it
/// is the sum of many f32 roundings, whose order differs between strategies (1e-8 of the
/// emitted power apart on random scenes, where 1e-5 of the term would ask for 1e-9).
pub fn budget_gap(a: &Budget, b: &Budget) -> f64 {
    let floor = 0.1 * a.emitted.abs().max(b.emitted.abs()).max_element();
    let gap = |x: DVec3, y: DVec3| {
        let scale = x.abs().max(y.abs()).max_element().max(floor).max(1e-300);
        (x - y).abs().max_element() / scale
    };
    gap(a.absorbed - a.rounding, b.absorbed - b.rounding).max(gap(a.escaped, b.escaped))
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

/// A random material with Kd + Ks <= 1 per channel.
pub fn material() -> impl Strategy<Value = Material> {
    (
        prop::array::uniform3(0.0f32..1.0),
        prop::array::uniform3(0.0f32..1.0),
        0.0f32..1.0,
        1.0f32..200.0,
        prop::bool::weighted(0.4),
    )
        .prop_map(|(a, b, spec, ns, glossy)| {
            let kd = Vec3::from(a) * (1.0 - if glossy { spec } else { 0.0 });
            let ks = if glossy {
                Vec3::from(b) * spec
            } else {
                Vec3::ZERO
            };
            let total = (kd + ks).max_element();
            let (kd, ks) = if total > 1.0 {
                (kd / total, ks / total)
            } else {
                (kd, ks)
            };
            Material::glossy("m", kd * 0.999, ks * 0.999, ns)
        })
}

pub fn point() -> impl Strategy<Value = Vec3> {
    prop::array::uniform3(0.0f32..1.0).prop_map(Vec3::from)
}

/// Random triangles in the unit box with random materials; some emit, or a directional light.
pub fn scene() -> impl Strategy<Value = Scene> {
    (
        prop::collection::vec(
            (
                point(),
                point(),
                point(),
                0usize..3,
                prop::bool::weighted(0.3),
            ),
            1..7,
        ),
        prop::collection::vec(material(), 3),
        prop::option::weighted(0.5, (point(), prop::array::uniform3(0.1f32..2.0))),
    )
        .prop_filter_map(
            "needs a light and non-degenerate triangles",
            |(tris, mats, sun)| {
                let mut s = Scene::new("random");
                let ids: Vec<u32> = mats.iter().map(|m| s.add_material(m.clone())).collect();
                let lamp = s.add_material(
                    Material::diffuse("lamp", Vec3::splat(0.5))
                        .with_emission(Vec3::new(1.0, 2.0, 0.5)),
                );
                let mut lit = false;
                for (a, b, c, m, emits) in tris {
                    let t = fiat::Triangle::new(a, b, c);
                    if t.area() < 1e-3 {
                        continue;
                    }
                    s.add_triangle(a, b, c, if emits { lamp } else { ids[m] });
                    lit |= emits;
                }
                if let Some((d, e)) = sun {
                    let d = d - Vec3::splat(0.5);
                    if d.length() > 0.1 {
                        s.directional_lights.push(DirectionalLight {
                            direction: d,
                            irradiance: Vec3::from(e),
                        });
                        lit = true;
                    }
                }
                (lit && !s.triangles.is_empty()).then_some(s)
            },
        )
}

pub fn options() -> impl Strategy<Value = SolveOptions> {
    (
        prop::sample::select(vec![12usize, 48]),
        1usize..4,
        0u32..4,
        1usize..4,
        prop::sample::select(vec![
            Normalisation::Exact,
            Normalisation::Conserving,
            Normalisation::UpperBound,
        ]),
        prop::bool::ANY,
        1usize..3,
        1usize..4,
    )
        .prop_map(
            |(
                directions,
                sexels,
                max_depth,
                max_objects,
                normalisation,
                skip_empty,
                beam_rays,
                surface_samples,
            )| {
                SolveOptions::default()
                    .with_directions(directions)
                    .with_sexels(sexels)
                    .with_max_depth(max_depth)
                    .with_max_objects(max_objects)
                    .with_normalisation(normalisation)
                    .with_skip_empty(skip_empty)
                    .with_beam_rays(beam_rays)
                    .with_surface_samples(surface_samples)
                    .with_threshold(1e-4)
                    .with_max_balances(Some(60))
            },
        )
}
