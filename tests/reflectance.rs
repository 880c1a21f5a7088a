//! Property tests of the normalised reflectance: the Pu bound never creates power.

use fiat::core::reflectance::{lobe_weights, power_calc, Exponent};
use fiat::glam::{DVec3, Vec3};
use fiat::{DirectionSet, Material, Normalisation, Reflectance};
use proptest::prelude::*;
use std::sync::OnceLock;

fn sets() -> &'static [DirectionSet] {
    static SETS: OnceLock<Vec<DirectionSet>> = OnceLock::new();
    SETS.get_or_init(|| {
        [12, 48, 192]
            .iter()
            .map(|&d| DirectionSet::new(d).unwrap())
            .collect()
    })
}

fn unit() -> impl Strategy<Value = Vec3> {
    (-1.0f32..1.0, 0.0f32..std::f32::consts::TAU).prop_map(|(z, phi)| {
        let s = (1.0 - z * z).sqrt();
        Vec3::new(s * phi.cos(), s * phi.sin(), z)
    })
}

/// Sums what `PowerCalc` sends into the directions above the horizon, as `DistribLight` does.
fn sent(dirs: &DirectionSet, refl: &Reflectance, m: Vec3, r: Vec3, p: DVec3) -> DVec3 {
    let ns = refl.surface(0).ns;
    let diffuse_sum = fiat::core::reflectance::lobe_sum(dirs.as_slice(), m, Exponent::new(1.0));
    let scales = refl.scales(dirs.as_slice(), 0, p, m, r, diffuse_sum, None);
    dirs.as_slice()
        .iter()
        .map(|&w| {
            let (wd, ws) = lobe_weights(w, m, r, ns);
            if wd > 0.0 {
                power_calc(&scales, wd, ws)
            } else {
                DVec3::ZERO
            }
        })
        .sum()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, ..ProptestConfig::default() })]

    #[test]
    fn upper_bound_never_sends_out_more_than_arrives(
        set in 0usize..3, m in unit(), r in unit(), n in 0.5f32..1000.0,
        kd in 0.0f32..1.0, split in 0.0f32..=1.0,
    ) {
        let dirs = &sets()[set];
        let ks = (1.0 - kd) * split;
        let material = Material::glossy("m", Vec3::splat(kd), Vec3::splat(ks), n);
        let refl = Reflectance::new(&[material], dirs, Normalisation::UpperBound);
        let p = DVec3::new(1.0, 2.0, 0.5);
        let out = sent(dirs, &refl, m, r, p);
        prop_assert!(out.cmple(p * (1.0 + 1e-9)).all(), "sent {:?} of {:?} (n = {}, D = {})", out, p, n, dirs.len());
        // Each lobe alone stays under its albedo.
        prop_assert!(out.x <= (kd + ks) as f64 * p.x * (1.0 + 1e-6) + 1e-12);
    }

    #[test]
    fn exact_sends_the_albedo_less_the_clipped_lobe(set in 0usize..3, m in unit(), n in 1.0f32..300.0, kd in 0.0f32..0.5) {
        let dirs = &sets()[set];
        let ks = 0.5f32;
        // The mirror direction of light arriving from the lit side lies above the horizon.
        let r = (m + Vec3::new(0.3, -0.2, 0.1)).normalize();
        prop_assume!(r.dot(m) > 0.1);
        let material = Material::glossy("m", Vec3::splat(kd), Vec3::splat(ks), n);
        let refl = Reflectance::new(&[material], dirs, Normalisation::Exact);
        let p = DVec3::ONE;
        let out = sent(dirs, &refl, m, r, p).x;
        let ns = Exponent::new(n);
        let all: f64 = dirs.as_slice().iter().map(|&w| ns.lobe(w.dot(r)) as f64).sum();
        let above: f64 = dirs.as_slice().iter().filter(|w| w.dot(m) > 0.0).map(|&w| ns.lobe(w.dot(r)) as f64).sum();
        // A lobe that no direction receives (every weight underflows) sends nothing.
        let lobe = if all > 0.0 { above / all } else { 0.0 };
        let expect = kd as f64 + ks as f64 * lobe;
        prop_assert!(out.is_finite(), "sent {} (n = {}, D = {})", out, n, dirs.len());
        prop_assert!((out - expect).abs() < 1e-6, "sent {} expected {}", out, expect);
    }
}

/// The case proptest found (2026-12-21): 12 directions, Ns 287, no direction inside the lobe's
/// f32 range: the exact normalisation divided by a zero sum and sent NaN light.
#[test]
fn a_lobe_no_direction_receives_sends_nothing_rather_than_nan() {
    let dirs = &sets()[0];
    let m = Vec3::new(-0.660_601_9, 0.197_417_77, -0.724_314_33).normalize();
    let r = (m + Vec3::new(0.3, -0.2, 0.1)).normalize();
    let ns = Exponent::new(287.196_78);
    let all: f64 = dirs
        .as_slice()
        .iter()
        .map(|&w| ns.lobe(w.dot(r)) as f64)
        .sum();
    assert_eq!(
        all, 0.0,
        "the case needs a lobe that every direction misses"
    );
    let material = Material::glossy("m", Vec3::ZERO, Vec3::splat(0.5), 287.196_78);
    let refl = Reflectance::new(&[material], dirs, Normalisation::Exact);
    let out = sent(dirs, &refl, m, r, DVec3::ONE);
    assert_eq!(out, DVec3::ZERO);
}

/// `integral of f(wi, wo) (wi . m) dwi` over the hemisphere above `m = +z`, by a fine grid in
/// spherical coordinates (independent of the lobe tables): the albedo a uniform sky is read with
/// from `wo`.
fn read_albedo(refl: &Reflectance, wo: Vec3) -> f64 {
    let m = Vec3::Z;
    let (nt, np) = (1200, 2400);
    let mut sum = 0.0;
    for i in 0..nt {
        let th = (i as f64 + 0.5) / nt as f64 * std::f64::consts::FRAC_PI_2;
        for j in 0..np {
            let ph = (j as f64 + 0.5) / np as f64 * std::f64::consts::TAU;
            let wi = Vec3::new(
                (th.sin() * ph.cos()) as f32,
                (th.sin() * ph.sin()) as f32,
                th.cos() as f32,
            );
            sum += refl.brdf(0, wo, wi, m).x * th.cos() * th.sin();
        }
    }
    sum * (std::f64::consts::FRAC_PI_2 / nt as f64) * (std::f64::consts::TAU / np as f64)
}

#[test]
fn under_conserving_shading_reads_a_uniform_sky_as_kd_plus_ks_from_every_direction() {
    // The balancer's conserving, reciprocal lobe maps a uniform radiance to itself times
    // Kd + Ks; the continuous BRDF shading weighs direct and gathered light with must read it
    // so too, face on and at grazing. The exact normalisation's BRDF (the reference
    // renderer's, not reciprocal) reads Ks (n+1)/(n+2) face on.
    let dirs = DirectionSet::new(48).unwrap();
    for (kd, ks, n) in [(0.2f32, 0.4f32, 20.0f32), (0.0, 0.5, 10.0), (0.3, 0.3, 3.0)] {
        let material = Material::glossy("m", Vec3::splat(kd), Vec3::splat(ks), n);
        let conserving = Reflectance::new(
            std::slice::from_ref(&material),
            &dirs,
            Normalisation::Conserving,
        );
        let exact = Reflectance::new(&[material], &dirs, Normalisation::Exact);
        for theta_deg in [0.0f32, 30.0, 60.0, 80.0, 88.0] {
            let t = theta_deg.to_radians();
            let wo = Vec3::new(t.sin(), 0.0, t.cos());
            let want = f64::from(kd + ks);
            let got = read_albedo(&conserving, wo);
            assert!(
                (got / want - 1.0).abs() < 2e-3,
                "Kd {kd} Ks {ks} n {n} at {theta_deg} deg: conserving reads {got}, not {want}"
            );
            if theta_deg == 0.0 {
                // Face on, the exact BRDF reads Ks (n+1)/(n+2): the grid tells them apart.
                let face_on =
                    f64::from(kd) + f64::from(ks) * (f64::from(n) + 1.0) / (f64::from(n) + 2.0);
                let got = read_albedo(&exact, wo);
                assert!(
                    (got / face_on - 1.0).abs() < 2e-3,
                    "Kd {kd} Ks {ks} n {n}: exact reads {got} face on, not {face_on}"
                );
            }
        }
    }
}
