//! Direct light at a visible point, exactly (issues 13 and 14): shadow rays to stratified,
//! deterministic points of every area emitter and one to every directional light, evaluated
//! with the continuous BRDF of design note section 6.
//!
//! Why: the light field carries an emitter's light from one point per triangle and cell along
//! 192 directions, and a directional light split over the directions next to it, so direct
//! light (the largest part of most pictures) came out as blotches of cell size, streaks, and
//! light leaking past sharp shadow edges (the shadowed side of scene 1's rim). Shading now adds
//! it here, and reads from the field only the light that has bounced at least once
//! ([`crate::shade::Gather::Surface`]).
//!
//! Owns visibility between two points and the direct-light sum. Reads the scene data of
//! [`Transport`]; knows nothing of the light field.

use crate::balance::{SegmentEnd, Transport};
use crate::reflectance::{mirror, Surface};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// Finest stratification of an emitter triangle: `MAX_STRATA^2` points.
pub const MAX_STRATA: usize = 12;

/// Strata per side of an emitter triangle seen from a distance equal to its size (sqrt of its
/// area); more when closer, at least 2.
pub const STRATA_AT_UNIT_DISTANCE: f64 = 4.0;

/// The light sources, as shading sees them.
#[derive(Clone, Debug, Default)]
pub struct DirectLight {
    /// Emitting triangles.
    emitters: Vec<u32>,
    /// Directional lights: unit direction towards the light, irradiance.
    directional: Vec<(Vec3, DVec3)>,
}

impl DirectLight {
    /// The emitters of `tr` and the directional lights (travel direction, irradiance).
    #[must_use]
    pub fn new(tr: &Transport<'_>, directional: &[(Vec3, DVec3)]) -> Self {
        let emitters = (0..tr.facets.len() as u32)
            .filter(|&t| {
                let s = tr.reflectance.surface(tr.facets[t as usize].material);
                s.ke.max_element() > 0.0
            })
            .collect();
        DirectLight {
            emitters,
            directional: directional
                .iter()
                .map(|&(d, e)| (-d.normalize(), e))
                .collect(),
        }
    }

    /// The radiance that direct light reflects towards `to_eye` at `p` on triangle `tri`
    /// (in `leaf`), whose side facing the eye has unit normal `m`, and the direct irradiance
    /// on that side.
    #[must_use]
    pub fn reflected(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
        to_eye: Vec3,
    ) -> (DVec3, DVec3) {
        let s = tr.reflectance.surface(tr.facets[tri as usize].material);
        let (mut l, mut irradiance) = (DVec3::ZERO, DVec3::ZERO);
        for &e in &self.emitters {
            if e == tri {
                continue;
            }
            let f = &tr.facets[e as usize];
            let ke = tr.reflectance.surface(f.material).ke;
            let c = (f.triangle.v[0] + f.triangle.v[1] + f.triangle.v[2]) / 3.0;
            let area = f.triangle.area();
            // Strata by the emitter's size seen from p (its side over the distance).
            if (p - c).dot(f.normal) <= 0.0 {
                continue; // behind the emitting side
            }
            let dist = (c - p).length().max(1e-9) as f64;
            let strata = ((STRATA_AT_UNIT_DISTANCE * area.sqrt() / dist).ceil() as usize)
                .clamp(2, MAX_STRATA);
            let da = area / (strata * strata) as f64;
            // The stratified points give visibility and the glossy lobe; the diffuse part is
            // scaled to the exact unoccluded irradiance (Lambert's polygon formula), so that a
            // receiver close to an emitter (a room's corner) is not under-sampled.
            let (mut seen, mut all) = (0.0f64, 0.0f64);
            let mut glossy = DVec3::ZERO;
            for q in f.triangle.sub_centroids(strata) {
                let d = q - p;
                let r2 = d.length_squared() as f64;
                if r2 <= 0.0 {
                    continue;
                }
                let wi = d.normalize();
                let cos_e = -(wi.dot(f.normal)) as f64;
                let cos_s = wi.dot(m) as f64;
                if cos_e <= 0.0 || cos_s <= 0.0 {
                    continue;
                }
                let w = cos_s * cos_e * da / r2;
                all += w;
                if !self.visible(tr, leaf, tri, p, wi, r2.sqrt() as f32) {
                    continue;
                }
                seen += w;
                glossy += (brdf(s, to_eye, wi, m) - s.kd / PI) * ke * w;
            }
            if all > 0.0 {
                let e = ke * (polygon_irradiance(&f.triangle.v, p, m) * seen / all);
                l += s.kd / PI * e + glossy;
                irradiance += e;
            }
        }
        for &(wi, e) in &self.directional {
            let cos_s = wi.dot(m) as f64;
            if cos_s > 0.0 && self.visible(tr, leaf, tri, p, wi, f32::INFINITY) {
                l += brdf(s, to_eye, wi, m) * e * cos_s;
                irradiance += e * cos_s;
            }
        }
        (l, irradiance)
    }

    /// Whether the segment from `p` (on `tri`, in `leaf`) along unit `dir` for `length`
    /// metres (to the root cube's boundary when infinite) meets no triangle.
    fn visible(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        dir: Vec3,
        length: f32,
    ) -> bool {
        tr.walk_segment(leaf, p, dir, length, Some(tri)) != SegmentEnd::Blocked
    }
}

/// The irradiance at `p` (unit normal `m`) from a polygon of unit radiance, unoccluded:
/// Lambert's formula, `1/2 sum_k angle_k (g_k . m)` over the edges of the polygon clipped to the
/// half-space above `p`.
fn polygon_irradiance(v: &[Vec3; 3], p: Vec3, m: Vec3) -> f64 {
    let m = m.as_dvec3();
    let rel: Vec<DVec3> = v.iter().map(|q| (*q - p).as_dvec3()).collect();
    // Clip to the half-space (x . m) >= 0 (Sutherland-Hodgman, one plane).
    let mut poly: Vec<DVec3> = Vec::with_capacity(4);
    for k in 0..3 {
        let (a, b) = (rel[k], rel[(k + 1) % 3]);
        let (da, db) = (a.dot(m), b.dot(m));
        if da >= 0.0 {
            poly.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            poly.push(a + (b - a) * (da / (da - db)));
        }
    }
    if poly.len() < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let (la, lb) = (a.length(), b.length());
        if la < 1e-12 || lb < 1e-12 {
            continue;
        }
        let (ua, ub) = (a / la, b / lb);
        let c = ua.cross(ub);
        let s = c.length();
        if s < 1e-15 {
            continue;
        }
        let angle = s.atan2(ua.dot(ub));
        sum += angle * (c / s).dot(m);
    }
    0.5 * sum.abs()
}

/// The continuous BRDF `Kd / pi + Ks (n+1)/(2 pi) (wo . r)+^n / (wo . m)`, `r` the mirror of the
/// light's travel direction `-wi` about `m`.
fn brdf(s: &Surface, wo: Vec3, wi: Vec3, m: Vec3) -> DVec3 {
    let mut f = s.kd / PI;
    if s.is_glossy() {
        let co = wo.dot(m) as f64;
        if co > 0.0 {
            let n = s.ns.value() as f64;
            let lobe = s.ns.lobe(wo.dot(mirror(-wi, m))) as f64;
            f += s.ks * ((n + 1.0) / (2.0 * PI) * lobe / co);
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_formula_matches_a_disc_like_limit_and_a_half_space() {
        // A huge triangle covering the whole plane above p: irradiance pi (radiance 1).
        let big = [
            Vec3::new(-1e4, 1.0, -1e4),
            Vec3::new(1e4, 1.0, -1e4),
            Vec3::new(0.0, 1.0, 2e4),
        ];
        let e = polygon_irradiance(&big, Vec3::ZERO, Vec3::Y);
        assert!((e - PI).abs() < 1e-3, "{e}");
        // A small triangle of area a at distance h straight above: about a / h^2.
        let a = 1e-4f32;
        let s = (2.0 * a).sqrt();
        let small = [
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(s, 1.0, 0.0),
            Vec3::new(0.0, 1.0, s),
        ];
        let e = polygon_irradiance(&small, Vec3::ZERO, Vec3::Y);
        assert!((e - a as f64).abs() < 1e-3 * a as f64, "{e}");
        // Below the horizon: nothing.
        let below = big.map(|v| Vec3::new(v.x, -1.0, v.z));
        assert_eq!(polygon_irradiance(&below, Vec3::ZERO, Vec3::Y), 0.0);
    }
}
