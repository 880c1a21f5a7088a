//! The balancing kernels of paper Figure 3(a): `BeamIntersect`, `DistribLight` with
//! `PowerCalc`, `PropagateLight` and `FindDestinationSexel`, and the serial `BalanceCell`.
//!
//! Owns the light-transport step inside one cell. Each kernel works on borrowed, read-only scene
//! data ([`Transport`]) and writes only through an [`Outlet`], so a parallel strategy can run
//! the same kernels over a subset of beams or directions and decide itself how writes are
//! synchronised. Must not schedule cells or touch budgets beyond the [`Tally`] it is given.

use crate::budget::Tally;
use crate::crossing::FaceCrossings;
use crate::directions::{DirectionSet, Face};
use crate::field::{sexel, FieldLayout};
use crate::geometry::{Aabb, Ray, Triangle};
pub use crate::intra::IntraKey;
use crate::octree::{Exit, Octree};
use crate::paths::BeamPaths;
use crate::reflectance::{lobe_sum, lobe_weights, mirror, power_calc, Reflectance, Scales};
use crate::scene::Scene;
use glam::{DVec3, Vec3};
use std::ops::Range;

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
        scene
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
                    group: None,
                }
            })
            .collect()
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
}

impl Hit {
    /// Whether the hit sends nothing out (a black surface): distributing it is skipped.
    #[must_use]
    pub fn is_black(&self) -> bool {
        self.scales.diffuse == DVec3::ZERO && self.scales.specular == DVec3::ZERO
    }
}

/// Power that left a hit and met another triangle of the same cell: a hit of the next
/// generation, before merging ([`HitBins`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arrival {
    /// Triangle met.
    pub triangle: u32,
    /// Direction index of travel.
    pub dir: u32,
    /// Point met.
    pub point: Vec3,
    /// Power.
    pub power: DVec3,
    /// The patch of the triangle the point lies in, for a beam's hit ([`Transport::patch_of`]);
    /// [`Arrival::INTRA`] for intra-cell light, merged over the triangle's part in the cell.
    pub patch: u32,
}

impl Arrival {
    /// The `patch` of intra-cell light: no patch, the whole part of the triangle in the cell.
    pub const INTRA: u32 = u32::MAX;
    /// The bit that marks the `patch` of intra-cell light on a grouped facet
    /// ([`Facet::group`]): the rest is the square of a [`GROUP_SQUARES`] grid across the leaf
    /// that holds the point ([`Transport::square_of`]), so that the group's light stays near
    /// where it arrived.
    pub const GROUPED_INTRA: u32 = 1 << 31;

    /// Whether a `patch` is a beam's hit's (the balance's first generation).
    #[inline]
    #[must_use]
    pub fn is_beams(patch: u32) -> bool {
        patch & Self::GROUPED_INTRA == 0
    }
}

/// Which part of its surface's reflectance a bin sends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    /// All of it.
    Whole,
    /// The diffuse part of a glossy surface: it does not depend on the incoming direction, so
    /// the arrivals of every direction share the bin.
    Diffuse,
    /// The specular part of a glossy surface, per incoming direction; it holds the arrival's
    /// power for the books.
    Specular,
}

#[derive(Clone, Copy, Debug)]
struct Bin {
    triangle: u32,
    dir: u32,
    patch: u32,
    key: IntraKey,
    part: Part,
    power: DVec3,
    /// Sum of the beams' hit points weighted by their power (channel sum), and that weight:
    /// a patch's light leaves from where it arrived (on a floor beside a block, the patch's
    /// centroid can lie under the block).
    moment: DVec3,
    weight: f64,
    /// The bin merges arrivals of a group of facets ([`Facet::group`]) and leaves from above
    /// their mean point; `low` and `high` are the arrivals' lowest and highest heights along
    /// the bin's triangle's normal.
    grouped: bool,
    low: f32,
    high: f32,
}

/// The index key of a bin: triangle and side, incoming direction (or `u32::MAX`), patch.
type BinKey = (u64, u32);

fn bin_key(key: &IntraKey, patch: u32) -> BinKey {
    (
        ((key.triangle as u64) << 33) | ((key.back as u64) << 32) | key.dir as u64,
        patch,
    )
}

/// The arrivals of one generation of intra-cell inter-reflection, merged per triangle side (and
/// per incoming direction on glossy materials, whose lobe depends on it), each bin sent on from
/// the centroid of the part of its triangle inside the cell.
///
/// A glossy arrival is split in two bins: its diffuse part, which does not depend on where the
/// light came from, shares the side's bin with every other direction's, and its specular part
/// keeps a bin per incoming direction, sent only into the directions where its lobe is above
/// [`LOBE_FLOOR`]. Scene 1 (600 small shiny triangles) solved 2.2-2.9 times faster, its image the
/// same to 0.01 points (docs/speed.md).
///
/// The first generation of a balance is the beams' own hits ([`Transport::trace_beam`]),
/// merged the same way but per patch too: a square of the leaf's sexel grid across the
/// triangle ([`Transport::patch_of`]), sent on from the power-weighted mean of its hit points
/// as a tube of the patch's width. A diffuse patch is distributed once however many beams hit it
/// (the paper distributes every beam's hit: 4,000 hits x 192 directions in a lit cell of scene
/// 2), and the light stays where it arrived to within a sexel. Why the mean and not the patch's
/// centroid: a patch of a floor beside a block can have its centroid under the block, and
/// light sent from there lit the block from inside (the Cornell box's tall block read 1 point
/// darker). The mean makes the light of a patch depend on which beams one balance takes
/// together, so the answer depends on the order of the balances, as the solver's choice of
/// the next cell already made it; scaling every emitter still scales everything, to the f32
/// rounding of the weights (a mean that counts hits instead read the tall block 0.890 and
/// scene 3a's ceiling 0.973, against 0.892 and 0.976).
///
/// Why merge: every hit sends power into about D/2 directions, and in a cell with several
/// triangles a fraction of those meet another triangle; distributed one by one, the number of
/// hits grows like (D/2 x that fraction)^generation. Merged, a generation has at most
/// `2 x triangles` bins (diffuse) and the work per generation is bounded. An intra-cell bin
/// leaves from a fixed point, so its light is linear in its arrivals. The merge moves light
/// within one triangle of one cell, an error of the order of the cell size; power is conserved
/// exactly.
///
/// Arrivals on a grouped facet ([`Facet::group`]: small, diffuse, nearly parallel to others of
/// its material) merge with the whole group's, per patch (a beam's hit) or per square of
/// [`GROUP_SQUARES`] to the leaf's side (intra-cell light), and leave by the representative's normal from
/// the power-weighted mean point lifted to the highest arrival on the lit side, so that no
/// ray starts under a neighbour of the group. Shading still reads the intra-cell light of each
/// facet: those arrivals are recorded by their own facet as well.
#[derive(Clone, Debug, Default)]
pub struct HitBins {
    index: std::collections::HashMap<BinKey, u32>,
    bins: Vec<Bin>,
    /// The arrivals on grouped facets by their own key, and whether they are beams' hits, for
    /// the books of intra-cell light ([`Self::record`]), in first-arrival order.
    records: Vec<(IntraKey, bool, DVec3)>,
    record_index: std::collections::HashMap<(BinKey, bool), u32>,
}

impl HitBins {
    /// Adds an arrival. Arrivals on a glossy material are kept apart by incoming direction for
    /// their specular part; their diffuse part (when the material has one) goes to the bin of
    /// the triangle's side that every direction shares, as on a diffuse material. The two parts
    /// leave from their own bins' points, and together send what the whole arrival would.
    #[inline]
    pub fn add(&mut self, a: Arrival, tr: &Transport<'_>) {
        let f = &tr.facets[a.triangle as usize];
        let travel = tr.dirs.get(a.dir as usize);
        let back = travel.dot(f.normal) > 0.0;
        if let Some(rep) = f.group {
            // A grouped facet is diffuse: one bin a side (per direction only for the first
            // flight's black copy). An arrival that the representative would see from its
            // other side (grazing, between two buckets' worth of tilt) keeps its own facet.
            let dir = if tr.config.intra_by_direction {
                a.dir
            } else {
                u32::MAX
            };
            let r = &tr.facets[rep as usize];
            let triangle = if (travel.dot(r.normal) > 0.0) == back {
                rep
            } else {
                a.triangle
            };
            let height = tr.facets[triangle as usize].normal.dot(a.point);
            let key = IntraKey {
                triangle,
                back,
                dir,
            };
            self.put(key, Part::Whole, &a, Some(height));
            let own = IntraKey {
                triangle: a.triangle,
                ..key
            };
            self.note(own, Arrival::is_beams(a.patch), a.power);
            return;
        }
        let surface = tr.reflectance.surface(f.material);
        let glossy = surface.is_glossy();
        let key = |dir| IntraKey {
            triangle: a.triangle,
            back,
            dir,
        };
        if tr.config.intra_by_direction {
            self.put(key(a.dir), Part::Whole, &a, None);
        } else if glossy {
            if surface.kd != DVec3::ZERO {
                self.put(key(u32::MAX), Part::Diffuse, &a, None);
            }
            self.put(key(a.dir), Part::Specular, &a, None);
        } else {
            // A diffuse bin keeps the first arrival's direction: only its side matters.
            self.put(key(u32::MAX), Part::Whole, &a, None);
        }
    }

    /// Books arrival power `power` on the grouped facet of `key` (a beam's hit if `beams`) for
    /// the records of intra-cell light.
    #[inline]
    fn note(&mut self, key: IntraKey, beams: bool, power: DVec3) {
        let next = self.records.len() as u32;
        let i = *self
            .record_index
            .entry((bin_key(&key, 0), beams))
            .or_insert(next) as usize;
        if i == self.records.len() {
            self.records.push((key, beams, DVec3::ZERO));
        }
        self.records[i].2 += power;
    }

    /// Adds arrival `a` to the bin of `key` and `a`'s patch, which sends `part`; `height`: the
    /// bin is a group's, and this is the arrival's height along its triangle's normal.
    #[inline]
    fn put(&mut self, key: IntraKey, part: Part, a: &Arrival, height: Option<f32>) {
        let next = self.bins.len() as u32;
        let i = *self.index.entry(bin_key(&key, a.patch)).or_insert(next) as usize;
        if i == self.bins.len() {
            self.bins.push(Bin {
                triangle: key.triangle,
                dir: a.dir,
                patch: a.patch,
                key,
                part,
                power: DVec3::ZERO,
                moment: DVec3::ZERO,
                weight: 0.0,
                grouped: height.is_some(),
                low: f32::INFINITY,
                high: f32::NEG_INFINITY,
            });
        }
        let b = &mut self.bins[i];
        b.power += a.power;
        if a.patch != Arrival::INTRA {
            let w = a.power.element_sum();
            b.moment += a.point.as_dvec3() * w;
            b.weight += w;
        }
        if let Some(h) = height {
            b.low = b.low.min(h);
            b.high = b.high.max(h);
        }
    }

    /// Bytes the bins hold (their storage and index), for the strategies' buffer counters.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        let bin = std::mem::size_of::<Bin>();
        let entry = std::mem::size_of::<(BinKey, u32)>() + 1;
        let record = std::mem::size_of::<(IntraKey, bool, DVec3)>();
        let record_entry = std::mem::size_of::<((BinKey, bool), u32)>() + 1;
        (self.bins.capacity() * bin
            + self.index.capacity() * entry
            + self.records.capacity() * record
            + self.record_index.capacity() * record_entry) as u64
    }

    /// Whether there is no arrival.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.bins.is_empty()
    }

    /// Total power of the arrivals (each once: the diffuse part of a glossy arrival shares it).
    #[must_use]
    pub fn power(&self) -> DVec3 {
        self.booked().map(|b| b.power).sum()
    }

    /// The bins that hold their arrivals for the books: all but the diffuse parts.
    fn booked(&self) -> impl Iterator<Item = &Bin> {
        self.bins.iter().filter(|b| b.part != Part::Diffuse)
    }

    /// Adds the bins of `other` (merging equal keys; new keys in `other`'s order).
    pub fn absorb(&mut self, other: &HitBins) {
        for b in &other.bins {
            let k = bin_key(&b.key, b.patch);
            let next = self.bins.len() as u32;
            let i = *self.index.entry(k).or_insert(next) as usize;
            if i == self.bins.len() {
                self.bins.push(Bin {
                    power: DVec3::ZERO,
                    moment: DVec3::ZERO,
                    weight: 0.0,
                    ..*b
                });
            }
            let into = &mut self.bins[i];
            into.power += b.power;
            into.moment += b.moment;
            into.weight += b.weight;
            into.low = into.low.min(b.low);
            into.high = into.high.max(b.high);
        }
        for &(key, beams, power) in &other.records {
            self.note(key, beams, power);
        }
    }

    /// Empties the bins, keeping their storage.
    pub fn clear(&mut self) {
        self.bins.clear();
        self.index.clear();
        self.records.clear();
        self.record_index.clear();
    }

    /// Books every bin of intra-cell light as light that arrived (for shading, see
    /// [`Tally::intra`]). Beams' hits are not booked: shading reads them from the beams.
    pub fn record(&self, tally: &mut Tally) {
        tally.intra.extend(
            self.booked()
                .filter(|b| b.patch == Arrival::INTRA && !b.grouped)
                .map(|b| (b.key, b.power)),
        );
        tally.intra.extend(
            self.records
                .iter()
                .filter(|r| !r.1)
                .map(|&(key, _, power)| (key, power)),
        );
    }

    /// Records every bin's power as intra-cell light, the beams' hits' bins too: for arrivals
    /// that no beam holds (the shot first flight, [`Transport::cast_sample`]), so that what the
    /// field holds still sums to what arrived.
    pub fn record_all(&self, tally: &mut Tally) {
        tally.intra.extend(
            self.booked()
                .filter(|b| !b.grouped)
                .map(|b| (b.key, b.power)),
        );
        tally
            .intra
            .extend(self.records.iter().map(|&(key, _, power)| (key, power)));
    }

    /// Whether the bins hold beams' hits (a balance's first generation), not intra-cell light.
    #[must_use]
    pub fn is_primary(&self) -> bool {
        self.bins.iter().any(|b| Arrival::is_beams(b.patch))
    }

    /// Number of bins (at most one per triangle side, or per side and incoming direction on
    /// glossy materials; for the beams' hits, per patch too).
    #[must_use]
    pub fn len(&self) -> usize {
        self.bins.len()
    }

    /// Turns the bins into hits of `leaf` (in first-arrival order) and empties them.
    pub fn drain_into(&mut self, tr: &Transport<'_>, leaf: usize, hits: &mut Vec<Hit>) {
        self.make_hits(tr, leaf, 0..self.bins.len(), hits);
        self.clear();
    }

    /// Appends the hits of the bins in `range` (in first-arrival order) to `hits`, leaving the
    /// bins as they are: the hits of consecutive ranges, concatenated, are those of
    /// [`Self::drain_into`], so that several threads can make a generation's hits. Panics if
    /// `range` is not within `0..self.len()`, as slicing does.
    pub fn make_hits(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        range: Range<usize>,
        hits: &mut Vec<Hit>,
    ) {
        for b in &self.bins[range] {
            let first = hits.len();
            Self::bin_hits(b, tr, leaf, hits);
            for h in &mut hits[first..] {
                match b.part {
                    Part::Whole => {}
                    Part::Diffuse => {
                        h.scales.specular = DVec3::ZERO;
                        h.books_arrival = false;
                    }
                    Part::Specular => h.scales.diffuse = DVec3::ZERO,
                }
            }
        }
    }

    /// Appends the hits of bin `b` of `leaf` to `hits`, each sending the whole reflectance.
    fn bin_hits(b: &Bin, tr: &Transport<'_>, leaf: usize, hits: &mut Vec<Hit>) {
        let bounds = tr.octree.leaf(leaf).bounds;
        let tri = &tr.facets[b.triangle as usize].triangle;
        let travel = tr.dirs.get(b.dir as usize);
        if b.grouped && b.weight > 0.0 {
            // A group's bin: from its mean point, lifted along the normal to its highest
            // arrival on the lit side (the mean of a bumpy patch lies under its crests), by
            // the representative's normal; a patch of beams' hits leaves as a tube.
            let n = tr.facets[b.triangle as usize].normal;
            let mean = (b.moment / b.weight).as_vec3();
            let h = if travel.dot(n) < 0.0 { b.high } else { b.low };
            let point = (mean + n * (h - n.dot(mean))).clamp(bounds.min, bounds.max);
            let mut hit = tr.make_hit(b.triangle, point, travel, b.power);
            if Arrival::is_beams(b.patch) {
                let (_, axis, width) = tr.patch_box(leaf, b.triangle, b.patch);
                hit.footprint = Some((axis, width));
            }
            hits.push(hit);
            return;
        }
        if Arrival::is_beams(b.patch) {
            let (patch, axis, width) = tr.patch_box(leaf, b.triangle, b.patch);
            let point = if b.weight > 0.0 {
                (b.moment / b.weight).as_vec3()
            } else {
                tri.clipped_centroid(&patch)
                    .or_else(|| tri.clipped_centroid(&bounds))
                    .unwrap_or_else(|| bounds.center())
            };
            let mut hit = tr.make_hit(b.triangle, point, travel, b.power);
            hit.footprint = Some((axis, width));
            hits.push(hit);
            return;
        }
        // The triangle overlaps the leaf (it is in the leaf's list); the fallback covers a
        // clip that float rounding left empty.
        let m = tr.config.surface_samples;
        if m > 1 {
            // The sub-triangle centroids inside the leaf, each with an equal share.
            let inside = tri.sub_centroids(m).filter(|&p| bounds.contains(p)).count();
            if inside > 0 {
                let share = b.power / inside as f64;
                for p in tri.sub_centroids(m).filter(|&p| bounds.contains(p)) {
                    hits.push(tr.make_hit(b.triangle, p, travel, share));
                }
                return;
            }
        }
        let point = tri
            .clipped_centroid(&bounds)
            .unwrap_or_else(|| bounds.center());
        hits.push(tr.make_hit(b.triangle, point, travel, b.power));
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

/// The pieces of the interval `[lo, hi]` below `a`, inside `[a, b]` and above `b` (the empty
/// ones left out).
#[inline]
fn parts(lo: f32, hi: f32, a: f32, b: f32) -> impl Iterator<Item = (f32, f32)> {
    [(lo, hi.min(a)), (lo.max(a), hi.min(b)), (lo.max(b), hi)]
        .into_iter()
        .filter(|(x, y)| y > x)
}

/// The interval `[lo, hi]` in sexel units, clipped to the face `[0, n]`, with the first and
/// last sexels it covers. A clip left empty (all of it beyond the face, or float rounding at a
/// corner) becomes the nearest edge sexel.
#[inline]
fn cover(lo: f32, hi: f32, n: usize) -> (f32, f32, usize, usize) {
    let nf = n as f32;
    let (mut a, mut b) = (lo.max(0.0), hi.min(nf));
    if b - a <= 1e-6 {
        let k = (0.5 * (lo + hi)).clamp(0.0, nf - 1.0).floor();
        (a, b) = (k, k + 1.0);
    }
    let first = (a.floor() as usize).min(n - 1);
    let last = ((b.ceil() as usize).max(first + 1) - 1).min(n - 1);
    (a, b, first, last)
}

/// Each covered sexel of a [`cover`] and its share of the interval: the pieces' lengths over
/// their sum, in f64, so the shares sum to 1 to f64 rounding (the f32 pieces need not add up
/// to the f32 length exactly).
#[inline]
fn overlaps((lo, hi, first, last): (f32, f32, usize, usize)) -> impl Iterator<Item = (usize, f64)> {
    let piece = move |k: usize| (hi.min(k as f32 + 1.0) - lo.max(k as f32)).max(0.0) as f64;
    let total: f64 = (first..=last).map(piece).sum();
    (first..=last).filter_map(move |k| {
        let p = piece(k);
        (p > 0.0).then(|| (k, p / total))
    })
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
/// reciprocity factors of its lobe, and the self-intersection offset of its cell.
#[derive(Clone, Copy, Debug)]
struct HitLobe<'a> {
    ns: crate::reflectance::Exponent,
    glossy: bool,
    factors: Option<&'a [f32]>,
    eps: f32,
    /// Directions whose lobe weight is below this are not traced ([`LOBE_FLOOR`] for a
    /// specular part alone, zero where a diffuse part goes to every direction anyway).
    floor: f32,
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
    /// The area emitters' first flight was shot ([`Transport::cast_sample`]): the field holds none
    /// of their direct light, so every way of shading adds it.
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
    /// Kernel settings.
    pub config: KernelConfig,
}

impl Transport<'_> {
    /// `BeamIntersect` (Figure 3a): the nearest triangle of `leaf` hit by `ray` with parameter
    /// in `(t_min, t_exit]`, where `t_exit` is where the ray leaves the leaf. Skips `exclude`.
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
        let list = self.octree.leaf_triangles(leaf);
        // The test of one triangle against the ray up to `t_max`, by its position in the list.
        let test = |pos: u32, t_max: f32| {
            let tri = list[pos as usize];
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
        };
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

    /// A hit of `power` travelling along `travel` at `point` on triangle `tri`, with the
    /// `PowerCalc` factors for the current normalisation.
    #[must_use]
    pub fn make_hit(&self, tri: u32, point: Vec3, travel: Vec3, power: DVec3) -> Hit {
        let f = &self.facets[tri as usize];
        let back = travel.dot(f.normal) > 0.0;
        let m = if back { -f.normal } else { f.normal };
        let r = mirror(travel, m);
        let scales = self.reflectance.scales(
            self.dirs.as_slice(),
            f.material,
            power,
            m,
            r,
            f.diffuse_sum[back as usize],
            self.reflectance.lobe_factors(f.lobe[back as usize]),
        );
        Hit {
            point,
            m,
            r,
            power,
            scales,
            triangle: tri,
            footprint: None,
            books_arrival: true,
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
        }
    }

    /// Books the arrival of `hit` before it is distributed: its incident power and what the
    /// Exact model would send out (for the normalisation loss). Called once per hit.
    #[inline]
    pub fn book_hit(&self, hit: &Hit, tally: &mut Tally) {
        tally.hits += 1;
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
        let lobe = self.hit_lobe(leaf, hit);
        for i in dirs {
            self.distrib_direction(leaf, hit, &lobe, i, out);
        }
    }

    /// [`Self::distrib_light`] of one hit over several ranges of directions, each into its own
    /// outlet: the same light, write for write, as calling it on each (range, outlet) in turn,
    /// with the hit's setup done once instead of once a range. For a thread that owns many
    /// chunks of directions (direction ownership on one thread).
    pub fn distrib_light_parts<O: Outlet>(
        &self,
        leaf: usize,
        hit: &Hit,
        parts: &mut [(Range<usize>, O)],
    ) {
        if hit.is_black() {
            return;
        }
        let lobe = self.hit_lobe(leaf, hit);
        for (dirs, out) in parts {
            for i in dirs.clone() {
                self.distrib_direction(leaf, hit, &lobe, i, out);
            }
        }
    }

    /// What [`Self::distrib_direction`] needs of a hit beyond the hit itself.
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
            eps: 1e-5 * self.octree.leaf(leaf).side(),
        }
    }

    /// The body of `DistribLight` for direction `i`: `PowerCalc`, then the power goes to
    /// another triangle of the cell or to the destination sexel.
    #[inline(always)]
    fn distrib_direction(
        &self,
        leaf: usize,
        hit: &Hit,
        lobe: &HitLobe<'_>,
        i: usize,
        out: &mut impl Outlet,
    ) {
        let w = self.dirs.as_slice()[i];
        let (wd, ws) = if lobe.glossy {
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
        let ray = Ray::new(hit.point, w);
        match self.beam_intersect(leaf, &ray, lobe.eps, Some(hit.triangle)) {
            Some((t, tri)) => {
                out.tally().directions_written += 1;
                let point = ray.at(t);
                let patch = if self.facets[tri as usize].group.is_some() {
                    Arrival::GROUPED_INTRA | self.square_of(leaf, tri, point, GROUP_SQUARES)
                } else {
                    Arrival::INTRA
                };
                out.hit(Arrival {
                    triangle: tri,
                    dir: i as u32,
                    point,
                    power: p,
                    patch,
                });
            }
            None => match hit.footprint {
                Some((axis, width)) => self.propagate_beam(leaf, &ray, i, p, axis, width, out),
                None => self.propagate_light(leaf, &ray, i, p, out),
            },
        }
    }

    /// `PropagateLight` (Figure 3a): power travelling along direction `d` on `ray` (origin in
    /// `leaf`) that meets nothing in `leaf` goes to its destination sexel, or escapes.
    #[inline]
    pub fn propagate_light(
        &self,
        leaf: usize,
        ray: &Ray,
        d: usize,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        match self.destination_sexel(leaf, ray, d) {
            Destination::Beam { slot, index } => out.deposit(slot, index, power),
            Destination::Escaped => out.escape(power),
        }
    }

    /// `FindDestinationSexel` (Figure 3a): the beam of the leaf that `ray` enters when it leaves
    /// `leaf` (through empty leaves too, when misses are carried through them).
    #[must_use]
    pub fn destination_sexel(&self, leaf: usize, ray: &Ray, d: usize) -> Destination {
        match self.entry(leaf, ray) {
            None => Destination::Escaped,
            Some(e) => {
                let l = self.octree.leaf(e.leaf);
                let s = sexel::containing(l, e.axis, self.layout.sexels(), e.point);
                let face = Face::entered_by(ray.dir, e.axis);
                let s = self.same_side_sexel(e.leaf, face, e.point, s);
                Destination::Beam {
                    slot: e.slot,
                    index: self.layout.index(e.slot, d, e.axis, s),
                }
            }
        }
    }

    /// The sexel of `leaf`'s `face` that light arriving at `from` (on that face) is stored in:
    /// `s` (the sexel holding `from`), unless a triangle of the leaf separates `from` from the
    /// centre of `s`, where the beam is launched again when the leaf is balanced. Then the
    /// nearest neighbour of `s` whose centre lies on `from`'s side: launched from the other
    /// side, the light would start inside the object the triangle bounds (a block on the
    /// floor of the Cornell box held 2.4% of all beam power inside it).
    #[inline]
    #[must_use]
    pub fn same_side_sexel(&self, leaf: usize, face: Face, from: Vec3, s: usize) -> usize {
        // Both points lie on the face: only a triangle that meets it can separate them.
        if self.octree.face_triangles(leaf, face).is_empty() {
            return s;
        }
        let n = self.layout.sexels();
        let home = sexel::containing(self.octree.leaf(leaf), face.axis, n, from);
        self.same_side_sexel_from(leaf, face, from, (home % n, home / n), s)
    }

    /// [`Self::same_side_sexel`] with the sexel that holds `from` given, as (column, row).
    #[inline]
    fn same_side_sexel_from(
        &self,
        leaf: usize,
        face: Face,
        from: Vec3,
        home: (usize, usize),
        s: usize,
    ) -> usize {
        let tris = self.octree.face_triangles(leaf, face);
        if tris.is_empty() {
            return s;
        }
        let l = self.octree.leaf(leaf);
        let n = self.layout.sexels();
        let clear = |k: usize| {
            // No triangle meets the sexels between `from` and the centre of `k`: clear.
            if self
                .crossings
                .clear_between(leaf, face, home, (k % n, k / n))
            {
                return true;
            }
            let c = sexel::point(l, face, n, k, 0.5, 0.5);
            let ray = Ray::new(from, c - from);
            !tris.iter().any(|&t| {
                let f = &self.facets[t as usize];
                // Only a triangle whose plane has the two points on opposite sides can
                // separate them: two dot products rule out most.
                let (a, b) = (
                    f.normal.dot(from) - f.plane_offset,
                    f.normal.dot(c) - f.plane_offset,
                );
                (a > 0.0) != (b > 0.0) && f.triangle.intersect(&ray, 0.0, 1.0).is_some()
            })
        };
        if clear(s) {
            return s;
        }
        // The nearest clear centre, ring by ring outwards: a block can cover every
        // neighbour of `s` on a small cell's face.
        let (i, j) = ((s % n) as isize, (s / n) as isize);
        let mut best: Option<(f32, usize)> = None;
        for r in 1..n as isize {
            for dj in -r..=r {
                for di in -r..=r {
                    let (a, b) = (i + di, j + dj);
                    if di.abs().max(dj.abs()) != r
                        || a < 0
                        || b < 0
                        || a >= n as isize
                        || b >= n as isize
                    {
                        continue;
                    }
                    let k = (a + b * n as isize) as usize;
                    let d = (sexel::point(l, face, n, k, 0.5, 0.5) - from).length_squared();
                    if best.is_none_or(|(bd, _)| d < bd) && clear(k) {
                        best = Some((d, k));
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.map_or(s, |(_, k)| k)
    }

    /// Where `ray`, leaving `leaf`, enters the next leaf that holds light (through empty
    /// leaves too, when misses are carried through them); `None` when it leaves the root cube.
    #[must_use]
    pub fn entry(&self, leaf: usize, ray: &Ray) -> Option<Entry> {
        let mut from = leaf;
        let mut ray = *ray;
        loop {
            match self.octree.exit(from, &ray) {
                Exit::Escaped => return None,
                Exit::Enter {
                    leaf: next,
                    point,
                    axis,
                } => match self.layout.slot(next) {
                    Some(slot) => {
                        return Some(Entry {
                            leaf: next,
                            slot,
                            axis,
                            point,
                        })
                    }
                    None => {
                        from = next;
                        ray = Ray::new(point, ray.dir);
                    }
                },
            }
        }
    }

    /// `PropagateLight` for a beam: a tube of square cross-section `width` on the face normal
    /// to `axis` it entered by, its central ray `ray`, that meets nothing in `leaf`. It arrives
    /// on the next leaf's face as its footprint (the same square moved, through a parallel
    /// face; stretched along `axis`, through a perpendicular one), and its power is split among
    /// the sexels the footprint covers, by area; a part beyond that leaf's face goes to the leaf
    /// beyond, when that leaf's face lies in the same plane (otherwise, or beyond the root cube,
    /// it stays on the face's edge). With `beam_footprints` off, the beam goes whole to the sexel of its central ray
    /// ([`Self::propagate_light`]).
    /// Snapping the square to one sexel aliases when beams cross several cells: on a lit plane
    /// two cells down, sexels alternately took two beams and none (a +-50% checkerboard).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn propagate_beam(
        &self,
        leaf: usize,
        ray: &Ray,
        d: usize,
        power: DVec3,
        axis: usize,
        width: f32,
        out: &mut impl Outlet,
    ) {
        if !self.config.beam_footprints {
            self.propagate_light(leaf, ray, d, power, out);
            return;
        }
        let Some(e) = self.entry(leaf, ray) else {
            out.escape(power);
            return;
        };
        let l = self.octree.leaf(e.leaf);
        let entered = e.axis;
        let (u, v) = ((entered + 1) % 3, (entered + 2) % 3);
        // The square's footprint on the face entered: the same square through a parallel face;
        // through a perpendicular one, stretched by |d_axis / d_entered| along `axis` (the
        // rectangle of the parallelogram's area, its shear by the third component left out).
        let stretch = |a: usize| {
            if a == axis && entered != axis {
                width * (ray.dir[axis] / ray.dir[entered]).abs()
            } else {
                width
            }
        };
        let (hu, hv) = (0.5 * stretch(u), 0.5 * stretch(v));
        let axis = entered;
        let (u0, u1) = (l.bounds.min[u], l.bounds.max[u]);
        let (v0, v1) = (l.bounds.min[v], l.bounds.max[v]);
        // Shares per axis in f64, normalised by the sum of the pieces: they sum to 1 to f64
        // rounding (the f32 footprint area would leak power at 1e-7 of each beam).
        let (pu, pv) = (e.point[u], e.point[v]);
        let length = |lo: f32, hi: f32, a: f32, b: f32| -> f64 {
            parts(lo, hi, a, b).map(|(x, y)| (y - x) as f64).sum()
        };
        let lu = length(pu - hu, pu + hu, u0, u1);
        let lv = length(pv - hv, pv + hv, v0, v1);
        for (ulo, uhi) in parts(pu - hu, pu + hu, u0, u1) {
            for (vlo, vhi) in parts(pv - hv, pv + hv, v0, v1) {
                let share = power * (((uhi - ulo) as f64 / lu) * ((vhi - vlo) as f64 / lv));
                let on_face = ulo >= u0 && uhi <= u1 && vlo >= v0 && vhi <= v1;
                let (mut slot, mut target) = (e.slot, l);
                // Where the part's light is known to be: the central ray's entry, or the part's
                // own centre once it is carried beyond this face.
                let mut from = e.point;
                if !on_face {
                    // The part lies in the same plane, beyond this leaf's face. It goes to the
                    // leaf beyond only if its own centre line got there unblocked and inside
                    // the root cube ([`Self::clear_path`] checks both).
                    let mut q = e.point;
                    q[u] = 0.5 * (ulo + uhi);
                    q[v] = 0.5 * (vlo + vhi);
                    let origin = ray.origin + (q - e.point);
                    // Blocked or outside the root cube: it stays on this face's edge.
                    let next = self
                        .clear_path(origin, q, ray.dir)
                        .then(|| self.octree.locate(q, ray.dir));
                    if let Some(next) = next {
                        let nl = self.octree.leaf(next);
                        let plane = e.point[axis];
                        // The leaf beyond the plane, on the side the light travels to.
                        let beyond = if ray.dir[axis] > 0.0 {
                            nl.bounds.min[axis] == plane
                        } else {
                            nl.bounds.max[axis] == plane
                        };
                        // Never back into the balanced leaf: the part's centre line is moved
                        // sideways, and a large leaf can reach past the plane beside the one
                        // entered. Light stored there would be leaving it, and the leaf's
                        // books (zeroed after its balance) would lose it.
                        let source = self.layout.slot(leaf);
                        match self.layout.slot(next) {
                            Some(ns) if beyond && next != leaf => {
                                (slot, target, from) = (ns, nl, q);
                            }
                            None if beyond => {
                                // An empty leaf: the part travels on through it.
                                let on = Ray::new(q, ray.dir);
                                match self.destination_sexel(next, &on, d) {
                                    Destination::Beam { slot: s, index } if Some(s) != source => {
                                        out.deposit(s, index, share);
                                        continue;
                                    }
                                    Destination::Escaped => {
                                        out.escape(share);
                                        continue;
                                    }
                                    Destination::Beam { .. } => {} // stays on this face's edge
                                }
                            }
                            _ => {} // stays on this face's edge
                        }
                    }
                }
                self.split_square(
                    slot,
                    target,
                    axis,
                    d,
                    (ulo, uhi),
                    (vlo, vhi),
                    from,
                    share,
                    out,
                );
            }
        }
    }

    /// Whether the segment from `from` to `to` (along unit `dir`) stays inside the root cube
    /// and meets no triangle.
    fn clear_path(&self, from: Vec3, to: Vec3, dir: Vec3) -> bool {
        let root = self.octree.root();
        if !root.contains(from) || !root.contains(to) {
            return false;
        }
        let leaf = self.octree.locate(from, dir);
        self.walk_segment(leaf, from, dir, (to - from).dot(dir), None, None) == SegmentEnd::Clear
    }

    /// Walks the segment from `from` (in `leaf`) along unit `dir` for `length` metres (an
    /// infinite length: to the root cube's boundary) through the leaves it crosses: whether a
    /// triangle other than `exclude` meets it first, it leaves the root cube first, or it gets
    /// there. Hits within `1e-5` of a leaf's side of either end do not count, nor a hit on
    /// `target`, the triangle the segment ends on (the length summed over the leaves crossed
    /// may fall short of the end by more than the tolerance). Shading's shadow rays use it
    /// too ([`crate::direct`]).
    #[must_use]
    pub fn walk_segment(
        &self,
        leaf: usize,
        from: Vec3,
        dir: Vec3,
        length: f32,
        exclude: Option<u32>,
        target: Option<u32>,
    ) -> SegmentEnd {
        let mut leaf = leaf;
        let mut ray = Ray::new(from, dir);
        let mut travelled = 0.0f32;
        loop {
            let (t_exit, _) = self.octree.leaf(leaf).bounds.exit(&ray);
            let eps = 1e-5 * self.octree.leaf(leaf).side();
            if let Some((t, hit)) = self.beam_intersect(leaf, &ray, eps, exclude) {
                // The nearest hit: on the target, nothing lies before the end.
                if Some(hit) == target {
                    return SegmentEnd::Clear;
                }
                if travelled + t < length - eps {
                    return SegmentEnd::Blocked;
                }
            }
            if travelled + t_exit >= length - eps {
                return SegmentEnd::Clear;
            }
            match self.octree.exit(leaf, &ray) {
                Exit::Escaped => return SegmentEnd::Escaped,
                Exit::Enter {
                    leaf: next, point, ..
                } => {
                    travelled += (point - ray.origin).dot(dir);
                    leaf = next;
                    ray = Ray::new(point, dir);
                }
            }
        }
    }

    /// Deposits `power` over the sexels of `leaf`'s face normal to `axis` (beams of direction
    /// `d`) that the rectangle `u x v` (world coordinates of the face's two axes) covers, by
    /// area; the rectangle is clipped to the face first (what lies beyond goes to the edge).
    /// A sexel whose centre a triangle of the leaf separates from `from` (where the light is
    /// known to be) passes its share to a neighbour on `from`'s side
    /// ([`Self::same_side_sexel`]).
    #[allow(clippy::too_many_arguments)]
    fn split_square(
        &self,
        slot: usize,
        leaf: &crate::octree::Leaf,
        axis: usize,
        d: usize,
        u: (f32, f32),
        v: (f32, f32),
        from: Vec3,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        let n = self.layout.sexels();
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        let step = leaf.side() / n as f32;
        let to = |x: f32, a: usize| (x - leaf.bounds.min[a]) / step;
        let cu = cover(to(u.0, ua), to(u.1, ua), n);
        let cv = cover(to(v.0, va), to(v.1, va), n);
        let face = Face::entered_by(self.dirs.get(d), axis);
        let leaf_index = self.layout.leaf_of(slot);
        // One look-up for the whole footprint: where no triangle of the leaf meets the sexels
        // between `from` and those it covers, none is moved.
        let home = sexel::containing(leaf, axis, n, from);
        let home = (home % n, home / n);
        let clear = self.crossings.clear_rect(
            leaf_index,
            face,
            (cu.2.min(home.0), cu.3.max(home.0)),
            (cv.2.min(home.1), cv.3.max(home.1)),
        );
        for (i, wu) in overlaps(cu) {
            for (j, wv) in overlaps(cv) {
                let s = if clear {
                    i + n * j
                } else {
                    self.same_side_sexel_from(leaf_index, face, from, home, i + n * j)
                };
                let index = self.layout.index(slot, d, axis, s);
                out.deposit(slot, index, power * (wu * wv));
            }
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
        (
            Ray::new(sexel::point(l, face, n, beam.sexel, fu, fv), w),
            l.side() / (n * k) as f32,
        )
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
            None => self.trace_beam_rays(leaf, beam, power, out, |out, _, ray, t, tri, share| {
                out.hit(self.beam_arrival(leaf, beam, ray, t, tri, share));
            }),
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
                    if let Some((t, tri)) = self.beam_intersect(leaf, &ray, 0.0, None) {
                        f(&ray, width, t, tri);
                    }
                }
            }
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
    /// sub-ray's share of `power`); the others propagate into `out`.
    #[inline]
    pub(crate) fn trace_beam_rays<O: Outlet>(
        &self,
        leaf: usize,
        beam: BeamAt,
        power: DVec3,
        out: &mut O,
        mut hit: impl FnMut(&mut O, usize, &Ray, f32, u32, DVec3),
    ) {
        let k = self.config.beam_rays.max(1);
        let share = power / (k * k) as f64;
        for sub in 0..k * k {
            let (ray, width) = self.beam_ray(leaf, beam, sub);
            out.tally().beams += 1;
            match self.beam_intersect(leaf, &ray, 0.0, None) {
                Some((t, tri)) => hit(out, sub, &ray, t, tri, share),
                None => self.propagate_beam(leaf, &ray, beam.dir, share, beam.axis, width, out),
            }
        }
    }

    /// The patch of triangle `tri` in `leaf` that holds `p`: the square of a grid across the
    /// triangle's dominant axis ([`Facet::dominant`]), [`Self::patch_split`] squares to a
    /// sexel's side, numbered `i + n j`.
    #[inline]
    #[must_use]
    pub fn patch_of(&self, leaf: usize, tri: u32, p: Vec3) -> u32 {
        self.square_of(
            leaf,
            tri,
            p,
            self.layout.sexels() * self.patch_split(leaf, tri),
        )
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
        let (i, j) = (patch as usize % n, patch as usize / n);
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

/// The specular lobe weight (`cos^Ns` of the angle to the mirror direction, at most 1) below
/// which a glossy arrival's specular part sends nothing into a direction: the power is booked
/// with the lobe clipped by the horizon ([`Tally::clipped`], absorbed). At Ns = 50 the floor
/// lies 40 degrees from the mirror direction, and the far tail holds under 1e-5 of the lobe.
pub const LOBE_FLOOR: f32 = 1e-6;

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
