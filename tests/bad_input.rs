//! Invalid options and scenes are errors that name the field and the bound, never panics or
//! huge allocations.

use fiat::glam::Vec3;
use fiat::{scenes, DirectionalLight, FiatError, Material, Scene, SolveOptions, Solver};

fn err(scene: &Scene, options: SolveOptions) -> FiatError {
    match Solver::new(scene, options) {
        Ok(_) => panic!("should be rejected: {options:?}"),
        Err(e) => e,
    }
}

#[test]
fn invalid_options_name_the_field_and_the_bound() {
    let s = scenes::scene2a();
    let d = SolveOptions::default();
    let cases: Vec<(SolveOptions, &str, &str)> = vec![
        (d.with_directions(100), "directions", "192"),
        (d.with_sexels(0), "sexels", "1..=256"),
        (d.with_max_objects(0), "max_objects", ">= 1"),
        (d.with_max_depth(40), "max_depth", "16"),
        (d.with_threshold(0.0), "threshold", "(0, 1)"),
        (d.with_threshold(1.0), "threshold", "(0, 1)"),
        (d.with_threshold(f64::NAN), "threshold", "(0, 1)"),
        (d.with_beam_rays(0), "beam_rays", "1..=16"),
        (d.with_max_intra_bounces(0), "max_intra_bounces", "1..=1000"),
        (
            d.with_emission_rays((1 << 20) + 1),
            "emission_rays",
            "0..=1048576",
        ),
        (d.with_sun_rays(1025), "sun_rays", "0..=1024"),
        (d.with_memory_limit_bytes(0), "memory_limit_bytes", "> 0"),
        (
            d.with_time_limit(Some(std::time::Duration::ZERO)),
            "time_limit",
            "> 0",
        ),
    ];
    for (options, field, bound) in cases {
        match err(&s, options) {
            e @ FiatError::InvalidOption { field: f, .. } => {
                assert_eq!(f, field);
                let msg = e.to_string();
                assert!(msg.contains(field) && msg.contains(bound), "{msg}");
            }
            other => panic!("{field}: unexpected {other:?}"),
        }
    }
}

#[test]
fn a_light_field_too_large_for_memory_is_refused_before_allocation() {
    // Depth 12 with one object per cell would need tens of gigabytes.
    let options = SolveOptions::default()
        .with_max_depth(12)
        .with_max_objects(1)
        .with_directions(3072)
        .with_sexels(16);
    match err(&scenes::scene2(), options) {
        e @ FiatError::TooLarge { .. } => {
            let msg = e.to_string();
            assert!(msg.contains("memory_limit_bytes"), "{msg}");
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn invalid_materials_and_scenes_are_errors() {
    let base = scenes::scene2a();
    let with = |f: &dyn Fn(&mut Material)| {
        let mut s = base.clone();
        f(&mut s.materials[0]);
        s
    };
    let d = SolveOptions::default();
    let expect_material = |s: Scene, field: &str| match err(&s, d) {
        FiatError::InvalidMaterial {
            field: f, material, ..
        } => {
            assert_eq!(f, field);
            assert_eq!(material, "ceiling");
        }
        other => panic!("{field}: unexpected {other:?}"),
    };
    assert!(
        Solver::new(&with(&|m| m.kd = Vec3::splat(1.0)), d.with_max_depth(1)).is_ok(),
        "Kd = 1 is allowed"
    );
    expect_material(with(&|m| m.ks = Vec3::splat(0.5)), "Kd"); // 0.7 + 0.5 > 1
    expect_material(with(&|m| m.ns = 0.0), "Ns");
    expect_material(with(&|m| m.ns = -3.0), "Ns");
    expect_material(with(&|m| m.kd.x = f32::NAN), "Kd");
    expect_material(with(&|m| m.ke = Vec3::new(-1.0, 0.0, 0.0)), "Ke");

    let mut dark = base.clone();
    for m in &mut dark.materials {
        m.ke = Vec3::ZERO;
    }
    assert_eq!(err(&dark, d), FiatError::NoLight);
    // A sun whose rays all miss the scene (travelling in the plane of its one quad) brings
    // no light: the same error, not a solve of nothing.
    let mut edge_on = Scene::new("edge-on");
    let grey = edge_on.add_material(Material::diffuse("grey", Vec3::splat(0.5)));
    edge_on.add_quad(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 0.0),
        grey,
    );
    edge_on.directional_lights.push(DirectionalLight {
        direction: Vec3::new(1.0, 0.0, 0.3),
        irradiance: Vec3::ONE,
    });
    assert_eq!(err(&edge_on, d), FiatError::NoLight);
    assert_eq!(err(&Scene::new("empty"), d), FiatError::EmptyScene);

    let mut nan = base.clone();
    nan.triangles[3].triangle.v[1].y = f32::NAN;
    assert!(matches!(
        err(&nan, d),
        FiatError::InvalidTriangle { index: 3, .. }
    ));
    let mut flat = base.clone();
    flat.triangles[2].triangle.v[2] = flat.triangles[2].triangle.v[0];
    assert!(matches!(
        err(&flat, d),
        FiatError::InvalidTriangle { index: 2, .. }
    ));
    let mut unknown = base.clone();
    unknown.triangles[0].material = 99;
    assert!(matches!(
        err(&unknown, d),
        FiatError::InvalidTriangle { index: 0, .. }
    ));
}

#[test]
fn degenerate_cameras_are_errors_naming_the_field() {
    let base = scenes::scene2a();
    let d = SolveOptions::default();
    let with = |f: &dyn Fn(&mut fiat::Camera)| {
        let mut s = base.clone();
        f(s.camera.as_mut().unwrap());
        s
    };
    let cases: Vec<(Scene, &str)> = vec![
        (with(&|c| c.up = Vec3::new(0.0, 0.0, -2.0)), "up"),
        (with(&|c| c.up = Vec3::ZERO), "up"),
        (with(&|c| c.target = c.position), "target"),
        (with(&|c| c.vfov_deg = 0.0), "vfov_deg"),
        (with(&|c| c.vfov_deg = f32::NAN), "vfov_deg"),
        (with(&|c| c.width = 0), "width"),
        (with(&|c| c.position.x = f32::INFINITY), "position"),
    ];
    for (scene, field) in cases {
        match err(&scene, d) {
            FiatError::InvalidCamera { field: f, .. } => assert_eq!(f, field),
            other => panic!("{field}: unexpected {other:?}"),
        }
    }
}

#[test]
fn a_shader_refuses_gather_rays_outside_their_bound() {
    let scene = scenes::scene2a();
    let options = SolveOptions::default().with_max_depth(1);
    let solver = Solver::new(&scene, options).unwrap();
    for rays in [0, fiat::shade::MAX_GATHER_RAYS + 1] {
        let shade = fiat::ShadeOptions::default().with_gather_rays(rays);
        match fiat::Shader::new(&solver.transport(), scene.camera.unwrap(), shade) {
            Ok(_) => panic!("{rays} gather rays accepted"),
            Err(e) => {
                let m = e.to_string();
                assert!(m.contains("gather_rays") && m.contains("65536"), "{m}");
            }
        }
    }
}

#[test]
fn a_solve_whose_hit_paths_sources_would_not_fit_is_refused_with_the_estimate() {
    // Issue 15: the tables made for speed are counted before they are allocated. The
    // smallest limit a solve is accepted at; one byte less is refused, and what binds there
    // is the cells' sources (their bound is counted after the field's estimate).
    let scene = scenes::cornell_box();
    let options = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(3);
    let accepted = |limit: u64| Solver::new(&scene, options.with_memory_limit_bytes(limit)).is_ok();
    let (mut lo, mut hi) = (1u64, 1u64 << 32);
    assert!(accepted(hi) && !accepted(lo));
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if accepted(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    match err(&scene, options.with_memory_limit_bytes(hi - 1)) {
        e @ FiatError::OverMemory { .. } => {
            let msg = e.to_string();
            assert!(
                msg.contains("sources") && msg.contains(&format!("{}", hi - 1)),
                "{msg}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    // At the limit that was accepted, the solve's field, its first flight's and its tables
    // stay within it.
    let mut solver = Solver::new(&scene, options.with_memory_limit_bytes(hi)).unwrap();
    solver.solve();
    assert!(solver.report().budget.relative_imbalance() < 1e-9);
    let first_flight = solver.first_flight().map_or(0, |f| f.field().bytes());
    let held = solver.field().bytes()
        + first_flight
        + solver.hit_paths().map_or(0, |p| p.bytes())
        + solver.beam_paths().map_or(0, |p| p.bytes())
        + solver.face_crossings().bytes();
    assert!(held <= hi, "{held} bytes held at a limit of {hi}");
}
