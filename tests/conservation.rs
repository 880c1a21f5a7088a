//! Property tests: the power budget balances after every balance, on random scenes.

mod common;

use common::{assert_balanced, options, scene};
use fiat::glam::Vec3;
use fiat::{Normalisation, Solver};
use proptest::prelude::*;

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

/// A case proptest found (shrunk): a part of a beam's footprint, moved sideways past the face
/// of a small leaf, walked through an empty leaf back into the large leaf being balanced, where
/// the light (leaving it) was stored and that leaf's books lost it: cell imbalance 2.4e-7, 2.8e-6
/// of the emitted power.
#[test]
fn a_footprint_part_never_returns_to_the_leaf_it_left() {
    let m = |kd: Vec3, ke: Vec3| fiat::Material {
        name: "m".into(),
        kd,
        ks: Vec3::ZERO,
        ns: 1.0,
        ke,
    };
    let t = |a: [f32; 3], b: [f32; 3], c: [f32; 3], material: u32| fiat::SceneTriangle {
        triangle: fiat::Triangle::new(Vec3::from(a), Vec3::from(b), Vec3::from(c)),
        material,
        normals: None,
    };
    let scene = fiat::Scene {
        name: "random".into(),
        materials: vec![
            m(Vec3::new(0.0, 0.0, 0.67662), Vec3::ZERO),
            m(Vec3::splat(0.5), Vec3::new(1.0, 2.0, 0.5)),
        ],
        triangles: vec![
            t(
                [0.059_988_957, 0.168_196_78, 0.0],
                [0.986_008_4, 0.130_240_62, 0.0],
                [0.860_904_63, 0.541_923_17, 0.0],
                0,
            ),
            t(
                [0.0, 0.522_774_2, 0.735_743_3],
                [0.717_640_34, 0.800_703_64, 0.456_357_87],
                [0.164_248_93, 0.590_171_16, 0.635_899_5],
                1,
            ),
            t(
                [0.0, 0.978_912_83, 0.819_808_2],
                [0.0, 0.0, 0.0],
                [0.518_055, 0.551_672_04, 0.073_348_3],
                0,
            ),
            t(
                [0.296_474_13, 0.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.968_228_9, 0.909_218_7, 0.0],
                0,
            ),
        ],
        directional_lights: vec![],
        camera: None,
    };
    let options = fiat::SolveOptions::default()
        .with_directions(48)
        .with_sexels(1)
        .with_max_objects(1)
        .with_max_depth(3)
        .with_threshold(1e-4)
        .with_max_balances(Some(60));
    let mut solver = Solver::new(&scene, options).unwrap();
    while let Some(leaf) = solver.step() {
        assert_balanced(&solver, &format!("after balancing leaf {leaf}"));
    }
}
