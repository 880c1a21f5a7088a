//! A bounding volume hierarchy over a scene's triangles: closest hit and occlusion queries.
//!
//! Owns the reference renderer's ray queries. Built from the scene's triangles alone; it must
//! not use FIAT's octree, so that the reference shares no acceleration structure (and none of
//! its bugs) with the solver.

use fiat_core::geometry::{Aabb, Ray, Triangle};
use glam::Vec3;

const LEAF_SIZE: usize = 4;
const BINS: usize = 12;

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first primitive; inner: index of the second child (the first follows the node).
    offset: u32,
    /// Primitives in a leaf; 0 for an inner node.
    count: u32,
    axis: u8,
}

/// The BVH: nodes in depth-first order and the triangles they index.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    triangles: Vec<Triangle>,
}

/// The closest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter.
    pub t: f32,
    /// Index of the triangle in the scene.
    pub triangle: u32,
}

fn slab(b: &Aabb, origin: Vec3, inv: Vec3, t_max: f32) -> bool {
    let t0 = (b.min - origin) * inv;
    let t1 = (b.max - origin) * inv;
    let lo = t0.min(t1);
    let hi = t0.max(t1);
    // NaN (0 * inf) compares false and drops out of max/min: an axis with zero direction and the
    // origin on a slab boundary does not reject the box.
    let enter = lo.x.max(lo.y).max(lo.z).max(0.0);
    let exit = hi.x.min(hi.y).min(hi.z).min(t_max);
    enter <= exit * (1.0 + 4.0 * f32::EPSILON)
}

impl Bvh {
    /// Builds the hierarchy by binned surface area heuristic.
    #[must_use]
    pub fn build(triangles: Vec<Triangle>) -> Self {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * triangles.len().max(1)),
            order: (0..triangles.len() as u32).collect(),
            triangles,
        };
        let centroids: Vec<Vec3> = bvh
            .triangles
            .iter()
            .map(|t| (t.v[0] + t.v[1] + t.v[2]) / 3.0)
            .collect();
        let n = bvh.order.len();
        bvh.build_node(&centroids, 0, n);
        bvh
    }

    fn bounds_of(&self, range: &[u32]) -> Aabb {
        Aabb::around(range.iter().flat_map(|&i| self.triangles[i as usize].v))
    }

    fn build_node(&mut self, centroids: &[Vec3], start: usize, end: usize) -> usize {
        let index = self.nodes.len();
        let bounds = self.bounds_of(&self.order[start..end]);
        self.nodes.push(Node {
            bounds,
            offset: start as u32,
            count: (end - start) as u32,
            axis: 0,
        });
        if end - start <= LEAF_SIZE {
            return index;
        }
        let cb = Aabb::around(
            self.order[start..end]
                .iter()
                .map(|&i| centroids[i as usize]),
        );
        let extent = cb.size();
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        if extent[axis] <= 0.0 {
            return index; // every centroid in one point: a leaf
        }
        // Binned SAH along the longest centroid axis.
        let bin_of = |c: Vec3| {
            (((c[axis] - cb.min[axis]) / extent[axis] * BINS as f32) as usize).min(BINS - 1)
        };
        let mut bin_bounds = [Aabb::new(Vec3::INFINITY, Vec3::NEG_INFINITY); BINS];
        let mut bin_count = [0usize; BINS];
        for &i in &self.order[start..end] {
            let b = bin_of(centroids[i as usize]);
            bin_count[b] += 1;
            for v in self.triangles[i as usize].v {
                bin_bounds[b].min = bin_bounds[b].min.min(v);
                bin_bounds[b].max = bin_bounds[b].max.max(v);
            }
        }
        let area = |b: &Aabb| {
            let s = (b.max - b.min).max(Vec3::ZERO);
            s.x * s.y + s.y * s.z + s.z * s.x
        };
        let merge = |a: &Aabb, b: &Aabb| Aabb::new(a.min.min(b.min), a.max.max(b.max));
        let mut best = (f32::INFINITY, BINS / 2);
        for split in 1..BINS {
            let (mut l, mut r) = (
                Aabb::new(Vec3::INFINITY, Vec3::NEG_INFINITY),
                Aabb::new(Vec3::INFINITY, Vec3::NEG_INFINITY),
            );
            let (mut nl, mut nr) = (0, 0);
            for b in 0..split {
                l = merge(&l, &bin_bounds[b]);
                nl += bin_count[b];
            }
            for b in split..BINS {
                r = merge(&r, &bin_bounds[b]);
                nr += bin_count[b];
            }
            if nl == 0 || nr == 0 {
                continue;
            }
            let cost = area(&l) * nl as f32 + area(&r) * nr as f32;
            if cost < best.0 {
                best = (cost, split);
            }
        }
        let mut mid = start;
        for k in start..end {
            if bin_of(centroids[self.order[k] as usize]) < best.1 {
                self.order.swap(k, mid);
                mid += 1;
            }
        }
        if mid == start || mid == end {
            mid = (start + end) / 2; // no useful split: halve
        }
        self.build_node(centroids, start, mid);
        let right = self.build_node(centroids, mid, end);
        self.nodes[index].offset = right as u32;
        self.nodes[index].count = 0;
        self.nodes[index].axis = axis as u8;
        index
    }

    /// The triangles, indexed as in the scene.
    #[must_use]
    pub fn triangles(&self) -> &[Triangle] {
        &self.triangles
    }

    /// The first triangle `ray` meets with parameter in `(t_min, t_max]`, skipping `skip`.
    #[must_use]
    pub fn closest(&self, ray: &Ray, t_min: f32, t_max: f32, skip: Option<u32>) -> Option<Hit> {
        self.walk(ray, t_min, t_max, skip, false)
    }

    /// Whether anything meets `ray` with parameter in `(t_min, t_max]`, skipping `skip`.
    #[must_use]
    pub fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32, skip: Option<u32>) -> bool {
        self.walk(ray, t_min, t_max, skip, true).is_some()
    }

    fn walk(&self, ray: &Ray, t_min: f32, t_max: f32, skip: Option<u32>, any: bool) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv = ray.dir.recip();
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if !slab(&node.bounds, ray.origin, inv, t_best) {
                continue;
            }
            if node.count > 0 {
                let s = node.offset as usize;
                for &i in &self.order[s..s + node.count as usize] {
                    if Some(i) == skip {
                        continue;
                    }
                    if let Some(t) = self.triangles[i as usize].intersect(ray, t_min, t_best) {
                        best = Some(Hit { t, triangle: i });
                        t_best = t;
                        if any {
                            return best;
                        }
                    }
                }
            } else {
                let first = stack[top] + 1;
                let second = node.offset;
                // Visit the child on the ray's side first.
                let (near, far) = if ray.dir[node.axis as usize] < 0.0 {
                    (second, first)
                } else {
                    (first, second)
                };
                stack[top] = far;
                stack[top + 1] = near;
                top += 2;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;

    #[test]
    fn agrees_with_brute_force() {
        let mut r = Rng::new(&[42]);
        let mut p = || Vec3::new(r.uniform(), r.uniform(), r.uniform());
        let tris: Vec<Triangle> = (0..300)
            .map(|_| {
                let a = p();
                Triangle::new(a, a + 0.2 * (p() - 0.5), a + 0.2 * (p() - 0.5))
            })
            .collect();
        let bvh = Bvh::build(tris.clone());
        for _ in 0..2000 {
            let ray = Ray::new(p() * 1.4 - 0.2, (p() - 0.5).normalize());
            let brute = tris
                .iter()
                .enumerate()
                .filter_map(|(i, t)| t.intersect(&ray, 0.0, 10.0).map(|t| (t, i as u32)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let got = bvh
                .closest(&ray, 0.0, 10.0, None)
                .map(|h| (h.t, h.triangle));
            assert_eq!(got, brute);
            assert_eq!(bvh.occluded(&ray, 0.0, 10.0, None), brute.is_some());
        }
    }
}
