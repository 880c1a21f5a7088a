//! Which sexels of each leaf's faces a triangle of the leaf crosses: the fast answer to "can a
//! triangle separate these two points of the face?" that the same-side rule of
//! `FindDestinationSexel` asks for every beam it stores ([`crate::kernel::Transport::same_side_sexel`]).
//!
//! Owns one summed-area table per face of every leaf that has triangles, counting the sexels
//! whose square (thickened by a thousandth of the leaf's side) some triangle of the leaf
//! meets, and the segments along which those triangles cut each face's plane, for the exact
//! answer where the tables cannot rule a triangle out ([`FaceCrossings::separated`]). Built
//! once per solve from geometry alone; knows nothing of light and must not be written while
//! balancing.

use crate::directions::Face;
use crate::geometry::{Aabb, Triangle};
use crate::octree::Octree;
use glam::Vec3;

/// No table: a leaf none of whose faces a triangle meets.
const NONE: usize = usize::MAX;

/// The crossed sexels of every leaf face, as summed-area tables (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct FaceCrossings {
    /// Sexels per face side.
    n: usize,
    /// Per leaf, where its six tables start in `sums` ([`Face::ALL`] order), or [`NONE`].
    start: Vec<usize>,
    /// `(n + 1)^2` counts per table: entry `i + (n + 1) j` counts the crossed sexels `(a, b)`
    /// with `a < i` and `b < j`.
    sums: Vec<u32>,
    /// Per leaf and face ([`Face::ALL`] order), where its cuts start in `cuts`; one more entry
    /// at the end. Empty where no leaf has triangles.
    cut_start: Vec<u32>,
    /// The segments along which the triangles that meet a face cut its plane, in the face's
    /// two axes (`(axis + 1) % 3`, `(axis + 2) % 3`): `[u0, v0, u1, v1]`.
    cuts: Vec<[f32; 4]>,
}

/// The segment along which `t` cuts the plane `x[axis] = plane`, in the plane's axes `u`, `v`;
/// `None` where it does not cross the plane or lies in it (then it can separate no two points
/// of the plane).
fn cut(t: &Triangle, axis: usize, plane: f32) -> Option<[f32; 4]> {
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let d = t.v.map(|p| p[axis] - plane);
    let mut points = [[0.0f32; 2]; 3];
    let mut count = 0;
    for k in 0..3 {
        let (a, b) = (k, (k + 1) % 3);
        if d[a] == 0.0 {
            points[count] = [t.v[a][u], t.v[a][v]];
            count += 1;
        }
        if (d[a] < 0.0 && d[b] > 0.0) || (d[a] > 0.0 && d[b] < 0.0) {
            let s = d[a] / (d[a] - d[b]);
            let p = t.v[a] + (t.v[b] - t.v[a]) * s;
            points[count] = [p[u], p[v]];
            count += 1;
        }
    }
    match count {
        1 => Some([points[0][0], points[0][1], points[0][0], points[0][1]]),
        2 => Some([points[0][0], points[0][1], points[1][0], points[1][1]]),
        _ => None, // no crossing, or all three vertices in the plane
    }
}

/// Twice the signed area of the triangle `a`, `b`, `c` of the plane.
#[inline]
fn orient(a: [f32; 2], b: [f32; 2], c: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Whether the segments `p q` and `cut` of one plane meet (touching counts; collinear ones do
/// not, as a triangle in a plane holding the segment does not separate its ends).
#[inline]
fn crosses(p: [f32; 2], q: [f32; 2], cut: &[f32; 4]) -> bool {
    let (a, b) = ([cut[0], cut[1]], [cut[2], cut[3]]);
    let (o1, o2) = (orient(p, q, a), orient(p, q, b));
    let (o3, o4) = (orient(a, b, p), orient(a, b, q));
    let apart = |x: f32, y: f32| (x <= 0.0 && y >= 0.0) || (x >= 0.0 && y <= 0.0);
    apart(o1, o2) && apart(o3, o4) && !(o1 == 0.0 && o2 == 0.0)
}

impl FaceCrossings {
    /// The tables of `octree`'s leaves for `n x n` sexels per face; `triangles` are the
    /// triangles the octree indexes.
    #[must_use]
    pub fn build(octree: &Octree, triangles: &[Triangle], n: usize) -> FaceCrossings {
        let side = n + 1;
        let mut start = vec![NONE; octree.leaves().len()];
        let mut sums = Vec::new();
        let mut cut_start = Vec::with_capacity(6 * octree.leaves().len() + 1);
        let mut cuts = Vec::new();
        for (i, l) in octree.leaves().iter().enumerate() {
            for face in Face::ALL {
                cut_start.push(cuts.len() as u32);
                let plane = if face.max_side {
                    l.bounds.max[face.axis]
                } else {
                    l.bounds.min[face.axis]
                };
                cuts.extend(
                    octree
                        .face_triangles(i, face)
                        .iter()
                        .filter_map(|&t| cut(&triangles[t as usize], face.axis, plane)),
                );
            }
        }
        cut_start.push(cuts.len() as u32);
        // Grown by doubling: the memory estimate counts the cuts themselves.
        cuts.shrink_to_fit();
        for (i, l) in octree.leaves().iter().enumerate() {
            if Face::ALL
                .iter()
                .all(|&f| octree.face_triangles(i, f).is_empty())
            {
                continue;
            }
            start[i] = sums.len();
            let margin = 1e-3 * l.side();
            let step = l.side() / n as f32;
            for face in Face::ALL {
                let tris = octree.face_triangles(i, face);
                let (u, v) = ((face.axis + 1) % 3, (face.axis + 2) % 3);
                let plane = if face.max_side {
                    l.bounds.max[face.axis]
                } else {
                    l.bounds.min[face.axis]
                };
                let table = sums.len();
                sums.resize(table + side * side, 0u32);
                for b in 0..n {
                    for a in 0..n {
                        let mut lo = Vec3::splat(plane - margin);
                        let mut hi = Vec3::splat(plane + margin);
                        lo[u] = l.bounds.min[u] + a as f32 * step - margin;
                        hi[u] = l.bounds.min[u] + (a + 1) as f32 * step + margin;
                        lo[v] = l.bounds.min[v] + b as f32 * step - margin;
                        hi[v] = l.bounds.min[v] + (b + 1) as f32 * step + margin;
                        let square = Aabb::new(lo, hi);
                        let crossed = tris
                            .iter()
                            .any(|&t| triangles[t as usize].overlaps(&square));
                        let k = table + (a + 1) + side * (b + 1);
                        sums[k] =
                            crossed as u32 + sums[k - 1] + sums[k - side] - sums[k - side - 1];
                    }
                }
            }
        }
        FaceCrossings {
            n,
            start,
            sums,
            cut_start,
            cuts,
        }
    }

    /// An upper bound on the bytes [`Self::build`] allocates for `leaves` leaves and `n x n`
    /// sexels per face, for the memory limit (checked before anything is built), less the
    /// cuts ([`Self::estimate_cut_bytes`]).
    #[must_use]
    pub fn estimate_bytes(leaves: usize, n: usize) -> u64 {
        let per_leaf = 6 * (n as u64 + 1).pow(2) * 4 + 8 + 6 * 4;
        leaves as u64 * per_leaf
    }

    /// An upper bound on the bytes of the cuts for `face_triangles` pairs of a leaf face and a
    /// triangle that meets it ([`Octree::face_triangle_count`]).
    #[must_use]
    pub fn estimate_cut_bytes(face_triangles: usize) -> u64 {
        (face_triangles * std::mem::size_of::<[f32; 4]>() + 4) as u64
    }

    /// Bytes the tables hold.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        (self.start.capacity() * std::mem::size_of::<usize>()
            + self.sums.capacity() * std::mem::size_of::<u32>()
            + self.cut_start.capacity() * std::mem::size_of::<u32>()
            + self.cuts.capacity() * std::mem::size_of::<[f32; 4]>()) as u64
    }

    /// Whether a triangle of `leaf` that meets its `face` separates the points `a` and `b` of
    /// that face: whether the segment between them meets one of the segments along which those
    /// triangles cut the face's plane (the segment lies in the plane, so it meets a triangle
    /// exactly where it meets the triangle's cut).
    #[inline]
    #[must_use]
    pub fn separated(&self, leaf: usize, face: Face, a: Vec3, b: Vec3) -> bool {
        let (u, v) = ((face.axis + 1) % 3, (face.axis + 2) % 3);
        let (p, q) = ([a[u], a[v]], [b[u], b[v]]);
        self.face_cuts(leaf, face).iter().any(|c| crosses(p, q, c))
    }

    /// Whether no triangle of `leaf` cuts the plane of its `face` (none can separate two of its
    /// points).
    #[inline]
    #[must_use]
    pub fn uncut(&self, leaf: usize, face: Face) -> bool {
        self.face_cuts(leaf, face).is_empty()
    }

    /// The cuts of `leaf`'s `face`.
    #[inline]
    fn face_cuts(&self, leaf: usize, face: Face) -> &[[f32; 4]] {
        if self.cut_start.is_empty() {
            return &[];
        }
        let f = 6 * leaf + 2 * face.axis + face.max_side as usize;
        &self.cuts[self.cut_start[f] as usize..self.cut_start[f + 1] as usize]
    }

    /// Whether no triangle of `leaf` meets the rectangle of sexels spanned by the sexels at
    /// `a` and `b` (column, row) of its `face`: then no triangle can separate a point of one
    /// from a point of the other, since the segment between them lies in that rectangle.
    #[inline]
    #[must_use]
    pub fn clear_between(
        &self,
        leaf: usize,
        face: Face,
        a: (usize, usize),
        b: (usize, usize),
    ) -> bool {
        self.clear_rect(
            leaf,
            face,
            (a.0.min(b.0), a.0.max(b.0)),
            (a.1.min(b.1), a.1.max(b.1)),
        )
    }

    /// Whether no triangle of `leaf` meets the sexels of columns `i.0..=i.1` and rows
    /// `j.0..=j.1` of its `face`.
    #[inline]
    #[must_use]
    pub fn clear_rect(
        &self,
        leaf: usize,
        face: Face,
        i: (usize, usize),
        j: (usize, usize),
    ) -> bool {
        let start = self.start[leaf];
        if start == NONE {
            return true;
        }
        let side = self.n + 1;
        let t = &self.sums[start + (2 * face.axis + face.max_side as usize) * side * side..];
        let (i0, i1, j0, j1) = (i.0, i.1 + 1, j.0, j.1 + 1);
        t[i1 + side * j1] + t[i0 + side * j0] == t[i0 + side * j1] + t[i1 + side * j0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit room's floor seen from above, split so that one leaf's side faces cross it.
    fn floor() -> (Octree, Vec<Triangle>) {
        let tris = vec![
            Triangle::new(
                Vec3::new(0.0, 0.3, 0.0),
                Vec3::new(0.0, 0.3, 1.0),
                Vec3::new(1.0, 0.3, 1.0),
            ),
            Triangle::new(
                Vec3::new(0.0, 0.3, 0.0),
                Vec3::new(1.0, 0.3, 1.0),
                Vec3::new(1.0, 0.3, 0.0),
            ),
            // Far corners, so that the root cube is the unit cube and the floor cuts leaves.
            Triangle::new(
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.01, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.01),
            ),
        ];
        (Octree::build(&tris, 1, 2, 1 << 12).unwrap(), tris)
    }

    #[test]
    fn the_tables_agree_with_a_direct_test_of_every_sexel_pair() {
        let (octree, tris) = floor();
        let n = 4;
        let c = FaceCrossings::build(&octree, &tris, n);
        let mut crossed_pairs = 0;
        let mut clear_pairs_on_crossed_faces = 0;
        for (leaf, l) in octree.leaves().iter().enumerate() {
            for face in Face::ALL {
                let (u, v) = ((face.axis + 1) % 3, (face.axis + 2) % 3);
                let step = l.side() / n as f32;
                // Whether some triangle of the leaf meets the rectangle of sexels between a
                // and b, tested directly on that rectangle.
                let direct = |a: usize, b: usize| {
                    let (i0, i1) = ((a % n).min(b % n), (a % n).max(b % n) + 1);
                    let (j0, j1) = ((a / n).min(b / n), (a / n).max(b / n) + 1);
                    let plane = if face.max_side {
                        l.bounds.max[face.axis]
                    } else {
                        l.bounds.min[face.axis]
                    };
                    let mut lo = Vec3::splat(plane);
                    let mut hi = Vec3::splat(plane);
                    lo[u] = l.bounds.min[u] + i0 as f32 * step;
                    hi[u] = l.bounds.min[u] + i1 as f32 * step;
                    lo[v] = l.bounds.min[v] + j0 as f32 * step;
                    hi[v] = l.bounds.min[v] + j1 as f32 * step;
                    let r = Aabb::new(lo, hi);
                    octree
                        .leaf_triangles(leaf)
                        .iter()
                        .any(|&t| tris[t as usize].overlaps(&r))
                };
                let crossed_face = !octree.face_triangles(leaf, face).is_empty();
                for a in 0..n * n {
                    for b in 0..n * n {
                        let clear = c.clear_between(leaf, face, (a % n, a / n), (b % n, b / n));
                        // Conservative: never clear where a triangle meets the rectangle.
                        if direct(a, b) {
                            assert!(!clear, "leaf {leaf} {face:?} sexels {a} {b}");
                            crossed_pairs += 1;
                        } else if clear && crossed_face {
                            clear_pairs_on_crossed_faces += 1;
                        }
                    }
                }
            }
        }
        // The floor at y = 0.3 crosses the side faces of the leaves around it, and leaves
        // the pairs on one side of it clear: the tables tell the two apart.
        assert!(crossed_pairs > 0);
        assert!(clear_pairs_on_crossed_faces > 0);
    }

    #[test]
    fn a_face_no_triangle_meets_is_clear_everywhere_and_the_estimate_bounds_the_tables() {
        let (octree, tris) = floor();
        let n = 4;
        let c = FaceCrossings::build(&octree, &tris, n);
        let estimate = FaceCrossings::estimate_bytes(octree.leaves().len(), n)
            + FaceCrossings::estimate_cut_bytes(octree.face_triangle_count());
        assert!(c.bytes() <= estimate, "{} > {estimate}", c.bytes());
        // The floor is horizontal: it meets no face normal to y away from y = 0.3, and no
        // leaf's top or bottom face lies at 0.3 (the cells split at multiples of 1/4 of a
        // root cube wider than the room).
        let mut tested = 0;
        for (leaf, l) in octree.leaves().iter().enumerate() {
            if (l.bounds.min.y - 0.3).abs() < 0.05 || (l.bounds.max.y - 0.3).abs() < 0.05 {
                continue;
            }
            for max_side in [false, true] {
                let face = Face { axis: 1, max_side };
                if octree.face_triangles(leaf, face).is_empty() {
                    tested += 1;
                    assert!(c.clear_between(leaf, face, (0, 0), (n - 1, n - 1)));
                }
            }
        }
        assert!(tested > 0);
    }

    /// Whether a triangle of `leaf` separates `a` and `b` (points of its `face`), by the
    /// watertight test of the segment against each triangle that meets the face.
    fn separated_3d(
        octree: &Octree,
        tris: &[Triangle],
        leaf: usize,
        face: Face,
        a: Vec3,
        b: Vec3,
    ) -> bool {
        let ray = crate::geometry::WatertightRay::new(&crate::geometry::Ray::new(a, b - a));
        octree
            .face_triangles(leaf, face)
            .iter()
            .any(|&t| ray.intersect(&tris[t as usize], 0.0, 1.0).is_some())
    }

    #[test]
    fn the_cuts_separate_the_points_that_the_triangles_separate() {
        for scene in [crate::scenes::cornell_box(), crate::scenes::scene1()] {
            let tris: Vec<Triangle> = scene.triangles.iter().map(|t| t.triangle).collect();
            let octree = Octree::build(&tris, 4, 3, 1 << 20).unwrap();
            let c = FaceCrossings::build(&octree, &tris, 4);
            let (mut pairs, mut apart, mut differ) = (0usize, 0usize, Vec::new());
            for (leaf, l) in octree.leaves().iter().enumerate() {
                for face in Face::ALL {
                    if octree.face_triangles(leaf, face).is_empty() {
                        assert!(c.uncut(leaf, face));
                        continue;
                    }
                    let (u, v) = ((face.axis + 1) % 3, (face.axis + 2) % 3);
                    let point = |i: usize, j: usize| {
                        let mut p = if face.max_side {
                            l.bounds.max
                        } else {
                            l.bounds.min
                        };
                        p[u] = l.bounds.min[u] + l.side() * (i as f32 + 0.37) / 7.0;
                        p[v] = l.bounds.min[v] + l.side() * (j as f32 + 0.61) / 7.0;
                        p
                    };
                    for k in 0..49 * 49 {
                        let (a, b) = (k % 49, k / 49);
                        let (pa, pb) = (point(a % 7, a / 7), point(b % 7, b / 7));
                        let ours = c.separated(leaf, face, pa, pb);
                        let theirs = separated_3d(&octree, &tris, leaf, face, pa, pb);
                        pairs += 1;
                        apart += usize::from(theirs);
                        if ours != theirs {
                            differ.push((leaf, face, pa, pb, theirs));
                        }
                    }
                }
            }
            let name = &scene.name;
            assert!(
                pairs > 10_000 && apart > 1_000,
                "{name}: {pairs} pairs, {apart} apart"
            );
            assert!(
                differ.is_empty(),
                "{name}: {} of {pairs} differ: {:?}",
                differ.len(),
                &differ[..differ.len().min(5)]
            );
        }
    }
}
