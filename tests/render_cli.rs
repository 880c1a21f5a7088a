//! The `render` example on bad input: exit status 1 and `error: ` with the message that names
//! the place, never a panic or a backtrace (the program is built by `common::cli`).

mod common;

use common::cli::{assert_fails_naming, render, temp_dir};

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

#[test]
fn a_glb_scene_renders_like_a_json_one_and_a_cut_one_exits_1() {
    let dir = temp_dir("glb");
    let glb = dir.join("room.glb");
    let scene = fiat::scenes::by_name("scene2a").unwrap();
    fiat::core::io::gltf_write::write_gltf(&scene, &glb).unwrap();
    let out_png = dir.join("room.png");
    let out = render(&[
        "--scene",
        glb.to_str().unwrap(),
        "--directions",
        "12",
        "--sexels",
        "1",
        "--max-depth",
        "0",
        "--width",
        "8",
        "--height",
        "8",
        "--out",
        out_png.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("warning"), "{err}");
    assert!(out_png.exists());
    let bytes = std::fs::read(&glb).unwrap();
    let cut = dir.join("cut.glb");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_fails_naming(&["--scene", cut.to_str().unwrap()], &["cut.glb", "GLB"]);
    std::fs::remove_dir_all(&dir).ok();
}
