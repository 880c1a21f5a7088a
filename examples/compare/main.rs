//! The paper's section 9 tables for every strategy: total time, serial time, speedup S,
//! utilisation PU, scaled S' and PU', size, and the counters that explain them.
//!
//! `cargo run --release --example compare -- --preset small --repeats 3 --plot plots`
//! Definitions (docs/design.md section 8): t_n is the median wall time on n threads, t_1 the plain
//! serial solver's; S_n = t_1 / t_n; PU_n = S_n / n; s = time in serial parts (setup: octree,
//! emitter sampling; and everything outside the strategy's balance_cell and distribute:
//! scheduling, bookkeeping);
//! S'_n = (t_1 - s) / (t_n - s); PU'_n = S'_n / n.
//!
//! The repeats are interleaved: each repeat runs every configuration once, t_1 included, so a
//! change in the machine's speed during a table moves every row alike. Each table ends with a
//! reference row (`independent-serial`): n serial solves at once, sharing no data, with PU =
//! t_1 / t_n. It is what the machine gives to work that never communicates, but each solve
//! holds its own light field, so it also has n times the memory traffic of one solve: a
//! strategy may beat it (`--no-reference` skips it).

mod plot;

use clap::Parser;
use fiat::kernel::{Scratch, Tally, Transport};
use fiat::parallel::{self, RunStats, Strategy};
use fiat::SolveOptions;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "Compare FIAT's parallel strategies on the paper's scenes")]
struct Args {
    /// Scenes, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "scene1,scene2,scene3,scene2a,scene3a"
    )]
    scenes: Vec<String>,
    /// Strategies, comma separated (kebab-case names).
    #[arg(long, value_delimiter = ',')]
    strategies: Option<Vec<String>>,
    /// Thread counts, comma separated (default 1 to the available cores).
    #[arg(long, value_delimiter = ',')]
    threads: Option<Vec<usize>>,
    /// Runs per configuration; medians are quoted with min and max.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Settings: `small` (48 directions, 2x2 sexels, depth 2) or `default` (the library's).
    #[arg(long, default_value = "default")]
    preset: String,
    /// Write one JSON record per (scene, strategy, threads) to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Write speedup and utilisation graphs (SVG and PNG, one per scene) into this folder.
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
    /// Print the tables as Markdown (for docs/results.md); with `--from`, of earlier records.
    #[arg(long)]
    markdown: bool,
    /// Measure nothing: draw `--plot` (or print `--markdown`) from the records of earlier
    /// `--json` runs.
    #[arg(long, value_delimiter = ',')]
    from: Vec<std::path::PathBuf>,
    /// Skip the reference row `independent-serial` (n serial solves run at once, sharing no
    /// data), measured for every thread count above 1 by default.
    #[arg(long)]
    no_reference: bool,
}

/// The row name of the reference: `n` independent serial solves at once.
const REFERENCE: &str = "independent-serial";

/// One row of a table: a (scene, strategy, threads) configuration over its repeats.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Record {
    scene: String,
    strategy: String,
    threads: usize,
    repeats: usize,
    /// Median, min and max wall time, s.
    t_median: f64,
    t_min: f64,
    t_max: f64,
    /// Median time outside the strategy's balance_cell and distribute, s.
    serial_seconds: f64,
    /// Median time of the setup (octree, tables, the emitters' first flight:
    /// `parallel::solver`), s; the rest of `t_median` balances cells. Absent (0) from records
    /// written before it was kept.
    #[serde(default)]
    setup_seconds: f64,
    /// The table's t_1 setup time (the plain serial solver's), s.
    #[serde(default)]
    t1_setup_seconds: f64,
    /// Utilisation of the setup alone, and of the balancing alone (t_1's part over n times
    /// this row's part): where a row's utilisation is lost.
    #[serde(default)]
    setup_utilisation: f64,
    #[serde(default)]
    balance_utilisation: f64,
    /// The table's t_1 and s (the plain serial solver's), and its balances. Absent (0) from
    /// records written before they were kept.
    #[serde(default)]
    t1: f64,
    #[serde(default)]
    t1_serial_seconds: f64,
    #[serde(default)]
    balances: usize,
    speedup: f64,
    utilisation: f64,
    scaled_speedup: f64,
    scaled_utilisation: f64,
    /// Light field plus the strategy's buffers, MB.
    size_mb: f64,
    oversubscribed: bool,
    /// Counters of the median run, summed over threads.
    lock_wait_ms: f64,
    barrier_wait_ms: f64,
    /// Summed delays from a phase's start to each thread's task starting (hand-over, wake-up).
    #[serde(default)]
    start_delay_ms: f64,
    /// Tasks started 100 us or more after their phase (the thread was not running then).
    /// Absent from records written before it was counted.
    #[serde(default)]
    late_starts: u64,
    barriers: u64,
    buffer_flushes: u64,
    imbalance: f64,
    beams: u64,
    hits: u64,
    directions_written: u64,
    buffer_bytes: u64,
}

/// Times the strategy's calls (balance_cell, and the setup's distribute and cast), so the
/// serial remainder can be measured.
struct Timed<'a> {
    inner: &'a mut dyn Strategy,
    inside: Duration,
}

impl Strategy for Timed<'_> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn threads(&self) -> usize {
        self.inner.threads()
    }
    fn balance_cell(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        pending: &mut [fiat::glam::Vec3],
        gathered: &mut [fiat::glam::Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    ) {
        let t = Instant::now();
        self.inner
            .balance_cell(tr, leaf, pending, gathered, tally, scratch);
        self.inside += t.elapsed();
    }
    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[fiat::kernel::Hit],
        pending: &mut [fiat::glam::Vec3],
        tally: &mut Tally,
        bins: &mut fiat::kernel::HitBins,
    ) {
        let t = Instant::now();
        self.inner.distribute(tr, leaf, hits, pending, tally, bins);
        self.inside += t.elapsed();
    }
    fn cast(
        &mut self,
        tr: &Transport<'_>,
        samples: &[fiat::shoot::Sample],
        shots: &mut [Vec<fiat::shoot::Shot>],
    ) {
        let t = Instant::now();
        self.inner.cast(tr, samples, shots);
        self.inside += t.elapsed();
    }
    fn stats(&self) -> RunStats {
        self.inner.stats()
    }
    fn pool(&self) -> Option<&std::sync::Arc<parallel::rayon::ThreadPool>> {
        self.inner.pool()
    }
}

fn options(preset: &str, scene: &str) -> Result<SolveOptions, String> {
    let d = SolveOptions::default();
    let base = match preset {
        "small" => d
            .with_directions(48)
            .with_sexels(2)
            .with_max_depth(2)
            .with_threshold(1e-2),
        "default" => d,
        other => return Err(format!("--preset: `{other}` is not small or default")),
    };
    Ok(if scene == "scene1" {
        base.with_max_depth(base.max_depth + 1)
            .with_max_objects(8)
            .with_threshold(base.threshold * 10.0)
            .with_sexels(2)
    } else {
        base
    })
}

struct Sample {
    total: f64,
    serial: f64,
    /// Time to build the solver (its setup and first flight).
    setup: f64,
    bytes: u64,
    stats: RunStats,
    balances: usize,
}

fn run_once(
    scene: &fiat::Scene,
    options: SolveOptions,
    name: &str,
    threads: usize,
) -> Result<Sample, String> {
    let mut strategy = parallel::by_name(name, threads).map_err(|e| e.to_string())?;
    let start = Instant::now();
    let mut timed = Timed {
        inner: strategy.as_mut(),
        inside: Duration::ZERO,
    };
    let mut solver = parallel::solver(scene, options, &mut timed).map_err(|e| e.to_string())?;
    let setup = start.elapsed();
    let report = parallel::solve(&mut solver, &mut timed).map_err(|e| e.to_string())?;
    let total = start.elapsed();
    let stats = timed.stats();
    let serial = total.saturating_sub(timed.inside);
    Ok(Sample {
        total: total.as_secs_f64(),
        serial: serial.as_secs_f64(),
        setup: setup.as_secs_f64(),
        bytes: solver.field().bytes() + stats.buffer_bytes(),
        stats,
        balances: report.balances,
    })
}

/// The reference on `n` threads: `n` serial solves of `scene` at once, on `n` threads of their
/// own, sharing no data, only the machine (caches, memory bandwidth, the host's other load).
/// The wall time until all are done; `t_1` over it is the utilisation of work that never
/// communicates (but moves `n` light fields through the caches, not one).
fn run_independent(scene: &fiat::Scene, options: SolveOptions, n: usize) -> Result<Sample, String> {
    let start = Instant::now();
    let balances = std::thread::scope(|s| {
        let solves: Vec<_> = (0..n)
            .map(|_| s.spawn(|| run_once(scene, options, "serial", 1)))
            .collect();
        let mut balances = 0;
        for solve in solves {
            let sample = solve
                .join()
                .map_err(|_| "an independent serial solve panicked".to_owned())??;
            balances = sample.balances;
        }
        Ok::<_, String>(balances)
    })?;
    Ok(Sample {
        total: start.elapsed().as_secs_f64(),
        serial: 0.0,
        setup: 0.0,
        bytes: 0,
        stats: RunStats::default(),
        balances,
    })
}

/// `x` to `digits` decimals, or `-` where it was not measured (0).
fn or_dash(x: f64, digits: usize) -> String {
    if x > 0.0 {
        format!("{x:.digits$}")
    } else {
        "-".to_owned()
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> Result<(), String> {
    if !args.from.is_empty() {
        let mut records: Vec<Record> = Vec::new();
        for path in &args.from {
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut more: Vec<Record> =
                serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
            records.append(&mut more);
        }
        if args.markdown {
            print!("{}", markdown(&records));
        }
        return match &args.plot {
            Some(dir) => plots(dir, &records),
            None if args.markdown => Ok(()),
            None => {
                Err("--from draws plots or prints tables: give --plot DIR or --markdown".into())
            }
        };
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = args
        .threads
        .clone()
        .unwrap_or_else(|| (1..=cores).collect());
    let strategies: Vec<String> = args
        .strategies
        .clone()
        .unwrap_or_else(|| parallel::NAMES.iter().map(|s| s.to_string()).collect());
    let repeats = args.repeats.max(1);
    let mut records = Vec::new();
    for scene_name in &args.scenes {
        let scene = fiat::io::scene_by_name_or_file(scene_name).map_err(|e| e.to_string())?;
        let options = options(&args.preset, scene_name)?;
        // Every configuration once per repeat, in turn, so that a drift of the machine's
        // speed during a table falls on every row alike (not on whichever ran last). The
        // first is t_1, the plain serial solver.
        let mut configs: Vec<(&str, usize)> = vec![("serial", 1)];
        for name in &strategies {
            for &n in &threads {
                if name != "serial" || n == 1 {
                    configs.push((name, n));
                }
            }
        }
        let references: Vec<usize> = if args.no_reference {
            Vec::new()
        } else {
            threads.iter().copied().filter(|&n| n > 1).collect()
        };
        let mut samples: Vec<Vec<Sample>> = configs.iter().map(|_| Vec::new()).collect();
        let mut reference: Vec<Vec<Sample>> = references.iter().map(|_| Vec::new()).collect();
        for rep in 0..repeats {
            eprint!("\r{scene_name}: repeat {} of {repeats}", rep + 1);
            for (&(name, n), out) in configs.iter().zip(&mut samples) {
                out.push(run_once(&scene, options, name, n)?);
            }
            for (&n, out) in references.iter().zip(&mut reference) {
                out.push(run_independent(&scene, options, n)?);
            }
        }
        eprintln!();
        let serial = &samples[0];
        let base = Base::of(serial);
        let (t1, s) = (base.t1, base.serial);
        println!(
            "\n{scene_name} ({} preset): t_1 = {t1:.3} s (serial solver; setup {:.3} s), s = {s:.3} s, {} balances",
            args.preset, base.setup, serial[0].balances
        );
        println!(
            "{:<20} {:>3} {:>22} {:>8} {:>6} {:>5} {:>6} {:>5} {:>7} {:>5} {:>5} {:>8} {:>9} {:>10} {:>8} {:>5} {:>8} {:>7} {:>6}",
            "strategy",
            "n",
            "t median [min, max] s",
            "serial s",
            "S",
            "PU",
            "S'",
            "PU'",
            "setup s",
            "PU_s",
            "PU_b",
            "size MB",
            "lock ms",
            "barrier ms",
            "start ms",
            "late",
            "barriers",
            "flushes",
            "imbal"
        );
        let mut rows: Vec<Record> = configs[1..]
            .iter()
            .zip(&samples[1..])
            .map(|(&(name, n), runs)| record(scene_name, name, n, cores, base, runs))
            .collect();
        for (&n, runs) in references.iter().zip(&reference) {
            let reference = Base {
                serial: 0.0,
                ..base
            };
            let mut r = record(scene_name, REFERENCE, n, cores, reference, runs);
            // n solves in t_n: as if one solve ran n times as fast.
            r.speedup *= n as f64;
            r.utilisation *= n as f64;
            r.scaled_speedup = r.speedup;
            r.scaled_utilisation = r.utilisation;
            // Its solves' setups are not timed apart.
            r.setup_utilisation = 0.0;
            r.balance_utilisation = 0.0;
            rows.push(r);
        }
        for r in &rows {
            let over = if r.oversubscribed {
                " (oversubscribed)"
            } else {
                ""
            };
            println!(
                "{:<20} {:>3} {:>8.3} [{:.3}, {:.3}] {:>8.3} {:>6.2} {:>5.2} {:>6.2} {:>5.2} {:>7} {:>5} {:>5} {:>8.1} {:>9.1} {:>10.1} {:>8.1} {:>5} {:>8} {:>7} {:>6.2}{over}",
                r.strategy, r.threads, r.t_median, r.t_min, r.t_max, r.serial_seconds, r.speedup,
                r.utilisation, r.scaled_speedup, r.scaled_utilisation,
                or_dash(r.setup_seconds, 3), or_dash(r.setup_utilisation, 2),
                or_dash(r.balance_utilisation, 2), r.size_mb, r.lock_wait_ms,
                r.barrier_wait_ms, r.start_delay_ms, r.late_starts, r.barriers, r.buffer_flushes, r.imbalance
            );
        }
        if !references.is_empty() {
            println!("({REFERENCE}: n serial solves at once, sharing no data, each with its own light field; t until all are done, PU = t_1 / t)");
        }
        if rows.iter().any(|r| r.setup_seconds > 0.0) {
            println!("(PU_s, PU_b: the utilisation of the setup alone, and of the balancing alone, t_1's part over n times the row's)");
        }
        records.append(&mut rows);
    }
    if args.markdown {
        print!("\n{}", markdown(&records));
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&records).map_err(|e| e.to_string())?;
        std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(dir) = &args.plot {
        plots(dir, &records)?;
    }
    Ok(())
}

fn plots(dir: &std::path::Path, records: &[Record]) -> Result<(), String> {
    let font = plot::load_font()?;
    for f in plot::write(dir, records)? {
        println!("wrote {f}");
    }
    println!("(labels in {font})");
    Ok(())
}

/// The tables of `records` in Markdown, one per scene in the order first seen, direction
/// ownership in bold.
fn markdown(records: &[Record]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let mut scenes: Vec<&str> = Vec::new();
    for r in records {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    for scene in scenes {
        let rows: Vec<&Record> = records.iter().filter(|r| r.scene == scene).collect();
        let first = rows[0];
        let _ = writeln!(
            out,
            "### {scene}\n\nt_1 = {:.3} s (serial solver; setup {}), s = {:.3} s, {} balances, {} repeats.\n",
            first.t1,
            match first.t1_setup_seconds {
                x if x > 0.0 => format!("{x:.3} s"),
                _ => "not timed".to_owned(),
            },
            first.t1_serial_seconds,
            first.balances,
            first.repeats
        );
        out.push_str("| strategy | n | t median [min, max] s | serial s | S | PU | S' | PU' | setup s | PU_s | PU_b | size MB | lock ms | barrier ms | start ms | late | barriers | flushes | imbalance |\n");
        out.push_str("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
        for r in rows {
            let name = if r.strategy == "direction-ownership" {
                format!("**{}**", r.strategy)
            } else {
                r.strategy.clone()
            };
            let _ = writeln!(
                out,
                "| {name} | {} | {:.3} [{:.3}, {:.3}] | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {:.2} |",
                r.threads, r.t_median, r.t_min, r.t_max, r.serial_seconds, r.speedup,
                r.utilisation, r.scaled_speedup, r.scaled_utilisation,
                or_dash(r.setup_seconds, 3), or_dash(r.setup_utilisation, 2),
                or_dash(r.balance_utilisation, 2), r.size_mb, r.lock_wait_ms,
                r.barrier_wait_ms, r.start_delay_ms, r.late_starts, r.barriers, r.buffer_flushes,
                r.imbalance
            );
        }
        out.push('\n');
    }
    out
}

/// The plain serial solver's medians, which every row of a table is measured against.
#[derive(Clone, Copy)]
struct Base {
    /// Wall time, t_1.
    t1: f64,
    /// Time outside the strategy's calls, s.
    serial: f64,
    /// Setup time.
    setup: f64,
    /// Balancing time (each run's wall time less its setup).
    balance: f64,
}

impl Base {
    fn of(serial: &[Sample]) -> Base {
        let pick = |f: fn(&Sample) -> f64| median(serial.iter().map(f).collect());
        Base {
            t1: pick(|x| x.total),
            serial: pick(|x| x.serial),
            setup: pick(|x| x.setup),
            balance: pick(|x| x.total - x.setup),
        }
    }
}

/// `part_1 / (n part_n)`: a part's utilisation, 0 where it was not measured.
fn part_utilisation(part_1: f64, part_n: f64, n: usize) -> f64 {
    if part_n > 0.0 {
        part_1 / (n as f64 * part_n)
    } else {
        0.0
    }
}

/// The row of `samples` (the repeats of one configuration) against the serial solver's `base`.
fn record(
    scene: &str,
    strategy: &str,
    n: usize,
    cores: usize,
    base: Base,
    samples: &[Sample],
) -> Record {
    let Base { t1, serial: s, .. } = base;
    let times: Vec<f64> = samples.iter().map(|x| x.total).collect();
    let t_min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let t_max = times.iter().copied().fold(0.0, f64::max);
    let tn = median(times);
    // The counters of the run whose time is the median.
    let mid = samples
        .iter()
        .min_by(|a, b| (a.total - tn).abs().total_cmp(&(b.total - tn).abs()))
        .unwrap_or(&samples[0]);
    let st = &mid.stats;
    let ms = |f: fn(&parallel::ThreadStats) -> Duration| {
        // `+ 0.0`: an empty sum is -0.0.
        st.threads.iter().map(|t| f(t).as_secs_f64()).sum::<f64>() * 1e3 + 0.0
    };
    let speedup = t1 / tn;
    let scaled = (t1 - s) / (tn - s).max(1e-9);
    let setup = median(samples.iter().map(|x| x.setup).collect());
    let balance = median(samples.iter().map(|x| x.total - x.setup).collect());
    Record {
        scene: scene.to_owned(),
        strategy: strategy.to_owned(),
        threads: n,
        repeats: samples.len(),
        t_median: tn,
        t_min,
        t_max,
        serial_seconds: median(samples.iter().map(|x| x.serial).collect()),
        setup_seconds: setup,
        t1_setup_seconds: base.setup,
        setup_utilisation: part_utilisation(base.setup, setup, n),
        balance_utilisation: part_utilisation(base.balance, balance, n),
        t1,
        t1_serial_seconds: s,
        balances: mid.balances,
        speedup,
        utilisation: speedup / n as f64,
        scaled_speedup: scaled,
        scaled_utilisation: scaled / n as f64,
        size_mb: mid.bytes as f64 / 1e6,
        oversubscribed: n > cores,
        lock_wait_ms: ms(|t| t.lock_wait),
        barrier_wait_ms: ms(|t| t.barrier_wait),
        start_delay_ms: ms(|t| t.start_delay),
        late_starts: st.threads.iter().map(|t| t.late_starts).sum(),
        barriers: st.barriers,
        buffer_flushes: st.buffer_flushes,
        imbalance: st.imbalance(),
        beams: st.beams(),
        hits: st.hits(),
        directions_written: st.directions_written(),
        buffer_bytes: st.buffer_bytes(),
    }
}
