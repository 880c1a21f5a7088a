//! Every strategy solving scene 2a and scene 1 at bench settings (48 directions, 2x2 sexels,
//! threshold 1e-2; scene 1 one level deeper with 8 triangles a cell), on 1 thread and on every
//! core. One criterion benchmark per (scene, strategy, threads): the whole solve, setup
//! included, as `compare` times it.
//!
//! `cargo bench --bench strategies`; `-- scene1/direction-ownership` picks one.

use criterion::{criterion_group, criterion_main, Criterion};
use fiat::parallel;
use fiat::{scenes, SolveOptions};
use std::hint::black_box;

fn settings(scene: &str) -> SolveOptions {
    let base = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_threshold(1e-2);
    if scene == "scene1" {
        base.with_max_depth(base.max_depth + 1).with_max_objects(8)
    } else {
        base
    }
}

fn strategies(c: &mut Criterion) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut threads = vec![1];
    if cores > 1 {
        threads.push(cores);
    }
    for name in ["scene2a", "scene1"] {
        let scene = scenes::by_name(name).expect("built-in scene");
        let options = settings(name);
        let mut group = c.benchmark_group(name);
        group.sample_size(10);
        for strategy in parallel::NAMES {
            for &n in &threads {
                if strategy == "serial" && n > 1 {
                    continue;
                }
                let mut s = parallel::by_name(strategy, n).expect("known strategy");
                group.bench_function(format!("{strategy}/{n}"), |b| {
                    b.iter(|| {
                        let mut solver = parallel::solver(&scene, options, s.as_mut())
                            .expect("valid scene and settings");
                        let report = parallel::solve(&mut solver, s.as_mut()).expect("no panic");
                        black_box(report.balances)
                    })
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, strategies);
criterion_main!(benches);
