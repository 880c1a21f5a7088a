//! The main job: balance a scene, shade it, write `fiat.png` (tone mapped) and `fiat.exr`
//! (linear radiance), print the budget.
//!
//! `cargo run --release --example render` renders the built-in scene 2; `--help` lists flags.
//!
//! Nothing a user asked for is lost: every flag is checked when parsed (the error names it and
//! its range), every output folder before the solve, and the whole run's memory (light field,
//! image, shader, threads) against `--memory-limit-mib` before anything large is allocated. A
//! file that cannot be written after the solve goes to the temporary folder, and the message
//! says where. Ctrl-C or SIGTERM stops the solve at the next balance and writes the image, the
//! EXR and the stats of the light so far (exit status 130); a second Ctrl-C exits at once.
//!
//! A long solve survives: `--checkpoint FILE` saves the solver's state every
//! `--checkpoint-every` balances, at the end and on Ctrl-C (written by another thread from a
//! copy of the light field, which the memory limit counts), and `--resume FILE` continues it
//! exactly. `--solution FILE` saves the solved light, and `--from-solution FILE` shades it (from
//! any `--eye`, `--look-at`, `--fov`) without balancing.

use clap::Parser;

#[path = "shared/camera_args.rs"]
mod camera_args;
#[path = "shared/outputs.rs"]
mod outputs;
#[path = "shared/save_args.rs"]
mod save_args;
#[path = "shared/solve_args.rs"]
mod solve_args;
use fiat::output::{write_exr, write_png};
use fiat::{Interrupt, MemoryPlan, Shader, Solver, StopReason};
use indicatif::{ProgressBar, ProgressStyle};
use solve_args::{positive_finite, SolveArgs};
use std::path::PathBuf;
use std::time::Instant;

/// Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it).
const INTERRUPTED: i32 = 130;

/// Stack bytes a worker thread reserves (the standard library's default), for the memory plan.
const THREAD_STACK_BYTES: u64 = 2 << 20;

#[derive(Parser, Debug)]
#[command(about = "Render a scene with FIAT (balance, then shade)")]
struct Args {
    /// Built-in scene (scene1, scene2, scene3, scene2a, scene3a, cornell, cornell-glossy,
    /// terrain-1k, terrain-10k, terrain-100k) or
    /// a scene file: .json (with its OBJ), .gltf or .glb.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Output PNG; the linear image goes beside it with the .exr extension. Its folder must
    /// exist.
    #[arg(long, default_value = "fiat.png")]
    out: PathBuf,
    /// Write run statistics as one JSON object to this file (its folder must exist).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Leave out zero-area triangles of a scene file (counted in a warning) instead of
    /// refusing the file.
    #[arg(long)]
    skip_degenerate: bool,
    /// Radiance that maps to white is 1 / exposure (finite, > 0).
    #[arg(long, default_value_t = 1.0, value_parser = positive_finite)]
    exposure: f32,
    #[command(flatten)]
    saves: save_args::SaveArgs,
    #[command(flatten)]
    camera: camera_args::CameraArgs,
    #[command(flatten)]
    solve: SolveArgs,
}

/// Ctrl-C and SIGTERM raise `interrupt`; a second one exits at once.
fn on_interrupt(interrupt: &Interrupt) -> Result<(), ctrlc::Error> {
    let flag = interrupt.clone();
    ctrlc::set_handler(move || {
        if flag.is_raised() {
            eprintln!("\ninterrupted again: exiting at once");
            std::process::exit(INTERRUPTED);
        }
        flag.raise();
        eprintln!("\ninterrupted: stopping at the next balance and writing the light so far (Ctrl-C again quits at once)");
    })
}

/// Runs the job; `Ok(true)` when it was interrupted (everything still written).
fn run(args: Args, interrupt: Interrupt) -> Result<bool, Box<dyn std::error::Error>> {
    let start = Instant::now();
    // Outputs first: a typo in a folder name must not cost a solve.
    outputs::check_file(&args.out, "--out")?;
    if let Some(path) = &args.stats {
        outputs::check_file(path, "--stats")?;
    }
    if let Some(dir) = &args.saves.snapshots {
        outputs::check_folder(dir, "--snapshots")?;
    }
    if let Some(path) = &args.saves.checkpoint {
        outputs::check_file(path, "--checkpoint")?;
    }
    if let Some(path) = &args.saves.solution {
        outputs::check_file(path, "--solution")?;
    }
    if let Some(path) = &args.saves.write_gltf {
        outputs::check_file(path, "--write-gltf")?;
    }
    if let Some(path) = &args.saves.bake {
        outputs::check_file(path, "--bake")?;
    }
    let load = fiat::io::LoadOptions::default().with_degenerate(if args.skip_degenerate {
        fiat::io::Degenerate::Skip
    } else {
        fiat::io::Degenerate::Reject
    });
    let loaded = fiat::io::scene_by_name_or_file_with(&args.scene, load)?;
    let skipped = loaded.skipped_triangles();
    let mut first_skipped = None;
    for w in &loaded.warnings {
        match w {
            fiat::io::Warning::SkippedDegenerate { .. }
            | fiat::io::Warning::SkippedDegenerateGltf { .. } => {
                first_skipped.get_or_insert(w);
            }
            other => eprintln!("warning: {other}"),
        }
    }
    if let Some(first) = first_skipped {
        eprintln!("warning: {skipped} zero-area triangles skipped (first: {first})");
    }
    let mut scene = loaded.scene;
    args.solve.apply_normals(&mut scene);
    let shade = args.solve.shade_options();
    let camera = args
        .camera
        .apply(scene.camera.ok_or("the scene has no camera")?)?;
    if let Some(path) = &args.saves.write_gltf {
        let mut out = scene.clone();
        out.camera = Some(camera);
        fiat::io::gltf_write::write_gltf(&out, path)?;
        eprintln!("wrote the scene to {}", path.display());
    }

    // Everything sized by the image and the threads, before any of it is allocated; the light
    // field (which the solver estimates and refuses itself) gets what is left.
    let limit = args.solve.memory_limit_bytes();
    let threads = fiat::parallel::worker_count(args.solve.threads)?;
    if threads > fiat::parallel::available_cores() {
        eprintln!(
            "warning: {threads} threads on {} cores: the threads take turns",
            fiat::parallel::available_cores()
        );
    }
    let mut plan = MemoryPlan::for_image(&camera, &args.solve.shade_options());
    // The solver settings of a saved solution are the file's, read once: they shape the light
    // shading reads (and its lattices), as the flags do otherwise.
    let saved = args
        .saves
        .from_solution
        .as_deref()
        .map(fiat::checkpoint::saved_options)
        .transpose()?;
    plan.add_shading(
        &scene,
        &saved.unwrap_or_else(|| args.solve.solve_options()),
        &shade,
    );
    plan.add(
        "worker threads' stacks",
        format!("--threads {threads}"),
        threads as u64 * THREAD_STACK_BYTES,
    );
    let mut options = args
        .solve
        .solve_options_within(&plan, "--width, --height and --threads")?;
    if args.saves.checkpoint.is_some() && args.saves.from_solution.is_none() {
        // Checkpoints are written from a copy of the light field while the solve goes on: the
        // field's share of the limit holds three fields (the field, its first flight, the
        // copy) where the solver counts two.
        options.memory_limit_bytes = options.memory_limit_bytes / 3 * 2;
    }
    let from_file = args
        .saves
        .resume
        .as_ref()
        .or(args.saves.from_solution.as_ref());
    if let Some(saved) = saved {
        // The solver settings are the file's; the memory limit is this run's.
        options = saved.with_memory_limit_bytes(options.memory_limit_bytes);
    }

    let mut strategy = fiat::parallel::by_name(&args.solve.strategy, threads)?;
    // A large scene's setup takes seconds (the octree, every beam's path, the emitters' first
    // flight, the shading's tables): a spinner with the time says it is under way.
    let spinner = Spinner::start(ProgressStyle::with_template(
        "{elapsed_precise} {spinner} {msg}",
    )?);
    spinner.set_message(format!(
        "setting up {} triangles: octree, beam paths, the emitters' first flight",
        scene.triangles.len()
    ));
    let built = match from_file {
        Some(path) => Solver::resume_with(&scene, options, path).map_err(Into::into),
        None => fiat::parallel::solver(&scene, options, strategy.as_mut()),
    };
    let mut solver = built.map_err(|e| match e {
        fiat::parallel::ParallelError::Setup(fiat::FiatError::TooLarge { .. }) => format!(
            "{e}: what --memory-limit-mib {} leaves after the image and the threads",
            args.solve.memory_limit_mib
        )
        .into(),
        e => Box::<dyn std::error::Error>::from(e),
    })?;
    if let Some(path) = from_file {
        spinner.suspend(|| {
            eprintln!(
                "loaded {} ({} balances so far)",
                path.display(),
                solver.balances()
            )
        });
    }
    solver.set_interrupt(interrupt.clone());
    spinner.set_message("setting up the shading: the leaves the eye rays see, shadow lists");
    let shader = Shader::new(&solver.transport(), camera, shade)?;
    drop(spinner);
    let setup = start.elapsed().as_secs_f64();
    let mut failures: Vec<String> = Vec::new();
    let mut saves = Saves::default();
    let report = if args.saves.from_solution.is_some() {
        solver.report()
    } else {
        balance(
            &args,
            &mut solver,
            strategy.as_mut(),
            &shader,
            &mut saves,
            &mut failures,
        )?
    };
    let interrupted = report.stop == StopReason::Interrupted;
    if let Some(path) = &args.saves.checkpoint {
        saves.write(&solver, path, false, &mut failures);
    }
    // The first flight (which a solution file and the image need; a checkpoint holds it only
    // if it was made before), its rays cast on the strategy's threads; after an interrupt the
    // saves come first.
    if let (Some(pool), false) = (strategy.pool(), interrupted) {
        fiat::parallel::shading::first_flight_on(pool, &solver);
    }
    if let Some(path) = &args.saves.solution {
        saves.write(&solver, path, true, &mut failures);
    }
    // Every pixel is independent: shade on the run's threads (the paper's interleaving); the
    // image is the same on any number of them.
    let lub = {
        let view = solver.light_view();
        let mut lub = shader.new_lub();
        fiat::parallel::shading::shade_interleaved(&shader, &view, &mut lub, threads);
        lub
    };
    if interrupted {
        eprintln!(
            "interrupted after {} balances: writing the light so far",
            report.balances
        );
    }
    let exr = args.out.with_extension("exr");
    let written = [
        outputs::write_or_fallback(&args.out, |p| write_png(&lub, p, args.exposure)),
        outputs::write_or_fallback(&exr, |p| write_exr(&lub, p)),
    ];
    failures.extend(written.into_iter().filter_map(Result::err));
    if let Some(path) = &args.saves.bake {
        let mut options = fiat::bake::BakeOptions::default();
        options.exposure = args.exposure;
        options.shade = shade;
        let baked = fiat::bake::bake(&solver, &scene, &options)?;
        fiat::io::gltf_write::write_gltf_with(&baked.scene, Some(&baked.colors), path)?;
        eprintln!(
            "baked {} triangles into {}",
            baked.scene.triangles.len(),
            path.display()
        );
    }
    let total = start.elapsed().as_secs_f64();
    let b = report.budget;
    println!(
        "{}: {} balances ({:?}), {} leaves, light field {:.1} MB, {:.2} s",
        scene.name,
        report.balances,
        report.stop,
        solver.octree().leaves().len(),
        solver.field().bytes() as f64 / 1e6,
        total
    );
    println!("  emitted            {:.6?}", b.emitted.to_array());
    println!("  absorbed           {:.6?}", b.absorbed.to_array());
    println!("  escaped            {:.6?}", b.escaped.to_array());
    println!("  unprocessed        {:.6?}", b.unprocessed.to_array());
    println!(
        "  normalisation loss {:.3e}",
        b.normalisation_loss.max_element()
    );
    println!("  wrote {} and {}", args.out.display(), exr.display());
    if let Some(path) = &args.stats {
        let first_flight_bytes = solver.first_flight().map_or(0, |f| f.field().bytes());
        let mut memory = plan.clone();
        memory.add(
            "the light field",
            "the octree and options",
            solver.field().bytes() as u64,
        );
        memory.add(
            "the first flight's light field",
            "the octree and options",
            first_flight_bytes as u64,
        );
        memory.add(
            "the beam paths and face crossings",
            "the octree and options",
            solver.beam_paths().map_or(0, |p| p.bytes()) + solver.face_crossings().bytes(),
        );
        memory.add(
            "the hit paths (the cells' sources and their runs)",
            "the octree and options",
            solver.hit_paths().map_or(0, |p| p.bytes()),
        );
        let stats = Stats {
            scene: &scene.name,
            strategy: strategy.name(),
            threads: strategy.threads(),
            stop: report.stop,
            budget: b,
            relative_imbalance: b.relative_imbalance(),
            balances: report.balances,
            leaves: solver.octree().leaves().len(),
            seconds_total: total,
            seconds_serial: setup,
            light_field_bytes: solver.field().bytes(),
            first_flight_bytes,
            beam_paths_bytes: solver.beam_paths().map_or(0, |p| p.bytes()),
            hit_paths_bytes: solver.hit_paths().map_or(0, |p| p.bytes()),
            face_crossings_bytes: solver.face_crossings().bytes(),
            lobe_sums_bytes: solver.reflectance().sums_bytes(),
            memory_estimate_bytes: memory.total(),
            memory_limit_bytes: limit,
            checkpoint_bytes: saves.bytes,
            seconds_saving: saves.seconds,
            options: solver.options(),
        };
        let text = serde_json::to_string_pretty(&stats)?;
        if let Err(e) = outputs::write_or_fallback(path, |p| std::fs::write(p, &text)) {
            failures.push(e);
        }
    }
    if failures.is_empty() {
        Ok(interrupted)
    } else {
        for f in &failures[..failures.len() - 1] {
            eprintln!("error: {f}");
        }
        Err(failures.pop().unwrap_or_default().into())
    }
}

/// What `--stats` writes: one JSON object, the budget's terms flattened into it (each an
/// `[r, g, b]` array) and the solve's options under `options`.
#[derive(serde::Serialize)]
struct Stats<'a> {
    scene: &'a str,
    strategy: &'static str,
    threads: usize,
    stop: StopReason,
    #[serde(flatten)]
    budget: fiat::Budget,
    relative_imbalance: f64,
    balances: usize,
    leaves: usize,
    seconds_total: f64,
    seconds_serial: f64,
    light_field_bytes: u64,
    first_flight_bytes: u64,
    beam_paths_bytes: u64,
    hit_paths_bytes: u64,
    face_crossings_bytes: u64,
    lobe_sums_bytes: u64,
    memory_estimate_bytes: u64,
    memory_limit_bytes: u64,
    checkpoint_bytes: u64,
    seconds_saving: f64,
    options: &'a fiat::SolveOptions,
}

/// Saved solves written during the run, and what they cost the solve.
#[derive(Default)]
struct Saves {
    /// Files written.
    count: usize,
    /// Bytes of the last one.
    bytes: u64,
    /// Seconds the solve spent on saves: copying the state, waiting for a write, final saves.
    seconds: f64,
    /// The checkpoint being written by another thread.
    writing: Option<std::thread::JoinHandle<Result<u64, String>>>,
}

impl Saves {
    /// Saves `solver` to `path` now (with its first flight when `solution`), after the write
    /// in progress; one that fails goes to the temporary folder, and the failure is added to
    /// `failures`.
    fn write(
        &mut self,
        solver: &Solver,
        path: &std::path::Path,
        solution: bool,
        failures: &mut Vec<String>,
    ) {
        let t = Instant::now();
        self.wait();
        let bytes = std::cell::Cell::new(0);
        let save = |p: &std::path::Path| {
            let written = if solution {
                solver.save_solution(p)
            } else {
                solver.checkpoint(p)
            };
            written.map(|b| bytes.set(b))
        };
        let result = outputs::write_or_fallback(path, save);
        self.seconds += t.elapsed().as_secs_f64();
        if bytes.get() > 0 {
            self.count += 1;
            self.bytes = bytes.get();
        }
        match result {
            Ok(()) => eprintln!(
                "saved {} at balance {} ({:.1} MB)",
                path.display(),
                solver.balances(),
                self.bytes as f64 / 1e6
            ),
            Err(e) => {
                eprintln!("warning: {e}");
                failures.push(e);
            }
        }
    }

    /// Starts a checkpoint of `solver` to `path` on another thread, after the one in progress:
    /// the solve pays for a copy of the light field only. A checkpoint that fails is a warning,
    /// and the solve goes on.
    fn start(&mut self, solver: &Solver, path: &std::path::Path, bar: &ProgressBar) {
        let t = Instant::now();
        self.wait();
        match solver.snapshot() {
            Ok(snapshot) => {
                let (path, bar) = (path.to_owned(), bar.clone());
                self.writing = Some(std::thread::spawn(move || {
                    let written = snapshot.write(&path);
                    bar.suspend(|| match &written {
                        Ok(bytes) => eprintln!(
                            "saved {} at balance {} ({:.1} MB)",
                            path.display(),
                            snapshot.balances(),
                            *bytes as f64 / 1e6
                        ),
                        Err(e) => eprintln!("warning: checkpoint skipped: {e}"),
                    });
                    written.map_err(|e| e.to_string())
                }));
            }
            Err(e) => bar.suspend(|| eprintln!("warning: checkpoint skipped: {e}")),
        }
        self.seconds += t.elapsed().as_secs_f64();
    }

    /// Waits for the checkpoint being written, if any.
    fn wait(&mut self) {
        if let Some(writing) = self.writing.take() {
            if let Ok(Ok(bytes)) = writing.join() {
                self.count += 1;
                self.bytes = bytes;
            }
        }
    }
}

/// A spinner on stderr while the setup runs, cleared when dropped (on an error too, so that
/// the error is the last line).
struct Spinner(ProgressBar);

impl Spinner {
    fn start(style: ProgressStyle) -> Self {
        let bar = ProgressBar::new_spinner();
        bar.set_style(style);
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        Spinner(bar)
    }
}

impl std::ops::Deref for Spinner {
    type Target = ProgressBar;
    fn deref(&self) -> &ProgressBar {
        &self.0
    }
}

impl Drop for Spinner {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}

/// Balances `solver` with `strategy` to its stop: a progress bar, a snapshot of the LUB every
/// `--snapshot-every` balances (shaded only where the light changed) and a checkpoint every
/// `--checkpoint-every`.
fn balance(
    args: &Args,
    solver: &mut Solver,
    strategy: &mut dyn fiat::parallel::Strategy,
    shader: &Shader,
    saves: &mut Saves,
    failures: &mut Vec<String>,
) -> Result<fiat::SolveReport, Box<dyn std::error::Error>> {
    let bar = ProgressBar::new(1000);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {msg}",
    )?);
    eprintln!(
        "balancing {} leaves (Ctrl-C stops at the next balance and writes the light so far)",
        solver.octree().leaves().len()
    );
    let every = args.saves.snapshot_every as usize;
    let mut snapshots = args.saves.snapshots.clone();
    let mut lub = snapshots.as_ref().map(|_| shader.new_lub());
    while fiat::parallel::step(solver, strategy)?.is_some() {
        let balances = solver.balances();
        if let Some(path) = &args.saves.checkpoint {
            if balances % args.saves.checkpoint_every as usize == 0 {
                saves.start(solver, path, &bar);
            }
        }
        if balances % every != 0 {
            continue;
        }
        let progress = solver.progress();
        bar.set_position((progress.fraction() * 1000.0) as u64);
        bar.set_message(format!(
            "{balances} balances, unprocessed {:.2e} of emitted",
            progress.unprocessed
        ));
        if let (Some(dir), Some(lub)) = (&snapshots, lub.as_mut()) {
            let dirty = solver.take_dirty();
            let view = solver.light_view();
            for leaf in dirty {
                shader.shade_cell(&view, leaf, lub);
            }
            let path = dir.join(format!("lub-{balances:06}.png"));
            if let Err(e) = write_png(lub, &path, args.exposure) {
                // A snapshot lost is reported, and the solve goes on.
                eprintln!("warning: snapshots stopped: {e}");
                failures.push(format!("snapshots stopped at balance {balances}: {e}"));
                snapshots = None;
            }
        }
    }
    bar.finish_and_clear();
    Ok(solver.report())
}

fn main() {
    let args: Args = solve_args::parse_or_exit();
    let interrupt = Interrupt::new();
    if let Err(e) = on_interrupt(&interrupt) {
        eprintln!("warning: Ctrl-C will not stop gracefully: {e}");
    }
    match run(args, interrupt) {
        Ok(false) => {}
        Ok(true) => std::process::exit(INTERRUPTED),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
