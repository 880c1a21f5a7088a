//! The scene as plain data: triangles, materials, directional lights.
//!
//! Owns the description a user gives and its validation. Knows nothing of cells or light
//! fields; loaders and built-in scenes produce a [`Scene`], the solver consumes it.

use crate::camera::{Camera, DEFAULT_IMAGE_HEIGHT};
use crate::error::{FiatError, Result};
use crate::geometry::{Aabb, Triangle};
use glam::Vec3;

/// A material of the reflectance model (docs/design.md section 5), MTL's fields.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Name (MTL `newmtl`).
    pub name: String,
    /// Diffuse albedo per channel (`Kd`).
    pub kd: Vec3,
    /// Specular albedo per channel (`Ks`), the power sent into the lobe.
    pub ks: Vec3,
    /// Lobe exponent (`Ns`), > 0.
    pub ns: f32,
    /// Emitted radiance in W/(m^2 sr) on the normal side (`Ke`).
    pub ke: Vec3,
}

impl Material {
    /// A diffuse, non-emitting material.
    #[must_use]
    pub fn diffuse(name: &str, kd: Vec3) -> Self {
        Material {
            name: name.to_owned(),
            kd,
            ks: Vec3::ZERO,
            ns: 1.0,
            ke: Vec3::ZERO,
        }
    }

    /// A material with a diffuse and a specular part.
    #[must_use]
    pub fn glossy(name: &str, kd: Vec3, ks: Vec3, ns: f32) -> Self {
        Material {
            name: name.to_owned(),
            kd,
            ks,
            ns,
            ke: Vec3::ZERO,
        }
    }

    /// The same material, emitting radiance `ke`.
    #[must_use]
    pub fn with_emission(mut self, ke: Vec3) -> Self {
        self.ke = ke;
        self
    }

    /// Whether the material emits.
    #[must_use]
    pub fn emits(&self) -> bool {
        self.ke.max_element() > 0.0
    }

    /// Checks the rules of docs/design.md section 5: finite, non-negative, Kd + Ks <= 1, Ns > 0.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| FiatError::InvalidMaterial {
            material: self.name.clone(),
            field,
            reason,
        };
        for (field, v) in [("Kd", self.kd), ("Ks", self.ks), ("Ke", self.ke)] {
            if !v.is_finite() {
                return Err(bad(field, format!("= {v} is not finite")));
            }
            if v.min_element() < 0.0 {
                return Err(bad(field, format!("= {v} is negative")));
            }
        }
        let sum = self.kd + self.ks;
        if sum.max_element() > 1.0 + 1e-6 {
            return Err(bad(
                "Kd",
                format!("+ Ks = {sum} exceeds 1 (the surface would create power)"),
            ));
        }
        if !self.ns.is_finite() || self.ns <= 0.0 {
            return Err(bad("Ns", format!("= {} must be finite and > 0", self.ns)));
        }
        Ok(())
    }
}

/// A directional light (docs/design.md section 3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionalLight {
    /// Direction the light travels (normalised on use).
    pub direction: Vec3,
    /// Irradiance in W/m^2 on a plane perpendicular to `direction`, per channel.
    pub irradiance: Vec3,
}

/// One triangle of the scene and its material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneTriangle {
    /// Geometry, counter-clockwise seen from the normal side.
    pub triangle: Triangle,
    /// Index into [`Scene::materials`].
    pub material: u32,
    /// The file's vertex normals (OBJ `vn`, glTF `NORMAL`), one per vertex, for shading
    /// alone ([`crate::normals`]); `None`: shaded flat. The light's transport always uses
    /// the flat triangle.
    pub normals: Option<[Vec3; 3]>,
}

impl SceneTriangle {
    /// The unit normal point `p` of this triangle is shaded with, seen along unit `wo`
    /// ([`crate::normals::facing`]).
    #[must_use]
    pub fn shading_normal(&self, p: Vec3, wo: Vec3) -> Vec3 {
        crate::normals::facing(&self.triangle, self.normals.as_ref(), p, wo)
    }
}

/// A scene: triangles with materials, and directional lights. Metres, right-handed, +y up.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// Name, for reports.
    pub name: String,
    /// Materials, referenced by index.
    pub materials: Vec<Material>,
    /// Triangles.
    pub triangles: Vec<SceneTriangle>,
    /// Directional lights.
    pub directional_lights: Vec<DirectionalLight>,
    /// The camera that shades the scene, if it has one.
    pub camera: Option<Camera>,
}

impl Scene {
    /// The camera that shades the scene: its own, or [`Scene::default_view`] when it has none.
    ///
    /// ```
    /// let scene = fiat_core::scenes::scene2a();
    /// assert_eq!(scene.view(), scene.camera.unwrap());
    /// let bare = fiat_core::Scene { camera: None, ..scene };
    /// assert_eq!(bare.view(), bare.default_view());
    /// ```
    #[must_use]
    pub fn view(&self) -> Camera {
        self.camera.unwrap_or_else(|| self.default_view())
    }

    /// The view of a scene that has no camera: from outside its bounding box on the +z side,
    /// looking at the box's centre with +y up, a 45 degree field of view that holds the whole
    /// box, [`DEFAULT_IMAGE_HEIGHT`] pixels square.
    #[must_use]
    pub fn default_view(&self) -> Camera {
        let bounds = Aabb::around(self.triangles.iter().flat_map(|t| t.triangle.v));
        let centre = 0.5 * (bounds.min + bounds.max);
        let radius = (0.5 * (bounds.max - bounds.min).length()).max(1e-3);
        let vfov_deg: f32 = 45.0;
        let distance = radius / (0.5 * vfov_deg.to_radians()).sin();
        Camera {
            position: centre + Vec3::Z * distance,
            target: centre,
            up: Vec3::Y,
            vfov_deg,
            width: DEFAULT_IMAGE_HEIGHT,
            height: DEFAULT_IMAGE_HEIGHT,
        }
    }

    /// An empty scene with a name.
    #[must_use]
    pub fn new(name: &str) -> Self {
        Scene {
            name: name.to_owned(),
            ..Scene::default()
        }
    }

    /// Adds a material and returns its index.
    pub fn add_material(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }

    /// Adds a triangle with material `material`.
    pub fn add_triangle(&mut self, a: Vec3, b: Vec3, c: Vec3, material: u32) {
        self.triangles.push(SceneTriangle {
            triangle: Triangle::new(a, b, c),
            material,
            normals: None,
        });
    }

    /// Gives every triangle without vertex normals the normals of
    /// [`crate::normals::smoothed`]: shared vertices averaged across edges no sharper than
    /// `crease_deg` degrees. Triangles that have normals keep them.
    pub fn smooth_normals(&mut self, crease_deg: f32) {
        let tris: Vec<Triangle> = self.triangles.iter().map(|t| t.triangle).collect();
        let smooth = crate::normals::smoothed(&tris, crease_deg);
        for (t, n) in self.triangles.iter_mut().zip(smooth) {
            t.normals.get_or_insert(n);
        }
    }

    /// Drops every vertex normal: every triangle is shaded flat.
    pub fn flat_normals(&mut self) {
        for t in &mut self.triangles {
            t.normals = None;
        }
    }

    /// Every triangle's vertex normals, for shading.
    #[must_use]
    pub fn vertex_normals(&self) -> crate::normals::VertexNormals {
        crate::normals::VertexNormals::new(self.triangles.iter().map(|t| t.normals).collect())
    }

    /// How many triangles have vertex normals.
    #[must_use]
    pub fn triangles_with_normals(&self) -> usize {
        self.triangles
            .iter()
            .filter(|t| t.normals.is_some())
            .count()
    }

    /// Adds the quad a b c d (counter-clockwise) as triangles (a b c) and (a c d).
    pub fn add_quad(&mut self, a: Vec3, b: Vec3, c: Vec3, d: Vec3, material: u32) {
        self.add_triangle(a, b, c, material);
        self.add_triangle(a, c, d, material);
    }

    /// A 64-bit fingerprint (FNV-1a) of everything the light depends on: triangles, their
    /// materials and the directional lights, bit for bit. The name, the camera and the
    /// vertex normals are left out (a solve is view independent, and its transport flat). A saved solve ([`crate::checkpoint`]) records it
    /// so it is never applied to another scene.
    #[must_use]
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv::default();
        h.u64(self.triangles.len() as u64);
        for t in &self.triangles {
            for v in t.triangle.v {
                h.vec3(v);
            }
            h.u64(u64::from(t.material));
        }
        h.u64(self.materials.len() as u64);
        for m in &self.materials {
            h.vec3(m.kd);
            h.vec3(m.ks);
            h.f32(m.ns);
            h.vec3(m.ke);
        }
        h.u64(self.directional_lights.len() as u64);
        for l in &self.directional_lights {
            h.vec3(l.direction);
            h.vec3(l.irradiance);
        }
        h.0
    }

    /// Total power emitted by area emitters and entering the bounding region from directional
    /// lights is computed by the solver; this says only whether anything emits.
    #[must_use]
    pub fn has_light(&self) -> bool {
        let area = self.triangles.iter().any(|t| {
            self.materials
                .get(t.material as usize)
                .is_some_and(Material::emits)
        });
        area || self
            .directional_lights
            .iter()
            .any(|l| l.irradiance.max_element() > 0.0)
    }

    /// Checks every material, triangle and light, and that the scene is lit and not empty.
    pub fn validate(&self) -> Result<()> {
        for m in &self.materials {
            m.validate()?;
        }
        if self.triangles.is_empty() {
            return Err(FiatError::EmptyScene);
        }
        for (index, t) in self.triangles.iter().enumerate() {
            if t.triangle.v.iter().any(|v| !v.is_finite()) {
                return Err(FiatError::InvalidTriangle {
                    index,
                    reason: format!("vertex not finite: {:?}", t.triangle.v),
                });
            }
            if t.material as usize >= self.materials.len() {
                return Err(FiatError::InvalidTriangle {
                    index,
                    reason: format!(
                        "material {} does not exist ({} materials)",
                        t.material,
                        self.materials.len()
                    ),
                });
            }
            if let Some(n) = &t.normals {
                if let Some(bad) = n.iter().find(|n| !n.is_finite() || n.length() < 1e-6) {
                    return Err(FiatError::InvalidTriangle {
                        index,
                        reason: format!("vertex normal {bad} is zero or not finite"),
                    });
                }
            }
            if t.triangle.is_degenerate() {
                return Err(FiatError::InvalidTriangle {
                    index,
                    reason: format!("zero area ({:e} m^2)", t.triangle.area()),
                });
            }
        }
        for (index, l) in self.directional_lights.iter().enumerate() {
            if !l.direction.is_finite() || l.direction.length_squared() < 1e-12 {
                return Err(FiatError::InvalidLight {
                    index,
                    reason: format!("direction {} is zero or not finite", l.direction),
                });
            }
            if !l.irradiance.is_finite() || l.irradiance.min_element() < 0.0 {
                return Err(FiatError::InvalidLight {
                    index,
                    reason: format!("irradiance {} is negative or not finite", l.irradiance),
                });
            }
        }
        if let Some(c) = &self.camera {
            c.validate()?;
        }
        if !self.has_light() {
            return Err(FiatError::NoLight);
        }
        Ok(())
    }
}

/// FNV-1a, 64 bits, over the little-endian bytes of what it is fed.
struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }

    fn f32(&mut self, v: f32) {
        self.bytes(&v.to_bits().to_le_bytes());
    }

    fn vec3(&mut self, v: Vec3) {
        for c in v.to_array() {
            self.f32(c);
        }
    }
}
