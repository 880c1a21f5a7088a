//! Where the light goes on surfaces the camera may not see: shading's irradiance
//! on one material's surfaces, cell by cell, against the reference path tracer's at the same
//! points.
//!
//! `cargo run --release --example field_map -- --scene cornell --material white --normal 0,1,0`
//! samples every triangle of the material whose normal is within 8 degrees of `--normal` on a
//! stratified grid (`--points` a triangle), asks shading for the irradiance on the front side
//! there (direct light computed exactly, bounced light read from the field:
//! [`fiat::shade::irradiance`]) and the reference for its own (pi x the radiance of `--paths`
//! cosine-distributed paths), and prints, per octree leaf, the two means and their ratio, with
//! the power-weighted relative L1 over leaves. It shows what the per-material totals of
//! `accuracy --incident` and the pictures' few faces average out or hide: light the field
//! misplaced, such as the bounce of a floor whose direct light arrived as the spots of a few
//! directions (the ray effect of a small emitter).

use clap::Parser;

#[path = "shared/solve_args.rs"]
#[allow(dead_code)] // no image: the image flags' parsers go unused
mod solve_args;

use fiat::glam::{DVec3, Vec3};
use fiat::reference::sampling::{uniform_triangle, Rng};
use fiat::reference::PathTracer;
use fiat::shade::Visible;
use solve_args::SolveArgs;
use std::collections::BTreeMap;

#[derive(Parser, Debug)]
#[command(about = "Map the light field's irradiance on one material against the reference")]
struct Args {
    /// Scene: a built-in name or a .json file.
    #[arg(long, default_value = "cornell")]
    scene: String,
    /// The material whose surfaces are mapped.
    #[arg(long, default_value = "white")]
    material: String,
    /// Only triangles whose normal is within 8 degrees of this direction (x,y,z).
    #[arg(long, default_value = "0,1,0", value_parser = direction)]
    normal: Vec3,
    /// Sample points a triangle, on a stratified grid (1..=2^30).
    #[arg(long, default_value_t = 1600, value_parser = solve_args::count)]
    points: u32,
    /// Reference paths a point (1..=2^30).
    #[arg(long, default_value_t = 64, value_parser = solve_args::count)]
    paths: u32,
    /// Leaves listed, the worst first (by their absolute error in W).
    #[arg(long, default_value_t = 12)]
    worst: usize,
    #[command(flatten)]
    solve: SolveArgs,
}

fn direction(s: &str) -> Result<Vec3, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|c| c.trim().parse::<f32>().map_err(|e| format!("{c:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y, z]
            if Vec3::new(x, y, z).length() > 0.0
                && x.is_finite()
                && y.is_finite()
                && z.is_finite() =>
        {
            Ok(Vec3::new(x, y, z).normalize())
        }
        _ => Err("expected three finite numbers x,y,z, not all zero".into()),
    }
}

/// FIAT's and the reference's irradiance summed over a leaf's points, and the points' count.
#[derive(Default)]
struct Leaf {
    fiat: f64,
    reference: f64,
    /// The reference's two halves (even and odd paths), for its noise.
    halves: [f64; 2],
    points: u32,
    area: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Args = solve_args::parse_or_exit();
    let scene = fiat::io::scene_by_name_or_file(&args.scene)?;
    let options = args.solve.solve_options();
    let shade = args.solve.shade_options();
    let mut strategy = fiat::parallel::by_name(&args.solve.strategy, args.solve.threads)?;
    let mut solver = fiat::parallel::solver(&scene, options, strategy.as_mut())?;
    fiat::parallel::solve(&mut solver, strategy.as_mut())?;
    let tr = solver.transport();
    let view = solver.light_view();
    let tris: Vec<usize> = (0..scene.triangles.len())
        .filter(|&i| {
            let t = &scene.triangles[i];
            scene.materials[t.material as usize].name == args.material
                && t.triangle.normal().dot(args.normal) > 8f32.to_radians().cos()
        })
        .collect();
    if tris.is_empty() {
        return Err(format!(
            "{}: no triangle of material {:?} faces {:?}",
            args.scene, args.material, args.normal
        )
        .into());
    }
    let lum = |c: DVec3| c.x + c.y + c.z;
    let tracer = PathTracer::new(&scene)?;
    let side = (args.points as f64).sqrt().ceil() as u32;
    let mut leaves: BTreeMap<u32, Leaf> = BTreeMap::new();
    let mut samples: Vec<(usize, u32, Vec3, f64)> = Vec::new();
    for &ti in &tris {
        let t = &scene.triangles[ti].triangle;
        let n = t.normal();
        let da = t.area() as f64 / f64::from(side * side);
        for a in 0..side {
            for b in 0..side {
                let (u, v) = uniform_triangle(
                    (a as f32 + 0.5) / side as f32,
                    (b as f32 + 0.5) / side as f32,
                );
                let p = t.point(u, v);
                let leaf = tr.octree.locate(p + n * 1e-5, n) as u32;
                samples.push((ti, leaf, p, da));
            }
        }
    }
    for (k, &(ti, leaf, p, da)) in samples.iter().enumerate() {
        let n = scene.triangles[ti].triangle.normal();
        let seen = Visible {
            leaf,
            triangle: ti as u32,
            point: p,
            to_eye: n,
        };
        let fiat = lum(fiat::shade::irradiance(&view, &seen, shade));
        let mut r = 0.0;
        let mut half = [0.0; 2];
        for s in 0..args.paths {
            let mut rng = Rng::new(&[17, k as u64, u64::from(s)]);
            let l = lum(tracer
                .irradiance(p + n * 1e-4, n, ti as u32, 256, &mut rng)
                .as_dvec3());
            r += l;
            half[(s % 2) as usize] += l;
        }
        let e = leaves.entry(leaf).or_default();
        e.fiat += fiat * da;
        e.reference += r / f64::from(args.paths) * da;
        for (sum, h) in e.halves.iter_mut().zip(half) {
            *sum += 2.0 * h / f64::from(args.paths) * da;
        }
        e.points += 1;
        e.area += da;
    }
    let (mut err, mut noise, mut total) = (0.0, 0.0, 0.0);
    for l in leaves.values() {
        err += (l.fiat - l.reference).abs();
        // The expected error of the mean of the halves: half the halves' difference.
        noise += 0.5 * (l.halves[0] - l.halves[1]).abs();
        total += l.reference;
    }
    println!(
        "{} {} facing {:?}: {} leaves, {} points, {} paths a point; power FIAT / reference {:.3}, relative L1 over leaves {:.1}% (the reference's noise {:.1}%)",
        args.scene,
        args.material,
        args.normal,
        leaves.len(),
        samples.len(),
        args.paths,
        leaves.values().map(|l| l.fiat).sum::<f64>() / total,
        100.0 * err / total,
        100.0 * noise / total
    );
    let mut order: Vec<(&u32, &Leaf)> = leaves.iter().collect();
    order.sort_by(|a, b| {
        let e = |l: &Leaf| (l.fiat - l.reference).abs();
        e(b.1).total_cmp(&e(a.1))
    });
    println!("leaf  centre (x, y, z)        points  FIAT W/m^2  reference W/m^2  ratio");
    for (&leaf, l) in order.into_iter().take(args.worst) {
        let c = tr.octree.leaf(leaf as usize).bounds.center();
        println!(
            "{leaf:5} ({:6.3}, {:6.3}, {:6.3})  {:6}  {:10.3}  {:15.3}  {:5.3}",
            c.x,
            c.y,
            c.z,
            l.points,
            l.fiat / l.area,
            l.reference / l.area,
            l.fiat / l.reference
        );
    }
    Ok(())
}
