//! Solves a built-in scene (or a scene file) serially and prints its power budget.
//!
//! `cargo run --release --example budget -- [scene|FILE.json] [sexels] [max_depth] [max_objects] [skip_empty 0|1]`

use fiat::{SolveOptions, Solver};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map_or("scene2", String::as_str);
    let scene = match fiat::io::scene_by_name_or_file(name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let mut options = SolveOptions::default();
    let num = |i: usize| args.get(i).and_then(|s| s.parse::<usize>().ok());
    if let Some(n) = num(1) {
        options.sexels = n;
    }
    if let Some(n) = num(2) {
        options.max_depth = n as u32;
    }
    if let Some(n) = num(3) {
        options.max_objects = n;
    }
    if let Some(n) = num(4) {
        options.skip_empty = n != 0;
    }
    let start = Instant::now();
    let mut solver = match Solver::new(&scene, options) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let setup = start.elapsed();
    while solver.step().is_some() {
        if solver.balances() % 50 == 0 {
            eprintln!(
                "{} balances, unprocessed {:.4} of emitted, {:.1} s",
                solver.balances(),
                solver.budget().unprocessed_fraction(),
                start.elapsed().as_secs_f64()
            );
        }
    }
    let report = solver.report();
    let total = start.elapsed();
    let b = report.budget;
    let lit = solver.field().layout().cells();
    println!(
        "scene {name}: {} leaves ({lit} hold light), light field {:.1} MB",
        solver.octree().leaves().len(),
        solver.field().bytes() as f64 / 1e6
    );
    println!(
        "setup {:.3} s, solve {:.3} s, {} balances, stop {:?}",
        setup.as_secs_f64(),
        (total - setup).as_secs_f64(),
        report.balances,
        report.stop
    );
    if let Some(h) = solver.hit_paths() {
        let (sources, runs) = h.counts();
        println!(
            "hit paths {:.1} MB ({sources} sources, {runs} runs), beam paths {:.1} MB",
            h.bytes() as f64 / 1e6,
            solver.beam_paths().map_or(0, |p| p.bytes()) as f64 / 1e6
        );
    }
    println!("emitted            {:?}", b.emitted.to_array());
    println!("absorbed           {:?}", b.absorbed.to_array());
    println!("escaped            {:?}", b.escaped.to_array());
    println!("unprocessed        {:?}", b.unprocessed.to_array());
    println!("normalisation loss {:?}", b.normalisation_loss.to_array());
    println!("truncation loss    {:?}", b.truncation_loss.to_array());
    println!("rounding           {:?}", b.rounding.to_array());
    println!("incident           {:?}", b.incident.to_array());
    println!("relative imbalance {:e}", b.relative_imbalance());
}
