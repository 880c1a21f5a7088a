//! The first flight of area emitters shot as rays in continuous directions, and of
//! directional lights as parallel rays along their exact direction (docs/design.md section 3):
//! the alternative to `DistribLight` of the emission over the direction set (paper section 2).
//!
//! Owns three kernels: [`Transport::cast_sample`], the rays of an emitter's sample point,
//! cosine distributed, each followed to the first triangle it meets (in its own cell, then
//! over the scene's hierarchy, in the cell that holds the point met; a pure
//! function of the [`Sample`], so a strategy may cast many samples at once on its threads);
//! [`Transport::cast_sun`], a directional light's ray from the root cube's side
//! ([`Transport::sun_ray`]), followed the same way; and
//! [`Transport::book_shots`], which hands their power over in the rays' order: an arrival of
//! the emitter's own cell at the exact point, or one handed over for the cell it lies in (the
//! solver distributes those cell by cell before balancing). Sent along the D directions
//! instead, a small emitter's light reaches a surface as a few shifted copies of its shape
//! (the "ray effect": the Cornell box's floor read 0.56-1.72 of the reference leaf by leaf at D
//! = 192), and a face standing on that floor carries the spots on as its bounced light. Writes
//! only through an [`Outlet`]; must not touch the budget beyond the tally.

use crate::balance::fan::Fan;
use crate::balance::{Arrival, Outlet, Transport};
use crate::geometry::Ray;
use crate::sampling::{cosine_direction, jittered};
use glam::{DVec3, Vec3};

/// A point of an area emitter and the rays it shoots ([`Transport::cast_sample`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The leaf that holds the point.
    pub leaf: usize,
    /// The emitter triangle.
    pub triangle: u32,
    /// The point.
    pub point: Vec3,
    /// The power it emits.
    pub power: DVec3,
    /// Rays to shoot (rounded up to a square).
    pub rays: usize,
    /// Names the sample's jitter.
    pub seed: u64,
}

impl Sample {
    /// The power each of its rays carries.
    #[must_use]
    pub fn share(&self) -> DVec3 {
        let side = (self.rays as f64).sqrt().ceil().max(1.0) as usize;
        self.power / (side * side) as f64
    }
}

/// Where one shot ray ended ([`Transport::cast_sample`]), carrying its share of the power.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shot {
    /// On a triangle of the emitter's own leaf.
    Local(Arrival),
    /// On a triangle of another leaf, stored in `slot`.
    Remote {
        /// The leaf met.
        leaf: usize,
        /// Its storage slot.
        slot: usize,
        /// The arrival there.
        arrival: Arrival,
    },
    /// Out of the root cube.
    Escaped,
}

impl Transport<'_> {
    /// The rays of `sample`, cosine distributed about the triangle's normal on a jittered
    /// `sqrt(rays)` grid, each followed to its end: appended to `shots` in the grid's order.
    /// Reads only the geometry, so samples may be cast in any order or at once.
    pub fn cast_sample(&self, sample: &Sample, shots: &mut Vec<Shot>) {
        let side = (sample.rays as f64).sqrt().ceil().max(1.0) as usize;
        let share = sample.share();
        let tri = sample.triangle;
        let n = self.facets[tri as usize].normal;
        let eps = 1e-5 * self.octree.leaf(sample.leaf).side();
        // Every ray leaves the sample's point into the emitter's front hemisphere: its cell's
        // triangles are tested as one fan ([`crate::balance::fan`]).
        let fan = Fan::build(self, sample.leaf, sample.point, n, tri);
        shots.reserve(side * side);
        for i in 0..side * side {
            let (u, v) = jittered(i, side, sample.seed);
            let w = cosine_direction(n, u, v);
            let ray = Ray::new(sample.point, w);
            shots.push(self.cast_ray(sample.leaf, tri, fan.as_ref(), ray, eps, share));
        }
    }

    /// Ray `i` of the jittered `side x side` grid over the root cube's face normal to `axis`
    /// that directional light travelling along `w` enters by, for the light `seed`
    /// ([`crate::SolveOptions::sun_rays`]): parallel rays whose tubes tile the face, and, over
    /// the faces `w` enters, the root's whole cross-section once.
    #[must_use]
    pub fn sun_ray(&self, w: Vec3, axis: usize, side: usize, i: usize, seed: u64) -> Ray {
        let root = self.octree.root();
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let (a, b) = jittered(i, side, seed);
        let mut origin = Vec3::ZERO;
        origin[axis] = if w[axis] > 0.0 {
            root.min[axis]
        } else {
            root.max[axis]
        };
        origin[u] = root.min[u] + a * (root.max[u] - root.min[u]);
        origin[v] = root.min[v] + b * (root.max[v] - root.min[v]);
        Ray::new(origin, w)
    }

    /// Where a directional light's ray [`Self::sun_ray`], carrying `power`, ends: the leaf it
    /// enters the root cube by, and its first hit over the scene (in the leaf that holds the
    /// point met), or its escape. The same kernel as an emitter's rays ([`Self::cast_sample`]),
    /// with no emitter to skip; reads only the geometry, so rays may be cast in any order or
    /// at once.
    #[must_use]
    pub fn cast_sun(&self, ray: Ray, power: DVec3) -> (usize, Shot) {
        let leaf = self.octree.locate(ray.origin, ray.dir);
        let eps = 1e-5 * self.octree.leaf(leaf).side();
        (leaf, self.cast_ray(leaf, u32::MAX, None, ray, eps, power))
    }

    /// Books the shots of a sample whose rays each carry `share`, in their order: each ray's
    /// share is emitted power (booked as `reflected` in the tally, as `DistribLight` books it);
    /// it arrives on a triangle of the sample's leaf (`out.hit`), or on one in another leaf
    /// (`remote(leaf, arrival)`, the power booked as sent to that leaf's slot), or escapes.
    pub fn book_shots(
        &self,
        shots: &[Shot],
        share: DVec3,
        out: &mut impl Outlet,
        remote: &mut impl FnMut(usize, Arrival),
    ) {
        for shot in shots {
            let tally = out.tally();
            tally.reflected += share;
            match *shot {
                Shot::Local(a) => {
                    tally.directions_written += 1;
                    out.hit(a);
                }
                Shot::Remote {
                    leaf,
                    slot,
                    arrival,
                } => {
                    // Booked as sent to that leaf, as a deposit would be: its books take it
                    // when the solver distributes the arrival there.
                    tally.deposit(slot, arrival.power, arrival.power);
                    remote(leaf, arrival);
                }
                Shot::Escaped => {
                    tally.directions_written += 1;
                    tally.escaped += share;
                }
            }
        }
    }

    /// One ray of [`Self::cast_sample`]: its first hit, within `leaf` (excluding the emitter
    /// `tri`; from `fan` where there is one), or beyond it over the scene's hierarchy, in the
    /// leaf that holds the point met.
    fn cast_ray(
        &self,
        leaf: usize,
        tri: u32,
        fan: Option<&Fan>,
        ray: Ray,
        eps: f32,
        power: DVec3,
    ) -> Shot {
        if let Some((t, hit)) = self.fan_intersect(leaf, fan, &ray, eps, tri) {
            let point = ray.at(t);
            return Shot::Local(Arrival {
                triangle: hit,
                dir: self.arrival_direction(ray.dir, hit),
                point,
                power,
                patch: self.patch_of(leaf, hit, point),
            });
        }
        // Beyond the sample's leaf, the first triangle over the scene's hierarchy instead of
        // leaf by leaf (a walk that starts the ray again at each leaf's side can pass a
        // triangle lying on that side, where rounding puts the point just past it).
        let Some((t, hit)) = self.scene_intersect(&ray, eps, Some(tri)) else {
            return Shot::Escaped;
        };
        let point = ray.at(t);
        // The leaf the ray meets the triangle in, which must list it.
        let behind = self.leaf_meeting(point, ray.dir, hit, self.side_tolerance(leaf));
        let arrival = |at: usize| Arrival {
            triangle: hit,
            dir: self.arrival_direction(ray.dir, hit),
            point,
            power,
            patch: self.patch_of(at, hit, point),
        };
        match behind.map(|at| (at, self.layout.slot(at))) {
            Some((at, _)) if at == leaf => Shot::Local(arrival(at)),
            // Every leaf that lists a triangle holds light (`skip_empty` skips only leaves
            // that list none).
            Some((at, Some(slot))) => Shot::Remote {
                leaf: at,
                slot,
                arrival: arrival(at),
            },
            // Rounding put the point in no leaf that lists the triangle: the leaves walked.
            _ => self.walk_ray(leaf, ray, power),
        }
    }

    /// The end of `ray`, from a point of `leaf` where it meets no triangle, walked through the
    /// leaves it crosses: the first triangle of each, tested from where the ray enters it.
    fn walk_ray(&self, leaf: usize, ray: Ray, power: DVec3) -> Shot {
        let mut from = leaf;
        let mut ray = ray;
        loop {
            let Some(e) = self.entry(from, &ray) else {
                return Shot::Escaped;
            };
            ray = Ray::new(e.point, ray.dir);
            let entering = self.entering(e.leaf);
            if let Some((t, hit)) = self.beam_intersect(e.leaf, &ray, entering, None) {
                let point = ray.at(t);
                return Shot::Remote {
                    leaf: e.leaf,
                    slot: e.slot,
                    arrival: Arrival {
                        triangle: hit,
                        dir: self.arrival_direction(ray.dir, hit),
                        point,
                        power,
                        patch: self.patch_of(e.leaf, hit, point),
                    },
                };
            }
            from = e.leaf;
        }
    }

    /// The direction an arrival along `w` on triangle `tri` is kept as: the nearest of the set
    /// that meets `tri` from the same side as `w`. Near grazing the nearest can lie across the
    /// plane, and the hit would be reflected out of the wrong side: from a closed box's ceiling
    /// out through it (0.2% of the light escaped so).
    #[must_use]
    pub fn arrival_direction(&self, w: Vec3, tri: u32) -> u32 {
        let n = self.facets[tri as usize].normal;
        let side = w.dot(n);
        let mut d = self.dirs.nearest(w);
        // Tilted ever further to `w`'s side of the plane until the direction is there too.
        let mut tilt = 0.0;
        while (self.dirs.get(d).dot(n) > 0.0) != (side > 0.0) && tilt < 8.0 {
            tilt += 0.25;
            d = self.dirs.nearest(w + n * side.signum() * tilt);
        }
        d as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// The first triangle `ray` meets past `eps` but `skip`, of all the scene's, tried one by
    /// one: its parameter and number.
    fn first_of_all(tr: &Transport<'_>, ray: &Ray, eps: f32, skip: u32) -> Option<(f32, u32)> {
        (0..tr.facets.len() as u32)
            .filter(|&t| t != skip)
            .filter_map(|t| {
                let f = &tr.facets[t as usize];
                Some((f.triangle.intersect(ray, eps, f32::INFINITY)?, t))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The Cornell box with a panel on the root cube's middle plane x, as the octree has it to
    /// the bit: rounding in the test of a triangle against a box lists it in the leaves on one
    /// side alone, so that rays from the other side meet it on the side of a leaf that does
    /// not list it (a walk from leaf to leaf passed through it there).
    fn box_with_panel(options: &SolveOptions) -> crate::Scene {
        let mut scene = scenes::cornell_box();
        scene.name = "cornell box + panel".into();
        let solver = Solver::new(&scene, *options).unwrap();
        let (tree, root) = (solver.octree(), solver.octree().root());
        let x = tree.leaf(tree.locate(root.center(), Vec3::X)).bounds.min.x;
        let at = |y: f32, z: f32| {
            let f = |a: usize, t: f32| root.min[a] + t * (root.max[a] - root.min[a]);
            Vec3::new(x, f(1, y), f(2, z))
        };
        for (a, b, c) in [
            (at(0.3, 0.3), at(0.7, 0.3), at(0.7, 0.7)),
            (at(0.3, 0.3), at(0.7, 0.7), at(0.3, 0.7)),
        ] {
            scene.triangles.push(crate::scene::SceneTriangle {
                triangle: crate::geometry::Triangle::new(a, b, c),
                material: 0,
                normals: None,
            });
        }
        scene
    }

    #[test]
    fn shot_rays_meet_the_first_triangle_in_the_leaf_they_reach_it_from() {
        // Deep and uneven: many leaves crossed, empty ones among them, walls on leaf sides.
        let options = SolveOptions {
            max_depth: 4,
            max_objects: 2,
            ..SolveOptions::default()
        };
        let panel_first = scenes::cornell_box().triangles.len() as u32;
        let (mut remote, mut local, mut escaped, mut panel) = (0, 0, 0, 0);
        for scene in [box_with_panel(&options), scenes::scene2()] {
            let solver = Solver::new(&scene, options).unwrap();
            let tr = solver.transport();
            let size = tr.octree.root().max.x - tr.octree.root().min.x;
            for leaf in 0..tr.octree.leaves().len() {
                let bounds = tr.octree.leaf(leaf).bounds;
                for &tri in tr.octree.leaf_triangles(leaf) {
                    let f = &tr.facets[tri as usize];
                    let Some(point) = f.triangle.clipped_centroid(&bounds) else {
                        continue;
                    };
                    let sample = Sample {
                        leaf,
                        triangle: tri,
                        point,
                        power: DVec3::ONE,
                        rays: 16,
                        seed: u64::from(tri) * 7919 + leaf as u64,
                    };
                    let mut shots = Vec::new();
                    tr.cast_sample(&sample, &mut shots);
                    for (i, shot) in shots.iter().enumerate() {
                        let (u, v) = jittered(i, 4, sample.seed);
                        let ray = Ray::new(point, cosine_direction(f.normal, u, v));
                        let first = first_of_all(&tr, &ray, 1e-5 * bounds.max.x.max(1.0), tri);
                        // The first triangle of all, at its point, in a leaf that lists it and
                        // holds the point; the leaf just behind the point where that lists it.
                        let mut check = |at: usize, a: &Arrival| {
                            panel += usize::from(
                                scene.name == "cornell box + panel" && a.triangle >= panel_first,
                            );
                            let (t, hit) = first.expect("a triangle met");
                            assert_eq!(a.triangle, hit, "{ray:?}");
                            assert!((a.point - ray.at(t)).length() <= 1e-5 * size, "{ray:?}");
                            assert!(tr.octree.leaf_holds(at, hit));
                            let mut near = tr.octree.leaf(at).bounds;
                            near.min -= Vec3::splat(1e-5 * size);
                            near.max += Vec3::splat(1e-5 * size);
                            assert!(near.contains(a.point), "{ray:?}: {at}");
                            let step = 2e-5 * tr.octree.leaf(at).side();
                            let behind = tr.octree.locate(a.point - ray.dir * step, -ray.dir);
                            if tr.octree.leaf_holds(behind, hit) {
                                assert_eq!(at, behind, "{ray:?}");
                            }
                            assert_eq!(a.patch, tr.patch_of(at, hit, a.point));
                        };
                        match *shot {
                            Shot::Escaped => {
                                assert_eq!(first, None, "{ray:?}");
                                escaped += 1;
                            }
                            Shot::Local(a) => {
                                check(leaf, &a);
                                local += 1;
                            }
                            Shot::Remote {
                                leaf: at,
                                slot,
                                arrival,
                            } => {
                                assert_ne!(at, leaf);
                                assert_eq!(Some(slot), tr.layout.slot(at));
                                check(at, &arrival);
                                remote += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(panel > 100, "{panel} rays met the panel");
        assert!(
            remote > 1000 && local > 100 && escaped > 100,
            "{remote} {local} {escaped}"
        );
    }
}
