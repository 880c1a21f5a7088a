//! Deterministic sample patterns shared by the kernels that sample continuous directions
//! (issue 13): the first flight's rays ([`crate::shoot`]) and shading's final gather
//! ([`crate::shade::Gather::Final`]).
//!
//! Owns pure functions of their arguments (a counter-based generator, a jittered grid, the
//! cosine law), so every strategy, thread count and run draws the same numbers. Knows nothing
//! of the scene.

use glam::Vec3;
use std::f32::consts::PI;

/// SplitMix64: the counter-based generator of the rays' directions (a pure function of the
/// emitter triangle, the sample and the ray, so every strategy and every run shoots the same).
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in [0, 1) from the 24 high bits of `z`.
pub(crate) fn unit(z: u64) -> f32 {
    (z >> 40) as f32 / (1u64 << 24) as f32
}

/// Ray `i` of a jittered `side x side` grid over the unit square, for the sample `seed`.
pub(crate) fn jittered(i: usize, side: usize, seed: u64) -> (f32, f32) {
    let z = mix(seed ^ mix(i as u64));
    let u = ((i % side) as f32 + unit(z)) / side as f32;
    let v = ((i / side) as f32 + unit(mix(z))) / side as f32;
    (u.min(1.0 - f32::EPSILON), v)
}

/// The cosine-distributed direction about unit `n` for `(u, v)` in the unit square (Malley's
/// method: a uniform disc point lifted onto the hemisphere).
pub(crate) fn cosine_direction(n: Vec3, u: f32, v: f32) -> Vec3 {
    let r = u.sqrt();
    let phi = 2.0 * PI * v;
    let (t, b) = n.any_orthonormal_pair();
    let (x, y) = (r * phi.cos(), r * phi.sin());
    let z = (1.0 - u).max(0.0).sqrt();
    (t * x + b * y + n * z).normalize()
}

/// The point of triangle `v` for `(u, v)` in the unit square, uniform by area.
pub(crate) fn triangle_point(v: &[Vec3; 3], a: f32, b: f32) -> Vec3 {
    let r = a.sqrt();
    v[0] * (1.0 - r) + v[1] * (r * (1.0 - b)) + v[2] * (r * b)
}

/// The direction about unit `axis` with density `(n+1)/(2 pi) (w.axis)^n` over the sphere
/// (a Phong lobe) for `(u, v)` in the unit square.
pub(crate) fn lobe_direction(axis: Vec3, n: f32, u: f32, v: f32) -> Vec3 {
    let cos = (1.0 - u).powf(1.0 / (n + 1.0));
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let phi = 2.0 * PI * v;
    let (t, b) = axis.any_orthonormal_pair();
    (t * (sin * phi.cos()) + b * (sin * phi.sin()) + axis * cos).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_directions_have_the_cosine_law_moments() {
        // E[cos] = 2/3 and E[cos^2] = 1/2 under a cosine density, and the tangential mean is 0.
        let n = Vec3::new(0.3, -0.5, 0.8).normalize();
        let side = 200;
        let (mut c1, mut c2, mut t) = (0.0f64, 0.0f64, Vec3::ZERO);
        for i in 0..side * side {
            let (u, v) = jittered(i, side, 7);
            let w = cosine_direction(n, u, v);
            assert!((w.length() - 1.0).abs() < 1e-5);
            let c = w.dot(n) as f64;
            assert!(c >= 0.0);
            c1 += c;
            c2 += c * c;
            t += w - n * w.dot(n);
        }
        let m = (side * side) as f64;
        assert!((c1 / m - 2.0 / 3.0).abs() < 1e-3, "E[cos] = {}", c1 / m);
        assert!((c2 / m - 0.5).abs() < 1e-3, "E[cos^2] = {}", c2 / m);
        assert!((t / m as f32).length() < 1e-3);
    }

    #[test]
    fn lobe_directions_have_the_lobe_moments() {
        // Under the density (n+1)/(2 pi) c^n, E[c] = (n+1)/(n+2) and E[c^2] = (n+1)/(n+3).
        let axis = Vec3::new(-0.2, 0.9, 0.4).normalize();
        let side = 200;
        for n in [1.0f32, 10.0, 30.0] {
            let (mut c1, mut c2) = (0.0f64, 0.0f64);
            for i in 0..side * side {
                let (u, v) = jittered(i, side, 11);
                let w = lobe_direction(axis, n, u, v);
                assert!((w.length() - 1.0).abs() < 1e-5);
                let c = w.dot(axis) as f64;
                c1 += c;
                c2 += c * c;
            }
            let (m, n) = ((side * side) as f64, n as f64);
            assert!(
                (c1 / m - (n + 1.0) / (n + 2.0)).abs() < 1e-3,
                "n {n}: E[c] {}",
                c1 / m
            );
            assert!(
                (c2 / m - (n + 1.0) / (n + 3.0)).abs() < 1e-3,
                "n {n}: E[c^2] {}",
                c2 / m
            );
        }
    }
}
