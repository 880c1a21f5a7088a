//! Benchmarks of the serial kernels and of whole balances, on the paper's scene 2.
//!
//! `cargo bench --bench core`. Throughput is reported per outgoing direction (distrib_light,
//! propagate_light, propagate_beam), per beam (balance) and per pixel (shading). The strategies are in
//! `benches/strategies.rs`.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use fiat::glam::DVec3;
use fiat::kernel::{DirectOutlet, HitBins, Tally};
use fiat::{scenes, SolveOptions, Solver};
use std::hint::black_box;

/// An outlet over the whole field, as the serial solver's.
fn outlet<'a>(
    pending: &'a mut [fiat::glam::Vec3],
    tally: &'a mut Tally,
    bins: &'a mut HitBins,
    transport: &'a fiat::kernel::Transport<'a>,
) -> DirectOutlet<'a> {
    DirectOutlet {
        pending,
        offset: 0,
        tally,
        bins,
        transport,
    }
}

fn distrib_light(c: &mut Criterion) {
    let solver = Solver::new(&scenes::scene2(), SolveOptions::default()).unwrap();
    let tr = solver.transport();
    // A hit in the middle of the floor, light arriving straight down.
    let p = fiat::glam::Vec3::new(0.43, 0.0, 0.57);
    let leaf = solver.octree().locate(p, fiat::glam::Vec3::Y);
    let floor = solver.octree().leaf_triangles(leaf)[0];
    let travel = solver
        .directions()
        .get(solver.directions().nearest(-fiat::glam::Vec3::Y));
    let hit = tr.make_hit(floor, p, travel, DVec3::ONE);
    let mut pending = solver.field().pending().to_vec();
    let mut tally = Tally::new(solver.field().layout().cells());
    let mut bins = HitBins::default();
    let mut group = c.benchmark_group("kernels");
    group.throughput(Throughput::Elements(tr.dirs.len() as u64));
    group.bench_function("distrib_light/scene2-floor", |b| {
        b.iter(|| {
            tally.clear();
            let mut out = outlet(&mut pending, &mut tally, &mut bins, &tr);
            tr.distrib_light(leaf, black_box(&hit), 0..tr.dirs.len(), &mut out);
            black_box(tally.directions_written)
        })
    });
    // PropagateLight: every direction of the set leaving the same point, each to its
    // destination sexel (through the octree, empty leaves included).
    let dirs: Vec<(usize, fiat::Ray)> = (0..tr.dirs.len())
        .filter(|&d| tr.dirs.get(d).y > 0.0)
        .map(|d| {
            (
                d,
                fiat::Ray::new(p + fiat::glam::Vec3::Y * 1e-3, tr.dirs.get(d)),
            )
        })
        .collect();
    group.throughput(Throughput::Elements(dirs.len() as u64));
    // The same rays as central rays (propagate_light) and as tubes one sexel wide that entered
    // through the leaf's y face, split over the sexels their footprints cover (propagate_beam).
    let width = tr.octree.leaf(leaf).side() / tr.layout.sexels() as f32;
    for (name, footprint) in [("propagate_light", false), ("propagate_beam", true)] {
        group.bench_function(format!("{name}/scene2-floor-upper-hemisphere"), |b| {
            b.iter(|| {
                tally.clear();
                let mut out = outlet(&mut pending, &mut tally, &mut bins, &tr);
                for (d, ray) in &dirs {
                    let ray = black_box(ray);
                    if footprint {
                        tr.propagate_beam(leaf, ray, *d, DVec3::ONE, 1, width, &mut out);
                    } else {
                        tr.propagate_light(leaf, ray, *d, DVec3::ONE, &mut out);
                    }
                }
                black_box(tally.directions_written)
            })
        });
    }
    group.finish();
}

fn balances(c: &mut Criterion) {
    let scene = scenes::scene2();
    let options = SolveOptions::default();
    // Beams traced in the first 50 balances, for the throughput figure.
    let mut probe = Solver::new(&scene, options).unwrap();
    let mut beams = 0u64;
    for _ in 0..50 {
        let leaf = probe.next_cell().unwrap();
        probe.balance_with(leaf, |tr, pending, gathered, tally, scratch| {
            tr.balance_cell(leaf, pending, gathered, tally, scratch);
            beams += tally.beams;
        });
    }
    let mut group = c.benchmark_group("balance");
    group.sample_size(10);
    group.throughput(Throughput::Elements(beams));
    group.bench_function("scene2/first-50-balances", |b| {
        b.iter_batched(
            || Solver::new(&scene, options).unwrap(),
            |mut s| {
                for _ in 0..50 {
                    s.step();
                }
                black_box(s.budget().absorbed)
            },
            BatchSize::LargeInput,
        )
    });
    group.throughput(Throughput::Elements(1));
    group.bench_function("scene2/solve-default", |b| {
        b.iter(|| {
            let mut s = Solver::new(&scene, options).unwrap();
            black_box(s.solve().balances)
        })
    });
    group.finish();
}

fn shading(c: &mut Criterion) {
    let scene = scenes::scene2();
    let mut solver = Solver::new(&scene, SolveOptions::default()).unwrap();
    solver.solve();
    let camera = scene.camera.unwrap();
    let view = solver.light_view();
    let mut group = c.benchmark_group("shading");
    group.sample_size(10);
    group.throughput(Throughput::Elements(u64::from(
        camera.width * camera.height,
    )));
    // The surface gather keeps the id this bench had before the final gather became the
    // default, so its history stays comparable.
    for (id, gather) in [
        ("scene2/shade-all-256x256", fiat::Gather::Surface),
        ("scene2/shade-all-256x256-final-gather", fiat::Gather::Final),
        // The view shares its lattices between iterations, as views of one light do: every
        // iteration after the first measures what a further view costs.
        ("scene2/shade-all-256x256-cached", fiat::Gather::Cached),
    ] {
        let options = fiat::ShadeOptions::default().with_gather(gather);
        let shader = fiat::Shader::new(&solver.transport(), camera, options).unwrap();
        let mut lub = shader.new_lub();
        group.bench_function(id, |b| {
            b.iter(|| {
                shader.shade_all(&view, &mut lub);
                black_box(lub.pixels()[0])
            })
        });
    }
    group.finish();
}

/// A walkthrough's view after the first (issue 14's 30 ms on 2 threads): the eye rays cast
/// and the pixels shaded on 2 threads, with the default shading, the lattices of the light
/// filled by the views before (the first iteration fills them for this camera; the camera
/// turns a little each iteration, so each view finds its few new lattice points itself).
fn views(c: &mut Criterion) {
    let scene = scenes::scene2();
    let mut solver = Solver::new(&scene, SolveOptions::default()).unwrap();
    solver.solve();
    let camera = scene.camera.unwrap();
    let view = solver.light_view();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let options = fiat::ShadeOptions::default();
    let mut group = c.benchmark_group("views");
    group.sample_size(20);
    group.throughput(Throughput::Elements(u64::from(
        camera.width * camera.height,
    )));
    let mut turn = 0u32;
    group.bench_function("scene2/view-256x256-2-threads", |b| {
        b.iter(|| {
            // A few tenths of a degree each iteration, about the scene camera's own position.
            turn = (turn + 1) % 64;
            let angle = (turn as f32 - 32.0) * 0.005;
            let (s, c) = angle.sin_cos();
            let d = camera.target - camera.position;
            let target =
                camera.position + fiat::glam::Vec3::new(c * d.x - s * d.z, d.y, s * d.x + c * d.z);
            let camera = fiat::Camera { target, ..camera };
            let shader =
                fiat::parallel::shading::shader_on(&pool, &solver.transport(), camera, options)
                    .unwrap();
            let mut lub = shader.new_lub();
            fiat::parallel::shading::shade_interleaved(&shader, &view, &mut lub, 2);
            black_box(lub.pixels()[0])
        })
    });
    group.finish();
}

criterion_group!(benches, distrib_light, balances, shading, views);
criterion_main!(benches);
