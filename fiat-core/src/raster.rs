//! Eye rays by rasterisation: the nearest triangle along every eye ray of a pinhole camera,
//! each triangle tested only against the eye rays inside its footprint on the image (its
//! projection, clipped to the space in front of the eye), instead of marching every ray
//! through the octree cell by cell (issue 14: a view of scene 2 spent half its time there).
//!
//! Owns the footprints and the depth test. The hit itself is the watertight ray-triangle test
//! the octree march uses ([`WatertightRay`]), so the answer is the march's, up to which of two
//! triangles at the same distance is named (a ray through a shared edge). Which leaf holds
//! the hit is the shader's business; nothing here knows of cells or light.

use crate::camera::Camera;
use crate::geometry::{Ray, Triangle, WatertightRay};
use glam::Vec3;

/// Clips the convex polygon of the first `len` corners of `poly` to the half-space
/// `n . x >= d`, in place: the new count (at most 8).
fn clip(poly: &mut [Vec3; 8], len: usize, n: Vec3, d: f32) -> usize {
    let (out, len) = crate::geometry::clip_convex::<Vec3, 8>(
        &poly[..len],
        |x| f64::from(n.dot(x) - d),
        |a, b, t| a + (b - a) * t as f32,
    );
    *poly = out;
    len
}

/// The footprints of a scene's triangles on a camera's image: what [`Self::nearest`] tests.
#[derive(Clone, Debug)]
pub struct EyeRaster {
    camera: Camera,
    width: u32,
    footprints: Vec<Footprint>,
}

/// A triangle's footprint: the inclusive ranges of pixels its projection may touch, a pixel
/// wider on every side than the projection (rounding), and the projection itself (the
/// clipped triangle's corners on the image, at most 8; none where a corner was lost), whose
/// span on each row is what a row tests.
#[derive(Clone, Copy, Debug)]
struct Footprint {
    tri: u32,
    x: (u32, u32),
    y: (u32, u32),
    corners: [(f32, f32); 8],
    len: usize,
}

impl Footprint {
    /// The inclusive range of pixels of row `y` the projection may touch: its extent over
    /// the row's band `[y, y + 1]` widened by a pixel, a pixel wider each side, within the
    /// footprint's box (all of the box without corners).
    fn span(&self, y: u32) -> Option<(u32, u32)> {
        let (lo_y, hi_y) = (y as f32 - 1.0, y as f32 + 2.0);
        let (mut lo, mut hi) = (f32::INFINITY, -f32::INFINITY);
        let c = &self.corners[..self.len];
        if c.is_empty() {
            return Some(self.x);
        }
        for k in 0..c.len() {
            let (a, b) = (c[k], c[(k + 1) % c.len()]);
            // The part of edge a-b within the band, by its ends.
            let (t0, t1) = if a.1 == b.1 {
                if a.1 < lo_y || a.1 > hi_y {
                    continue;
                }
                (0.0, 1.0)
            } else {
                let ta = (lo_y - a.1) / (b.1 - a.1);
                let tb = (hi_y - a.1) / (b.1 - a.1);
                (ta.min(tb).max(0.0), ta.max(tb).min(1.0))
            };
            if t0 > t1 {
                continue;
            }
            for t in [t0, t1] {
                let x = a.0 + (b.0 - a.0) * t;
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if lo > hi {
            return None; // the projection misses the row
        }
        let a = (lo.floor() - 1.0).max(self.x.0 as f32);
        let b = (hi.floor() + 1.0).min(self.x.1 as f32);
        (a <= b).then_some((a as u32, b as u32))
    }
}

impl EyeRaster {
    /// The footprints of `triangles` (by index) on `camera`'s image. Points closer to the eye
    /// plane than `near` (metres) are clipped away: a hit that near is not seen.
    #[must_use]
    pub fn new<'a>(
        triangles: impl IntoIterator<Item = &'a Triangle>,
        camera: &Camera,
        near: f32,
    ) -> Self {
        let plane = camera.image_plane();
        let (w, h) = (camera.width as f32, camera.height as f32);
        let mut footprints = Vec::new();
        for (i, t) in triangles.into_iter().enumerate() {
            // The corners in the camera's frame, clipped to z >= near and to the view's
            // pyramid widened by two pixels each side (at most 8 corners), so that every
            // corner projects onto the image or just beside it.
            let mut poly = [Vec3::ZERO; 8];
            for (k, p) in t.v.into_iter().enumerate() {
                let r = p - camera.position;
                poly[k] = Vec3::new(r.dot(plane.right), r.dot(plane.up), r.dot(plane.forward));
            }
            let mut len = 3;
            // Half-width and half-height of the widened image at unit distance.
            let hw = plane.half_height * plane.aspect * (1.0 + 4.0 / w);
            let hh = plane.half_height * (1.0 + 4.0 / h);
            let planes = [
                (Vec3::Z, near),
                (Vec3::new(1.0, 0.0, hw), 0.0),
                (Vec3::new(-1.0, 0.0, hw), 0.0),
                (Vec3::new(0.0, 1.0, hh), 0.0),
                (Vec3::new(0.0, -1.0, hh), 0.0),
            ];
            for (n, d) in planes {
                len = clip(&mut poly, len, n, d);
            }
            if len < 3 {
                continue; // wholly behind the eye or outside the view
            }
            let (mut lo, mut hi) = (
                (f32::INFINITY, f32::INFINITY),
                (-f32::INFINITY, -f32::INFINITY),
            );
            let mut corners = [(0.0f32, 0.0f32); 8];
            let mut lost = false;
            for (k, c) in poly[..len].iter().enumerate() {
                let (px, py) = plane.pixel(c.x, c.y, c.z.max(near));
                // Not a number, or far off the image by rounding: the whole image, and the
                // rows test the whole box.
                lost |= !(px.abs() < 4.0 * w + 8.0 && py.abs() < 4.0 * h + 8.0);
                corners[k] = (px, py);
                let (px0, px1) = if px.is_nan() {
                    (-1.0, w + 1.0)
                } else {
                    (px, px)
                };
                let (py0, py1) = if py.is_nan() {
                    (-1.0, h + 1.0)
                } else {
                    (py, py)
                };
                lo = (lo.0.min(px0), lo.1.min(py0));
                hi = (hi.0.max(px1), hi.1.max(py1));
            }
            // Pixels floor(lo) - 1 ..= floor(hi) + 1, within the image.
            let range = |lo: f32, hi: f32, n: f32| -> Option<(u32, u32)> {
                let a = (lo.clamp(-2.0, n + 2.0).floor() - 1.0).max(0.0);
                let b = (hi.clamp(-2.0, n + 2.0).floor() + 1.0).min(n - 1.0);
                (a <= b).then_some((a as u32, b as u32))
            };
            if let (Some(x), Some(y)) = (range(lo.0, hi.0, w), range(lo.1, hi.1, h)) {
                footprints.push(Footprint {
                    tri: i as u32,
                    x,
                    y,
                    corners,
                    len: if lost { 0 } else { len },
                });
            }
        }
        EyeRaster {
            camera: *camera,
            width: camera.width,
            footprints,
        }
    }

    /// The camera whose image the footprints are on.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The inclusive ranges of pixels `(x, y)` that hold every footprint of the triangles
    /// `keep` takes, `None` where none has one: no eye ray outside them can meet those
    /// triangles.
    #[must_use]
    pub(crate) fn bounds_where(
        &self,
        keep: impl Fn(u32) -> bool,
    ) -> Option<((u32, u32), (u32, u32))> {
        self.footprints
            .iter()
            .filter(|f| keep(f.tri))
            .map(|f| (f.x, f.y))
            .reduce(|(ax, ay), (bx, by)| {
                (
                    (ax.0.min(bx.0), ax.1.max(bx.1)),
                    (ay.0.min(by.0), ay.1.max(by.1)),
                )
            })
    }

    /// The nearest hit `(t, triangle)` with `t > 0` of each of `rays`: the eye rays of whole
    /// rows of the image from `first_row` on, `per_pixel` a pixel, row by row and pixel by
    /// pixel; `tri(i)` is triangle `i`. `None` where a ray meets nothing.
    ///
    /// # Panics
    /// If `rays` is not whole rows of `per_pixel` rays a pixel.
    #[must_use]
    pub fn nearest<'a>(
        &self,
        tri: impl Fn(u32) -> &'a Triangle,
        per_pixel: usize,
        first_row: u32,
        rays: &[Ray],
    ) -> Vec<Option<(f32, u32)>> {
        let row = self.width as usize * per_pixel;
        assert!(row > 0 && rays.len() % row == 0, "whole rows of eye rays");
        let rows = (rays.len() / row) as u32;
        let prepared: Vec<WatertightRay> = rays.iter().map(WatertightRay::new).collect();
        let mut best = vec![(f32::INFINITY, u32::MAX); rays.len()];
        let last_row = first_row + rows.max(1) - 1;
        for f in &self.footprints {
            if f.y.1 < first_row || f.y.0 > last_row || rows == 0 {
                continue;
            }
            let t = tri(f.tri);
            for y in f.y.0.max(first_row)..=f.y.1.min(last_row) {
                let Some((x0, x1)) = f.span(y) else {
                    continue;
                };
                let base = (y - first_row) as usize * row;
                let span = base + x0 as usize * per_pixel..base + (x1 as usize + 1) * per_pixel;
                keep_nearest(&prepared[span.clone()], &mut best[span], t, f.tri);
            }
        }
        found(best)
    }

    /// [`Self::nearest`] for rays through a few pixels only: `rays` holds `per_pixel` rays for
    /// each of `pixels` (`(x, y)`, in that order), each of which must pass through its pixel.
    ///
    /// # Panics
    /// If `rays` is not `per_pixel` rays for each pixel.
    #[must_use]
    pub fn nearest_at<'a>(
        &self,
        tri: impl Fn(u32) -> &'a Triangle,
        pixels: &[(u32, u32)],
        per_pixel: usize,
        rays: &[Ray],
    ) -> Vec<Option<(f32, u32)>> {
        assert_eq!(rays.len(), pixels.len() * per_pixel, "rays for each pixel");
        // The listed pixels of each row, as (x, position in `pixels`).
        let mut rows: std::collections::BTreeMap<u32, Vec<(u32, usize)>> = Default::default();
        for (n, &(x, y)) in pixels.iter().enumerate() {
            rows.entry(y).or_default().push((x, n));
        }
        let prepared: Vec<WatertightRay> = rays.iter().map(WatertightRay::new).collect();
        let mut best = vec![(f32::INFINITY, u32::MAX); rays.len()];
        for f in &self.footprints {
            let t = tri(f.tri);
            for (&y, listed) in rows.range(f.y.0..=f.y.1) {
                let Some((x0, x1)) = f.span(y) else {
                    continue;
                };
                for &(x, n) in listed {
                    if x < x0 || x > x1 {
                        continue;
                    }
                    let span = n * per_pixel..(n + 1) * per_pixel;
                    keep_nearest(&prepared[span.clone()], &mut best[span], t, f.tri);
                }
            }
        }
        found(best)
    }
}

/// Tests triangle `t` (index `tri`) against each ray of `rays`, keeping in `best` the nearer
/// hit `(t, triangle)`; the first of two at the same distance keeps it.
#[inline]
fn keep_nearest(rays: &[WatertightRay], best: &mut [(f32, u32)], t: &Triangle, tri: u32) {
    for (w, b) in rays.iter().zip(best) {
        if let Some(hit) = w.intersect(t, 0.0, b.0) {
            if hit < b.0 {
                *b = (hit, tri);
            }
        }
    }
}

/// The hits of [`keep_nearest`]'s table, `None` where a ray met nothing.
fn found(best: Vec<(f32, u32)>) -> Vec<Option<(f32, u32)>> {
    best.into_iter()
        .map(|(t, i)| (i != u32::MAX).then_some((t, i)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Brute force: every triangle against every ray.
    fn brute(tris: &[Triangle], ray: &Ray) -> Option<(f32, u32)> {
        let mut best: Option<(f32, u32)> = None;
        for (i, t) in tris.iter().enumerate() {
            if let Some(h) = t.intersect(ray, 0.0, f32::INFINITY) {
                if best.is_none_or(|b| h < b.0) {
                    best = Some((h, i as u32));
                }
            }
        }
        best
    }

    #[test]
    fn the_footprints_find_what_every_triangle_against_every_ray_finds() {
        // A box around the eye (walls reach behind it, so their footprints are clipped by the
        // eye plane) with a triangle inside, seen from inside and from outside.
        let mut tris = Vec::new();
        let q = |a: Vec3, b: Vec3, c: Vec3, d: Vec3, tris: &mut Vec<Triangle>| {
            tris.push(Triangle::new(a, b, c));
            tris.push(Triangle::new(a, c, d));
        };
        let (lo, hi) = (Vec3::splat(-1.0), Vec3::splat(1.0));
        for axis in 0..3 {
            for side in [lo, hi] {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let corner = |a: f32, b: f32| {
                    let mut p = side;
                    p[u] = a;
                    p[v] = b;
                    p
                };
                q(
                    corner(-1.0, -1.0),
                    corner(1.0, -1.0),
                    corner(1.0, 1.0),
                    corner(-1.0, 1.0),
                    &mut tris,
                );
            }
        }
        tris.push(Triangle::new(
            Vec3::new(-0.3, -0.2, 0.1),
            Vec3::new(0.4, -0.1, -0.2),
            Vec3::new(0.0, 0.5, 0.3),
        ));
        for (position, target, vfov_deg) in [
            (Vec3::new(0.2, 0.1, 0.9), Vec3::new(-0.1, 0.0, -1.0), 70.0),
            (Vec3::new(0.9, 0.8, -0.7), Vec3::new(-1.0, -0.5, 0.2), 70.0),
            (Vec3::new(0.3, 2.5, 3.0), Vec3::ZERO, 70.0),
            // A millimetre from a wall, looking along it, wide: corners beside the eye.
            (
                Vec3::new(0.999, 0.2, 0.1),
                Vec3::new(0.9, -0.3, -1.0),
                150.0,
            ),
        ] {
            let camera = Camera {
                position,
                target,
                up: Vec3::Y,
                vfov_deg,
                width: 37,
                height: 23,
            };
            let raster = EyeRaster::new(&tris, &camera, 1e-6);
            let per_pixel = 2;
            let rays: Vec<Ray> = (0..camera.height)
                .flat_map(|y| (0..camera.width).map(move |x| (x, y)))
                .flat_map(|(x, y)| {
                    [(0.2f32, 0.7f32), (0.9, 0.1)].map(|(jx, jy)| {
                        crate::shade::eye_ray_at(&camera, x as f32 + jx, y as f32 + jy)
                    })
                })
                .collect();
            // Whole image, and in bands of 3 rows (the last short).
            let whole = raster.nearest(|i| &tris[i as usize], per_pixel, 0, &rays);
            let row = camera.width as usize * per_pixel;
            let mut banded = Vec::new();
            for (b, part) in rays.chunks(3 * row).enumerate() {
                banded.extend(raster.nearest(|i| &tris[i as usize], per_pixel, 3 * b as u32, part));
            }
            assert_eq!(whole, banded);
            let mut differ = 0;
            for (ray, got) in rays.iter().zip(&whole) {
                let want = brute(&tris, ray);
                match (got, want) {
                    (None, None) => {}
                    (Some(g), Some(w)) if g.1 == w.1 => assert_eq!(g.0, w.0),
                    // A tie at an edge: the same distance, another name.
                    (Some(g), Some(w)) if (g.0 - w.0).abs() <= 1e-6 * w.0 => differ += 1,
                    _ => panic!("{ray:?}: raster {got:?}, brute force {want:?}"),
                }
            }
            assert!(differ * 100 < rays.len(), "{differ} ties of {}", rays.len());
        }
    }
}
