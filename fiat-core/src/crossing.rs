//! Which sexels of each leaf's faces a triangle of the leaf crosses: the fast answer to "can a
//! triangle separate these two points of the face?" that the same-side rule of
//! `FindDestinationSexel` asks for every beam it stores ([`crate::kernel::Transport::same_side_sexel`]).
//!
//! Owns one summed-area table per face of every leaf that has triangles, counting the sexels
//! whose square (thickened by a thousandth of the leaf's side) some triangle of the leaf
//! meets. Built once per solve from geometry alone; knows nothing of light and must not be
//! written while balancing.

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
}

impl FaceCrossings {
    /// The tables of `octree`'s leaves for `n x n` sexels per face; `triangles` are the
    /// triangles the octree indexes.
    #[must_use]
    pub fn build(octree: &Octree, triangles: &[Triangle], n: usize) -> FaceCrossings {
        let side = n + 1;
        let mut start = vec![NONE; octree.leaves().len()];
        let mut sums = Vec::new();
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
        FaceCrossings { n, start, sums }
    }

    /// An upper bound on the bytes [`Self::build`] allocates for `leaves` leaves and `n x n`
    /// sexels per face, for the memory limit (checked before anything is built).
    #[must_use]
    pub fn estimate_bytes(leaves: usize, n: usize) -> u64 {
        let per_leaf = 6 * (n as u64 + 1).pow(2) * 4 + 8;
        leaves as u64 * per_leaf
    }

    /// Bytes the tables hold.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        (self.start.capacity() * std::mem::size_of::<usize>()
            + self.sums.capacity() * std::mem::size_of::<u32>()) as u64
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
        assert!(c.bytes() <= FaceCrossings::estimate_bytes(octree.leaves().len(), n));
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
}
