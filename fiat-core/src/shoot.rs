//! The first flight of area emitters shot as rays in continuous directions (docs/design.md section 3), the
//! alternative to `DistribLight` of the emission over the direction set (paper section 2).
//!
//! Owns one kernel, [`Transport::shoot`]: rays from an emitter's sample point, cosine
//! distributed, each walked through the octree to the first triangle it meets, where its
//! power arrives at the exact point: an arrival of the emitter's own cell, or one handed over
//! for the cell it lies in (the solver distributes those cell by cell before balancing). Sent
//! along the D directions instead, a small emitter's light reaches a
//! surface as a few shifted copies of its shape (the "ray effect": the Cornell box's floor
//! read 0.56-1.72 of the reference leaf by leaf at D = 192), and a face standing on that floor
//! carries the spots on as its bounced light. Writes only through an [`Outlet`]; must not
//! touch the budget beyond the tally.

use crate::balance::{Arrival, Outlet, Transport};
use crate::geometry::Ray;
use crate::sampling::{cosine_direction, jittered};
use glam::{DVec3, Vec3};

impl Transport<'_> {
    /// Shoots `power` from `point` on emitter triangle `tri` (in `leaf`) as `rays` rays, cosine
    /// distributed about the triangle's normal on a jittered `sqrt(rays)` grid, `seed` naming
    /// the sample. Each ray's share is emitted power (booked as `reflected` in the tally, as
    /// `DistribLight` books it); it arrives on a triangle of `leaf` (`out.hit`), or on one in a
    /// later leaf (`remote(leaf, arrival)`, the power booked as sent to that leaf's slot), or
    /// escapes.
    #[allow(clippy::too_many_arguments)]
    pub fn shoot(
        &self,
        leaf: usize,
        tri: u32,
        point: Vec3,
        power: DVec3,
        rays: usize,
        seed: u64,
        out: &mut impl Outlet,
        remote: &mut impl FnMut(usize, Arrival),
    ) {
        let side = (rays as f64).sqrt().ceil().max(1.0) as usize;
        let count = side * side;
        let share = power / count as f64;
        let n = self.facets[tri as usize].normal;
        let eps = 1e-5 * self.octree.leaf(leaf).side();
        for i in 0..count {
            let (u, v) = jittered(i, side, seed);
            let w = cosine_direction(n, u, v);
            out.tally().reflected += share;
            self.send_ray(leaf, tri, Ray::new(point, w), eps, share, out, remote);
        }
    }

    /// One ray of [`Self::shoot`]: its first hit, within `leaf` (excluding the emitter `tri`)
    /// or in the leaves it crosses.
    #[allow(clippy::too_many_arguments)]
    fn send_ray(
        &self,
        leaf: usize,
        tri: u32,
        ray: Ray,
        eps: f32,
        power: DVec3,
        out: &mut impl Outlet,
        remote: &mut impl FnMut(usize, Arrival),
    ) {
        out.tally().directions_written += 1;
        if let Some((t, hit)) = self.beam_intersect(leaf, &ray, eps, Some(tri)) {
            let point = ray.at(t);
            let dir = self.arrival_direction(ray.dir, hit);
            out.hit(Arrival {
                triangle: hit,
                dir,
                point,
                power,
                patch: self.patch_of(leaf, hit, point),
            });
            return;
        }
        let mut from = leaf;
        let mut ray = ray;
        loop {
            let Some(e) = self.entry(from, &ray) else {
                out.tally().escaped += power;
                return;
            };
            ray = Ray::new(e.point, ray.dir);
            if let Some((t, hit)) = self.beam_intersect(e.leaf, &ray, 0.0, None) {
                let dir = self.arrival_direction(ray.dir, hit);
                self.hand_over(e.leaf, e.slot, hit, dir, ray.at(t), power, out, remote);
                return;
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

    /// An arrival of `power` on triangle `hit` at `point` in `leaf` (storage `slot`), handed to
    /// `remote` and booked as sent to that leaf, as a deposit would be: its books take it when
    /// the solver distributes the arrival there.
    #[allow(clippy::too_many_arguments)]
    fn hand_over(
        &self,
        leaf: usize,
        slot: usize,
        hit: u32,
        dir: u32,
        point: Vec3,
        power: DVec3,
        out: &mut impl Outlet,
        remote: &mut impl FnMut(usize, Arrival),
    ) {
        let tally = out.tally();
        tally.deposit(slot, power, power);
        tally.directions_written -= 1;
        remote(
            leaf,
            Arrival {
                triangle: hit,
                dir,
                point,
                power,
                patch: self.patch_of(leaf, hit, point),
            },
        );
    }
}
