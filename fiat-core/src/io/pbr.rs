//! glTF's metallic-roughness material as FIAT's Kd, Ks, Ns, and back.
//!
//! Owns the mapping and nothing else: the glTF reader ([`super::gltf`]) and writer
//! ([`super::gltf_write`]) both call it. It must not read files.
//!
//! # The mapping
//! glTF describes a surface by its base colour `c`, `metallic` m and perceptual `roughness` r,
//! each in [0, 1] (glTF 2.0 specification, appendix B). A dielectric (m = 0) reflects
//! `F0 = 0.04` of the light specularly at normal incidence and sends the rest, tinted by `c`,
//! into a diffuse layer; a metal (m = 1) reflects `c` specularly and has no diffuse layer. FIAT's
//! material (docs/design.md section 5) is a Lambertian part `Kd` plus a Phong lobe of power `Ks`
//! and exponent `Ns` about the mirror direction. Per channel:
//!
//! - `Ks = m c + (1 - m) F0`
//! - `Kd = (1 - m) (1 - F0) c`
//! - `Ns = (1 / a^2 - 1) / 2` with `a = r^2`, clamped to [[`NS_MIN`], [`NS_MAX`]].
//!
//! `Kd + Ks <= (1 - m)(1 - F0 + F0) + m = 1` whenever `c <= 1`, so a mapped surface never creates
//! power; colours above 1 are clamped first. The exponent matches the width of a microfacet lobe of
//! roughness `a`: a Blinn-Phong distribution of the half vector `cos^n`, `n = 2 / a^2 - 2`
//! (Walter et al. 2007, eq. 30), is about a Phong lobe of the reflected direction with a quarter of
//! that exponent, since the reflected direction turns twice as fast as the half vector. So a rough
//! dielectric (r = 1) is `Kd = 0.96 c`, `Ks = 0.04`, `Ns = 1`: all but Lambertian, and a polished one
//! (r = 0.1) has `Ns` near 5000, clamped to 1000. Fresnel's rise at grazing angles is not modelled:
//! FIAT's lobe has one albedo for every angle.

use glam::Vec3;

/// Specular reflectance of a dielectric at normal incidence (index of refraction 1.5), the
/// value glTF's metallic-roughness model fixes.
pub const DIELECTRIC_F0: f32 = 0.04;

/// The smallest lobe exponent the mapping gives (roughness 1).
pub const NS_MIN: f32 = 1.0;

/// The largest lobe exponent the mapping gives (roughness below about 0.15): narrower lobes than
/// this are finer than any direction set FIAT supports resolves.
pub const NS_MAX: f32 = 1000.0;

/// A glTF metallic-roughness surface, its factors only (textures are not read).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetallicRoughness {
    /// Base colour, linear RGB (`baseColorFactor` without alpha).
    pub base_color: Vec3,
    /// `metallicFactor`, in [0, 1].
    pub metallic: f32,
    /// `roughnessFactor` (perceptual roughness), in [0, 1].
    pub roughness: f32,
}

/// FIAT's reflectance parameters of one surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Phong {
    /// Diffuse albedo per channel.
    pub kd: Vec3,
    /// Specular albedo per channel.
    pub ks: Vec3,
    /// Lobe exponent.
    pub ns: f32,
}

/// Clamps to [0, 1], with NaN read as 0 (the glTF reader rejects NaN before it gets here; this
/// keeps the mapping total).
fn unit(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

impl MetallicRoughness {
    /// The mapping of the module docs: Kd, Ks and Ns of this surface. `Kd + Ks <= 1` per channel.
    #[must_use]
    pub fn to_phong(self) -> Phong {
        let c = Vec3::new(
            unit(self.base_color.x),
            unit(self.base_color.y),
            unit(self.base_color.z),
        );
        let m = unit(self.metallic);
        let r = unit(self.roughness);
        let ks = m * c + Vec3::splat((1.0 - m) * DIELECTRIC_F0);
        let kd = (1.0 - m) * (1.0 - DIELECTRIC_F0) * c;
        let a = r * r;
        let ns = if a <= 0.0 {
            NS_MAX
        } else {
            ((1.0 / (a * a) - 1.0) / 2.0).clamp(NS_MIN, NS_MAX)
        };
        Phong { kd, ks, ns }
    }

    /// A surface whose mapping is close to `phong`, for writing FIAT materials to glTF (the
    /// writer also stores the exact values, which FIAT's reader prefers). Exact for a
    /// grey surface that the mapping can give; a coloured `Ks` beside a `Kd` is matched by its
    /// largest channel.
    #[must_use]
    pub fn from_phong(phong: Phong) -> Self {
        let ks = phong.ks.max_element().max(0.0);
        let kd = phong.kd.max(Vec3::ZERO);
        // ks = m c + (1 - m) F0 and kd = (1 - m)(1 - F0) c, solved for m with c from both.
        let metallic = if kd.max_element() <= 0.0 && ks > 0.0 {
            1.0
        } else if ks <= DIELECTRIC_F0 {
            0.0
        } else {
            // With D = kd / (1 - F0) and c = D / (1 - m), the first equation becomes
            // F0 m^2 + (D + ks - 2 F0) m - (ks - F0) = 0; its root in [0, 1].
            let d = kd.max_element() / (1.0 - DIELECTRIC_F0);
            let b = d + ks - 2.0 * DIELECTRIC_F0;
            let disc = b * b + 4.0 * DIELECTRIC_F0 * (ks - DIELECTRIC_F0);
            unit((disc.sqrt() - b) / (2.0 * DIELECTRIC_F0))
        };
        let base_color = if metallic >= 1.0 {
            phong.ks
        } else {
            kd / ((1.0 - metallic) * (1.0 - DIELECTRIC_F0))
        };
        let base_color = Vec3::new(unit(base_color.x), unit(base_color.y), unit(base_color.z));
        // Invert Ns = (1 / a^2 - 1) / 2: a^2 = 1 / (2 Ns + 1), r = a^(1/2).
        let ns = phong.ns.clamp(NS_MIN, NS_MAX);
        let roughness = if ns <= NS_MIN {
            1.0
        } else {
            (1.0 / (2.0 * ns + 1.0)).sqrt().sqrt()
        };
        MetallicRoughness {
            base_color,
            metallic,
            roughness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rough_dielectric_is_all_but_lambertian() {
        let p = MetallicRoughness {
            base_color: Vec3::new(0.8, 0.5, 0.2),
            metallic: 0.0,
            roughness: 1.0,
        }
        .to_phong();
        assert!((p.kd - Vec3::new(0.768, 0.48, 0.192)).abs().max_element() < 1e-6);
        assert_eq!(p.ks, Vec3::splat(0.04));
        assert_eq!(p.ns, NS_MIN);
    }

    #[test]
    fn smoother_surfaces_have_narrower_lobes_up_to_the_cap() {
        let ns = |r: f32| {
            MetallicRoughness {
                base_color: Vec3::ONE,
                metallic: 1.0,
                roughness: r,
            }
            .to_phong()
            .ns
        };
        // r = 0.5: a = 0.25, 1 / a^2 = 16, Ns = 7.5.
        assert!((ns(0.5) - 7.5).abs() < 1e-4);
        assert!(ns(0.3) > ns(0.5));
        assert_eq!(ns(0.1), NS_MAX);
        assert_eq!(ns(0.0), NS_MAX);
    }

    #[test]
    fn a_metal_has_no_diffuse_part_and_reflects_its_colour() {
        let p = MetallicRoughness {
            base_color: Vec3::new(0.9, 0.6, 0.3),
            metallic: 1.0,
            roughness: 0.4,
        }
        .to_phong();
        assert_eq!(p.kd, Vec3::ZERO);
        assert_eq!(p.ks, Vec3::new(0.9, 0.6, 0.3));
    }

    #[test]
    fn the_inverse_is_exact_for_dielectrics_and_metals() {
        for mr in [
            MetallicRoughness {
                base_color: Vec3::new(0.7, 0.1, 0.1),
                metallic: 0.0,
                roughness: 1.0,
            },
            MetallicRoughness {
                base_color: Vec3::new(0.2, 0.5, 0.9),
                metallic: 0.0,
                roughness: 0.5,
            },
            MetallicRoughness {
                base_color: Vec3::new(0.9, 0.6, 0.3),
                metallic: 1.0,
                roughness: 0.3,
            },
        ] {
            let back = MetallicRoughness::from_phong(mr.to_phong());
            assert!((back.base_color - mr.base_color).abs().max_element() < 1e-5);
            assert!(
                (back.metallic - mr.metallic).abs() < 1e-5,
                "{back:?} {mr:?}"
            );
            assert!(
                (back.roughness - mr.roughness).abs() < 1e-4,
                "{back:?} {mr:?}"
            );
        }
    }

    proptest::proptest! {
        #[test]
        fn a_mapped_surface_never_creates_power(
            r in -0.5f32..1.5, g in -0.5f32..1.5, b in -0.5f32..1.5,
            m in -0.5f32..1.5, rough in -0.5f32..1.5,
        ) {
            let p = MetallicRoughness {
                base_color: Vec3::new(r, g, b),
                metallic: m,
                roughness: rough,
            }
            .to_phong();
            let sum = p.kd + p.ks;
            proptest::prop_assert!(sum.max_element() <= 1.0 + 1e-6, "{p:?}");
            proptest::prop_assert!(p.kd.min_element() >= 0.0 && p.ks.min_element() >= 0.0);
            proptest::prop_assert!((NS_MIN..=NS_MAX).contains(&p.ns));
            let m = crate::scene::Material::glossy("p", p.kd, p.ks, p.ns);
            proptest::prop_assert!(m.validate().is_ok());
        }
    }
}
