//! Property tests: the power budget balances after every balance, on random scenes.

mod common;

use common::assert_balanced;
use fiat::glam::Vec3;
use fiat::{DirectionalLight, Material, Normalisation, Scene, SolveOptions, Solver};
use proptest::prelude::*;

/// A random material with Kd + Ks <= 1 per channel.
fn material() -> impl Strategy<Value = Material> {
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

fn point() -> impl Strategy<Value = Vec3> {
    prop::array::uniform3(0.0f32..1.0).prop_map(Vec3::from)
}

/// Random triangles in the unit box with random materials; some emit, or a directional light.
fn scene() -> impl Strategy<Value = Scene> {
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

fn options() -> impl Strategy<Value = SolveOptions> {
    (
        prop::sample::select(vec![12usize, 48]),
        1usize..4,
        0u32..4,
        1usize..4,
        prop::bool::ANY,
        prop::bool::ANY,
        1usize..3,
    )
        .prop_map(
            |(directions, sexels, max_depth, max_objects, ub, skip_empty, beam_rays)| {
                SolveOptions {
                    directions,
                    sexels,
                    max_depth,
                    max_objects,
                    normalisation: if ub {
                        Normalisation::UpperBound
                    } else {
                        Normalisation::Exact
                    },
                    skip_empty,
                    beam_rays,
                    threshold: 1e-4,
                    max_balances: Some(60),
                    ..SolveOptions::default()
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn budget_balances_after_every_balance(scene in scene(), options in options()) {
        let mut solver = Solver::new(&scene, options).unwrap();
        assert_balanced(&solver, "after setup");
        while let Some(leaf) = solver.step() {
            assert_balanced(&solver, &format!("after balancing leaf {leaf}"));
            prop_assert_eq!(solver.cells()[leaf].unprocessed, fiat::glam::DVec3::ZERO);
        }
        assert_balanced(&solver, "at the end");
        let b = solver.budget();
        if options.normalisation == Normalisation::Exact {
            prop_assert!(b.normalisation_loss.abs().max_element() <= 1e-9 * b.emitted.max_element());
        }
    }
}
