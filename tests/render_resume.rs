//! `render --checkpoint`, `--resume`, `--solution` and `--from-solution` run as a user runs
//! them: a render killed with SIGKILL part-way and resumed from its last checkpoint writes the
//! same image, EXR and stats (less the timings) byte for byte as a render never stopped; a
//! crash in the middle of writing a checkpoint leaves the last one loadable; a saved solution
//! re-shades without balancing; bad files are refused with exit 1 and a message.

mod common;

use common::cli::{
    assert_fails_naming, render, render_binary, spawn_render, temp_dir, wait_for_lines,
};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// A solve of a few hundred balances at a small image: long enough to be killed part-way.
/// The threshold is [`THRESHOLD`] unless a run sets its own.
const SOLVE: [&str; 10] = [
    "--scene",
    "scene2a",
    "--width",
    "24",
    "--height",
    "24",
    "--directions",
    "48",
    "--sexels",
    "2",
];

/// The threshold of a full solve.
const THRESHOLD: [&str; 2] = ["--threshold", "1e-6"];

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The arguments of a run writing `out` (and its EXR) and `stats` in `dir` under `tag`.
fn outputs(dir: &Path, tag: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{tag}.png")),
        dir.join(format!("{tag}.json")),
    )
}

/// Runs `render` with [`SOLVE`], the outputs of `tag` and `extra`; asserts success.
fn run_ok(dir: &Path, tag: &str, extra: &[&str]) -> String {
    let (png, stats) = outputs(dir, tag);
    let mut args: Vec<&str> = SOLVE.to_vec();
    args.extend(["--out", s(&png), "--stats", s(&stats)]);
    if !extra.contains(&"--threshold") {
        args.extend(THRESHOLD);
    }
    args.extend(extra);
    let out = render(&args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {err}");
    err
}

/// The stats without the timings, which differ from run to run, and the keys `ignore`.
fn stats_without_timings(path: &Path, ignore: &[&str]) -> String {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| {
            let key = l.trim_start();
            !key.starts_with("\"seconds_")
                && !ignore.iter().any(|k| key.starts_with(&format!("\"{k}\"")))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The stats of the tables that are caches (what they hold once full depends on which runs
/// came first, and a resumed solve records what it balances from then on), with the memory
/// estimate that counts them: the light never depends on them.
const CACHES: &[&str] = &[
    "beam_paths_bytes",
    "hit_paths_bytes",
    "memory_estimate_bytes",
];

/// Asserts that the runs `a` and `b` in `dir` wrote the same PNG, EXR and stats (less the
/// timings and the keys `ignore`).
fn assert_same_outputs(dir: &Path, a: &str, b: &str, ignore: &[&str]) {
    let (pa, sa) = outputs(dir, a);
    let (pb, sb) = outputs(dir, b);
    assert!(
        std::fs::read(&pa).unwrap() == std::fs::read(&pb).unwrap(),
        "{a} and {b}: PNGs differ"
    );
    assert!(
        std::fs::read(pa.with_extension("exr")).unwrap()
            == std::fs::read(pb.with_extension("exr")).unwrap(),
        "{a} and {b}: EXRs differ"
    );
    assert_eq!(
        stats_without_timings(&sa, ignore),
        stats_without_timings(&sb, ignore),
        "{a} and {b}: stats"
    );
}

/// Starts `render` with `args`, waits until it has written `saves` checkpoints (it says so on
/// stderr), and sends it `signal` (`KILL`, `INT`) while it is still balancing; returns its
/// exit status and what it wrote on stderr.
fn signal_after_saves(
    args: &[&str],
    saves: usize,
    signal: &str,
) -> (std::process::ExitStatus, Vec<String>) {
    let (mut child, rx) = spawn_render(args, None);
    let mut seen: Vec<String> = Vec::new();
    // The signal handler is installed before it says it is balancing.
    wait_for_lines(&rx, &mut seen, "balancing", 1);
    wait_for_lines(&rx, &mut seen, "saved ", saves);
    assert!(
        child.try_wait().unwrap().is_none(),
        "render finished before it could be killed: {seen:?}"
    );
    let sent = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .expect("run kill");
    assert!(sent.success());
    let status = child.wait().unwrap();
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(5)) {
        seen.push(line);
    }
    (status, seen)
}

#[test]
fn a_render_killed_and_resumed_writes_what_an_uninterrupted_render_writes() {
    for (strategy, threads) in [("serial", "1"), ("direction-ownership", "2")] {
        let dir = temp_dir(&format!("kill-{strategy}"));
        let flags = ["--strategy", strategy, "--threads", threads];
        let straight = dir.join("straight.fiat");
        let mut extra = flags.to_vec();
        extra.extend(["--checkpoint", s(&straight)]);
        run_ok(&dir, "straight", &extra);

        let state = dir.join("state.fiat");
        let (png, stats) = outputs(&dir, "killed");
        let mut args: Vec<&str> = SOLVE.to_vec();
        args.extend(THRESHOLD);
        args.extend(flags);
        args.extend(["--out", s(&png), "--stats", s(&stats)]);
        args.extend(["--checkpoint", s(&state), "--checkpoint-every", "10"]);
        // SIGKILL: nothing runs after it, no handler, no final save.
        let (status, _) = signal_after_saves(&args, 3, "KILL");
        assert!(!status.success(), "{status}");
        assert!(!png.exists(), "a killed render wrote no image");
        let saved = fiat::checkpoint::saved_options(&state).unwrap();
        assert_eq!(saved.sexels, 2);

        let mut extra = flags.to_vec();
        extra.extend(["--resume", s(&state), "--checkpoint", s(&state)]);
        let err = run_ok(&dir, "resumed", &extra);
        assert!(err.contains("loaded"), "{err}");
        assert_same_outputs(&dir, "straight", "resumed", CACHES);
        // The final checkpoints are the same state too.
        assert!(std::fs::read(&straight).unwrap() == std::fs::read(&state).unwrap());
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn ctrl_c_saves_a_checkpoint_that_resumes_to_the_uninterrupted_answer() {
    let dir = temp_dir("ctrl-c");
    run_ok(&dir, "straight", &[]);
    let state = dir.join("state.fiat");
    let (png, stats) = outputs(&dir, "interrupted");
    let mut args: Vec<&str> = SOLVE.to_vec();
    args.extend(THRESHOLD);
    args.extend(["--out", s(&png), "--stats", s(&stats)]);
    // Checkpoints too rare to be written before the interrupt: the one on Ctrl-C is the save.
    args.extend([
        "--checkpoint",
        s(&state),
        "--checkpoint-every",
        "100000",
        "--snapshots",
    ]);
    let snapshots = dir.join("snapshots");
    args.extend([s(&snapshots), "--snapshot-every", "5"]);
    let (status, err) = signal_after_saves(&args, 0, "INT");
    assert_eq!(status.code(), Some(130), "{err:?}");
    let saved: Vec<&String> = err.iter().filter(|l| l.starts_with("saved ")).collect();
    assert_eq!(saved.len(), 1, "one save, on the interrupt: {err:?}");
    run_ok(&dir, "resumed", &["--resume", s(&state)]);
    assert_same_outputs(&dir, "straight", "resumed", CACHES);
    std::fs::remove_dir_all(&dir).ok();
}

#[cfg(unix)]
#[test]
fn a_crash_while_writing_a_checkpoint_leaves_the_last_one_loadable() {
    use std::os::unix::process::ExitStatusExt;
    let dir = temp_dir("crash");
    let state = dir.join("state.fiat");
    // A first checkpoint, from a solve stopped early.
    run_ok(
        &dir,
        "early",
        &["--threshold", "1e-2", "--checkpoint", s(&state)],
    );
    let good = std::fs::read(&state).unwrap();

    // Resumed under a file-size limit of half a checkpoint: the first checkpoint it writes is
    // cut off in the middle by SIGXFSZ, which ends the process, as a crash or a power cut would.
    let limit_kib = good.len() / 2 / 1024;
    let (png, stats) = outputs(&dir, "crashed");
    let mut cmd = format!(
        "ulimit -f {limit_kib}; exec '{}'",
        render_binary().display()
    );
    for a in SOLVE.iter().chain(&THRESHOLD) {
        cmd.push_str(&format!(" '{a}'"));
    }
    cmd.push_str(&format!(
        " --out '{}' --stats '{}' --resume '{}' --checkpoint '{}' --checkpoint-every 1",
        s(&png),
        s(&stats),
        s(&state),
        s(&state)
    ));
    let out = Command::new("bash")
        .args(["-c", &cmd])
        .output()
        .expect("run bash");
    assert_eq!(
        out.status.signal(),
        Some(25),
        "SIGXFSZ ends it mid-write: {out:?}"
    );
    let partial: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(".fiat-save-")
        })
        .collect();
    assert_eq!(partial.len(), 1, "the write it was killed in: {partial:?}");
    let cut = std::fs::metadata(&partial[0]).unwrap().len();
    assert!(
        cut < good.len() as u64,
        "{cut} bytes of a {} byte checkpoint",
        good.len()
    );
    // The last good checkpoint is untouched and resumes to the end.
    assert!(std::fs::read(&state).unwrap() == good);
    run_ok(&dir, "resumed", &["--resume", s(&state)]);
    run_ok(&dir, "straight", &[]);
    assert_same_outputs(&dir, "straight", "resumed", CACHES);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_saved_solution_re_shades_without_balancing() {
    let dir = temp_dir("solution");
    let solution = dir.join("scene2a.fiat");
    run_ok(&dir, "solved", &["--solution", s(&solution)]);
    // Only the scene is given again: the solver settings are the file's.
    let (png, stats) = outputs(&dir, "shaded");
    let out = render(&[
        "--scene",
        "scene2a",
        "--width",
        "24",
        "--height",
        "24",
        "--from-solution",
        s(&solution),
        "--out",
        s(&png),
        "--stats",
        s(&stats),
    ]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("balancing"), "no balancing: {err}");
    // The shading run saved nothing.
    assert_same_outputs(
        &dir,
        "solved",
        "shaded",
        &[CACHES, &["checkpoint_bytes"]].concat(),
    );
    // Another view of the same light.
    let other = dir.join("other.png");
    let out = render(&[
        "--scene",
        "scene2a",
        "--width",
        "32",
        "--height",
        "20",
        "--from-solution",
        s(&solution),
        "--eye",
        "0.3,0.5,0.9",
        "--look-at",
        "0.7,0.4,0.1",
        "--fov",
        "70",
        "--out",
        s(&other),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&other).unwrap();
    assert_eq!((img.width(), img.height()), (32, 20));
    assert!(std::fs::read(&other).unwrap() != std::fs::read(&png).unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_saved_files_and_flags_are_refused_with_a_message() {
    let dir = temp_dir("bad");
    let state = dir.join("state.fiat");
    run_ok(
        &dir,
        "first",
        &["--threshold", "1e-2", "--checkpoint", s(&state)],
    );
    let png = dir.join("first.png");
    let out = dir.join("x.png");
    let with = |extra: &[&str]| -> Vec<String> {
        let scene: &[&str] = if extra.contains(&"--scene") {
            &[]
        } else {
            &["--scene", "scene2a"]
        };
        let base = ["--out", s(&out)];
        scene
            .iter()
            .chain(&base)
            .chain(extra)
            .map(|a| (*a).to_owned())
            .collect()
    };
    let check = |extra: &[&str], words: &[&str]| {
        let args = with(extra);
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_fails_naming(&refs, words);
    };
    check(
        &["--resume", s(&png)],
        &["first.png", "not a saved FIAT solve"],
    );
    check(&["--from-solution", s(&png)], &["not a saved FIAT solve"]);
    check(
        &["--resume", s(&state), "--directions", "48", "--sexels", "4"],
        &["state.fiat", "`sexels` = 2", "4"],
    );
    check(
        &[
            "--scene",
            "scene3a",
            "--resume",
            s(&state),
            "--directions",
            "48",
            "--sexels",
            "2",
        ],
        &["another scene"],
    );
    check(&["--resume", s(&dir.join("absent.fiat"))], &["absent.fiat"]);
    check(
        &["--resume", s(&state), "--from-solution", s(&state)],
        &["--from-solution"],
    );
    check(&["--eye", "1,2"], &["--eye", "x,y,z"]);
    check(&["--fov", "180"], &["--fov"]);
    check(
        &["--checkpoint", s(&dir.join("no-folder").join("c.fiat"))],
        &["--checkpoint", "no-folder"],
    );
    let cut = dir.join("cut.fiat");
    let bytes = std::fs::read(&state).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    check(&["--from-solution", s(&cut)], &["cut.fiat", "truncated"]);
    std::fs::remove_dir_all(&dir).ok();
}
