//! Deterministic sample patterns shared by the kernels that sample continuous directions:
//! the first flight's rays ([`crate::shoot`]), shading's final gather
//! ([`crate::shade::Gather::Final`]) and the direct light of a nearby emitter
//! ([`crate::direct`], by solid angle).
//!
//! Owns pure functions of their arguments (a counter-based generator, a jittered grid, the
//! cosine law), so every strategy, thread count and run draws the same numbers. Knows nothing
//! of the scene.

use glam::{DVec3, Vec3};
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
    JitterCell::new(i, side).point(seed)
}

/// Cell `i` of a jittered `side x side` grid, its parts that do not depend on the seed made
/// once: [`jittered`] for many seeds (the same cell of every pixel).
#[derive(Clone, Copy, Debug)]
pub(crate) struct JitterCell {
    column: f32,
    row: f32,
    side: f32,
    mixed: u64,
}

impl JitterCell {
    /// Cell `i` of a grid of `side` a side.
    pub(crate) fn new(i: usize, side: usize) -> Self {
        JitterCell {
            column: (i % side) as f32,
            row: (i / side) as f32,
            side: side as f32,
            mixed: mix(i as u64),
        }
    }

    /// The jittered point of the cell for `seed`.
    #[inline]
    pub(crate) fn point(self, seed: u64) -> (f32, f32) {
        let z = mix(seed ^ self.mixed);
        let u = (self.column + unit(z)) / self.side;
        let v = (self.row + unit(mix(z))) / self.side;
        (u.min(1.0 - f32::EPSILON), v)
    }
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

/// The directions from a point towards a triangle, as a spherical triangle: sampled uniformly
/// by solid angle (Arvo 1995, "Stratified sampling of spherical triangles"), so that a
/// receiver next to an emitter (a room's corner) integrates its light without the `1 / r^2`
/// of points spread by area.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SphericalTriangle {
    a: DVec3,
    b: DVec3,
    /// The unit tangent at `a` of the great arc towards `c`.
    towards_c: DVec3,
    alpha: f64,
    cos_ab: f64,
    area: f64,
}

impl SphericalTriangle {
    /// The triangle `v` seen from `p`; `None` when it is degenerate seen from there (`p` in
    /// its plane, or a solid angle too small for the construction's precision).
    pub(crate) fn new(p: Vec3, v: &[Vec3; 3]) -> Option<Self> {
        let p = p.as_dvec3();
        let unit = |x: Vec3| (x.as_dvec3() - p).try_normalize();
        let (a, b, c) = (unit(v[0])?, unit(v[1])?, unit(v[2])?);
        // The angle at `x` between the great arcs towards `y` and `z`.
        let tangent = |x: DVec3, y: DVec3| (y - x * x.dot(y)).try_normalize();
        let angle = |x: DVec3, y: DVec3, z: DVec3| -> Option<f64> {
            Some(tangent(x, y)?.dot(tangent(x, z)?).clamp(-1.0, 1.0).acos())
        };
        let alpha = angle(a, b, c)?;
        let area = alpha + angle(b, c, a)? + angle(c, a, b)? - std::f64::consts::PI;
        (area > 1e-6).then_some(Self {
            a,
            b,
            towards_c: tangent(a, c)?,
            alpha,
            cos_ab: a.dot(b),
            area,
        })
    }

    /// Its solid angle, in steradians.
    pub(crate) fn solid_angle(&self) -> f64 {
        self.area
    }

    /// The unit direction for `(u, v)` in the unit square: uniform by solid angle, and the
    /// map keeps strata (a grid over the square is a partition of the triangle into cells of
    /// equal solid angle).
    #[cfg(test)]
    pub(crate) fn sample(&self, u: f64, v: f64) -> DVec3 {
        self.column(u).at(v)
    }

    /// The arc of the directions `sample(u, _)`, for every `v` at the cost of one: a grid of
    /// strata takes its trigonometry once per column instead of once per point.
    pub(crate) fn column(&self, u: f64) -> ArvoColumn {
        let (a, b) = (self.a, self.b);
        let (sin_alpha, cos_alpha) = self.alpha.sin_cos();
        // The sub-triangle A B C' of area u x area: C' on the arc from A to C.
        let (s, t) = (u * self.area - self.alpha).sin_cos();
        let (p, q) = (t - cos_alpha, s + sin_alpha * self.cos_ab);
        let denominator = (q * s + p * t) * sin_alpha;
        let cos_b = if denominator.abs() > 1e-300 {
            (((q * t - p * s) * cos_alpha - q) / denominator).clamp(-1.0, 1.0)
        } else {
            1.0
        };
        let c = a * cos_b + self.towards_c * (1.0 - cos_b * cos_b).max(0.0).sqrt();
        let cos_bc = c.dot(b);
        ArvoColumn {
            b,
            cos_bc,
            tangent: (c - b * cos_bc).try_normalize(),
        }
    }
}

/// The great arc from a spherical triangle's vertex `B` to a point `C'` of its opposite side
/// ([`SphericalTriangle::column`]), sampled uniformly by the cosine of its length.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ArvoColumn {
    b: DVec3,
    cos_bc: f64,
    /// The unit tangent at `B` towards `C'`; `None` where they coincide.
    tangent: Option<DVec3>,
}

impl ArvoColumn {
    /// The direction at fraction `v` of the column's solid angle.
    pub(crate) fn at(&self, v: f64) -> DVec3 {
        let z = 1.0 - v * (1.0 - self.cos_bc);
        match self.tangent {
            Some(t) => (self.b * z + t * (1.0 - z * z).max(0.0).sqrt()).normalize(),
            None => self.b,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether the ray from `p` along unit `w` meets the triangle `v` (Möller-Trumbore).
    fn meets(p: DVec3, w: DVec3, v: &[Vec3; 3]) -> bool {
        let (v0, v1, v2) = (v[0].as_dvec3(), v[1].as_dvec3(), v[2].as_dvec3());
        let (e1, e2) = (v1 - v0, v2 - v0);
        let h = w.cross(e2);
        let det = e1.dot(h);
        let s = p - v0;
        let (b1, q) = (s.dot(h) / det, s.cross(e1));
        let b2 = w.dot(q) / det;
        let t = e2.dot(q) / det;
        let tol = 1e-9;
        b1 >= -tol && b2 >= -tol && b1 + b2 <= 1.0 + tol && t > 0.0
    }

    #[test]
    fn spherical_triangle_samples_cover_it_uniformly_by_solid_angle() {
        let v = [
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 1.0),
        ];
        for p in [
            Vec3::new(0.2, 0.0, 0.3),    // below, facing it
            Vec3::new(0.05, 0.99, 0.02), // all but touching it: near a hemisphere
            Vec3::new(3.0, -2.0, 5.0),   // far and oblique
        ] {
            let st = SphericalTriangle::new(p, &v).unwrap();
            // Solid angle: Van Oosterom and Strackee's closed form.
            let (a, b, c) = (
                v[0].as_dvec3() - p.as_dvec3(),
                v[1].as_dvec3() - p.as_dvec3(),
                v[2].as_dvec3() - p.as_dvec3(),
            );
            let (la, lb, lc) = (a.length(), b.length(), c.length());
            let omega = 2.0
                * a.dot(b.cross(c))
                    .abs()
                    .atan2(la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb);
            assert!(
                (st.solid_angle() - omega).abs() < 1e-9 * omega.max(1.0),
                "at {p}: {} against {omega}",
                st.solid_angle()
            );
            // Every sample is a direction towards the triangle, and the cosine-weighted sum
            // over a stratified grid is the form factor's integral: the triangle's
            // projection on the plane y = 0 below p (exact by Lambert's formula for a plane
            // parallel to the receiver: half the sum of the edges' angles times their normals).
            let side = 300;
            let mut cosine = 0.0;
            for i in 0..side {
                for j in 0..side {
                    let (u, w) = (
                        (i as f64 + 0.5) / side as f64,
                        (j as f64 + 0.5) / side as f64,
                    );
                    let d = st.sample(u, w);
                    assert!((d.length() - 1.0).abs() < 1e-9);
                    assert!(
                        meets(p.as_dvec3(), d, &v),
                        "at {p}: sample ({u}, {w}) misses"
                    );
                    cosine += d.y.abs();
                }
            }
            cosine *= omega / (side * side) as f64;
            let lambert: f64 = [(a, b), (b, c), (c, a)]
                .iter()
                .map(|(x, y)| {
                    let n = x.cross(*y).normalize();
                    x.angle_between(*y) * n.y
                })
                .sum::<f64>()
                .abs()
                * 0.5;
            assert!(
                (cosine - lambert).abs() < 1e-4 * lambert,
                "at {p}: cosine-weighted {cosine}, Lambert {lambert}"
            );
        }
    }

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
