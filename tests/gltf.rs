//! glTF 2.0 in and out: every built-in scene survives a round trip through the writer
//! and the reader, `.gltf` and `.glb`, to the same triangles, materials, lights, camera and
//! image; a hand-written document is placed by its node hierarchy as worked out by hand; bad
//! files are errors that name the accessor, buffer or node.

use fiat::core::io::gltf::{load_gltf, load_gltf_with, parse_gltf_with};
use fiat::core::io::gltf_write::{document, to_glb, write_gltf};
use fiat::core::io::{Degenerate, LoadOptions, Loaded, Warning};
use fiat::{scenes, FiatError, Scene, ShadeOptions, Shader, SolveOptions, Solver};
use glam::Vec3;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-gltf-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The scene as read back must be the scene written: triangles and materials bit for bit, the
/// lights and the camera's view to float rounding.
fn assert_same(a: &Scene, b: &Scene) {
    assert_eq!(a.name, b.name);
    assert_eq!(a.materials, b.materials, "{}: materials", a.name);
    assert_eq!(a.triangles, b.triangles, "{}: triangles", a.name);
    assert_eq!(a.directional_lights.len(), b.directional_lights.len());
    for (x, y) in a.directional_lights.iter().zip(&b.directional_lights) {
        assert!(
            (x.direction.normalize() - y.direction).length() < 1e-6,
            "{x:?} {y:?}"
        );
        assert!(
            (x.irradiance - y.irradiance).abs().max_element() < 1e-6 * x.irradiance.max_element()
        );
    }
    let (ca, cb) = (a.camera.unwrap(), b.camera.unwrap());
    assert_eq!(ca.position, cb.position, "{}", a.name);
    let (fa, fb) = (
        (ca.target - ca.position).normalize(),
        (cb.target - cb.position).normalize(),
    );
    assert!((fa - fb).length() < 1e-6, "{}: view {fa} vs {fb}", a.name);
    let up = |f: Vec3, u: Vec3| (u - f * f.dot(u)).normalize();
    assert!(
        (up(fa, ca.up) - up(fb, cb.up)).length() < 1e-6,
        "{}: up",
        a.name
    );
    assert!((ca.vfov_deg - cb.vfov_deg).abs() < 1e-4);
    assert_eq!((ca.width, ca.height), (cb.width, cb.height));
}

#[test]
fn every_built_in_scene_round_trips_through_gltf_and_glb() {
    let dir = temp_dir("roundtrip");
    for name in scenes::NAMES.iter().chain(&scenes::EXTRA_NAMES) {
        let scene = scenes::by_name(name).unwrap();
        for ext in ["gltf", "glb"] {
            let path = dir.join(format!("{name}.{ext}"));
            write_gltf(&scene, &path).unwrap();
            let loaded = load_gltf_with(&path, LoadOptions::default()).unwrap();
            assert!(
                loaded.warnings.is_empty(),
                "{name}.{ext}: {:?}",
                loaded.warnings
            );
            assert_same(&scene, &loaded.scene);
        }
        // The document is valid glTF for the gltf crate, and its buffer sits beside it.
        assert!(dir.join(format!("{name}.bin")).exists());
        gltf::Gltf::open(dir.join(format!("{name}.gltf"))).unwrap();
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_scene_read_from_glb_renders_the_image_of_its_twin() {
    let scene = scenes::by_name("cornell").unwrap();
    let glb = to_glb(&scene).unwrap();
    let twin = parse_gltf_with(Path::new("c.glb"), &glb, LoadOptions::default(), |_| {
        Err("no files".into())
    })
    .unwrap()
    .scene;
    let options = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3);
    let image = |s: &Scene| {
        let mut solver = Solver::new(s, options).unwrap();
        solver.solve();
        let mut camera = s.camera.unwrap();
        camera.width = 24;
        camera.height = 24;
        let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
        solver.render(&shader).pixels().to_vec()
    };
    let (a, b) = (image(&scene), image(&twin));
    let mean: f32 = a.iter().map(|p| p.element_sum()).sum::<f32>() / a.len() as f32;
    assert!(mean > 0.01, "the image is lit: {mean}");
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (*x - *y).abs().max_element())
        .fold(0.0f32, f32::max);
    // The eye rays differ by the rounding of the camera's rotation (1e-7 rad).
    assert!(
        worst < 1e-3 * mean,
        "worst pixel difference {worst}, mean {mean}"
    );
}

/// A quad's four corners (0,0,0) (1,0,0) (1,1,0) (0,1,0), then indices 0 1 2 0 2 3 (u16) and
/// the strip 0 1 3 2 (u16).
fn quad_buffer() -> Vec<u8> {
    let mut b = Vec::new();
    for p in [[0f32, 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]] {
        for c in p {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3, 0, 1, 3, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

/// A document over [`quad_buffer`]: a room node (translation 1 2 3, scale 2) holding a floor
/// (the indexed quad, emissive with strength 3 and a texture) and a mirrored copy (the strip,
/// scale -1 in x, no material); a directional light turned -90 degrees about x; a point light;
/// a camera below a node at z = 5.
fn quad_document() -> Value {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    json!({
        "asset": { "version": "2.0" },
        "extensionsUsed": ["KHR_lights_punctual", "KHR_materials_emissive_strength"],
        "scene": 0,
        "scenes": [{ "name": "quads", "nodes": [0, 3, 4, 5] }],
        "nodes": [
            { "name": "room", "translation": [1, 2, 3], "scale": [2, 2, 2], "children": [1, 2] },
            { "name": "floor", "mesh": 0 },
            { "name": "mirror", "mesh": 1, "scale": [-1, 1, 1] },
            { "name": "sun", "rotation": [-s, 0, 0, s],
              "extensions": { "KHR_lights_punctual": { "light": 0 } } },
            { "name": "bulb", "extensions": { "KHR_lights_punctual": { "light": 1 } } },
            { "name": "rig", "translation": [0, 0, 5], "children": [6] },
            { "name": "eye", "camera": 0 }
        ],
        "extensions": { "KHR_lights_punctual": { "lights": [
            { "type": "directional", "color": [1, 0.5, 0.25], "intensity": 4 },
            { "type": "point", "intensity": 100 }
        ] } },
        "cameras": [{ "type": "perspective",
                      "perspective": { "yfov": 0.8, "aspectRatio": 2, "znear": 0.1 } }],
        "meshes": [
            { "name": "floor", "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1, "material": 0 }] },
            { "name": "strip", "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 2, "mode": 5 }] }
        ],
        "materials": [{
            "name": "lamp",
            "pbrMetallicRoughness": { "baseColorFactor": [0.5, 0.5, 0.5, 1], "metallicFactor": 0,
                                      "roughnessFactor": 1, "baseColorTexture": { "index": 0 } },
            "emissiveFactor": [1, 0.5, 0],
            "extensions": { "KHR_materials_emissive_strength": { "emissiveStrength": 3 } }
        }],
        "textures": [{ "source": 0 }],
        "images": [{ "uri": "never-read.png" }],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
              "min": [0, 0, 0], "max": [1, 1, 0] },
            { "bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR" },
            { "bufferView": 1, "byteOffset": 12, "componentType": 5123, "count": 4, "type": "SCALAR" }
        ],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": 48 },
            { "buffer": 0, "byteOffset": 48, "byteLength": 20 }
        ],
        "buffers": [{ "uri": "quad.bin", "byteLength": 68 }]
    })
}

fn parse(doc: &Value, buffer: &[u8]) -> Result<Loaded, FiatError> {
    let bytes = serde_json::to_vec(doc).unwrap();
    parse_gltf_with(Path::new("q.gltf"), &bytes, LoadOptions::default(), |p| {
        if p == Path::new("quad.bin") {
            Ok(buffer.to_vec())
        } else {
            Err(format!("no such file {}", p.display()))
        }
    })
}

#[test]
fn nodes_place_meshes_lights_and_the_camera_as_worked_out_by_hand() {
    let loaded = parse(&quad_document(), &quad_buffer()).unwrap();
    let s = &loaded.scene;
    assert_eq!(s.name, "quads");
    // Floor: local (x, y, 0) -> (1 + 2x, 2 + 2y, 3).
    let v = |x: f32, y: f32| Vec3::new(x, y, 3.0);
    let floor = [
        [v(1., 2.), v(3., 2.), v(3., 4.)],
        [v(1., 2.), v(3., 4.), v(1., 4.)],
    ];
    // Mirror: local (x, y, 0) -> (1 - 2x, 2 + 2y, 3); the strip 0 1 3 2 gives (0 1 3) and
    // (1 2 3) turned to (3 1 2)'s order, each with two corners swapped by the mirroring.
    let mirror = [
        [v(1., 2.), v(1., 4.), v(-1., 2.)],
        [v(1., 4.), v(-1., 4.), v(-1., 2.)],
    ];
    assert_eq!(s.triangles.len(), 4);
    for (t, want) in s.triangles.iter().zip(floor.iter().chain(&mirror)) {
        for k in 0..3 {
            assert!(
                (t.triangle.v[k] - want[k]).length() < 1e-6,
                "{:?} vs {want:?}",
                t.triangle.v
            );
        }
        // Every triangle keeps its front to +z, the mirrored ones too.
        assert!(t.triangle.normal().z > 0.99, "{:?}", t.triangle.v);
    }
    assert_eq!(s.triangles[0].material, 0);
    assert_eq!(
        s.triangles[2].material, 1,
        "the primitive without a material"
    );
    let lamp = &s.materials[0];
    assert!((lamp.ke - Vec3::new(3.0, 1.5, 0.0)).length() < 1e-6);
    assert!((lamp.kd - Vec3::splat(0.48)).length() < 1e-6 && lamp.ks == Vec3::splat(0.04));
    assert_eq!(s.materials[1].kd, Vec3::splat(0.8));
    // The sun: -z turned -90 degrees about x travels along -y.
    assert_eq!(s.directional_lights.len(), 1);
    let sun = s.directional_lights[0];
    assert!((sun.direction - Vec3::NEG_Y).length() < 1e-6, "{sun:?}");
    assert!((sun.irradiance - Vec3::new(4.0, 2.0, 1.0)).length() < 1e-6);
    let cam = s.camera.unwrap();
    assert!((cam.position - Vec3::new(0., 0., 5.)).length() < 1e-6);
    assert!(((cam.target - cam.position).normalize() - Vec3::NEG_Z).length() < 1e-6);
    assert!((cam.up - Vec3::Y).length() < 1e-6);
    assert!((cam.vfov_deg - 0.8f32.to_degrees()).abs() < 1e-4);
    assert_eq!((cam.width, cam.height), (512, 256));
    s.validate().unwrap();
    // Each part FIAT cannot hold is a warning naming it.
    let text: Vec<String> = loaded.warnings.iter().map(ToString::to_string).collect();
    let has = |words: &[&str]| text.iter().any(|w| words.iter().all(|x| w.contains(x)));
    assert!(
        has(&["light 1", "`bulb`", "point light is not in the solve"]),
        "{text:#?}"
    );
    assert!(
        has(&["material 0 (`lamp`)", "baseColorTexture"]),
        "{text:#?}"
    );
    assert!(has(&["mesh 1 (`strip`)", "no material"]), "{text:#?}");
    assert_eq!(text.len(), 3, "{text:#?}");
}

/// [`quad_document`] with vertex normals (local (0.6, 0, 0.8), or `normal`) on both meshes,
/// `count` of them.
fn quad_with_normals(normal: [f32; 3], count: usize) -> (Value, Vec<u8>) {
    let mut b = quad_buffer();
    for _ in 0..4 {
        for c in normal {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    let mut doc = quad_document();
    doc["accessors"]
        .as_array_mut()
        .unwrap()
        .push(json!({ "bufferView": 2, "componentType": 5126, "count": count, "type": "VEC3" }));
    doc["bufferViews"]
        .as_array_mut()
        .unwrap()
        .push(json!({ "buffer": 0, "byteOffset": 68, "byteLength": 48 }));
    doc["buffers"][0]["byteLength"] = json!(116);
    for m in 0..2 {
        doc["meshes"][m]["primitives"][0]["attributes"]["NORMAL"] = json!(3);
    }
    (doc, b)
}

#[test]
fn vertex_normals_are_placed_by_the_inverse_transpose_and_bad_ones_are_errors() {
    let (doc, buffer) = quad_with_normals([0.6, 0.0, 0.8], 4);
    let s = parse(&doc, &buffer).unwrap().scene;
    // The room's uniform scale keeps the direction; the mirror (x scaled by -1) turns it.
    for (i, t) in s.triangles.iter().enumerate() {
        let want = if i < 2 {
            Vec3::new(0.6, 0.0, 0.8)
        } else {
            Vec3::new(-0.6, 0.0, 0.8)
        };
        for n in t.normals.unwrap() {
            assert!((n - want).length() < 1e-6, "triangle {i}: {n} vs {want}");
        }
    }
    s.validate().unwrap();
    let (doc, buffer) = quad_with_normals([0.6, 0.0, 0.8], 3);
    assert_gltf_error(
        parse(&doc, &buffer),
        &["accessor 3", "NORMAL", "3 normals for 4 positions"],
    );
    let (doc, buffer) = quad_with_normals([0.0, 0.0, 0.0], 4);
    assert_gltf_error(parse(&doc, &buffer), &["accessor 3", "NORMAL 0", "zero"]);
    // A scene with normals survives the writer and the reader bit for bit.
    let smooth = scenes::scene1();
    assert_eq!(smooth.triangles_with_normals(), smooth.triangles.len());
    let back = parse_gltf_with(
        Path::new("s.glb"),
        &to_glb(&smooth).unwrap(),
        LoadOptions::default(),
        |_| Err("no files".to_string()),
    )
    .unwrap();
    assert_eq!(back.scene.triangles, smooth.triangles);
}

#[test]
fn a_scene_without_a_camera_gets_the_default_view_of_its_bounds() {
    let mut doc = quad_document();
    doc["scenes"][0]["nodes"] = json!([0]);
    let s = parse(&doc, &quad_buffer()).unwrap().scene;
    let cam = s.camera.unwrap();
    // Bounds (-1, 2, 3)..(3, 4, 3): centre (1, 3, 3), seen from +z.
    assert!((cam.target - Vec3::new(1., 3., 3.)).length() < 1e-6);
    assert!(cam.position.z > 3.0 && (cam.position.x, cam.position.y) == (1.0, 3.0));
    cam.validate().unwrap();
}

/// `parse` must fail with a glTF error whose place and message hold all of `words`.
fn assert_gltf_error(r: Result<Loaded, FiatError>, words: &[&str]) {
    match r {
        Err(e @ FiatError::Gltf { .. }) => {
            let text = e.to_string();
            for w in words {
                assert!(text.contains(w), "`{text}` does not say `{w}`");
            }
        }
        other => panic!("expected a glTF error naming {words:?}, got {other:?}"),
    }
}

#[test]
fn bad_gltf_is_an_error_naming_the_accessor_buffer_or_node() {
    let good = quad_document();
    let buf = quad_buffer();
    let with = |edit: &dyn Fn(&mut Value)| {
        let mut d = good.clone();
        edit(&mut d);
        d
    };
    // An index out of range, in the accessor that holds it.
    let mut bad_index = buf.clone();
    bad_index[48 + 2..48 + 4].copy_from_slice(&9u16.to_le_bytes());
    assert_gltf_error(
        parse(&good, &bad_index),
        &["accessor 1", "indices of mesh 0", "= 9", "out of range"],
    );
    // A NaN position.
    let mut nan = buf.clone();
    nan[12..16].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_gltf_error(
        parse(&good, &nan),
        &["accessor 0", "POSITION", "position 1", "not finite"],
    );
    // A buffer shorter than it says, and a view past the buffer.
    assert_gltf_error(parse(&good, &buf[..60]), &["buffer 0", "60 bytes", "68"]);
    let long_view = with(&|d| d["bufferViews"][1]["byteLength"] = json!(200));
    assert_gltf_error(
        parse(&long_view, &buf),
        &["accessor", "bufferView 1", "reaches past buffer 0"],
    );
    let long_accessor = with(&|d| d["accessors"][0]["count"] = json!(5));
    assert_gltf_error(
        parse(&long_accessor, &buf),
        &["accessor 0", "5 elements", "reach past"],
    );
    // A missing buffer file, and URIs that leave the scene's folder.
    let missing = with(&|d| d["buffers"][0]["uri"] = json!("gone.bin"));
    assert_gltf_error(
        parse(&missing, &buf),
        &["buffer 0", "gone.bin", "no such file"],
    );
    for uri in [
        "../quad.bin",
        "/etc/quad.bin",
        "sub/%2E%2E/%2E%2E/quad.bin",
        "file:///quad.bin",
        "https://x/quad.bin",
    ] {
        let outside = with(&|d| d["buffers"][0]["uri"] = json!(uri));
        assert_gltf_error(parse(&outside, &buf), &["buffer 0", uri]);
    }
    // Points and lines are not surfaces.
    let points = with(&|d| d["meshes"][0]["primitives"][0]["mode"] = json!(0));
    assert_gltf_error(
        parse(&points, &buf),
        &["mesh 0 (`floor`), primitive 0", "Points", "not triangles"],
    );
    let lines = with(&|d| d["meshes"][1]["primitives"][0]["mode"] = json!(1));
    assert_gltf_error(parse(&lines, &buf), &["mesh 1 (`strip`)", "Lines"]);
    // Positions that are not float triples; indices that are floats.
    let ints = with(&|d| d["accessors"][0]["componentType"] = json!(5123));
    assert_gltf_error(parse(&ints, &buf), &["accessor 0", "float VEC3"]);
    let float_idx = with(&|d| d["accessors"][1]["componentType"] = json!(5126));
    assert_gltf_error(parse(&float_idx, &buf), &["accessor 1", "unsigned"]);
    // A node reached twice: a cycle, or a node with two parents.
    let cycle = with(&|d| d["nodes"][1]["children"] = json!([0]));
    assert_gltf_error(parse(&cycle, &buf), &["node 0 (`room`)", "reached twice"]);
    // A required extension fiat does not read.
    let required = with(&|d| {
        d["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
        d["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
    });
    assert_gltf_error(
        parse(&required, &buf),
        &["extensionsRequired", "KHR_draco_mesh_compression"],
    );
    // A reference the document does not hold (the gltf crate's validation names the path).
    let dangling = with(&|d| d["meshes"][0]["primitives"][0]["indices"] = json!(7));
    assert_gltf_error(parse(&dangling, &buf), &["document", "indices"]);
    // A POSITION accessor the document does not hold (the gltf crate's own check of it
    // would index past its accessors).
    let no_positions =
        with(&|d| d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(9));
    assert_gltf_error(
        parse(&no_positions, &buf),
        &["mesh 0 (`floor`), primitive 0", "POSITION is accessor 9"],
    );
    // Not JSON at all, and a GLB cut short.
    assert_gltf_error(
        parse_gltf_with(
            Path::new("x.gltf"),
            b"{ nope",
            LoadOptions::default(),
            |_| Err(String::new()),
        ),
        &["x.gltf", "document"],
    );
    let glb = to_glb(&scenes::by_name("scene2a").unwrap()).unwrap();
    for cut in [3, 12, 20, glb.len() / 2, glb.len() - 1] {
        assert_gltf_error(
            parse_gltf_with(
                Path::new("t.glb"),
                &glb[..cut],
                LoadOptions::default(),
                |_| Err(String::new()),
            ),
            &["t.glb"],
        );
    }
}

#[test]
fn zero_area_triangles_are_refused_or_skipped_with_a_warning() {
    let mut buf = quad_buffer();
    // The first triangle becomes 0 1 1.
    buf[48 + 4..48 + 6].copy_from_slice(&1u16.to_le_bytes());
    assert_gltf_error(
        parse(&quad_document(), &buf),
        &["mesh 0 (`floor`), primitive 0", "triangle 0", "zero area"],
    );
    let bytes = serde_json::to_vec(&quad_document()).unwrap();
    let skip = LoadOptions::default().with_degenerate(Degenerate::Skip);
    let loaded = parse_gltf_with(Path::new("q.gltf"), &bytes, skip, |_| Ok(buf.clone())).unwrap();
    assert_eq!(loaded.scene.triangles.len(), 3);
    assert_eq!(loaded.skipped_triangles(), 1);
    assert!(loaded.warnings.iter().any(
        |w| matches!(w, Warning::SkippedDegenerateGltf { at, .. } if at.contains("triangle 0"))
    ));
}

#[test]
fn buffers_in_data_uris_and_files_load_alike() {
    use base64::Engine as _;
    let buf = quad_buffer();
    let mut doc = quad_document();
    doc["buffers"][0]["uri"] = json!(format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&buf)
    ));
    let from_data = parse(&doc, &[]).unwrap().scene;
    let dir = temp_dir("files");
    std::fs::write(dir.join("quad.bin"), &buf).unwrap();
    std::fs::write(
        dir.join("q.gltf"),
        serde_json::to_vec(&quad_document()).unwrap(),
    )
    .unwrap();
    let from_file = load_gltf(&dir.join("q.gltf")).unwrap();
    assert_eq!(from_data, from_file);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_writer_stores_metallic_roughness_that_other_viewers_read() {
    // What a viewer without fiat's extras sees: the metallic-roughness factors, read back by
    // the mapping, give the material again.
    let scene = scenes::by_name("scene3").unwrap();
    let (mut doc, bin) = document(&scene, Some("s.bin"));
    for m in doc["materials"].as_array_mut().unwrap() {
        m.as_object_mut().unwrap().remove("extras");
    }
    let bytes = serde_json::to_vec(&doc).unwrap();
    let s = parse_gltf_with(Path::new("s.gltf"), &bytes, LoadOptions::default(), |_| {
        Ok(bin.clone())
    })
    .unwrap()
    .scene;
    for (a, b) in scene.materials.iter().zip(&s.materials) {
        // Grey materials map exactly, but for the dielectric floor: glTF has no surface with a
        // specular part below F0 = 0.04.
        let ks = a.ks.max(Vec3::splat(0.04));
        assert!((a.kd - b.kd).abs().max_element() < 1e-4, "{a:?} {b:?}");
        assert!((ks - b.ks).abs().max_element() < 1e-4, "{a:?} {b:?}");
        assert!((a.ns - b.ns).abs() <= 0.01 * a.ns, "{a:?} {b:?}");
        assert!((a.ke - b.ke).abs().max_element() < 1e-6, "{a:?} {b:?}");
    }
}

#[test]
fn a_bake_reads_back_with_the_gltf_crate_and_holds_the_solved_light() {
    use fiat::bake::{bake, diffuse_radiance, read_point, BakeOptions};
    let scene = scenes::by_name("cornell").unwrap();
    let options = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let mut bake_options = BakeOptions::default();
    // Radiance 1/8 is white: the walls' light stays below 1, only the lamp clips.
    bake_options.exposure = 8.0;
    bake_options.shade.gather_rays = 256;
    bake_options.max_edge = Some(0.02);
    let baked = bake(&solver, &scene, &bake_options).unwrap();
    assert!(baked.scene.triangles.len() > 20 * scene.triangles.len());
    let dir = temp_dir("bake");
    let path = dir.join("cornell-baked.glb");
    fiat::core::io::gltf_write::write_gltf_with(&baked.scene, Some(&baked.colors), &path).unwrap();

    // Read back by the gltf crate alone: positions and COLOR_0 of every primitive.
    let doc = gltf::Gltf::open(&path).unwrap();
    let blob = doc.blob.clone().unwrap();
    let mut corners = Vec::new();
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            let r = prim.reader(|_| Some(&blob[..]));
            let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
            let col: Vec<[f32; 3]> = r.read_colors(0).unwrap().into_rgb_f32().collect();
            assert_eq!(pos.len(), col.len());
            corners.extend(
                pos.into_iter()
                    .zip(col)
                    .map(|(p, c)| (Vec3::from(p), Vec3::from(c))),
            );
        }
    }
    assert_eq!(corners.len(), 3 * baked.scene.triangles.len());
    // The file's corners are the bake's, in order.
    for (k, (p, c)) in corners.iter().enumerate() {
        assert_eq!(*p, baked.scene.triangles[k / 3].triangle.v[k % 3]);
        assert_eq!(*c, baked.colors[k]);
    }

    // Between the corners, a viewer interpolates; FIAT's own shading of the centroids of the
    // baked triangles must agree with that within 2% on average over the walls and blocks.
    let view = solver.light_view();
    let parent = |t: &fiat::SceneTriangle| {
        // The original triangle the small one lies in: same material, same plane, holds it.
        let c = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
        scene
            .triangles
            .iter()
            .position(|o| {
                o.material == t.material
                    && (o.triangle.normal() - t.triangle.normal()).length() < 1e-4
                    && o.triangle.normal().dot(c - o.triangle.v[0]).abs() < 1e-5
                    && {
                        let [a, b, d] = o.triangle.v;
                        let n = o.triangle.normal();
                        [(a, b), (b, d), (d, a)]
                            .iter()
                            .all(|(p, q)| (*q - *p).cross(c - *p).dot(n) >= -1e-9)
                    }
            })
            .unwrap()
    };
    let (mut err, mut sum, mut n) = (0.0f64, 0.0f64, 0);
    for (k, t) in baked.scene.triangles.iter().enumerate().step_by(11) {
        let m = &scene.materials[t.material as usize];
        if m.emits() {
            continue;
        }
        let index = parent(t);
        let c = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
        let centroid = {
            let [a, b, d] = scene.triangles[index].triangle.v;
            (a + b + d) / 3.0
        };
        let shaded = diffuse_radiance(
            &solver,
            &view,
            &scene,
            index,
            read_point(c, centroid),
            &bake_options,
        );
        let interpolated =
            (baked.colors[3 * k] + baked.colors[3 * k + 1] + baked.colors[3 * k + 2]) / 3.0;
        err += f64::from((interpolated - shaded).abs().element_sum());
        sum += f64::from(shaded.element_sum());
        n += 1;
    }
    assert!(n > 100 && sum > 0.0);
    let rel = err / sum;
    assert!(
        rel < 0.02,
        "mean relative difference {rel:.4} over {n} points"
    );
    eprintln!("bake: {n} centroids, mean relative difference {rel:.4}");
    std::fs::remove_dir_all(&dir).ok();
}
