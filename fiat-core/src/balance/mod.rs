//! The balancing kernels of paper Figure 3(a): `BeamIntersect`, `DistribLight` with
//! `PowerCalc`, `PropagateLight` and `FindDestinationSexel`, and the serial `BalanceCell`.
//!
//! Owns the light-transport step inside one cell. Each kernel works on borrowed, read-only scene
//! data ([`Transport`]) and writes only through an [`Outlet`], so a parallel strategy can run
//! the same kernels over a subset of beams or directions and decide itself how writes are
//! synchronised. Must not schedule cells or touch budgets beyond the [`Tally`] it is given.
//!
//! Here: the scene data ([`Transport`], [`Facet`]), `BeamIntersect`, `DistribLight` and the
//! generations of `BalanceCell`; in [`hit_bins`], the merging of one generation's arrivals;
//! in `propagate`, `PropagateLight` and `FindDestinationSexel` (methods of [`Transport`]); in
//! `fan`, `BeamIntersect` of one hit's directions, the cell's triangles seen from the hit; in
//! [`direction_run`], the two phases over the run of a range of directions that direction
//! ownership schedules.

use crate::budget::Tally;
use crate::crossing::FaceCrossings;
use crate::directions::{DirectionSet, Face};
use crate::field::{sexel, FieldLayout};
use crate::geometry::{Aabb, Ray, Triangle};
use crate::hit_paths::{HitPaths, RunRef};
pub use crate::intra::IntraKey;
use crate::octree::Octree;
use crate::paths::BeamPaths;
use crate::reflectance::{lobe_sum, lobe_weights, mirror, power_calc, Reflectance, Scales};
use crate::scene::Scene;
use glam::{DVec3, Vec3};
use std::ops::Range;

pub mod direction_run;
pub(crate) mod fan;
pub mod hit_bins;
mod propagate;
pub use direction_run::{distribute_ready, distribute_runs, run_dirs, DirectionRun};
pub(crate) use fan::Fan;
pub use hit_bins::{Arrival, HitBins};

/// A triangle prepared for the kernels: geometry, unit normal, material and the cosine-lobe sum
/// of each side (`sum_i (d_i . n)+` and `sum_i (d_i . -n)+`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facet {
    /// Geometry.
    pub triangle: Triangle,
    /// Unit normal (the emitting side).
    pub normal: Vec3,
    /// Material index.
    pub material: u32,
    /// Cosine-lobe sums for the `+normal` and `-normal` sides.
    pub diffuse_sum: [f64; 2],
    /// `normal . v0`: the plane, for a cheap rejection before the watertight test.
    pub plane_offset: f32,
    /// The reciprocal lobe factors of each side ([`Reflectance::side_lobe`]).
    pub lobe: [u32; 2],
    /// The kept specular lobe sums of each side ([`Reflectance::side_sums`]).
    pub sums: [u32; 2],
    /// The axis the normal is most nearly along: patches are squares across the other two.
    pub dominant: usize,
    /// The triangle's area projected along `dominant`: how many patches it can fill
    /// ([`Transport::patch_split`]).
    pub projected_area: f32,
    /// The representative of the group of small, nearly parallel facets whose hits merge with
    /// this one's, patch by patch ([`crate::facet_groups`]); `None`: merged on its own.
    pub group: Option<u32>,
}

/// The axis `n` is most nearly along (the first of equals).
fn dominant_axis(n: Vec3) -> usize {
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    }
}

impl Facet {
    /// Prepares every triangle of `scene` for the direction set `dirs`, computing in
    /// `reflectance` the lobe factors its sides need.
    #[must_use]
    pub fn prepare(
        scene: &Scene,
        dirs: &DirectionSet,
        reflectance: &mut Reflectance,
    ) -> Vec<Facet> {
        let one = crate::reflectance::Exponent::new(1.0);
        let facets = scene
            .triangles
            .iter()
            .map(|t| {
                let normal = t.triangle.normal();
                Facet {
                    triangle: t.triangle,
                    normal,
                    material: t.material,
                    diffuse_sum: [
                        lobe_sum(dirs.as_slice(), normal, one),
                        lobe_sum(dirs.as_slice(), -normal, one),
                    ],
                    plane_offset: normal.dot(t.triangle.v[0]),
                    dominant: dominant_axis(normal),
                    projected_area: (t.triangle.area()
                        * f64::from(normal[dominant_axis(normal)].abs()))
                        as f32,
                    lobe: [
                        reflectance.side_lobe(dirs, t.material, normal),
                        reflectance.side_lobe(dirs, t.material, -normal),
                    ],
                    sums: [
                        reflectance.side_sums(t.material, normal),
                        reflectance.side_sums(t.material, -normal),
                    ],
                    group: None,
                }
            })
            .collect();
        reflectance.shrink_to_fit();
        facets
    }
}

/// A point where power arrived on a surface, ready for `DistribLight`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// The point.
    pub point: Vec3,
    /// Normal at the point, flipped to face the light.
    pub m: Vec3,
    /// Mirror direction of the incoming light about `m`.
    pub r: Vec3,
    /// Power that arrived.
    pub power: DVec3,
    /// Factors of `PowerCalc` (normalisation already applied).
    pub scales: Scales,
    /// Triangle hit.
    pub triangle: u32,
    /// The patch the hit stands for, as the axis its square is normal to and its side: the
    /// light it sends into a direction leaves as that square's tube, split over the sexels
    /// its footprint covers ([`Transport::propagate_beam`]). `None`: a point.
    pub footprint: Option<(usize, f32)>,
    /// Whether distributing the hit books its arrival ([`Transport::book_hit`]): false for the
    /// diffuse part of a glossy arrival, whose specular part books it ([`HitBins`]).
    pub books_arrival: bool,
    /// The fixed point of its cell the hit leaves from, as its number among the cell's
    /// sources ([`HitPaths`]): its directions' outcomes are read from their memo. `None`: a
    /// point of its own, traced direction by direction.
    pub source: Option<u32>,
    /// The sum of the specular lobe's weights over the directions whose cosine to `r` is
    /// below the material's floor cut ([`Reflectance::floor_cut`]), where the kept lobe sums
    /// know it: a hit that sends its specular part alone skips those directions, and
    /// [`Transport::book_hit`] books their power as clipped at once. `None`: each direction's
    /// weight is computed (and a weight below [`LOBE_FLOOR`] booked as clipped).
    pub tail: Option<f64>,
}

impl Hit {
    /// Whether the hit sends nothing out (a black surface): distributing it is skipped.
    #[must_use]
    pub fn is_black(&self) -> bool {
        self.scales.diffuse == DVec3::ZERO && self.scales.specular == DVec3::ZERO
    }
}

/// A beam of a cell: its direction, the axis of the face it enters through, and the sexel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BeamAt {
    /// Direction index.
    pub dir: usize,
    /// Axis of the entry face.
    pub axis: usize,
    /// Sexel on that face.
    pub sexel: usize,
}

/// Where a beam that leaves a cell is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Destination {
    /// Beam `index` of the field, in cell `slot`.
    Beam {
        /// Storage slot of the receiving cell.
        slot: usize,
        /// Index of the beam.
        index: usize,
    },
    /// The beam left the root cube.
    Escaped,
}

/// How a walked segment ends ([`Transport::walk_segment`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentEnd {
    /// It reached its end meeting nothing.
    Clear,
    /// A triangle met it first.
    Blocked,
    /// It left the root cube first.
    Escaped,
}

/// Where a ray that leaves a leaf enters the next leaf that holds light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Entry {
    /// The leaf entered.
    pub leaf: usize,
    /// Its storage slot.
    pub slot: usize,
    /// Axis of the face entered by.
    pub axis: usize,
    /// The point of entry, on that face.
    pub point: Vec3,
}

/// Where the kernels send what they compute. Strategies implement it to decide how a write to
/// the shared field is synchronised (directly, under a lock, into a buffer, atomically).
pub trait Outlet {
    /// The worker's counters.
    fn tally(&mut self) -> &mut Tally;
    /// Adds `power` to beam `index` of cell `slot`; must book the write with [`Tally::deposit`].
    fn deposit(&mut self, slot: usize, index: usize, power: DVec3);
    /// Power that met another triangle of the same cell: a hit of the next generation.
    fn hit(&mut self, arrival: Arrival);
    /// Power that left the root cube.
    #[inline]
    fn escape(&mut self, power: DVec3) {
        let t = self.tally();
        t.escaped += power;
        t.directions_written += 1;
    }
}

/// Adds `power` to an f32 beam and returns the change actually stored, in f64.
#[inline]
pub fn add_to_beam(beam: &mut Vec3, power: DVec3) -> DVec3 {
    let old = *beam;
    let new = old + power.as_vec3();
    *beam = new;
    new.as_dvec3() - old.as_dvec3()
}

/// An outlet that writes straight into a run of the field's pending array: the serial solver
/// (the run is the whole array) and any strategy whose thread owns the run it writes.
#[derive(Debug)]
pub struct DirectOutlet<'a> {
    /// The pending beams from index `offset` on.
    pub pending: &'a mut [Vec3],
    /// Field index of `pending[0]`.
    pub offset: usize,
    /// The worker's counters.
    pub tally: &'a mut Tally,
    /// Arrivals of the next generation.
    pub bins: &'a mut HitBins,
    /// The kernels' data (for merging arrivals).
    pub transport: &'a Transport<'a>,
}

impl Outlet for DirectOutlet<'_> {
    #[inline]
    fn tally(&mut self) -> &mut Tally {
        self.tally
    }

    #[inline]
    fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
        let stored = add_to_beam(&mut self.pending[index - self.offset], power);
        self.tally.deposit(slot, power, stored);
    }

    #[inline]
    fn hit(&mut self, arrival: Arrival) {
        self.bins.add(arrival, self.transport);
    }
}

/// The per-hit setup of `DistribLight`: the specular exponent, whether the hit is glossy, the
/// reciprocity factors of its lobe, the self-intersection offset of its cell, its floor and
/// cut. Set up once a hit where a phase's threads take its directions a chunk at a time
/// ([`ReadyHits`]): once a chunk, it took 3.2% of scene 3a's instructions at two threads
/// (callgrind); the fan of a traced hit is built apart ([`Fan::build`]).
#[derive(Clone, Debug)]
struct HitLobe<'a> {
    ns: crate::reflectance::Exponent,
    glossy: bool,
    factors: Option<&'a [f32]>,
    eps: f32,
    /// Directions whose lobe weight is below this are not traced ([`LOBE_FLOOR`] for a
    /// specular part alone, zero where a diffuse part goes to every direction anyway).
    floor: f32,
    /// Directions whose cosine to the mirror direction is below this are skipped, their
    /// weight booked with the hit ([`Transport::skipped_tail`]); `-inf`: none is.
    cut: f32,
}

/// The per-hit setup of `DistribLight` for a generation of hits of one leaf, made once for all
/// the chunks of directions they are distributed into ([`Transport::ready_hits`]).
#[derive(Debug)]
pub struct ReadyHits<'a> {
    leaf: usize,
    sources: Option<&'a crate::hit_paths::CellSources>,
    /// Per hit, its lobe (`None` for a black hit, which sends nothing).
    lobes: Vec<Option<HitLobe<'a>>>,
}

/// Kernel settings that come from `SolveOptions`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KernelConfig {
    /// Sub-rays per beam side: each beam is traced as `beam_rays^2` parallel rays.
    pub beam_rays: usize,
    /// Longest chain of hits inside one cell; longer chains are cut and booked as truncation.
    pub max_intra_bounces: u32,
    /// A merged bin is sent on from its triangle's `surface_samples^2` sub-triangle centroids
    /// inside the cell ([`HitBins::drain_into`]).
    pub surface_samples: usize,
    /// Beams split by area among the sexels they arrive on ([`Transport::propagate_beam`]).
    pub beam_footprints: bool,
    /// Intra-cell light binned by incoming direction on every material, not only on glossy
    /// ones: the first-flight solve ([`crate::Solver::first_flight`]), whose surfaces are all
    /// black, bins so that shading can subtract it from any material's bins.
    pub intra_by_direction: bool,
    /// The first flight of the area emitters or of the directional lights was shot
    /// ([`Transport::cast_sample`], [`Transport::cast_sun`]): the beams hold none of their
    /// direct light, so every way of shading adds it.
    pub shot_emission: bool,
}

/// Everything read-only that balancing needs, borrowed: the shared input of every kernel.
#[derive(Clone, Copy, Debug)]
pub struct Transport<'a> {
    /// The direction set.
    pub dirs: &'a DirectionSet,
    /// The octree.
    pub octree: &'a Octree,
    /// The normalised reflectance.
    pub reflectance: &'a Reflectance,
    /// Prepared triangles.
    pub facets: &'a [Facet],
    /// Beam layout.
    pub layout: &'a FieldLayout,
    /// The sexels of each leaf face that its triangles cross ([`Self::same_side_sexel`]).
    pub crossings: &'a FaceCrossings,
    /// Where every beam goes, traced once ([`Self::trace_beam`]); `None`: trace each time.
    pub paths: Option<&'a BeamPaths>,
    /// The cells' sources, the fixed points their reflected light leaves from, and where each
    /// of their directions goes ([`HitPaths`]). `None`: a patch of beams' hits leaves from
    /// their power-weighted mean, and every hit is traced direction by direction.
    pub hit_paths: Option<&'a HitPaths>,
    /// Kernel settings.
    pub config: KernelConfig,
}

impl Transport<'_> {
    /// How near a leaf's side a triangle of the leaf that a ray meets counts as met on that
    /// side: [`SIDE_TOLERANCE`] of the leaf's side. A triangle that lies on a leaf's side is
    /// listed by the leaves of one side of it or the other, as rounding decides, and a ray
    /// meets it where it leaves the first (by a rounding after) or where it enters the second
    /// (by a rounding before): [`Self::beam_intersect`] counts hits that far beyond the exit,
    /// and a ray that enters a leaf is tested from that far behind its entry
    /// ([`Self::entering`]). Without it light passed a dividing wall on a cell plane.
    #[inline]
    #[must_use]
    pub(crate) fn side_tolerance(&self, leaf: usize) -> f32 {
        SIDE_TOLERANCE * self.octree.leaf(leaf).side()
    }

    /// The `t_min` of [`Self::beam_intersect`] for a ray that enters `leaf` through its side
    /// (a beam from its sexel, a ray walked on from the leaf before): a triangle on that side
    /// is met ([`Self::side_tolerance`]).
    #[inline]
    #[must_use]
    pub(crate) fn entering(&self, leaf: usize) -> f32 {
        -self.side_tolerance(leaf)
    }

    /// `BeamIntersect` (Figure 3a): the nearest triangle of `leaf` hit by `ray` with parameter
    /// in `(t_min, t_exit + tolerance]`, where `t_exit` is where the ray leaves the leaf and
    /// the tolerance 1e-5 of the leaf's side: a triangle that lies on the side the ray leaves
    /// by is met there, whichever way rounding puts it. Skips `exclude`.
    #[inline]
    #[must_use]
    pub fn beam_intersect(
        &self,
        leaf: usize,
        ray: &Ray,
        t_min: f32,
        exclude: Option<u32>,
    ) -> Option<(f32, u32)> {
        let (t_exit, _) = self.octree.leaf(leaf).bounds.exit(ray);
        let t_exit = t_exit + self.side_tolerance(leaf);
        let list = self.octree.leaf_triangles(leaf);
        // The test of one triangle against the ray up to `t_max`, by its position in the list.
        let hit = self.triangle_test(ray, t_min, exclude);
        let test = |pos: u32, t_max: f32| hit(list[pos as usize], t_max);
        let bvh = self.octree.bvh();
        let best = if bvh.has(leaf) {
            bvh.nearest(leaf, ray, t_exit, test)
        } else {
            let mut best: Option<(f32, u32)> = None;
            let mut t_max = t_exit;
            for pos in 0..list.len() as u32 {
                if let Some(t) = test(pos, t_max) {
                    best = Some((t, pos));
                    t_max = t;
                }
            }
            best
        };
        best.map(|(t, pos)| (t, list[pos as usize]))
    }

    /// The nearest triangle of the whole scene that `ray` meets with parameter above `t_min`
    /// (inside the root cube), skipping `exclude`: [`Self::beam_intersect`]'s test over the
    /// scene's hierarchy ([`Octree::scene_bvh`]) instead of leaf by leaf. The leaf is not
    /// known: a caller that needs it locates the hit point.
    #[must_use]
    pub fn scene_intersect(
        &self,
        ray: &Ray,
        t_min: f32,
        exclude: Option<u32>,
    ) -> Option<(f32, u32)> {
        let (t_exit, _) = self.octree.root().exit(ray);
        let hit = self.triangle_test(ray, t_min, exclude);
        let bvh = self.octree.scene_bvh();
        if bvh.has(0) {
            return bvh.nearest(0, ray, t_exit, hit);
        }
        let mut best: Option<(f32, u32)> = None;
        let mut t_max = t_exit;
        for tri in 0..self.facets.len() as u32 {
            if let Some(t) = hit(tri, t_max) {
                best = Some((t, tri));
                t_max = t;
            }
        }
        best
    }

    /// The leaf in which a ray travelling along `dir` meets triangle `tri` at `point`, which
    /// must list the triangle: the one a `step` behind the point where that does (rounding put
    /// the point past a leaf's side the triangle lies on, and the light met there stays on
    /// the ray's side), else the one that holds the point, else the one a `step` ahead (a
    /// triangle on a leaf's side that only the leaf beyond it lists, the point rounded to this
    /// side). `None` where none of them lists it.
    #[must_use]
    pub(crate) fn leaf_meeting(
        &self,
        point: Vec3,
        dir: Vec3,
        tri: u32,
        step: f32,
    ) -> Option<usize> {
        [
            (point - dir * step, -dir),
            (point, -dir),
            (point, dir),
            (point + dir * step, dir),
        ]
        .into_iter()
        .map(|(p, side)| self.octree.locate(p, side))
        .find(|&l| self.octree.leaf_holds(l, tri))
    }

    /// Where `ray` meets triangle `tri`, which `BeamIntersect` found it meets first: the same
    /// watertight test on the same ray gives the same parameter, for a path recorded without it.
    #[inline]
    #[must_use]
    pub(crate) fn hit_t(&self, ray: &Ray, tri: u32) -> f32 {
        self.facets[tri as usize]
            .triangle
            .intersect(ray, f32::NEG_INFINITY, f32::INFINITY)
            .unwrap_or(0.0)
    }

    /// The test of triangle `tri` against `ray` with parameter in `(t_min, t_max]`, skipping
    /// `exclude`: a plane pre-test, then the watertight test.
    #[inline(always)]
    fn triangle_test<'r>(
        &'r self,
        ray: &'r Ray,
        t_min: f32,
        exclude: Option<u32>,
    ) -> impl Fn(u32, f32) -> Option<f32> + 'r {
        move |tri: u32, t_max: f32| {
            if Some(tri) == exclude {
                return None;
            }
            let f = &self.facets[tri as usize];
            // Plane pre-test: skip triangles whose plane the ray crosses clearly outside the
            // interval (the slack covers the difference from the watertight test's t).
            let denom = f.normal.dot(ray.dir);
            let t_plane = (f.plane_offset - f.normal.dot(ray.origin)) / denom;
            let slack = 1e-4 * t_max + 1e-6;
            if !(t_plane > t_min - slack && t_plane <= t_max + slack) {
                return None;
            }
            f.triangle.intersect(ray, t_min, t_max)
        }
    }

    /// [`Self::beam_intersect`] of `ray` (from the point `fan` was built for, in the hemisphere
    /// it was built for) with parameter above `t_min`, excluding `exclude`: read from the fan,
    /// or tested triangle by triangle where there is none.
    #[inline]
    pub(crate) fn fan_intersect(
        &self,
        leaf: usize,
        fan: Option<&Fan>,
        ray: &Ray,
        t_min: f32,
        exclude: u32,
    ) -> Option<(f32, u32)> {
        match fan {
            Some(fan) if fan.is_empty() => None,
            Some(fan) => {
                let (t_exit, _) = self.octree.leaf(leaf).bounds.exit(ray);
                fan.nearest(ray.dir, t_min, t_exit + self.side_tolerance(leaf))
            }
            None => self.beam_intersect(leaf, ray, t_min, Some(exclude)),
        }
    }

    /// A hit of `power` travelling along `travel` at `point` on triangle `tri`, with the
    /// `PowerCalc` factors for the current normalisation.
    #[must_use]
    pub fn make_hit(&self, tri: u32, point: Vec3, travel: Vec3, power: DVec3) -> Hit {
        self.hit_at(tri, point, travel, None, power, true)
    }

    /// [`Self::make_hit`] of light that travelled along direction `dir` of the set, its lobe
    /// sum read from the kept ones ([`Reflectance::side_sums`]); without `specular`, the hit
    /// sends its diffuse light alone (its specular factor zero, no lobe sum needed).
    #[must_use]
    pub(crate) fn make_hit_part(
        &self,
        tri: u32,
        point: Vec3,
        dir: usize,
        power: DVec3,
        specular: bool,
    ) -> Hit {
        self.hit_at(tri, point, self.dirs.get(dir), Some(dir), power, specular)
    }

    /// The body of [`Self::make_hit`] and [`Self::make_hit_part`]; `dir`: the direction of the
    /// set that `travel` is, where the kept lobe sums may be read.
    fn hit_at(
        &self,
        tri: u32,
        point: Vec3,
        travel: Vec3,
        dir: Option<usize>,
        power: DVec3,
        specular: bool,
    ) -> Hit {
        let f = &self.facets[tri as usize];
        let back = travel.dot(f.normal) > 0.0;
        let m = if back { -f.normal } else { f.normal };
        let r = mirror(travel, m);
        let diffuse_sum = f.diffuse_sum[back as usize];
        let mut tail = None;
        let scales = if specular {
            let dirs = self.dirs.as_slice();
            let exact_sum = || match dir {
                Some(d) => {
                    let (sum, t) = self.reflectance.specular_sum(
                        dirs,
                        f.material,
                        f.sums[back as usize],
                        d,
                        r,
                    );
                    tail = t;
                    sum
                }
                None => lobe_sum(dirs, r, self.reflectance.surface(f.material).ns),
            };
            self.reflectance.scales_with(
                dirs,
                f.material,
                power,
                m,
                r,
                diffuse_sum,
                self.reflectance.lobe_factors(f.lobe[back as usize]),
                exact_sum,
            )
        } else {
            Scales {
                diffuse: self
                    .reflectance
                    .diffuse_scale(f.material, power, diffuse_sum),
                specular: DVec3::ZERO,
            }
        };
        Hit {
            point,
            m,
            r,
            power,
            scales,
            triangle: tri,
            footprint: None,
            books_arrival: true,
            source: None,
            tail,
        }
    }

    /// A point of an emitter, sending `power` over its front hemisphere with cosine weights,
    /// exactly normalised (docs/design.md section 3). Distributed with [`Self::distrib_light`].
    #[must_use]
    pub fn emission(&self, tri: u32, point: Vec3, power: DVec3) -> Hit {
        let f = &self.facets[tri as usize];
        let scales = Scales {
            diffuse: power / f.diffuse_sum[0],
            specular: DVec3::ZERO,
        };
        Hit {
            point,
            m: f.normal,
            r: f.normal,
            power,
            scales,
            triangle: tri,
            footprint: None,
            books_arrival: true,
            source: None,
            tail: None,
        }
    }

    /// Books the arrival of `hit` before it is distributed: its incident power and what the
    /// Exact model would send out (for the normalisation loss). Called once per hit.
    #[inline]
    pub fn book_hit(&self, hit: &Hit, tally: &mut Tally) {
        tally.hits += 1;
        if let Some(t) = self.skipped_tail(hit) {
            tally.clipped += hit.scales.specular * t;
        }
        if !hit.books_arrival {
            return;
        }
        let s = self
            .reflectance
            .surface(self.facets[hit.triangle as usize].material);
        tally.incident += hit.power;
        tally.expected += hit.power * (s.kd + s.ks);
    }

    /// `DistribLight` (Figure 3a) over directions `dirs`: `PowerCalc` for each, then the power
    /// goes to another triangle of the same cell (an [`Arrival`]), or to the destination sexel.
    pub fn distrib_light(&self, leaf: usize, hit: &Hit, dirs: Range<usize>, out: &mut impl Outlet) {
        if hit.is_black() {
            return;
        }
        let run = hit
            .source
            .zip(self.hit_paths)
            .and_then(|(source, paths)| paths.run(self, leaf, source));
        let lobe = self.hit_lobe(leaf, hit);
        match run {
            Some(mut run) => {
                for i in dirs {
                    self.distrib_direction(leaf, hit, &lobe, i, Some(&mut run), None, out);
                }
            }
            _ => {
                let fan = Fan::build(self, leaf, hit.point, hit.m, hit.triangle);
                for i in dirs {
                    self.distrib_direction(leaf, hit, &lobe, i, None, fan.as_ref(), out);
                }
            }
        }
    }

    /// What distributing `hits` of `leaf` needs beyond the hits (each one's lobe, the cell's
    /// sources), looked up once for all the ranges of directions they go to: for a phase whose
    /// threads take the directions a chunk at a time ([`Self::distrib_ready_parts`]).
    #[must_use]
    pub fn ready_hits(&self, leaf: usize, hits: &[Hit]) -> ReadyHits<'_> {
        ReadyHits {
            leaf,
            sources: self.sources_for(leaf, hits),
            lobes: hits
                .iter()
                .map(|h| (!h.is_black()).then(|| self.hit_lobe(leaf, h)))
                .collect(),
        }
    }

    /// The sources of `leaf` where some of `hits` leaves from one (found now if they were
    /// not); `None` otherwise, so that hits with no source never make a cell find them.
    fn sources_for(&self, leaf: usize, hits: &[Hit]) -> Option<&crate::hit_paths::CellSources> {
        let paths = self.hit_paths?;
        hits.iter()
            .any(|h| h.source.is_some())
            .then(|| paths.cell(self, leaf))
            .flatten()
    }

    /// [`Self::distrib_light`] of hit `i` of the hits `ready` was made for
    /// ([`Self::ready_hits`]) over several ranges of directions, each into its own outlet: the
    /// same light, write for write, as calling it on each (range, outlet) in turn, with the
    /// hit's setup done once instead of once a range.
    pub fn distrib_ready_parts<O: Outlet>(
        &self,
        ready: &ReadyHits<'_>,
        i: usize,
        hit: &Hit,
        parts: &mut [(Range<usize>, O)],
    ) {
        if let Some(lobe) = &ready.lobes[i] {
            self.distrib_ready(ready.leaf, hit, lobe, ready.sources, parts);
        }
    }

    /// The body of [`Self::distrib_ready_parts`], the hit's lobe and its cell's sources given.
    fn distrib_ready<O: Outlet>(
        &self,
        leaf: usize,
        hit: &Hit,
        lobe: &HitLobe<'_>,
        sources: Option<&crate::hit_paths::CellSources>,
        parts: &mut [(Range<usize>, O)],
    ) {
        let mut run = match (hit.source, self.hit_paths, sources) {
            (Some(source), Some(paths), Some(cell)) => paths.run_in(cell, self, leaf, source),
            _ => None,
        };
        // The fan only where no run says where the directions go; built in place, so that a
        // hit with a run (most, and one per chunk claimed) copies no fan's 1.8 kB.
        let fan = match run {
            None => Fan::build(self, leaf, hit.point, hit.m, hit.triangle),
            Some(_) => None,
        };
        for (dirs, out) in parts {
            for i in dirs.clone() {
                self.distrib_direction(leaf, hit, lobe, i, run.as_mut(), fan.as_ref(), out);
            }
        }
    }

    /// The weight of the lobe's far tail that distributing `hit` skips ([`Hit::tail`]): where
    /// the hit sends its specular part alone, the kept sums know the tail, and no reciprocal
    /// factors weigh the directions. `None`: every direction is weighed.
    #[inline]
    fn skipped_tail(&self, hit: &Hit) -> Option<f64> {
        let f = &self.facets[hit.triangle as usize];
        let back = hit.m.dot(f.normal) < 0.0;
        hit.tail.filter(|_| {
            hit.scales.diffuse == DVec3::ZERO
                && hit.scales.specular != DVec3::ZERO
                && f.lobe[back as usize] == crate::reflectance::NO_LOBE
        })
    }

    /// What [`Self::distrib_direction`] needs of a hit beyond the hit itself and its fan.
    #[inline]
    fn hit_lobe(&self, leaf: usize, hit: &Hit) -> HitLobe<'_> {
        let f = &self.facets[hit.triangle as usize];
        let back = hit.m.dot(f.normal) < 0.0;
        HitLobe {
            ns: self.reflectance.surface(f.material).ns,
            glossy: hit.scales.specular != DVec3::ZERO,
            floor: if hit.scales.diffuse == DVec3::ZERO {
                LOBE_FLOOR
            } else {
                0.0
            },
            factors: self.reflectance.lobe_factors(f.lobe[back as usize]),
            cut: match self.skipped_tail(hit) {
                Some(_) => self.reflectance.floor_cut(f.material),
                None => f32::NEG_INFINITY,
            },
            eps: 1e-5 * self.octree.leaf(leaf).side(),
        }
    }

    /// The body of `DistribLight` for direction `i`: `PowerCalc`, then the power goes to
    /// another triangle of the cell or to the destination sexel: where `run` (the hit's
    /// source's) says, or traced (with `fan`, the cell's triangles as seen from the hit).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn distrib_direction(
        &self,
        leaf: usize,
        hit: &Hit,
        lobe: &HitLobe<'_>,
        i: usize,
        run: Option<&mut RunRef<'_>>,
        fan: Option<&Fan>,
        out: &mut impl Outlet,
    ) {
        let w = self.dirs.as_slice()[i];
        let (wd, ws) = if lobe.glossy {
            if w.dot(hit.r) < lobe.cut {
                // The lobe's far tail, booked with the hit (Transport::book_hit).
                return;
            }
            let (wd, ws) = lobe_weights(w, hit.m, hit.r, lobe.ns);
            if ws < lobe.floor {
                // A specular part's direction in the lobe's far tail: not traced, its power
                // booked with the lobe below the horizon.
                let ws = match lobe.factors {
                    Some(t) => ws * wd * t[i],
                    None => ws,
                };
                if ws > 0.0 {
                    out.tally().clipped += hit.scales.specular * ws as f64;
                }
                return;
            }
            match lobe.factors {
                Some(t) => (wd, ws * wd * t[i]),
                None => (wd, ws),
            }
        } else {
            (w.dot(hit.m).max(0.0), 0.0)
        };
        if wd <= 0.0 {
            // Below the horizon: the part of the specular lobe there is absorbed.
            if ws > 0.0 {
                out.tally().clipped += hit.scales.specular * ws as f64;
            }
            return;
        }
        let p = power_calc(&hit.scales, wd, ws);
        out.tally().reflected += p;
        if let Some(run) = run {
            run.send(self, hit, i, p, out);
            return;
        }
        self.trace_direction(leaf, hit, fan, lobe.eps, i, p, out);
    }

    /// `BeamIntersect` and `PropagateLight` of direction `i` of `hit` (of `leaf`, in the
    /// hit's hemisphere), carrying `power`: the first triangle of the cell it meets beyond
    /// `eps` (read from `fan`, the cell's triangles as seen from the hit, or tested one by one
    /// where there is none) gets an [`Arrival`]; a miss propagates, as the hit's footprint
    /// where it has one. The one kernel of a direction, for the balance and for the
    /// recording of [`HitPaths`].
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn trace_direction(
        &self,
        leaf: usize,
        hit: &Hit,
        fan: Option<&Fan>,
        eps: f32,
        i: usize,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        let ray = Ray::new(hit.point, self.dirs.as_slice()[i]);
        match self.fan_intersect(leaf, fan, &ray, eps, hit.triangle) {
            Some((t, tri)) => {
                out.tally().directions_written += 1;
                let point = ray.at(t);
                out.hit(Arrival {
                    triangle: tri,
                    dir: i as u32,
                    point,
                    power,
                    patch: self.intra_patch(leaf, tri, point),
                });
            }
            None => match hit.footprint {
                Some((axis, width)) => self.propagate_beam(leaf, &ray, i, power, axis, width, out),
                None => self.propagate_light(leaf, &ray, i, power, out),
            },
        }
    }

    /// The `beam_rays^2` parallel sub-rays a beam is traced as (`BeamIntersect`), each with
    /// the width of its square cross-section: the same rays for the balancer and for anything
    /// that replays the balanced beams (the surface light of shading).
    #[inline]
    pub fn beam_rays(&self, leaf: usize, beam: BeamAt) -> impl Iterator<Item = (Ray, f32)> + '_ {
        let k = self.config.beam_rays.max(1);
        (0..k * k).map(move |sub| self.beam_ray(leaf, beam, sub))
    }

    /// Sub-ray `sub` of [`Self::beam_rays`] (row-major over the `beam_rays x beam_rays` grid
    /// across the sexel) and its width.
    #[inline]
    #[must_use]
    pub fn beam_ray(&self, leaf: usize, beam: BeamAt, sub: usize) -> (Ray, f32) {
        let k = self.config.beam_rays.max(1);
        let w = self.dirs.get(beam.dir);
        let l = self.octree.leaf(leaf);
        let face = Face::entered_by(w, beam.axis);
        let n = self.layout.sexels();
        let fu = ((sub / k) as f32 + 0.5) / k as f32;
        let fv = ((sub % k) as f32 + 0.5) / k as f32;
        let mut origin = sexel::point(l, face, n, beam.sexel, fu, fv);
        if k > 1 {
            origin = self.sub_ray_origin(leaf, face, beam.sexel, origin);
        }
        (Ray::new(origin, w), l.side() / (n * k) as f32)
    }

    /// Where a sub-ray of sexel `s` of `leaf`'s `face` that would start at `origin` starts: a
    /// sexel's light lies on its centre's side of the triangles that cut the face
    /// ([`Self::stored_beam`]), so a sub-ray across such a cut starts at the centre instead.
    /// (From beyond a room's wall, 1 cm inside the root's cells, 4 x 4 sub-rays let 11% of
    /// scene 2's light escape the closed room.) Kept out of [`Self::beam_ray`], whose central
    /// ray is the hot path.
    #[cold]
    #[inline(never)]
    fn sub_ray_origin(&self, leaf: usize, face: Face, s: usize, origin: Vec3) -> Vec3 {
        if self.crossings.uncut(leaf, face) {
            return origin;
        }
        let l = self.octree.leaf(leaf);
        let centre = sexel::point(l, face, self.layout.sexels(), s, 0.5, 0.5);
        if self.crossings.separated(leaf, face, centre, origin) {
            centre
        } else {
            origin
        }
    }

    /// Traces one beam of power `power`, direction `d`, entering `leaf` through the face normal
    /// to `axis` at sexel `s`: `beam_rays^2` sub-rays, each hits a triangle (an [`Arrival`] on
    /// the patch it meets, distributed with the balance's first generation) or propagates.
    /// Reads where the beam goes from the solve's [`BeamPaths`] when the transport has them
    /// (the same light to f32 rounding of the shares), and traces it otherwise.
    #[inline]
    pub fn trace_beam(&self, leaf: usize, beam: BeamAt, power: DVec3, out: &mut impl Outlet) {
        match self.paths {
            Some(paths) => paths.replay(self, leaf, beam, power, out),
            None => self.trace_beam_rays(
                leaf,
                beam,
                power,
                out,
                |_| None,
                |out, _, ray, t, tri, share| {
                    out.hit(self.beam_arrival(leaf, beam, ray, t, tri, share));
                },
            ),
        }
    }

    /// Each triangle the sub-rays of `beam` meet (`BeamIntersect`), to `f`: the sub-ray, its
    /// width, the ray parameter and the triangle; read from the beam paths when the transport
    /// has them (the same hits), traced otherwise.
    #[inline]
    pub fn beam_hits(&self, leaf: usize, beam: BeamAt, mut f: impl FnMut(&Ray, f32, f32, u32)) {
        match self.paths {
            Some(paths) => paths.hits(self, leaf, beam, f),
            None => {
                for (ray, width) in self.beam_rays(leaf, beam) {
                    let entering = self.entering(leaf);
                    if let Some((t, tri)) = self.beam_intersect(leaf, &ray, entering, None) {
                        f(&ray, width, t, tri);
                    }
                }
            }
        }
    }

    /// The patch code of intra-cell light of `leaf` arriving on triangle `tri` at `point`
    /// ([`Arrival::INTRA`], a square of a grouped facet's grid, or, on a triangle that other
    /// triangles of the leaf divide, the side of them the point lies on): a function of the
    /// three, so that a kept hit ([`crate::hit_paths`]) need not store it.
    #[inline]
    #[must_use]
    pub fn intra_patch(&self, leaf: usize, tri: u32, point: Vec3) -> u32 {
        let cuts = self.octree.cuts();
        if self.facets[tri as usize].group.is_some() {
            Arrival::GROUPED_INTRA | self.square_of(leaf, tri, point, GROUP_SQUARES)
        } else if cuts.count(leaf, tri) > 0 {
            Arrival::DIVIDED_INTRA | cuts.side(leaf, tri, point)
        } else {
            Arrival::INTRA
        }
    }

    /// The arrival of a beam's sub-ray `ray` on triangle `tri` at parameter `t`.
    #[inline]
    pub(crate) fn beam_arrival(
        &self,
        leaf: usize,
        beam: BeamAt,
        ray: &Ray,
        t: f32,
        tri: u32,
        share: DVec3,
    ) -> Arrival {
        let point = ray.at(t);
        Arrival {
            triangle: tri,
            dir: beam.dir as u32,
            point,
            power: share,
            patch: self.patch_of(leaf, tri, point),
        }
    }

    /// The tracing of [`Self::trace_beam`]: each sub-ray that meets a triangle of the leaf
    /// goes to `hit` (with the sub-ray's number, the ray, its parameter, the triangle and the
    /// sub-ray's share of `power`); the others propagate into `out`. Where `known` gives a
    /// sub-ray's outcome (`Some(None)`: it meets nothing; `Some(Some(triangle))`: that triangle
    /// first, as `BeamIntersect` found it before), it is not tested again.
    #[inline]
    pub(crate) fn trace_beam_rays<O: Outlet>(
        &self,
        leaf: usize,
        beam: BeamAt,
        power: DVec3,
        out: &mut O,
        known: impl Fn(usize) -> Option<Option<u32>>,
        mut hit: impl FnMut(&mut O, usize, &Ray, f32, u32, DVec3),
    ) {
        let k = self.config.beam_rays.max(1);
        let share = power / (k * k) as f64;
        for sub in 0..k * k {
            let (ray, width) = self.beam_ray(leaf, beam, sub);
            out.tally().beams += 1;
            let met = match known(sub) {
                Some(None) => None,
                // The same test on the same ray gives the same parameter.
                Some(Some(tri)) => Some((self.hit_t(&ray, tri), tri)),
                None => self.beam_intersect(leaf, &ray, self.entering(leaf), None),
            };
            match met {
                Some((t, tri)) => hit(out, sub, &ray, t, tri, share),
                None => self.propagate_beam(leaf, &ray, beam.dir, share, beam.axis, width, out),
            }
        }
    }

    /// The patch of triangle `tri` in `leaf` that holds `p`: the square of a grid across the
    /// triangle's dominant axis ([`Facet::dominant`]), [`Self::patch_split`] squares to a
    /// sexel's side, numbered `i + n j`, and, from bit 20 up, one more than the side of the
    /// other triangles of the leaf that meet this one there (its [`IntraKey::piece`]; 0 where
    /// none divides it): a wall standing on a floor divides the floor's patches under it, and
    /// the light of each side leaves from that side. Not on a grouped facet, whose group's
    /// hits merge.
    #[inline]
    #[must_use]
    pub fn patch_of(&self, leaf: usize, tri: u32, p: Vec3) -> u32 {
        let square = self.square_of(
            leaf,
            tri,
            p,
            self.layout.sexels() * self.patch_split(leaf, tri),
        );
        // A grouped facet's hits merge over its group ([`Facet::group`]): no side.
        if self.facets[tri as usize].group.is_some() {
            return square;
        }
        let piece = self.octree.cuts().piece(leaf, tri, p);
        square | (u32::from(piece.wrapping_add(1))) << PATCH_BITS
    }

    /// The square of an `n x n` grid across triangle `tri`'s dominant axis in `leaf` that
    /// holds `p`, numbered `i + n j` ([`Self::patch_of`]).
    #[inline]
    #[must_use]
    pub fn square_of(&self, leaf: usize, tri: u32, p: Vec3, n: usize) -> u32 {
        let a = self.facets[tri as usize].dominant;
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        let l = self.octree.leaf(leaf);
        let step = l.side() / n as f32;
        let cell = |x: usize| (((p[x] - l.bounds.min[x]) / step) as usize).min(n - 1);
        (cell(u) + n * cell(v)) as u32
    }

    /// Patches to a sexel's side for triangle `tri` in `leaf`: one where the triangle can fill
    /// [`LARGE_TRIANGLE`] sexels of the leaf's grid, [`PATCH_SPLIT`] where it is smaller.
    #[inline]
    #[must_use]
    pub fn patch_split(&self, leaf: usize, tri: u32) -> usize {
        let step = self.octree.leaf(leaf).side() / self.layout.sexels() as f32;
        if self.facets[tri as usize].projected_area >= LARGE_TRIANGLE * step * step {
            1
        } else {
            PATCH_SPLIT
        }
    }

    /// The box of `patch` of triangle `tri` in `leaf` (the leaf's bounds, narrowed to the
    /// square across the dominant axis), that axis, and the square's side.
    #[must_use]
    pub fn patch_box(&self, leaf: usize, tri: u32, patch: u32) -> (Aabb, usize, f32) {
        let a = self.facets[tri as usize].dominant;
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        let l = self.octree.leaf(leaf);
        let n = self.layout.sexels() * self.patch_split(leaf, tri);
        let step = l.side() / n as f32;
        let square = (patch & PATCH_SQUARE) as usize;
        let (i, j) = (square % n, square / n);
        let mut b = l.bounds;
        b.min[u] = l.bounds.min[u] + i as f32 * step;
        b.max[u] = if i + 1 == n {
            l.bounds.max[u]
        } else {
            b.min[u] + step
        };
        b.min[v] = l.bounds.min[v] + j as f32 * step;
        b.max[v] = if j + 1 == n {
            l.bounds.max[v]
        } else {
            b.min[v] + step
        };
        (b, a, step)
    }

    /// `DistribLight` of every hit of `hits` (in `leaf`) into every direction, serially:
    /// misses go to `pending`, arrivals on the cell's other triangles into `bins`. Books
    /// nothing about the hits' arrival (see [`Self::book_hit`]).
    pub fn distribute(
        &self,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        let mut out = DirectOutlet {
            pending,
            offset: 0,
            tally,
            bins,
            transport: self,
        };
        for h in hits {
            self.distrib_light(leaf, h, 0..self.dirs.len(), &mut out);
        }
    }

    /// Intra-cell inter-reflection: distributes the merged arrivals in `bins`, generation by
    /// generation, until none is left. What remains after `max_intra_bounces` generations, or
    /// once a generation carries less than [`INTRA_CUTOFF`] of the power that started the chain
    /// (`source`), is booked as truncation. `scratch` is reused storage.
    pub fn inter_reflect(
        &self,
        leaf: usize,
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
        scratch: &mut Scratch,
        source: DVec3,
    ) {
        self.generations(
            leaf,
            tally,
            bins,
            &mut scratch.hits,
            source,
            |hits, tally, bins| {
                for h in hits {
                    self.book_hit(h, tally);
                }
                self.distribute(leaf, hits, pending, tally, bins);
            },
        );
    }

    /// The generation loop of intra-cell inter-reflection, shared by every strategy: each
    /// generation's bins are recorded, turned into hits and handed to `distribute`, which must
    /// book them ([`Self::book_hit`]) and send their power, merging new arrivals into `bins`.
    /// Stops at `max_intra_bounces` generations or below [`INTRA_CUTOFF`] of `source`, booking
    /// the rest as truncation. `hits` is reused storage.
    pub fn generations(
        &self,
        leaf: usize,
        tally: &mut Tally,
        bins: &mut HitBins,
        hits: &mut Vec<Hit>,
        source: DVec3,
        mut distribute: impl FnMut(&[Hit], &mut Tally, &mut HitBins),
    ) {
        self.generations_with(tally, bins, hits, source, |bins, hits, tally| {
            bins.drain_into(self, leaf, hits);
            distribute(hits, tally, bins);
        });
    }

    /// [`Self::generations`] with the turning of bins into hits left to `generation` too: it
    /// gets a generation's (recorded) bins and must empty them into `hits` as
    /// [`HitBins::drain_into`] does (a strategy may make the hits on several threads, with
    /// [`HitBins::make_hits`]), then distribute the hits as `generations`' `distribute` does.
    pub fn generations_with(
        &self,
        tally: &mut Tally,
        bins: &mut HitBins,
        hits: &mut Vec<Hit>,
        source: DVec3,
        mut generation: impl FnMut(&mut HitBins, &mut Vec<Hit>, &mut Tally),
    ) {
        let mut count = 0;
        let floor = INTRA_CUTOFF * source.element_sum();
        while !bins.is_empty() {
            // The beams' own hits are no bounce inside the cell, and always distributed.
            if !bins.is_primary() {
                count += 1;
                if count > self.config.max_intra_bounces || bins.power().element_sum() < floor {
                    tally.truncated += bins.power();
                    bins.clear();
                    return;
                }
            }
            bins.record(tally);
            hits.clear();
            generation(bins, hits, tally);
            hits.clear();
        }
    }

    /// `BalanceCell` (Figure 3a), serially: every beam with pending power in `leaf` is moved to
    /// `gathered`, intersected, and its hits distributed or its miss propagated; then the light
    /// that met other triangles of the cell is inter-reflected. Returns with the cell's pending
    /// power zero; `tally` holds what happened.
    pub fn balance_cell(
        &self,
        leaf: usize,
        pending: &mut [Vec3],
        gathered: &mut [Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    ) {
        let Some(slot) = self.layout.slot(leaf) else {
            return;
        };
        let nn = self.layout.sexels() * self.layout.sexels();
        let mut bins = std::mem::take(&mut scratch.bins);
        for d in 0..self.dirs.len() {
            let run = self.layout.cell_direction(slot, d);
            for (k, idx) in run.clone().enumerate() {
                let p = pending[idx];
                if p == Vec3::ZERO {
                    continue;
                }
                pending[idx] = Vec3::ZERO;
                gathered[idx] += p;
                let power = p.as_dvec3();
                tally.processed += power;
                let (axis, s) = (k / nn, k % nn);
                let mut out = DirectOutlet {
                    pending,
                    offset: 0,
                    tally,
                    bins: &mut bins,
                    transport: self,
                };
                self.trace_beam(
                    leaf,
                    BeamAt {
                        dir: d,
                        axis,
                        sexel: s,
                    },
                    power,
                    &mut out,
                );
            }
        }
        let source = tally.processed;
        self.inter_reflect(leaf, pending, tally, &mut bins, scratch, source);
        scratch.bins = bins;
    }
}

/// Patches to a sexel's side of a small triangle ([`Transport::patch_split`]). With one
/// everywhere, scene 3a's ceiling read 0.4 points darker than with the paper's distribution of
/// every hit under the surface gather; with two, 0.1 (docs/speed.md). Under the final gather
/// one reads as two on every built-in scene and halves scene 2's balancing, but made scene 1
/// (a curved surface of small triangles, shiny) 1.5 times slower: a triangle that fills one
/// patch either way merges nothing more, and the wider tube spreads its light over more sexels.
pub const PATCH_SPLIT: usize = 2;

/// The projected area, in sexels of a leaf's face, from which a triangle's patches are whole
/// sexels ([`Transport::patch_split`]): a wall that spans many sexels merges four times as many
/// hits a patch, a small triangle keeps [`PATCH_SPLIT`].
pub const LARGE_TRIANGLE: f32 = 4.0;

/// Squares to a leaf's side in which the intra-cell light of a group of facets is merged
/// ([`HitBins`], [`crate::facet_groups`]). A sexel's size made the 1k-triangle room's bins of
/// intra-cell light 2.3 times as many as one per triangle (its triangles span two sexels);
/// half the leaf's side keeps them fewer at every size of triangle.
pub const GROUP_SQUARES: usize = 2;

pub use crate::reflectance::LOBE_FLOOR;

/// The bits of a patch code ([`Transport::patch_of`]) that number its square: a leaf's face
/// has at most 256 x 2 squares to a side, 2^18 in all.
pub(crate) const PATCH_BITS: u32 = 20;

/// The mask of a patch code's square ([`PATCH_BITS`]).
pub(crate) const PATCH_SQUARE: u32 = (1 << PATCH_BITS) - 1;

/// How near a leaf's side, as a fraction of the leaf's side, a ray's hit on a triangle of the
/// leaf counts as on that side ([`Transport::side_tolerance`]): the tolerance shadow rays
/// already walked with, a hundred times an f32 rounding of a unit coordinate.
pub(crate) const SIDE_TOLERANCE: f32 = 1e-5;

/// Intra-cell inter-reflection stops when a generation carries less than this fraction of the
/// power that entered the cell (the rest is booked as truncation loss, and reported).
pub const INTRA_CUTOFF: f64 = 1e-7;

/// Reusable storage of the serial kernels, so that balancing allocates nothing per beam or hit.
#[derive(Debug, Default)]
pub struct Scratch {
    /// Hits waiting to be distributed.
    pub hits: Vec<Hit>,
    /// Arrivals of the next generation.
    pub bins: HitBins,
}

#[cfg(test)]
mod tests {
    use super::{Hit, HitBins, LOBE_FLOOR};
    use crate::budget::Tally;
    use crate::{scenes, SolveOptions, Solver};

    /// The hits made from kept lobe sums (filled on first use, read afterwards) carry the
    /// factors of hits whose sums are computed each time, bit for bit.
    #[test]
    fn hits_with_kept_lobe_sums_send_what_computed_sums_send() {
        let options = SolveOptions {
            directions: 48,
            sexels: 2,
            max_depth: 2,
            ..SolveOptions::default()
        };
        let solver = Solver::new(&scenes::cornell_glossy(), options).unwrap();
        let tr = solver.transport();
        let mut glossy = 0;
        for _pass in 0..2 {
            for (tri, f) in tr.facets.iter().enumerate() {
                let p = (f.triangle.v[0] + f.triangle.v[1] + f.triangle.v[2]) / 3.0;
                for d in 0..tr.dirs.len() {
                    let kept = tr.make_hit_part(tri as u32, p, d, glossy_power(), true);
                    let computed = tr.make_hit(tri as u32, p, tr.dirs.get(d), glossy_power());
                    // Only the kept sums know the far tail.
                    assert_eq!(computed.tail, None);
                    assert_eq!(
                        Hit { tail: None, ..kept },
                        computed,
                        "triangle {tri}, direction {d}"
                    );
                    let s = tr.reflectance.surface(f.material);
                    if !s.is_glossy() {
                        assert_eq!(kept.tail, None);
                        continue;
                    }
                    glossy += 1;
                    // The tail: every direction the floor itself rules out, summed in the
                    // set's order (not through the cut), to the bit.
                    let tail: f64 = tr
                        .dirs
                        .as_slice()
                        .iter()
                        .map(|w| s.ns.lobe(w.dot(kept.r)))
                        .filter(|&l| l < LOBE_FLOOR)
                        .map(f64::from)
                        .sum();
                    assert_eq!(
                        kept.tail.map(f64::to_bits),
                        Some(tail.to_bits()),
                        "triangle {tri}, direction {d}"
                    );
                }
            }
        }
        assert!(glossy > 100, "{glossy} glossy hits");
        assert!(solver.reflectance().sums_bytes() > 0);
    }

    /// A specular part that skips its lobe's far tail sends the light of one that weighs
    /// every direction, write for write, and books the tail's power as clipped with the hit.
    #[test]
    fn a_specular_part_skips_its_far_tail_and_books_it_once() {
        let options = SolveOptions {
            directions: 192,
            sexels: 2,
            max_depth: 2,
            ..SolveOptions::default()
        };
        let solver = Solver::new(&scenes::cornell_glossy(), options).unwrap();
        let tr = solver.transport();
        let send = |leaf: usize, h: &Hit| {
            let mut pending = vec![glam::Vec3::ZERO; tr.layout.len()];
            let mut tally = Tally::new(tr.layout.cells());
            let mut bins = HitBins::default();
            tr.book_hit(h, &mut tally);
            tr.distribute(
                leaf,
                std::slice::from_ref(h),
                &mut pending,
                &mut tally,
                &mut bins,
            );
            (pending, tally, bins.power())
        };
        let (mut checked, mut skipped) = (0, 0.0);
        for (tri, f) in tr.facets.iter().enumerate() {
            if !tr.reflectance.surface(f.material).is_glossy() {
                continue;
            }
            let p = (f.triangle.v[0] + f.triangle.v[1] + f.triangle.v[2]) / 3.0;
            let leaf = tr.octree.locate(p, f.normal);
            for d in (0..tr.dirs.len()).step_by(7) {
                let mut hit = tr.make_hit_part(tri as u32, p, d, glossy_power(), true);
                hit.scales.diffuse = glam::DVec3::ZERO;
                let Some(t) = hit.tail else { continue };
                let (light, books, bins) = send(leaf, &hit);
                let (all_light, all_books, all_bins) = send(leaf, &Hit { tail: None, ..hit });
                assert_eq!(light, all_light, "triangle {tri}, direction {d}");
                assert_eq!(bins, all_bins);
                assert_eq!(books.reflected, all_books.reflected);
                assert_eq!(books.sent, all_books.sent);
                assert_eq!(books.directions_written, all_books.directions_written);
                let (c, all) = (books.clipped, all_books.clipped);
                assert!(
                    (c - all).abs().max_element() <= 1e-12 * all.max_element().max(1e-300),
                    "clipped {c} against {all}"
                );
                checked += 1;
                skipped += t;
            }
        }
        assert!(
            checked > 20 && skipped > 0.0,
            "{checked} hits, tail {skipped}"
        );
    }

    fn glossy_power() -> glam::DVec3 {
        glam::DVec3::new(0.7, 1.1, 0.3)
    }
}
