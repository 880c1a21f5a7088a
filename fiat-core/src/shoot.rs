//! The first flight of area emitters shot as rays in continuous directions (docs/design.md section 3), the
//! alternative to `DistribLight` of the emission over the direction set (paper section 2).
//!
//! Owns two kernels: [`Transport::cast_sample`], the rays of an emitter's sample point,
//! cosine distributed, each walked through the octree to the first triangle it meets (a pure
//! function of the [`Sample`], so a strategy may cast many samples at once on its threads), and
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
    /// `tri`; from `fan` where there is one) or in the leaves it crosses.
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
        let mut from = leaf;
        let mut ray = ray;
        loop {
            let Some(e) = self.entry(from, &ray) else {
                return Shot::Escaped;
            };
            ray = Ray::new(e.point, ray.dir);
            if let Some((t, hit)) = self.beam_intersect(e.leaf, &ray, 0.0, None) {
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
