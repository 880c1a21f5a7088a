//! The continuous reflectance model of docs/design.md section 5, as a BRDF: evaluation, sampling
//! and density, in the form a path tracer needs.
//!
//! `f(wo, wi) = Kd / pi + Ks (n+1)/(2 pi) (wo . r)+^n / (wo . m)`, `r` the mirror of the light's
//! travel direction `-wi` about `m`, the normal on the side of `wo`. Two-sided, as FIAT's
//! surfaces are: light reflects on the side it arrives from and nothing is transmitted. This is
//! the model FIAT's discrete reflectance approximates; none of FIAT's tables (direction set,
//! Pu, normalisation) is used here.

use crate::sampling::{around, cosine_hemisphere};
use fiat_core::Material;
use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, TAU};

/// The mirror image of `w` about the unit normal `m` (both pointing away from the surface).
#[inline]
#[must_use]
pub fn reflect(w: Vec3, m: Vec3) -> Vec3 {
    2.0 * w.dot(m) * m - w
}

/// Luminance weights (Rec. 709), used to choose between the lobes.
fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// A material's BRDF at one shading point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Brdf {
    /// Diffuse albedo.
    pub kd: Vec3,
    /// Specular albedo.
    pub ks: Vec3,
    /// Lobe exponent.
    pub ns: f32,
    /// Probability of sampling the diffuse lobe (the rest samples the specular one).
    diffuse_pick: f32,
}

/// A sampled incoming direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The direction light comes from (away from the surface).
    pub wi: Vec3,
    /// `f(wo, wi)`.
    pub f: Vec3,
    /// Density of `wi` in solid angle.
    pub pdf: f32,
}

impl Brdf {
    /// The BRDF of `m`.
    #[must_use]
    pub fn new(m: &Material) -> Self {
        let (d, s) = (luminance(m.kd).max(0.0), luminance(m.ks).max(0.0));
        let diffuse_pick = if d + s > 0.0 { d / (d + s) } else { 1.0 };
        Brdf {
            kd: m.kd,
            ks: m.ks,
            ns: m.ns,
            diffuse_pick,
        }
    }

    /// Whether the surface reflects nothing.
    #[must_use]
    pub fn is_black(&self) -> bool {
        self.kd.max_element() <= 0.0 && self.ks.max_element() <= 0.0
    }

    fn lobe(&self, c: f32) -> f32 {
        if c > 0.0 {
            (self.ns + 1.0) / TAU * c.powf(self.ns)
        } else {
            0.0
        }
    }

    /// `f(wo, wi)` at a point with unit normal `m` facing `wo`; zero if `wi` is below it.
    #[must_use]
    pub fn eval(&self, wo: Vec3, wi: Vec3, m: Vec3) -> Vec3 {
        let (co, ci) = (wo.dot(m), wi.dot(m));
        if co <= 0.0 || ci <= 0.0 {
            return Vec3::ZERO;
        }
        let mut f = self.kd * FRAC_1_PI;
        if self.ks.max_element() > 0.0 {
            f += self.ks * (self.lobe(wo.dot(reflect(wi, m))) / co);
        }
        f
    }

    /// The density [`Self::sample`] draws `wi` with.
    #[must_use]
    pub fn pdf(&self, wo: Vec3, wi: Vec3, m: Vec3) -> f32 {
        let diffuse = wi.dot(m).max(0.0) * FRAC_1_PI;
        let specular = self.lobe(wi.dot(reflect(wo, m)));
        self.diffuse_pick * diffuse + (1.0 - self.diffuse_pick) * specular
    }

    /// A direction drawn from the mixture of a cosine hemisphere and the lobe around `wo`'s
    /// mirror, with density [`Self::pdf`] over the whole sphere (the lobe's draws may fall
    /// below the surface).
    #[must_use]
    pub fn draw(&self, wo: Vec3, m: Vec3, u: [f32; 3]) -> Vec3 {
        if u[0] < self.diffuse_pick {
            cosine_hemisphere(m, u[1], u[2])
        } else {
            let cos = u[1].powf(1.0 / (self.ns + 1.0));
            around(reflect(wo, m), cos, TAU * u[2])
        }
    }

    /// [`Self::draw`] with the BRDF's value and density. `None` when the draw falls below the
    /// surface (its contribution is zero).
    #[must_use]
    pub fn sample(&self, wo: Vec3, m: Vec3, u: [f32; 3]) -> Option<Sample> {
        let wi = self.draw(wo, m, u);
        if wi.dot(m) <= 0.0 {
            return None;
        }
        let pdf = self.pdf(wo, wi, m);
        (pdf > 0.0).then(|| Sample {
            wi,
            f: self.eval(wo, wi, m),
            pdf,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;
    use std::f64::consts::PI;

    fn glossy(ns: f32) -> Brdf {
        Brdf::new(&Material::glossy(
            "g",
            Vec3::splat(0.3),
            Vec3::splat(0.6),
            ns,
        ))
    }

    /// Bins of the sphere in (cos theta, phi) about the z axis: equal area each.
    const NT: usize = 20;
    const NP: usize = 40;
    fn bin(w: Vec3) -> usize {
        let t = (((w.z + 1.0) * 0.5 * NT as f32) as usize).min(NT - 1);
        let p = ((w.y.atan2(w.x) / std::f32::consts::TAU + 0.5) * NP as f32) as usize;
        t * NP + p.min(NP - 1)
    }

    /// The chi-square test of pbrt-v4's BSDF tests: directions drawn by `sample` binned on
    /// the sphere, against the counts that integrating `pdf` over each bin predicts.
    fn chi_square(drawn: &Brdf, b: &Brdf, wo: Vec3) -> (f64, usize) {
        let m = Vec3::Z;
        let n = 400_000;
        let mut counts = vec![0.0f64; NT * NP];
        let mut r = Rng::new(&[b.ns.to_bits() as u64, wo.x.to_bits() as u64]);
        for _ in 0..n {
            let u = [r.uniform(), r.uniform(), r.uniform()];
            let w = drawn.draw(wo, m, u);
            if let Some(s) = drawn.sample(wo, m, u) {
                assert!((s.pdf - drawn.pdf(wo, s.wi, m)).abs() <= 1e-4 * s.pdf);
                assert_eq!(s.wi, w);
            }
            counts[bin(w)] += 1.0;
        }
        // Expected counts: the pdf integrated over each bin by a fine midpoint rule.
        let sub = 16;
        let mut expect = vec![0.0f64; NT * NP];
        let cell = 2.0 / (NT * sub) as f64 * (2.0 * PI) / (NP * sub) as f64;
        for it in 0..NT * sub {
            let z = -1.0 + (it as f64 + 0.5) * 2.0 / (NT * sub) as f64;
            for ip in 0..NP * sub {
                let phi = -PI + (ip as f64 + 0.5) * 2.0 * PI / (NP * sub) as f64;
                let s = (1.0 - z * z).sqrt();
                let w = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32);
                expect[bin(w)] += b.pdf(wo, w, m) as f64 * cell * n as f64;
            }
        }
        // Bins expecting fewer than 5 draws are pooled, as in pbrt-v4.
        let (mut chi, mut dof, mut pool_o, mut pool_e) = (0.0, 0usize, 0.0, 0.0);
        for (o, e) in counts.iter().zip(&expect) {
            if *e < 5.0 {
                pool_o += o;
                pool_e += e;
            } else {
                chi += (o - e) * (o - e) / e;
                dof += 1;
            }
        }
        if pool_e > 5.0 {
            chi += (pool_o - pool_e) * (pool_o - pool_e) / pool_e;
            dof += 1;
        }
        (chi, dof.saturating_sub(1))
    }

    #[test]
    fn sampling_matches_the_density_chi_square() {
        for ns in [1.0, 10.0, 50.0] {
            for wo in [
                Vec3::Z,
                Vec3::new(0.6, 0.0, 0.8),
                Vec3::new(0.95, 0.1, 0.2).normalize(),
            ] {
                let (chi, dof) = chi_square(&glossy(ns), &glossy(ns), wo);
                // Wilson-Hilferty: the 1e-3 tail of chi-square(dof), about dof + 4.4 sqrt(2 dof).
                let limit = dof as f64 + 4.4 * (2.0 * dof as f64).sqrt();
                assert!(
                    chi < limit,
                    "n {ns}, wo {wo}: chi2 {chi:.0} over {dof} dof, limit {limit:.0}"
                );
            }
        }
    }

    #[test]
    fn a_wrong_density_fails_the_chi_square() {
        // The test must catch a sampler that disagrees with its density: draw from n = 20,
        // predict with n = 16.
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let (chi, dof) = chi_square(&glossy(20.0), &glossy(16.0), wo);
        let limit = dof as f64 + 4.4 * (2.0 * dof as f64).sqrt();
        assert!(
            chi > 2.0 * limit,
            "chi2 {chi:.0} over {dof} dof should fail"
        );
    }

    #[test]
    fn density_integrates_to_one_and_albedo_is_at_most_kd_plus_ks() {
        let b = glossy(20.0);
        let m = Vec3::Z;
        for wo in [Vec3::Z, Vec3::new(0.5, 0.0, 0.866)] {
            let (mut pdf, mut albedo) = (0.0f64, 0.0f64);
            // Midpoint rule in (z, phi) over the whole sphere: equal-area cells.
            let k = 1000;
            for it in 0..2 * k {
                let z = -1.0 + (it as f64 + 0.5) / k as f64;
                for ip in 0..2 * k {
                    let phi = (ip as f64 + 0.5) * PI / k as f64;
                    let s = (1.0 - z * z).sqrt();
                    let w = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32);
                    let da = (1.0 / k as f64) * (PI / k as f64);
                    pdf += b.pdf(wo, w, m) as f64 * da;
                    albedo += b.eval(wo, w, m).x as f64 * z.max(0.0) * da;
                }
            }
            assert!((pdf - 1.0).abs() < 2e-3, "pdf integrates to {pdf}");
            assert!(albedo <= 0.9 + 2e-3 && albedo > 0.85, "albedo {albedo}");
        }
    }
}
