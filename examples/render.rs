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

use clap::Parser;

#[path = "shared/outputs.rs"]
mod outputs;
#[path = "shared/solve_args.rs"]
mod solve_args;
use fiat::output::{write_exr, write_png};
use fiat::{Interrupt, MemoryPlan, Shader, StopReason};
use indicatif::{ProgressBar, ProgressStyle};
use solve_args::{count, image_side, SolveArgs};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

/// Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it).
const INTERRUPTED: i32 = 130;

/// Stack bytes a worker thread reserves (the standard library's default), for the memory plan.
const THREAD_STACK_BYTES: u64 = 2 << 20;

#[derive(Parser, Debug)]
#[command(about = "Render a scene with FIAT (balance, then shade)")]
struct Args {
    /// Built-in scene (scene1, scene2, scene3, scene2a, scene3a, cornell, cornell-glossy) or
    /// a scene .json file.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Output PNG; the linear image goes beside it with the .exr extension. Its folder must
    /// exist.
    #[arg(long, default_value = "fiat.png")]
    out: PathBuf,
    /// Write run statistics as one JSON object to this file (its folder must exist).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Write a PNG of the LUB every `--snapshot-every` balances into this folder (created).
    #[arg(long)]
    snapshots: Option<PathBuf>,
    /// Balances between snapshots (1..=2^30).
    #[arg(long, default_value_t = 100, value_parser = count)]
    snapshot_every: u32,
    /// Image width, 1..=32768 (default: the scene camera's).
    #[arg(long, value_parser = image_side)]
    width: Option<u32>,
    /// Image height, 1..=32768 (default: the scene camera's).
    #[arg(long, value_parser = image_side)]
    height: Option<u32>,
    /// Leave out zero-area triangles of a scene file (counted in a warning) instead of
    /// refusing the file.
    #[arg(long)]
    skip_degenerate: bool,
    /// Radiance that maps to white is 1 / exposure (finite, > 0).
    #[arg(long, default_value_t = 1.0, value_parser = positive_finite)]
    exposure: f32,
    #[command(flatten)]
    solve: SolveArgs,
}

/// A finite number > 0 (the exposure).
fn positive_finite(s: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{v} must be finite and > 0"));
    }
    Ok(v)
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
    if let Some(dir) = &args.snapshots {
        outputs::check_folder(dir, "--snapshots")?;
    }
    let load = fiat::io::LoadOptions {
        degenerate: if args.skip_degenerate {
            fiat::io::Degenerate::Skip
        } else {
            fiat::io::Degenerate::Reject
        },
    };
    let loaded = fiat::io::scene_by_name_or_file_with(&args.scene, load)?;
    if let Some(first) = loaded.warnings.first() {
        eprintln!(
            "warning: {} zero-area triangles skipped (first: {first})",
            loaded.skipped_triangles()
        );
    }
    let scene = loaded.scene;
    let shade = args.solve.shade_options();
    let mut camera = scene.camera.ok_or("the scene has no camera")?;
    camera.width = args.width.unwrap_or(camera.width);
    camera.height = args.height.unwrap_or(camera.height);
    camera.validate()?;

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
    let mut plan = MemoryPlan::for_image(&camera);
    plan.add(
        "worker threads' stacks",
        format!("--threads {threads}"),
        threads as u64 * THREAD_STACK_BYTES,
    );
    let options = args
        .solve
        .solve_options_within(&plan, "--width, --height and --threads")?;

    let mut strategy = fiat::parallel::by_name(&args.solve.strategy, threads)?;
    let mut solver =
        fiat::parallel::solver(&scene, options, strategy.as_mut()).map_err(|e| match e {
            fiat::parallel::ParallelError::Setup(fiat::FiatError::TooLarge { .. }) => format!(
                "{e}: what --memory-limit-mib {} leaves after the image and the threads",
                args.solve.memory_limit_mib
            )
            .into(),
            e => Box::<dyn std::error::Error>::from(e),
        })?;
    solver.set_interrupt(interrupt.clone());
    let shader = Shader::new(&solver.transport(), camera, shade)?;
    let setup = start.elapsed().as_secs_f64();
    let bar = ProgressBar::new(1000);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {msg}",
    )?);
    eprintln!(
        "balancing {} leaves (Ctrl-C stops at the next balance and writes the light so far)",
        solver.octree().leaves().len()
    );
    let mut lub = shader.new_lub();
    let every = args.snapshot_every as usize;
    let mut failures: Vec<String> = Vec::new();
    let mut snapshots = args.snapshots.clone();
    let threshold = options.threshold;
    let report = fiat::parallel::solve_progressive(
        &mut solver,
        strategy.as_mut(),
        &shader,
        &mut lub,
        every,
        |lub, budget, balances| {
            let left = budget.unprocessed_fraction();
            // Progress on a log scale from all power unprocessed to the threshold.
            let done = (left.max(threshold).ln() / threshold.ln()).clamp(0.0, 1.0);
            bar.set_position((done * 1000.0) as u64);
            bar.set_message(format!(
                "{balances} balances, unprocessed {:.2e} of emitted",
                left
            ));
            if let Some(dir) = &snapshots {
                let path = dir.join(format!("lub-{balances:06}.png"));
                if let Err(e) = write_png(lub, &path, args.exposure) {
                    // A snapshot lost is reported, and the solve goes on.
                    eprintln!("warning: snapshots stopped: {e}");
                    failures.push(format!("snapshots stopped at balance {balances}: {e}"));
                    snapshots = None;
                }
            }
            ControlFlow::Continue(())
        },
    )?;
    bar.finish_and_clear();
    let interrupted = report.stop == StopReason::Interrupted;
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
        let stats = serde_json::json!({
            "scene": scene.name,
            "strategy": strategy.name(),
            "threads": strategy.threads(),
            "stop": format!("{:?}", report.stop),
            "emitted": b.emitted.to_array(),
            "absorbed": b.absorbed.to_array(),
            "escaped": b.escaped.to_array(),
            "unprocessed": b.unprocessed.to_array(),
            "normalisation_loss": b.normalisation_loss.to_array(),
            "relative_imbalance": b.relative_imbalance(),
            "balances": report.balances,
            "leaves": solver.octree().leaves().len(),
            "seconds_total": total,
            "seconds_serial": setup,
            "light_field_bytes": solver.field().bytes(),
            "first_flight_bytes": first_flight_bytes,
            "memory_estimate_bytes": memory.total(),
            "memory_limit_bytes": limit,
        });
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
