//! The `render` example on bad input: exit status 1 and `error: ` with the message that names
//! the place, never a panic or a backtrace.
//!
//! Builds the example with cargo into its own target folder (`target/render-cli`, so it does not
//! wait for the lock of the build running this test; `cargo test` builds examples as test
//! harnesses, not as the programs users run), once per run of this file.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::OnceLock;

fn render_binary() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let target = root.join("target").join("render-cli");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let status = Command::new(cargo)
            .args(["build", "--quiet", "--example", "render"])
            .env("CARGO_TARGET_DIR", &target)
            .current_dir(&root)
            .status()
            .expect("run cargo");
        assert!(status.success(), "building the render example failed");
        target
            .join("debug")
            .join("examples")
            .join(format!("render{}", std::env::consts::EXE_SUFFIX))
    })
    .clone()
}

fn render(args: &[&str]) -> Output {
    Command::new(render_binary())
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run render")
}

fn assert_fails_naming(args: &[&str], words: &[&str]) {
    let out = render(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: stderr {err}");
    assert!(err.starts_with("error: "), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(!err.contains("backtrace"), "{args:?}: {err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: `{err}` should mention {w}");
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-render-cli-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn bad_input_exits_1_with_the_message() {
    assert_fails_naming(&["--scene", "nowhere.json"], &["nowhere.json"]);
    assert_fails_naming(&["--scene", "scene9"], &["scene9", "built-in"]);
    assert_fails_naming(&["--directions", "100"], &["directions", "192"]);
    assert_fails_naming(&["--sexels", "0"], &["sexels"]);
    assert_fails_naming(&["--strategy", "nope"], &["nope"]);
    assert_fails_naming(&["--normalisation", "fuzzy"], &["fuzzy"]);
    assert_fails_naming(&["--width", "0"], &["width"]);
}

const MTL: &str = "newmtl lamp\nKd 0.5 0.5 0.5\nKe 1 1 1\n";
const OBJ: &str =
    "mtllib s.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nusemtl lamp\nf 1 2 3\nf 1 2 4\n";
const JSON: &str = r#"{
  "name": "flat",
  "mesh": "s.obj",
  "camera": { "position": [0.3, 0.3, 2], "target": [0.3, 0.3, 0], "up": [0, 1, 0],
              "vfov_deg": 40, "width": 8, "height": 8 }
}"#;

#[test]
fn malformed_files_and_degenerate_triangles() {
    let dir = temp_dir("files");
    std::fs::write(dir.join("s.mtl"), MTL).unwrap();
    std::fs::write(dir.join("s.obj"), OBJ).unwrap();
    std::fs::write(dir.join("s.json"), JSON).unwrap();
    std::fs::write(
        dir.join("bad.json"),
        "{\n \"name\": \"x\",\n \"mesh\": 3\n}\n",
    )
    .unwrap();
    let bad = dir.join("bad.json");
    assert_fails_naming(&["--scene", bad.to_str().unwrap()], &["bad.json:3"]);
    let scene = dir.join("s.json");
    let scene = scene.to_str().unwrap();
    assert_fails_naming(&["--scene", scene], &["s.obj:8", "zero-area"]);

    // With --skip-degenerate it renders, and says what it left out.
    let out_png = dir.join("out.png");
    let out = render(&[
        "--scene",
        scene,
        "--skip-degenerate",
        "--directions",
        "12",
        "--sexels",
        "1",
        "--max-depth",
        "0",
        "--out",
        out_png.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: 1 zero-area triangles skipped") && err.contains("s.obj:8"),
        "{err}"
    );
    assert!(out_png.exists() && dir.join("out.exr").exists());
    std::fs::remove_dir_all(&dir).ok();
}
