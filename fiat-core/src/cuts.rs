//! The planes that divide a triangle's part in a leaf (paper section 4's patches of merged
//! hits): where another triangle of the leaf meets it inside the leaf (a wall's foot on a
//! floor, a block standing on one), and which side of them a point of the triangle lies on,
//! so that the hits merged into one patch ([`crate::kernel::Transport::patch_of`]) are all on
//! one side. A floor patch under a dividing wall sent the light of both rooms from one anchor,
//! on one side of the wall (docs/accuracy.md, "Light through a dividing wall").
//!
//! Owns the planes, built once with the octree from its leaves' lists, a point's side of them
//! (its piece of the part, as [`IntraKey::piece`] names it) and a piece's area, which shading
//! reads a piece's light over. Knows nothing of light.

use crate::geometry::{clip_convex, Aabb, Triangle};
use crate::intra::IntraKey;
use glam::Vec3;

/// Most planes kept for one triangle in one leaf: its points fall on `2^MAX_CUTS` sides at
/// most (the first found kept; a leaf where more triangles meet one merges some sides).
pub(crate) const MAX_CUTS: usize = 4;

/// How near a plane, as a fraction of the leaf's side, a point counts as on it: a triangle
/// whose part in the leaf lies this near one side of another's plane is not divided by it.
const ON_PLANE: f32 = 1e-4;

/// The dividing planes of every triangle of every leaf ([`Cuts::side`]).
#[derive(Clone, Debug, Default)]
pub(crate) struct Cuts {
    /// Per leaf, the start of its triangles' entries in `entries`, and the end of the last.
    start: Vec<u32>,
    /// (triangle, first plane, planes), ascending by triangle within a leaf; only triangles
    /// that some plane divides.
    entries: Vec<(u32, u32, u32)>,
    /// Unit normal and offset of each plane.
    planes: Vec<(Vec3, f32)>,
}

/// Signed distances of `points` to the plane `(n, d)`: their least and greatest.
fn spread(points: &[Vec3], n: Vec3, d: f32) -> (f32, f32) {
    points
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
            let s = n.dot(*p) - d;
            (lo.min(s), hi.max(s))
        })
}

/// Which side of `planes` the point `p` lies on: bit `k` set where it lies above plane `k`.
#[inline]
#[must_use]
pub(crate) fn side_of(planes: &[(Vec3, f32)], p: Vec3) -> u32 {
    planes.iter().enumerate().fold(0, |code, (k, (n, d))| {
        code | (u32::from(n.dot(p) > *d) << k)
    })
}

/// The [`IntraKey::piece`] of point `p` of a part divided by `planes`: its [`side_of`] them,
/// or [`IntraKey::WHOLE`] where there are none.
#[inline]
#[must_use]
pub(crate) fn piece_of(planes: &[(Vec3, f32)], p: Vec3) -> u8 {
    if planes.is_empty() {
        IntraKey::WHOLE
    } else {
        side_of(planes, p) as u8
    }
}

/// Whether two planes (unit normal, offset) are one, to `tol` metres: the same normal, or
/// the opposite one with the opposite offset.
#[must_use]
pub(crate) fn same_plane(a: (Vec3, f32), b: (Vec3, f32), tol: f32) -> bool {
    let cos = a.0.dot(b.0);
    (cos > 1.0 - 1e-6 && (a.1 - b.1).abs() <= tol)
        || (cos < -1.0 + 1e-6 && (a.1 + b.1).abs() <= tol)
}

/// The area (m^2) of the part of `t` inside `bounds` that lies on `piece`'s side of each of
/// `planes` (above plane `k` where bit `k` is set, else not above); the whole part for
/// [`IntraKey::WHOLE`]. 0 where nothing of it is there.
#[must_use]
pub(crate) fn part_area(t: &Triangle, bounds: &Aabb, planes: &[(Vec3, f32)], piece: u8) -> f64 {
    let Some((poly, len)) = t.clip_polygon(bounds) else {
        return 0.0;
    };
    // At most 9 corners from the box and one more per plane.
    let mut corners: [Vec3; 16] = [Vec3::ZERO; 16];
    corners[..len].copy_from_slice(&poly[..len]);
    let mut len = len;
    if piece != IntraKey::WHOLE {
        for (k, &(n, d)) in planes.iter().enumerate() {
            let sign = if piece >> k & 1 == 1 { 1.0 } else { -1.0 };
            let (next, n_len) = clip_convex::<Vec3, 16>(
                &corners[..len],
                |p| sign * f64::from(n.dot(p) - d),
                |a, b, s| a + (b - a) * s as f32,
            );
            corners = next;
            len = n_len;
            if len < 3 {
                return 0.0;
            }
        }
    }
    let o = corners[0].as_dvec3();
    let twice: f64 = (1..len - 1)
        .map(|i| {
            (corners[i].as_dvec3() - o)
                .cross(corners[i + 1].as_dvec3() - o)
                .length()
        })
        .sum();
    0.5 * twice
}

impl Cuts {
    /// The planes of the leaves `(bounds, triangles)` in order: for each triangle `t` of a
    /// leaf, the plane of each other triangle `o` of it, not parallel to `t`, whose part in the
    /// leaf has a box that meets the box of `t`'s, that divides `t`'s part (some of it farther
    /// than [`ON_PLANE`] on either side), and whose own part reaches `t`'s plane. (The boxes
    /// first: a leaf of the 100k-triangle terrain holds hundreds of triangles, and testing
    /// every pair's planes made its octree take 9 s instead of 0.2 s.)
    #[must_use]
    pub(crate) fn build<'a>(
        leaves: impl IntoIterator<Item = (Aabb, &'a [u32])>,
        triangles: &[Triangle],
    ) -> Cuts {
        let mut cuts = Cuts::default();
        for (bounds, list) in leaves {
            cuts.start.push(cuts.entries.len() as u32);
            if list.len() < 2 {
                continue;
            }
            let tol = ON_PLANE * bounds.size().max_element();
            let parts: Vec<Option<([Vec3; 12], usize)>> = list
                .iter()
                .map(|&t| triangles[t as usize].clip_polygon(&bounds))
                .collect();
            // Each part's box, grown by the tolerance.
            let boxes: Vec<Option<(Vec3, Vec3)>> = parts
                .iter()
                .map(|part| {
                    part.as_ref().map(|(poly, len)| {
                        let lo = poly[..*len].iter().fold(Vec3::INFINITY, |a, p| a.min(*p));
                        let hi = poly[..*len]
                            .iter()
                            .fold(Vec3::NEG_INFINITY, |a, p| a.max(*p));
                        (lo - Vec3::splat(tol), hi + Vec3::splat(tol))
                    })
                })
                .collect();
            let plane = |t: u32| {
                let tri = &triangles[t as usize];
                let n = tri.normal().normalize_or_zero();
                (n, n.dot(tri.v[0]))
            };
            // The pairs whose boxes meet, swept along x: each part's neighbours, ascending.
            let mut order: Vec<(usize, Vec3, Vec3)> = boxes
                .iter()
                .enumerate()
                .filter_map(|(k, b)| b.map(|(lo, hi)| (k, lo, hi)))
                .collect();
            order.sort_by(|a, b| a.1.x.total_cmp(&b.1.x));
            let mut near = vec![Vec::new(); list.len()];
            for (k, &(a, lo_a, hi_a)) in order.iter().enumerate() {
                for &(b, lo_b, hi_b) in &order[k + 1..] {
                    if lo_b.x > hi_a.x {
                        break;
                    }
                    if !(lo_b.cmpgt(hi_a).any() || hi_b.cmplt(lo_a).any()) {
                        near[a].push(b);
                        near[b].push(a);
                    }
                }
            }
            for (i, &t) in list.iter().enumerate() {
                let Some((poly, len)) = &parts[i] else {
                    continue;
                };
                let (nt, dt) = plane(t);
                near[i].sort_unstable();
                let first = cuts.planes.len() as u32;
                for &j in &near[i] {
                    let Some((other, other_len)) = &parts[j] else {
                        continue;
                    };
                    let (no, d_o) = plane(list[j]);
                    if no == Vec3::ZERO || nt.dot(no).abs() > 1.0 - 1e-6 {
                        continue;
                    }
                    let (lo, hi) = spread(&poly[..*len], no, d_o);
                    let (olo, ohi) = spread(&other[..*other_len], nt, dt);
                    // A quad's two triangles cut along one plane: kept once.
                    let kept = &cuts.planes[first as usize..];
                    if lo < -tol
                        && hi > tol
                        && olo <= tol
                        && ohi >= -tol
                        && !kept.iter().any(|&q| same_plane(q, (no, d_o), tol))
                    {
                        cuts.planes.push((no, d_o));
                        if cuts.planes.len() as u32 - first == MAX_CUTS as u32 {
                            break;
                        }
                    }
                }
                let count = cuts.planes.len() as u32 - first;
                if count > 0 {
                    cuts.entries.push((t, first, count));
                }
            }
        }
        cuts.start.push(cuts.entries.len() as u32);
        cuts
    }

    /// The planes that divide triangle `tri`'s part in `leaf` (unit normal, offset).
    #[inline]
    pub(crate) fn planes_of(&self, leaf: usize, tri: u32) -> &[(Vec3, f32)] {
        let (a, b) = (self.start[leaf] as usize, self.start[leaf + 1] as usize);
        if a == b {
            return &[];
        }
        let entries = &self.entries[a..b];
        match entries.binary_search_by_key(&tri, |e| e.0) {
            Ok(i) => {
                let (_, first, count) = entries[i];
                &self.planes[first as usize..(first + count) as usize]
            }
            Err(_) => &[],
        }
    }

    /// Which side of the planes that divide triangle `tri`'s part in `leaf` the point `p`
    /// lies on: bit `k` set where it lies above plane `k`; 0 for an undivided part.
    #[inline]
    #[must_use]
    pub(crate) fn side(&self, leaf: usize, tri: u32, p: Vec3) -> u32 {
        side_of(self.planes_of(leaf, tri), p)
    }

    /// The [`IntraKey::piece`] of point `p` of triangle `tri` in `leaf` ([`piece_of`] its
    /// planes).
    #[inline]
    #[must_use]
    pub(crate) fn piece(&self, leaf: usize, tri: u32, p: Vec3) -> u8 {
        piece_of(self.planes_of(leaf, tri), p)
    }

    /// The area (m^2) of `piece` of triangle `t` (index `tri`) in `leaf`, whose bounds are
    /// `bounds` ([`part_area`] with its planes).
    #[must_use]
    pub(crate) fn piece_area(
        &self,
        leaf: usize,
        tri: u32,
        t: &Triangle,
        bounds: &Aabb,
        piece: u8,
    ) -> f64 {
        part_area(t, bounds, self.planes_of(leaf, tri), piece)
    }

    /// How many planes divide triangle `tri`'s part in `leaf` (its points fall on
    /// `2^count` sides at most).
    #[inline]
    #[must_use]
    pub(crate) fn count(&self, leaf: usize, tri: u32) -> usize {
        self.planes_of(leaf, tri).len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A floor in y = 0 and a wall standing on it at x = 0.3, in one leaf: the floor is
    /// divided by the wall's plane, the wall (wholly on the floor's upper side) is not.
    #[test]
    fn a_wall_standing_on_a_floor_divides_it_and_not_itself() {
        let p = Vec3::new;
        let floor = Triangle::new(p(-1., 0., -1.), p(-1., 0., 3.), p(3., 0., -1.));
        let wall = Triangle::new(p(0.3, 0., -1.), p(0.3, 3., -1.), p(0.3, 0., 3.));
        let bounds = Aabb {
            min: p(0., -0.5, 0.),
            max: p(1., 0.5, 1.),
        };
        let cuts = Cuts::build([(bounds, &[0u32, 1][..])], &[floor, wall]);
        assert_eq!((cuts.count(0, 0), cuts.count(0, 1)), (1, 0));
        let (left, right) = (p(0.2, 0., 0.5), p(0.4, 0., 0.5));
        assert_ne!(cuts.side(0, 0, left), cuts.side(0, 0, right));
        assert_eq!(cuts.side(0, 0, right), cuts.side(0, 0, p(0.9, 0., 0.1)));
        assert_eq!(cuts.side(0, 1, p(0.3, 0.2, 0.5)), 0);
        // The same wall beside the leaf: nothing of the floor's part is divided.
        let aside = Triangle::new(p(1.3, 0., -1.), p(1.3, 3., -1.), p(1.3, 0., 3.));
        let cuts = Cuts::build([(bounds, &[0u32, 1][..])], &[floor, aside]);
        assert_eq!(cuts.count(0, 0), 0);
    }

    /// The floor's part in the leaf (the unit square at y = 0, wholly covered) is divided by
    /// a wall at x = 0.3 and another at z = 0.8: its four pieces are the four rectangles,
    /// each point names the piece it lies in, and an undivided part is one piece, whole.
    #[test]
    fn the_pieces_of_a_divided_floor_are_its_rectangles() {
        let p = Vec3::new;
        let floor = Triangle::new(p(-1., 0., -1.), p(-1., 0., 3.), p(3., 0., -1.));
        let wall = Triangle::new(p(0.3, 0., -1.), p(0.3, 3., -1.), p(0.3, 0., 3.));
        let back = Triangle::new(p(-1., 0., 0.8), p(3., 0., 0.8), p(-1., 3., 0.8));
        let bounds = Aabb {
            min: p(0., -0.5, 0.),
            max: p(1., 0.5, 1.),
        };
        let tris = [floor, wall, back];
        let cuts = Cuts::build([(bounds, &[0u32, 1, 2][..])], &tris);
        assert_eq!(cuts.count(0, 0), 2);
        let mut total = 0.0;
        for (x, z) in [(0.1, 0.1), (0.6, 0.1), (0.1, 0.9), (0.6, 0.9)] {
            let piece = cuts.piece(0, 0, p(x, 0., z));
            assert_ne!(piece, IntraKey::WHOLE);
            let w = if x < 0.3 { 0.3 } else { 0.7 };
            let d = if z < 0.8 { 0.8 } else { 0.2 };
            let a = cuts.piece_area(0, 0, &floor, &bounds, piece);
            assert!(
                (a - w * d).abs() < 1e-6,
                "piece at ({x}, {z}): {a} against {}",
                w * d
            );
            total += a;
        }
        assert!((total - 1.0).abs() < 1e-6);
        let whole = cuts.piece_area(0, 0, &floor, &bounds, IntraKey::WHOLE);
        assert!((whole - 1.0).abs() < 1e-6);
        // The wall stands on the floor's upper side, and the back wall divides it: two
        // pieces of its part (0.5 m high in the leaf).
        assert_eq!(cuts.count(0, 1), 1);
        for (z, want) in [(0.5, 0.4), (0.9, 0.1)] {
            let piece = cuts.piece(0, 1, p(0.3, 0.2, z));
            let a = cuts.piece_area(0, 1, &wall, &bounds, piece);
            assert!((a - want).abs() < 1e-6, "the wall's piece at z {z}: {a}");
        }
        // Without the back wall, the wall is one piece, its whole part in the leaf.
        let cuts = Cuts::build([(bounds, &[0u32, 1][..])], &tris[..2]);
        assert_eq!(cuts.piece(0, 1, p(0.3, 0.2, 0.5)), IntraKey::WHOLE);
        let a = cuts.piece_area(0, 1, &wall, &bounds, IntraKey::WHOLE);
        assert!((a - 0.5).abs() < 1e-6, "the wall's part: {a}");
    }
}
