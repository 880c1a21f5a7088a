//! Fuzz-style property tests: arbitrary bytes and mutated valid files never make the OBJ, MTL,
//! JSON or glTF readers (or scene validation) panic; they return a scene or an error.
//!
//! CI runs 2000 cases per property; a longer run: `FIAT_FUZZ_CASES=200000 cargo test --release
//! --test fuzz_loaders`.

use fiat::core::io::gltf::parse_gltf_with;
use fiat::core::io::gltf_write::{document, to_glb};
use fiat::core::io::{parse_mtl, parse_obj, parse_scene, LoadOptions};
use fiat::Scene;
use proptest::prelude::*;
use std::path::Path;

fn cases() -> u32 {
    std::env::var("FIAT_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000)
}

const OBJ: &str = include_str!("../scenes/scene2.obj");
const MTL: &str = include_str!("../scenes/scene3.mtl");
const JSON: &str = include_str!("../scenes/scene1.json");

/// Applies byte edits (position, operation, byte) to `text`, keeping the result UTF-8.
fn mutate(text: &str, edits: &[(usize, u8, u8)]) -> String {
    String::from_utf8_lossy(&mutate_bytes(text.as_bytes(), edits)).into_owned()
}

/// Applies byte edits (position, operation, byte) to `bytes`.
fn mutate_bytes(bytes: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut bytes = bytes.to_vec();
    for &(pos, op, b) in edits {
        if bytes.is_empty() {
            bytes.push(b);
            continue;
        }
        let i = pos % bytes.len();
        match op % 4 {
            0 => bytes[i] = b,
            1 => bytes.insert(i, b),
            2 => {
                bytes.remove(i);
            }
            _ => {
                // Duplicate a run: repeated lines, numbers and keywords.
                let end = (i + (b as usize % 16)).min(bytes.len());
                let run: Vec<u8> = bytes[i..end].to_vec();
                bytes.splice(i..i, run);
            }
        }
    }
    bytes
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    prop::collection::vec(
        (
            any::<usize>(),
            any::<u8>(),
            prop::sample::select(b" \n\t/#-.0123456789eEfvK_dsnNaiu+xX\x00\xff".to_vec()),
        ),
        1..12,
    )
}

/// Edits with any byte, for binary files.
fn byte_edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..12)
}

/// A glTF document and its buffer, and the same scene as one GLB, of the built-in Cornell box.
fn gltf_files() -> (String, Vec<u8>, Vec<u8>) {
    let scene = fiat::scenes::by_name("cornell").unwrap();
    let (doc, bin) = document(&scene, Some("f.bin"));
    (doc.to_string(), bin, to_glb(&scene).unwrap())
}

/// The JSON pointers of every number in `v`, in document order.
fn numbers_of(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Number(_) => out.push(at),
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                numbers_of(x, format!("{at}/{i}"), out);
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                numbers_of(
                    x,
                    format!("{at}/{}", k.replace('~', "~0").replace('/', "~1")),
                    out,
                );
            }
        }
        _ => {}
    }
}

/// The glTF document with its `picks`-th numbers (modulo their count) set to the values given:
/// indices out of range, counts and offsets past the buffer, negative and huge numbers.
fn renumber(doc: &serde_json::Value, picks: &[(usize, f64)]) -> Vec<u8> {
    let mut doc = doc.clone();
    let mut slots = Vec::new();
    numbers_of(&doc, String::new(), &mut slots);
    for &(pick, value) in picks {
        if let Some(slot) = doc.pointer_mut(&slots[pick % slots.len()]) {
            *slot = serde_json::json!(value);
        }
    }
    serde_json::to_vec(&doc).unwrap()
}

fn check_gltf(text: &[u8], bin: &[u8]) {
    let loaded = parse_gltf_with(Path::new("f.gltf"), text, LoadOptions::default(), |_| {
        Ok(bin.to_vec())
    });
    check(loaded.map(|l| l.scene));
}

fn check(scene: Result<Scene, fiat::FiatError>) {
    if let Ok(s) = scene {
        let _ = s.validate();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn obj_reader_never_panics_on_mutated_files(e in edits()) {
        let obj = mutate(OBJ, &e);
        check(parse_obj(Path::new("f.obj"), &obj, |_| parse_mtl(Path::new("f.mtl"), MTL)));
    }

    #[test]
    fn mtl_reader_never_panics_on_mutated_files(e in edits()) {
        let mtl = mutate(MTL, &e);
        check(parse_obj(Path::new("f.obj"), OBJ, |_| parse_mtl(Path::new("f.mtl"), &mtl)));
    }

    #[test]
    fn json_reader_never_panics_on_mutated_files(e in edits()) {
        let json = mutate(JSON, &e);
        check(parse_scene(Path::new("f.json"), &json, |_| parse_obj(Path::new("f.obj"), OBJ, |_| parse_mtl(Path::new("f.mtl"), MTL))));
    }

    #[test]
    fn readers_never_panic_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        check(parse_obj(Path::new("f.obj"), &text, |_| parse_mtl(Path::new("f.mtl"), &text)));
        check(parse_scene(Path::new("f.json"), &text, |_| parse_obj(Path::new("f.obj"), &text, |_| parse_mtl(Path::new("f.mtl"), MTL))));
    }

    #[test]
    fn gltf_reader_never_panics_on_mutated_documents_and_buffers(e in edits(), b in byte_edits()) {
        let (text, bin, _) = gltf_files();
        check_gltf(mutate(&text, &e).as_bytes(), &bin);
        check_gltf(text.as_bytes(), &mutate_bytes(&bin, &b));
    }

    #[test]
    fn gltf_reader_never_panics_on_renumbered_documents(
        picks in prop::collection::vec(
            (any::<usize>(), prop::sample::select(vec![-1.0, 0.0, 1.0, 2.0, 3.0, 7.0, 64.0, 0.5, 1e9, 4294967295.0, 1e30])),
            1..4,
        )
    ) {
        let scene = fiat::scenes::by_name("scene1").unwrap();
        let (doc, bin) = document(&scene, Some("f.bin"));
        check_gltf(&renumber(&doc, &picks), &bin);
    }

    #[test]
    fn gltf_reader_never_panics_on_mutated_glb(b in byte_edits()) {
        let (_, _, glb) = gltf_files();
        check_gltf(&mutate_bytes(&glb, &b), &[]);
    }

    #[test]
    fn gltf_reader_never_panics_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        check_gltf(&bytes, &bytes);
        let mut glb = b"glTF\x02\0\0\0".to_vec();
        glb.extend_from_slice(&bytes);
        check_gltf(&glb, &[]);
    }
}
