//! The solved light baked into vertex colours, for any glTF viewer.
//!
//! Owns the refinement of the scene's triangles and the reading of the light at their corners;
//! [`crate::io::gltf_write`] writes the result. Reads the solve through shading's
//! [`irradiance`] and never changes it.
//!
//! What is baked: the outgoing **diffuse** radiance of each corner's front side (the side its
//! normal faces), `Kd / pi x E + Ke` in W/(m^2 sr), linear, times [`BakeOptions::exposure`], not
//! tone-mapped: `E` is the irradiance FIAT's shading reads there (direct light by shadow rays
//! and the gathered bounced light, [`ShadeOptions`]). Not baked: the glossy part of the
//! light, which depends on where the viewer stands, and the back sides of surfaces. glTF
//! holds vertex colours in [0, 1], so the colour is clamped there, as the PNG of `render`
//! clips (before its sRGB encoding, which a viewer applies itself). Each
//! triangle is split into `k x k` smaller ones with edges at most [`BakeOptions::max_edge`]
//! (by default a sexel of the deepest leaf), so the colours vary at the solve's own scale and
//! a viewer's interpolation across a large wall does not blur its shadows.

use crate::error::{FiatError, Result};
use crate::geometry::Triangle;
use crate::scene::{Scene, SceneTriangle};
use crate::shade::{irradiance, LightView, ShadeOptions, Visible};
use crate::solve::Solver;
use glam::Vec3;

/// How a bake refines and reads.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct BakeOptions {
    /// Longest edge of a baked triangle in metres; `None`: the side of a sexel of the deepest
    /// leaf (root side / 2^depth / sexels).
    pub max_edge: Option<f32>,
    /// Most triangles the bake may write; edges grow past `max_edge` to stay within it.
    pub max_triangles: usize,
    /// Radiance times `exposure` is the colour written (as `render --exposure`: radiance
    /// `1 / exposure` is 1).
    pub exposure: f32,
    /// How the light is read at each corner.
    pub shade: ShadeOptions,
}

with_setters!(BakeOptions {
    with_max_edge => max_edge: Option<f32>,
    with_max_triangles => max_triangles: usize,
    with_exposure => exposure: f32,
    with_shade => shade: ShadeOptions,
});

impl Default for BakeOptions {
    fn default() -> Self {
        BakeOptions {
            max_edge: None,
            max_triangles: 2_000_000,
            exposure: 1.0,
            shade: ShadeOptions::default(),
        }
    }
}

/// A baked scene: the refined triangles (same materials, lights and camera) and one colour per
/// corner, three per triangle in triangle order.
#[derive(Clone, Debug)]
pub struct Baked {
    /// The refined scene.
    pub scene: Scene,
    /// The colour of each corner.
    pub colors: Vec<Vec3>,
}

/// Where the light of lattice point `p` of a triangle with centroid `centroid` is read: moved
/// a thousandth of the way to the centroid, so that a point on the triangle's edge lies inside
/// it (and inside one leaf).
#[must_use]
pub fn read_point(p: Vec3, centroid: Vec3) -> Vec3 {
    p + 1e-3 * (centroid - p)
}

/// The diffuse radiance (times `exposure`, clamped to [0, 1]) leaving the front of triangle
/// `index` of `scene` at `p`: the colour a bake writes there.
#[must_use]
pub fn diffuse_radiance(
    solver: &Solver,
    view: &LightView<'_>,
    scene: &Scene,
    index: usize,
    p: Vec3,
    options: &BakeOptions,
) -> Vec3 {
    let t = &scene.triangles[index];
    let m = &scene.materials[t.material as usize];
    let normal = t.triangle.normal();
    let leaf = solver.octree().locate(p, -normal);
    let v = Visible {
        leaf: leaf as u32,
        triangle: index as u32,
        point: p,
        to_eye: normal,
    };
    let e = irradiance(view, &v, options.shade).as_vec3();
    ((m.kd * e / std::f32::consts::PI + m.ke) * options.exposure).clamp(Vec3::ZERO, Vec3::ONE)
}

/// Bakes `solver`'s light for `scene` (the scene it solved).
pub fn bake(solver: &Solver, scene: &Scene, options: &BakeOptions) -> Result<Baked> {
    if !(options.exposure.is_finite() && options.exposure > 0.0) {
        return Err(FiatError::InvalidOption {
            field: "exposure",
            value: options.exposure.to_string(),
            bound: "finite and > 0".into(),
        });
    }
    let facets = solver.transport().facets;
    if facets.len() != scene.triangles.len()
        || facets
            .iter()
            .zip(&scene.triangles)
            .any(|(f, t)| f.triangle != t.triangle)
    {
        return Err(FiatError::OtherScene { what: "bake" });
    }
    let octree = solver.octree();
    let deepest = octree
        .leaves()
        .iter()
        .map(|l| l.side())
        .fold(f32::INFINITY, f32::min);
    let mut edge = options
        .max_edge
        .unwrap_or(deepest / solver.options().sexels as f32);
    if !(edge.is_finite() && edge > 0.0) {
        return Err(FiatError::InvalidOption {
            field: "max_edge",
            value: edge.to_string(),
            bound: "finite and > 0".into(),
        });
    }
    let longest = |t: &Triangle| {
        (t.v[1] - t.v[0])
            .length()
            .max((t.v[2] - t.v[1]).length())
            .max((t.v[0] - t.v[2]).length())
    };
    let splits = |edge: f32| -> Vec<usize> {
        scene
            .triangles
            .iter()
            .map(|t| ((longest(&t.triangle) / edge).ceil() as usize).clamp(1, 4096))
            .collect()
    };
    let mut k = splits(edge);
    let max = options.max_triangles.max(scene.triangles.len());
    while k.iter().map(|&k| k * k).sum::<usize>() > max {
        edge *= 1.25;
        k = splits(edge);
    }
    let view = solver.light_view();
    let mut out = scene.clone();
    out.triangles.clear();
    let mut colors = Vec::new();
    for (index, (t, &k)) in scene.triangles.iter().zip(&k).enumerate() {
        let [a, b, c] = t.triangle.v;
        let centroid = (a + b + c) / 3.0;
        let at = |i: usize, j: usize| {
            a + (b - a) * (i as f32 / k as f32) + (c - a) * (j as f32 / k as f32)
        };
        // The light at each lattice point (i, j), i + j <= k, read once for the up to six
        // small triangles that share it.
        let row = |j: usize| j * (k + 1) - j * (j.saturating_sub(1)) / 2;
        let mut lattice = Vec::with_capacity((k + 1) * (k + 2) / 2);
        for j in 0..=k {
            for i in 0..=k - j {
                let p = read_point(at(i, j), centroid);
                lattice.push(diffuse_radiance(solver, &view, scene, index, p, options));
            }
        }
        let color = |i: usize, j: usize| lattice[row(j) + i];
        for j in 0..k {
            for i in 0..k - j {
                // The upright small triangle at (i, j), and the inverted one beside it.
                let upright = [(i, j), (i + 1, j), (i, j + 1)];
                let inverted = [(i + 1, j), (i + 1, j + 1), (i, j + 1)];
                let subs = if i + j + 1 < k {
                    &[upright, inverted][..]
                } else {
                    &[upright][..]
                };
                for &corners in subs {
                    let [p, q, r] = corners.map(|(i, j)| at(i, j));
                    out.triangles.push(SceneTriangle {
                        triangle: Triangle::new(p, q, r),
                        material: t.material,
                        normals: t.normals.as_ref().map(|n| {
                            [p, q, r].map(|x| crate::normals::interpolated(&t.triangle, n, x))
                        }),
                    });
                    colors.extend(corners.map(|(i, j)| color(i, j)));
                }
            }
        }
    }
    Ok(Baked { scene: out, colors })
}
