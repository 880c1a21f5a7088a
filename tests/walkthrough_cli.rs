//! The `walkthrough` example as a user runs it: frames and an animation a viewer opens, the
//! first frame the `render` image of the scene's own camera, and bad flags refused by name.

mod common;

use common::cli::{render, temp_dir, walkthrough_binary};
use std::process::{Command, Output};

/// `walkthrough` with `args`, run to its end.
fn walkthrough(args: &[&str]) -> Output {
    Command::new(walkthrough_binary())
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run walkthrough")
}

/// The solver and image flags both programs get: small enough for a debug build.
const SMALL: [&str; 14] = [
    "--scene",
    "scene2a",
    "--directions",
    "12",
    "--sexels",
    "2",
    "--max-depth",
    "1",
    "--gather-rays",
    "4",
    "--width",
    "12",
    "--height",
    "10",
];

/// Decoded 8-bit RGB pixels of a PNG.
fn pixels(path: &std::path::Path) -> Vec<u8> {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
        .into_raw()
}

#[test]
fn frames_an_animation_and_the_first_view_is_the_scene_camera_s() {
    let dir = temp_dir("walkthrough");
    let out = dir.join("frames");
    let mut args = SMALL.to_vec();
    args.extend([
        "--views",
        "3",
        "--threads",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--reference",
        "--reference-error",
        "50",
        "--reference-views",
        "1",
    ]);
    let run = walkthrough(&args);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stdout}\n{stderr}");
    for line in [
        "solve (setup and balancing)",
        "a view: eye rays",
        "the first view",
        "gather lattice:",
        "direct-light lattice at the gather rays' hits:",
        "reference: a view",
    ] {
        assert!(stdout.contains(line), "`{line}` missing from:\n{stdout}");
    }

    // The animation holds every view, at the views' size.
    let file = std::fs::File::open(out.join("walkthrough.png")).unwrap();
    let reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let info = reader.info();
    assert_eq!((info.width, info.height), (12, 10));
    let animation = info.animation_control.expect("an animated PNG");
    assert_eq!(animation.num_frames, 3);

    // The camera moves: the frames differ.
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|k| pixels(&out.join(format!("frame-{k:04}.png"))))
        .collect();
    assert_eq!(frames[0].len(), 12 * 10 * 3);
    assert_ne!(frames[0], frames[1]);
    assert_ne!(frames[1], frames[2]);

    // The first view is the scene camera's: what `render` makes of the same flags.
    let png = dir.join("render.png");
    let mut args = SMALL.to_vec();
    args.extend(["--threads", "2", "--out", png.to_str().unwrap()]);
    let rendered = render(&args);
    assert!(
        rendered.status.success(),
        "{}",
        String::from_utf8_lossy(&rendered.stderr)
    );
    assert_eq!(pixels(&png), frames[0]);
}

/// One view and no `--reference`: the reference's default count of views (5) is not held
/// against `--views`.
#[test]
fn one_view_runs_without_the_reference_flags() {
    let dir = temp_dir("walkthrough-one");
    let out = dir.join("frames");
    let mut args = SMALL.to_vec();
    args.extend([
        "--views",
        "1",
        "--no-frames",
        "--out",
        out.to_str().unwrap(),
    ]);
    let run = walkthrough(&args);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stdout}\n{stderr}");
    assert!(out.join("walkthrough.png").is_file(), "{stdout}");
}

#[test]
fn bad_flags_exit_1_naming_the_flag() {
    let dir = temp_dir("walkthrough-bad");
    let file = dir.join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    let inside_file = file.join("frames");
    let cases: [(&[&str], &[&str]); 6] = [
        (&["--views", "0"], &["--views", "1..=10000"]),
        (&["--swing", "100"], &["--swing", "0..=90"]),
        (&["--dolly", "0"], &["--dolly", "(0, 1]"]),
        (&["--shading", "paint"], &["--shading", "paint"]),
        (
            &["--views", "2", "--reference-views", "3"],
            &["--reference-views 3", "--views 2"],
        ),
        (&["--out", inside_file.to_str().unwrap()], &["--out"]),
    ];
    for (args, words) in cases {
        let run = walkthrough(args);
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: `{err}` should name {w}");
        }
    }
}
