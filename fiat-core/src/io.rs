//! Scene files: OBJ geometry, MTL materials and the JSON sidecar (camera, directional lights),
//! in the format of `scenes/` (see `scenes/README.md`).
//!
//! Owns parsing only, into a plain [`Scene`]; validation is [`Scene::validate`]'s. Every error
//! names the file, the line and what was wrong.
//!
//! The OBJ and MTL readers are small and our own: the subset the scenes use (`v`, `f`, `usemtl`,
//! `mtllib`; `newmtl`, `Kd`, `Ks`, `Ns`, `Ke`) and line-precise errors, which the OBJ crates we
//! looked at do not report. Other statements (`vn`, `vt`, `o`, `g`, `s`, `Ka`, `d`, `illum`, ...)
//! are ignored.
//!
//! # Errors and warnings
//! Nothing in a scene is changed silently: every problem below is an error
//! ([`FiatError`]); there are no warnings yet.
//! - reading: a missing or unreadable file (`Io`, with the path);
//! - OBJ/MTL syntax (`Parse`, with `file:line`): a number that does not parse or is not finite, a
//!   `v`/`Kd`/`Ks`/`Ke` with too few numbers, a face with fewer than 3 vertices, a face index that
//!   is 0, out of range or not an integer, a face before any `usemtl`, an unknown `usemtl`, a
//!   material defined twice, a material value before any `newmtl`;
//! - JSON (`Parse`, with the line from serde_json): malformed JSON, a wrong type, an unknown
//!   field, a triangle count that disagrees with the mesh, a non-finite light;
//! - scene rules ([`Scene::validate`], with the triangle, material or camera field):
//!   a non-finite or zero-area triangle, an unknown material index, Kd + Ks > 1, a negative or
//!   non-finite albedo or emission, Ns <= 0, a degenerate camera (up parallel to the view, zero
//!   field of view, empty image), an empty scene, a scene with no light.

use crate::camera::Camera;
use crate::error::{FiatError, Result};
use crate::scene::{DirectionalLight, Material, Scene};
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| FiatError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

fn parse_err(path: &Path, line: usize, message: impl Into<String>) -> FiatError {
    FiatError::Parse {
        path: path.display().to_string(),
        line,
        message: message.into(),
    }
}

/// The non-empty statements of an OBJ or MTL text: line number (from 1) and words, comments
/// removed.
fn statements(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, raw)| {
        let words: Vec<&str> = raw
            .split('#')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect();
        (!words.is_empty()).then_some((i + 1, words))
    })
}

/// Parses `n` finite numbers from `words`.
fn numbers<const N: usize>(
    path: &Path,
    line: usize,
    what: &str,
    words: &[&str],
) -> Result<[f32; N]> {
    if words.len() < N {
        return Err(parse_err(
            path,
            line,
            format!("`{what}` needs {N} numbers, found {}", words.len()),
        ));
    }
    let mut out = [0.0f32; N];
    for (o, w) in out.iter_mut().zip(words) {
        let v: f32 = w
            .parse()
            .map_err(|_| parse_err(path, line, format!("`{what}`: `{w}` is not a number")))?;
        if !v.is_finite() {
            return Err(parse_err(
                path,
                line,
                format!("`{what}`: `{w}` is not finite"),
            ));
        }
        *o = v;
    }
    Ok(out)
}

/// Reads an MTL file: materials in the order they are defined.
pub fn load_mtl(path: &Path) -> Result<Vec<Material>> {
    parse_mtl(path, &read(path)?)
}

/// Parses MTL text (`path` is only for messages).
pub fn parse_mtl(path: &Path, text: &str) -> Result<Vec<Material>> {
    let mut out: Vec<Material> = Vec::new();
    for (line, words) in statements(text) {
        let (key, rest) = (words[0], &words[1..]);
        if key == "newmtl" {
            let name = rest.join(" ");
            if name.is_empty() {
                return Err(parse_err(path, line, "`newmtl` without a name"));
            }
            if out.iter().any(|m| m.name == name) {
                return Err(parse_err(
                    path,
                    line,
                    format!("material `{name}` defined twice"),
                ));
            }
            out.push(Material::diffuse(&name, Vec3::ZERO));
            continue;
        }
        let known = matches!(key, "Kd" | "Ks" | "Ke" | "Ns");
        if !known {
            continue;
        }
        let Some(m) = out.last_mut() else {
            return Err(parse_err(
                path,
                line,
                format!("`{key}` before any `newmtl`"),
            ));
        };
        match key {
            "Kd" => m.kd = Vec3::from(numbers::<3>(path, line, key, rest)?),
            "Ks" => m.ks = Vec3::from(numbers::<3>(path, line, key, rest)?),
            "Ke" => m.ke = Vec3::from(numbers::<3>(path, line, key, rest)?),
            _ => m.ns = numbers::<1>(path, line, key, rest)?[0],
        }
    }
    Ok(out)
}

/// Reads an OBJ file and the MTL files it names (relative to it). Polygons are split into
/// triangle fans.
pub fn load_obj(path: &Path) -> Result<Scene> {
    let text = read(path)?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    parse_obj(path, &text, |name| load_mtl(&dir.join(name)))
}

/// Parses OBJ text; `mtllib` names are resolved by `load_mtl`.
pub fn parse_obj(
    path: &Path,
    text: &str,
    mut load_mtl: impl FnMut(&str) -> Result<Vec<Material>>,
) -> Result<Scene> {
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut scene = Scene::new(&name);
    let mut vertices: Vec<Vec3> = Vec::new();
    let mut current: Option<u32> = None;
    for (line, words) in statements(text) {
        let (key, rest) = (words[0], &words[1..]);
        match key {
            "v" => vertices.push(Vec3::from(numbers::<3>(path, line, "v", rest)?)),
            "mtllib" => {
                for lib in rest {
                    for m in load_mtl(lib)? {
                        if scene.materials.iter().any(|x| x.name == m.name) {
                            return Err(parse_err(
                                path,
                                line,
                                format!("material `{}` defined twice", m.name),
                            ));
                        }
                        scene.materials.push(m);
                    }
                }
            }
            "usemtl" => {
                let wanted = rest.join(" ");
                let idx = scene
                    .materials
                    .iter()
                    .position(|m| m.name == wanted)
                    .ok_or_else(|| {
                        parse_err(
                            path,
                            line,
                            format!("unknown material `{wanted}` (not in any mtllib read so far)"),
                        )
                    })?;
                current = Some(idx as u32);
            }
            "f" => {
                if rest.len() < 3 {
                    return Err(parse_err(
                        path,
                        line,
                        format!("a face needs at least 3 vertices, found {}", rest.len()),
                    ));
                }
                let material =
                    current.ok_or_else(|| parse_err(path, line, "face before any `usemtl`"))?;
                let mut idx = Vec::with_capacity(rest.len());
                for w in rest {
                    let first = w.split('/').next().unwrap_or("");
                    let k: i64 = first.parse().map_err(|_| {
                        parse_err(path, line, format!("face index `{w}` is not an integer"))
                    })?;
                    let n = vertices.len() as i64;
                    let resolved = if k > 0 { k - 1 } else { n + k };
                    if k == 0 || resolved < 0 || resolved >= n {
                        return Err(parse_err(
                            path,
                            line,
                            format!("face index {k} out of range (1..={n} vertices so far)"),
                        ));
                    }
                    idx.push(resolved as usize);
                }
                for j in 1..idx.len() - 1 {
                    scene.add_triangle(
                        vertices[idx[0]],
                        vertices[idx[j]],
                        vertices[idx[j + 1]],
                        material,
                    );
                }
            }
            _ => {}
        }
    }
    Ok(scene)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonCamera {
    position: [f32; 3],
    target: [f32; 3],
    up: [f32; 3],
    vfov_deg: f32,
    width: u32,
    height: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonLight {
    direction: [f32; 3],
    irradiance: [f32; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonScene {
    name: String,
    #[serde(default)]
    description: String,
    mesh: PathBuf,
    #[serde(default)]
    triangles: Option<usize>,
    camera: Option<JsonCamera>,
    #[serde(default)]
    directional_lights: Vec<JsonLight>,
}

/// Reads a scene: the JSON sidecar and the OBJ (and MTL) it names, relative to it. The scene
/// is not validated here; the solver does that (and [`Scene::validate`] can be called early).
pub fn load_scene(json: &Path) -> Result<Scene> {
    let text = read(json)?;
    parse_scene(json, &text, load_obj)
}

/// Parses a JSON sidecar's text (`json` names it in messages, and the mesh path is relative
/// to it); `load_obj` reads the mesh it names.
pub fn parse_scene(
    json: &Path,
    text: &str,
    load_obj: impl FnOnce(&Path) -> Result<Scene>,
) -> Result<Scene> {
    let desc: JsonScene =
        serde_json::from_str(text).map_err(|e| parse_err(json, e.line(), e.to_string()))?;
    let mesh = json
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
        .join(&desc.mesh);
    let mut scene = load_obj(&mesh)?;
    let _ = desc.description;
    if let Some(n) = desc.triangles {
        if n != scene.triangles.len() {
            return Err(parse_err(
                json,
                0,
                format!(
                    "says {n} triangles, {} has {}",
                    mesh.display(),
                    scene.triangles.len()
                ),
            ));
        }
    }
    scene.name = desc.name;
    scene.camera = desc.camera.map(|c| Camera {
        position: c.position.into(),
        target: c.target.into(),
        up: c.up.into(),
        vfov_deg: c.vfov_deg,
        width: c.width,
        height: c.height,
    });
    for l in desc.directional_lights {
        let (d, e) = (Vec3::from(l.direction), Vec3::from(l.irradiance));
        if !d.is_finite() || !e.is_finite() {
            return Err(parse_err(
                json,
                0,
                "a directional light has a non-finite number",
            ));
        }
        scene.directional_lights.push(DirectionalLight {
            direction: d.normalize_or_zero(),
            irradiance: e,
        });
    }
    Ok(scene)
}

/// The built-in scene `name`, or the scene file `name` if it ends in `.json`.
pub fn scene_by_name_or_file(name: &str) -> Result<Scene> {
    if name.ends_with(".json") {
        return load_scene(Path::new(name));
    }
    crate::scenes::by_name(name).ok_or_else(|| FiatError::Parse {
        path: name.to_owned(),
        line: 0,
        message: format!(
            "not a built-in scene ({:?}) nor a .json scene file",
            crate::scenes::NAMES
        ),
    })
}
