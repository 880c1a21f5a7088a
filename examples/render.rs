//! The main job: balance a scene, shade it, write `fiat.png` (tone mapped) and `fiat.exr`
//! (linear radiance), print the budget.
//!
//! `cargo run --release --example render` renders the built-in scene 2; `--help` lists flags.

use clap::Parser;

#[path = "shared/solve_args.rs"]
mod solve_args;
use fiat::output::{write_exr, write_png};
use fiat::Shader;
use indicatif::{ProgressBar, ProgressStyle};
use solve_args::SolveArgs;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "Render a scene with FIAT (balance, then shade)")]
struct Args {
    /// Built-in scene (scene1, scene2, scene3, scene2a, scene3a) or a scene .json file.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Output PNG; the linear image goes beside it with the .exr extension.
    #[arg(long, default_value = "fiat.png")]
    out: PathBuf,
    /// Write run statistics as one JSON object to this file.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Write a PNG of the LUB every `--snapshot-every` balances into this folder.
    #[arg(long)]
    snapshots: Option<PathBuf>,
    /// Balances between snapshots.
    #[arg(long, default_value_t = 100)]
    snapshot_every: usize,
    /// Image width (default: the scene camera's).
    #[arg(long)]
    width: Option<u32>,
    /// Image height (default: the scene camera's).
    #[arg(long)]
    height: Option<u32>,
    /// Leave out zero-area triangles of a scene file (counted in a warning) instead of
    /// refusing the file.
    #[arg(long)]
    skip_degenerate: bool,
    /// Radiance that maps to white is 1 / exposure.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    #[command(flatten)]
    solve: SolveArgs,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let start = Instant::now();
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
    let options = args.solve.solve_options()?;
    let shade = args.solve.shade_options()?;
    let mut camera = scene.camera.ok_or("the scene has no camera")?;
    camera.width = args.width.unwrap_or(camera.width);
    camera.height = args.height.unwrap_or(camera.height);
    let mut strategy = fiat::parallel::by_name(&args.solve.strategy, args.solve.threads)?;
    let mut solver = fiat::parallel::solver(&scene, options, strategy.as_mut())?;
    let shader = Shader::new(&solver.transport(), camera, shade)?;
    let setup = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.snapshots {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let bar = ProgressBar::new(1000);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {msg}",
    )?);
    let mut lub = shader.new_lub();
    let every = args.snapshot_every.max(1);
    let mut snapshot_error = None;
    let report = fiat::parallel::solve_progressive(
        &mut solver,
        strategy.as_mut(),
        &shader,
        &mut lub,
        every,
        |lub, budget, balances| {
            let left = budget.unprocessed_fraction();
            // Progress on a log scale from all power unprocessed to the threshold.
            let done = (left.max(options.threshold).ln() / options.threshold.ln()).clamp(0.0, 1.0);
            bar.set_position((done * 1000.0) as u64);
            bar.set_message(format!(
                "{balances} balances, unprocessed {:.2e} of emitted",
                left
            ));
            if let Some(dir) = &args.snapshots {
                let path = dir.join(format!("lub-{balances:06}.png"));
                if let Err(e) = write_png(lub, &path, args.exposure) {
                    snapshot_error = Some(e);
                    return ControlFlow::Break(());
                }
            }
            ControlFlow::Continue(())
        },
    )?;
    bar.finish();
    if let Some(e) = snapshot_error {
        return Err(e.into());
    }
    write_png(&lub, &args.out, args.exposure)?;
    let exr = args.out.with_extension("exr");
    write_exr(&lub, &exr)?;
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
        let stats = serde_json::json!({
            "scene": scene.name,
            "strategy": strategy.name(),
            "threads": strategy.threads(),
            "emitted": b.emitted.to_array(),
            "absorbed": b.absorbed.to_array(),
            "escaped": b.escaped.to_array(),
            "unprocessed": b.unprocessed.to_array(),
            "normalisation_loss": b.normalisation_loss.to_array(),
            "balances": report.balances,
            "leaves": solver.octree().leaves().len(),
            "seconds_total": total,
            "seconds_serial": setup,
            "light_field_bytes": solver.field().bytes(),
            "first_flight_bytes": solver.first_flight().map_or(0, |f| f.field().bytes()),
        });
        std::fs::write(path, serde_json::to_string_pretty(&stats)?)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
