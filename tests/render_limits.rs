//! The `render` example's limits: every numeric flag checked when parsed, the run's
//! memory estimated and refused before it is allocated, outputs checked before the solve and
//! written to a fallback when they cannot be, and Ctrl-C or SIGTERM stopping the solve with the
//! light so far written and exit status 130.

mod common;

use common::cli::{assert_fails_naming, render, spawn_render, temp_dir, wait_for_lines};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::mpsc;
use std::time::Duration;

/// A render that takes a moment: scene 2a, 12 directions, one sexel, depth 1, 8 x 8 pixels.
const TINY: &[&str] = &[
    "--scene",
    "scene2a",
    "--directions",
    "12",
    "--sexels",
    "1",
    "--max-depth",
    "1",
    "--width",
    "8",
    "--height",
    "8",
];

#[test]
fn every_numeric_flag_is_checked_when_parsed() {
    let max_threads = fiat::parallel::max_threads().to_string();
    let cases: &[(&[&str], &[&str])] = &[
        (&["--width", "100000"], &["--width", "1..=32768"]),
        (&["--height", "0"], &["--height", "1..=32768"]),
        (&["--width=-3"], &["--width"]),
        (&["--exposure", "0"], &["--exposure", "> 0"]),
        (&["--exposure", "inf"], &["--exposure", "> 0"]),
        (&["--exposure", "NaN"], &["--exposure", "> 0"]),
        (&["--exposure=-1"], &["--exposure", "> 0"]),
        (&["--threads", "100000"], &["--threads", &max_threads]),
        (&["--snapshot-every", "0"], &["--snapshot-every", "1..="]),
        (&["--directions", "7"], &["--directions", "192"]),
        (&["--sexels", "0"], &["--sexels", "1..=256"]),
        (&["--sexels", "1000"], &["--sexels", "1..=256"]),
        (&["--max-depth", "99"], &["--max-depth", "0..=16"]),
        (&["--max-objects", "0"], &["--max-objects", "1..="]),
        (&["--threshold", "0"], &["--threshold", "(0, 1)"]),
        (&["--threshold", "1"], &["--threshold", "(0, 1)"]),
        (&["--threshold", "nan"], &["--threshold", "(0, 1)"]),
        (
            &["--surface-samples", "65"],
            &["--surface-samples", "1..=64"],
        ),
        (
            &["--memory-limit-mib", "0"],
            &["--memory-limit-mib", "1..="],
        ),
        (
            &["--strategy", "fastest"],
            &["--strategy", "direction-ownership"],
        ),
        (&["--shading", "all"], &["--shading", "all", "beams"]),
        (&["--gather", "all"], &["--shading", "all", "beams"]),
        (&["--pixel-samples", "0"], &["--pixel-samples", "1..=16"]),
        (&["--pixel-samples", "17"], &["--pixel-samples", "1..=16"]),
        (&["--edge-samples", "65"], &["--edge-samples", "0..=64"]),
        (
            &["--smooth-normals", "0"],
            &["--smooth-normals", "(0, 180)"],
        ),
        (
            &["--smooth-normals", "180"],
            &["--smooth-normals", "(0, 180)"],
        ),
        (
            &["--smooth-normals", "flat"],
            &["--smooth-normals", "degrees"],
        ),
        (
            &["--flat-normals", "--smooth-normals", "30"],
            &["--flat-normals", "--smooth-normals", "cannot be used with"],
        ),
    ];
    for (args, words) in cases {
        let err = assert_fails_naming(args, words);
        // Refused while parsing: the scene was never loaded, nothing was balanced.
        assert!(!err.contains("balancing"), "{args:?}: {err}");
    }
}

#[test]
fn a_huge_image_is_refused_before_anything_is_allocated() {
    // 30000 x 30000 pixels: about 68 GB of LUB, visible points and encoding buffers.
    let err = assert_fails_naming(
        &["--width", "30000", "--height", "30000"],
        &[
            "memory limit",
            "image 30000x30000",
            "--width",
            "--memory-limit-mib",
        ],
    );
    assert!(!err.contains("balancing"), "{err}");
    // The light field is counted within the same limit.
    assert_fails_naming(
        &[
            "--scene",
            "scene2a",
            "--memory-limit-mib",
            "8",
            "--width",
            "16",
            "--height",
            "16",
        ],
        &["light field", "--memory-limit-mib 8 leaves"],
    );
}

#[test]
fn missing_or_unwritable_outputs_are_refused_before_the_solve() {
    let dir = temp_dir("outputs");
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let under_file = file.join("x.png");
    for (flag, path, words) in [
        (
            "--out",
            "/nonexistent/dir/x.png",
            vec!["--out", "/nonexistent/dir", "does not exist"],
        ),
        (
            "--stats",
            "/nonexistent/dir/s.json",
            vec!["--stats", "/nonexistent/dir"],
        ),
        ("--out", dir.to_str().unwrap(), vec!["--out", "is a folder"]),
        (
            "--snapshots",
            under_file.to_str().unwrap(),
            vec!["--snapshots", "a-file"],
        ),
    ] {
        let err = assert_fails_naming(&["--scene", "scene2a", flag, path], &words);
        assert!(!err.contains("balancing"), "{flag} {path}: {err}");
    }
    // A snapshot folder that does not exist yet is created.
    let snaps = dir.join("new").join("snaps");
    let out = dir.join("x.png");
    let run = render(
        &[
            TINY,
            &[
                "--snapshot-every",
                "1",
                "--snapshots",
                snaps.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(std::fs::read_dir(&snaps).unwrap().count() > 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn zero_threads_is_one_per_core() {
    let dir = temp_dir("threads");
    let stats = dir.join("s.json");
    let run = render(
        &[
            TINY,
            &[
                "--strategy",
                "direction-ownership",
                "--threads",
                "0",
                "--out",
                dir.join("x.png").to_str().unwrap(),
                "--stats",
                stats.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let s = read_json(&stats);
    assert_eq!(
        s["threads"].as_u64(),
        Some(fiat::parallel::available_cores() as u64)
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A render long enough to interrupt (scene 2a at a tight threshold, a small image), started
/// with its stderr read on a thread; returns once it says it is balancing.
fn start_long_render(out: &Path, stats: &Path, tmp: &Path) -> (Child, mpsc::Receiver<String>) {
    let args = [
        "--scene",
        "scene2a",
        "--threshold",
        "1e-7",
        "--width",
        "16",
        "--height",
        "16",
        "--out",
        out.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ];
    let (child, rx) = spawn_render(&args, Some(tmp));
    wait_for_lines(&rx, &mut Vec::new(), "balancing", 1);
    (child, rx)
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .expect("run kill");
    assert!(status.success());
}

fn finish(mut child: Child, rx: &mpsc::Receiver<String>) -> (ExitStatus, String) {
    let status = child.wait().unwrap();
    let mut err = String::new();
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(5)) {
        err.push_str(&line);
        err.push('\n');
    }
    (status, err)
}

/// The stats file of an interrupted run: stopped by the interrupt, its budget balanced.
fn assert_interrupted_stats(stats: &Path) {
    let s = read_json(stats);
    assert_eq!(s["stop"], "Interrupted", "{s}");
    let channel = |k: &str, c: usize| s[k][c].as_f64().unwrap();
    for c in 0..3 {
        let emitted = channel("emitted", c);
        let accounted = channel("absorbed", c)
            + channel("escaped", c)
            + channel("unprocessed", c)
            + channel("normalisation_loss", c);
        assert!(emitted > 0.0);
        assert!(
            ((emitted - accounted) / emitted).abs() < 1e-6,
            "channel {c}: emitted {emitted}, accounted {accounted}"
        );
        assert!(channel("unprocessed", c) > 0.0, "stopped before converging");
    }
}

fn assert_images(png: &Path) {
    let img = image::open(png).expect("a valid PNG");
    assert_eq!((img.width(), img.height()), (16, 16));
    let exr = fiat::output::read_exr(&png.with_extension("exr")).expect("a valid EXR");
    assert_eq!((exr.width(), exr.height()), (16, 16));
    assert!(
        exr.pixels().iter().any(|p| p.max_element() > 0.0),
        "the light so far is in it"
    );
}

#[test]
fn sigint_and_sigterm_stop_the_solve_and_write_the_light_so_far() {
    for name in ["INT", "TERM"] {
        let dir = temp_dir(&format!("signal-{name}"));
        let (png, stats) = (dir.join("x.png"), dir.join("s.json"));
        let (child, rx) = start_long_render(&png, &stats, &dir);
        std::thread::sleep(Duration::from_millis(300));
        signal(&child, name);
        let (status, err) = finish(child, &rx);
        assert_eq!(status.code(), Some(130), "SIG{name}: {err}");
        assert!(err.contains("interrupted after"), "SIG{name}: {err}");
        assert!(!err.contains("panicked"), "SIG{name}: {err}");
        assert_images(&png);
        assert_interrupted_stats(&stats);
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// The path in `err` after `wrote it to `, up to ` instead`.
fn fallback_paths(err: &str) -> Vec<PathBuf> {
    err.split("wrote it to ")
        .skip(1)
        .filter_map(|rest| rest.split(" instead").next())
        .map(PathBuf::from)
        .collect()
}

#[test]
fn an_output_folder_removed_during_the_solve_lands_in_the_fallback() {
    let dir = temp_dir("fallback");
    let (out, tmp) = (dir.join("out"), dir.join("tmp"));
    std::fs::create_dir_all(&out).unwrap();
    std::fs::create_dir_all(&tmp).unwrap();
    let (png, stats) = (out.join("x.png"), out.join("s.json"));
    let (child, rx) = start_long_render(&png, &stats, &tmp);
    std::fs::remove_dir_all(&out).unwrap();
    signal(&child, "INT");
    let (status, err) = finish(child, &rx);
    assert_eq!(status.code(), Some(1), "{err}");
    let landed = fallback_paths(&err);
    assert_eq!(landed.len(), 3, "PNG, EXR and stats: {err}");
    for p in &landed {
        assert!(
            p.starts_with(&tmp),
            "{} is in the temporary folder",
            p.display()
        );
    }
    let png = landed
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .unwrap();
    assert_images(png);
    let json = landed
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "json"))
        .unwrap();
    assert_interrupted_stats(json);
    std::fs::remove_dir_all(&dir).ok();
}
