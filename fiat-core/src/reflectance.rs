//! The normalised local illumination model (paper sections 5.1 and 6, docs/design.md section 5):
//! discrete lobe weights, the precomputed upper bound Pu, and `PowerCalc`.
//!
//! Owns the per-material constants and the normalisation modes. Knows nothing of cells or beams:
//! it maps (incoming power, normal, mirror direction) to the power of each outgoing direction.

use crate::directions::{DirectionSet, SUPPORTED_DIRECTIONS};
pub use crate::lobe::{mirror, Exponent};
use crate::lobe_albedo::LobeAlbedo;
use crate::lobe_sums::LobeSums;
use crate::scene::Material;
use glam::{DVec3, Vec3};

/// How the discrete lobes are normalised so that no hit sends out more than arrives.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Normalisation {
    /// Serial FIAT: scale by `1 / sum_i w_i` computed at each hit. Sends out exactly `Kd + Ks`
    /// of the power, less the part of the specular lobe below the horizon. Loses nothing.
    #[default]
    Exact,
    /// Sends out exactly `Kd + Ks` of the power at every hit: nothing is clipped by the horizon,
    /// so only `1 - Kd - Ks` is absorbed (the furnace test's normalisation). The specular lobe
    /// is also reciprocal: the weight of outgoing direction `b` is `(d_b . r)+^n (d_b . m) t_b`
    /// with the factors `t` of [`crate::reciprocal`] for the side's normal, normalised per hit
    /// over the directions above the surface. A lobe both conserving and reciprocal maps a
    /// uniform field to itself times `Ks`, so the closed furnace comes out uniform.
    Conserving,
    /// The parallel paper: scale by `1 / Pu(n)`, the precomputed discrete upper bound, so a thread
    /// that owns only some directions can normalise alone. Never creates power; loses
    /// `1 - sum_i w_i / Pu(n)` of each lobe, booked as normalisation loss.
    UpperBound,
}

impl Normalisation {
    /// The kebab-case name used on command lines and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Normalisation::Exact => "exact",
            Normalisation::Conserving => "conserving",
            Normalisation::UpperBound => "upper-bound",
        }
    }
}

impl std::fmt::Display for Normalisation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Normalisation {
    type Err = crate::FiatError;

    /// Parses the kebab-case [`Normalisation::name`].
    fn from_str(s: &str) -> crate::Result<Self> {
        [
            Normalisation::Exact,
            Normalisation::Conserving,
            Normalisation::UpperBound,
        ]
        .into_iter()
        .find(|n| n.name() == s)
        .ok_or_else(|| crate::FiatError::InvalidOption {
            field: "normalisation",
            value: s.to_owned(),
            bound: "must be exact, conserving or upper-bound".to_owned(),
        })
    }
}

/// A material as the balancer sees it: albedos in f64, exponent, and its Pu.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Diffuse albedo.
    pub kd: DVec3,
    /// Specular albedo.
    pub ks: DVec3,
    /// Lobe exponent.
    pub ns: Exponent,
    /// `Pu(ns)` for this direction set, where the material has a lobe and the mode is
    /// [`Normalisation::UpperBound`], the one mode that reads it (`None` otherwise: `Exact` and
    /// `Conserving` normalise by the sums themselves, and the search costs as much as a
    /// hundred balances of a small scene).
    pub pu: Option<f64>,
    /// Emitted radiance.
    pub ke: DVec3,
}

impl Surface {
    /// Whether the material has a specular lobe.
    #[inline]
    #[must_use]
    pub fn is_glossy(&self) -> bool {
        self.ks.max_element() > 0.0
    }
}

/// The lobe weights of outgoing direction `w` for a hit with normal `m` (facing the light) and
/// mirror direction `r`: `(w.m)+` (diffuse) and `(w.r)+^n` (specular).
#[inline]
#[must_use]
pub fn lobe_weights(w: Vec3, m: Vec3, r: Vec3, ns: Exponent) -> (f32, f32) {
    (w.dot(m).max(0.0), ns.lobe(w.dot(r)))
}

/// `PowerCalc`: the power sent into a direction with weights (`wd`, `ws`), given the hit's
/// scaled albedos (`P Kd S_d`, `P Ks S_s`).
#[inline]
#[must_use]
pub fn power_calc(scales: &Scales, wd: f32, ws: f32) -> DVec3 {
    scales.diffuse * wd as f64 + scales.specular * ws as f64
}

/// The per-hit factors of `PowerCalc`: `P Kd S_d` and `P Ks S_s`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Scales {
    /// Diffuse factor, per channel.
    pub diffuse: DVec3,
    /// Specular factor, per channel.
    pub specular: DVec3,
}

/// `sum_i max(0, d_i . axis)^n` over the direction set, in f64.
#[must_use]
pub fn lobe_sum(dirs: &[Vec3], axis: Vec3, ns: Exponent) -> f64 {
    dirs.iter().map(|d| ns.lobe(d.dot(axis)) as f64).sum()
}

/// `sum_i max(0, d_i . axis)^n` over the directions whose cosine `d_i . axis` is below `cut`
/// (the far tail of a lobe about `axis`, [`Exponent::floor_cut`]), in f64, in the set's order.
#[must_use]
pub fn tail_sum(dirs: &[Vec3], axis: Vec3, ns: Exponent, cut: f32) -> f64 {
    dirs.iter()
        .map(|d| d.dot(axis))
        .filter(|&c| c < cut)
        .map(|c| ns.lobe(c) as f64)
        .sum()
}

/// `Pu(n) = max over unit r of sum_i max(0, d_i . r)^n`: the tight discrete upper bound of
/// docs/design.md section 5 (the paper's printed `2 pi Int cos^n` bounds the continuous integral).
///
/// Found by evaluating a HEALPix grid four times finer than the set (twice for D >= 3072) and the
/// directions themselves, then climbing from the best eight by the fixed-point iteration
/// `r <- grad / |grad|`, which never decreases a convex function on the sphere. The result is
/// widened by 1e-6 relative to cover f32 rounding of the weights used at hits.
#[must_use]
pub fn upper_bound(dirs: &DirectionSet, n: f32) -> f64 {
    let d64: Vec<DVec3> = dirs.as_slice().iter().map(|d| d.as_dvec3()).collect();
    let ns = Exponent::new(n);
    // The gradient's terms, c^(n-1) for c > 0.
    let below = Exponent::new(n - 1.0);
    let eval = |r: DVec3| -> f64 { d64.iter().map(|d| ns.pow64(d.dot(r).max(0.0))).sum() };
    let factor = if dirs.len() >= *SUPPORTED_DIRECTIONS.last().unwrap_or(&3072) {
        2
    } else {
        4
    };
    let fine = dirs.nside() * factor;
    let mut cands: Vec<(f64, DVec3)> = crate::directions::healpix_centres(fine)
        .into_iter()
        .chain(d64.iter().copied())
        .map(|r| (eval(r), r))
        .collect();
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut best = cands[0].0;
    for &(_, start) in cands.iter().take(8) {
        let mut r = start;
        let mut f = eval(r);
        for _ in 0..500 {
            let g: DVec3 = d64
                .iter()
                .map(|d| {
                    let c = d.dot(r);
                    if c > 0.0 {
                        *d * below.pow64(c)
                    } else {
                        DVec3::ZERO
                    }
                })
                .sum();
            let next = g.normalize_or(r);
            let fnext = eval(next);
            if fnext <= f * (1.0 + 1e-15) {
                break;
            }
            r = next;
            f = fnext;
        }
        best = best.max(f);
    }
    best * (1.0 + 1e-6)
}

/// `1 / Pu`, the scale of `UpperBound`, from a Pu that [`Reflectance::new`] computed for that
/// mode (for every lobe it reads).
fn bound(pu: Option<f64>) -> f64 {
    debug_assert!(pu.is_some(), "UpperBound reads a Pu it computed");
    pu.map_or(0.0, f64::recip)
}

/// The specular lobe weight (`cos^Ns` of the angle to the mirror direction, at most 1) below
/// which a glossy arrival's specular part sends nothing into a direction: the power is booked
/// with the lobe clipped by the horizon (absorbed). At Ns = 50 the floor lies 40 degrees from
/// the mirror direction, and the far tail holds under 1e-5 of the lobe.
pub const LOBE_FLOOR: f32 = 1e-6;

/// The reflectance of every material of a scene for one direction set and normalisation mode,
/// with Pu precomputed once per distinct exponent.
#[derive(Clone, Debug)]
pub struct Reflectance {
    mode: Normalisation,
    surfaces: Vec<Surface>,
    /// `Pu(1)`, with `UpperBound` only (as [`Surface::pu`]).
    pu_diffuse: Option<f64>,
    /// Reciprocal lobe factors (`Conserving` only), D per (side normal, exponent), back to back.
    lobes: Vec<f32>,
    /// Which (normal bits, exponent bits) each block of `lobes` belongs to.
    lobe_of: std::collections::HashMap<([u32; 3], u32), u32>,
    /// D, the length of one block of `lobes`.
    directions: usize,
    /// Per material, the divisor of its continuous glossy lobe as shading reads it
    /// (`Conserving` and glossy only; see [`crate::lobe_albedo`]).
    reading: Vec<Option<LobeAlbedo>>,
    /// The specular lobe sums of `Exact`, per glossy side and incoming direction.
    sums: LobeSums,
    /// Per material, the cosine to the mirror direction below which its lobe weighs less
    /// than [`LOBE_FLOOR`] ([`Exponent::floor_cut`]; 0 for a material that is not glossy).
    cuts: Vec<f32>,
}

/// The lobe id of a side that needs no reciprocal factors.
pub const NO_LOBE: u32 = u32::MAX;

impl Reflectance {
    /// Precomputes the model for `materials` (already validated).
    #[must_use]
    pub fn new(materials: &[Material], dirs: &DirectionSet, mode: Normalisation) -> Self {
        let mut cache: Vec<(f32, f64)> = Vec::new();
        let mut pu_of = |n: f32| -> Option<f64> {
            if mode != Normalisation::UpperBound {
                return None;
            }
            if let Some(&(_, pu)) = cache.iter().find(|(m, _)| *m == n) {
                return Some(pu);
            }
            let pu = upper_bound(dirs, n);
            cache.push((n, pu));
            Some(pu)
        };
        let pu_diffuse = pu_of(1.0);
        let surfaces = materials
            .iter()
            .map(|m| Surface {
                kd: m.kd.as_dvec3(),
                ks: m.ks.as_dvec3(),
                ns: Exponent::new(m.ns),
                pu: if m.ks.max_element() > 0.0 {
                    pu_of(m.ns)
                } else {
                    None
                },
                ke: m.ke.as_dvec3(),
            })
            .collect::<Vec<Surface>>();
        let surfaces_cuts = surfaces
            .iter()
            .map(|s| {
                if s.is_glossy() {
                    s.ns.floor_cut(LOBE_FLOOR)
                } else {
                    0.0
                }
            })
            .collect();
        let mut tables: Vec<(f32, LobeAlbedo)> = Vec::new();
        let reading = surfaces
            .iter()
            .map(|s| {
                if mode != Normalisation::Conserving || !s.is_glossy() {
                    return None;
                }
                let n = s.ns.value();
                if let Some((_, t)) = tables.iter().find(|(m, _)| *m == n) {
                    return Some(t.clone());
                }
                let t = LobeAlbedo::new(s.ns);
                tables.push((n, t.clone()));
                Some(t)
            })
            .collect();
        Reflectance {
            mode,
            surfaces,
            pu_diffuse,
            lobes: Vec::new(),
            lobe_of: std::collections::HashMap::new(),
            directions: dirs.len(),
            reading,
            sums: LobeSums::new(dirs.len()),
            cuts: surfaces_cuts,
        }
    }

    /// The id of the kept specular lobe sums of `material` on a side with unit normal `m`
    /// (shared by every side with the same normal and exponent), or [`NO_LOBE`] where none
    /// are kept (not `Exact`, or the material is not glossy).
    pub fn side_sums(&mut self, material: u32, m: Vec3) -> u32 {
        let s = &self.surfaces[material as usize];
        if self.mode != Normalisation::Exact || !s.is_glossy() {
            return NO_LOBE;
        }
        self.sums.side(m, s.ns.value().to_bits())
    }

    /// `lobe_sum(dirs, r, Ns)` of `material` for a hit on a side whose kept sums are `sums`
    /// ([`Self::side_sums`]), arriving along direction `dir` of the set (`r` its mirror
    /// direction): read from the table, computed there on first use; with it, where the
    /// table keeps it, the lobe's far tail ([`tail_sum`] below [`Self::floor_cut`]).
    #[inline]
    pub(crate) fn specular_sum(
        &self,
        dirs: &[Vec3],
        material: u32,
        sums: u32,
        dir: usize,
        r: Vec3,
    ) -> (f64, Option<f64>) {
        let ns = self.surfaces[material as usize].ns;
        if sums == NO_LOBE {
            return (lobe_sum(dirs, r, ns), None);
        }
        let cut = self.floor_cut(material);
        let (sum, tail) = self.sums.get_or_compute(sums, dir, || {
            (lobe_sum(dirs, r, ns), tail_sum(dirs, r, ns, cut))
        });
        (sum, Some(tail))
    }

    /// The cosine to the mirror direction below which `material`'s lobe weighs less than
    /// [`LOBE_FLOOR`] (0 where it is not glossy).
    #[inline]
    #[must_use]
    pub fn floor_cut(&self, material: u32) -> f32 {
        self.cuts[material as usize]
    }

    /// Bytes the kept lobe sums hold ([`Self::side_sums`]).
    #[must_use]
    pub fn sums_bytes(&self) -> u64 {
        self.sums.bytes()
    }

    /// Frees the slack the tables of [`Self::side_lobe`] and [`Self::side_sums`] grew with:
    /// called once every side is added ([`crate::kernel::Facet::prepare`]).
    pub fn shrink_to_fit(&mut self) {
        self.lobes.shrink_to_fit();
        self.sums.shrink_to_fit();
    }

    /// The id of the reciprocal lobe factors of `material` on a side with unit normal `m`,
    /// computed on first use and shared by every side with the same normal and exponent; or
    /// [`NO_LOBE`] where none are needed (not `Conserving`, or the material is not glossy).
    pub fn side_lobe(&mut self, dirs: &DirectionSet, material: u32, m: Vec3) -> u32 {
        let s = &self.surfaces[material as usize];
        if self.mode != Normalisation::Conserving || !s.is_glossy() {
            return NO_LOBE;
        }
        let key = (
            [m.x.to_bits(), m.y.to_bits(), m.z.to_bits()],
            s.ns.value().to_bits(),
        );
        if let Some(&id) = self.lobe_of.get(&key) {
            return id;
        }
        let id = (self.lobes.len() / self.directions) as u32;
        self.lobes
            .extend(crate::reciprocal::lobe_factors(dirs.as_slice(), m, s.ns));
        self.lobe_of.insert(key, id);
        id
    }

    /// The reciprocal factors with id `id` (one per direction), or `None` for [`NO_LOBE`].
    #[inline]
    #[must_use]
    pub fn lobe_factors(&self, id: u32) -> Option<&[f32]> {
        if id == NO_LOBE {
            return None;
        }
        let start = id as usize * self.directions;
        self.lobes.get(start..start + self.directions)
    }

    /// The continuous BRDF of `material` that shading evaluates (docs/design.md section 6),
    /// for light arriving from direction `wi` and leaving towards `wo` on the side of unit
    /// normal `m`: `Kd / pi + Ks (n+1)/(2 pi) (wo . r)+^n / (wo . m)`, `r` the mirror of the
    /// light's travel direction `-wi` about `m`. Under `Conserving` the glossy lobe is divided
    /// instead by its integral against the cosine seen from `wo` ([`crate::lobe_albedo`]):
    /// `Ks (wo . r)+^n / N(wo . m)`, which reads a uniform radiance as `Ks` times it from every
    /// direction, as the balancer's conserving, reciprocal lobe sends it.
    #[inline]
    #[must_use]
    pub fn brdf(&self, material: u32, wo: Vec3, wi: Vec3, m: Vec3) -> DVec3 {
        self.surfaces[material as usize].kd / std::f64::consts::PI
            + self.glossy_brdf(material, wo, wi, m)
    }

    /// The glossy part of [`Self::brdf`] alone (the BRDF less `Kd / pi`).
    #[inline]
    #[must_use]
    pub fn glossy_brdf(&self, material: u32, wo: Vec3, wi: Vec3, m: Vec3) -> DVec3 {
        let s = &self.surfaces[material as usize];
        let co = f64::from(wo.dot(m));
        if !s.is_glossy() || co <= 0.0 {
            return DVec3::ZERO;
        }
        let lobe = f64::from(s.ns.lobe(wo.dot(mirror(-wi, m))));
        match &self.reading[material as usize] {
            Some(n) => s.ks * (lobe / n.at(co)),
            None => {
                let n = f64::from(s.ns.value());
                s.ks * ((n + 1.0) / (2.0 * std::f64::consts::PI) * lobe / co)
            }
        }
    }

    /// The normalisation mode.
    #[must_use]
    pub fn mode(&self) -> Normalisation {
        self.mode
    }

    /// Material `i`.
    #[inline]
    #[must_use]
    pub fn surface(&self, i: u32) -> &Surface {
        &self.surfaces[i as usize]
    }

    /// `Pu(1)`, the bound of the diffuse (cosine) lobe, computed for the
    /// [`Normalisation::UpperBound`] mode alone (`None` in the others, which never read it;
    /// [`upper_bound`] computes it for any direction set).
    #[must_use]
    pub fn pu_diffuse(&self) -> Option<f64> {
        self.pu_diffuse
    }

    /// The factors of `PowerCalc` for a hit of power `power` on material `material`, with
    /// normal `m` facing the light and mirror direction `r`. With `Conserving`, a lobe wholly
    /// below the horizon sends nothing (that power is booked as clipped). `diffuse_sum` is
    /// `sum_i (d_i . m)+` for this side of the triangle (precomputed per triangle side);
    /// `lobe` is the side's reciprocal factors ([`Self::side_lobe`]), used by `Conserving`.
    #[must_use]
    #[allow(clippy::too_many_arguments)]
    pub fn scales(
        &self,
        dirs: &[Vec3],
        material: u32,
        power: DVec3,
        m: Vec3,
        r: Vec3,
        diffuse_sum: f64,
        lobe: Option<&[f32]>,
    ) -> Scales {
        let ns = self.surfaces[material as usize].ns;
        let exact_sum = || lobe_sum(dirs, r, ns);
        self.scales_with(dirs, material, power, m, r, diffuse_sum, lobe, exact_sum)
    }

    /// [`Self::scales`], the specular lobe sum of `Exact` (`lobe_sum(dirs, r, Ns)`) given by
    /// `exact_sum`, which is called only where it is needed.
    #[must_use]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn scales_with(
        &self,
        dirs: &[Vec3],
        material: u32,
        power: DVec3,
        m: Vec3,
        r: Vec3,
        diffuse_sum: f64,
        lobe: Option<&[f32]>,
        exact_sum: impl FnOnce() -> f64,
    ) -> Scales {
        let s = &self.surfaces[material as usize];
        let (sd, ss) = match self.mode {
            Normalisation::Exact => {
                // A lobe so narrow that no direction of the set receives any of it (its f32
                // weights all underflow: 12 directions and Ns near 300) sends nothing: the
                // specular power is booked as normalisation loss, not made infinite (inf x 0
                // was NaN light).
                let sum = if s.is_glossy() { exact_sum() } else { 0.0 };
                let ss = if sum > 0.0 { 1.0 / sum } else { 0.0 };
                (1.0 / diffuse_sum, ss)
            }
            Normalisation::Conserving => {
                let ss = if s.is_glossy() {
                    let above: f64 = match lobe {
                        Some(t) => dirs
                            .iter()
                            .zip(t)
                            .map(|(w, &t)| {
                                let c = w.dot(m);
                                if c > 0.0 {
                                    (s.ns.lobe(w.dot(r)) * c * t) as f64
                                } else {
                                    0.0
                                }
                            })
                            .sum(),
                        None => dirs
                            .iter()
                            .filter(|w| w.dot(m) > 0.0)
                            .map(|w| s.ns.lobe(w.dot(r)) as f64)
                            .sum(),
                    };
                    if above > 0.0 {
                        1.0 / above
                    } else {
                        0.0
                    }
                } else {
                    0.0
                };
                (1.0 / diffuse_sum, ss)
            }
            Normalisation::UpperBound => (
                bound(self.pu_diffuse),
                if s.is_glossy() { bound(s.pu) } else { 0.0 },
            ),
        };
        Scales {
            diffuse: power * s.kd * sd,
            specular: power * s.ks * ss,
        }
    }

    /// The diffuse factor of [`Self::scales`] alone (`P Kd S_d`), for the diffuse part of a
    /// glossy arrival, which sends no specular light: the same value, without the lobe sum.
    #[must_use]
    pub(crate) fn diffuse_scale(&self, material: u32, power: DVec3, diffuse_sum: f64) -> DVec3 {
        let sd = match self.mode {
            Normalisation::UpperBound => bound(self.pu_diffuse),
            Normalisation::Exact | Normalisation::Conserving => 1.0 / diffuse_sum,
        };
        power * self.surfaces[material as usize].kd * sd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_diffuse_scale_alone_is_the_diffuse_factor_of_the_scales() {
        let dirs = DirectionSet::new(192).unwrap();
        let glossy = crate::scene::Material::glossy(
            "g",
            Vec3::new(0.3, 0.5, 0.2),
            Vec3::new(0.4, 0.2, 0.1),
            20.0,
        );
        let m = Vec3::new(0.2, 0.9, -0.1).normalize();
        let r = Vec3::new(-0.5, 0.6, 0.3).normalize();
        let power = DVec3::new(1.5, 0.25, 3.0);
        let diffuse_sum = lobe_sum(dirs.as_slice(), m, Exponent::new(1.0));
        for mode in [
            Normalisation::Exact,
            Normalisation::Conserving,
            Normalisation::UpperBound,
        ] {
            let refl = Reflectance::new(std::slice::from_ref(&glossy), &dirs, mode);
            let whole = refl.scales(dirs.as_slice(), 0, power, m, r, diffuse_sum, None);
            assert!(whole.specular.min_element() > 0.0, "{mode:?}");
            assert_eq!(
                refl.diffuse_scale(0, power, diffuse_sum),
                whole.diffuse,
                "{mode:?}"
            );
        }
    }

    #[test]
    fn pu_is_searched_for_the_mode_that_reads_it_alone() {
        let dirs = DirectionSet::new(48).unwrap();
        let glossy = crate::scene::Material::glossy("g", Vec3::splat(0.3), Vec3::splat(0.4), 20.0);
        let matte = crate::scene::Material::diffuse("d", Vec3::splat(0.5));
        let both = [glossy, matte];
        let upper = Reflectance::new(&both, &dirs, Normalisation::UpperBound);
        assert_eq!(upper.pu_diffuse(), Some(upper_bound(&dirs, 1.0)));
        assert_eq!(upper.surface(0).pu, Some(upper_bound(&dirs, 20.0)));
        assert_eq!(upper.surface(1).pu, None, "no lobe, no Pu");
        for mode in [Normalisation::Exact, Normalisation::Conserving] {
            let r = Reflectance::new(&both, &dirs, mode);
            assert_eq!(r.pu_diffuse(), None, "{mode:?}");
            assert!(r.surfaces.iter().all(|s| s.pu.is_none()), "{mode:?}");
        }
    }

    #[test]
    fn pu_bounds_the_sum_at_every_direction_and_between() {
        let dirs = DirectionSet::new(48).unwrap();
        for n in [1.0, 5.0, 50.0, 300.0] {
            let pu = upper_bound(&dirs, n);
            let ns = Exponent::new(n);
            for r in crate::directions::healpix_centres(32) {
                let s = lobe_sum(dirs.as_slice(), r.as_vec3(), ns);
                assert!(s <= pu, "n = {n}: sum {s} > Pu {pu}");
            }
        }
    }

    #[test]
    fn pu_is_tight() {
        // Pu is attained (to the margin) at some r: it is no looser than needed.
        let dirs = DirectionSet::new(192).unwrap();
        for n in [1.0, 20.0, 100.0] {
            let pu = upper_bound(&dirs, n);
            let ns = Exponent::new(n);
            let best = crate::directions::healpix_centres(64)
                .into_iter()
                .map(|r| lobe_sum(dirs.as_slice(), r.as_vec3(), ns))
                .fold(0.0, f64::max);
            assert!(best > pu * 0.999, "n = {n}: grid max {best}, Pu {pu}");
        }
    }

    #[test]
    fn diffuse_pu_is_near_the_continuous_value() {
        // sum_i (d_i . m)+ * (4 pi / D) approximates Int cos = pi.
        let dirs = DirectionSet::new(192).unwrap();
        let pu = upper_bound(&dirs, 1.0);
        let approx_pi = pu * dirs.solid_angle();
        assert!(
            (approx_pi - std::f64::consts::PI).abs() < 0.05,
            "{approx_pi}"
        );
    }
}
