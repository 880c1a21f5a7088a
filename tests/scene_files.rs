//! The built-in scenes equal the files in `scenes/`, and malformed files are errors that name
//! the file and the line.

use fiat::core::io::{load_scene, parse_mtl, parse_obj};
use fiat::{scenes, FiatError, Scene};
use std::path::{Path, PathBuf};

fn file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(format!("{name}.json"))
}

fn assert_same(built: &Scene, loaded: &Scene) {
    assert_eq!(built.name, loaded.name);
    assert_eq!(
        built.materials, loaded.materials,
        "{}: materials",
        built.name
    );
    assert_eq!(
        built.triangles.len(),
        loaded.triangles.len(),
        "{}: triangle count",
        built.name
    );
    for (i, (a, b)) in built.triangles.iter().zip(&loaded.triangles).enumerate() {
        assert_eq!(
            a.material, b.material,
            "{}: triangle {i} material",
            built.name
        );
        assert_eq!(
            a.normals.is_some(),
            b.normals.is_some(),
            "{}: triangle {i} vertex normals",
            built.name
        );
        for k in 0..3 {
            if let (Some(na), Some(nb)) = (a.normals, b.normals) {
                let d = (na[k] - nb[k]).length();
                assert!(d < 1e-4, "{}: triangle {i} normal {k}", built.name);
            }
            let d = (a.triangle.v[k] - b.triangle.v[k]).abs().max_element();
            assert!(
                d < 1e-5,
                "{}: triangle {i} vertex {k}: {} vs {}",
                built.name,
                a.triangle.v[k],
                b.triangle.v[k]
            );
        }
    }
    assert_eq!(
        built.directional_lights.len(),
        loaded.directional_lights.len()
    );
    for (a, b) in built
        .directional_lights
        .iter()
        .zip(&loaded.directional_lights)
    {
        assert!((a.direction - b.direction).length() < 1e-6 && a.irradiance == b.irradiance);
    }
    assert_eq!(built.camera, loaded.camera, "{}: camera", built.name);
}

#[test]
fn built_in_scenes_equal_their_files() {
    for name in scenes::NAMES {
        let built = scenes::by_name(name).unwrap();
        let loaded = load_scene(&file(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_same(&built, &loaded);
        built.validate().unwrap();
    }
}

fn obj(text: &str) -> Result<Scene, FiatError> {
    let mtl = "newmtl a\nKd 0.5 0.5 0.5\nKe 1 1 1\n";
    parse_obj(Path::new("t.obj"), text, |_| {
        parse_mtl(Path::new("t.mtl"), mtl)
    })
}

fn assert_parse_error(r: Result<Scene, FiatError>, line: usize, words: &str) {
    match r {
        Err(e @ FiatError::Parse { line: l, .. }) => {
            let msg = e.to_string();
            assert_eq!(l, line, "{msg}");
            assert!(msg.contains(words), "{msg} should mention {words}");
            assert!(
                msg.starts_with("t.obj:") || msg.starts_with("t.mtl:"),
                "{msg} should name the file"
            );
        }
        other => panic!("expected a parse error at line {line}, got {other:?}"),
    }
}

#[test]
fn malformed_obj_names_file_and_line() {
    let head = "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\n";
    assert!(obj(&format!("{head}f 1 2 3\n")).is_ok());
    assert_parse_error(obj("v 0 0 x\n"), 1, "not a number");
    assert_parse_error(obj("v 0 0\n"), 1, "needs 3 numbers");
    assert_parse_error(obj("v 0 0 inf\n"), 1, "not finite");
    assert_parse_error(obj(&format!("{head}f 1 2 9\n")), 6, "out of range");
    assert_parse_error(obj(&format!("{head}f 1 2 0\n")), 6, "out of range");
    assert_parse_error(obj(&format!("{head}f 1 2\n")), 6, "at least 3");
    assert_parse_error(obj(&format!("{head}f 1 2 b\n")), 6, "not an integer");
    assert_parse_error(
        obj("mtllib t.mtl\nusemtl nope\n"),
        2,
        "unknown material `nope`",
    );
    assert_parse_error(
        obj("mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        5,
        "before any `usemtl`",
    );
    // Negative (relative) indices and polygons.
    let quad =
        obj("mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl a\nf -4 -3 -2 -1\n").unwrap();
    assert_eq!(quad.triangles.len(), 2);
}

#[test]
fn obj_vertex_normals_are_read_and_bad_ones_name_the_line() {
    let head = "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0.6 0.8\nusemtl a\n";
    // `v//vn` and `v/vt/vn` name normals; a `vn` is normalised; a bare face has none.
    let s = obj(&format!(
        "{head}f 1//1 2//2 3//1\nf 1/7/2 2/7/1 3/7/1\nf 1 2 3\n"
    ))
    .unwrap();
    assert_eq!(
        s.triangles[0].normals,
        Some([
            fiat::glam::Vec3::Z,
            fiat::glam::Vec3::new(0.0, 0.6, 0.8),
            fiat::glam::Vec3::Z
        ])
    );
    assert_eq!(
        s.triangles[1].normals.map(|n| n[0]),
        Some(fiat::glam::Vec3::new(0.0, 0.6, 0.8))
    );
    assert_eq!(s.triangles[2].normals, None);
    assert_eq!(s.triangles_with_normals(), 2);
    let n = obj("mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 2\nusemtl a\nf 1//1 2//1 3//1\n")
        .unwrap();
    assert_eq!(n.triangles[0].normals, Some([fiat::glam::Vec3::Z; 3]));
    // A polygon's fan keeps each corner's normal.
    let quad = obj("mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvn 0 0.6 0.8\nusemtl a\nf 1//1 2//1 3//2 4//2\n")
        .unwrap();
    assert_eq!(
        quad.triangles[1].normals.map(|n| n[2]),
        Some(fiat::glam::Vec3::new(0.0, 0.6, 0.8))
    );
    assert_parse_error(
        obj(&format!("{head}f 1//1 2//3 3//1\n")),
        8,
        "normal index 3 out of range",
    );
    assert_parse_error(obj(&format!("{head}f 1//0 2//1 3//1\n")), 8, "out of range");
    assert_parse_error(
        obj(&format!("{head}f 1//1 2//x 3//1\n")),
        8,
        "not an integer",
    );
    assert_parse_error(obj(&format!("{head}f 1//1 2 3//1\n")), 8, "names no normal");
    assert_parse_error(obj(&format!("{head}f 1 2//1 3//1\n")), 8, "some corners");
    assert_parse_error(obj("vn 0 0 0\n"), 1, "zero vector");
    assert_parse_error(obj("vn 0 nan 1\n"), 1, "not finite");
    assert_parse_error(obj("vn 0 1\n"), 1, "needs 3 numbers");
}

#[test]
fn a_scene_file_can_ask_for_smooth_normals_and_a_bad_angle_is_an_error() {
    let dir = std::env::temp_dir().join(format!("fiat-smooth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("t.mtl"), "newmtl a\nKd 0.5 0.5 0.5\nKe 1 1 1\n").unwrap();
    // Two triangles folded 10 degrees along a shared edge, and one far away.
    std::fs::write(
        dir.join("t.obj"),
        "mtllib t.mtl\nv 0 0 0\nv 0 1 0\nv -1 0 0\nv 0.9848 0 0.1736\nusemtl a\nf 1 2 3\nf 1 4 2\n",
    )
    .unwrap();
    let json =
        |deg: &str| format!(r#"{{"name": "t", "mesh": "t.obj", "smooth_normals_deg": {deg}}}"#);
    std::fs::write(dir.join("t.json"), json("30")).unwrap();
    let s = load_scene(&dir.join("t.json")).unwrap();
    let (a, b) = (
        s.triangles[0].normals.unwrap(),
        s.triangles[1].normals.unwrap(),
    );
    assert!((a[0] - b[0]).length() < 1e-6, "the shared vertex is smooth");
    assert!(a[0].dot(s.triangles[0].triangle.normal()) < 1.0 - 1e-4);
    std::fs::write(dir.join("t.json"), json("5")).unwrap();
    let s = load_scene(&dir.join("t.json")).unwrap();
    assert_eq!(
        s.triangles[0].normals.unwrap()[0],
        s.triangles[0].triangle.normal(),
        "a crease"
    );
    for bad in ["0", "180", "-3"] {
        std::fs::write(dir.join("t.json"), json(bad)).unwrap();
        let e = load_scene(&dir.join("t.json")).unwrap_err().to_string();
        assert!(
            e.contains("smooth_normals_deg") && e.contains("t.json"),
            "{e}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_mtl_and_json_name_file_and_line() {
    match parse_mtl(Path::new("t.mtl"), "newmtl a\nKd 0.5 oops 0.5\n") {
        Err(e @ FiatError::Parse { line: 2, .. }) => assert!(e.to_string().contains("oops")),
        other => panic!("{other:?}"),
    }
    match parse_mtl(Path::new("t.mtl"), "Kd 1 1 1\n") {
        Err(FiatError::Parse {
            line: 1, message, ..
        }) => assert!(message.contains("before any `newmtl`")),
        other => panic!("{other:?}"),
    }
    let dir = std::env::temp_dir().join(format!("fiat-scene-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\n  \"name\": \"x\",\n  \"mesh\": 3\n}\n").unwrap();
    match load_scene(&bad) {
        Err(e @ FiatError::Parse { line: 3, .. }) => {
            assert!(e.to_string().contains("bad.json:3"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    let missing = dir.join("missing.json");
    std::fs::write(&missing, "{\"name\": \"x\", \"mesh\": \"nowhere.obj\"}").unwrap();
    match load_scene(&missing) {
        Err(e @ FiatError::Io { .. }) => assert!(e.to_string().contains("nowhere.obj"), "{e}"),
        other => panic!("{other:?}"),
    }
    match load_scene(&dir.join("absent.json")) {
        Err(e @ FiatError::Io { .. }) => assert!(e.to_string().contains("absent.json"), "{e}"),
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn zero_area_triangles_are_refused_or_skipped_with_a_warning() {
    use fiat::core::io::{parse_obj_with, parse_scene_with, Degenerate, LoadOptions, Warning};
    let mtl = "newmtl a\nKd 0.5 0.5 0.5\nKe 1 1 1\n";
    let text =
        "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nusemtl a\nf 1 2 3\nf 1 2 4\nf 3 2 1\n";
    // Refused by default, naming the line of the flat face.
    assert_parse_error(obj(text), 8, "zero-area triangle");
    // Skipped on request: the other two triangles stay, one warning names file and line.
    let skip = LoadOptions::default().with_degenerate(Degenerate::Skip);
    let loaded = parse_obj_with(Path::new("t.obj"), text, skip, |_| {
        parse_mtl(Path::new("t.mtl"), mtl)
    })
    .unwrap();
    assert_eq!(loaded.scene.triangles.len(), 2);
    assert_eq!(loaded.skipped_triangles(), 1);
    assert_eq!(
        loaded.warnings,
        vec![Warning::SkippedDegenerate {
            path: "t.obj".into(),
            line: 8
        }]
    );
    assert_eq!(
        loaded.warnings[0].to_string(),
        "t.obj:8: skipped a zero-area triangle"
    );
    loaded.scene.validate().unwrap();
    // The sidecar's triangle count is the mesh's, skipped triangles included.
    let read_mesh = |_: &Path| {
        parse_obj_with(Path::new("t.obj"), text, skip, |_| {
            parse_mtl(Path::new("t.mtl"), mtl)
        })
    };
    let json = |n: usize| format!("{{\"name\": \"x\", \"mesh\": \"t.obj\", \"triangles\": {n}}}");
    assert!(parse_scene_with(Path::new("t.json"), &json(3), read_mesh).is_ok());
    match parse_scene_with(Path::new("t.json"), &json(2), read_mesh) {
        Err(e @ FiatError::Parse { .. }) => assert!(e.to_string().contains("has 3"), "{e}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_unknown_scene_name_is_its_own_error_listing_the_built_in_ones() {
    match fiat::io::scene_by_name_or_file("scene9") {
        Err(e @ FiatError::UnknownScene { .. }) => {
            let message = e.to_string();
            assert!(message.contains("`scene9`"), "{message}");
            for name in scenes::NAMES.iter().chain(&scenes::EXTRA_NAMES) {
                assert!(message.contains(name), "{name} missing: {message}");
                assert!(fiat::io::scene_by_name_or_file(name).is_ok(), "{name}");
            }
        }
        other => panic!("{other:?}"),
    }
    // A .json name is a file, whose absence is an I/O error naming it.
    match fiat::io::scene_by_name_or_file("no-such-scene.json") {
        Err(e @ FiatError::Io { .. }) => assert!(e.to_string().contains("no-such-scene.json")),
        other => panic!("{other:?}"),
    }
}
