//! Reciprocal lobe factors: the scaling that makes the discrete specular lobe of the
//! `Conserving` normalisation both energy conserving and reciprocal (docs/design.md section 5).
//!
//! Owns one computation: for a side normal `m` and a lobe exponent `n`, the factors `t` over the
//! direction set such that the discrete BRDF `f(a, b) = t_a t_b W(a, b)`, with the symmetric
//! Phong weight `W(a, b) = (d_b . mirror(-d_a, m))+^n`, reflects exactly the same fraction of
//! the power arriving from every direction `a` above `m`:
//! `t_a sum_b W(a, b) (d_b . m) t_b = 1`. Such a lobe has the closed furnace's uniform field as
//! its solution (a symmetric `f` that conserves everywhere maps a uniform radiance to itself
//! times `Ks`), which a lobe normalised per incoming direction alone does not (it missed by 5%).
//! Knows nothing of cells, beams or materials.

use crate::lobe::Exponent;
use glam::Vec3;

/// Largest number of scaling sweeps; the fit stops earlier once every direction reflects
/// within [`TOLERANCE`] of the target.
const MAX_SWEEPS: usize = 5000;

/// Relative error of `t_a sum_b W(a, b) c_b t_b` against 1 at which the fit stops.
const TOLERANCE: f64 = 1e-7;

/// The reciprocal factors `t` for side normal `m` (unit) and exponent `ns`: one per direction
/// of `dirs`, zero below the horizon (`d . m <= 0`) and for directions whose lobe carries
/// nothing. Found by the symmetric Sinkhorn-Knopp iteration `t_a <- sqrt(t_a / (W (t c))_a)`,
/// whose fixed point is the condition above.
#[must_use]
pub fn lobe_factors(dirs: &[Vec3], m: Vec3, ns: Exponent) -> Vec<f32> {
    let above: Vec<usize> = (0..dirs.len()).filter(|&b| dirs[b].dot(m) > 0.0).collect();
    let k = above.len();
    let cos: Vec<f64> = above.iter().map(|&b| dirs[b].dot(m) as f64).collect();
    // W(a, b) c_b, row-major over the directions above m. W is evaluated exactly as the balancer
    // evaluates the lobe (f32), so the sums it normalises by match.
    let mut wc = vec![0.0f64; k * k];
    for (ia, &a) in above.iter().enumerate() {
        let r = crate::lobe::mirror(-dirs[a], m);
        for (ib, &b) in above.iter().enumerate() {
            wc[ia * k + ib] = ns.lobe(dirs[b].dot(r)) as f64 * cos[ib];
        }
    }
    let live: Vec<bool> = (0..k)
        .map(|ia| wc[ia * k..(ia + 1) * k].iter().any(|&x| x > 0.0))
        .collect();
    let mut t: Vec<f64> = (0..k)
        .map(|ia| {
            let s: f64 = wc[ia * k..(ia + 1) * k].iter().sum();
            if live[ia] {
                1.0 / s.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let mut row = vec![0.0f64; k];
    for _ in 0..MAX_SWEEPS {
        let mut worst = 0.0f64;
        for ia in 0..k {
            if !live[ia] {
                continue;
            }
            let s: f64 = wc[ia * k..(ia + 1) * k]
                .iter()
                .zip(&t)
                .map(|(w, tb)| w * tb)
                .sum();
            row[ia] = s;
            worst = worst.max((t[ia] * s - 1.0).abs());
        }
        if worst < TOLERANCE {
            break;
        }
        for ia in 0..k {
            if live[ia] {
                t[ia] = (t[ia] / row[ia]).sqrt();
            }
        }
    }
    let mut out = vec![0.0f32; dirs.len()];
    for (ia, &a) in above.iter().enumerate() {
        out[a] = t[ia] as f32;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::DirectionSet;
    use crate::lobe::mirror;

    /// `t_a sum_b W(a, b) c_b t_b` for every direction `a` above `m`.
    fn reflected(dirs: &[Vec3], m: Vec3, ns: Exponent, t: &[f32]) -> Vec<f64> {
        (0..dirs.len())
            .filter(|&a| dirs[a].dot(m) > 0.0 && t[a] > 0.0)
            .map(|a| {
                let r = mirror(-dirs[a], m);
                let s: f64 = (0..dirs.len())
                    .filter(|&b| dirs[b].dot(m) > 0.0)
                    .map(|b| ns.lobe(dirs[b].dot(r)) as f64 * dirs[b].dot(m) as f64 * t[b] as f64)
                    .sum();
                t[a] as f64 * s
            })
            .collect()
    }

    #[test]
    fn every_direction_reflects_the_same_fraction() {
        for (count, n) in [
            (48, 1.0),
            (192, 10.0),
            (192, 50.0),
            (768, 20.0),
            (768, 200.0),
        ] {
            let set = DirectionSet::new(count).unwrap();
            let dirs = set.as_slice();
            for m in [Vec3::Y, Vec3::new(0.3, -0.5, 0.81).normalize()] {
                let ns = Exponent::new(n);
                let t = lobe_factors(dirs, m, ns);
                let rows = reflected(dirs, m, ns, &t);
                assert!(
                    rows.len() > count / 3,
                    "D {count} n {n}: {} live",
                    rows.len()
                );
                for x in rows {
                    assert!((x - 1.0).abs() < 1e-5, "D {count} n {n}: row {x}");
                }
                for (b, &tb) in t.iter().enumerate() {
                    if dirs[b].dot(m) <= 0.0 {
                        assert_eq!(tb, 0.0);
                    }
                }
            }
        }
    }

    #[test]
    fn a_uniform_field_is_reflected_uniformly() {
        // Power from every direction a in proportion to c_a (a uniform radiance), sent into b with
        // the conserving, reciprocal lobe: the radiance out, power_b / c_b, is the same for all b.
        let set = DirectionSet::new(192).unwrap();
        let dirs = set.as_slice();
        let m = Vec3::new(-0.2, 0.9, 0.1).normalize();
        let ns = Exponent::new(20.0);
        let t = lobe_factors(dirs, m, ns);
        let mut out = vec![0.0f64; dirs.len()];
        for a in (0..dirs.len()).filter(|&a| dirs[a].dot(m) > 0.0) {
            let r = mirror(-dirs[a], m);
            let w: Vec<f64> = (0..dirs.len())
                .map(|b| {
                    let c = dirs[b].dot(m);
                    if c > 0.0 {
                        ns.lobe(dirs[b].dot(r)) as f64 * c as f64 * t[b] as f64
                    } else {
                        0.0
                    }
                })
                .collect();
            let sum: f64 = w.iter().sum();
            let power = dirs[a].dot(m) as f64;
            for b in 0..dirs.len() {
                out[b] += power * w[b] / sum;
            }
        }
        for b in (0..dirs.len()).filter(|&b| dirs[b].dot(m) > 0.0) {
            let radiance = out[b] / dirs[b].dot(m) as f64;
            assert!((radiance - 1.0).abs() < 1e-4, "direction {b}: {radiance}");
        }
    }
}
