//! The Phong lobe's two primitives (paper section 5.1): its exponent, with integer powers by
//! squaring, and the mirror direction it is centred on.
//!
//! Owns nothing but these; imports nothing of the crate, so that the normalised reflectance
//! ([`crate::reflectance`]) and its reciprocal factors ([`crate::reciprocal`]) both build on it
//! without importing each other.

use glam::Vec3;

/// `c^k` by squaring, inlined: the multiplications of the library's `powi` (compiler-builtins'
/// `__powisf2` / `__powidf2`), in the same order, so the same bits, without a call per term.
macro_rules! powi_inline {
    ($name:ident, $t:ty) => {
        #[inline(always)]
        fn $name(mut c: $t, mut k: u32) -> $t {
            let mut acc = 1.0;
            loop {
                if k & 1 == 1 {
                    acc *= c;
                }
                k >>= 1;
                if k == 0 {
                    return acc;
                }
                c *= c;
            }
        }
    };
}
powi_inline!(powi_inline, f64);
powi_inline!(powi_inline32, f32);

/// A lobe exponent, with a fast path for integers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exponent {
    value: f32,
    integer: Option<i32>,
}

impl Exponent {
    /// Wraps `n` (> 0).
    #[must_use]
    pub fn new(n: f32) -> Self {
        let integer = (n.fract() == 0.0 && n <= 4096.0).then_some(n as i32);
        Exponent { value: n, integer }
    }

    /// The exponent.
    #[must_use]
    pub fn value(self) -> f32 {
        self.value
    }

    /// `c^n` in f64, for `c >= 0` (integer powers by squaring, inlined): the terms of the lobe
    /// sums of [`crate::reflectance::upper_bound`].
    #[inline]
    pub(crate) fn pow64(self, c: f64) -> f64 {
        match self.integer {
            Some(k) if k >= 0 => powi_inline(c, k as u32),
            _ => c.powf(f64::from(self.value)),
        }
    }

    /// The least cosine `c` whose [`Self::lobe`] weight reaches `floor` (0 < `floor` <= 1):
    /// every `c` below it weighs less than `floor`, so a direction can be judged by its
    /// cosine alone. Found by bisection over the f32s of `[0, 1]`, whose bits are ordered as
    /// their values; the weight is non-decreasing in `c` (a product of non-negative factors
    /// each rounded to nearest, or `powf`), so the answer splits them exactly.
    #[must_use]
    pub fn floor_cut(self, floor: f32) -> f32 {
        // lobe(lo) < floor <= lobe(hi) throughout; lobe(1) = 1 for every exponent.
        let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
        if self.lobe(0.0) >= floor {
            return 0.0;
        }
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if self.lobe(f32::from_bits(mid)) < floor {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        f32::from_bits(hi)
    }

    /// `max(0, c)^n`.
    #[inline]
    #[must_use]
    pub fn lobe(self, c: f32) -> f32 {
        if c <= 0.0 {
            0.0
        } else if let Some(k) = self.integer.filter(|&k| k >= 0) {
            powi_inline32(c, k as u32)
        } else {
            c.powf(self.value)
        }
    }
}

/// The mirror direction of travel direction `d` about normal `m`.
#[inline]
#[must_use]
pub fn mirror(d: Vec3, m: Vec3) -> Vec3 {
    d - 2.0 * d.dot(m) * m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_powers_by_squaring_agree_with_powf() {
        for n in [0.0f32, 1.0, 2.0, 7.0, 50.0, 300.0, 4096.0] {
            let e = Exponent::new(n);
            assert_eq!(e.pow64(0.0), if n == 0.0 { 1.0 } else { 0.0 }, "0^{n}");
            for c in [1e-3f64, 0.1, 0.5, 0.9, 0.999, 1.0] {
                let want = c.powf(f64::from(n));
                let got = e.pow64(c);
                assert!(
                    (got - want).abs() <= 1e-12 * want.max(1e-300),
                    "{c}^{n}: {got} against powf {want}"
                );
            }
        }
    }

    #[test]
    fn the_floor_cut_splits_the_cosines_at_the_floor() {
        let floor = 1e-6f32;
        for n in [1.0f32, 2.0, 7.0, 50.0, 51.0, 300.0, 4096.0, 2.5, 287.196_78] {
            let e = Exponent::new(n);
            let cut = e.floor_cut(floor);
            // Independent of the bisection: the cut lies where cos^n meets the floor.
            let analytic = f64::from(floor).powf(1.0 / f64::from(n));
            assert!(
                (f64::from(cut) - analytic).abs() <= 1e-5 * analytic,
                "Ns {n}: cut {cut} against {analytic}"
            );
            assert!(e.lobe(cut) >= floor, "Ns {n}");
            let below = f32::from_bits(cut.to_bits() - 1);
            assert!(e.lobe(below) < floor, "Ns {n}");
            // Every cosine below the cut weighs less than the floor (a dense sweep).
            for i in 0..=100_000u32 {
                let c = below * (i as f32 / 100_000.0);
                assert!(e.lobe(c) < floor, "Ns {n}: {c}^n above the floor");
                assert!(e.lobe(-c) < floor);
            }
        }
        assert_eq!(Exponent::new(0.0).floor_cut(floor), f32::from_bits(1));
    }

    #[test]
    fn inline_powers_are_the_library_powi_bit_for_bit() {
        for k in [0u32, 1, 2, 3, 7, 10, 50, 51, 300, 4096] {
            for i in 0..=200 {
                let c = i as f32 / 200.0;
                let (want, got) = (c.powi(k as i32), powi_inline32(c, k));
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "{c}^{k}: {got} against {want}"
                );
                let c = f64::from(c);
                let (want, got) = (c.powi(k as i32), powi_inline(c, k));
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "{c}^{k}: {got} against {want}"
                );
            }
        }
    }
}
