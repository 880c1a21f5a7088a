//! The octree of cells (paper section 2, docs/design.md section 2): a root cube around the scene,
//! split where a cell holds more than `max_objects` triangles, down to `max_depth`.
//!
//! Owns the cell hierarchy, the triangles of each leaf, point location and the step from a leaf
//! to the leaf on the other side of a face. Knows nothing of light: no powers, no sexels.

use crate::cuts::Cuts;
use crate::directions::Face;
use crate::geometry::{Aabb, Ray, Triangle};
use crate::leaf_bvh::LeafBvhs;
use glam::Vec3;

/// Deepest supported subdivision (integer cell coordinates are kept in 16 bits per axis).
pub const MAX_SUPPORTED_DEPTH: u32 = 16;

#[derive(Clone, Copy, Debug)]
enum Node {
    Branch { first_child: u32 },
    Leaf { leaf: u32 },
}

/// A leaf cell: the cells that hold light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leaf {
    /// World-space bounds.
    pub bounds: Aabb,
    /// Depth below the root (root = 0).
    pub depth: u32,
    /// Integer position of the minimum corner, in units of the deepest possible cell.
    pub origin: [u32; 3],
    /// Edge length in the same units.
    pub size: u32,
    tri_start: u32,
    tri_len: u32,
}

impl Leaf {
    /// Number of triangles that overlap this leaf.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.tri_len as usize
    }

    /// Whether no triangle overlaps this leaf.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.tri_len == 0
    }

    /// Edge length in metres.
    #[must_use]
    pub fn side(&self) -> f32 {
        self.bounds.max.x - self.bounds.min.x
    }
}

/// Where a ray goes when it leaves a leaf.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Exit {
    /// It enters `leaf` at `point`, through the face of `leaf` normal to `axis`.
    Enter {
        /// The leaf entered.
        leaf: usize,
        /// The entry point, on that face.
        point: Vec3,
        /// Axis of the entry face.
        axis: usize,
    },
    /// It leaves the root cube.
    Escaped,
}

/// Why an octree could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TooManyLeaves {
    /// Leaves counted when the build stopped.
    pub leaves: usize,
}

/// The octree: the root cube, its nodes and leaves, and the triangles of each leaf.
#[derive(Clone, Debug)]
pub struct Octree {
    root: Aabb,
    max_depth: u32,
    nodes: Vec<Node>,
    leaves: Vec<Leaf>,
    leaf_tris: Vec<u32>,
    /// The triangles of each leaf that meet each of its faces ([`Octree::face_triangles`]):
    /// per leaf, the start of each face's run in `face_tris` (faces in [`Face::ALL`] order)
    /// and the end of the last.
    face_runs: Vec<[u32; 7]>,
    face_tris: Vec<u32>,
    /// Per leaf and face ([`Face::ALL`] order), the node across the face ([`Across`]); `None`
    /// on the root cube's boundary.
    across: Vec<[Option<Across>; 6]>,
    /// A hash of the geometry the tree was built over and of its cells ([`Octree::fingerprint`]).
    fingerprint: u64,
    /// The hierarchies of the leaves that hold many triangles ([`Octree::bvh`]).
    bvh: LeafBvhs,
    /// One hierarchy over every triangle, as if the root were a leaf ([`Octree::scene_bvh`]).
    scene_bvh: LeafBvhs,
    /// The planes that divide each leaf's triangles' parts ([`Octree::cuts`]).
    cuts: Cuts,
}

/// The node on the other side of a leaf's face: the leaf there when it is at least as large,
/// otherwise the branch of the leaf's own size whose children hold the face's neighbours.
/// [`Octree::exit`] descends from it instead of from the root.
#[derive(Clone, Copy, Debug)]
struct Across {
    node: u32,
    origin: [u32; 3],
    size: u32,
    bounds: Aabb,
}

impl Octree {
    /// Builds the octree of `triangles`: a cell with more than `max_objects` overlapping
    /// triangles (triangle-box overlap) and shallower than `max_depth` is split into 8.
    ///
    /// Stops with [`TooManyLeaves`] as soon as the leaf count would pass `max_leaves`, so that a
    /// setting too large for memory is refused before anything large is allocated.
    pub fn build(
        triangles: &[Triangle],
        max_objects: usize,
        max_depth: u32,
        max_leaves: usize,
    ) -> Result<Octree, TooManyLeaves> {
        let max_depth = max_depth.min(MAX_SUPPORTED_DEPTH);
        let bbox = Aabb::around(triangles.iter().flat_map(|t| t.v));
        let extent = bbox.size().max_element().max(1e-3);
        // A small margin, and a slightly irregular one, so that walls of axis-aligned scenes do
        // not fall on cell boundaries.
        let side = extent * 1.0203;
        let min = bbox.center() - Vec3::splat(0.5 * side);
        let root = Aabb::new(min, min + Vec3::splat(side));
        let mut tree = Octree {
            root,
            max_depth,
            nodes: vec![Node::Leaf { leaf: 0 }],
            leaves: Vec::new(),
            leaf_tris: Vec::new(),
            face_runs: Vec::new(),
            face_tris: Vec::new(),
            across: Vec::new(),
            fingerprint: 0,
            bvh: LeafBvhs::default(),
            scene_bvh: LeafBvhs::default(),
            cuts: Cuts::default(),
        };
        let full = 1u32 << max_depth;
        let all: Vec<u32> = (0..triangles.len() as u32).collect();
        // Work list of (node, origin, size, depth, triangles).
        let mut work = vec![(0usize, [0u32; 3], full, 0u32, all)];
        let mut leaf_count = 1usize;
        while let Some((node, origin, size, depth, tris)) = work.pop() {
            if tris.len() > max_objects && depth < max_depth {
                leaf_count += 7;
                if leaf_count > max_leaves {
                    return Err(TooManyLeaves { leaves: leaf_count });
                }
                let first = tree.nodes.len();
                tree.nodes[node] = Node::Branch {
                    first_child: first as u32,
                };
                tree.nodes
                    .extend(std::iter::repeat_n(Node::Leaf { leaf: 0 }, 8));
                let half = size / 2;
                for c in 0..8usize {
                    let o = [
                        origin[0] + half * (c as u32 & 1),
                        origin[1] + half * ((c as u32 >> 1) & 1),
                        origin[2] + half * ((c as u32 >> 2) & 1),
                    ];
                    let b = tree.cell_bounds(o, half);
                    let sub: Vec<u32> = tris
                        .iter()
                        .copied()
                        .filter(|&t| triangles[t as usize].overlaps(&b))
                        .collect();
                    work.push((first + c, o, half, depth + 1, sub));
                }
            } else {
                let leaf = tree.leaves.len() as u32;
                tree.nodes[node] = Node::Leaf { leaf };
                tree.leaves.push(Leaf {
                    bounds: tree.cell_bounds(origin, size),
                    depth,
                    origin,
                    size,
                    tri_start: tree.leaf_tris.len() as u32,
                    tri_len: tris.len() as u32,
                });
                tree.leaf_tris.extend_from_slice(&tris);
            }
        }
        tree.index_faces(triangles);
        tree.link_faces();
        tree.fingerprint = tree.hash(triangles);
        tree.bvh = LeafBvhs::build(
            (0..tree.leaves.len()).map(|i| (tree.leaves[i].bounds, tree.leaf_triangles(i))),
            triangles,
        );
        let all: Vec<u32> = (0..triangles.len() as u32).collect();
        tree.scene_bvh = LeafBvhs::build([(tree.root, &all[..])], triangles);
        tree.cuts = Cuts::build(
            (0..tree.leaves.len()).map(|i| (tree.leaves[i].bounds, tree.leaf_triangles(i))),
            triangles,
        );
        Ok(tree)
    }

    /// A hash of the triangles' vertices, the root cube, and every leaf's place and triangles.
    fn hash(&self, triangles: &[Triangle]) -> u64 {
        let words = triangles
            .iter()
            .flat_map(|t| t.v)
            .chain([self.root.min, self.root.max])
            .flat_map(|v| v.to_array())
            .map(|x| u64::from(x.to_bits()))
            .chain(self.leaves.iter().flat_map(|l| {
                let [x, y, z] = l.origin;
                [x, y, z, l.size, l.tri_start, l.tri_len].map(u64::from)
            }))
            .chain(self.leaf_tris.iter().map(|&t| u64::from(t)));
        words.fold(0x6669_6174_u64, |h, w| crate::sampling::mix(h ^ w))
    }

    /// Identifies the tree: equal for trees built from the same triangles with the same
    /// settings, and (but for a 64-bit hash collision) different otherwise. What is computed
    /// for one tree's leaves (a [`crate::Shader`]'s visible points) is valid for another
    /// exactly when their fingerprints are equal.
    #[must_use]
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// Finds, for each face of each leaf, the node across it ([`Across`]).
    fn link_faces(&mut self) {
        let full = 1u32 << self.max_depth;
        self.across = (0..self.leaves.len())
            .map(|i| {
                let l = self.leaves[i];
                Face::ALL.map(|face| {
                    if self.on_root_boundary(i, face) {
                        return None;
                    }
                    // A point of the cell of the leaf's size across the face, in integer units.
                    let mut target = l.origin;
                    target[face.axis] = if face.max_side {
                        l.origin[face.axis] + l.size
                    } else {
                        l.origin[face.axis] - l.size
                    };
                    let (mut node, mut origin, mut size) = (0usize, [0u32; 3], full);
                    while let Node::Branch { first_child } = self.nodes[node] {
                        if size <= l.size {
                            break;
                        }
                        let half = size / 2;
                        let mut c = 0usize;
                        for (a, o) in origin.iter_mut().enumerate() {
                            if target[a] >= *o + half {
                                c |= 1 << a;
                                *o += half;
                            }
                        }
                        size = half;
                        node = first_child as usize + c;
                    }
                    Some(Across {
                        node: node as u32,
                        origin,
                        size,
                        bounds: self.cell_bounds(origin, size),
                    })
                })
            })
            .collect();
    }

    /// Lists, for each face of each leaf, the leaf's triangles that meet that face: the box of
    /// the face thickened by a thousandth of the leaf's side, so that the list holds every
    /// triangle that could cross a segment lying on the face, whatever the float rounding.
    fn index_faces(&mut self, triangles: &[Triangle]) {
        self.face_runs.reserve(self.leaves.len());
        for i in 0..self.leaves.len() {
            let l = self.leaves[i];
            let margin = 1e-3 * l.side();
            let mut runs = [0u32; 7];
            for (f, face) in Face::ALL.iter().enumerate() {
                runs[f] = self.face_tris.len() as u32;
                let plane = if face.max_side {
                    l.bounds.max[face.axis]
                } else {
                    l.bounds.min[face.axis]
                };
                let mut b = Aabb::new(
                    l.bounds.min - Vec3::splat(margin),
                    l.bounds.max + Vec3::splat(margin),
                );
                b.min[face.axis] = plane - margin;
                b.max[face.axis] = plane + margin;
                let start = l.tri_start as usize;
                for k in start..start + l.tri_len as usize {
                    let t = self.leaf_tris[k];
                    if triangles[t as usize].overlaps(&b) {
                        self.face_tris.push(t);
                    }
                }
            }
            runs[6] = self.face_tris.len() as u32;
            self.face_runs.push(runs);
        }
    }

    /// World coordinate of integer position `k` along `axis`. Every cell boundary is computed
    /// here, so neighbouring cells agree on it exactly.
    #[inline]
    fn coord(&self, axis: usize, k: u32) -> f32 {
        let side = (self.root.max[axis] - self.root.min[axis]) as f64;
        // Times 2^-max_depth: the same value as dividing by 2^max_depth (a power of two scales
        // the rounded product exactly), without a division on the hot path of `locate`.
        let scale = f64::from_bits((1023 - self.max_depth as u64) << 52);
        (self.root.min[axis] as f64 + side * k as f64 * scale) as f32
    }

    fn cell_bounds(&self, origin: [u32; 3], size: u32) -> Aabb {
        Aabb::new(
            Vec3::new(
                self.coord(0, origin[0]),
                self.coord(1, origin[1]),
                self.coord(2, origin[2]),
            ),
            Vec3::new(
                self.coord(0, origin[0] + size),
                self.coord(1, origin[1] + size),
                self.coord(2, origin[2] + size),
            ),
        )
    }

    /// The root cube.
    #[must_use]
    pub fn root(&self) -> Aabb {
        self.root
    }

    /// The subdivision limit the tree was built with.
    #[must_use]
    pub fn max_depth(&self) -> u32 {
        self.max_depth
    }

    /// All leaves, in a fixed order.
    #[must_use]
    pub fn leaves(&self) -> &[Leaf] {
        &self.leaves
    }

    /// Leaf `i`.
    #[inline]
    #[must_use]
    pub fn leaf(&self, i: usize) -> &Leaf {
        &self.leaves[i]
    }

    /// The bounding volume hierarchies of the leaves that hold many triangles, over the
    /// positions in [`Octree::leaf_triangles`].
    #[inline]
    #[must_use]
    pub fn bvh(&self) -> &LeafBvhs {
        &self.bvh
    }

    /// One bounding volume hierarchy over all the triangles (its "leaf" 0 is the root cube,
    /// its positions the triangles' indices), for rays that cross many leaves: shading's
    /// gather rays. Without a hierarchy ([`LeafBvhs::has`] false) when the scene has at most
    /// [`crate::leaf_bvh::BVH_ABOVE`] triangles: the plain loop over them is as fast.
    #[inline]
    #[must_use]
    pub fn scene_bvh(&self) -> &LeafBvhs {
        &self.scene_bvh
    }

    /// The planes that divide each leaf's triangles' parts, where other triangles of the leaf
    /// meet them ([`Cuts`]).
    #[inline]
    #[must_use]
    pub(crate) fn cuts(&self) -> &Cuts {
        &self.cuts
    }

    /// Indices of the triangles that overlap leaf `i`, ascending (each leaf's list is its
    /// parent's filtered, from all the triangles in order).
    #[inline]
    #[must_use]
    pub fn leaf_triangles(&self, i: usize) -> &[u32] {
        let l = &self.leaves[i];
        &self.leaf_tris[l.tri_start as usize..(l.tri_start + l.tri_len) as usize]
    }

    /// Whether leaf `i` lists triangle `tri` (a binary search of its ascending list: a leaf of
    /// a large mesh holds thousands).
    #[inline]
    #[must_use]
    pub fn leaf_holds(&self, i: usize, tri: u32) -> bool {
        self.leaf_triangles(i).binary_search(&tri).is_ok()
    }

    /// Indices of the triangles of leaf `i` that meet its `face` (within a thousandth of the
    /// leaf's side): the only ones that can separate two points of that face.
    #[inline]
    #[must_use]
    pub fn face_triangles(&self, i: usize, face: Face) -> &[u32] {
        let f = 2 * face.axis + face.max_side as usize;
        let r = &self.face_runs[i];
        &self.face_tris[r[f] as usize..r[f + 1] as usize]
    }

    /// The pairs of a leaf face and a triangle of the leaf that meets it, over all leaves: the
    /// length of every [`Self::face_triangles`] list together.
    #[must_use]
    pub fn face_triangle_count(&self) -> usize {
        self.face_tris.len()
    }

    /// The leaf containing `p`; on a boundary, the leaf on the side `dir` points to.
    #[must_use]
    pub fn locate(&self, p: Vec3, dir: Vec3) -> usize {
        self.descend(0, [0; 3], 1 << self.max_depth, p, dir)
    }

    /// [`Self::locate`] from `node` (integer `origin` and `size`) down: the leaf below it that
    /// holds `p`, which must lie in the node (or on its boundary, on the side `dir` enters).
    fn descend(&self, node: usize, origin: [u32; 3], size: u32, p: Vec3, dir: Vec3) -> usize {
        let (mut node, mut origin, mut size) = (node, origin, size);
        loop {
            match self.nodes[node] {
                Node::Leaf { leaf } => return leaf as usize,
                Node::Branch { first_child } => {
                    let half = size / 2;
                    let mut c = 0usize;
                    for (a, o) in origin.iter_mut().enumerate() {
                        let mid = self.coord(a, *o + half);
                        let upper = p[a] > mid || (p[a] == mid && dir[a] >= 0.0);
                        if upper {
                            c |= 1 << a;
                            *o += half;
                        }
                    }
                    size = half;
                    node = first_child as usize + c;
                }
            }
        }
    }

    /// Whether `face` of leaf `i` lies on the root cube's boundary.
    #[must_use]
    pub fn on_root_boundary(&self, i: usize, face: Face) -> bool {
        let l = &self.leaves[i];
        if face.max_side {
            l.origin[face.axis] + l.size == 1u32 << self.max_depth
        } else {
            l.origin[face.axis] == 0
        }
    }

    /// The leaf that `x`, a point of `from`'s `face`, lies in on the side `dir` points to:
    /// [`Self::locate`]'s answer. It descends from the node across the face when `x` lies
    /// strictly inside it across the face's two axes, where the root's descent would reach that
    /// node; on its edge (a ray that passes an edge or corner) the leaf entered may be a
    /// diagonal one, and it descends from the root.
    fn across_face(&self, from: usize, face: Face, x: Vec3, dir: Vec3) -> usize {
        let inside = |b: &Aabb| {
            (1..3).all(|k| {
                let a = (face.axis + k) % 3;
                x[a] > b.min[a] && x[a] < b.max[a]
            })
        };
        match &self.across[from][2 * face.axis + face.max_side as usize] {
            Some(n) if inside(&n.bounds) => self.descend(n.node as usize, n.origin, n.size, x, dir),
            _ => self.locate(x, dir),
        }
    }

    /// Follows `ray` (origin inside or on leaf `from`) out of that leaf: the leaf it enters
    /// next, the entry point and face, or [`Exit::Escaped`] if it leaves the root cube.
    #[must_use]
    pub fn exit(&self, from: usize, ray: &Ray) -> Exit {
        let l = &self.leaves[from];
        let (t, axis) = l.bounds.exit(ray);
        let face = Face::left_by(ray.dir, axis);
        if self.on_root_boundary(from, face) {
            return Exit::Escaped;
        }
        let mut x = ray.at(t).clamp(l.bounds.min, l.bounds.max);
        x[axis] = if face.max_side {
            l.bounds.max[axis]
        } else {
            l.bounds.min[axis]
        };
        let next = self.across_face(from, face, x, ray.dir);
        debug_assert_ne!(next, from, "a ray left leaf {from} into itself");
        let nb = &self.leaves[next].bounds;
        // The entry face of the next leaf: the plane through which `dir` enters that lies
        // nearest `x` (the exit face's plane itself, except where the ray passes an edge).
        let mut best = (f32::INFINITY, axis);
        for c in 0..3 {
            let plane = if ray.dir[c] > 0.0 {
                nb.min[c]
            } else {
                nb.max[c]
            };
            let dist = (x[c] - plane).abs();
            if dist < best.0 || (dist == best.0 && c == axis) {
                best = (dist, c);
            }
        }
        let entry_axis = best.1;
        x[entry_axis] = if ray.dir[entry_axis] > 0.0 {
            nb.min[entry_axis]
        } else {
            nb.max[entry_axis]
        };
        Exit::Enter {
            leaf: next,
            point: x.clamp(nb.min, nb.max),
            axis: entry_axis,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaf_lists_ascend_so_membership_is_a_binary_search() {
        let mut tris = wall_scene();
        for k in 0..20 {
            let x = 0.05 * k as f32;
            tris.push(Triangle::new(
                Vec3::new(x, 0.3, 0.3),
                Vec3::new(x + 0.04, 0.3, 0.3),
                Vec3::new(x, 0.34, 0.3),
            ));
        }
        let tree = Octree::build(&tris, 2, 4, 1 << 20).unwrap();
        for i in 0..tree.leaves().len() {
            let list = tree.leaf_triangles(i);
            assert!(list.windows(2).all(|w| w[0] < w[1]), "leaf {i}: {list:?}");
            for t in 0..tris.len() as u32 {
                assert_eq!(
                    tree.leaf_holds(i, t),
                    list.contains(&t),
                    "leaf {i}, triangle {t}"
                );
            }
        }
    }

    #[test]
    fn the_node_across_a_face_finds_the_leaf_the_root_finds() {
        // Uneven subdivision (a floor and one small triangle), so that faces meet larger,
        // equal and smaller neighbours.
        let mut tris = wall_scene();
        tris.push(Triangle::new(
            Vec3::new(0.6, 0.6, 0.6),
            Vec3::new(0.62, 0.6, 0.6),
            Vec3::new(0.6, 0.62, 0.6),
        ));
        let tree = Octree::build(&tris, 1, 5, 1 << 16).unwrap();
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut unit = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 40) as f32 / (1u64 << 24) as f32
        };
        let (mut checked, mut shortcuts, mut edges) = (0, 0, 0);
        for (i, l) in tree.leaves().iter().enumerate() {
            for face in Face::ALL {
                if tree.on_root_boundary(i, face) {
                    continue;
                }
                for k in 0..40 {
                    let mut x = l.bounds.min
                        + (l.bounds.max - l.bounds.min) * Vec3::new(unit(), unit(), unit());
                    x[face.axis] = if face.max_side {
                        l.bounds.max[face.axis]
                    } else {
                        l.bounds.min[face.axis]
                    };
                    // Some points on the face's edges and corners.
                    if k % 8 == 0 {
                        let a = (face.axis + 1) % 3;
                        x[a] = l.bounds.min[a];
                        edges += 1;
                    }
                    let mut dir = Vec3::new(unit() - 0.5, unit() - 0.5, unit() - 0.5);
                    dir[face.axis] = if face.max_side {
                        0.5 + unit()
                    } else {
                        -0.5 - unit()
                    };
                    let dir = dir.normalize();
                    assert_eq!(
                        tree.across_face(i, face, x, dir),
                        tree.locate(x, dir),
                        "leaf {i} {face:?} {x} {dir}"
                    );
                    checked += 1;
                    let n = tree.across[i][2 * face.axis + face.max_side as usize].unwrap();
                    shortcuts += usize::from(n.node != 0);
                }
            }
        }
        assert!(
            checked > 1000 && shortcuts > checked / 2 && edges > 0,
            "{checked} {shortcuts} {edges}"
        );
    }

    fn wall_scene() -> Vec<Triangle> {
        // The floor of a unit room: subdivision concentrates along it.
        vec![
            Triangle::new(Vec3::ZERO, Vec3::new(0., 0., 1.), Vec3::new(1., 0., 1.)),
            Triangle::new(Vec3::ZERO, Vec3::new(1., 0., 1.), Vec3::new(1., 0., 0.)),
            Triangle::new(
                Vec3::new(0., 1., 0.),
                Vec3::new(1., 1., 0.),
                Vec3::new(1., 1., 1.),
            ),
        ]
    }

    #[test]
    fn leaves_tile_the_root_cube() {
        let tree = Octree::build(&wall_scene(), 1, 4, usize::MAX).unwrap();
        let vol: f64 = tree
            .leaves()
            .iter()
            .map(|l| (l.side() as f64).powi(3))
            .sum();
        let root = tree.root().size().x as f64;
        assert!((vol - root.powi(3)).abs() < 1e-4 * root.powi(3));
        assert!(tree.leaves().len() > 8);
        // Every leaf at the limit depth or with few triangles.
        for (i, l) in tree.leaves().iter().enumerate() {
            assert!(l.depth == 4 || tree.leaf_triangles(i).len() <= 1);
        }
    }

    #[test]
    fn locate_finds_the_containing_leaf() {
        let tree = Octree::build(&wall_scene(), 1, 4, usize::MAX).unwrap();
        for (i, l) in tree.leaves().iter().enumerate() {
            assert_eq!(tree.locate(l.bounds.center(), Vec3::X), i);
        }
    }

    #[test]
    fn exit_reaches_the_neighbour_of_a_different_size() {
        let tree = Octree::build(&wall_scene(), 1, 4, usize::MAX).unwrap();
        let mut seed = 1u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            ((seed >> 40) as f32) / (1u64 << 24) as f32
        };
        let mut crossings = 0;
        for _ in 0..2000 {
            let dir = Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
            let start = tree.root().min + tree.root().size() * Vec3::new(next(), next(), next());
            let mut leaf = tree.locate(start, dir);
            let mut ray = Ray::new(start, dir);
            let mut steps = 0;
            while let Exit::Enter {
                leaf: n,
                point,
                axis,
            } = tree.exit(leaf, &ray)
            {
                let b = tree.leaf(n).bounds;
                assert!(b.contains(point), "{point} not in {b:?}");
                let plane = if dir[axis] > 0.0 {
                    b.min[axis]
                } else {
                    b.max[axis]
                };
                assert_eq!(point[axis], plane);
                assert!((point - ray.origin).dot(dir) >= -1e-6, "went backwards");
                leaf = n;
                ray = Ray::new(point, dir);
                steps += 1;
                assert!(steps < 200);
            }
            crossings += steps;
        }
        assert!(crossings > 2000);
    }

    #[test]
    fn build_stops_at_the_leaf_limit() {
        let err = Octree::build(&wall_scene(), 0, 12, 1000).unwrap_err();
        assert!(err.leaves > 1000);
    }
}
