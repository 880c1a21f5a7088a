//! `BeamIntersect` from one point into many directions (paper Figure 3a, `DistribLight`): the
//! triangles of a cell as seen from a hit, each as the three planes through the hit and its
//! edges, so that testing a direction against a triangle takes three dot products.
//!
//! Owns the per-hit table and its test; reads the scene through [`Transport`], writes nothing.
//! The test is watertight for the rays of one hit: two triangles that share an edge see it as
//! the same plane with its sign flipped (the cross product of the same two vectors, reversed,
//! is negated exactly), so a direction on the edge is inside both and one beside it inside
//! exactly one.

use super::Transport;
use crate::geometry::Triangle;
use glam::Vec3;

/// Triangles a fan holds at most; a cell with more (after the culling of [`Fan::build`]) is
/// tested triangle by triangle as before ([`Transport::beam_intersect`]).
pub(crate) const FAN_CAPACITY: usize = 32;

/// The triangles of one leaf that a hit's outgoing light can meet, as seen from the hit's point
/// (see the module docs), by component (structure of arrays). A version that tested eight
/// triangles at a time without branches, to vectorise, read no faster on scene 1 and slower on
/// scene 2, whose cells hold two to six triangles.
#[derive(Clone, Debug)]
pub(crate) struct Fan {
    len: usize,
    /// The three edge planes' normals, `(v_k - p) x (v_{k+1} - p)`, by component.
    edges: [[[f32; FAN_CAPACITY]; 3]; 3],
    /// The triangle's unit normal, by component.
    normal: [[f32; FAN_CAPACITY]; 3],
    /// `normal . (v_0 - p)`: the signed distance of the triangle's plane from the point.
    height: [f32; FAN_CAPACITY],
    triangle: [u32; FAN_CAPACITY],
}

impl Fan {
    /// The fan of `leaf`'s triangles from `point`, for directions in the open hemisphere about
    /// `m`: `exclude` (the hit's own triangle) left out, and every triangle that no such
    /// direction can meet beyond the point (wholly on or below the plane through `point`
    /// normal to `m`, or in a plane through `point`). `None` where more than
    /// [`FAN_CAPACITY`] are left.
    #[must_use]
    pub(crate) fn build(
        tr: &Transport<'_>,
        leaf: usize,
        point: Vec3,
        m: Vec3,
        exclude: u32,
    ) -> Option<Fan> {
        let triangles = tr
            .octree
            .leaf_triangles(leaf)
            .iter()
            .filter(|&&t| t != exclude)
            .map(|&t| {
                let f = &tr.facets[t as usize];
                (t, f.triangle, f.normal)
            });
        Fan::of(triangles, point, m, 1e-8 * tr.octree.leaf(leaf).side())
    }

    /// [`Self::build`] of `triangles` (number, geometry, unit normal); a triangle whose plane
    /// lies within `flat` of `point` is left out.
    fn of(
        triangles: impl Iterator<Item = (u32, Triangle, Vec3)>,
        point: Vec3,
        m: Vec3,
        flat: f32,
    ) -> Option<Fan> {
        let mut fan = Fan {
            len: 0,
            edges: [[[0.0; FAN_CAPACITY]; 3]; 3],
            normal: [[0.0; FAN_CAPACITY]; 3],
            height: [0.0; FAN_CAPACITY],
            triangle: [0; FAN_CAPACITY],
        };
        for (t, triangle, normal) in triangles {
            let v = triangle.v.map(|x| x - point);
            // A point of the triangle met along w (w . m > 0) at t > 0 lies above the plane.
            if v.iter().all(|x| x.dot(m) <= 0.0) {
                continue;
            }
            let height = normal.dot(v[0]);
            if height.abs() <= flat {
                continue; // the point lies in the triangle's plane: met at t = 0 or never
            }
            if fan.len == FAN_CAPACITY {
                return None;
            }
            let k = fan.len;
            for (e, (a, b)) in [(v[0], v[1]), (v[1], v[2]), (v[2], v[0])]
                .into_iter()
                .enumerate()
            {
                let c = a.cross(b);
                fan.edges[e][0][k] = c.x;
                fan.edges[e][1][k] = c.y;
                fan.edges[e][2][k] = c.z;
            }
            fan.normal[0][k] = normal.x;
            fan.normal[1][k] = normal.y;
            fan.normal[2][k] = normal.z;
            fan.height[k] = height;
            fan.triangle[k] = t;
            fan.len += 1;
        }
        Some(fan)
    }

    /// Whether no triangle can be met.
    #[must_use]
    pub(crate) fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest triangle met along unit `w` from the fan's point with parameter in
    /// `(t_min, t_max]`, and that parameter: what [`Transport::beam_intersect`] answers for
    /// the same ray, but for rounding at edges and distances.
    #[inline]
    #[must_use]
    pub(crate) fn nearest(&self, w: Vec3, t_min: f32, t_max: f32) -> Option<(f32, u32)> {
        let dot =
            |c: &[[f32; FAN_CAPACITY]; 3], k: usize| c[0][k] * w.x + c[1][k] * w.y + c[2][k] * w.z;
        let mut best: Option<(f32, u32)> = None;
        let mut t_best = t_max;
        for k in 0..self.len {
            let d = [
                dot(&self.edges[0], k),
                dot(&self.edges[1], k),
                dot(&self.edges[2], k),
            ];
            let above = (d[0] >= 0.0) & (d[1] >= 0.0) & (d[2] >= 0.0);
            let below = (d[0] <= 0.0) & (d[1] <= 0.0) & (d[2] <= 0.0);
            if !(above | below) {
                continue;
            }
            let t = self.height[k] / dot(&self.normal, k);
            if t > t_min && t <= t_best && best.is_none_or(|(b, _)| t < b) {
                best = Some((t, self.triangle[k]));
                t_best = t;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Ray;
    use crate::{scenes, SolveOptions, Solver};

    /// The unit square in z = 0 as two triangles that share the diagonal from (0,0) to (1,1).
    fn square() -> [(u32, Triangle, Vec3); 2] {
        let p = |x: f32, y: f32| Vec3::new(x, y, 0.0);
        let a = Triangle::new(p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0));
        let b = Triangle::new(p(0.0, 0.0), p(1.0, 1.0), p(0.0, 1.0));
        [(0, a, a.normal()), (1, b, b.normal())]
    }

    #[test]
    fn no_ray_from_the_point_slips_between_two_triangles_that_share_an_edge() {
        let point = Vec3::new(0.31, 0.77, 0.53);
        let fan = Fan::of(square().into_iter(), point, Vec3::NEG_Z, 1e-9).unwrap();
        assert_eq!(fan.len, 2);
        for k in 1..4000 {
            // Points of the shared diagonal, as f32 rounds them, and just beside it.
            let s = k as f32 / 4000.0;
            for offset in [0.0, 1e-7, -1e-7] {
                let q = Vec3::new(s + offset, s - offset, 0.0);
                let w = (q - point).normalize();
                let met = fan.nearest(w, 0.0, f32::INFINITY);
                assert!(
                    met.is_some(),
                    "the ray towards {q} slipped through the square"
                );
            }
        }
        // Away from the diagonal, the triangle the ray is aimed at, at its distance.
        for k in 0..400 {
            let (x, y) = (
                (k % 20) as f32 / 20.0 + 0.025,
                (k / 20) as f32 / 20.0 + 0.025,
            );
            if (x - y).abs() < 1e-3 {
                continue;
            }
            let q = Vec3::new(x, y, 0.0);
            let w = (q - point).normalize();
            let (t, tri) = fan.nearest(w, 0.0, f32::INFINITY).unwrap();
            assert_eq!(tri, u32::from(y > x), "towards {q}");
            assert!(
                (t - (q - point).length()).abs() < 1e-5,
                "towards {q}: t = {t}"
            );
        }
        // Out of the square, and beyond the range asked for, nothing.
        let off = (Vec3::new(1.2, 0.5, 0.0) - point).normalize();
        assert_eq!(fan.nearest(off, 0.0, f32::INFINITY), None);
        let w = (Vec3::new(0.8, 0.1, 0.0) - point).normalize();
        assert_eq!(fan.nearest(w, 0.0, 0.5), None);
    }

    #[test]
    fn triangles_below_the_hemisphere_or_through_the_point_are_left_out() {
        // Seen from above looking up, the square is wholly below: no direction can meet it.
        let above = Vec3::new(0.5, 0.5, 0.2);
        assert!(Fan::of(square().into_iter(), above, Vec3::Z, 1e-9)
            .unwrap()
            .is_empty());
        // A point in the square's plane meets it at t = 0 or never.
        let beside = Vec3::new(1.5, 0.5, 0.0);
        assert!(Fan::of(square().into_iter(), beside, Vec3::NEG_X, 1e-9)
            .unwrap()
            .is_empty());
        // More than the capacity: no fan.
        let many = (0..=FAN_CAPACITY as u32).map(|i| square()[(i % 2) as usize]);
        assert!(Fan::of(many, above, Vec3::NEG_Z, 1e-9).is_none());
    }

    /// Every direction of a hit's hemisphere, from points of every triangle of every leaf of
    /// the Cornell box and of scene 1 (a curved surface of small triangles), answered by the
    /// fan as by the watertight test, triangle for triangle.
    #[test]
    fn a_fan_meets_what_the_watertight_test_meets() {
        let options = SolveOptions {
            directions: 192,
            sexels: 3,
            max_depth: 3,
            ..SolveOptions::default()
        };
        for scene in [scenes::cornell_box(), scenes::scene1()] {
            meets_what_the_watertight_test_meets(&scene, options);
        }
    }

    fn meets_what_the_watertight_test_meets(scene: &crate::Scene, options: SolveOptions) {
        let solver = Solver::new(scene, options).unwrap();
        let tr = solver.transport();
        let (mut rays, mut met, mut differ) = (0usize, 0usize, Vec::new());
        for leaf in 0..tr.octree.leaves().len() {
            let bounds = tr.octree.leaf(leaf).bounds;
            let side = tr.octree.leaf(leaf).side();
            let eps = 1e-5 * side;
            for &tri in tr.octree.leaf_triangles(leaf) {
                let f = &tr.facets[tri as usize];
                let v = f.triangle.v;
                for (a, b) in [(0.2f32, 0.3f32), (0.6, 0.2), (0.25, 0.5), (0.1, 0.1)] {
                    let p = v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b;
                    if !bounds.contains(p) {
                        continue;
                    }
                    for m in [f.normal, -f.normal] {
                        let Some(fan) = Fan::build(&tr, leaf, p, m, tri) else {
                            continue;
                        };
                        for &w in tr.dirs.as_slice() {
                            if w.dot(m) <= 0.0 {
                                continue;
                            }
                            let ray = Ray::new(p, w);
                            let (t_exit, _) = bounds.exit(&ray);
                            let ours = fan.nearest(w, eps, t_exit);
                            let theirs = tr.beam_intersect(leaf, &ray, eps, Some(tri));
                            rays += 1;
                            met += usize::from(theirs.is_some());
                            let same = match (ours, theirs) {
                                (Some((t, a)), Some((u, b))) => {
                                    a == b && (t - u).abs() <= 1e-5 * (u + side)
                                }
                                (None, None) => true,
                                _ => false,
                            };
                            if !same {
                                differ.push((leaf, tri, p, w, ours, theirs));
                            }
                        }
                    }
                }
            }
        }
        let name = &scene.name;
        assert!(
            rays > 10_000 && met > 1_000,
            "{name}: {rays} rays, {met} met"
        );
        assert!(
            differ.is_empty(),
            "{name}: {} of {rays} differ: {:?}",
            differ.len(),
            &differ[..differ.len().min(5)]
        );
    }
}
