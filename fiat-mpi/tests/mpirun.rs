//! `mpi_render` as a user starts it, with `mpirun --oversubscribe -np N` (issue 19): the same
//! budget and image on 1 to 4 ranks as `DirectionOwnership` in one process, the field cut
//! among the ranks, and one rank's error ending every rank with the same message, never a
//! hang. Needs OpenMPI (`mpirun` on the path): built with the `mpi` feature only.
#![cfg(feature = "mpi")]

use fiat_core::{Camera, SolveOptions};
use fiat_parallel::{DirectionOwnership, ParallelSolver};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The `mpi_render` program, built once from the current sources into a target folder of
/// the tests' own (the build running the tests holds the lock of its own).
fn binary() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let target = crate_dir.join("..").join("target").join("mpi-cli");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let status = Command::new(cargo)
            .args(["build", "--quiet", "--release", "--features", "mpi"])
            .args(["--example", "mpi_render"])
            .env("CARGO_TARGET_DIR", &target)
            .current_dir(&crate_dir)
            .status()
            .expect("run cargo");
        assert!(status.success(), "building mpi_render failed");
        target.join("release").join("examples").join("mpi_render")
    })
}

/// `mpirun --oversubscribe -np ranks mpi_render args`, killed (and the test failed) if it
/// runs past `limit`.
fn mpirun(ranks: usize, args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new("mpirun")
        .args(["--oversubscribe", "-np", &ranks.to_string()])
        .arg(binary())
        .args(args)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run mpirun (OpenMPI installed?)");
    let start = Instant::now();
    while child.try_wait().expect("wait for mpirun").is_none() {
        if start.elapsed() > limit {
            child.kill().ok();
            let out = child.wait_with_output().unwrap();
            panic!(
                "mpirun -np {ranks} {args:?} hung past {limit:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-mpirun-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const FLAGS: [&str; 10] = [
    "--scene",
    "scene2a",
    "--directions",
    "48",
    "--max-depth",
    "2",
    "--threshold",
    "0.01",
    "--threads",
    "1",
];

/// The solver settings [`FLAGS`] give.
fn flags_options() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_threshold(0.01)
}

/// Scene 2a solved by `DirectionOwnership` on one thread at the settings of [`FLAGS`].
fn reference() -> (fiat_core::Scene, ParallelSolver<DirectionOwnership>) {
    let options = flags_options();
    let scene = fiat_core::scenes::scene2a();
    let mut reference =
        ParallelSolver::new(&scene, options, DirectionOwnership::new(1).unwrap()).unwrap();
    reference.solve().unwrap();
    (scene, reference)
}

#[test]
fn one_to_four_ranks_give_direction_ownerships_budget_and_image() {
    let (scene, reference) = reference();
    let camera = Camera {
        width: 16,
        height: 16,
        ..scene.view()
    };
    let want_image = reference.shade(camera).unwrap();
    let want = serde_json::to_value(reference.budget()).unwrap();
    let dir = temp_dir("agree");
    for ranks in 1..=4 {
        let png = dir.join(format!("r{ranks}.png"));
        let stats = dir.join(format!("r{ranks}.json"));
        let mut args: Vec<&str> = FLAGS.to_vec();
        let (png_s, stats_s) = (png.to_str().unwrap(), stats.to_str().unwrap());
        args.extend([
            "--width", "16", "--height", "16", "--out", png_s, "--stats", stats_s,
        ]);
        let out = mpirun(ranks, &args, Duration::from_secs(300));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{ranks} ranks: {err}");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        assert_eq!(s["ranks"], ranks);
        for term in ["emitted", "absorbed", "escaped", "unprocessed", "rounding"] {
            assert_eq!(
                s[term], want[term],
                "{ranks} ranks: budget {term}, bit for bit"
            );
        }
        assert_eq!(s["balances"], reference.balances());
        // The field cut among the ranks.
        let per_rank: Vec<u64> = serde_json::from_value(s["field_bytes_per_rank"].clone()).unwrap();
        let whole = s["light_field_bytes"].as_u64().unwrap();
        assert_eq!(per_rank.len(), ranks);
        assert_eq!(per_rank.iter().sum::<u64>(), whole);
        let largest = *per_rank.iter().max().unwrap() as f64;
        assert!(
            largest <= whole as f64 / ranks as f64 * 1.3,
            "{per_rank:?} of {whole}"
        );
        if ranks > 1 {
            assert!(s["bytes_exchanged"].as_u64().unwrap() > 0);
            assert!(s["bytes_gathered_to_shade"].as_u64().unwrap() > 0);
        }
        // A diffuse scene: rank 0 shaded from the surface light alone, no cell's beams.
        assert_eq!(s["held_cells"], 0);
        assert_eq!(s["held_bytes"], 0);
        let image = fiat_core::output::read_exr(&png.with_extension("exr")).unwrap();
        assert_eq!(image.pixels(), want_image.pixels(), "{ranks} ranks: image");
    }
}

/// Asserts that every rank printed the same `error: ` line containing `words`, that none
/// panicked, and that the job exited non-zero.
fn assert_every_rank_fails(out: &Output, ranks: usize, words: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(lines.len(), ranks, "one error line per rank: {err}");
    assert!(
        lines.windows(2).all(|w| w[0] == w[1]),
        "the same message: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    for w in words {
        assert!(lines[0].contains(w), "`{}` should mention {w}", lines[0]);
    }
}

#[test]
fn more_ranks_than_chunks_ends_every_rank_with_the_same_message() {
    let dir = temp_dir("chunks");
    let png = dir.join("x.png");
    let mut args: Vec<&str> = FLAGS.to_vec();
    args.extend(["--chunks", "2", "--out", png.to_str().unwrap()]);
    let out = mpirun(3, &args, Duration::from_secs(120));
    assert_every_rank_fails(
        &out,
        3,
        &["would own no directions", "3 ranks for 2 chunks"],
    );
    assert!(!png.exists());
}

#[test]
fn a_scene_file_that_cannot_be_read_ends_every_rank() {
    let dir = temp_dir("scene");
    let missing = dir.join("missing.json");
    let png = dir.join("x.png");
    let args = [
        "--scene",
        missing.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ];
    let out = mpirun(2, &args, Duration::from_secs(120));
    assert_every_rank_fails(&out, 2, &["missing.json"]);
}

#[test]
fn render_s_camera_flags_are_checked_alike_on_every_rank() {
    let dir = temp_dir("camera");
    let png = dir.join("x.png");
    let mut args: Vec<&str> = FLAGS.to_vec();
    // The eye on the point it looks at: no view direction.
    args.extend(["--eye", "0.5,0.5,0.5", "--look-at", "0.5,0.5,0.5"]);
    args.extend(["--out", png.to_str().unwrap()]);
    let out = mpirun(2, &args, Duration::from_secs(120));
    assert_every_rank_fails(&out, 2, &["camera"]);
    assert!(!png.exists());
}

#[test]
fn a_solution_saved_from_two_ranks_is_direction_ownerships_and_shades_alike() {
    let (scene, reference) = reference();
    let dir = temp_dir("solution");
    let (png, solution) = (dir.join("s.png"), dir.join("s.fiat"));
    let (gltf, bake) = (dir.join("scene.glb"), dir.join("baked.glb"));
    let mut args: Vec<&str> = FLAGS.to_vec();
    args.extend(["--width", "16", "--height", "16"]);
    args.extend(["--out", png.to_str().unwrap()]);
    args.extend(["--solution", solution.to_str().unwrap()]);
    args.extend(["--write-gltf", gltf.to_str().unwrap()]);
    args.extend(["--bake", bake.to_str().unwrap()]);
    let out = mpirun(2, &args, Duration::from_secs(300));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The file holds the whole field, gathered from both ranks: DirectionOwnership's beams.
    let saved = fiat_core::Solver::resume(&scene, &solution).unwrap();
    assert_eq!(saved.balances(), reference.balances());
    assert_eq!(saved.budget(), reference.budget());
    let (want, got) = (reference.field(), saved.field());
    assert_eq!(got.pending(), want.pending(), "pending beams");
    assert_eq!(got.gathered(), want.gathered(), "gathered beams");
    // Shaded in one process, the saved light gives the image the ranks wrote.
    let camera = Camera {
        width: 16,
        height: 16,
        ..scene.view()
    };
    let image = fiat_core::output::read_exr(&png.with_extension("exr")).unwrap();
    assert_eq!(saved.shade(camera).unwrap().pixels(), image.pixels());
    // Both glTF files read back: the scene as it is, and one baked (split finer).
    let written = fiat::io::scene_by_name_or_file(gltf.to_str().unwrap()).unwrap();
    assert_eq!(written.triangles.len(), scene.triangles.len());
    let baked = fiat::io::scene_by_name_or_file(bake.to_str().unwrap()).unwrap();
    assert!(baked.triangles.len() > scene.triangles.len());
    // Shaded from the file on two ranks (rank 0 alone shades), the same image.
    let again = dir.join("again.png");
    let mut args: Vec<&str> = vec!["--scene", "scene2a", "--width", "16", "--height", "16"];
    args.extend(["--out", again.to_str().unwrap()]);
    args.extend(["--from-solution", solution.to_str().unwrap()]);
    let out = mpirun(2, &args, Duration::from_secs(120));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let shaded = fiat_core::output::read_exr(&again.with_extension("exr")).unwrap();
    assert_eq!(shaded.pixels(), image.pixels(), "--from-solution");
    // A file that is not there ends both ranks with one message.
    let missing = dir.join("missing.fiat");
    args.truncate(args.len() - 2);
    args.extend(["--from-solution", missing.to_str().unwrap()]);
    let out = mpirun(2, &args, Duration::from_secs(120));
    assert_every_rank_fails(&out, 2, &["missing.fiat"]);
    // Resumed on three ranks at a lower threshold, the solve goes on as DirectionOwnership's
    // resumed in one process.
    let lower = flags_options().with_threshold(0.002);
    let loaded = fiat_core::Solver::resume_with(&scene, lower, &solution).unwrap();
    let mut want = ParallelSolver::from_parts(loaded, DirectionOwnership::new(1).unwrap());
    want.solve().unwrap();
    assert!(
        want.balances() > reference.balances(),
        "the resumed solve balanced on"
    );
    let stats = dir.join("resumed.json");
    let mut args: Vec<&str> = FLAGS.to_vec();
    let at = args.iter().position(|a| *a == "--threshold").unwrap();
    args[at + 1] = "0.002";
    args.extend([
        "--width",
        "16",
        "--height",
        "16",
        "--out",
        png.to_str().unwrap(),
    ]);
    args.extend(["--resume", solution.to_str().unwrap()]);
    args.extend(["--stats", stats.to_str().unwrap()]);
    let out = mpirun(3, &args, Duration::from_secs(300));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(s["balances"], want.balances());
    let budget = serde_json::to_value(want.budget()).unwrap();
    for term in ["emitted", "absorbed", "escaped", "unprocessed", "rounding"] {
        assert_eq!(s[term], budget[term], "resumed: budget {term}, bit for bit");
    }
    let image = fiat_core::output::read_exr(&png.with_extension("exr")).unwrap();
    assert_eq!(want.shade(camera).unwrap().pixels(), image.pixels());
}

#[test]
fn a_checkpoint_written_from_two_ranks_holds_the_solve_at_its_stop() {
    let (scene, reference) = reference();
    let dir = temp_dir("checkpoint");
    let (png, checkpoint) = (dir.join("c.png"), dir.join("c.fiat"));
    let mut args: Vec<&str> = FLAGS.to_vec();
    args.extend(["--width", "8", "--height", "8"]);
    args.extend(["--out", png.to_str().unwrap()]);
    args.extend(["--checkpoint", checkpoint.to_str().unwrap()]);
    args.extend(["--checkpoint-every", "20"]);
    let out = mpirun(2, &args, Duration::from_secs(300));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // Every 20 balances and at the stop.
    let saves = err.lines().filter(|l| l.starts_with("saved ")).count();
    assert_eq!(saves, reference.balances() / 20 + 1, "{err}");
    let saved = fiat_core::Solver::resume(&scene, &checkpoint).unwrap();
    assert_eq!(saved.balances(), reference.balances());
    assert_eq!(saved.budget(), reference.budget());
    assert_eq!(saved.field().pending(), reference.field().pending());
    assert_eq!(saved.field().gathered(), reference.field().gathered());
}

#[test]
fn snapshots_from_two_ranks_show_the_light_so_far_and_the_last_is_the_solve_s() {
    let (scene, reference) = reference();
    let dir = temp_dir("snapshots");
    let (png, snaps) = (dir.join("s.png"), dir.join("lub"));
    let mut args: Vec<&str> = FLAGS.to_vec();
    args.extend(["--width", "16", "--height", "16"]);
    args.extend(["--out", png.to_str().unwrap()]);
    args.extend([
        "--snapshots",
        snaps.to_str().unwrap(),
        "--snapshot-every",
        "10",
    ]);
    // With checkpoints every 15 balances too: the ranks pause at both.
    let checkpoint = dir.join("c.fiat");
    args.extend(["--checkpoint", checkpoint.to_str().unwrap()]);
    args.extend(["--checkpoint-every", "15"]);
    let out = mpirun(2, &args, Duration::from_secs(300));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let mut names: Vec<String> = std::fs::read_dir(&snaps)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let want: Vec<String> = (1..=reference.balances() / 10)
        .map(|k| format!("lub-{:06}.png", 10 * k))
        .collect();
    assert_eq!(names, want, "a snapshot every 10 balances");
    let saves = err.lines().filter(|l| l.starts_with("saved ")).count();
    assert_eq!(saves, reference.balances() / 15 + 1, "{err}");
    // The snapshot at balance 10 is the picture of DirectionOwnership's solve stopped there.
    let options = flags_options().with_max_balances(Some(10));
    let mut early =
        ParallelSolver::new(&scene, options, DirectionOwnership::new(1).unwrap()).unwrap();
    early.solve().unwrap();
    let camera = Camera {
        width: 16,
        height: 16,
        ..scene.view()
    };
    let want_png = dir.join("early.png");
    fiat_core::output::write_png(&early.shade(camera).unwrap(), &want_png, 1.0).unwrap();
    let got = image::open(snaps.join(&want[0])).unwrap().to_rgb8();
    let wanted = image::open(&want_png).unwrap().to_rgb8();
    assert_eq!(got.as_raw(), wanted.as_raw(), "the snapshot at balance 10");
    assert!(got.as_raw().iter().any(|&v| v > 0), "a lit snapshot");
}
