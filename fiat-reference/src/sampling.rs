//! Random numbers and the warps the path tracer draws with: a counter-based generator (so an
//! image does not depend on how pixels are split among threads), cosine-weighted hemispheres,
//! points on triangles and orthonormal frames.
//!
//! Owns sampling only; knows nothing of scenes or materials.

use glam::Vec3;

/// SplitMix64's finaliser: a bijective 64-bit hash, used to derive generator states.
#[inline]
#[must_use]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// PCG32 (O'Neill 2014, XSH-RR): small, fast, and good enough for Monte Carlo integration.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
    inc: u64,
}

impl Rng {
    /// A generator for one stream, identified by `keys` (seed, half, pixel, sample...): the
    /// same keys always give the same numbers.
    #[must_use]
    pub fn new(keys: &[u64]) -> Self {
        let h = keys
            .iter()
            .fold(0x853c_49e6_748f_ea9b_u64, |h, &k| mix64(h ^ k));
        let mut r = Rng {
            state: 0,
            inc: (mix64(h ^ 0xda3e_39cb_94b9_5bdb) << 1) | 1,
        };
        r.next_u32();
        r.state = r.state.wrapping_add(h);
        r.next_u32();
        r
    }

    /// The next 32 random bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// A uniform number in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }
}

/// An orthonormal basis (t, b) completing the unit vector `n` (Duff et al. 2017).
#[inline]
#[must_use]
pub fn frame(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// A direction around the unit vector `axis` at polar cosine `cos_theta` and azimuth `phi`.
#[inline]
#[must_use]
pub fn around(axis: Vec3, cos_theta: f32, phi: f32) -> Vec3 {
    let (t, b) = frame(axis);
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    (t * (sin_theta * phi.cos()) + b * (sin_theta * phi.sin()) + axis * cos_theta).normalize()
}

/// A cosine-weighted direction on the hemisphere around `n` (density `cos / pi`).
#[inline]
#[must_use]
pub fn cosine_hemisphere(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    around(n, (1.0 - u1).sqrt(), std::f32::consts::TAU * u2)
}

/// Barycentric weights (1 - u - v, u, v) of a point uniformly distributed over a triangle.
#[inline]
#[must_use]
pub fn uniform_triangle(u1: f32, u2: f32) -> (f32, f32) {
    let s = u1.sqrt();
    (s * (1.0 - u2), s * u2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u32> = (0..4)
            .map(|_| 0)
            .scan(Rng::new(&[1, 2, 3]), |r, _| Some(r.next_u32()))
            .collect();
        let b: Vec<u32> = (0..4)
            .map(|_| 0)
            .scan(Rng::new(&[1, 2, 3]), |r, _| Some(r.next_u32()))
            .collect();
        let c: Vec<u32> = (0..4)
            .map(|_| 0)
            .scan(Rng::new(&[1, 2, 4]), |r, _| Some(r.next_u32()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn uniform_numbers_have_the_right_mean_and_range() {
        let mut r = Rng::new(&[7]);
        let n = 200_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let x = r.uniform();
            assert!((0.0..1.0).contains(&x));
            sum += x as f64;
        }
        assert!((sum / n as f64 - 0.5).abs() < 3e-3);
    }

    #[test]
    fn frames_are_orthonormal() {
        let mut r = Rng::new(&[9]);
        for _ in 0..1000 {
            let n = Vec3::new(r.uniform() - 0.5, r.uniform() - 0.5, r.uniform() - 0.5).normalize();
            let (t, b) = frame(n);
            for (x, y) in [(t, b), (t, n), (b, n)] {
                assert!(x.dot(y).abs() < 1e-5);
            }
            assert!((t.length() - 1.0).abs() < 1e-5 && (b.length() - 1.0).abs() < 1e-5);
        }
    }
}
