//! `render` across processes: every rank of `mpirun -np N` holds its directions' slice of the
//! light field and balances it with the others (direction ownership, fiat-mpi); then the ranks
//! solve the first flight alike and send rank 0 their parts of the light shading reads (the
//! surface light, added up there, and the glossy cells' beams), and rank 0 shades and writes
//! the PNG, the EXR and the stats, as `render` does. No rank holds the whole field, unless
//! shading reads every cell beam by beam (`--shading beams`, a scene of glossy surfaces
//! alone, such as scene 1): then, since rank 0 would receive every beam anyway, the field is
//! gathered whole there, which peaks lower.
//!
//! ```sh
//! cargo build --release -p fiat-mpi --features mpi --example mpi_render
//! mpirun -np 2 target/release/examples/mpi_render --scene scene2a --out fiat.png
//! ```
//!
//! The solver, shading and camera flags are `render`'s (one definition, `examples/shared`),
//! and `--skip-degenerate`; the strategy is direction ownership across the ranks, so
//! `--strategy` takes no other value. `--solution`, `--bake` and `--write-gltf` are
//! `render`'s; the first two gather the whole field onto rank 0 for the file (it must fit
//! there); `--resume FILE` continues a saved solve on the ranks (each reads the whole file,
//! then keeps its slice). `--from-solution FILE` shades a saved light on rank 0.
//! `--checkpoint FILE` saves the state every `--checkpoint-every` balances and at the stop
//! (rank 0 writes it from the slices gathered there), and `--snapshots DIR` a PNG of the
//! light so far every `--snapshot-every` balances (rank 0 shades it from the ranks' parts).
//! An error on
//! any rank (a scene file it cannot read, more ranks than chunks, a slice over the memory
//! limit) ends every rank with the same message and exit status 1. Ctrl-C (or the SIGTERM that
//! an interrupted mpirun sends the ranks) stops every rank after the same balance, and rank 0
//! writes the light so far (exit status 130), if mpirun gives it the time: it sends SIGKILL
//! `odls_base_sigkill_timeout` seconds after SIGTERM (OpenMPI 4.1: 1 s by default; `mpirun
//! --mca odls_base_sigkill_timeout 60` leaves a minute).

use clap::Parser;
use fiat::output::{write_exr, write_png};
use fiat_core::wire::{Reader, Writer};
use fiat_mpi::{
    agree, gather_field, resume_ranks, shading_light_of, solve_ranks_with, Comm, LightStats,
    MpiComm, Pause, RankOptions, RankStats,
};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

// `render`'s own flag and output modules (each example uses a part of them).
#[allow(dead_code, unreachable_pub)]
#[path = "../../examples/shared/camera_args.rs"]
mod camera_args;
#[allow(dead_code, unreachable_pub)]
#[path = "../../examples/shared/outputs.rs"]
mod outputs;
#[allow(dead_code, unreachable_pub)]
#[path = "../../examples/shared/save_args.rs"]
mod save_args;
#[allow(dead_code, unreachable_pub)]
#[path = "../../examples/shared/solve_args.rs"]
mod solve_args;
use solve_args::{positive_finite, SolveArgs};

#[derive(Parser, Debug)]
#[command(about = "Render a scene with FIAT on MPI ranks (each holds a slice of the field)")]
struct Args {
    /// Built-in scene (scene1, scene2, scene3, scene2a, scene3a, cornell, cornell-glossy, ...)
    /// or a scene file: .json (with its OBJ), .gltf or .glb. Every rank reads it.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Output PNG (written by rank 0); the linear image goes beside it as .exr.
    #[arg(long, default_value = "fiat.png")]
    out: PathBuf,
    /// Write run statistics as one JSON object to this file (rank 0).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Leave out zero-area triangles of a scene file (counted in a warning) instead of
    /// refusing the file.
    #[arg(long)]
    skip_degenerate: bool,
    /// Radiance that maps to white is 1 / exposure (finite, > 0).
    #[arg(long, default_value_t = 1.0, value_parser = positive_finite)]
    exposure: f32,
    /// Chunks the directions are cut into and dealt to the ranks (1..=3072; at least the
    /// number of ranks). The default is `render`'s direction ownership's, whose answer the
    /// ranks give to the bit.
    #[arg(long, default_value_t = fiat::parallel::DirectionOwnership::DEFAULT_CHUNKS as u32,
          value_parser = clap::value_parser!(u32).range(1..=3072))]
    chunks: u32,
    #[command(flatten)]
    saves: save_args::SaveArgs,
    #[command(flatten)]
    camera: camera_args::CameraArgs,
    #[command(flatten)]
    solve: SolveArgs,
}

/// What `--stats` writes.
#[derive(serde::Serialize)]
struct Stats<'a> {
    scene: &'a str,
    strategy: &'static str,
    ranks: usize,
    chunks: usize,
    stop: fiat::StopReason,
    #[serde(flatten)]
    budget: fiat::Budget,
    relative_imbalance: f64,
    balances: usize,
    leaves: usize,
    seconds_total: f64,
    seconds_setup: f64,
    seconds_solve: f64,
    seconds_shade: f64,
    light_field_bytes: u64,
    field_bytes_per_rank: Vec<u64>,
    /// Bytes every rank sent in the setup's and the balances' collectives, summed.
    bytes_exchanged: u64,
    /// Collectives each rank took part in during the setup and the solve.
    collectives: u64,
    seconds_in_collectives: Vec<f64>,
    /// Seconds solving the first flight on the ranks (part of `seconds_shade`; 0 where the
    /// field was gathered whole and rank 0 solved it: for `--solution`, `--bake`, or a shading
    /// that reads every cell beam by beam).
    seconds_first_flight: f64,
    /// Bytes every rank sent in the first flight's collectives, summed.
    bytes_exchanged_first_flight: u64,
    /// Bytes the ranks sent to rank 0 to shade (parts of the surface light, held beams; or
    /// the whole field).
    bytes_gathered_to_shade: u64,
    /// Cells whose beams rank 0 received to shade (glossy cells; every cell under
    /// `--shading beams`).
    held_cells: usize,
    /// Bytes of those beams on rank 0 (the field's and the first flight's).
    held_bytes: u64,
    options: &'a fiat::SolveOptions,
}

/// A rank's figures for rank 0's stats.
fn write_rank(s: &RankStats, l: &LightStats) -> Vec<u8> {
    let mut w = Writer::default();
    w.u64(s.field_bytes);
    w.u64(s.solve_exchange.bytes_sent);
    w.u64(s.solve_exchange.collectives);
    w.f64(s.solve_exchange.seconds);
    w.u64(l.first_flight_exchange.bytes_sent);
    w.u64(l.gather_exchange.bytes_sent);
    w.bytes
}

/// The greatest common divisor of two positive counts: how often the ranks pause for both
/// checkpoints and snapshots.
fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as `render`'s).
const INTERRUPTED: i32 = 130;

/// Ctrl-C and SIGTERM (which mpirun sends every rank when it is interrupted) raise
/// `interrupt`: the ranks agree to stop after the balance under way, and rank 0 writes the
/// light so far. A second one exits at once.
fn on_interrupt(interrupt: &fiat::Interrupt) -> Result<(), ctrlc::Error> {
    let flag = interrupt.clone();
    ctrlc::set_handler(move || {
        if flag.is_raised() {
            std::process::exit(INTERRUPTED);
        }
        flag.raise();
    })
}

/// Runs this rank's part; rank 0's outputs. `Ok(true)`: stopped by an interrupt (everything
/// still written).
fn run(
    comm: &MpiComm,
    args: &Args,
    interrupt: &fiat::Interrupt,
) -> Result<bool, Box<dyn std::error::Error>> {
    let start = Instant::now();
    let rank = comm.rank();
    let checked = (|| -> Result<_, Box<dyn std::error::Error>> {
        if args.solve.strategy != "direction-ownership" {
            return Err(format!(
                "--strategy {}: the ranks run direction ownership; other strategies are `render`'s",
                args.solve.strategy
            )
            .into());
        }
        if rank == 0 {
            outputs::check_file(&args.out, "--out")?;
            if let Some(path) = &args.stats {
                outputs::check_file(path, "--stats")?;
            }
            if let Some(dir) = &args.saves.snapshots {
                outputs::check_folder(dir, "--snapshots")?;
            }
            for (path, flag) in [
                (&args.saves.checkpoint, "--checkpoint"),
                (&args.saves.solution, "--solution"),
                (&args.saves.write_gltf, "--write-gltf"),
                (&args.saves.bake, "--bake"),
            ] {
                if let Some(path) = path {
                    outputs::check_file(path, flag)?;
                }
            }
        }
        let load = fiat::io::LoadOptions::default().with_degenerate(if args.skip_degenerate {
            fiat::io::Degenerate::Skip
        } else {
            fiat::io::Degenerate::Reject
        });
        let loaded = fiat::io::scene_by_name_or_file_with(&args.scene, load)?;
        if rank == 0 {
            let skipped = loaded.skipped_triangles();
            if skipped > 0 {
                eprintln!("warning: {skipped} zero-area triangles skipped");
            }
            for w in &loaded.warnings {
                if !matches!(
                    w,
                    fiat::io::Warning::SkippedDegenerate { .. }
                        | fiat::io::Warning::SkippedDegenerateGltf { .. }
                ) {
                    eprintln!("warning: {w}");
                }
            }
        }
        let mut scene = loaded.scene;
        args.solve.apply_normals(&mut scene);
        let camera = args
            .camera
            .apply(scene.camera.ok_or("the scene has no camera")?)?;
        let threads = fiat::parallel::worker_count(args.solve.threads)?;
        Ok((scene, camera, threads))
    })();
    let (scene, camera, threads) = agree(comm, checked)?;
    if let (Some(path), 0) = (&args.saves.write_gltf, rank) {
        let mut out = scene.clone();
        out.camera = Some(camera);
        fiat::io::gltf_write::write_gltf(&out, path)?;
        eprintln!("wrote the scene to {}", path.display());
    }
    if let Some(path) = &args.saves.from_solution {
        return from_solution(comm, args, &scene, camera, threads, path, start);
    }
    let options = args.solve.solve_options();
    let chunks = args.chunks as usize;
    let ranks = RankOptions { chunks };
    let stop = || interrupt.is_raised();
    // Checkpoints: the slices gathered onto rank 0, which writes the file (a failed write is
    // reported at the end, as render's are, and the solve goes on).
    let failed_saves = std::cell::RefCell::new(Vec::<String>::new());
    let save = |slice: &fiat::slice::SliceSolver| {
        let Some(path) = &args.saves.checkpoint else {
            return;
        };
        let written = match gather_field(comm, slice, ranks) {
            Ok(Some((pending, gathered))) => {
                let write = |p: &std::path::Path| slice.checkpoint_with(&pending, &gathered, p);
                outputs::write_or_fallback(path, |p| write(p).map(|_| ())).map(|()| true)
            }
            Ok(None) => Ok(false),
            Err(e) => Err(e.to_string()),
        };
        match written {
            Ok(true) => eprintln!("saved {} at balance {}", path.display(), slice.balances()),
            Ok(false) => {}
            Err(e) => {
                eprintln!("warning: {e}");
                failed_saves.borrow_mut().push(e);
            }
        }
    };
    // Snapshots: the ranks' parts of the light gathered, rank 0 shades and writes (a failed
    // write stops its files; the ranks go on taking part, so every rank makes the same
    // exchanges).
    let strategy = fiat::parallel::DirectionOwnership::new(threads)?;
    let shade_options = args.solve.shade_options();
    let mut shader = None;
    let mut writing = args.saves.snapshots.clone();
    let mut snapshot = |slice: &fiat::slice::SliceSolver| {
        let light = match shading_light_of(comm, slice, ranks, shade_options.gather) {
            Ok(light) => light,
            Err(e) => return eprintln!("warning: snapshot: {e}"),
        };
        let (Some(view), Some(dir)) = (light.view_of(slice), &writing) else {
            return;
        };
        let pool = strategy.pool();
        if shader.is_none() {
            let tr = slice.transport();
            match fiat::parallel::shading::shader_on(pool, &tr, camera, shade_options) {
                Ok(s) => shader = Some(s),
                Err(e) => return eprintln!("warning: snapshot: {e}"),
            }
        }
        let Some(shader) = &shader else { return };
        let mut lub = shader.new_lub();
        fiat::parallel::shading::shade_rayon(shader, &view, &mut lub, pool);
        let path = dir.join(format!("lub-{:06}.png", slice.balances()));
        if let Err(e) = write_png(&lub, &path, args.exposure) {
            eprintln!("warning: snapshots stopped: {e}");
            let at = slice.balances();
            failed_saves
                .borrow_mut()
                .push(format!("snapshots stopped at balance {at}: {e}"));
            writing = None;
        }
    };
    let checkpoint_every = args
        .saves
        .checkpoint
        .as_ref()
        .map(|_| args.saves.checkpoint_every as usize);
    let snapshot_every = args
        .saves
        .snapshots
        .as_ref()
        .map(|_| args.saves.snapshot_every as usize);
    let every = match (checkpoint_every, snapshot_every) {
        (Some(a), Some(b)) => gcd(a, b),
        (a, b) => a.or(b).unwrap_or(0),
    };
    let mut between = |slice: &fiat::slice::SliceSolver| {
        let b = slice.balances();
        if checkpoint_every.is_some_and(|e| b % e == 0) {
            save(slice);
        }
        if snapshot_every.is_some_and(|e| b % e == 0) {
            snapshot(slice);
        }
    };
    let pause = Some(Pause {
        every,
        call: &mut between,
    });
    let outcome = match &args.saves.resume {
        Some(path) => {
            let loaded = fiat::Solver::resume_with(&scene, options, path);
            let outcome = resume_ranks(comm, loaded, ranks, Some(&stop), pause)?;
            if rank == 0 {
                eprintln!("resumed {} on {} ranks", path.display(), comm.size());
            }
            outcome
        }
        None => solve_ranks_with(comm, &scene, options, ranks, Some(&stop), pause)?,
    };
    // The last state, whatever stopped the solve (Ctrl-C included).
    save(&outcome.slice);
    let interrupted = outcome.report.stop == fiat::StopReason::Cancelled;
    if interrupted && rank == 0 {
        eprintln!(
            "interrupted after {} balances: writing the light so far",
            outcome.report.balances
        );
    }
    let shade_start = Instant::now();
    let (report, stats, solved_options) = (outcome.report, outcome.stats, *outcome.slice.options());
    let leaves = outcome.slice.transport().octree.leaves().len();
    // A solution file and a bake need the whole field: gathered onto rank 0 (every rank
    // takes part), which then shades it as `render` does. So does a shading that reads every
    // cell beam by beam (`--shading beams`, a scene of glossy surfaces alone): rank 0 would
    // receive every beam anyway, and one whole field peaks lower than the parts with their
    // first flight. Otherwise rank 0 shades from the ranks' parts of the light (the surface
    // light and the glossy cells), never holding the whole field.
    let held = fiat::slice_light::ShadingLight::cells_for(&outcome.slice, shade_options.gather);
    let every_cell = held.slots().len() == outcome.slice.field().layout().cells();
    drop(held);
    let (image, whole, light_stats) =
        if args.saves.solution.is_some() || args.saves.bake.is_some() || every_cell {
            let (whole, exchange) = outcome.into_whole(comm)?;
            let light_stats = LightStats {
                gather_exchange: exchange,
                ..LightStats::default()
            };
            match whole {
                Some(whole) => {
                    let solver = fiat::parallel::ParallelSolver::from_parts(whole, strategy);
                    let lub = solver.shade_with(camera, shade_options)?;
                    (Some(lub), Some(solver.into_parts().0), light_stats)
                }
                None => (None, None, light_stats),
            }
        } else {
            let light = outcome.shading_light(comm, shade_options.gather)?;
            let image = match light.view(&outcome) {
                Some(view) => {
                    let pool = strategy.pool();
                    let tr = outcome.slice.transport();
                    let shader =
                        fiat::parallel::shading::shader_on(pool, &tr, camera, shade_options)?;
                    let mut lub = shader.new_lub();
                    fiat::parallel::shading::shade_rayon(&shader, &view, &mut lub, pool);
                    Some(lub)
                }
                None => None,
            };
            (image, None, light.stats)
        };
    let seconds_shade = shade_start.elapsed().as_secs_f64();
    let all = comm.gather(&write_rank(&stats, &light_stats));
    let Some(lub) = image else {
        return Ok(interrupted);
    };
    let all = all.ok_or("rank 0 got no figures")?;
    let mut per_rank = Vec::new();
    for m in &all {
        let mut r = Reader::new(m);
        per_rank.push((
            r.u64("field bytes")?,
            r.u64("bytes sent")?,
            r.u64("collectives")?,
            r.f64("seconds")?,
            r.u64("first flight bytes sent")?,
            r.u64("bytes gathered to shade")?,
        ));
    }
    let exr = args.out.with_extension("exr");
    let mut failures: Vec<String> = failed_saves.take();
    failures.extend(
        [
            outputs::write_or_fallback(&args.out, |p| write_png(&lub, p, args.exposure)),
            outputs::write_or_fallback(&exr, |p| write_exr(&lub, p)),
        ]
        .into_iter()
        .filter_map(Result::err),
    );
    if let (Some(path), Some(whole)) = (&args.saves.solution, &whole) {
        let saved = outputs::write_or_fallback(path, |p| whole.save_solution(p).map(|_| ()));
        match saved {
            Ok(()) => eprintln!("saved {}", path.display()),
            Err(e) => failures.push(e),
        }
    }
    if let (Some(path), Some(whole)) = (&args.saves.bake, &whole) {
        let mut bake = fiat::bake::BakeOptions::default();
        bake.exposure = args.exposure;
        bake.shade = shade_options;
        let baked = fiat::bake::bake(whole, &scene, &bake)?;
        fiat::io::gltf_write::write_gltf_with(&baked.scene, Some(&baked.colors), path)?;
        eprintln!(
            "baked {} triangles into {}",
            baked.scene.triangles.len(),
            path.display()
        );
    }
    let b = report.budget;
    let total = start.elapsed().as_secs_f64();
    println!(
        "{}: {} balances ({:?}) on {} ranks, {} leaves, light field {:.1} MB ({:.1} MB on rank 0, {:.1} MB of shaded cells), {:.2} s",
        scene.name,
        report.balances,
        report.stop,
        comm.size(),
        leaves,
        stats.whole_field_bytes as f64 / 1e6,
        stats.field_bytes as f64 / 1e6,
        light_stats.held_bytes as f64 / 1e6,
        total
    );
    println!("  emitted            {:.6?}", b.emitted.to_array());
    println!("  absorbed           {:.6?}", b.absorbed.to_array());
    println!("  escaped            {:.6?}", b.escaped.to_array());
    println!("  unprocessed        {:.6?}", b.unprocessed.to_array());
    println!("  wrote {} and {}", args.out.display(), exr.display());
    if let Some(path) = &args.stats {
        let stats = Stats {
            scene: &scene.name,
            strategy: "mpi-direction-ownership",
            ranks: comm.size(),
            chunks: fiat_mpi::Ownership::new(options.directions, chunks, comm.size()).chunks,
            stop: report.stop,
            budget: b,
            relative_imbalance: b.relative_imbalance(),
            balances: report.balances,
            leaves,
            seconds_total: total,
            seconds_setup: stats.setup_seconds,
            seconds_solve: stats.solve_seconds,
            seconds_shade,
            light_field_bytes: stats.whole_field_bytes,
            field_bytes_per_rank: per_rank.iter().map(|r| r.0).collect(),
            bytes_exchanged: per_rank.iter().map(|r| r.1).sum(),
            collectives: per_rank[0].2,
            seconds_in_collectives: per_rank.iter().map(|r| r.3).collect(),
            seconds_first_flight: light_stats.first_flight_seconds,
            bytes_exchanged_first_flight: per_rank.iter().map(|r| r.4).sum(),
            bytes_gathered_to_shade: per_rank.iter().map(|r| r.5).sum(),
            held_cells: light_stats.held_cells,
            held_bytes: light_stats.held_bytes,
            options: &solved_options,
        };
        let text = serde_json::to_string_pretty(&stats)?;
        if let Err(e) = outputs::write_or_fallback(path, |p| std::fs::write(p, &text)) {
            failures.push(e);
        }
    }
    match failures.pop() {
        None => Ok(interrupted),
        Some(last) => {
            for f in &failures {
                let line = format!("error: {f}\n");
                std::io::stderr().write_all(line.as_bytes()).ok();
            }
            Err(last.into())
        }
    }
}

/// `--from-solution`: rank 0 loads the saved light and shades it, as `render --from-solution`
/// does; a file it cannot load ends every rank with the same message.
fn from_solution(
    comm: &MpiComm,
    args: &Args,
    scene: &fiat::Scene,
    camera: fiat::Camera,
    threads: usize,
    path: &std::path::Path,
    start: Instant,
) -> Result<bool, Box<dyn std::error::Error>> {
    let loaded = (comm.rank() == 0).then(|| -> Result<fiat::Solver, fiat::FiatError> {
        let saved = fiat::checkpoint::saved_options(path)?;
        let limit = args.solve.solve_options().memory_limit_bytes;
        fiat::Solver::resume_with(scene, saved.with_memory_limit_bytes(limit), path)
    });
    let status = match &loaded {
        Some(Err(e)) => Err(e.to_string()),
        _ => Ok(()),
    };
    agree(comm, status)?;
    let Some(Ok(solver)) = loaded else {
        return Ok(false);
    };
    let shading = Instant::now();
    let strategy = fiat::parallel::DirectionOwnership::new(threads)?;
    let solver = fiat::parallel::ParallelSolver::from_parts(solver, strategy);
    let lub = solver.shade_with(camera, args.solve.shade_options())?;
    let seconds_shade = shading.elapsed().as_secs_f64();
    let exr = args.out.with_extension("exr");
    let mut failures: Vec<String> = [
        outputs::write_or_fallback(&args.out, |p| write_png(&lub, p, args.exposure)),
        outputs::write_or_fallback(&exr, |p| write_exr(&lub, p)),
    ]
    .into_iter()
    .filter_map(Result::err)
    .collect();
    let report = solver.report();
    println!(
        "{}: shaded {} ({} balances, {:?}) on rank 0 of {} ranks; wrote {} and {}",
        scene.name,
        path.display(),
        report.balances,
        report.stop,
        comm.size(),
        args.out.display(),
        exr.display()
    );
    if let Some(stats) = &args.stats {
        let text = serde_json::to_string_pretty(&serde_json::json!({
            "scene": scene.name,
            "strategy": "from-solution",
            "ranks": comm.size(),
            "stop": report.stop,
            "budget": report.budget,
            "balances": report.balances,
            "seconds_total": start.elapsed().as_secs_f64(),
            "seconds_shade": seconds_shade,
            "options": solver.options(),
        }))?;
        if let Err(e) = outputs::write_or_fallback(stats, |p| std::fs::write(p, &text)) {
            failures.push(e);
        }
    }
    match failures.pop() {
        None => Ok(false),
        Some(last) => {
            for f in &failures {
                let line = format!("error: {f}\n");
                std::io::stderr().write_all(line.as_bytes()).ok();
            }
            Err(last.into())
        }
    }
}

fn main() {
    let args: Args = solve_args::parse_or_exit();
    let Some(universe) = mpi::initialize() else {
        eprintln!("error: MPI could not be initialised (already initialised?)");
        std::process::exit(1);
    };
    let comm = MpiComm::new(universe.world());
    let interrupt = fiat::Interrupt::new();
    if let Err(e) = on_interrupt(&interrupt) {
        eprintln!("warning: Ctrl-C will not stop gracefully: {e}");
    }
    let code = match run(&comm, &args, &interrupt) {
        Ok(false) => 0,
        Ok(true) => INTERRUPTED,
        Err(e) => {
            // One write a line: the ranks' lines reach mpirun's stderr whole.
            let line = format!("error: {e}\n");
            std::io::stderr().write_all(line.as_bytes()).ok();
            1
        }
    };
    // MPI is finalised when the universe is dropped, before the process exits.
    drop(comm);
    drop(universe);
    std::process::exit(code);
}
