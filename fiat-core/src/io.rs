//! Scene files: OBJ geometry, MTL materials and the JSON sidecar (camera, directional lights),
//! in the format of `scenes/` (see `scenes/README.md`); glTF 2.0 in [`gltf`] and
//! [`gltf_write`], with the material mapping in [`pbr`].
//!
//! Owns parsing only, into a plain [`Scene`]; validation is [`Scene::validate`]'s. Every error
//! names the file, the line and what was wrong.
//!
//! The OBJ and MTL readers are small and our own: the subset the scenes use (`v`, `vn`, `f`,
//! `usemtl`, `mtllib`; `newmtl`, `Kd`, `Ks`, `Ns`, `Ke`) and line-precise errors, which the OBJ
//! crates we looked at do not report. A face whose corners name normals (`v//vn`, `v/vt/vn`)
//! gives its triangles those vertex normals for shading ([`crate::normals`]). Other statements
//! (`vt`, `o`, `g`, `s`, `Ka`, `d`, `illum`, ...) are ignored.
//!
//! # Errors and warnings
//! Nothing in a scene is changed silently. Every problem below is an error ([`FiatError`]),
//! with one exception a caller chooses: with [`Degenerate::Skip`] in [`LoadOptions`], a
//! zero-area triangle is left out and reported as a [`Warning`] (file and line) in [`Loaded`].
//! - reading: a missing or unreadable file (`Io`, with the path);
//! - OBJ/MTL syntax (`Parse`, with `file:line`): a number that does not parse or is not finite, a
//!   `v`/`vn`/`Kd`/`Ks`/`Ke` with too few numbers, a face with fewer than 3 vertices, a face
//!   index (vertex or normal) that is 0, out of range or not an integer, a face that names
//!   normals for some corners and not others, a zero normal, a face before any `usemtl`, an unknown `usemtl`, a
//!   material defined twice, a material value before any `newmtl`, a zero-area triangle (unless
//!   skipped, above);
//! - JSON (`Parse`, with the line from serde_json): malformed JSON, a wrong type, an unknown
//!   field, a triangle count that disagrees with the mesh (skipped triangles count: the number
//!   is the mesh's), a non-finite light;
//! - scene rules ([`Scene::validate`], with the triangle, material or camera field):
//!   a non-finite or zero-area triangle, an unknown material index, Kd + Ks > 1, a negative or
//!   non-finite albedo or emission, Ns <= 0, a degenerate camera (up parallel to the view, zero
//!   field of view, empty image), an empty scene, a scene with no light.

pub mod gltf;
pub mod gltf_write;
pub mod pbr;

use crate::camera::Camera;
use crate::error::{FiatError, Result};
use crate::geometry::Triangle;
use crate::scene::{DirectionalLight, Material, Scene};
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| FiatError::io(path, "", e))
}

fn parse_err(path: &Path, line: usize, message: impl Into<String>) -> FiatError {
    FiatError::Parse {
        path: path.display().to_string(),
        line,
        message: message.into(),
    }
}

/// What a loader does with a zero-area triangle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Degenerate {
    /// An error naming the file and line (the default).
    #[default]
    Reject,
    /// Leave it out and report a [`Warning::SkippedDegenerate`].
    Skip,
}

/// How scene files are read. `#[non_exhaustive]`: build it from [`LoadOptions::default`] and
/// its `with_*` setters.
///
/// ```
/// use fiat_core::io::{Degenerate, LoadOptions};
/// let options = LoadOptions::default().with_degenerate(Degenerate::Skip);
/// assert_eq!(options.degenerate, Degenerate::Skip);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct LoadOptions {
    /// Zero-area triangles: an error, or skipped with a warning.
    pub degenerate: Degenerate,
}

with_setters!(LoadOptions {
    with_degenerate => degenerate: Degenerate,
});

/// Something a loader did to a scene that its user must hear about.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Warning {
    /// A zero-area triangle was left out.
    SkippedDegenerate {
        /// The OBJ file.
        path: String,
        /// The line of its face (a polygon's fan may skip several triangles on one line).
        line: usize,
    },
    /// A zero-area triangle of a glTF mesh was left out.
    SkippedDegenerateGltf {
        /// The glTF file.
        path: String,
        /// The mesh, primitive and triangle.
        at: String,
    },
    /// A part of a glTF file that FIAT cannot represent was left out or read in part
    /// ([`gltf`]'s module docs list them).
    Gltf {
        /// The glTF file.
        path: String,
        /// The node, mesh, light or material, by index and name.
        at: String,
        /// What was not read, and what FIAT does instead.
        message: String,
    },
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Warning::SkippedDegenerate { path, line } => {
                write!(f, "{path}:{line}: skipped a zero-area triangle")
            }
            Warning::SkippedDegenerateGltf { path, at } => {
                write!(f, "{path}: {at}: skipped a zero-area triangle")
            }
            Warning::Gltf { path, at, message } => write!(f, "{path}: {at}: {message}"),
        }
    }
}

/// A scene as read, with what the loader reports about it.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The scene (not yet validated).
    pub scene: Scene,
    /// Every change made to the file's content, in file order.
    pub warnings: Vec<Warning>,
}

impl Loaded {
    /// Triangles the loader left out.
    #[must_use]
    pub fn skipped_triangles(&self) -> usize {
        self.warnings
            .iter()
            .filter(|w| {
                matches!(
                    w,
                    Warning::SkippedDegenerate { .. } | Warning::SkippedDegenerateGltf { .. }
                )
            })
            .count()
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
/// triangle fans. A zero-area triangle is an error.
pub fn load_obj(path: &Path) -> Result<Scene> {
    load_obj_with(path, LoadOptions::default()).map(|l| l.scene)
}

/// [`load_obj`] with [`LoadOptions`].
pub fn load_obj_with(path: &Path, options: LoadOptions) -> Result<Loaded> {
    let text = read(path)?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    parse_obj_with(path, &text, options, |name| load_mtl(&dir.join(name)))
}

/// Parses OBJ text; `mtllib` names are resolved by `load_mtl`. A zero-area triangle is an
/// error.
pub fn parse_obj(
    path: &Path,
    text: &str,
    load_mtl: impl FnMut(&str) -> Result<Vec<Material>>,
) -> Result<Scene> {
    parse_obj_with(path, text, LoadOptions::default(), load_mtl).map(|l| l.scene)
}

/// [`parse_obj`] with [`LoadOptions`].
pub fn parse_obj_with(
    path: &Path,
    text: &str,
    options: LoadOptions,
    mut load_mtl: impl FnMut(&str) -> Result<Vec<Material>>,
) -> Result<Loaded> {
    let mut warnings = Vec::new();
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut scene = Scene::new(&name);
    let mut vertices: Vec<Vec3> = Vec::new();
    let mut normals: Vec<Vec3> = Vec::new();
    let mut current: Option<u32> = None;
    for (line, words) in statements(text) {
        let (key, rest) = (words[0], &words[1..]);
        match key {
            "v" => vertices.push(Vec3::from(numbers::<3>(path, line, "v", rest)?)),
            "vn" => {
                let n = Vec3::from(numbers::<3>(path, line, "vn", rest)?);
                if n.length() < 1e-12 {
                    return Err(parse_err(path, line, "`vn` is the zero vector"));
                }
                normals.push(n.normalize());
            }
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
                let mut nidx = Vec::with_capacity(rest.len());
                // A face index: 1-based, or negative from the end of the `count` so far.
                let resolve = |w: &str, part: &str, count: usize, what: &str| {
                    let k: i64 = part.parse().map_err(|_| {
                        parse_err(path, line, format!("face index `{w}` is not an integer"))
                    })?;
                    let n = count as i64;
                    let resolved = if k > 0 { k - 1 } else { n + k };
                    if k == 0 || resolved < 0 || resolved >= n {
                        return Err(parse_err(
                            path,
                            line,
                            format!("face {what} index {k} out of range (1..={n} so far)"),
                        ));
                    }
                    Ok(resolved as usize)
                };
                for w in rest {
                    let mut parts = w.split('/');
                    let first = parts.next().unwrap_or("");
                    idx.push(resolve(w, first, vertices.len(), "vertex")?);
                    match parts.nth(1).filter(|n| !n.is_empty()) {
                        Some(n) => nidx.push(resolve(w, n, normals.len(), "normal")?),
                        None if !nidx.is_empty() => {
                            return Err(parse_err(
                                path,
                                line,
                                format!("corner `{w}` names no normal, the face's first did"),
                            ))
                        }
                        None => {}
                    }
                }
                if !nidx.is_empty() && nidx.len() != idx.len() {
                    return Err(parse_err(
                        path,
                        line,
                        "a face names normals for some corners and not for others",
                    ));
                }
                for j in 1..idx.len() - 1 {
                    let (a, b, c) = (vertices[idx[0]], vertices[idx[j]], vertices[idx[j + 1]]);
                    if Triangle::new(a, b, c).is_degenerate() {
                        match options.degenerate {
                            Degenerate::Reject => {
                                return Err(parse_err(
                                    path,
                                    line,
                                    format!("zero-area triangle ({a}, {b}, {c})"),
                                ))
                            }
                            Degenerate::Skip => {
                                warnings.push(Warning::SkippedDegenerate {
                                    path: path.display().to_string(),
                                    line,
                                });
                                continue;
                            }
                        }
                    }
                    scene.add_triangle(a, b, c, material);
                    if !nidx.is_empty() {
                        let n = [normals[nidx[0]], normals[nidx[j]], normals[nidx[j + 1]]];
                        if let Some(t) = scene.triangles.last_mut() {
                            t.normals = Some(n);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(Loaded { scene, warnings })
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
    /// Smooth vertex normals for the triangles the mesh gives none, by this crease angle
    /// ([`Scene::smooth_normals`]).
    #[serde(default)]
    smooth_normals_deg: Option<f32>,
}

/// Reads a scene: the JSON sidecar and the OBJ (and MTL) it names, relative to it. The scene
/// is not validated here; the solver does that (and [`Scene::validate`] can be called early).
pub fn load_scene(json: &Path) -> Result<Scene> {
    load_scene_with(json, LoadOptions::default()).map(|l| l.scene)
}

/// [`load_scene`] with [`LoadOptions`].
pub fn load_scene_with(json: &Path, options: LoadOptions) -> Result<Loaded> {
    let text = read(json)?;
    parse_scene_with(json, &text, |p| load_obj_with(p, options))
}

/// Parses a JSON sidecar's text (`json` names it in messages, and the mesh path is relative
/// to it); `load_obj` reads the mesh it names.
pub fn parse_scene(
    json: &Path,
    text: &str,
    load_obj: impl FnOnce(&Path) -> Result<Scene>,
) -> Result<Scene> {
    parse_scene_with(json, text, |p| {
        load_obj(p).map(|scene| Loaded {
            scene,
            warnings: Vec::new(),
        })
    })
    .map(|l| l.scene)
}

/// [`parse_scene`] with a mesh reader that reports warnings.
pub fn parse_scene_with(
    json: &Path,
    text: &str,
    load_obj: impl FnOnce(&Path) -> Result<Loaded>,
) -> Result<Loaded> {
    let desc: JsonScene =
        serde_json::from_str(text).map_err(|e| parse_err(json, e.line(), e.to_string()))?;
    let mesh = json
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
        .join(&desc.mesh);
    let mut loaded = load_obj(&mesh)?;
    let _ = desc.description;
    if let Some(n) = desc.triangles {
        let in_mesh = loaded.scene.triangles.len() + loaded.skipped_triangles();
        if n != in_mesh {
            return Err(parse_err(
                json,
                0,
                format!("says {n} triangles, {} has {in_mesh}", mesh.display()),
            ));
        }
    }
    let scene = &mut loaded.scene;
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
    if let Some(deg) = desc.smooth_normals_deg {
        if !(deg > 0.0 && deg < 180.0) {
            return Err(parse_err(
                json,
                0,
                format!("`smooth_normals_deg` = {deg} is outside (0, 180) degrees"),
            ));
        }
        scene.smooth_normals(deg);
    }
    Ok(loaded)
}

impl Scene {
    /// Reads the scene file `path`, by its extension: `.json` (a JSON sidecar and the OBJ and
    /// MTL it names, [`load_scene`]), `.gltf` or `.glb` (glTF 2.0, [`gltf::load_gltf`]) or
    /// `.obj` (a bare mesh, [`load_obj`]). What a file holds that FIAT cannot represent is
    /// dropped with a warning: [`Scene::load_with`] returns the warnings.
    ///
    /// ```
    /// let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenes/scene2a.json");
    /// let scene = fiat_core::Scene::load(file)?;
    /// assert_eq!(scene.name, "scene2a");
    /// assert!(fiat_core::Scene::load("room.fbx").is_err()); // not a format FIAT reads
    /// # Ok::<(), fiat_core::FiatError>(())
    /// ```
    pub fn load(path: impl AsRef<Path>) -> Result<Scene> {
        Self::load_with(path, LoadOptions::default()).map(|l| l.scene)
    }

    /// [`Scene::load`] with [`LoadOptions`], returning the loader's warnings with the scene.
    pub fn load_with(path: impl AsRef<Path>, options: LoadOptions) -> Result<Loaded> {
        let path = path.as_ref();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("json") => load_scene_with(path, options),
            Some("gltf" | "glb") => gltf::load_gltf_with(path, options),
            Some("obj") => load_obj_with(path, options),
            _ => Err(FiatError::UnknownFormat {
                path: path.display().to_string(),
            }),
        }
    }
}

/// The built-in scene `name`, or the scene file `name` if it ends in `.json` (a JSON sidecar
/// and its OBJ), `.gltf` or `.glb` ([`Scene::load`]).
pub fn scene_by_name_or_file(name: &str) -> Result<Scene> {
    scene_by_name_or_file_with(name, LoadOptions::default()).map(|l| l.scene)
}

/// [`scene_by_name_or_file`] with [`LoadOptions`] (built-in scenes have no warnings).
pub fn scene_by_name_or_file_with(name: &str, options: LoadOptions) -> Result<Loaded> {
    if [".json", ".gltf", ".glb"].iter().any(|e| name.ends_with(e)) {
        return Scene::load_with(name, options);
    }
    let scene = crate::scenes::by_name(name).ok_or_else(|| FiatError::UnknownScene {
        name: name.to_owned(),
        known: crate::scenes::NAMES
            .iter()
            .chain(&crate::scenes::EXTRA_NAMES)
            .chain(&crate::scenes::LARGE_NAMES)
            .copied()
            .collect(),
    })?;
    Ok(Loaded {
        scene,
        warnings: Vec::new(),
    })
}
