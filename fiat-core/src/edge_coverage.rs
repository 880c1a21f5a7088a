//! The share of a pixel that an emitter covers, where an emitter's edge crosses it (paper
//! section 10's view-dependent half: what the eye sees of a light).
//!
//! Owns the finding of such pixels and the counting of their coverage, once per camera; the
//! shader weighs a pixel's eye rays by it ([`crate::Shader::shade_pixel`]). Must not read the
//! light field.
//!
//! Why: an emitter is far brighter than what surrounds it (the Cornell box's lamp is 17 times
//! its ceiling), so a pixel that a lamp's edge crosses is decided by how much of it the lamp
//! covers, and a pixel's `s x s` jittered eye rays count that share in quarters. The few pixels
//! along the edge then carry most of the error of the surface around the lamp: the Cornell
//! box's white group read 2.7% bright with 2 x 2 rays (docs/accuracy.md). Counted with
//! `k x k` rays that only look for the nearest triangle, the share is exact to `1 / k^2`, and
//! the pixel's shaded rays still give the radiance on either side of the edge.

use crate::balance::Transport;
use crate::camera::Camera;
use crate::geometry::Ray;
use crate::raster::EyeRaster;
use crate::shade::Visible;
use glam::DVec3;

/// The emitter coverage of one pixel: the share of its area whose nearest surface is an
/// emitter seen from its emitting side, and the emitted radiance there (for a pixel none of
/// whose shaded rays met the emitter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coverage {
    /// Share of the pixel, in `(0, 1]`.
    pub fraction: f64,
    /// Mean emitted radiance of the emitters the counting rays met.
    pub radiance: DVec3,
}

/// Whether `v` sees an emitter from its emitting side.
#[must_use]
pub fn sees_emitter(tr: &Transport<'_>, v: &Visible) -> bool {
    emits(tr, v.triangle) && tr.facets[v.triangle as usize].normal.dot(v.to_eye) > 0.0
}

/// Whether triangle `tri` emits light.
fn emits(tr: &Transport<'_>, tri: u32) -> bool {
    let f = &tr.facets[tri as usize];
    tr.reflectance.surface(f.material).ke.max_element() > 0.0
}

/// The pixels of `camera` (`rays` eye rays each in `visible`, row by row) that an emitter's
/// edge may cross, each with its coverage counted by `samples x samples` rays through the
/// centres of a grid over the pixel, sorted by pixel; pixels the count finds uncovered are left
/// out. A pixel may be crossed where some of its own eye rays or of its eight neighbours' see
/// an emitter and not all of its own do (a lamp narrower than a pixel between the rays is
/// missed, as it is today). `samples` of 0 or 1: none.
#[must_use]
pub fn measure(
    tr: &Transport<'_>,
    raster: &EyeRaster,
    camera: &Camera,
    rays: usize,
    visible: &[Option<Visible>],
    samples: u32,
) -> Vec<(u32, Coverage)> {
    if samples < 2 || rays == 0 {
        return Vec::new();
    }
    // Only pixels inside the emitters' footprints can see one.
    let Some(bounds) = raster.bounds_where(|tri| emits(tr, tri)) else {
        return Vec::new();
    };
    let pixels = candidates(tr, camera, rays, visible, bounds);
    if pixels.is_empty() {
        return Vec::new();
    }
    let k = samples as usize;
    let plane = camera.image_plane();
    let mut counting = Vec::with_capacity(pixels.len() * k * k);
    for &(x, y) in &pixels {
        for a in 0..k {
            for b in 0..k {
                let (fx, fy) = ((b as f32 + 0.5) / k as f32, (a as f32 + 0.5) / k as f32);
                let d = plane.direction(x as f32 + fx, y as f32 + fy);
                counting.push(Ray::new(camera.position, d.normalize()));
            }
        }
    }
    let hits = raster.nearest_at(
        |i| &tr.facets[i as usize].triangle,
        &pixels,
        k * k,
        &counting,
    );
    let mut out = Vec::new();
    for (n, &(x, y)) in pixels.iter().enumerate() {
        let (mut covered, mut radiance) = (0usize, DVec3::ZERO);
        for (ray, hit) in counting[n * k * k..(n + 1) * k * k]
            .iter()
            .zip(&hits[n * k * k..(n + 1) * k * k])
        {
            if let Some((_, tri)) = hit {
                let f = &tr.facets[*tri as usize];
                let s = tr.reflectance.surface(f.material);
                if s.ke.max_element() > 0.0 && f.normal.dot(ray.dir) < 0.0 {
                    covered += 1;
                    radiance += s.ke;
                }
            }
        }
        if covered > 0 {
            out.push((
                y * camera.width + x,
                Coverage {
                    fraction: covered as f64 / (k * k) as f64,
                    radiance: radiance / covered as f64,
                },
            ));
        }
    }
    out
}

/// The pixels an emitter's edge may cross ([`measure`]), row by row: those some of whose own
/// eye rays or of their eight neighbours' see an emitter and not all of whose own do, looked
/// for only in the pixels `bounds` (inclusive `(x, y)` ranges) and their neighbours; no pixel
/// outside `bounds` may see an emitter.
fn candidates(
    tr: &Transport<'_>,
    camera: &Camera,
    rays: usize,
    visible: &[Option<Visible>],
    ((x0, x1), (y0, y1)): ((u32, u32), (u32, u32)),
) -> Vec<(u32, u32)> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (x0, x1, y0, y1) = (x0 as usize, x1 as usize, y0 as usize, y1 as usize);
    let bw = x1 + 1 - x0;
    // Per pixel of the box: (some eye ray sees an emitter, all do).
    let lit: Vec<(bool, bool)> = (y0..=y1)
        .flat_map(|y| (x0..=x1).map(move |x| y * w + x))
        .map(|p| {
            let own = &visible[p * rays..(p + 1) * rays];
            let n = own
                .iter()
                .filter(|v| v.as_ref().is_some_and(|v| sees_emitter(tr, v)))
                .count();
            (n > 0, n == rays)
        })
        .collect();
    let lit_at = |x: usize, y: usize| {
        if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
            lit[(y - y0) * bw + (x - x0)]
        } else {
            (false, false)
        }
    };
    let mut pixels = Vec::new();
    for y in y0.saturating_sub(1)..(y1 + 2).min(h) {
        for x in x0.saturating_sub(1)..(x1 + 2).min(w) {
            if lit_at(x, y).1 {
                continue;
            }
            let near = (y.saturating_sub(1)..(y + 2).min(h))
                .any(|j| (x.saturating_sub(1)..(x + 2).min(w)).any(|i| lit_at(i, j).0));
            if near {
                pixels.push((x as u32, y as u32));
            }
        }
    }
    pixels
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{scenes, Camera, ShadeOptions, Shader, SolveOptions, Solver};
    use glam::Vec3;

    /// Looking for the pixels an edge crosses only within the emitters' footprints finds the
    /// pixels the whole image's scan finds: the Cornell box's lamp seen from its camera and
    /// from two cameras that see it near the image's edges, and none where no lamp is in view.
    #[test]
    fn the_emitters_footprints_hold_every_pixel_an_edge_crosses() {
        let scene = scenes::cornell_box();
        let solver = Solver::new(&scene, SolveOptions::default().with_max_depth(3)).unwrap();
        let view = solver.light_view();
        let tr = &view.transport;
        let base = Camera {
            width: 64,
            height: 48,
            ..scene.camera.unwrap()
        };
        let up = base.target + Vec3::new(0.0, 0.6, 0.0) * (base.target - base.position).length();
        let away = base.position + (base.position - base.target);
        let cameras = [
            base,
            Camera { target: up, ..base },
            Camera {
                target: up + Vec3::new(0.3, 0.0, 0.0),
                ..base
            },
            Camera {
                target: away,
                ..base
            },
        ];
        let options = ShadeOptions::default();
        let rays = options.rays_per_pixel() as usize;
        let mut found = Vec::new();
        for camera in cameras {
            let raster = Shader::eye_raster(tr, &camera);
            let mut visible = Shader::blank_eye_rays(&camera, &options).unwrap();
            Shader::eye_rays_in(&raster, tr, &options, 0, &mut visible).unwrap();
            let whole = ((0, camera.width - 1), (0, camera.height - 1));
            let all = candidates(tr, &camera, rays, &visible, whole);
            let bounds = raster.bounds_where(|t| emits(tr, t));
            let boxed = bounds.map_or(Vec::new(), |b| candidates(tr, &camera, rays, &visible, b));
            assert_eq!(boxed, all, "camera {camera:?}");
            found.push(all.len());
        }
        assert!(
            found[..3].iter().all(|&n| n > 10),
            "lamp edges seen: {found:?}"
        );
        assert_eq!(found[3], 0, "no lamp in view: {found:?}");
    }
}
