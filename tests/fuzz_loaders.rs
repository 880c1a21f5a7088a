//! Fuzz-style property tests: arbitrary bytes and mutated valid files never make the OBJ, MTL
//! or JSON readers (or scene validation) panic; they return a scene or an error.
//!
//! CI runs 2000 cases per property; a longer run: `FIAT_FUZZ_CASES=200000 cargo test --release
//! --test fuzz_loaders`.

use fiat::core::io::{parse_mtl, parse_obj, parse_scene};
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
    let mut bytes = text.as_bytes().to_vec();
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
    String::from_utf8_lossy(&bytes).into_owned()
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
}
