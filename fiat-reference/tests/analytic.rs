//! The reference renderer against answers known in closed form: the white furnace (diffuse,
//! and a glossy surface under uniform light), the lit Lambertian plane, and its determinism.

use fiat_core::{Camera, DirectionalLight, Material, Scene};
use fiat_reference::{Brdf, PathTracer, ReferenceOptions};
use glam::Vec3;

/// A closed cube [0,1]^3, every wall of material `wall` (inward normals).
fn cube(wall: Material) -> Scene {
    let mut s = Scene::new("cube");
    let m = s.add_material(wall);
    let p = Vec3::new;
    s.add_quad(
        p(0., 0., 0.),
        p(0., 0., 1.),
        p(1., 0., 1.),
        p(1., 0., 0.),
        m,
    );
    s.add_quad(
        p(0., 1., 0.),
        p(1., 1., 0.),
        p(1., 1., 1.),
        p(0., 1., 1.),
        m,
    );
    s.add_quad(
        p(0., 0., 0.),
        p(1., 0., 0.),
        p(1., 1., 0.),
        p(0., 1., 0.),
        m,
    );
    s.add_quad(
        p(0., 0., 0.),
        p(0., 1., 0.),
        p(0., 1., 1.),
        p(0., 0., 1.),
        m,
    );
    s.add_quad(
        p(1., 0., 0.),
        p(1., 0., 1.),
        p(1., 1., 1.),
        p(1., 1., 0.),
        m,
    );
    s.add_quad(
        p(0., 0., 1.),
        p(0., 1., 1.),
        p(1., 1., 1.),
        p(1., 0., 1.),
        m,
    );
    s
}

fn camera(position: Vec3, target: Vec3, vfov_deg: f32, size: u32) -> Camera {
    Camera {
        position,
        target,
        up: Vec3::Y,
        vfov_deg,
        width: size,
        height: size,
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn diffuse_furnace_is_le_over_one_minus_rho() {
    let scene = cube(Material::diffuse("w", Vec3::splat(0.5)).with_emission(Vec3::ONE));
    let cam = camera(Vec3::new(0.3, 0.4, 0.7), Vec3::new(0.8, 0.6, 0.1), 90.0, 32);
    let tracer = PathTracer::new(&scene).unwrap();
    let opts = ReferenceOptions {
        samples_per_half: 32,
        ..Default::default()
    };
    let img = tracer.render(&cam, opts).unwrap();
    let px: Vec<f64> = img.mean().iter().map(|p| p.x).collect();
    let m = mean(&px);
    assert!((m - 2.0).abs() < 0.005 * 2.0, "mean {m}, expected 2");
    println!("diffuse furnace: mean {m:.5}");
}

/// The directional albedo of `b` seen from `wo`, `int f(wo, wi) cos dwi`, by a midpoint rule
/// on the hemisphere: independent of the sampling code.
fn albedo(b: &Brdf, wo: Vec3, m: Vec3) -> f64 {
    let (t, bt) = {
        let a = if m.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
        let t = m.cross(a).normalize();
        (t, m.cross(t))
    };
    let k = 600;
    let mut sum = 0.0;
    for iz in 0..k {
        let z = (iz as f64 + 0.5) / k as f64;
        for ip in 0..2 * k {
            let phi = (ip as f64 + 0.5) * std::f64::consts::PI / k as f64;
            let s = (1.0 - z * z).sqrt();
            let w = (t * (s * phi.cos()) as f32 + bt * (s * phi.sin()) as f32 + m * z as f32)
                .normalize();
            sum += b.eval(wo, w, m).x as f64 * z;
        }
    }
    sum * (1.0 / k as f64) * (std::f64::consts::PI / k as f64)
}

#[test]
fn glossy_surface_under_uniform_light_reflects_its_albedo() {
    // Black walls emitting radiance 1 inward: every direction brings radiance 1, so a surface
    // inside reflects exactly its directional albedo (pbrt's furnace test). The light is
    // reached both by emitter sampling and by BRDF sampling, so MIS is exercised too.
    for (kd, ks, ns) in [(0.0, 0.9, 20.0), (0.3, 0.6, 50.0), (0.8, 0.0, 1.0)] {
        let mut scene = cube(Material::diffuse("lamp", Vec3::ZERO).with_emission(Vec3::ONE));
        let g = scene.add_material(Material::glossy("g", Vec3::splat(kd), Vec3::splat(ks), ns));
        let y = 0.4;
        scene.add_quad(
            Vec3::new(0.2, y, 0.2),
            Vec3::new(0.2, y, 0.8),
            Vec3::new(0.8, y, 0.8),
            Vec3::new(0.8, y, 0.2),
            g,
        );
        let b = Brdf::new(&scene.materials[g as usize]);
        let tracer = PathTracer::new(&scene).unwrap();
        let cam = camera(Vec3::new(0.5, 0.75, 0.95), Vec3::new(0.5, y, 0.5), 30.0, 16);
        let opts = ReferenceOptions {
            samples_per_half: 256,
            ..Default::default()
        };
        let img = tracer.render(&cam, opts).unwrap();
        let (mut got, mut want) = (0.0, 0.0);
        for (i, l) in img.mean().iter().enumerate() {
            let ray = fiat_reference::camera_ray(&cam, i as u32 % 16, i as u32 / 16, 0.5, 0.5);
            let hit = tracer.bvh().closest(&ray, 0.0, 10.0, None).unwrap();
            if scene.triangles[hit.triangle as usize].material == g {
                got += l.x;
                want += albedo(&b, -ray.dir, Vec3::Y);
            }
        }
        let err = (got - want).abs() / want;
        assert!(
            err < 0.005,
            "Kd {kd} Ks {ks} n {ns}: {got} vs {want} ({:.2}%)",
            err * 100.0
        );
    }
}

#[test]
fn lambertian_plane_under_a_directional_light() {
    for theta in [0.0f32, 30.0, 60.0] {
        let rho = 0.6;
        let mut s = Scene::new("plane");
        let m = s.add_material(Material::diffuse("p", Vec3::splat(rho)));
        s.add_quad(
            Vec3::new(-1., 0., -1.),
            Vec3::new(-1., 0., 1.),
            Vec3::new(1., 0., 1.),
            Vec3::new(1., 0., -1.),
            m,
        );
        let t = theta.to_radians();
        s.directional_lights.push(DirectionalLight {
            direction: Vec3::new(t.sin(), -t.cos(), 0.0),
            irradiance: Vec3::splat(2.0),
        });
        let tracer = PathTracer::new(&s).unwrap();
        let cam = camera(Vec3::new(0.0, 1.5, 0.3), Vec3::ZERO, 30.0, 8);
        let img = tracer
            .render(
                &cam,
                ReferenceOptions {
                    samples_per_half: 2,
                    ..Default::default()
                },
            )
            .unwrap();
        let want = rho as f64 * 2.0 * (t.cos() as f64) / std::f64::consts::PI;
        for p in img.mean() {
            assert!(
                (p.x - want).abs() < 1e-4 * want,
                "theta {theta}: {} vs {want}",
                p.x
            );
        }
    }
}

#[test]
fn deterministic_progressive_and_thread_independent() {
    let scene = fiat_core::scenes::scene2a();
    let mut cam = scene.camera.unwrap();
    (cam.width, cam.height) = (12, 10);
    let tracer = PathTracer::new(&scene).unwrap();
    let opts = ReferenceOptions {
        samples_per_half: 5,
        ..Default::default()
    };
    let once = tracer.render(&cam, opts).unwrap();
    let mut steps = fiat_reference::ReferenceImage::new(&cam, opts).unwrap();
    steps.refine(&tracer, 2);
    steps.refine(&tracer, 3);
    assert_eq!(once.mean(), steps.mean());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let single = pool.install(|| tracer.render(&cam, opts).unwrap());
    assert_eq!(once.mean(), single.mean());
    // The halves are independent draws: they differ.
    assert_ne!(once.half(0), once.half(1));
}

#[test]
fn bad_options_and_cameras_are_refused() {
    let scene = fiat_core::scenes::scene2a();
    let tracer = PathTracer::new(&scene).unwrap();
    let mut cam = scene.camera.unwrap();
    let zero = ReferenceOptions {
        samples_per_half: 0,
        ..Default::default()
    };
    assert!(tracer.render(&cam, zero).is_err());
    cam.width = 0;
    assert!(tracer.render(&cam, ReferenceOptions::default()).is_err());
    assert!(PathTracer::new(&Scene::new("empty")).is_err());
}
