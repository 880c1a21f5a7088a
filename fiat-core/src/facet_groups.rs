//! Groups of small, nearly parallel diffuse facets whose hits a balance merges patch by patch
//! (paper section 4's `DistribLight`, with the merging of [`crate::balance::HitBins`]).
//!
//! Owns the choice of the groups and of each group's representative facet, made once per
//! solve. Must not touch light: the kernels read [`Facet::group`] and decide what to merge.
//!
//! Why: a mesh of many small triangles (a tessellated floor of 100k triangles, docs/speed.md)
//! puts a dozen triangles in each patch of a leaf, and merged per triangle each is its own hit
//! that sends light into every direction, so the work of a balance follows the triangle count.
//! Merged per group, it follows the patches, as on a wall of two triangles.

use crate::balance::Facet;
use crate::reflectance::Reflectance;
use glam::DVec3;
use std::collections::HashMap;

/// The width of a group's bucket of normals, in each of the two components across the
/// facets' dominant axis: normals that round to the same multiple of it are one group (about
/// 6 degrees near the axis). The merged hit leaves by the representative's normal, so the
/// cosine of every direction is off by at most about this much.
pub const NORMAL_STEP: f32 = 0.1;

/// Sets [`Facet::group`] of every facet that can share its hits: a diffuse facet (no specular
/// part, whose lobe would depend on the exact normal) whose area projected along its dominant
/// axis is below `max_area` (small enough to be cut into half-sexel patches in every leaf,
/// [`crate::balance::Transport::patch_split`]), grouped with the others of its material, its
/// dominant axis and direction along it, and its bucket of normals ([`NORMAL_STEP`]). The
/// representative of a group is the member whose normal is nearest the group's area-weighted
/// mean normal. A facet alone in its bucket keeps `None`: its light is what it was.
pub fn assign(facets: &mut [Facet], reflectance: &Reflectance, max_area: f32) {
    type Key = (u32, usize, bool, i32, i32);
    let mut buckets: HashMap<Key, Vec<u32>> = HashMap::new();
    let mut order: Vec<Key> = Vec::new();
    for (i, f) in facets.iter_mut().enumerate() {
        f.group = None;
        let s = reflectance.surface(f.material);
        let small = f.projected_area < max_area;
        if s.is_glossy() || s.ks != DVec3::ZERO || !small {
            continue;
        }
        let a = f.dominant;
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        let q = |x: f32| (x / NORMAL_STEP).round() as i32;
        let key = (
            f.material,
            a,
            f.normal[a] > 0.0,
            q(f.normal[u]),
            q(f.normal[v]),
        );
        buckets
            .entry(key)
            .or_insert_with(|| {
                order.push(key);
                Vec::new()
            })
            .push(i as u32);
    }
    for key in order {
        let members = &buckets[&key];
        if members.len() < 2 {
            continue;
        }
        let mean: DVec3 = members
            .iter()
            .map(|&m| {
                let f = &facets[m as usize];
                f.normal.as_dvec3() * f.triangle.area()
            })
            .sum();
        let rep = members
            .iter()
            .copied()
            .max_by(|&a, &b| {
                let d = |m: u32| facets[m as usize].normal.as_dvec3().dot(mean);
                d(a).total_cmp(&d(b)).then(b.cmp(&a))
            })
            .expect("a group has members");
        for &m in members {
            facets[m as usize].group = Some(rep);
        }
    }
}

/// How many of `facets` share their hits with a group ([`Facet::group`]).
#[must_use]
pub fn grouped(facets: &[Facet]) -> usize {
    facets.iter().filter(|f| f.group.is_some()).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::DirectionSet;
    use crate::scene::{Material, Scene};
    use glam::Vec3;

    fn prepared(scene: &Scene, max_area: f32) -> Vec<Facet> {
        let dirs = DirectionSet::new(48).unwrap();
        let mut r = Reflectance::new(
            &scene.materials,
            &dirs,
            crate::reflectance::Normalisation::default(),
        );
        let mut f = Facet::prepare(scene, &dirs, &mut r);
        assign(&mut f, &r, max_area);
        f
    }

    #[test]
    fn small_parallel_diffuse_facets_share_a_representative_and_others_keep_their_own() {
        let mut s = Scene::new("groups");
        let grey = s.add_material(Material::diffuse("grey", Vec3::splat(0.5)));
        let shiny = s.add_material(Material::glossy(
            "shiny",
            Vec3::splat(0.2),
            Vec3::splat(0.3),
            20.0,
        ));
        let v = Vec3::new;
        // Four small floor triangles, two of them tilted by 2 degrees (the same bucket), one
        // tilted by 20 degrees (another bucket, alone), one large, one glossy.
        let tilt = |deg: f32| (deg.to_radians()).tan() * 0.01;
        s.add_triangle(v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.01), v(0.01, 0.0, 0.0), grey);
        s.add_triangle(
            v(0.1, 0.0, 0.0),
            v(0.1, 0.0, 0.01),
            v(0.11, tilt(2.0), 0.0),
            grey,
        );
        s.add_triangle(
            v(0.2, 0.0, 0.0),
            v(0.2, 0.0, 0.01),
            v(0.21, tilt(20.0), 0.0),
            grey,
        );
        s.add_triangle(v(0.0, 0.5, 0.0), v(0.0, 0.5, 1.0), v(1.0, 0.5, 0.0), grey);
        s.add_triangle(
            v(0.3, 0.0, 0.0),
            v(0.3, 0.0, 0.01),
            v(0.31, 0.0, 0.0),
            shiny,
        );
        let f = prepared(&s, 1e-3);
        assert!(f[0].group.is_some());
        assert_eq!(f[0].group, f[1].group, "2 degrees apart: one group");
        assert!(f[0].group == Some(0) || f[0].group == Some(1));
        assert_eq!(f[2].group, None, "alone in its bucket");
        assert_eq!(
            f[3].group, None,
            "too large to be cut into half-sexel patches"
        );
        assert_eq!(f[4].group, None, "glossy: its lobe needs its own normal");
    }
}
