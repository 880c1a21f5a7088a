//! What a glossy lobe reads from a uniform sky, seen from each viewing direction: the divisor of
//! the continuous BRDF that shading evaluates under the `Conserving` normalisation
//! (docs/design.md sections 5 and 6).
//!
//! Under `Conserving` the balancer's discrete lobe sends out exactly `Ks` of every hit and is
//! reciprocal, so it maps a uniform radiance to itself times `Ks` (the closed furnace).
//! Shading adds direct light by shadow rays and gathers bounced light by rays, weighing both
//! by the continuous BRDF `Ks (n+1)/(2 pi) (wi . r)+^n / (wo . m)` of `Exact`, which reads a
//! uniform radiance as `Ks (n+1)/(n+2)` face on and less towards grazing, where part of the
//! lobe about the eye's mirror direction `r` lies below the surface: a conserving glossy
//! furnace read 2.2% dark on average and 10% at grazing pixels, at every depth. Under
//! `Conserving`, shading divides the lobe instead by
//! `N(wo) = integral over the upper hemisphere of (w . r)+^n (w . m) dw`, which depends on the
//! exponent and on `wo . m` alone, so that `integral f(wi, wo) (wi . m) dwi = Ks` for every
//! eye direction, as the balancer's lobe has it.
//!
//! Owns the integral and its table per exponent; knows nothing of cells, light or scenes.

use crate::lobe::Exponent;
use std::f64::consts::PI;

/// Entries of the table, at `wo . m` = 0, 1/(K-1), ..., 1. `N` is close to linear in
/// `wo . m` (it is `2 pi/(n+2) (wo . m)` where the lobe clears the horizon), so linear
/// interpolation in the cosine is accurate to well under 0.1% (tested).
pub const ENTRIES: usize = 257;

/// Quadrature points of one integral (midpoints in `u = x^(n+1)`, `x = w . r`).
const POINTS: usize = 4096;

/// `N(wo)` for exponent `ns` and `cos_o = wo . m` in [0, 1]: the integral over the upper
/// hemisphere of `(w . r)+^n (w . m)` with `r` the mirror of the eye direction, at angle
/// `acos(cos_o)` from `m`.
///
/// In the lobe's frame, `w = x r + sqrt(1 - x^2) (cos b u + sin b v)` with `u` in the plane
/// of `r` and `m`: `w . m = x c + sqrt(1 - x^2) s cos b` (`c`, `s` the cosine and sine of
/// `r`'s angle to `m`), whose positive part integrates over `b` in closed form, and the
/// substitution `u = x^(n+1)` makes the integrand over `x` smooth.
#[must_use]
pub fn lobe_cosine_integral(ns: Exponent, cos_o: f64) -> f64 {
    let c = cos_o.clamp(0.0, 1.0);
    let s = (1.0 - c * c).sqrt();
    let k = f64::from(ns.value()) + 1.0;
    let mut sum = 0.0;
    for i in 0..POINTS {
        let u = (i as f64 + 0.5) / POINTS as f64;
        let x = u.powf(1.0 / k);
        let (a, b) = (x * c, (1.0 - x * x).max(0.0).sqrt() * s);
        // integral over b of max(0, a + b cos b) db, a >= 0.
        sum += if a >= b {
            2.0 * PI * a
        } else {
            2.0 * (a * (-a / b).acos() + (b * b - a * a).sqrt())
        };
    }
    sum / (POINTS as f64 * k)
}

/// `N` of one exponent at [`ENTRIES`] cosines, read back by linear interpolation.
#[derive(Clone, Debug, PartialEq)]
pub struct LobeAlbedo {
    table: Box<[f64]>,
}

impl LobeAlbedo {
    /// The table of exponent `ns`.
    #[must_use]
    pub fn new(ns: Exponent) -> Self {
        let table = (0..ENTRIES)
            .map(|i| lobe_cosine_integral(ns, i as f64 / (ENTRIES - 1) as f64))
            .collect();
        LobeAlbedo { table }
    }

    /// `N` at `cos_o = wo . m` (clamped to [0, 1]).
    #[inline]
    #[must_use]
    pub fn at(&self, cos_o: f64) -> f64 {
        let x = cos_o.clamp(0.0, 1.0) * (ENTRIES - 1) as f64;
        let i = (x as usize).min(ENTRIES - 2);
        let t = x - i as f64;
        self.table[i] * (1.0 - t) + self.table[i + 1] * t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same integral by brute force over a grid of the upper hemisphere about `m`.
    fn by_grid(n: f32, cos_o: f64) -> f64 {
        let (c, s) = (cos_o, (1.0 - cos_o * cos_o).sqrt());
        let r = [s, 0.0, c]; // m = z
        let (nt, np) = (1500, 3000);
        let mut sum = 0.0;
        for i in 0..nt {
            let th = (i as f64 + 0.5) / nt as f64 * PI / 2.0;
            for j in 0..np {
                let ph = (j as f64 + 0.5) / np as f64 * 2.0 * PI;
                let w = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                let d = w[0] * r[0] + w[1] * r[1] + w[2] * r[2];
                if d > 0.0 {
                    sum += d.powf(f64::from(n)) * w[2] * th.sin();
                }
            }
        }
        sum * (PI / 2.0 / nt as f64) * (2.0 * PI / np as f64)
    }

    #[test]
    fn face_on_the_integral_is_two_pi_over_n_plus_two() {
        for n in [1.0, 10.0, 20.0, 200.0, 2000.0] {
            let got = lobe_cosine_integral(Exponent::new(n), 1.0);
            let want = 2.0 * PI / (f64::from(n) + 2.0);
            // The midpoint rule's error, from the steep start of u^(1/(n+1)), is a few 1e-6.
            assert!(
                (got / want - 1.0).abs() < 1e-5,
                "n {n}: {got} against {want}"
            );
        }
    }

    #[test]
    fn two_clamped_cosines_integrate_to_the_closed_form() {
        // n = 1: the integral of (w . r)+ (w . m)+ over the sphere, r at angle g from m, is
        // (2/3) ((pi - g) cos g + sin g); with r above the surface the lower half adds nothing.
        for c in [0.0, 0.1, 0.37, 0.7, 0.95] {
            let g = f64::acos(c);
            let want = 2.0 / 3.0 * ((PI - g) * c + g.sin());
            let got = lobe_cosine_integral(Exponent::new(1.0), c);
            assert!(
                (got / want - 1.0).abs() < 1e-5,
                "cos {c}: {got} against {want}"
            );
        }
    }

    #[test]
    fn the_quadrature_agrees_with_a_grid_over_the_hemisphere() {
        for (n, c) in [
            (10.0, 0.05),
            (20.0, 0.3),
            (20.0, 0.02),
            (80.0, 0.1),
            (3.5, 0.6),
        ] {
            let got = lobe_cosine_integral(Exponent::new(n), c);
            let want = by_grid(n, c);
            assert!(
                (got / want - 1.0).abs() < 2e-3,
                "n {n} cos {c}: {got} against {want}"
            );
        }
    }

    #[test]
    fn the_table_interpolates_the_integral_between_its_entries() {
        for n in [1.0, 20.0, 500.0] {
            let table = LobeAlbedo::new(Exponent::new(n));
            let mut worst = 0.0f64;
            for i in 0..1000 {
                let c = (i as f64 + 0.37) / 1000.0;
                let exact = lobe_cosine_integral(Exponent::new(n), c);
                worst = worst.max((table.at(c) / exact - 1.0).abs());
            }
            assert!(worst < 1e-3, "n {n}: interpolation off by {worst}");
        }
    }
}
