//! A bounding volume hierarchy over the triangles of each octree leaf that holds many
//! triangles: `BeamIntersect` (paper Figure 3a) in such a leaf visits the triangles near the
//! ray instead of all of them.
//!
//! Owns the hierarchies and their traversal. It knows triangles by their position in the
//! leaf's list ([`crate::Octree::leaf_triangles`]) and never tests a ray against a triangle
//! itself: the caller's test does, so the nearest hit is the one the plain loop over the list
//! would find, ties included (the later triangle of the list wins, as in that loop).

use crate::geometry::{Aabb, Ray, Triangle};
use glam::Vec3;

/// Leaves with more triangles than this get a hierarchy; below it the plain loop is as fast.
pub const BVH_ABOVE: usize = 12;

/// Triangles per node of the hierarchy at most.
const NODE_ITEMS: usize = 4;

/// One node: its box, and either its items (`count > 0`: `first..first + count` in the items)
/// or its two children (`count == 0`: the left child follows it, the right is `first`).
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    first: u32,
    count: u32,
}

/// The hierarchies of every leaf that holds more than [`BVH_ABOVE`] triangles.
#[derive(Clone, Debug, Default)]
pub struct LeafBvhs {
    /// Per leaf, the index of its root node, or `u32::MAX` for a leaf without a hierarchy.
    roots: Vec<u32>,
    nodes: Vec<Node>,
    /// Positions in the leaf's triangle list, in node order.
    items: Vec<u32>,
}

impl LeafBvhs {
    /// Builds a hierarchy for each leaf (bounds and triangle list) with more than
    /// [`BVH_ABOVE`] triangles. A triangle's box is clipped to its leaf, widened by a
    /// hundred-thousandth of the leaf's side so that rounding cannot hide a hit on it.
    pub fn build<'a>(
        leaves: impl IntoIterator<Item = (Aabb, &'a [u32])>,
        triangles: &[Triangle],
    ) -> Self {
        let mut out = LeafBvhs::default();
        for (bounds, list) in leaves {
            if list.len() <= BVH_ABOVE {
                out.roots.push(u32::MAX);
                continue;
            }
            let pad = Vec3::splat(1e-5 * bounds.size().max_element());
            let (cell_lo, cell_hi) = (bounds.min - pad, bounds.max + pad);
            let mut boxes: Vec<(Vec3, Vec3, Vec3, u32)> = list
                .iter()
                .enumerate()
                .map(|(pos, &t)| {
                    let b = Aabb::around(triangles[t as usize].v);
                    let lo = (b.min - pad).max(cell_lo);
                    let hi = (b.max + pad).min(cell_hi);
                    (lo, hi, 0.5 * (lo + hi), pos as u32)
                })
                .collect();
            out.roots.push(out.nodes.len() as u32);
            out.split(&mut boxes);
        }
        out
    }

    /// Adds the subtree over `boxes` (triangle box, centre, position), splitting at the median
    /// of the centres along the widest axis of their spread.
    fn split(&mut self, boxes: &mut [(Vec3, Vec3, Vec3, u32)]) {
        let (lo, hi) = boxes.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), b| (lo.min(b.0), hi.max(b.1)),
        );
        let me = self.nodes.len();
        self.nodes.push(Node {
            lo,
            hi,
            first: self.items.len() as u32,
            count: boxes.len() as u32,
        });
        if boxes.len() <= NODE_ITEMS {
            self.items.extend(boxes.iter().map(|b| b.3));
            return;
        }
        let (clo, chi) = boxes.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), b| (lo.min(b.2), hi.max(b.2)),
        );
        let spread = chi - clo;
        let axis = if spread.x >= spread.y && spread.x >= spread.z {
            0
        } else if spread.y >= spread.z {
            1
        } else {
            2
        };
        let mid = boxes.len() / 2;
        boxes.select_nth_unstable_by(mid, |a, b| a.2[axis].total_cmp(&b.2[axis]));
        let (left, right) = boxes.split_at_mut(mid);
        self.split(left);
        let right_index = self.nodes.len() as u32;
        self.split(right);
        self.nodes[me].first = right_index;
        self.nodes[me].count = 0;
    }

    /// Whether leaf `leaf` has a hierarchy.
    #[inline]
    #[must_use]
    pub fn has(&self, leaf: usize) -> bool {
        self.roots.get(leaf).is_some_and(|&r| r != u32::MAX)
    }

    /// The nearest hit along `ray` with parameter up to `t_max` among the triangles of leaf
    /// `leaf` (which must have a hierarchy, [`Self::has`]): `test(position, t_max)` tests the
    /// triangle at that position of the leaf's list and gives its hit parameter if it is at
    /// most `t_max`. Of equal parameters the later position wins. Returns the parameter and
    /// the position.
    #[inline]
    pub fn nearest(
        &self,
        leaf: usize,
        ray: &Ray,
        t_max: f32,
        mut test: impl FnMut(u32, f32) -> Option<f32>,
    ) -> Option<(f32, u32)> {
        let inv = ray.dir.recip();
        let mut best: Option<(f32, u32)> = None;
        let mut limit = t_max;
        // Slack as the plane test's: a box may be entered a rounding after `limit`.
        let reach = |limit: f32| limit + 1e-4 * limit + 1e-6;
        // Nodes still to visit, with the parameter where the ray enters their box.
        let mut stack = [(0u32, 0.0f32); 64];
        let mut top = 0;
        let root = self.roots[leaf];
        let mut next =
            entry(&self.nodes[root as usize], ray.origin, inv, reach(limit)).map(|_| root);
        while let Some(index) = next {
            let node = &self.nodes[index as usize];
            if node.count > 0 {
                for &pos in &self.items[node.first as usize..(node.first + node.count) as usize] {
                    if let Some(t) = test(pos, limit) {
                        let better = match best {
                            None => true,
                            Some((bt, bp)) => t < bt || (t == bt && pos > bp),
                        };
                        if better {
                            best = Some((t, pos));
                            limit = t;
                        }
                    }
                }
                next = None;
            } else {
                let (a, b) = (index + 1, node.first);
                let r = reach(limit);
                let ta = entry(&self.nodes[a as usize], ray.origin, inv, r);
                let tb = entry(&self.nodes[b as usize], ray.origin, inv, r);
                next = match (ta, tb) {
                    (Some(x), Some(y)) => {
                        // The nearer first; the other waits (a median split of a leaf's list
                        // is never 64 deep, but the stack stays total all the same).
                        let ((near, _), far) = if x <= y {
                            ((a, x), (b, y))
                        } else {
                            ((b, y), (a, x))
                        };
                        if top < stack.len() {
                            stack[top] = far;
                            top += 1;
                        }
                        Some(near)
                    }
                    (Some(_), None) => Some(a),
                    (None, Some(_)) => Some(b),
                    (None, None) => None,
                };
            }
            while next.is_none() && top > 0 {
                top -= 1;
                let (i, t) = stack[top];
                if t <= reach(limit) {
                    next = Some(i);
                }
            }
        }
        best
    }
}

/// Where the ray enters the node's box, if it does at a parameter in `[0, t_max]` (slab test;
/// along an axis where the direction is zero the slab holds the ray everywhere or nowhere).
#[inline(always)]
fn entry(node: &Node, origin: Vec3, inv: Vec3, t_max: f32) -> Option<f32> {
    let mut enter = 0.0f32;
    let mut leave = t_max;
    for a in 0..3 {
        if inv[a].is_infinite() {
            if origin[a] < node.lo[a] || origin[a] > node.hi[a] {
                return None;
            }
            continue;
        }
        let t0 = (node.lo[a] - origin[a]) * inv[a];
        let t1 = (node.hi[a] - origin[a]) * inv[a];
        enter = enter.max(t0.min(t1));
        leave = leave.min(t0.max(t1));
    }
    (enter <= leave).then_some(enter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::mix;

    fn unit(seed: u64) -> f32 {
        (mix(seed) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Random triangles in the unit cube, some sharing edges, and rays through it: the
    /// hierarchy finds the same nearest triangle as the plain loop, ties included.
    #[test]
    fn the_hierarchy_finds_what_the_plain_loop_finds() {
        let p = |s: u64| Vec3::new(unit(3 * s), unit(3 * s + 1), unit(3 * s + 2));
        let mut tris: Vec<Triangle> = (0..300u64)
            .map(|i| {
                let c = p(i);
                Triangle::new(
                    c,
                    c + 0.1 * (p(i + 1000) - 0.5),
                    c + 0.1 * (p(i + 2000) - 0.5),
                )
            })
            .collect();
        // A grid of triangles sharing edges and vertices, where ties between them happen.
        for j in 0..10 {
            for i in 0..10 {
                let v = |a: usize, b: usize| Vec3::new(a as f32 / 10.0, 0.5, b as f32 / 10.0);
                tris.push(Triangle::new(v(i, j), v(i, j + 1), v(i + 1, j + 1)));
                tris.push(Triangle::new(v(i, j), v(i + 1, j + 1), v(i + 1, j)));
            }
        }
        let list: Vec<u32> = (0..tris.len() as u32).collect();
        let cell = Aabb::new(Vec3::ZERO, Vec3::ONE);
        let bvh = LeafBvhs::build([(cell, &list[..])], &tris);
        assert!(bvh.has(0) && bvh.nodes.len() > 100);
        let mut found = 0;
        for k in 0..4000u64 {
            let o = p(50_000 + k);
            // Some rays straight down through the grid's vertices and edges.
            let ray = if k % 8 == 1 {
                // Along an axis, from a grid vertex: a zero direction component.
                let (a, b) = ((k / 8) % 11, (k / 88) % 11);
                Ray::new(Vec3::new(a as f32 / 10.0, 0.5, b as f32 / 10.0), Vec3::X)
            } else if k % 4 == 0 {
                let (a, b) = ((k / 4) % 11, (k / 44) % 11);
                Ray::new(
                    Vec3::new(a as f32 / 10.0, 0.9, b as f32 / 20.0),
                    Vec3::NEG_Y,
                )
            } else {
                Ray::new(o, p(90_000 + k) - 0.5)
            };
            let (t_exit, _) = cell.exit(&ray);
            let test = |pos: u32, t_max: f32| {
                tris[list[pos as usize] as usize].intersect(&ray, 1e-6, t_max)
            };
            let mut plain: Option<(f32, u32)> = None;
            let mut t_max = t_exit;
            for pos in 0..list.len() as u32 {
                if let Some(t) = test(pos, t_max) {
                    plain = Some((t, pos));
                    t_max = t;
                }
            }
            let fast = bvh.nearest(0, &ray, t_exit, test);
            assert_eq!(plain, fast, "ray {k}: {ray:?}");
            found += usize::from(plain.is_some());
        }
        assert!(found > 1000, "most rays hit something: {found}");
    }

    #[test]
    fn small_leaves_have_no_hierarchy() {
        let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); BVH_ABOVE];
        let list: Vec<u32> = (0..BVH_ABOVE as u32).collect();
        let bvh = LeafBvhs::build([(Aabb::new(Vec3::ZERO, Vec3::ONE), &list[..])], &tris);
        assert!(!bvh.has(0));
    }
}
