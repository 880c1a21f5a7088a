//! A [`Scene`] written as glTF 2.0, `.gltf` with a `.bin` beside it or one `.glb`.
//!
//! Owns the writing only; [`super::gltf`] reads what this writes back to the same triangles,
//! materials, lights and camera. Each material is written twice: as metallic-roughness factors
//! close to it ([`super::pbr::MetallicRoughness::from_phong`]) for other viewers, and exactly, as
//! `extras.fiat = {kd, ks, ns, ke}`, which fiat's reader prefers. The camera's image size goes
//! to its `extras.fiat = {width, height}` (glTF keeps only the aspect ratio). Triangles are
//! written unindexed, one primitive per run of triangles that share a material, so the reader
//! returns them in the scene's order.
//!
//! Files are written to a temporary file beside the target and renamed over it, so a failed
//! write leaves what was there before.

use super::pbr::{MetallicRoughness, Phong};
use crate::camera::Camera;
use crate::error::{FiatError, Result};
use crate::scene::Scene;
use glam::{Mat3, Quat, Vec3};
use serde_json::{json, Value};
use std::io::Write as _;
use std::path::Path;

/// The glTF document of `scene` and its one binary buffer; `bin_uri` is the buffer's URI, or
/// `None` for the GLB binary chunk.
#[must_use]
pub fn document(scene: &Scene, bin_uri: Option<&str>) -> (Value, Vec<u8>) {
    document_with(scene, bin_uri, None)
}

/// [`document`] with a colour per triangle corner (three per triangle, in triangle order)
/// written as `COLOR_0`, and the materials marked `KHR_materials_unlit` with a white base
/// colour, so that a viewer shows the colours as they are: a bake ([`crate::bake`]). The
/// materials' exact values stay in `extras.fiat`. Panics if `colors` has not three per
/// triangle.
#[must_use]
pub fn document_with(
    scene: &Scene,
    bin_uri: Option<&str>,
    colors: Option<&[Vec3]>,
) -> (Value, Vec<u8>) {
    if let Some(c) = colors {
        assert_eq!(
            c.len(),
            3 * scene.triangles.len(),
            "three colours per triangle"
        );
    }
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut primitives = Vec::new();
    // One primitive per run of triangles with the same material (and all with vertex normals
    // or none), so the reader returns the scene's own order.
    let mut start = 0;
    while start < scene.triangles.len() {
        let index = scene.triangles[start].material;
        let smooth = scene.triangles[start].normals.is_some();
        let len = scene.triangles[start..]
            .iter()
            .take_while(|t| t.material == index && t.normals.is_some() == smooth)
            .count();
        let first = start;
        let tris = &scene.triangles[start..start + len];
        start += len;
        if index as usize >= scene.materials.len() {
            continue;
        }
        let corners: Vec<Vec3> = tris.iter().flat_map(|t| t.triangle.v).collect();
        let (lo, hi) = corners.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), &v| (lo.min(v), hi.max(v)),
        );
        let mut position = vec3_accessor(&mut bin, &mut views, &corners);
        position["min"] = json!(lo.to_array());
        position["max"] = json!(hi.to_array());
        accessors.push(position);
        let mut attributes = json!({ "POSITION": accessors.len() - 1 });
        if smooth {
            let normals: Vec<Vec3> = tris
                .iter()
                .flat_map(|t| t.normals.unwrap_or_default())
                .collect();
            accessors.push(vec3_accessor(&mut bin, &mut views, &normals));
            attributes["NORMAL"] = json!(accessors.len() - 1);
        }
        if let Some(colors) = colors {
            let color = vec3_accessor(&mut bin, &mut views, &colors[3 * first..3 * (first + len)]);
            accessors.push(color);
            attributes["COLOR_0"] = json!(accessors.len() - 1);
        }
        primitives.push(json!({
            "attributes": attributes,
            "material": index,
            "mode": 4,
        }));
    }
    let mut materials: Vec<Value> = scene.materials.iter().map(material).collect();
    if colors.is_some() {
        for m in &mut materials {
            m["pbrMetallicRoughness"] = json!({
                "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0,
            });
            m["emissiveFactor"] = json!([0.0, 0.0, 0.0]);
            m.as_object_mut().map(|o| o.remove("extensions"));
            m["extensions"] = json!({ "KHR_materials_unlit": {} });
        }
    }
    let mut nodes = vec![json!({ "name": scene.name, "mesh": 0 })];
    let mut used = Vec::new();
    if colors.is_some() {
        used.push("KHR_materials_unlit");
    } else if scene.materials.iter().any(|m| m.ke.max_element() > 1.0) {
        used.push("KHR_materials_emissive_strength");
    }
    let mut lights = Vec::new();
    for (i, l) in scene.directional_lights.iter().enumerate() {
        let peak = l.irradiance.max_element();
        let color = if peak > 0.0 {
            l.irradiance / peak
        } else {
            Vec3::ONE
        };
        lights.push(json!({
            "type": "directional",
            "color": color.to_array(),
            "intensity": peak,
        }));
        let turn = Quat::from_rotation_arc(-Vec3::Z, l.direction.normalize());
        nodes.push(json!({
            "name": format!("directional light {i}"),
            "rotation": turn.to_array(),
            "extensions": { "KHR_lights_punctual": { "light": i } },
        }));
    }
    if !lights.is_empty() {
        used.push("KHR_lights_punctual");
    }
    let mut cameras = Vec::new();
    if let Some(c) = &scene.camera {
        cameras.push(camera(c));
        nodes.push(json!({
            "name": "camera",
            "camera": 0,
            "translation": c.position.to_array(),
            "rotation": look_rotation(c).to_array(),
        }));
    }
    let mut buffer = json!({ "byteLength": bin.len() });
    if let Some(uri) = bin_uri {
        buffer["uri"] = json!(uri);
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": concat!("fiat ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "name": scene.name, "nodes": (0..nodes.len()).collect::<Vec<_>>() }],
        "nodes": nodes,
        "meshes": [{ "name": scene.name, "primitives": primitives }],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [buffer],
    });
    if !cameras.is_empty() {
        doc["cameras"] = json!(cameras);
    }
    if !lights.is_empty() {
        doc["extensions"] = json!({ "KHR_lights_punctual": { "lights": lights } });
    }
    if !used.is_empty() {
        doc["extensionsUsed"] = json!(used);
    }
    (doc, bin)
}

/// Appends `values` to `bin` as float triples in a new buffer view of vertex data, and returns
/// the accessor of that view.
fn vec3_accessor(bin: &mut Vec<u8>, views: &mut Vec<Value>, values: &[Vec3]) -> Value {
    let offset = bin.len();
    for v in values {
        for c in v.to_array() {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    views.push(json!({
        "buffer": 0,
        "byteOffset": offset,
        "byteLength": bin.len() - offset,
        "target": 34962,
    }));
    json!({
        "bufferView": views.len() - 1,
        "componentType": 5126,
        "count": values.len(),
        "type": "VEC3",
    })
}

/// A material: metallic-roughness factors near it, its emission, and the exact values.
fn material(m: &crate::scene::Material) -> Value {
    let pbr = MetallicRoughness::from_phong(Phong {
        kd: m.kd,
        ks: m.ks,
        ns: m.ns,
    });
    let strength = m.ke.max_element().max(1.0);
    let mut out = json!({
        "name": m.name,
        "pbrMetallicRoughness": {
            "baseColorFactor": [pbr.base_color.x, pbr.base_color.y, pbr.base_color.z, 1.0],
            "metallicFactor": pbr.metallic,
            "roughnessFactor": pbr.roughness,
        },
        "emissiveFactor": (m.ke / strength).to_array(),
        "extras": { "fiat": {
            "kd": m.kd.to_array(), "ks": m.ks.to_array(), "ns": m.ns, "ke": m.ke.to_array(),
        } },
    });
    if strength > 1.0 {
        out["extensions"] =
            json!({ "KHR_materials_emissive_strength": { "emissiveStrength": strength } });
    }
    out
}

/// A perspective camera of `c`'s field of view and aspect, with its exact image size.
fn camera(c: &Camera) -> Value {
    json!({
        "type": "perspective",
        "perspective": {
            "yfov": c.vfov_deg.to_radians(),
            "aspectRatio": c.width as f32 / c.height as f32,
            "znear": 1e-3,
        },
        "extras": { "fiat": { "width": c.width, "height": c.height } },
    })
}

/// The rotation that turns glTF's camera frame (looking down -z, +y up) to `c`'s view.
fn look_rotation(c: &Camera) -> Quat {
    let forward = (c.target - c.position).normalize();
    let right = forward.cross(c.up).normalize();
    let up = right.cross(forward);
    Quat::from_mat3(&Mat3::from_cols(right, up, -forward)).normalize()
}

/// `scene` as GLB bytes (the scene is not validated: a triangle whose material does not exist
/// is left out).
pub fn to_glb(scene: &Scene) -> Result<Vec<u8>> {
    to_glb_with(scene, None)
}

/// [`to_glb`] with corner colours, as [`document_with`].
pub fn to_glb_with(scene: &Scene, colors: Option<&[Vec3]>) -> Result<Vec<u8>> {
    let (doc, bin) = document_with(scene, None, colors);
    let json = serde_json::to_vec(&doc).map_err(|e| FiatError::Gltf {
        path: String::new(),
        at: "document".into(),
        message: e.to_string(),
    })?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: json.into(),
        bin: Some(bin.into()),
    };
    glb.to_vec().map_err(|e| FiatError::Gltf {
        path: String::new(),
        at: "GLB container".into(),
        message: e.to_string(),
    })
}

/// Writes `scene` to `path`: one `.glb` if it ends so, else a `.gltf` with `<stem>.bin` beside
/// it. Each file is written whole or not at all. The scene must pass [`Scene::validate`].
pub fn write_gltf(scene: &Scene, path: &Path) -> Result<()> {
    write_gltf_with(scene, None, path)
}

/// [`write_gltf`] with corner colours, as [`document_with`]; `colors` must hold three per
/// triangle.
pub fn write_gltf_with(scene: &Scene, colors: Option<&[Vec3]>, path: &Path) -> Result<()> {
    scene.validate()?;
    if let Some(c) = colors {
        if c.len() != 3 * scene.triangles.len() {
            return Err(FiatError::Gltf {
                path: path.display().to_string(),
                at: "COLOR_0".into(),
                message: format!(
                    "{} colours for {} triangles",
                    c.len(),
                    scene.triangles.len()
                ),
            });
        }
    }
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"))
    {
        let bytes = to_glb_with(scene, colors).map_err(|e| with_path(e, path))?;
        return write_whole(path, &bytes);
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let bin_name = format!("{stem}.bin");
    let (doc, bin) = document_with(scene, Some(&bin_name), colors);
    write_whole(&path.with_file_name(&bin_name), &bin)?;
    let text = serde_json::to_vec_pretty(&doc).map_err(|e| FiatError::Gltf {
        path: path.display().to_string(),
        at: "document".into(),
        message: e.to_string(),
    })?;
    write_whole(path, &text)
}

fn with_path(e: FiatError, path: &Path) -> FiatError {
    match e {
        FiatError::Gltf { at, message, .. } => FiatError::Gltf {
            path: path.display().to_string(),
            at,
            message,
        },
        other => other,
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it over `path`.
fn write_whole(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |what: &str, e: std::io::Error| FiatError::io(path, &format!("could not {what}"), e);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".fiat-gltf-").suffix(".tmp");
    #[cfg(unix)]
    {
        // As a file created plainly: read-write for all, less the user's umask (tempfile's
        // default is owner only).
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder
        .tempfile_in(dir)
        .map_err(|e| io("create a temporary file beside it", e))?;
    tmp.write_all(bytes).map_err(|e| io("write", e))?;
    tmp.as_file().sync_all().map_err(|e| io("sync", e))?;
    tmp.persist(path)
        .map_err(|e| io("rename the temporary file over it", e.error))?;
    Ok(())
}
