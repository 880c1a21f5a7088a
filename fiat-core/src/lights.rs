//! Light sources as the light field sees them (docs/design.md section 3): sample points of area
//! emitters, and directional lights split over the direction set.
//!
//! Owns the discretisation of sources. Knows nothing of cells: the solver puts the result into
//! the field with the balancing kernels.

use crate::directions::DirectionSet;
use crate::geometry::Triangle;
use glam::{DMat3, DVec3, Vec3};

/// Splits travel direction `d` over at most three directions of the set, `d = sum_k w_k d_k`
/// with `w_k >= 0`: the three nearest directions whose cone holds `d` (smallest `sum w_k`).
///
/// A directional light of irradiance E along `d` becomes lights of irradiance `E w_k` along
/// each `d_k`. The irradiance on any plane that all of them cross from the same side is then
/// exactly `E |d . n|`, which is what a snapped direction gets wrong by up to the cell's
/// half-angle (a test checks the irradiance on a plane).
#[must_use]
pub fn split_direction(dirs: &DirectionSet, d: Vec3) -> Vec<(usize, f64)> {
    let d = d.as_dvec3().normalize();
    let mut near: Vec<(f64, usize)> = dirs
        .as_slice()
        .iter()
        .enumerate()
        .map(|(i, v)| (v.as_dvec3().dot(d), i))
        .collect();
    near.sort_by(|a, b| b.0.total_cmp(&a.0));
    let near: Vec<usize> = near.iter().take(10).map(|&(_, i)| i).collect();
    if (dirs.get(near[0]).as_dvec3() - d).length() < 1e-9 {
        return vec![(near[0], 1.0)];
    }
    let mut best: Option<(f64, [usize; 3], DVec3)> = None;
    for a in 0..near.len() {
        for b in a + 1..near.len() {
            for c in b + 1..near.len() {
                let idx = [near[a], near[b], near[c]];
                let m = DMat3::from_cols(
                    dirs.get(idx[0]).as_dvec3(),
                    dirs.get(idx[1]).as_dvec3(),
                    dirs.get(idx[2]).as_dvec3(),
                );
                if m.determinant().abs() < 1e-12 {
                    continue;
                }
                let w = m.inverse() * d;
                if w.min_element() < -1e-12 {
                    continue;
                }
                let cost = w.element_sum();
                if best.is_none_or(|(c0, _, _)| cost < c0) {
                    best = Some((cost, idx, w.max(DVec3::ZERO)));
                }
            }
        }
    }
    match best {
        Some((_, idx, w)) => idx
            .iter()
            .zip(w.to_array())
            .filter(|(_, w)| *w > 0.0)
            .map(|(&i, w)| (i, w))
            .collect(),
        // Unreachable for HEALPix sets (ten nearest centres always surround d); snap otherwise.
        None => vec![(near[0], 1.0 / dirs.get(near[0]).as_dvec3().dot(d))],
    }
}

/// Sample points of an emitting triangle with their share of its power (shares sum to 1):
/// the centroids of its `m^2` congruent sub-triangles ([`Triangle::sub_centroids`]),
/// `m = ceil(sqrt(area) / spacing)` capped at `max_m`, and at least `min_m`. Deterministic, and
/// denser for larger triangles.
#[must_use]
pub fn emitter_samples(
    tri: &Triangle,
    spacing: f32,
    max_m: usize,
    min_m: usize,
) -> Vec<(Vec3, f64)> {
    let m = ((tri.area().sqrt() as f32 / spacing).ceil() as usize)
        .clamp(1, max_m.max(1))
        .max(min_m);
    let share = 1.0 / (m * m) as f64;
    let out: Vec<(Vec3, f64)> = tri.sub_centroids(m).map(|p| (p, share)).collect();
    debug_assert_eq!(out.len(), m * m);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::SUPPORTED_DIRECTIONS;

    #[test]
    fn split_reproduces_the_direction_with_positive_weights() {
        let mut seed = 3u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) as f32
        };
        for &count in &SUPPORTED_DIRECTIONS {
            let dirs = DirectionSet::new(count).unwrap();
            for _ in 0..300 {
                let d = Vec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5).normalize();
                let split = split_direction(&dirs, d);
                assert!(split.len() <= 3 && !split.is_empty());
                let sum: DVec3 = split.iter().map(|&(i, w)| dirs.get(i).as_dvec3() * w).sum();
                assert!(
                    (sum - d.as_dvec3()).length() < 1e-5,
                    "D = {count}: {d} -> {sum}"
                );
                assert!(split.iter().all(|&(_, w)| w > 0.0));
            }
        }
    }

    #[test]
    fn samples_cover_the_triangle_evenly() {
        let t = Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y);
        let s = emitter_samples(&t, 0.1, 64, 1);
        let total: f64 = s.iter().map(|x| x.1).sum();
        assert!((total - 1.0).abs() < 1e-12);
        let mean: Vec3 = s.iter().map(|x| x.0).sum::<Vec3>() / s.len() as f32;
        assert!(
            (mean - Vec3::new(1.0 / 3.0, 1.0 / 3.0, 0.0)).length() < 1e-4,
            "{mean}"
        );
        assert!(s
            .iter()
            .all(|(p, _)| p.x >= 0.0 && p.y >= 0.0 && p.x + p.y <= 1.0));
    }
}
