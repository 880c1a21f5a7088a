//! Shading against analytic answers, and the properties of the LUB: view independence,
//! progressive updates.

mod common;

use common::closed_box;
use fiat::glam::{DVec3, Vec3};
use fiat::{
    scenes, Camera, DirectionalLight, Gather, Material, Normalisation, Reconstruction, Scene,
    ShadeOptions, Shader, SolveOptions, Solver,
};

/// A diffuse square of albedo `rho` in the plane y = 0 (normal +y), light at `theta` degrees.
fn lit_plane(rho: f32, theta_deg: f32) -> Scene {
    let mut s = Scene::new("plane");
    let m = s.add_material(Material::diffuse("plane", Vec3::splat(rho)));
    let a = 0.5;
    s.add_quad(
        Vec3::new(-a, 0.0, -a),
        Vec3::new(-a, 0.0, a),
        Vec3::new(a, 0.0, a),
        Vec3::new(a, 0.0, -a),
        m,
    );
    let t = theta_deg.to_radians();
    s.directional_lights.push(DirectionalLight {
        direction: Vec3::new(t.sin(), -t.cos(), 0.0),
        irradiance: Vec3::new(1.0, 2.0, 0.5),
    });
    s.camera = Some(Camera {
        position: Vec3::new(0.0, 1.5, 0.0),
        target: Vec3::ZERO,
        up: -Vec3::Z,
        vfov_deg: 30.0,
        width: 48,
        height: 48,
    });
    s
}

/// Pixels whose visible point lies inside `inside`, and their radiance.
fn seen(solver: &Solver, shader: &Shader, inside: impl Fn(Vec3) -> bool) -> Vec<(Vec3, DVec3)> {
    let lub = solver.render(shader);
    (0..lub.pixels().len())
        .filter_map(|i| {
            shader
                .visible(i)
                .filter(|v| inside(v.point))
                .map(|v| (v.point, lub.pixels()[i].as_dvec3()))
        })
        .collect()
}

/// Solves a `lit_plane` scene and returns the radiance of every pixel that sees the plane's
/// interior (|x|, |z| < 0.4), with the analytic radiance rho E cos(theta) / pi. Asserts that
/// an octree of more than one level really split the plane.
fn plane_interior(
    scene: &Scene,
    options: SolveOptions,
    gather: Gather,
    rho: f32,
    theta: f32,
) -> (Vec<(Vec3, DVec3)>, DVec3) {
    let mut solver = Solver::new(scene, options).unwrap();
    solver.solve();
    if options.max_depth >= 2 {
        assert!(solver.octree().leaves().len() > 16, "the plane is split");
    }
    let shade = ShadeOptions::default().with_gather(gather);
    let shader = Shader::new(&solver.transport(), scene.camera.unwrap(), shade).unwrap();
    let pixels = seen(&solver, &shader, |p| p.x.abs() < 0.4 && p.z.abs() < 0.4);
    let expect = DVec3::new(1.0, 2.0, 0.5)
        * (rho as f64 * (theta as f64).to_radians().cos() / std::f64::consts::PI);
    (pixels, expect)
}

#[test]
fn lambertian_plane_under_a_directional_light() {
    for theta in [0.0f32, 30.0, 60.0] {
        let rho = 0.5;
        let scene = lit_plane(rho, theta);
        // One cell: the beams that reach the plane are the uniform field injected at the root
        // faces. Split over cells, the light is lumpier (see the footprint test below).
        let options = SolveOptions::default()
            .with_max_depth(0)
            .with_sexels(4)
            .with_threshold(1e-6);
        // Both readings: the field's beams (sexels), and direct light by shadow rays.
        for gather in [
            Gather::Beams,
            Gather::Surface,
            Gather::Final,
            Gather::Cached,
        ] {
            let (pixels, expect) = plane_interior(&scene, options, gather, rho, theta);
            check_plane(&pixels, expect, theta);
        }
    }
}

fn check_plane(pixels: &[(Vec3, DVec3)], expect: DVec3, theta: f32) {
    assert!(pixels.len() > 300, "{} pixels", pixels.len());
    for (p, l) in pixels {
        let err = ((*l - expect) / expect).abs().max_element();
        assert!(
            err < 0.02,
            "theta {theta}: at {p} radiance {l:?}, expected {expect:?} ({:.1}%)",
            err * 100.0
        );
    }
}

/// Mean relative pixel error over the plane's interior, `lit_plane` raised off the root cube's
/// centre plane (a speck of a triangle above a corner, outside the light's path to the
/// interior) and split over a two-level octree.
fn split_plane_error(theta: f32, beam_footprints: bool) -> f64 {
    let rho = 0.5;
    let mut scene = lit_plane(rho, theta);
    let m = scene.triangles[0].material;
    scene.add_triangle(
        Vec3::new(0.49, 0.6, 0.49),
        Vec3::new(0.495, 0.6, 0.49),
        Vec3::new(0.49, 0.6, 0.495),
        m,
    );
    let options = SolveOptions::default()
        .with_max_depth(2)
        .with_max_objects(1)
        .with_sexels(4)
        .with_threshold(1e-6)
        .with_beam_footprints(beam_footprints)
        .with_sun_rays(0);
    // The beams' lumpiness across cells: the light sent as beams (shot as rays, it reaches the
    // plane at the exact points), and the beams themselves read (direct light by shadow rays
    // would hide it).
    let (pixels, expect) = plane_interior(&scene, options, Gather::Beams, rho, theta);
    pixels
        .iter()
        .map(|(_, l)| ((*l - expect) / expect).abs().max_element())
        .sum::<f64>()
        / pixels.len() as f64
}

#[test]
fn beam_footprints_unlump_a_plane_split_over_cells() {
    // Central rays snap each beam to one sexel per cell crossed: the plane two cells down comes
    // out a checkerboard (measured mean error 41% at 0 degrees, 58% at 30, 60% at 60).
    // Footprints split by area: 1.6%, 19% and 19% (the oblique light still enters through
    // side faces the plane cuts, whose sexels it lights only in part).
    let straight = split_plane_error(0.0, true);
    assert!(
        straight < 0.03,
        "0 degrees: mean error {:.1}%",
        straight * 100.0
    );
    for theta in [0.0, 30.0, 60.0] {
        let on = split_plane_error(theta, true);
        let off = split_plane_error(theta, false);
        assert!(
            on < 0.5 * off,
            "{theta} degrees: footprints {:.1}%, central rays {:.1}%",
            on * 100.0,
            off * 100.0
        );
    }
}

/// A closed cube [0,1]^3 whose walls all emit `le` and reflect `rho` (diffuse `kd`, glossy
/// `ks` with exponent `ns`), and a camera inside it.
fn furnace(kd: f32, ks: f32, ns: f32, le: f32) -> Scene {
    let mut s = closed_box(kd + ks, le);
    for m in &mut s.materials {
        *m = Material::glossy(&m.name, Vec3::splat(kd), Vec3::splat(ks), ns)
            .with_emission(Vec3::splat(le));
    }
    s.camera = Some(Camera {
        position: Vec3::new(0.5, 0.45, 0.55),
        target: Vec3::new(0.2, 0.3, 0.0),
        up: Vec3::Y,
        vfov_deg: 100.0,
        width: 40,
        height: 40,
    });
    s
}

fn furnace_error(scene: &Scene, options: SolveOptions, gather: Gather) -> f64 {
    let mut solver = Solver::new(scene, options).unwrap();
    solver.solve();
    // The default 2 x 2 jittered eye rays a pixel: some land within microns of the cube's
    // edges, where the final gather once leaked (its rays skipped every triangle nearer than
    // 1e-5 of the cell; the worst pixel read 2.3% off, now 0.07%).
    let shade = ShadeOptions::default().with_gather(gather);
    let shader = Shader::new(&solver.transport(), scene.camera.unwrap(), shade).unwrap();
    let m = &scene.materials[0];
    let expect = m.ke.x as f64 / (1.0 - (m.kd.x + m.ks.x) as f64);
    let pixels = seen(&solver, &shader, |_| true);
    assert_eq!(pixels.len(), 1600, "every eye ray meets a wall");
    pixels
        .iter()
        .map(|(_, l)| ((l.x - expect) / expect).abs())
        .fold(0.0, f64::max)
}

#[test]
fn furnace_every_pixel_sees_le_over_one_minus_rho() {
    // The whole cube in one cell: every watt travels as intra-cell light (see the note on
    // multi-cell artefacts in docs/ and the closing notes: beams through faces are lumpy).
    let options = SolveOptions::default()
        .with_directions(768)
        .with_sexels(4)
        .with_max_depth(0)
        .with_threshold(1e-5);
    for gather in [
        Gather::Beams,
        Gather::Surface,
        Gather::Final,
        Gather::Cached,
    ] {
        let err = furnace_error(&furnace(0.5, 0.0, 1.0, 1.0), options, gather);
        println!("{gather:?}: worst pixel off by {:.2}%", err * 100.0);
        assert!(
            err < 0.02,
            "{gather:?}: worst pixel off by {:.2}%",
            err * 100.0
        );
    }
}

/// The furnace settings for glossy walls: one cell, the conserving normalisation, walls sampled
/// `m x m` per triangle, the emission sent as the paper sends it. 16 bounces inside the cell leave at most 0.6^16 = 3e-4 of the light.
fn glossy_options(directions: usize, m: usize) -> SolveOptions {
    SolveOptions::default()
        .with_directions(directions)
        .with_sexels(4)
        .with_max_depth(0)
        .with_threshold(1e-3)
        .with_max_intra_bounces(16)
        .with_normalisation(Normalisation::Conserving)
        .with_surface_samples(m)
        // The model's own furnace needs the emission in the field: along the D directions.
        .with_emission_rays(0)
}

#[test]
fn glossy_furnace_every_pixel_sees_le_over_one_minus_rho() {
    // Under the conserving normalisation each hit sends out exactly Kd + Ks and the lobe is
    // reciprocal, so the uniform field is the solution. Sent on from one point per triangle, a
    // narrow lobe would lump the light by triangle: the walls are sampled finely.
    for (directions, m, kd, ks, ns) in [
        (48, 12, 0.3, 0.2, 10.0),
        (48, 12, 0.0, 0.5, 10.0),
        (48, 12, 0.2, 0.4, 20.0),
        (192, 8, 0.2, 0.4, 20.0),
    ] {
        // The conserving model's own furnace, the field read as it is (the picture's gathers
        // are tested at depth 3 below).
        let err = furnace_error(
            &furnace(kd, ks, ns, 1.0),
            glossy_options(directions, m),
            Gather::Beams,
        );
        assert!(
            err < 0.02,
            "D {directions}, m {m}, Kd {kd} Ks {ks} n {ns}: worst pixel off by {:.2}%",
            err * 100.0
        );
    }
}

#[test]
fn the_glossy_furnace_needs_both_the_reciprocal_lobe_and_the_sampling() {
    // Without either part the same furnace misses by more than the tolerance: each part fixes
    // something real, and the test above does not pass by accident.
    let scene = furnace(0.0, 0.5, 10.0, 1.0);
    let exact_lobe = (glossy_options(48, 12)).with_normalisation(Normalisation::Exact);
    let one_point = glossy_options(48, 1);
    for (what, options) in [("exact lobe", exact_lobe), ("one point", one_point)] {
        let err = furnace_error(&scene, options, Gather::Beams);
        println!("{what}: worst pixel off by {:.2}%", err * 100.0);
        assert!(
            err > 0.03,
            "{what}: worst pixel off by only {:.2}%",
            err * 100.0
        );
    }
}

#[test]
fn progressive_updates_end_in_the_image_shaded_once() {
    let scene = scenes::scene2a();
    let options = SolveOptions::default()
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3);
    let camera = Camera {
        width: 32,
        height: 32,
        ..scene.camera.unwrap()
    };
    let mut solver = Solver::new(&scene, options).unwrap();
    let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
    let mut lub = shader.new_lub();
    let mut snapshots = 0;
    let report = solver.solve_progressive(&shader, &mut lub, 7, |_, _, _| {
        snapshots += 1;
        std::ops::ControlFlow::Continue(())
    });
    assert!(snapshots > 3 && report.balances > 20);
    assert_eq!(
        lub,
        solver.render(&shader),
        "progressive LUB differs from shading once at the end"
    );
}

#[test]
fn view_independence_a_second_camera_needs_no_new_balance() {
    let scene = scenes::scene2();
    let options = SolveOptions::default()
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3);
    let second = Camera {
        position: Vec3::new(0.8, 0.7, 0.9),
        target: Vec3::new(0.3, 0.2, 0.1),
        width: 40,
        height: 30,
        ..scene.camera.unwrap()
    };
    // Solve once with the scene's camera, then shade from the second.
    let mut a = Solver::new(&scene, options).unwrap();
    let first = Shader::new(
        &a.transport(),
        scene.camera.unwrap(),
        ShadeOptions::default(),
    )
    .unwrap();
    let mut lub = first.new_lub();
    a.solve_progressive(&first, &mut lub, 50, |_, _, _| {
        std::ops::ControlFlow::Continue(())
    });
    let later = a.render(&Shader::new(&a.transport(), second, ShadeOptions::default()).unwrap());
    // A full solve made with the second camera from the start.
    let mut b = Solver::new(&scene, options).unwrap();
    let direct = Shader::new(&b.transport(), second, ShadeOptions::default()).unwrap();
    let mut lub_b = direct.new_lub();
    b.solve_progressive(&direct, &mut lub_b, 50, |_, _, _| {
        std::ops::ControlFlow::Continue(())
    });
    assert_eq!(later, lub_b);
    assert!(later.pixels().iter().any(|p| p.max_element() > 0.05));
}

#[test]
fn reconstruction_modes_conserve_the_mean_and_bilinear_is_smoother() {
    let scene = scenes::scene2();
    let options = SolveOptions::default().with_threshold(1e-3);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let camera = Camera {
        width: 96,
        height: 96,
        ..scene.camera.unwrap()
    };
    let render = |recon| {
        solver.render(
            &Shader::new(
                &solver.transport(),
                camera,
                // Reconstruction is how sexels are read: read them.
                ShadeOptions::default()
                    .with_reconstruction(recon)
                    .with_gather(Gather::Beams),
            )
            .unwrap(),
        )
    };
    let (near, bil) = (
        render(Reconstruction::Nearest),
        render(Reconstruction::Bilinear),
    );
    let mean = |l: &fiat::Lub| {
        l.pixels()
            .iter()
            .map(|p| p.as_dvec3().element_sum())
            .sum::<f64>()
            / l.pixels().len() as f64
    };
    // Total variation between horizontal neighbours: a measure of blockiness.
    let tv = |l: &fiat::Lub| {
        let mut t = 0.0;
        for y in 0..l.height() {
            for x in 1..l.width() {
                t += (l.get(x, y) - l.get(x - 1, y)).abs().element_sum() as f64;
            }
        }
        t
    };
    let (mn, mb) = (mean(&near), mean(&bil));
    assert!((mn - mb).abs() < 0.03 * mn, "means {mn} vs {mb}");
    assert!(
        tv(&bil) < tv(&near),
        "bilinear {} vs nearest {}",
        tv(&bil),
        tv(&near)
    );
}

/// Mean radiance (per channel) of the pixels whose visible point satisfies `inside`.
fn mean_radiance(solver: &Solver, shader: &Shader, inside: impl Fn(Vec3) -> bool) -> DVec3 {
    let px = seen(solver, shader, inside);
    assert!(px.len() > 20, "{} pixels", px.len());
    px.iter().map(|(_, l)| *l).sum::<DVec3>() / px.len() as f64
}

#[test]
fn scene2_colour_bleeding_and_symmetry() {
    let scene = scenes::scene2();
    let mut solver = Solver::new(&scene, SolveOptions::default()).unwrap();
    solver.solve();
    let camera = Camera {
        width: 96,
        height: 96,
        ..scene.camera.unwrap()
    };
    let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
    let ceiling =
        |lo: f32, hi: f32| move |p: Vec3| p.y > 0.999 && p.x > lo && p.x < hi && p.z < 0.8;
    let left = mean_radiance(&solver, &shader, ceiling(0.0, 0.25));
    let right = mean_radiance(&solver, &shader, ceiling(0.75, 1.0));
    let redness = |l: DVec3| l.x / l.element_sum();
    let blueness = |l: DVec3| l.z / l.element_sum();
    println!("ceiling near red wall {left:?}, near blue wall {right:?}");
    assert!(
        redness(left) > redness(right) * 1.1,
        "red bleeding: {left:?} vs {right:?}"
    );
    assert!(
        blueness(right) > blueness(left) * 1.1,
        "blue bleeding: {left:?} vs {right:?}"
    );
    // Left-right symmetry of the channel-mean luminance (the red and blue walls have equal
    // albedo sums): halves, and mirrored pixel pairs on average.
    let lub = solver.render(&shader);
    let lum = |x: u32, y: u32| lub.get(x, y).as_dvec3().element_sum() / 3.0;
    let (w, h) = (lub.width(), lub.height());
    let (mut l_half, mut r_half, mut diff) = (0.0, 0.0, 0.0);
    for y in 0..h {
        for x in 0..w / 2 {
            let (a, b) = (lum(x, y), lum(w - 1 - x, y));
            l_half += a;
            r_half += b;
            diff += (a - b).abs();
        }
    }
    println!(
        "halves {l_half:.3} / {r_half:.3}, mean mirrored difference {:.2}%",
        100.0 * diff / (l_half + r_half) * 2.0
    );
    assert!(
        (l_half - r_half).abs() < 0.05 * l_half.max(r_half),
        "halves {l_half} vs {r_half}"
    );
}

#[test]
fn scene1_caustic_in_the_bowl() {
    let glossy = scenes::scene1();
    let mut diffuse = glossy.clone();
    let m = &mut diffuse.materials[0];
    m.kd += m.ks;
    m.ks = Vec3::ZERO;
    let options = SolveOptions::default()
        .with_sexels(2)
        .with_max_depth(4)
        .with_max_objects(8)
        .with_threshold(1e-2);
    let camera = Camera {
        width: 64,
        height: 64,
        ..glossy.camera.unwrap()
    };
    let bottom = |p: Vec3| (p.x * p.x + p.z * p.z).sqrt() < 0.25 && (p.y - 0.02).abs() < 1e-3;
    let measure = |scene: &Scene| {
        let mut solver = Solver::new(scene, options).unwrap();
        solver.solve();
        let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
        let view = solver.light_view();
        let e: Vec<f64> = (0..(64 * 64))
            .filter(|&i| shader.visible(i).is_some_and(|v| bottom(v.point)))
            .map(|i| shader.irradiance_at(&view, i).element_sum())
            .collect();
        assert!(e.len() > 20);
        e.iter().sum::<f64>() / e.len() as f64
    };
    // Irradiance, not radiance: the glossy bottom reflects its own light away from the camera.
    let (g, d) = (measure(&glossy), measure(&diffuse));
    println!("inner bottom irradiance: glossy {g:.4}, diffuse {d:.4}");
    assert!(
        g > d * 1.05,
        "the specular lobe should focus light on the bottom: glossy {g}, diffuse {d}"
    );
}

/// The direct irradiance at `p` (on `tri`, side `m`) by brute force: every emitter of `scene`
/// on a `k x k` grid of sub-triangles, each seen or not along the reference path tracer's own
/// BVH (an independent visibility).
fn direct_by_quadrature(scene: &Scene, p: Vec3, tri: u32, m: Vec3, k: usize) -> DVec3 {
    let tracer = fiat::reference::PathTracer::new(scene).unwrap();
    let mut e = DVec3::ZERO;
    for (i, t) in scene.triangles.iter().enumerate() {
        let ke = scene.materials[t.material as usize].ke.as_dvec3();
        if ke == DVec3::ZERO {
            continue;
        }
        let tri_e = &t.triangle;
        let (normal, area) = (tri_e.normal(), tri_e.area());
        let da = area / (k * k) as f64;
        for q in tri_e.sub_centroids(k) {
            let d = q - p;
            let r = d.length();
            let w = d / r;
            let (cs, ce) = (w.dot(m) as f64, -w.dot(normal) as f64);
            if cs <= 0.0 || ce <= 0.0 {
                continue;
            }
            let ray = fiat::Ray::new(p, w);
            let eps = 1e-5;
            let blocked = tracer
                .bvh()
                .closest(&ray, eps, r - eps, Some(tri))
                .is_some_and(|h| h.triangle != i as u32);
            if !blocked {
                e += ke * (cs * ce * da / (r * r) as f64);
            }
        }
    }
    e
}

#[test]
fn the_final_gathers_one_point_direct_light_is_unbiased() {
    // The final gather's hits estimate direct light from one point of each emitter; over many
    // seeds that estimate must average to the direct irradiance, in the open, in the short
    // block's penumbra and on the tall block's face with the lamp half behind its plane. The
    // visible points' stratified sum must be as close.
    let scene = scenes::cornell_box();
    let options = SolveOptions::default()
        .with_max_depth(2)
        .with_threshold(1e-1);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let view = solver.light_view();
    let tr = &view.transport;
    let open = Vec3::new(0.40, 0.50, 0.05);
    let mut points = vec![
        (open, -Vec3::Y),                                         // floor, open
        (Vec3::new(0.20, 0.50, 0.15), -Vec3::Y),                  // short block's top
        (Vec3::new(0.35, 0.25, 0.01), Vec3::new(0.0, -0.2, 1.0)), // tall block's face: the lamp half behind it
        (Vec3::new(0.05, 0.30, 0.30), -Vec3::X),                  // green wall
    ];
    let hit = |from: Vec3, dir: Vec3| {
        let ray = fiat::Ray::new(from, dir.normalize());
        let (t, leaf, tri) = fiat::shade::ray_intersect(tr, &ray).unwrap();
        let n = tr.facets[tri as usize].normal;
        let m = if n.dot(-ray.dir) > 0.0 { n } else { -n };
        (ray.at(t), leaf, tri, m, -ray.dir)
    };
    // Floor points in the short block's penumbra: a tenth to nine tenths of the open floor's.
    let full = {
        let (p, leaf, tri, m, to_eye) = hit(open, -Vec3::Y);
        view.direct.reflected(tr, leaf, tri, p, m, to_eye).1.x
    };
    let penumbra: Vec<Vec3> = (0..60)
        .map(|i| Vec3::new(0.05 + 0.005 * i as f32, 0.5, 0.04))
        .filter(|&from| {
            let (p, leaf, tri, m, to_eye) = hit(from, -Vec3::Y);
            let e = view.direct.reflected(tr, leaf, tri, p, m, to_eye).1.x;
            p.y < 1e-3 && e > 0.1 * full && e < 0.9 * full
        })
        .collect();
    assert!(penumbra.len() >= 2, "{} penumbra points", penumbra.len());
    points.extend(
        penumbra
            .iter()
            .step_by(penumbra.len() / 2)
            .map(|&p| (p, -Vec3::Y)),
    );
    for &(from, dir) in &points {
        let (p, leaf, tri, m, to_eye) = hit(from, dir);
        let (_, stratified) = view.direct.reflected(tr, leaf, tri, p, m, to_eye);
        let exact = direct_by_quadrature(&scene, p, tri, m, 200);
        let k = 20_000;
        let mean = (0..k)
            .map(|s| view.direct.irradiance_sampled(tr, leaf, tri, p, m, s))
            .sum::<DVec3>()
            / k as f64;
        let err = ((mean - exact).abs() / exact.max_element()).max_element();
        println!(
            "at {p}: one-point mean {mean:.4?}, quadrature {exact:.4?}, shading's {stratified:.4?}"
        );
        assert!(exact.max_element() > 0.0, "at {p}: no direct light to test");
        assert!(err < 0.02, "at {p}: off by {:.2}%", err * 100.0);
        // Shading's own stratified sum for the visible points, penumbrae included.
        let err = ((stratified - exact).abs() / exact.max_element()).max_element();
        assert!(
            err < 0.01,
            "at {p}: shading's sum off by {:.2}%",
            err * 100.0
        );
    }
}

#[test]
fn glossy_furnace_split_over_an_octree_is_shaded_le_over_one_minus_rho() {
    // Issue 13's target for glossy walls: the furnace at depth 3 under the conserving
    // normalisation, at the camera, read as the picture is (the final gather and the
    // cached gather, direct light by shadow rays with the conserving continuous BRDF). With the
    // exact lobe's BRDF in shading the mean read 2.2% dark at every depth, and grazing pixels
    // 10%: it reads a uniform sky as Ks (n+1)/(n+2), and less at grazing. Measured (session
    // 21): final gather mean -0.02%, worst pixel 4.11%; cached -0.03%, 4.03% (at the issue's
    // 64 x 64: 4.24% and 4.09%). Three minutes on one core, most of it the solve and the
    // cached gather's lattice.
    let mut scene = furnace(0.2, 0.4, 20.0, 1.0);
    let camera = Camera {
        position: Vec3::new(0.3, 0.4, 0.7),
        target: Vec3::new(0.8, 0.6, 0.1),
        up: Vec3::Y,
        vfov_deg: 90.0,
        width: 32,
        height: 32,
    };
    scene.camera = Some(camera);
    let options = glossy_options(192, 4)
        .with_max_depth(3)
        .with_threshold(1e-4);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let expect = 1.0 / (1.0 - 0.6);
    for gather in [Gather::Final, Gather::Cached] {
        let shade = ShadeOptions::default().with_gather(gather);
        let shader = Shader::new(&solver.transport(), camera, shade).unwrap();
        let pixels = seen(&solver, &shader, |_| true);
        assert_eq!(pixels.len(), 32 * 32, "every eye ray meets a wall");
        let errs: Vec<f64> = pixels
            .iter()
            .map(|(_, l)| (l.x - expect) / expect)
            .collect();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let worst = errs.iter().fold(0.0f64, |w, e| w.max(e.abs()));
        println!(
            "{gather:?}: mean {:+.2}%, worst pixel {:.2}%",
            mean * 100.0,
            worst * 100.0
        );
        assert!(
            mean.abs() < 0.005,
            "{gather:?}: mean off by {:+.2}%",
            mean * 100.0
        );
        assert!(
            worst < 0.05,
            "{gather:?}: worst pixel off by {:.2}%",
            worst * 100.0
        );
    }
}

#[test]
#[ignore = "not met yet: read raw at depth 3, the glossy furnace's field is 13-24% off"]
fn glossy_furnace_split_over_an_octree_reads_raw_as_le_over_one_minus_rho() {
    // The glossy field itself, read raw (sexels and the surface gather; the picture's gathers
    // are tested above), at depth 3. Measured on 2 cores: at D 192, m 4 the surface gather's
    // worst pixel read -13.0% and +23.8% at two cameras (session 21; 60.0% before the intra
    // reach and the edge fixes); the sexels 82.7% at D 48, m 12 and 29.9% at D 192, m 8
    // (session 16). Diffuse walls at the same settings read far better: glossy light crossing
    // a cell face is lumped by sexel. Run with `--ignored` when working on it.
    for (directions, m, kd, ks, ns) in [(48, 12, 0.2, 0.4, 20.0), (192, 8, 0.2, 0.4, 20.0)] {
        let options = (glossy_options(directions, m)).with_max_depth(3);
        for gather in [Gather::Beams, Gather::Surface] {
            let err = furnace_error(&furnace(kd, ks, ns, 1.0), options, gather);
            println!(
                "D {directions}, m {m}, {gather:?}: worst pixel off by {:.2}%",
                err * 100.0
            );
            assert!(
                err < 0.05,
                "D {directions}, m {m}, {gather:?}: worst pixel off by {:.2}%",
                err * 100.0
            );
        }
    }
}

#[test]
fn option_enums_print_the_names_they_parse() {
    for g in Gather::ALL {
        assert_eq!(g.to_string().parse::<Gather>().unwrap(), g);
    }
    for r in Reconstruction::ALL {
        assert_eq!(r.to_string().parse::<Reconstruction>().unwrap(), r);
    }
    for n in [
        Normalisation::Exact,
        Normalisation::Conserving,
        Normalisation::UpperBound,
    ] {
        assert_eq!(n.to_string().parse::<Normalisation>().unwrap(), n);
    }
    assert_eq!(Gather::default(), Gather::Cached);
    for (field, err) in [
        ("gather", "rays".parse::<Gather>().unwrap_err()),
        (
            "reconstruction",
            "cubic".parse::<Reconstruction>().unwrap_err(),
        ),
        (
            "normalisation",
            "none".parse::<Normalisation>().unwrap_err(),
        ),
    ] {
        let message = err.to_string();
        assert!(message.contains(field), "{field}: {message}");
    }
}

/// The glossy part of the direct light at `p` (normal `m`, seen from `to_eye`) from the
/// emitting square `x in [0, 1], y in [0, 1], z = 0` of radiance 1 facing +z, by a quadrature
/// of its own: midpoints of a grid graded towards the point of the square nearest `p` (cells
/// shrink as `t^3` towards the edge y = 0 and towards x = p.x), so the `1 / r^2` near it is
/// resolved.
fn glossy_direct_by_quadrature(s: &Material, p: Vec3, m: Vec3, to_eye: Vec3) -> f64 {
    let k = 2000;
    let (p, m, to_eye) = (p.as_dvec3(), m.as_dvec3(), to_eye.as_dvec3());
    let n = s.ns as f64;
    // Cells of [0, 1] graded towards `at`: (midpoint, width).
    let graded = |at: f64| -> Vec<(f64, f64)> {
        let mut cells = Vec::new();
        for (length, sign) in [(at, -1.0), (1.0 - at, 1.0)] {
            for j in 0..k {
                let (t0, t1) = (j as f64 / k as f64, (j + 1) as f64 / k as f64);
                let (a, b) = (
                    at + sign * length * t0.powi(3),
                    at + sign * length * t1.powi(3),
                );
                cells.push((0.5 * (a + b), (b - a).abs()));
            }
        }
        cells
    };
    let (xs, ys) = (graded(p.x.clamp(0.0, 1.0)), graded(0.0));
    let mut sum = 0.0;
    for &(y, dy) in ys.iter().filter(|c| c.1 > 0.0) {
        for &(x, dx) in &xs {
            let d = DVec3::new(x, y, 0.0) - p;
            let r2 = d.length_squared();
            let wi = d / r2.sqrt();
            let (cos_s, cos_e) = (wi.dot(m), -wi.z);
            if cos_s <= 0.0 || cos_e <= 0.0 {
                continue;
            }
            let r = 2.0 * wi.dot(m) * m - wi; // mirror of the incoming light about m
            let lobe = r.dot(to_eye).max(0.0).powf(n);
            let f = s.ks.x as f64 * (n + 1.0) / (2.0 * std::f64::consts::PI) * lobe / to_eye.dot(m);
            sum += f * cos_s * cos_e / r2 * dx * dy;
        }
    }
    sum
}

#[test]
fn glossy_direct_light_next_to_an_emitter_is_integrated_by_solid_angle() {
    // A glossy floor meeting an emitting wall, as in a room's corner: points 1-50 mm from the
    // edge, their lobe towards the wall. By area, the emitter's points next to the edge
    // weigh 1 / r^2 and a 12 x 12 grid misses most of the light there (the glossy furnace's
    // corner seams read 30-37% off).
    let mut scene = Scene::new("glossy corner");
    let floor = scene.add_material(Material::glossy(
        "floor",
        Vec3::splat(0.2),
        Vec3::splat(0.3),
        10.0,
    ));
    let wall = scene.add_material(Material::diffuse("wall", Vec3::ZERO).with_emission(Vec3::ONE));
    let p3 = Vec3::new;
    scene.add_quad(
        p3(0., 0., 0.),
        p3(0., 0., 1.),
        p3(1., 0., 1.),
        p3(1., 0., 0.),
        floor,
    );
    scene.add_quad(
        p3(0., 0., 0.),
        p3(1., 0., 0.),
        p3(1., 1., 0.),
        p3(0., 1., 0.),
        wall,
    );
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(1)
        .with_threshold(1e-1);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let view = solver.light_view();
    let tr = &view.transport;
    let material = &scene.materials[floor as usize];
    for gap in [0.001f32, 0.01, 0.05] {
        let p = Vec3::new(0.45, 0.0, gap);
        let eye = Vec3::new(0.5, 0.3, 0.4);
        let ray = fiat::Ray::new(eye, (p - eye).normalize());
        let (t, leaf, tri) = fiat::shade::ray_intersect(tr, &ray).unwrap();
        let at = ray.at(t);
        let to_eye = (eye - at).normalize();
        let (l, e) = view.direct.reflected(tr, leaf, tri, at, Vec3::Y, to_eye);
        // Kd / pi of the irradiance is exact by Lambert's formula; the rest is the lobe's.
        let glossy = l.x - 0.2 / std::f64::consts::PI * e.x;
        let exact = glossy_direct_by_quadrature(material, at, Vec3::Y, to_eye);
        let err = (glossy - exact).abs() / exact;
        println!("{gap} m from the wall: glossy direct {glossy:.5}, quadrature {exact:.5}");
        assert!(exact > 0.01, "the lobe must see the wall");
        assert!(
            err < 0.01,
            "{gap} m from the wall: off by {:.2}%",
            err * 100.0
        );
    }
}

#[test]
fn a_shader_is_refused_by_a_solver_whose_octree_it_was_not_built_for() {
    // Scene 2a and 3a share their geometry (and so their octree); the Cornell box does not.
    let (a, b) = (scenes::scene2a(), scenes::cornell_box());
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_threshold(1e-1);
    let mut solver = Solver::new(&a, options).unwrap();
    solver.solve();
    let other = Solver::new(&b, options).unwrap();
    let camera = Camera {
        width: 8,
        height: 8,
        ..a.camera.unwrap()
    };
    let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
    assert!(shader.fits(&solver.transport()));
    assert!(!shader.fits(&other.transport()));
    assert_eq!(
        other.try_render(&shader).unwrap_err(),
        fiat::FiatError::ShaderMismatch
    );
    // The same scene at another depth has other leaves: refused too.
    let deeper = Solver::new(&a, options.with_max_depth(3)).unwrap();
    assert!(!shader.fits(&deeper.transport()));
    // Another solver of the same scene and settings has the same octree: it fits.
    let mut twin = Solver::new(&a, options).unwrap();
    twin.solve();
    assert!(shader.fits(&twin.transport()));
    assert_eq!(twin.try_render(&shader).unwrap(), solver.render(&shader));
    // Rendering with a shader that does not fit stops with a message saying what to do.
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| other.render(&shader)));
    let payload = caught.expect_err("a mismatched shader must not render");
    let message = payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|m| m.to_string()))
        .unwrap_or_default();
    assert!(message.contains("Shader::new"), "{message}");
}

#[test]
fn a_pixel_across_an_edge_reads_the_part_of_its_area_that_sees_the_surface() {
    // The lit plane seen from above with its edge x = 0.5 crossing pixel column 9 of 10 at a
    // sixth of its width: the view's half-width at the plane is 0.6, so a pixel is 0.12 wide
    // and column 9 spans x = 0.48..0.60. A renderer's pixel is the mean over its area: 1/6 of
    // the plane's radiance there. The interior pixels read the plane's radiance itself.
    // Worked by hand from the geometry, not from the shader.
    let mut scene = lit_plane(0.5, 0.0);
    scene.camera = Some(Camera {
        position: Vec3::new(0.0, 1.5, 0.0),
        target: Vec3::ZERO,
        up: -Vec3::Z,
        vfov_deg: 2.0 * (0.6f32 / 1.5).atan().to_degrees(),
        width: 10,
        height: 10,
    });
    let options = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(0);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    // rho E cos(0) / pi per channel.
    let exact = DVec3::new(1.0, 2.0, 0.5) * (0.5 / std::f64::consts::PI);
    for s in [1, 2, 4, 8, 16] {
        let image = solver
            .shade_with(
                scene.camera.unwrap(),
                ShadeOptions::default().with_pixel_samples(s),
            )
            .unwrap();
        let mut mean = 0.0;
        for y in 3..7 {
            let inside = image.get(5, y).as_dvec3();
            assert!(
                ((inside - exact).abs() / exact).max_element() < 0.01,
                "s = {s}: {inside} against {exact}"
            );
            let edge = image.get(9, y).as_dvec3() / exact;
            // One jittered ray in each of s x s cells: only the column of cells the edge
            // crosses can be wrong, by at most its width.
            let error = (edge - DVec3::splat(1.0 / 6.0)).abs().max_element();
            assert!(
                error <= 1.0 / f64::from(s) + 1e-3,
                "s = {s}, row {y}: {edge} of the plane's radiance, not 1/6"
            );
            mean += edge.x / 4.0;
        }
        if s == 1 {
            assert_eq!(mean, 0.0, "one ray through the centre misses the plane");
        }
        if s == 16 {
            assert!((mean - 1.0 / 6.0).abs() < 0.02, "{mean}");
        }
    }
    assert!(ShadeOptions::default()
        .with_pixel_samples(0)
        .validate()
        .is_err());
    let e = ShadeOptions::default()
        .with_pixel_samples(17)
        .validate()
        .unwrap_err();
    assert!(e.to_string().contains("pixel_samples"), "{e}");
}

/// `lit_plane` at 45 degrees with every vertex normal tilted `tilt_deg` towards the light.
fn tilted_plane(tilt_deg: f32) -> Scene {
    let mut s = lit_plane(0.5, 45.0);
    let t = tilt_deg.to_radians();
    let n = Vec3::new(-t.sin(), t.cos(), 0.0);
    for tri in &mut s.triangles {
        tri.normals = Some([n; 3]);
    }
    s
}

#[test]
fn vertex_normals_shade_a_plane_by_the_cosine_to_the_tilted_normal() {
    let options = SolveOptions::default()
        .with_max_depth(0)
        .with_sexels(4)
        .with_threshold(1e-6);
    // Tilted 20 degrees towards a light 45 degrees off the flat normal: cos 25 degrees; tilted
    // 20 degrees away: cos 65; shaded flat: cos 45.
    for (tilt, angle) in [(20.0f32, 25.0f32), (-20.0, 65.0)] {
        let scene = tilted_plane(tilt);
        for gather in [Gather::Final, Gather::Cached] {
            let (pixels, expect) = plane_interior(&scene, options, gather, 0.5, angle);
            check_plane(&pixels, expect, angle);
        }
        let mut flat = scene.clone();
        flat.flat_normals();
        let (pixels, expect) = plane_interior(&flat, options, Gather::Cached, 0.5, 45.0);
        check_plane(&pixels, expect, 45.0);
        // The reference renderer shades with the same normals: its direct light is exact
        // here (one directional light, nothing to bounce from).
        let tracer = fiat::reference::PathTracer::new(&scene).unwrap();
        let camera = scene.camera.unwrap();
        let mut rng = fiat::reference::sampling::Rng::new(&[7]);
        let i = (camera.height / 2 * camera.width + camera.width / 2) as usize;
        let ray = fiat::reference::camera_ray(&camera, (i % 48) as u32, (i / 48) as u32, 0.5, 0.5);
        let l = tracer.radiance(ray, 4, &mut rng).as_dvec3();
        let (_, expect) = plane_interior(&scene, options, Gather::Cached, 0.5, angle);
        assert!(
            ((l - expect) / expect).abs().max_element() < 1e-4,
            "reference {l} vs {expect}"
        );
    }
}

/// A tube of `segments` flat sides, radius 0.3, along z through the origin, under a
/// directional light; seen from above by `lit_plane`'s camera.
fn tube(segments: usize) -> Scene {
    let mut s = Scene::new("tube");
    let m = s.add_material(Material::diffuse("tube", Vec3::splat(0.6)));
    let at = |j: usize, z: f32| {
        let a = std::f32::consts::TAU * (j % segments) as f32 / segments as f32;
        Vec3::new(0.3 * a.cos(), 0.3 * a.sin(), z)
    };
    for j in 0..segments {
        // Counter-clockwise seen from outside.
        s.add_quad(at(j, -0.6), at(j + 1, -0.6), at(j + 1, 0.6), at(j, 0.6), m);
    }
    s.directional_lights.push(DirectionalLight {
        direction: Vec3::new(0.5, -1.0, -0.3).normalize(),
        irradiance: Vec3::ONE,
    });
    s.camera = lit_plane(0.5, 0.0).camera;
    s
}

#[test]
fn smooth_normals_take_the_facets_off_a_tube_and_agree_with_the_reference() {
    let options = SolveOptions::default()
        .with_max_depth(2)
        .with_sexels(2)
        .with_threshold(1e-2);
    // The row of pixels across the tube's middle, away from its silhouette: radiance.
    let row = |scene: &Scene| {
        let mut solver = Solver::new(scene, options).unwrap();
        solver.solve();
        let camera = scene.camera.unwrap();
        let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
        let lub = solver.render(&shader);
        let y = camera.height / 2;
        (0..camera.width)
            .filter_map(|x| {
                let i = (y * camera.width + x) as usize;
                let v = shader.visible(i)?;
                (v.point.x.abs() < 0.2).then(|| (x, lub.pixels()[i].x as f64))
            })
            .collect::<Vec<_>>()
    };
    // Facets are plateaus with steps between: large second differences. A smooth curve's
    // are small.
    let jump = |r: &[(u32, f64)]| {
        r.windows(3)
            .map(|w| (w[2].1 - 2.0 * w[1].1 + w[0].1).abs())
            .fold(0.0, f64::max)
    };
    let faceted = tube(16);
    assert_eq!(faceted.triangles_with_normals(), 0);
    let mut smooth = faceted.clone();
    smooth.smooth_normals(30.0);
    assert_eq!(smooth.triangles_with_normals(), smooth.triangles.len());
    let (f, s) = (row(&faceted), row(&smooth));
    assert!(f.len() > 20 && f.len() == s.len());
    let (jf, js) = (jump(&f), jump(&s));
    println!("largest second difference along the row: faceted {jf:.4}, smooth {js:.4}");
    assert!(js < jf / 4.0, "faceted {jf}, smooth {js}");
    // Pixel by pixel, the reference renderer's smooth tube (direct light only: a convex tube
    // sees nothing of itself), box-filtered by an 8 x 8 grid over each pixel: FIAT's 2 x 2
    // jittered eye rays are within 2% where the light changes fastest, and unbiased.
    let tracer = fiat::reference::PathTracer::new(&smooth).unwrap();
    let camera = smooth.camera.unwrap();
    let mut rng = fiat::reference::sampling::Rng::new(&[3]);
    let mut signed = 0.0;
    for &(x, l) in &s {
        let k = 8;
        let mut r = 0.0;
        for j in 0..k * k {
            let (jx, jy) = ((j % k) as f32 + 0.5, (j / k) as f32 + 0.5);
            let ray = fiat::reference::camera_ray(
                &camera,
                x,
                camera.height / 2,
                jx / k as f32,
                jy / k as f32,
            );
            r += tracer.radiance(ray, 4, &mut rng).x as f64 / (k * k) as f64;
        }
        assert!(
            (l - r).abs() < 0.02 * r,
            "pixel {x}: fiat {l}, reference {r}"
        );
        signed += (l / r - 1.0) / s.len() as f64;
    }
    println!("mean relative difference to the reference: {signed:.5}");
    assert!(signed.abs() < 2e-3, "mean relative difference {signed}");
}

/// An emitter of radiance 1 filling the half-plane x >= `edge` of z = 0, facing a camera at
/// (0, 0, 5); nothing else.
fn emitter_edge(edge: f32) -> Scene {
    let mut s = Scene::new("edge");
    let lamp = s.add_material(Material::diffuse("lamp", Vec3::ZERO).with_emission(Vec3::ONE));
    let v = Vec3::new;
    s.add_quad(
        v(edge, -3.0, 0.0),
        v(3.0, -3.0, 0.0),
        v(3.0, 3.0, 0.0),
        v(edge, 3.0, 0.0),
        lamp,
    );
    s.camera = Some(Camera {
        position: v(0.0, 0.0, 5.0),
        target: Vec3::ZERO,
        up: Vec3::Y,
        vfov_deg: 40.0,
        width: 32,
        height: 32,
    });
    s
}

#[test]
fn a_pixel_an_emitters_edge_crosses_reads_the_share_it_covers() {
    // The edge's column on the image, worked out by the camera's projection: the emitter
    // covers `c + 1 - u` of each pixel of column `c = floor(u)`. With the counting rays the
    // pixel reads that share to 1/16 (an 8 x 8 grid of centres); the 2 x 2 jittered eye
    // rays alone count it in quarters, a quarter off on average.
    let scene = emitter_edge(0.3);
    let camera = scene.camera.unwrap();
    let (u, _) = camera.image_plane().pixel(0.3, 0.0, 5.0);
    let c = u.floor() as usize;
    let share = (c as f32 + 1.0 - u) as f64;
    assert!(
        share > 0.2 && share < 0.8,
        "the edge crosses the middle of its pixel: {share}"
    );
    let mut solver = Solver::new(&scene, SolveOptions::default().with_max_depth(1)).unwrap();
    solver.solve();
    let mut errors = Vec::new();
    for edge_samples in [8, 0] {
        let options = ShadeOptions::default().with_edge_samples(edge_samples);
        let shader = Shader::new(&solver.transport(), camera, options).unwrap();
        let image = solver.render(&shader);
        let (mut worst, mut sum) = (0.0f64, 0.0f64);
        for y in 0..32 {
            let at = |x: usize| image.pixels()[y * 32 + x].x as f64;
            // The columns beside the edge's are wholly dark and wholly lit.
            assert!(at(c - 1).abs() < 1e-6 && (at(c + 1) - 1.0).abs() < 1e-5);
            let err = (at(c) - share).abs();
            worst = worst.max(err);
            sum += err / 32.0;
        }
        println!(
            "edge samples {edge_samples}: worst {worst:.4}, mean {sum:.4} of the share {share:.3}"
        );
        errors.push((worst, sum));
    }
    assert!(errors[0].0 <= 1.0 / 16.0 + 1e-4, "{errors:?}");
    assert!(errors[1].1 > 0.1, "the eye rays alone: {errors:?}");
}

#[test]
fn edge_samples_above_the_bound_are_refused() {
    let scene = emitter_edge(0.3);
    let solver = Solver::new(&scene, SolveOptions::default().with_max_depth(1)).unwrap();
    let options =
        ShadeOptions::default().with_edge_samples(fiat::core::shade::MAX_EDGE_SAMPLES + 1);
    let err = Shader::new(&solver.transport(), scene.camera.unwrap(), options).unwrap_err();
    assert!(err.to_string().contains("edge_samples"), "{err}");
}

#[test]
fn glossy_light_next_to_a_concave_corner_is_read_where_it_arrives() {
    // Issue 13's glossy furnace (every wall emits Le 1; Kd 0.2, Ks 0.3, n 10; the default exact
    // normalisation), one level of octree. A floor point 1 cm from the corner (1, 0, 0) sees
    // the walls beside it along its glossy lobe: the light those hits reflect towards it (read
    // with the surface gather, as the final gather's hits read it) against the reference path
    // tracer along the same rays. The walls' intra-cell light of a lobe's direction arrives
    // only where the direction meets another wall of the cell; spread over the whole part of
    // the triangle, these hits read 18-24% dark; now 1-6%.
    let scene = furnace(0.2, 0.3, 10.0, 1.0);
    let options = SolveOptions::default()
        .with_max_depth(1)
        .with_threshold(1e-2);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let view = solver.light_view();
    let tr = &view.transport;
    let tracer = fiat::reference::PathTracer::new(&scene).unwrap();
    let p = Vec3::new(0.989, 0.0, 0.052);
    let to_eye = (Vec3::new(0.3, 0.4, 0.7) - p).normalize();
    let mirror = Vec3::new(-to_eye.x, to_eye.y, -to_eye.z);
    let surface = ShadeOptions::default().with_gather(Gather::Surface);
    let mut worst = 0.0f64;
    for (a, b) in [
        (0.0f32, 0.0f32),
        (0.3, 0.0),
        (-0.3, 0.0),
        (0.0, 0.3),
        (0.0, -0.3),
    ] {
        let w = (mirror + Vec3::new(a, b.abs(), b)).normalize();
        let ray = fiat::Ray::new(p + Vec3::Y * 1e-6, w);
        let (t, leaf, tri) = fiat::shade::ray_intersect(tr, &ray).unwrap();
        assert!(t < 0.05, "the ray meets a wall beside the corner");
        let hit = fiat::shade::Visible {
            leaf: leaf as u32,
            triangle: tri,
            point: ray.at(t),
            to_eye: -w,
        };
        // Reflected light only: both sides' emission is Le = 1.
        let fiat = fiat::shade::shade_point(&view, &hit, surface).x - 1.0;
        let k = 20_000;
        let reference = (0..k)
            .map(|s| {
                let mut rng = fiat::reference::sampling::Rng::new(&[13, s]);
                f64::from(tracer.radiance(ray, 256, &mut rng).x)
            })
            .sum::<f64>()
            / k as f64
            - 1.0;
        let err = fiat / reference - 1.0;
        println!(
            "towards {w:.3}: FIAT {fiat:.4}, reference {reference:.4} ({:+.1}%)",
            err * 100.0
        );
        worst = worst.max(err.abs());
    }
    assert!(worst < 0.08, "worst hit off by {:.1}%", worst * 100.0);
}

#[test]
fn the_share_of_a_floor_that_sees_a_wall_along_a_direction_is_its_area_fraction() {
    // A floor [0,1] x [0,1] at y = 0 and an emitting wall at x = 1 (y and z in [0,1]), in one
    // cell. Light travelling along d reaches floor point (x, 0, z) from the wall when the ray
    // back along -d = (a, b, c) (a, b > 0) meets the wall's square: y = b (1 - x) / a <= 1 and
    // z + c (1 - x) / a in [0, 1]. The table's share of the floor for each such direction
    // against that fraction of the floor, counted on a 400 x 400 grid.
    let mut s = Scene::new("corner");
    let floor = s.add_material(Material::diffuse("floor", Vec3::splat(0.5)));
    let wall = s.add_material(Material::diffuse("wall", Vec3::splat(0.5)).with_emission(Vec3::ONE));
    s.add_quad(
        Vec3::ZERO,
        Vec3::Z,
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::X,
        floor,
    );
    s.add_quad(
        Vec3::X,
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 1.0, 1.0),
        Vec3::new(1.0, 1.0, 0.0),
        wall,
    );
    let solver = Solver::new(&s, SolveOptions::default().with_max_depth(0)).unwrap();
    let tr = solver.transport();
    assert_eq!(tr.octree.leaves().len(), 1);
    let leaf = 0u32;
    let mut intra = fiat::kernel::IntraLight::new();
    let mut wanted = Vec::new();
    for d in 0..tr.dirs.len() {
        let back = -tr.dirs.get(d);
        if back.x <= 0.05 || back.y <= 0.05 {
            continue;
        }
        for tri in 0..2u32 {
            let key = fiat::kernel::IntraKey {
                triangle: tri,
                back: tr.dirs.get(d).dot(tr.facets[tri as usize].normal) > 0.0,
                piece: fiat::kernel::IntraKey::WHOLE,
                dir: d as u32,
            };
            intra.insert((leaf, key), DVec3::ONE);
            wanted.push((key, back));
        }
    }
    assert!(wanted.len() > 20);
    let reach = fiat::intra_reach::IntraReach::build(&tr, &intra);
    let (mut worst, mut sum) = (0.0f64, 0.0f64);
    for &(key, back) in &wanted {
        // The floor's two triangles: (0,0,0) (0,0,1) (1,0,1), where x <= z, and the rest.
        let n = 400;
        let (mut seen, mut all) = (0usize, 0usize);
        for i in 0..n {
            for j in 0..n {
                let (x, z) = ((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                if (x <= z) != (key.triangle == 0) {
                    continue;
                }
                all += 1;
                let t = (1.0 - x) / back.x;
                let (y, zw) = (back.y * t, z + back.z * t);
                seen += usize::from(y <= 1.0 && (0.0..=1.0).contains(&zw));
            }
        }
        let exact = seen as f64 / all as f64;
        let share = f64::from(reach.share(leaf, key).unwrap());
        worst = worst.max((share - exact).abs());
        sum += (share - exact).abs();
    }
    let mean = sum / wanted.len() as f64;
    println!(
        "{} bins: share off by {mean:.4} on average, {worst:.4} at worst",
        wanted.len()
    );
    assert!(mean < 0.03 && worst < 0.1, "mean {mean}, worst {worst}");
}
