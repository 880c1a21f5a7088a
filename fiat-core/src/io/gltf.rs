//! glTF 2.0 scenes, `.gltf` with its buffers and `.glb`, read into a plain [`Scene`].
//!
//! Owns the reading of a glTF document: its buffers, the node hierarchy's transforms, meshes,
//! materials, the first perspective camera and `KHR_lights_punctual` directional lights. The
//! JSON and the GLB container are parsed and validated by the `gltf` crate; accessors are read
//! here, every offset checked against its buffer, so a bad file is an error and never a panic.
//! Materials map to FIAT's by [`super::pbr`]. Validation of the result is [`Scene::validate`]'s.
//!
//! # What is read, and how
//! - **Meshes**: every primitive of mode triangles, triangle strip or triangle fan, with or
//!   without indices, placed by its node's world transform (a mirroring transform keeps the
//!   triangles' front side). A mesh used by several nodes is placed once per node. A
//!   primitive's `NORMAL` attribute gives its triangles vertex normals for shading
//!   ([`crate::normals`]), placed by the inverse transpose of the node's transform.
//! - **Materials**: the metallic-roughness factors, mapped by [`super::pbr::MetallicRoughness`];
//!   `emissiveFactor` times `KHR_materials_emissive_strength` is the emitted radiance `Ke`. A
//!   material written by fiat's own writer carries its exact Kd, Ks, Ns and Ke under
//!   `extras.fiat`, which the reader prefers. A primitive without a material gets a grey
//!   diffuse one (Kd 0.8) and a warning: glTF's default material is a white metal that reflects
//!   all the light it gets, which no real room does.
//! - **Lights**: `KHR_lights_punctual` directional lights, `color` times `intensity` (lux) as the
//!   irradiance in W/m^2, travelling along the node's -z axis.
//! - **Camera**: the first perspective camera met in the node hierarchy, looking down its node's
//!   -z axis with +y up; `yfov` is the vertical field of view, and the image is
//!   [`DEFAULT_IMAGE_HEIGHT`] pixels high and as wide as `aspectRatio` makes it (square without
//!   one). A scene without one gets [`Scene::default_view`].
//! - **Scene**: the document's default scene, or its first, or (with none) every root node.
//!
//! # Warnings and errors
//! What FIAT cannot represent is never dropped in silence. A [`Warning`] names the node, mesh or
//! material for: point and spot lights (their light is not in the solve), textures (the factors
//! are used), transmission, alpha blending and masking (the surface is opaque), unknown material
//! extensions, skins and morph targets (the mesh is read as it rests), orthographic and further
//! cameras, and a double-sided emitter (it emits on its front side only). An error
//! ([`FiatError::Gltf`]) names the accessor, buffer or node for: a file that is not glTF or a
//! truncated GLB, a required extension fiat does not read, a missing buffer or one outside the
//! scene's folder, an accessor that reaches past its buffer, positions that are not float
//! triples or not finite, normals that are not float triples, zero, not finite or not one per
//! position, indices out of range, points and lines, a node hierarchy that is not a
//! tree, and a zero-area triangle (unless [`Degenerate::Skip`], which warns instead).

use super::pbr::{MetallicRoughness, Phong};
use super::{Degenerate, LoadOptions, Loaded, Warning};
use crate::camera::{Camera, MAX_IMAGE_SIDE};
use crate::error::{FiatError, Result};
use crate::geometry::Triangle;
use crate::scene::{DirectionalLight, Material, Scene};
use base64::Engine as _;
use glam::{Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use std::path::{Component, Path, PathBuf};

/// Image height of a glTF camera (glTF gives only its aspect ratio).
pub use crate::camera::DEFAULT_IMAGE_HEIGHT;

/// Diffuse albedo of the material given to primitives that have none.
pub const DEFAULT_ALBEDO: f32 = 0.8;

/// Extensions fiat reads; a file that requires any other is refused.
pub const SUPPORTED_EXTENSIONS: [&str; 2] =
    ["KHR_lights_punctual", "KHR_materials_emissive_strength"];

/// The exact FIAT material a writer stored under `extras.fiat`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FiatMaterialExtras {
    kd: [f32; 3],
    ks: [f32; 3],
    ns: f32,
    ke: [f32; 3],
}

/// The exact image size a writer stored under a camera's `extras.fiat`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FiatCameraExtras {
    width: u32,
    height: u32,
}

/// `extras.fiat` of an object, if it has one: `Ok(None)` without, an error if malformed.
fn fiat_extras<T: serde::de::DeserializeOwned>(
    extras: &gltf::json::Extras,
) -> std::result::Result<Option<T>, String> {
    #[derive(serde::Deserialize)]
    struct Outer<T> {
        fiat: Option<T>,
    }
    let Some(raw) = extras else { return Ok(None) };
    match serde_json::from_str::<Outer<T>>(raw.get()) {
        Ok(o) => Ok(o.fiat),
        // extras that are not an object, or hold no `fiat` key, are someone else's.
        Err(_) if !raw.get().contains("\"fiat\"") => Ok(None),
        Err(e) => Err(format!("extras.fiat: {e}")),
    }
}

/// Reads a `.gltf` (with the buffers it names, relative to it) or a `.glb` file.
pub fn load_gltf(path: &Path) -> Result<Scene> {
    load_gltf_with(path, LoadOptions::default()).map(|l| l.scene)
}

/// [`load_gltf`] with [`LoadOptions`].
pub fn load_gltf_with(path: &Path, options: LoadOptions) -> Result<Loaded> {
    let bytes = std::fs::read(path).map_err(|e| FiatError::io(path, "", e))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    parse_gltf_with(path, &bytes, options, |rel| {
        let file = dir.join(rel);
        std::fs::read(&file).map_err(|e| e.to_string())
    })
}

/// Parses the bytes of a `.gltf` or `.glb` (`path` names it in messages). `load_buffer` reads an
/// external buffer given its path relative to the document's folder (already checked to stay in
/// it), and says why it could not.
pub fn parse_gltf_with(
    path: &Path,
    bytes: &[u8],
    options: LoadOptions,
    mut load_buffer: impl FnMut(&Path) -> std::result::Result<Vec<u8>, String>,
) -> Result<Loaded> {
    let file = path.display().to_string();
    let err = |at: &str, message: String| FiatError::Gltf {
        path: file.clone(),
        at: at.to_owned(),
        message,
    };
    let unchecked = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| {
        let at = if bytes.starts_with(b"glTF") {
            "GLB container"
        } else {
            "document"
        };
        err(at, e.to_string())
    })?;
    let gltf::Gltf { document, blob } = unchecked;
    let json = document.into_json();
    // The gltf crate's validation indexes the accessors by a primitive's POSITION before it
    // checks that index (gltf-json 1.4.1, mesh.rs): check it first, so that it cannot panic.
    for (m, mesh) in json.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let pos = prim.attributes.get(&gltf::json::validation::Checked::Valid(
                gltf::Semantic::Positions,
            ));
            if let Some(i) = pos.filter(|i| i.value() >= json.accessors.len()) {
                return Err(err(
                    &format!("{}, primitive {p}", named("mesh", m, mesh.name.as_deref())),
                    format!(
                        "POSITION is accessor {}, and there are {} accessors",
                        i.value(),
                        json.accessors.len()
                    ),
                ));
            }
        }
    }
    let document = gltf::Document::from_json(json).map_err(|e| err("document", e.to_string()))?;
    let doc = gltf::Gltf { document, blob };
    for ext in doc.extensions_required() {
        if !SUPPORTED_EXTENSIONS.contains(&ext) {
            return Err(err(
                "extensionsRequired",
                format!(
                    "requires `{ext}`, which fiat does not read (it reads {})",
                    SUPPORTED_EXTENSIONS.join(", ")
                ),
            ));
        }
    }
    let mut buffers = Vec::new();
    for buffer in doc.buffers() {
        let at = format!("buffer {}", buffer.index());
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => doc.blob.clone().ok_or_else(|| {
                err(
                    &at,
                    "refers to the GLB binary chunk, and the file has none".into(),
                )
            })?,
            gltf::buffer::Source::Uri(uri) => {
                read_uri(uri, &mut load_buffer).map_err(|m| err(&at, format!("`{uri}`: {m}")))?
            }
        };
        if data.len() < buffer.length() {
            return Err(err(
                &at,
                format!(
                    "holds {} bytes, its byteLength says {}",
                    data.len(),
                    buffer.length()
                ),
            ));
        }
        buffers.push(data);
    }
    let mut reader = Reader {
        file: &file,
        buffers: &buffers,
        options,
        warnings: Vec::new(),
    };
    let name = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .and_then(|s| s.name().map(str::to_owned))
        .or_else(|| path.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .unwrap_or_default();
    let mut scene = Scene::new(&name);
    for material in doc.materials() {
        let m = reader.material(&material)?;
        scene.add_material(m);
    }
    let mut default_material = None;
    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(s) => s.nodes().collect(),
        None => {
            let mut child = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    child[c.index()] = true;
                }
            }
            doc.nodes().filter(|n| !child[n.index()]).collect()
        }
    };
    let mut seen = vec![false; doc.nodes().len()];
    let mut stack: Vec<(gltf::Node, Mat4)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, Mat4::IDENTITY))
        .collect();
    while let Some((node, parent)) = stack.pop() {
        let at = named("node", node.index(), node.name());
        if std::mem::replace(&mut seen[node.index()], true) {
            return Err(err(
                &at,
                "is reached twice: the node hierarchy must be a tree (glTF 2.0, section 3.5.1)"
                    .into(),
            ));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if !world.is_finite() {
            return Err(err(&at, "its world transform is not finite".into()));
        }
        if let Some(mesh) = node.mesh() {
            reader.mesh(&mut scene, &mesh, world, &at, &mut default_material)?;
            if node.skin().is_some() || node.weights().is_some() || mesh.weights().is_some() {
                reader.warn(
                    &at,
                    "skin and morph targets are ignored: the mesh is read at rest",
                );
            }
        }
        if let Some(camera) = node.camera() {
            reader.camera(&mut scene, &camera, world, &at);
        }
        if let Some(light) = node.light() {
            reader.light(&mut scene, &light, world, &at);
        }
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, world));
        }
    }
    if scene.camera.is_none() && !scene.triangles.is_empty() {
        scene.camera = Some(scene.default_view());
    }
    Ok(Loaded {
        scene,
        warnings: reader.warnings,
    })
}

/// `kind index` and the name in backquotes when there is one: `mesh 2 (`Chair`)`.
fn named(kind: &str, index: usize, name: Option<&str>) -> String {
    match name {
        Some(n) => format!("{kind} {index} (`{n}`)"),
        None => format!("{kind} {index}"),
    }
}

/// The bytes a buffer URI names: a base64 `data:` URI, or a relative path inside the
/// document's folder.
fn read_uri(
    uri: &str,
    load: &mut impl FnMut(&Path) -> std::result::Result<Vec<u8>, String>,
) -> std::result::Result<Vec<u8>, String> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) = rest
            .split_once(";base64,")
            .ok_or("a data URI that is not base64")?;
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .map_err(|e| format!("bad base64: {e}"));
    }
    let scheme = uri
        .split_once(':')
        .is_some_and(|(s, _)| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric()));
    if scheme {
        return Err("only relative file paths and data: URIs are read".into());
    }
    let rel = PathBuf::from(percent_decode(uri)?);
    if rel
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err("points outside the scene's folder".into());
    }
    load(&rel)
}

/// Decodes `%XX` escapes of a URI path.
fn percent_decode(uri: &str) -> std::result::Result<String, String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = uri
                .get(i + 1..i + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad escape at byte {i}"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| "escapes that are not UTF-8".into())
}

/// The state of one read: the file's name, its buffers and the warnings so far.
struct Reader<'a> {
    file: &'a str,
    buffers: &'a [Vec<u8>],
    options: LoadOptions,
    warnings: Vec<Warning>,
}

impl Reader<'_> {
    fn err(&self, at: &str, message: String) -> FiatError {
        FiatError::Gltf {
            path: self.file.to_owned(),
            at: at.to_owned(),
            message,
        }
    }

    fn warn(&mut self, at: &str, message: &str) {
        self.warnings.push(Warning::Gltf {
            path: self.file.to_owned(),
            at: at.to_owned(),
            message: message.to_owned(),
        });
    }

    /// The FIAT material of a glTF material, with a warning for each part it cannot hold.
    fn material(&mut self, m: &gltf::Material) -> Result<Material> {
        let at = named("material", m.index().unwrap_or(0), m.name());
        let name = m.name().map_or_else(
            || format!("material {}", m.index().unwrap_or(0)),
            str::to_owned,
        );
        let strength = m.emissive_strength().unwrap_or(1.0);
        let ke = Vec3::from(m.emissive_factor()) * strength;
        let exact = fiat_extras::<FiatMaterialExtras>(m.extras()).map_err(|e| self.err(&at, e))?;
        let pbr = m.pbr_metallic_roughness();
        let out = match exact {
            Some(x) => Material {
                name,
                kd: x.kd.into(),
                ks: x.ks.into(),
                ns: x.ns,
                ke: x.ke.into(),
            },
            None => {
                let [r, g, b, _] = pbr.base_color_factor();
                let Phong { kd, ks, ns } = MetallicRoughness {
                    base_color: Vec3::new(r, g, b),
                    metallic: pbr.metallic_factor(),
                    roughness: pbr.roughness_factor(),
                }
                .to_phong();
                Material {
                    name,
                    kd,
                    ks,
                    ns,
                    ke,
                }
            }
        };
        let mut textures = Vec::new();
        if pbr.base_color_texture().is_some() {
            textures.push("baseColorTexture");
        }
        if pbr.metallic_roughness_texture().is_some() {
            textures.push("metallicRoughnessTexture");
        }
        if m.emissive_texture().is_some() {
            textures.push("emissiveTexture");
        }
        if m.normal_texture().is_some() {
            textures.push("normalTexture");
        }
        if m.occlusion_texture().is_some() {
            textures.push("occlusionTexture");
        }
        if !textures.is_empty() {
            let msg = format!(
                "textures are not read ({}): the factors are used",
                textures.join(", ")
            );
            self.warn(&at, &msg);
        }
        if m.transmission()
            .is_some_and(|t| t.transmission_factor() > 0.0)
        {
            self.warn(
                &at,
                "transmission is not modelled: the surface is opaque (light that would pass through is reflected or absorbed)",
            );
        }
        if m.alpha_mode() != gltf::material::AlphaMode::Opaque {
            self.warn(
                &at,
                "alpha blending and masking are ignored: the surface is opaque",
            );
        }
        if m.unlit() {
            self.warn(&at, "KHR_materials_unlit is ignored: the surface is lit");
        }
        if let Some(others) = m.extensions() {
            for key in others.keys() {
                let msg = format!("extension `{key}` is not read");
                self.warn(&at, &msg);
            }
        }
        if m.double_sided() && out.emits() {
            self.warn(
                &at,
                "a double-sided emitter: FIAT emits on the front side only (counter-clockwise seen from it)",
            );
        }
        Ok(out)
    }

    /// The bytes of `accessor`'s elements: the slice from its first element, the stride, the
    /// element size. Every element lies inside its buffer view and buffer.
    fn elements<'b>(
        &'b self,
        accessor: &gltf::Accessor,
        at: &str,
    ) -> Result<(&'b [u8], usize, usize)> {
        if accessor.sparse().is_some() {
            return Err(self.err(at, "sparse accessors are not read".into()));
        }
        let view = accessor
            .view()
            .ok_or_else(|| self.err(at, "has no bufferView".into()))?;
        let data = &self.buffers[view.buffer().index()];
        let end = view
            .offset()
            .checked_add(view.length())
            .filter(|&e| e <= data.len())
            .ok_or_else(|| {
                self.err(
                    at,
                    format!(
                        "its bufferView {} (bytes {}..+{}) reaches past buffer {} ({} bytes)",
                        view.index(),
                        view.offset(),
                        view.length(),
                        view.buffer().index(),
                        data.len()
                    ),
                )
            })?;
        let view_bytes = &data[view.offset()..end];
        let size = accessor.size();
        let stride = view.stride().unwrap_or(size);
        if stride < size {
            return Err(self.err(
                at,
                format!("byteStride {stride} is less than its element size {size}"),
            ));
        }
        let count = accessor.count();
        let needed = if count == 0 {
            Some(0)
        } else {
            (count - 1)
                .checked_mul(stride)
                .and_then(|b| b.checked_add(size))
                .and_then(|b| b.checked_add(accessor.offset()))
        };
        match needed {
            Some(n) if n <= view_bytes.len() => Ok((&view_bytes[accessor.offset()..], stride, size)),
            _ => Err(self.err(
                at,
                format!(
                    "{count} elements of {size} bytes from byte {} reach past its bufferView {} ({} bytes)",
                    accessor.offset(),
                    view.index(),
                    view_bytes.len()
                ),
            )),
        }
    }

    /// Vertex positions: float triples, finite.
    fn positions(&self, accessor: &gltf::Accessor, at: &str) -> Result<Vec<Vec3>> {
        self.triples(accessor, at, "POSITION")
    }

    /// Float triples of attribute `what`, finite.
    fn triples(&self, accessor: &gltf::Accessor, at: &str, what: &str) -> Result<Vec<Vec3>> {
        if accessor.data_type() != DataType::F32
            || accessor.dimensions() != Dimensions::Vec3
            || accessor.normalized()
        {
            return Err(self.err(
                at,
                format!(
                    "{what} is {:?} {:?}: fiat reads float VEC3 {what} only",
                    accessor.data_type(),
                    accessor.dimensions()
                ),
            ));
        }
        let (bytes, stride, _) = self.elements(accessor, at)?;
        let mut out = Vec::with_capacity(accessor.count());
        for i in 0..accessor.count() {
            let e = &bytes[i * stride..];
            let f =
                |k: usize| f32::from_le_bytes([e[4 * k], e[4 * k + 1], e[4 * k + 2], e[4 * k + 3]]);
            let p = Vec3::new(f(0), f(1), f(2));
            if !p.is_finite() {
                let noun = what.to_lowercase();
                return Err(self.err(at, format!("{noun} {i} = {p} is not finite")));
            }
            out.push(p);
        }
        Ok(out)
    }

    /// Indices: unsigned scalars, each below `vertices`.
    fn indices(&self, accessor: &gltf::Accessor, vertices: usize, at: &str) -> Result<Vec<usize>> {
        let width = match (accessor.data_type(), accessor.dimensions()) {
            (DataType::U8, Dimensions::Scalar) => 1,
            (DataType::U16, Dimensions::Scalar) => 2,
            (DataType::U32, Dimensions::Scalar) => 4,
            (t, d) => {
                return Err(self.err(
                    at,
                    format!(
                        "indices are {t:?} {d:?}: glTF allows unsigned byte, short or int scalars"
                    ),
                ))
            }
        };
        let (bytes, stride, _) = self.elements(accessor, at)?;
        let mut out = Vec::with_capacity(accessor.count());
        for i in 0..accessor.count() {
            let e = &bytes[i * stride..];
            let k = match width {
                1 => usize::from(e[0]),
                2 => usize::from(u16::from_le_bytes([e[0], e[1]])),
                _ => u32::from_le_bytes([e[0], e[1], e[2], e[3]]) as usize,
            };
            if k >= vertices {
                return Err(self.err(
                    at,
                    format!("index {i} = {k} is out of range ({vertices} vertices)"),
                ));
            }
            out.push(k);
        }
        Ok(out)
    }

    /// Adds a mesh's triangles, placed by `world`.
    fn mesh(
        &mut self,
        scene: &mut Scene,
        mesh: &gltf::Mesh,
        world: Mat4,
        node: &str,
        default_material: &mut Option<u32>,
    ) -> Result<()> {
        let mirrored = world.determinant() < 0.0;
        for prim in mesh.primitives() {
            let at = format!(
                "{}, primitive {} (in {node})",
                named("mesh", mesh.index(), mesh.name()),
                prim.index()
            );
            let mode = prim.mode();
            if !matches!(
                mode,
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                return Err(self.err(
                    &at,
                    format!("mode {mode:?} is not triangles: FIAT lights surfaces only"),
                ));
            }
            let pos = prim
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| self.err(&at, "has no POSITION attribute".into()))?;
            let pos_at = format!("accessor {} (POSITION of {at})", pos.index());
            let vertices = self.positions(&pos, &pos_at)?;
            // Vertex normals for shading, placed by the inverse transpose of `world`.
            let normals = match prim.get(&gltf::Semantic::Normals) {
                Some(acc) => {
                    let n_at = format!("accessor {} (NORMAL of {at})", acc.index());
                    let n = self.triples(&acc, &n_at, "NORMAL")?;
                    if n.len() != vertices.len() {
                        return Err(self.err(
                            &n_at,
                            format!("{} normals for {} positions", n.len(), vertices.len()),
                        ));
                    }
                    let to_world = glam::Mat3::from_mat4(world).inverse().transpose();
                    let mut placed = Vec::with_capacity(n.len());
                    for (i, v) in n.into_iter().enumerate() {
                        let w = to_world * v;
                        // Unit already (a rotation, or none): kept bit for bit.
                        let w = if (w.length() - 1.0).abs() < 1e-6 {
                            w
                        } else {
                            w.normalize_or_zero()
                        };
                        if w == Vec3::ZERO || !w.is_finite() {
                            return Err(self.err(
                                &n_at,
                                format!("NORMAL {i} = {v} is zero or not finite once placed"),
                            ));
                        }
                        placed.push(w);
                    }
                    Some(placed)
                }
                None => None,
            };
            let order: Vec<usize> = match prim.indices() {
                Some(idx) => {
                    let idx_at = format!("accessor {} (indices of {at})", idx.index());
                    self.indices(&idx, vertices.len(), &idx_at)?
                }
                None => (0..vertices.len()).collect(),
            };
            let corners: Vec<[usize; 3]> = match mode {
                Mode::Triangles => order.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                Mode::TriangleStrip => (2..order.len())
                    .map(|i| {
                        if i % 2 == 0 {
                            [order[i - 2], order[i - 1], order[i]]
                        } else {
                            [order[i - 1], order[i - 2], order[i]]
                        }
                    })
                    .collect(),
                _ => (2..order.len())
                    .map(|i| [order[0], order[i - 1], order[i]])
                    .collect(),
            };
            let material = match prim.material().index() {
                Some(i) => i as u32,
                None => *default_material.get_or_insert_with(|| {
                    scene.add_material(Material::diffuse(
                        "default (glTF primitive without material)",
                        Vec3::splat(DEFAULT_ALBEDO),
                    ))
                }),
            };
            if prim.material().index().is_none() {
                self.warn(
                    &at,
                    "has no material: FIAT gives it a grey diffuse one (Kd 0.8), not glTF's default white metal",
                );
            }
            for (k, [a, b, c]) in corners.into_iter().enumerate() {
                let p = |i: usize| world.transform_point3(vertices[i]);
                let (ia, ib, ic) = if mirrored { (a, c, b) } else { (a, b, c) };
                let (a, b, c) = (p(ia), p(ib), p(ic));
                if !(a.is_finite() && b.is_finite() && c.is_finite()) {
                    return Err(self.err(&at, format!("triangle {k} is not finite once placed")));
                }
                if Triangle::new(a, b, c).is_degenerate() {
                    match self.options.degenerate {
                        Degenerate::Reject => {
                            return Err(self
                                .err(&at, format!("triangle {k} has zero area ({a}, {b}, {c})")))
                        }
                        Degenerate::Skip => {
                            self.warnings.push(Warning::SkippedDegenerateGltf {
                                path: self.file.to_owned(),
                                at: format!("{at}, triangle {k}"),
                            });
                            continue;
                        }
                    }
                }
                scene.add_triangle(a, b, c, material);
                if let (Some(n), Some(t)) = (&normals, scene.triangles.last_mut()) {
                    t.normals = Some([n[ia], n[ib], n[ic]]);
                }
            }
        }
        Ok(())
    }

    /// The first perspective camera becomes the scene's; others are reported.
    fn camera(&mut self, scene: &mut Scene, camera: &gltf::Camera, world: Mat4, node: &str) {
        let gltf::camera::Projection::Perspective(p) = camera.projection() else {
            self.warn(
                node,
                "an orthographic camera is not read: FIAT's camera is a pinhole",
            );
            return;
        };
        if scene.camera.is_some() {
            self.warn(node, "a further camera is not read: the first one is used");
            return;
        }
        let (width, height) = match fiat_extras::<FiatCameraExtras>(camera.extras()) {
            Ok(Some(x)) => (x.width, x.height),
            _ => {
                let aspect = p
                    .aspect_ratio()
                    .filter(|a| a.is_finite() && *a > 0.0)
                    .unwrap_or(1.0);
                let w = (DEFAULT_IMAGE_HEIGHT as f32 * aspect).round();
                (
                    w.clamp(1.0, MAX_IMAGE_SIDE as f32) as u32,
                    DEFAULT_IMAGE_HEIGHT,
                )
            }
        };
        let position = world.transform_point3(Vec3::ZERO);
        let forward = world.transform_vector3(-Vec3::Z).normalize_or_zero();
        scene.camera = Some(Camera {
            position,
            target: position + forward,
            up: world.transform_vector3(Vec3::Y).normalize_or_zero(),
            vfov_deg: p.yfov().to_degrees(),
            width,
            height,
        });
    }

    /// Directional lights join the scene; point and spot lights are reported, not dropped
    /// silently.
    fn light(
        &mut self,
        scene: &mut Scene,
        light: &gltf::khr_lights_punctual::Light,
        world: Mat4,
        node: &str,
    ) {
        let at = format!("{}, in {node}", named("light", light.index(), light.name()));
        match light.kind() {
            gltf::khr_lights_punctual::Kind::Directional => {
                scene.directional_lights.push(DirectionalLight {
                    direction: world.transform_vector3(-Vec3::Z).normalize_or_zero(),
                    irradiance: Vec3::from(light.color()) * light.intensity(),
                });
            }
            kind => {
                let msg = format!(
                    "a {} light is not in the solve: FIAT's lights are directional lights and emitting surfaces",
                    if matches!(kind, gltf::khr_lights_punctual::Kind::Point) {
                        "point"
                    } else {
                        "spot"
                    }
                );
                self.warn(&at, &msg);
            }
        }
    }
}
