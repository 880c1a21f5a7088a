//! Accuracy against an independent answer (docs/design.md section 8): for each scene, FIAT's image and the
//! reference path tracer's (`fiat-reference`, cached), and the errors between them.
//!
//! `cargo run --release --example accuracy -- --scenes scene2a,cornell` prints, per scene, the
//! relative L1 of 16x16 block means (sum over blocks and RGB of |F_b - R_b| over the sum of
//! R_b), the per-pixel relative L1, the FIAT / reference ratio of the mean radiance of every
//! material group (pixels whose centre sees it), and the reference's own noise (the same
//! block L1 between its two independent halves, halved: the expected error of their mean).
//! It writes `NAME-fiat.png`, `NAME-reference.png` and `NAME-error.png` (false colour: blue
//! where FIAT is darker, red where brighter, full at 25%) into `--out`.

use clap::Parser;

#[path = "shared/solve_args.rs"]
mod solve_args;
use fiat::output::{read_exr, write_exr, write_png};
use fiat::reference::{compare, PathTracer, ReferenceImage, ReferenceOptions};
use fiat::Shader;
use fiat::{glam::DVec3, glam::Vec3, Camera, Lub, Scene};
use solve_args::SolveArgs;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "Compare FIAT's images with a reference path tracer")]
struct Args {
    /// Scenes: built-in names or .json files, comma separated.
    #[arg(long, default_value = "scene2a", value_delimiter = ',')]
    scenes: Vec<String>,
    /// Image width and height, 1..=32768 (default: the scene camera's).
    #[arg(long, value_parser = solve_args::image_side)]
    size: Option<u32>,
    /// Reference paths per pixel in each of its two halves (1..=2^30).
    #[arg(long, default_value_t = 256, value_parser = solve_args::count)]
    spp: u32,
    /// The reference's pixels: `area` (eye rays jittered over each pixel, a box filter, as a
    /// converged renderer's picture) or `centre` (one point a pixel, the centre). Default:
    /// `area` when FIAT casts several eye rays a pixel (`--pixel-samples` above 1, the
    /// default), `centre` for one.
    #[arg(long, value_parser = ["area", "centre"])]
    reference_pixels: Option<String>,
    /// Folder of cached reference images (keyed by scene, camera and reference settings).
    #[arg(long, default_value = "target/accuracy-cache")]
    cache: PathBuf,
    /// Folder for the images.
    #[arg(long, default_value = "target/accuracy")]
    out: PathBuf,
    /// Also compare, per material, the power arriving on its surfaces: FIAT's (the beams'
    /// deposits and the intra-cell light) against the reference's (irradiance integrated over
    /// each triangle, `N` points a triangle, both sides): where the light goes, apart from how
    /// it is read.
    #[arg(long, value_name = "N", value_parser = solve_args::count)]
    incident: Option<u32>,
    /// Write one JSON record per scene to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    solve: SolveArgs,
}

/// FNV-1a over the bits of everything that determines a reference image.
fn fingerprint(scene: &Scene, camera: &Camera, o: &ReferenceOptions) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    };
    let v = |eat: &mut dyn FnMut(u64), v: Vec3| {
        for c in v.to_array() {
            eat(c.to_bits() as u64);
        }
    };
    for t in &scene.triangles {
        for p in t.triangle.v {
            v(&mut eat, p);
        }
        eat(t.material as u64);
        // Vertex normals change the picture (a scene without them keeps its old key).
        for n in t.normals.iter().flatten() {
            v(&mut eat, *n);
        }
    }
    for m in &scene.materials {
        for c in [m.kd, m.ks, m.ke] {
            v(&mut eat, c);
        }
        eat(m.ns.to_bits() as u64);
    }
    for l in &scene.directional_lights {
        v(&mut eat, l.direction);
        v(&mut eat, l.irradiance);
    }
    for c in [camera.position, camera.target, camera.up] {
        v(&mut eat, c);
    }
    eat(camera.vfov_deg.to_bits() as u64);
    eat(camera.width as u64);
    eat(camera.height as u64);
    eat(o.samples_per_half as u64);
    eat(o.seed);
    eat(o.max_bounces as u64);
    eat(o.antialias as u64);
    eat(1); // version of the reference renderer's output
    h
}

/// The two halves of the reference, from the cache or rendered (then cached). `antialias`:
/// eye rays jittered over each pixel (a box filter), to compare with FIAT's pixels of several
/// eye rays; otherwise through pixel centres, as FIAT's one ray a pixel.
fn reference(
    scene: &Scene,
    camera: &Camera,
    spp: u32,
    antialias: bool,
    cache: &Path,
) -> Result<([Lub; 2], f64), Box<dyn std::error::Error>> {
    let options = ReferenceOptions {
        samples_per_half: spp,
        antialias,
        ..ReferenceOptions::default()
    };
    let key = fingerprint(scene, camera, &options);
    let file = |h: usize| cache.join(format!("{}-{key:016x}-{h}.exr", scene.name));
    if file(0).exists() && file(1).exists() {
        let halves = [read_exr(&file(0))?, read_exr(&file(1))?];
        for h in &halves {
            if (h.width(), h.height()) != (camera.width, camera.height) {
                return Err(format!(
                    "{}: cached reference is {}x{}, the FIAT image {}x{}",
                    file(0).display(),
                    h.width(),
                    h.height(),
                    camera.width,
                    camera.height
                )
                .into());
            }
        }
        return Ok((halves, 0.0));
    }
    let start = Instant::now();
    let image: ReferenceImage = PathTracer::new(scene)?.render(camera, options)?;
    let secs = start.elapsed().as_secs_f64();
    std::fs::create_dir_all(cache).map_err(|e| format!("{}: {e}", cache.display()))?;
    let halves = [0, 1].map(|h| {
        let mut lub = Lub::new(camera.width, camera.height);
        for (d, s) in lub.pixels_mut().iter_mut().zip(image.half(h)) {
            *d = s.as_vec3();
        }
        lub
    });
    for (h, lub) in halves.iter().enumerate() {
        write_exr(lub, &file(h))?;
    }
    Ok((halves, secs))
}

/// Power arriving per material: FIAT's (surface light and intra-cell light) and the
/// reference's (irradiance integrated over each triangle by `n` stratified points, both sides,
/// 16 paths a point).
fn incident(
    scene: &Scene,
    solver: &fiat::Solver,
    tracer: &PathTracer,
    n: u32,
) -> Vec<(String, DVec3, DVec3)> {
    use fiat::reference::sampling::{uniform_triangle, Rng};
    let mut out: Vec<(String, DVec3, DVec3)> = scene
        .materials
        .iter()
        .map(|m| (m.name.clone(), DVec3::ZERO, DVec3::ZERO))
        .collect();
    // All the light the beams brought (first flight included), replayed as shading replays it.
    let (tr, field) = (solver.transport(), solver.field());
    let (pending, gathered) = (field.pending(), field.gathered());
    let surface =
        fiat::kernel::SurfaceLight::build(&tr, |k| pending[k] + gathered[k], tr.layout.sexels());
    for (_, plane, _, _, p) in surface.planes() {
        out[scene.triangles[plane as usize].material as usize].1 += p;
    }
    for (&(_, key), &p) in solver.intra_light() {
        out[scene.triangles[key.triangle as usize].material as usize].1 += p;
    }
    let side = (n as f64).sqrt().ceil() as u32;
    for (i, t) in scene.triangles.iter().enumerate() {
        let nrm = t.triangle.normal();
        let mut sum = DVec3::ZERO;
        let mut count = 0u64;
        for a in 0..side {
            for b in 0..side {
                for (k, m) in [nrm, -nrm].into_iter().enumerate() {
                    for s in 0..16u64 {
                        let mut rng = Rng::new(&[7, i as u64, (a * side + b) as u64, k as u64, s]);
                        let (u, v) = uniform_triangle(
                            (a as f32 + rng.uniform()) / side as f32,
                            (b as f32 + rng.uniform()) / side as f32,
                        );
                        let p = t.triangle.point(u, v);
                        sum += tracer.irradiance(p, m, i as u32, 256, &mut rng).as_dvec3();
                    }
                }
                count += 16;
            }
        }
        out[t.material as usize].2 += sum / count as f64 * t.triangle.area();
    }
    out
}

/// False colour of the relative error `e`: blue below zero, red above, full at +-25%.
fn false_colour(e: f64) -> Vec3 {
    let t = (e / 0.25).clamp(-1.0, 1.0) as f32;
    if t < 0.0 {
        Vec3::new(1.0 + t, 1.0 + t, 1.0)
    } else {
        Vec3::new(1.0, 1.0 - t, 1.0 - t)
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.solve.normalisation == fiat::Normalisation::Conserving {
        // Conserving changes the BRDF itself (a lobe scaled to send Ks at every angle): the
        // reference renders the exact one, so the two images would differ by design.
        return Err(
            "--normalisation conserving: the reference renders the exact BRDF \
                    (docs/design.md section 6); compare exact or upper-bound"
                .into(),
        );
    }
    let shade = args.solve.shade_options();
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    if let Some(path) = &args.json {
        let folder = path.parent().filter(|p| !p.as_os_str().is_empty());
        if folder.is_some_and(|f| !f.is_dir()) {
            return Err(format!("--json: the folder of {} does not exist", path.display()).into());
        }
    }
    let mut records = Vec::new();
    for name in &args.scenes {
        let mut scene = fiat::io::scene_by_name_or_file(name)?;
        args.solve.apply_normals(&mut scene);
        let mut camera = scene
            .camera
            .ok_or_else(|| format!("{name}: the scene has no camera"))?;
        if let Some(s) = args.size {
            (camera.width, camera.height) = (s, s);
        }
        camera.validate()?;
        // The FIAT image and the reference's two halves (f32 RGB) with their f64 copies.
        let mut plan = fiat::MemoryPlan::for_image(&camera, &args.solve.shade_options());
        plan.add_shading(
            &scene,
            &args.solve.solve_options(),
            &args.solve.shade_options(),
        );
        let pixels = u64::from(camera.width) * u64::from(camera.height);
        plan.add(
            "the reference's halves and their copies",
            format!("--size {}", camera.width),
            pixels * (2 * 12 + 4 * 24),
        );
        let options = args
            .solve
            .solve_options_within(&plan, "--size")
            .map_err(|e| format!("{name}: {e}"))?;
        let start = Instant::now();
        let mut strategy = fiat::parallel::by_name(&args.solve.strategy, args.solve.threads)?;
        let mut solver = fiat::parallel::solver(&scene, options, strategy.as_mut())?;
        let shader = Shader::new(&solver.transport(), camera, shade)?;
        fiat::parallel::solve(&mut solver, strategy.as_mut())?;
        let lub = solver.render(&shader);
        let fiat_secs = start.elapsed().as_secs_f64();
        let antialias = match args.reference_pixels.as_deref() {
            Some(p) => p == "area",
            None => shade.pixel_samples > 1,
        };
        let (halves, ref_secs) = reference(&scene, &camera, args.spp, antialias, &args.cache)?;
        let (w, h) = (camera.width as usize, camera.height as usize);
        let f: Vec<DVec3> = lub.pixels().iter().map(|p| p.as_dvec3()).collect();
        let ha: Vec<DVec3> = halves[0].pixels().iter().map(|p| p.as_dvec3()).collect();
        let hb: Vec<DVec3> = halves[1].pixels().iter().map(|p| p.as_dvec3()).collect();
        let r: Vec<DVec3> = ha.iter().zip(&hb).map(|(a, b)| 0.5 * (*a + *b)).collect();
        let block = compare::block_l1(&f, &r, w, h, 16);
        let noise = compare::noise(&ha, &hb, w, h, 16);
        let pixel = compare::pixel_l1(&f, &r);
        // Material groups by the reference's own visibility (its BVH, pixel centres).
        let tracer = PathTracer::new(&scene)?;
        let mut groups: Vec<(String, DVec3, DVec3, usize)> = Vec::new();
        let mut error = Lub::new(camera.width, camera.height);
        for i in 0..w * h {
            let ray =
                fiat::reference::camera_ray(&camera, (i % w) as u32, (i / w) as u32, 0.5, 0.5);
            let lum = |c: DVec3| c.dot(DVec3::new(0.2126, 0.7152, 0.0722));
            let rel = (lum(f[i]) - lum(r[i])) / lum(r[i]).max(1e-6);
            error.pixels_mut()[i] = false_colour(rel);
            let Some(hit) = tracer.bvh().closest(&ray, 0.0, f32::INFINITY, None) else {
                continue;
            };
            let m = &scene.materials[scene.triangles[hit.triangle as usize].material as usize];
            match groups.iter_mut().find(|g| g.0 == m.name) {
                Some(g) => {
                    g.1 += f[i];
                    g.2 += r[i];
                    g.3 += 1;
                }
                None => groups.push((m.name.clone(), f[i], r[i], 1)),
            }
        }
        let ratios: Vec<(String, f64, usize)> = groups
            .iter()
            .map(|(n, fs, rs, c)| {
                (
                    n.clone(),
                    fs.element_sum() / rs.element_sum().max(1e-30),
                    *c,
                )
            })
            .collect();
        println!(
            "{}: block L1 {:.2}%, pixel L1 {:.2}%, reference noise {:.2}% ({} spp), FIAT {:.1} s{}",
            scene.name,
            100.0 * block,
            100.0 * pixel,
            100.0 * noise,
            2 * args.spp,
            fiat_secs,
            if ref_secs > 0.0 {
                format!(", reference {ref_secs:.1} s")
            } else {
                ", reference cached".into()
            }
        );
        let line: Vec<String> = ratios
            .iter()
            .map(|(n, q, c)| format!("{n} {q:.3} ({c} px)"))
            .collect();
        println!("  FIAT / reference by material: {}", line.join(", "));
        if let Some(n) = args.incident {
            let rows = incident(&scene, &solver, &tracer, n);
            let line: Vec<String> = rows
                .iter()
                .filter(|r| r.2.element_sum() > 0.0)
                .map(|(m, f, r)| format!("{m} {:.3}", f.element_sum() / r.element_sum()))
                .collect();
            println!("  incident power FIAT / reference: {}", line.join(", "));
        }
        let mut reference_lub = Lub::new(camera.width, camera.height);
        for (d, s) in reference_lub.pixels_mut().iter_mut().zip(&r) {
            *d = s.as_vec3();
        }
        let stem = scene.name.replace(['/', ' '], "_");
        write_png(&lub, &args.out.join(format!("{stem}-fiat.png")), 1.0)?;
        write_png(
            &reference_lub,
            &args.out.join(format!("{stem}-reference.png")),
            1.0,
        )?;
        write_png(&error, &args.out.join(format!("{stem}-error.png")), 1.0)?;
        records.push(serde_json::json!({
            "scene": scene.name,
            "directions": options.directions,
            "sexels": options.sexels,
            "max_depth": options.max_depth,
            "threshold": options.threshold,
            "normalisation": options.normalisation.name(),
            "width": camera.width,
            "height": camera.height,
            "block_l1": block,
            "pixel_l1": pixel,
            "reference_noise": noise,
            "reference_spp": 2 * args.spp,
            "reference_pixels": if antialias { "area" } else { "centre" },
            "pixel_samples": shade.pixel_samples,
            "fiat_seconds": fiat_secs,
            "groups": ratios.iter().map(|(n, q, c)| serde_json::json!({"material": n, "ratio": q, "pixels": c})).collect::<Vec<_>>(),
        }));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&records)?)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn main() {
    solve_args::run_or_exit(run);
}
