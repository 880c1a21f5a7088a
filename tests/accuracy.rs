//! FIAT against independent answers: the closed furnace split over an octree, and
//! scene 2a and the Cornell boxes against the reference path tracer, so that a change that
//! brings the dark bias back fails here.

mod common;

use fiat::glam::{DVec3, Vec3};
use fiat::reference::{compare, PathTracer, ReferenceOptions};
use fiat::{scenes, Camera, Gather, Material, Scene, ShadeOptions, Shader, SolveOptions, Solver};

/// The closed unit cube, all 12 triangles emitting `Le = 1` inward with `Kd = 0.5`: the exact
/// radiance is 2 everywhere. A camera inside, looking across the cube.
fn furnace() -> Scene {
    let mut s = common::closed_box(0.5, 1.0);
    for m in &mut s.materials {
        *m = Material::diffuse(&m.name, Vec3::splat(0.5)).with_emission(Vec3::ONE);
    }
    s.camera = Some(Camera {
        position: Vec3::new(0.3, 0.4, 0.7),
        target: Vec3::new(0.8, 0.6, 0.1),
        up: Vec3::Y,
        vfov_deg: 90.0,
        width: 64,
        height: 64,
    });
    s
}

fn render(solver: &Solver, camera: Camera, gather: Gather) -> Vec<DVec3> {
    // The references of this file cast one ray through each pixel's centre; so does FIAT
    // here, so that both images see the same points and only the light differs.
    let options = ShadeOptions::default()
        .with_gather(gather)
        .with_pixel_samples(1);
    let shader = Shader::new(&solver.transport(), camera, options).unwrap();
    solver
        .render(&shader)
        .pixels()
        .iter()
        .map(|p| p.as_dvec3())
        .collect()
}

#[test]
fn furnace_split_over_an_octree_reads_what_arrived() {
    let scene = furnace();
    let options = SolveOptions::default().with_threshold(1e-4);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    assert!(
        solver.octree().leaves().len() > 50,
        "depth 3 splits the cube"
    );
    let camera = scene.camera.unwrap();
    let stats = |px: &[DVec3]| {
        let mean = px.iter().map(|p| p.x).sum::<f64>() / px.len() as f64;
        let worst = px
            .iter()
            .map(|p| (p.x - 2.0).abs() / 2.0)
            .fold(0.0, f64::max);
        (mean, worst)
    };
    let (mean, worst) = stats(&render(&solver, camera, Gather::Surface));
    let (sexels, _) = stats(&render(&solver, camera, Gather::Beams));
    println!(
        "furnace depth 3: surface gather mean {mean:.4}, worst pixel {:.1}%; sexels {sexels:.4}",
        worst * 100.0
    );
    assert!((mean - 2.0).abs() < 0.005 * 2.0, "mean {mean}, exact 2");
    // Issue 13 asks for every pixel within 5%; the cell-scale lumps of the bounced light are
    // still up to 9% here (docs/accuracy.md). This bound keeps them from growing.
    assert!(worst < 0.10, "worst pixel {:.1}% off", worst * 100.0);
    // The final gather reads each pixel's bounced light from the many surfaces its rays meet:
    // the lumps average out (within 5% for every pixel).
    let (fg_mean, fg_worst) = stats(&render(&solver, camera, Gather::Final));
    println!(
        "furnace depth 3: final gather mean {fg_mean:.4}, worst pixel {:.1}%",
        fg_worst * 100.0
    );
    assert!(
        (fg_mean - 2.0).abs() < 0.005 * 2.0,
        "final gather mean {fg_mean}, exact 2"
    );
    assert!(
        fg_worst < 0.05,
        "final gather worst pixel {:.1}% off",
        fg_worst * 100.0
    );
    // The same gather made once at a lattice on each wall and interpolated: as exact.
    let (c_mean, c_worst) = stats(&render(&solver, camera, Gather::Cached));
    println!(
        "furnace depth 3: cached gather mean {c_mean:.4}, worst pixel {:.1}%",
        c_worst * 100.0
    );
    assert!(
        (c_mean - 2.0).abs() < 0.005 * 2.0,
        "cached gather mean {c_mean}, exact 2"
    );
    assert!(
        c_worst < 0.05,
        "cached gather worst pixel {:.1}% off",
        c_worst * 100.0
    );
    // The paper's reading is measurably dark on the same field: the test can tell them apart
    // (with the first flight shot it reads the bounced light only, direct light exact: 1.966).
    assert!(sexels < 2.0 * 0.99, "sexels mean {sexels}");
}

#[test]
fn scene2a_stays_close_to_the_reference() {
    let scene = scenes::scene2a();
    let mut camera = scene.camera.unwrap();
    (camera.width, camera.height) = (64, 64);
    let mut solver = Solver::new(&scene, SolveOptions::default()).unwrap();
    solver.solve();
    let tracer = PathTracer::new(&scene).unwrap();
    let reference = tracer
        .render(
            &camera,
            ReferenceOptions {
                samples_per_half: 64,
                ..ReferenceOptions::default()
            },
        )
        .unwrap();
    let (w, h) = (64, 64);
    let r = reference.mean();
    let noise = compare::noise(&reference.half(0), &reference.half(1), w, h, 16);
    assert!(noise < 0.01, "reference noise {noise}");
    for gather in [Gather::Final, Gather::Cached] {
        let fiat = render(&solver, camera, gather);
        let block = compare::block_l1(&fiat, &r, w, h, 16);
        let ratio = material_sums(&scene, &camera, &fiat, &r);
        println!(
            "scene2a 64x64, {gather}: block L1 {:.2}%, reference noise {:.2}%",
            block * 100.0,
            noise * 100.0
        );
        // The bounds: the final gather measured 0.53% and 0.996-1.005 here.
        assert!(block < 0.015, "{gather}: block L1 {:.2}%", block * 100.0);
        for (m, (f, r)) in scene.materials.iter().zip(&ratio) {
            if r.element_sum() > 0.0 {
                let q = f.element_sum() / r.element_sum();
                println!("  {}: {q:.3}", m.name);
                assert!(
                    (q - 1.0).abs() < 0.02,
                    "{gather}, {}: FIAT / reference {q:.3}",
                    m.name
                );
            }
        }
    }
}

#[test]
fn the_surface_light_replays_exactly_the_incident_power() {
    // Every beam's balanced power, traced again along the balancer's own rays, plus the
    // intra-cell light, is the power the budget booked as arriving on surfaces.
    // The Cornell box one level shallower, to keep the suite quick: blocks still cut its cells.
    let shallow = SolveOptions::default().with_max_depth(2);
    for (scene, options) in [
        (furnace(), SolveOptions::default()),
        (scenes::cornell_box(), shallow),
    ] {
        let mut solver = Solver::new(&scene, options).unwrap();
        solver.solve();
        let (tr, gathered) = (solver.transport(), solver.field().gathered());
        let surface = fiat::kernel::SurfaceLight::build(&tr, |k| gathered[k], tr.layout.sexels());
        let intra: DVec3 = solver.intra_light().values().copied().sum();
        let replayed = surface.power() + intra;
        let incident = solver.budget().incident;
        let gap = ((replayed - incident).abs() / incident).max_element();
        println!(
            "{}: replayed {replayed:?}, incident {incident:?}",
            scene.name
        );
        assert!(gap < 1e-6, "{}: replay off by {gap:e}", scene.name);
    }
}

/// Per material, (FIAT, reference) radiance summed over the pixels whose reference eye ray
/// meets it: the reference's own visibility decides, so FIAT's shading is what differs.
fn material_sums(
    scene: &Scene,
    camera: &Camera,
    fiat: &[DVec3],
    r: &[DVec3],
) -> Vec<(DVec3, DVec3)> {
    let tracer = PathTracer::new(scene).unwrap();
    let w = camera.width as usize;
    let mut ratio = vec![(DVec3::ZERO, DVec3::ZERO); scene.materials.len()];
    for i in 0..fiat.len() {
        let ray = fiat::reference::camera_ray(camera, (i % w) as u32, (i / w) as u32, 0.5, 0.5);
        if let Some(hit) = tracer.bvh().closest(&ray, 0.0, f32::INFINITY, None) {
            let m = scene.triangles[hit.triangle as usize].material as usize;
            ratio[m].0 += fiat[i];
            ratio[m].1 += r[i];
        }
    }
    ratio
}

/// (surface gather, final gather) readings of material `name` in `scene` at 64 x 64, depth 2
/// (one level shallower than the default keeps the suite quick): (FIAT / reference mean
/// radiance of the material, block L1 of the whole image).
fn near_field(scene: &Scene, name: &str) -> [(f64, f64); 3] {
    let mut camera = scene.camera.unwrap();
    (camera.width, camera.height) = (64, 64);
    let options = SolveOptions::default().with_max_depth(2);
    let mut solver = Solver::new(scene, options).unwrap();
    solver.solve();
    let reference = PathTracer::new(scene)
        .unwrap()
        .render(
            &camera,
            ReferenceOptions {
                samples_per_half: 128,
                ..ReferenceOptions::default()
            },
        )
        .unwrap();
    let r = reference.mean();
    let noise = compare::noise(&reference.half(0), &reference.half(1), 64, 64, 16);
    assert!(noise < 0.01, "reference noise {noise}");
    let block = scene.materials.iter().position(|m| m.name == name).unwrap();
    [Gather::Surface, Gather::Final, Gather::Cached].map(|gather| {
        let fiat = render(&solver, camera, gather);
        let (f, r_m) = material_sums(scene, &camera, &fiat, &r)[block];
        let q = f.element_sum() / r_m.element_sum();
        let l1 = compare::block_l1(&fiat, &r, 64, 64, 16);
        println!(
            "{} {gather:?}: {name} {q:.3}, block L1 {:.2}% (reference noise {:.2}%)",
            scene.name,
            l1 * 100.0,
            noise * 100.0
        );
        (q, l1)
    })
}

#[test]
fn the_final_gather_lights_the_tall_block_of_the_cornell_box() {
    // The tall block's faces get their bounced light from the floor and the short block a
    // sexel or two away: read from the surface light, that near-field transfer came through
    // sexels and directions and the block read 6-8% dark (3% since session 33); gathered along
    // exact rays it is the reference's.
    let [(surface, surface_l1), (fg, fg_l1), (cached, cached_l1)] =
        near_field(&scenes::cornell_box(), "tall block");
    assert!((fg - 1.0).abs() < 0.03, "final gather: tall block {fg:.3}");
    // The same gather from the lattice, interpolated across the block's faces.
    assert!(
        (cached - 1.0).abs() < 0.03,
        "cached gather: tall block {cached:.3}"
    );
    assert!(
        cached_l1 < surface_l1,
        "cached gather block L1 {cached_l1} vs {surface_l1}"
    );
    assert!(
        fg_l1 < surface_l1,
        "final gather block L1 {fg_l1} vs {surface_l1}"
    );
    // The surface reading is measurably dark there (below 0.96 until the floor's patches
    // beside the block stopped merging hits from under it, session 33; 0.97 since): the
    // final gather reads it closer.
    assert!(surface < 0.99, "surface gather: tall block {surface:.3}");
    assert!(
        (fg - 1.0).abs() < (surface - 1.0).abs(),
        "final gather {fg:.3} no closer than the surface gather {surface:.3}"
    );
}

#[test]
fn the_final_gather_reflects_the_glossy_block_by_its_lobe() {
    // The glossy block (Ks 0.6, n 30) reflects mostly along its lobe: the final gather samples
    // the lobe as well as the cosine and weighs them by the balance heuristic.
    let [(surface, surface_l1), (fg, fg_l1), (cached, cached_l1)] =
        near_field(&scenes::cornell_glossy(), "glossy block");
    // The diffuse part from the lattice, the lobe along its own rays: as close.
    assert!(
        (cached - 1.0).abs() < 0.03,
        "cached gather: glossy block {cached:.3}"
    );
    assert!(
        cached_l1 < surface_l1,
        "cached gather block L1 {cached_l1} vs {surface_l1}"
    );
    assert!(
        (fg - 1.0).abs() < 0.03,
        "final gather: glossy block {fg:.3}"
    );
    assert!(
        fg_l1 < surface_l1,
        "final gather block L1 {fg_l1} vs {surface_l1}"
    );
    // Below 0.96 before session 33's divided patches, 0.98 since.
    assert!(surface < 0.99, "surface gather: glossy block {surface:.3}");
    assert!(
        (fg - 1.0).abs() < (surface - 1.0).abs(),
        "final gather {fg:.3} no closer than the surface gather {surface:.3}"
    );
}

#[test]
fn several_eye_rays_a_pixel_are_closer_to_a_picture_that_averages_each_pixel() {
    // A converged renderer's pixel is the mean over its area. Against such a reference, one
    // eye ray through the centre mis-reads every silhouette (scene 2a's walls end against the
    // open front); 2 x 2 jittered rays a pixel read them as the reference does.
    let scene = scenes::scene2a();
    let mut camera = scene.camera.unwrap();
    (camera.width, camera.height) = (64, 64);
    let mut solver = Solver::new(&scene, SolveOptions::default().with_max_depth(2)).unwrap();
    solver.solve();
    let reference = PathTracer::new(&scene)
        .unwrap()
        .render(
            &camera,
            ReferenceOptions {
                samples_per_half: 128,
                antialias: true,
                ..ReferenceOptions::default()
            },
        )
        .unwrap();
    let r = reference.mean();
    let noise = compare::noise(&reference.half(0), &reference.half(1), 64, 64, 16);
    assert!(noise < 0.01, "reference noise {noise}");
    let l1 = |s: u32| {
        let options = ShadeOptions::default().with_pixel_samples(s);
        let image = solver.shade_with(camera, options).unwrap();
        let fiat: Vec<DVec3> = image.pixels().iter().map(|p| p.as_dvec3()).collect();
        compare::block_l1(&fiat, &r, 64, 64, 16)
    };
    let (one, four) = (l1(1), l1(2));
    println!(
        "scene2a 64x64 against an area-averaged reference: block L1 {:.2}% one ray, {:.2}% 2 x 2 (noise {:.2}%)",
        one * 100.0,
        four * 100.0,
        noise * 100.0
    );
    assert!(four < 0.8 * one, "2 x 2 rays {four} against one ray {one}");
}
