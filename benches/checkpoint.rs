//! Benchmarks of saved solves, on the paper's scene 2 at default settings: what a checkpoint
//! costs to write and to load, and what re-shading a saved solution costs against solving.
//!
//! `cargo bench --bench checkpoint`. Groups:
//! - `checkpoint/save` and `checkpoint/load`: one checkpoint of the converged solve (written
//!   atomically and synced, as `render --checkpoint` writes it), throughput in bytes;
//! - `checkpoint/load-solution-and-shade` against `checkpoint/solve-and-shade`: the same image
//!   of the scene's camera from a saved solution, or from a solve;
//! - `checkpoint/snapshot`: the copy of the state that `render` takes before another thread
//!   writes it (what a periodic checkpoint costs the solve);
//! - `checkpoint/solve-with-checkpoints` against `checkpoint/solve`: the solve alone, and with
//!   a checkpoint every 250 balances (render's default `--checkpoint-every`) written as render
//!   writes them, from a snapshot on another thread, and a final one in line.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fiat::{scenes, ShadeOptions, Shader, SolveOptions, Solver};
use std::hint::black_box;
use std::path::PathBuf;

/// Render's default `--checkpoint-every`.
const EVERY: usize = 250;

fn folder() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-bench-checkpoint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    dir
}

fn saves(c: &mut Criterion) {
    let scene = scenes::scene2();
    let camera = scene.camera.expect("scene 2 has a camera");
    let mut solver = Solver::new(&scene, SolveOptions::default()).expect("scene 2 solves");
    solver.solve();
    let dir = folder();
    let state = dir.join("state.fiat");
    let solution = dir.join("solution.fiat");
    let bytes = solver.checkpoint(&state).expect("saved");
    solver.save_solution(&solution).expect("saved");

    let mut group = c.benchmark_group("checkpoint");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(bytes));
    group.bench_function("save/scene2", |b| {
        b.iter(|| black_box(solver.checkpoint(&state).expect("saved")))
    });
    group.bench_function("snapshot/scene2", |b| {
        b.iter(|| black_box(solver.snapshot().expect("copied").bytes()))
    });
    group.bench_function("load/scene2", |b| {
        b.iter(|| black_box(Solver::resume(&scene, &state).expect("loaded").balances()))
    });
    group.throughput(Throughput::Elements(1));
    group.bench_function("load-solution-and-shade/scene2", |b| {
        b.iter(|| {
            let loaded = Solver::resume(&scene, &solution).expect("loaded");
            let shader =
                Shader::new(&loaded.transport(), camera, ShadeOptions::default()).expect("shader");
            black_box(loaded.render(&shader))
        })
    });
    group.bench_function("solve-and-shade/scene2", |b| {
        b.iter(|| {
            let mut s = Solver::new(&scene, SolveOptions::default()).expect("solver");
            s.solve();
            let shader =
                Shader::new(&s.transport(), camera, ShadeOptions::default()).expect("shader");
            black_box(s.render(&shader))
        })
    });
    group.bench_function("solve/scene2", |b| {
        b.iter(|| {
            let mut s = Solver::new(&scene, SolveOptions::default()).expect("solver");
            black_box(s.solve())
        })
    });
    group.bench_function("solve-with-checkpoints/scene2", |b| {
        b.iter(|| {
            let mut s = Solver::new(&scene, SolveOptions::default()).expect("solver");
            let mut writing: Option<std::thread::JoinHandle<u64>> = None;
            while s.step().is_some() {
                if s.balances() % EVERY == 0 {
                    if let Some(w) = writing.take() {
                        w.join().expect("written");
                    }
                    let snapshot = s.snapshot().expect("copied");
                    let path = state.clone();
                    writing = Some(std::thread::spawn(move || {
                        snapshot.write(&path).expect("saved")
                    }));
                }
            }
            if let Some(w) = writing.take() {
                w.join().expect("written");
            }
            s.checkpoint(&state).expect("saved");
            black_box(s.report())
        })
    });
    group.finish();
    std::fs::remove_dir_all(&dir).ok();
}

criterion_group!(benches, saves);
criterion_main!(benches);
