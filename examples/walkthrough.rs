//! FIAT's case against a path tracer: solve a scene once, then shade `--views` views along a
//! camera path through it, and print what each part cost (issue 14). The solved light does not
//! depend on the camera, so every view after the solve costs only its shading.
//!
//! `cargo run --release --example walkthrough -- --scene scene2` writes `walkthrough/frame-NNNN.png`
//! and `walkthrough/walkthrough.png`, an animated PNG (APNG) that browsers and most image viewers
//! play, and prints the solve time, the time per view (its eye rays and its shading apart) and the
//! total. `--reference` also times the repository's path tracer (`fiat::reference`) on the same
//! views, at the number of samples a pixel that brings its own noise (block L1 of 16 x 16 pixel
//! means, from its two independent halves) under `--reference-error` percent on the first view.
//!
//! The path: the scene camera's eye swings about the point it looks at, by up to `--swing`
//! degrees either side about the camera's up axis, and moves towards that point and back (to
//! `--dolly` of its distance), one loop over the views; an eye that starts inside the scene's
//! bounding box stays inside it.
//!
//! Flags are checked when they are parsed and the output folder before the solve (errors name
//! the flag; exit status 1); the solve and shading flags are `render`'s.

use clap::Parser;

// Shared with `render`, which uses all of them; this example uses some.
#[allow(dead_code)]
#[path = "shared/outputs.rs"]
mod outputs;
#[allow(dead_code)]
#[path = "shared/solve_args.rs"]
mod solve_args;
use fiat::geometry::Aabb;
use fiat::glam::{Quat, Vec3};
use fiat::output::to_srgb8;
use fiat::reference::{compare, PathTracer, ReferenceImage, ReferenceOptions};
use fiat::{Camera, MemoryPlan, Solver};
use solve_args::{image_side, SolveArgs};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "Solve a scene once with FIAT, then shade views along a camera path")]
struct Args {
    /// Built-in scene (as `render` lists them) or a scene file: .json (with its OBJ), .gltf,
    /// .glb or .obj.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Views along the path (1..=10000).
    #[arg(long, default_value_t = 100, value_parser = views)]
    views: u32,
    /// Width of each view, 1..=32768.
    #[arg(long, default_value_t = 256, value_parser = image_side)]
    width: u32,
    /// Height of each view, 1..=32768.
    #[arg(long, default_value_t = 256, value_parser = image_side)]
    height: u32,
    /// Folder for the frames and the animation (created; its parent must exist).
    #[arg(long, default_value = "walkthrough")]
    out: PathBuf,
    /// Write only the animation, not one PNG a frame.
    #[arg(long)]
    no_frames: bool,
    /// Frames a second of the animation (1..=120).
    #[arg(long, default_value_t = 25, value_parser = fps)]
    fps: u32,
    /// Radiance that maps to white is 1 / exposure (finite, > 0).
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    exposure: f32,
    /// Largest swing of the eye about the point it looks at, degrees (0..=90).
    #[arg(long, default_value_t = 25.0, value_parser = swing)]
    swing: f32,
    /// Nearest the eye comes to the point it looks at, as a fraction of its distance in the
    /// scene camera (in (0, 1]).
    #[arg(long, default_value_t = 0.6, value_parser = dolly)]
    dolly: f32,
    /// Also time the reference path tracer on the same views.
    #[arg(long)]
    reference: bool,
    /// The reference's block noise, percent, that its samples a pixel are chosen for on the
    /// first view (in (0, 100)).
    #[arg(long, default_value_t = 2.0, value_parser = percent)]
    reference_error: f64,
    /// Views the reference renders, spread evenly along the path (1..=10000, at most
    /// --views; default 5, or --views where fewer); its time for all the views is their mean
    /// times --views.
    #[arg(long, value_parser = views)]
    reference_views: Option<u32>,
    #[command(flatten)]
    solve: SolveArgs,
}

fn in_range<T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy>(
    s: &str,
    ok: impl Fn(T) -> bool,
    range: &str,
) -> Result<T, String> {
    let v: T = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number in {range}"))?;
    if ok(v) {
        Ok(v)
    } else {
        Err(format!("{v} is outside {range}"))
    }
}

fn views(s: &str) -> Result<u32, String> {
    in_range(s, |v| (1..=10_000).contains(&v), "1..=10000")
}

fn fps(s: &str) -> Result<u32, String> {
    in_range(s, |v| (1..=120).contains(&v), "1..=120")
}

fn positive(s: &str) -> Result<f32, String> {
    in_range(s, |v: f32| v.is_finite() && v > 0.0, "(0, inf)")
}

fn swing(s: &str) -> Result<f32, String> {
    in_range(s, |v: f32| (0.0..=90.0).contains(&v), "0..=90")
}

fn dolly(s: &str) -> Result<f32, String> {
    in_range(s, |v: f32| v > 0.0 && v <= 1.0, "(0, 1]")
}

fn percent(s: &str) -> Result<f64, String> {
    in_range(s, |v: f64| v > 0.0 && v < 100.0, "(0, 100)")
}

/// View `k` of `n` along the path from `start` (module docs), its eye kept inside `inside`.
fn view_on_path(start: &Camera, k: u32, n: u32, args: &Args, inside: Option<&Aabb>) -> Camera {
    if k == 0 {
        return *start; // exactly the scene camera, not a rotation by zero rounded
    }
    let t = std::f32::consts::TAU * k as f32 / n as f32;
    let up = start.up.normalize_or(Vec3::Y);
    let turn = Quat::from_axis_angle(up, args.swing.to_radians() * t.sin());
    let near = 1.0 - (1.0 - args.dolly) * 0.5 * (1.0 - t.cos());
    let mut position = start.target + turn * (start.position - start.target) * near;
    if let Some(b) = inside {
        // A little inside the walls, or as near them as the scene camera itself is.
        let margin = 0.02 * (b.max - b.min);
        let lo = (b.min + margin).min(start.position);
        let hi = (b.max - margin).max(start.position);
        position = position.clamp(lo, hi);
    }
    Camera { position, ..*start }
}

/// Medians and totals of a list of seconds.
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    match xs.len() {
        0 => 0.0,
        n if n % 2 == 1 => xs[n / 2],
        n => 0.5 * (xs[n / 2 - 1] + xs[n / 2]),
    }
}

/// The animation's encoder: one frame at a time, as they are shaded.
fn animation(
    path: &Path,
    camera: &Camera,
    frames: u32,
    fps: u32,
) -> Result<png::Writer<BufWriter<std::fs::File>>, Box<dyn std::error::Error>> {
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), camera.width, camera.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // fdeflate's fast mode: a frame in a few milliseconds instead of tens (the default's
    // encoder took a tenth of the run, between views), for a somewhat larger file.
    encoder.set_compression(png::Compression::Fast);
    encoder.set_animated(frames, 0)?;
    encoder.set_frame_delay(1, fps as u16)?;
    Ok(encoder.write_header()?)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let start = Instant::now();
    outputs::check_folder(&args.out, "--out")?;
    match args.reference_views {
        Some(n) if n > args.views => {
            return Err(format!("--reference-views {n} is more than --views {}", args.views).into())
        }
        _ => {}
    }
    let mut scene = fiat::io::scene_by_name_or_file(&args.scene)?;
    args.solve.apply_normals(&mut scene);
    let first = Camera {
        width: args.width,
        height: args.height,
        ..scene.view()
    };
    first.validate()?;
    let bounds = Aabb::around(scene.triangles.iter().flat_map(|t| t.triangle.v));
    let inside = bounds.contains(first.position).then_some(&bounds);
    let cameras: Vec<Camera> = (0..args.views)
        .map(|k| view_on_path(&first, k, args.views, &args, inside))
        .collect();
    for c in &cameras {
        c.validate()?;
    }

    let shade = args.solve.shade_options();
    let threads = fiat::parallel::worker_count(args.solve.threads)?;
    let mut plan = MemoryPlan::for_image(&first, &shade);
    plan.add_shading(&scene, &args.solve.solve_options(), &shade);
    let options = args
        .solve
        .solve_options_within(&plan, "--width and --height")?;
    let mut strategy = fiat::parallel::by_name(&args.solve.strategy, threads)?;
    let solve_start = Instant::now();
    let mut solver: Solver = fiat::parallel::solver(&scene, options, strategy.as_mut())?;
    let report = fiat::parallel::solve(&mut solver, strategy.as_mut())?;
    // What every view shares and no view changes, built once: the direct light's lists and the
    // surface light, and the first flight, its rays cast on the strategy's threads (the first
    // view would pay for them otherwise).
    if let Some(pool) = strategy.pool() {
        fiat::parallel::shading::first_flight_on(pool, &solver);
    }
    let _ = solver.light_view();
    let solve_s = solve_start.elapsed().as_secs_f64();
    eprintln!(
        "{}: solved in {solve_s:.2} s ({} balances, {:?}, {} on {} threads)",
        scene.name,
        report.balances,
        report.stop,
        strategy.name(),
        strategy.threads()
    );

    let mut apng = animation(
        &args.out.join("walkthrough.png"),
        &first,
        args.views,
        args.fps,
    )?;
    let (mut rays_s, mut shade_s, mut write_s) = (Vec::new(), Vec::new(), 0.0);
    let view = solver.light_view();
    let pool = fiat::parallel::pool(threads, "eye rays")?;
    for (k, camera) in cameras.iter().enumerate() {
        let t0 = Instant::now();
        let shader =
            fiat::parallel::shading::shader_on(&pool, &solver.transport(), *camera, shade)?;
        let t1 = Instant::now();
        let mut lub = shader.new_lub();
        fiat::parallel::shading::shade_interleaved(&shader, &view, &mut lub, threads);
        let t2 = Instant::now();
        rays_s.push((t1 - t0).as_secs_f64());
        shade_s.push((t2 - t1).as_secs_f64());
        let rgb = to_srgb8(&lub, args.exposure);
        apng.write_image_data(&rgb)?;
        if !args.no_frames {
            let path = args.out.join(format!("frame-{k:04}.png"));
            fiat::output::write_png(&lub, &path, args.exposure)?;
        }
        write_s += t2.elapsed().as_secs_f64();
    }
    apng.finish()?;
    let views_s: f64 = rays_s.iter().chain(&shade_s).sum();
    let n = f64::from(args.views);
    let gather = match shade.gather {
        fiat::Gather::Cached => format!("a lattice of {} gather rays a point", shade.cache_rays),
        fiat::Gather::Final => format!("{} gather rays a pixel", shade.gather_rays),
        other => format!("the {other} reading"),
    };
    println!(
        "{}: {} views of {}x{}, {} on {} threads, {} eye rays a pixel, shading {}: {gather}",
        scene.name,
        args.views,
        args.width,
        args.height,
        strategy.name(),
        threads,
        shade.rays_per_pixel(),
        shade.gather,
    );
    println!("  solve (setup and balancing)  {solve_s:.3} s");
    println!(
        "  a view: eye rays {:.4} s + shading {:.4} s (medians), {:.4} s mean",
        median(rays_s.clone()),
        median(shade_s.clone()),
        views_s / n
    );
    // The first view also gathers the lattice points it sees (`cached`); later ones read them.
    println!(
        "  the first view {:.4} s (eye rays {:.4} s + shading {:.4} s)",
        rays_s[0] + shade_s[0],
        rays_s[0],
        shade_s[0]
    );
    let (points, bytes) = view.gather_cache().filled();
    if points > 0 {
        println!(
            "  gather lattice: {points} points gathered, {:.2} MB held",
            bytes as f64 / 1e6
        );
    }
    let (points, bytes) = view.gather_cache().direct_filled();
    if points > 0 {
        println!(
            "  direct-light lattice at the gather rays' hits: {points} points, {:.2} MB held",
            bytes as f64 / 1e6
        );
    }
    println!(
        "  all views {views_s:.3} s; solve and views {:.3} s",
        solve_s + views_s
    );
    println!(
        "  writing the frames {write_s:.3} s (not counted); wrote {}",
        args.out.display()
    );

    if args.reference {
        reference(&args, &scene, &cameras, threads)?;
    }
    eprintln!("whole run {:.2} s", start.elapsed().as_secs_f64());
    Ok(())
}

/// Times the reference path tracer on `--reference-views` of the views, at the samples a pixel
/// that bring its block noise under `--reference-error` on the first.
fn reference(
    args: &Args,
    scene: &fiat::Scene,
    cameras: &[Camera],
    threads: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    let pool = fiat::parallel::pool(threads, "reference")?;
    let tracer = PathTracer::new(scene)?;
    let (w, h) = (args.width as usize, args.height as usize);
    let target = args.reference_error / 100.0;
    // Double the samples until the two halves agree to the target (at most 2 x 2^16 a pixel).
    let options = ReferenceOptions::default();
    let mut image = ReferenceImage::new(&cameras[0], options)?;
    let mut noise = f64::INFINITY;
    pool.install(|| {
        let mut more = 1;
        while noise > target && image.samples_per_half() < 1 << 16 {
            image.refine(&tracer, more);
            noise = compare::noise(&image.half(0), &image.half(1), w, h, 16);
            more = image.samples_per_half();
        }
    });
    let per_half = image.samples_per_half();
    let options = ReferenceOptions {
        samples_per_half: per_half,
        ..options
    };
    let reference_views = args.reference_views.unwrap_or(5).min(args.views);
    let step = cameras.len() / reference_views as usize;
    let mut seconds = Vec::new();
    for k in 0..reference_views as usize {
        let camera = &cameras[k * step];
        let t0 = Instant::now();
        let img = pool.install(|| tracer.render(camera, options))?;
        seconds.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(img);
    }
    let mean = seconds.iter().sum::<f64>() / seconds.len() as f64;
    println!(
        "  reference path tracer: {} samples a pixel for block noise {:.2}% (asked {:.2}%) on \
         the first view",
        2 * per_half,
        100.0 * noise,
        args.reference_error
    );
    println!(
        "  reference: a view {:.4} s (median of {}), {} views {:.3} s at that rate",
        median(seconds),
        reference_views,
        cameras.len(),
        mean * cameras.len() as f64
    );
    Ok(())
}

fn main() {
    solve_args::run_or_exit(run);
}
