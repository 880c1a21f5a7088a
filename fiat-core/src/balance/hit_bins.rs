//! The arrivals of one generation of intra-cell light and the bins they merge into
//! (paper section 4's intra-cell inter-reflection, the `DistribLight` of the next generation).
//!
//! Owns how arrivals are merged per triangle side, patch and incoming direction, how the books
//! of intra-cell light are kept, and how a bin becomes the next generation's hit. Reads the
//! scene through [`Transport`]; never schedules cells, writes beams or touches the budget
//! beyond the [`Tally`] it is given.

use super::{Hit, Transport};
use crate::budget::Tally;
use crate::intra::IntraKey;
use glam::{DVec3, Vec3};
use std::ops::Range;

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
    /// ([`Facet::group`](super::Facet::group)): the rest is the square of a [`GROUP_SQUARES`](super::GROUP_SQUARES) grid across the leaf
    /// that holds the point ([`Transport::square_of`]), so that the group's light stays near
    /// where it arrived.
    pub const GROUPED_INTRA: u32 = 1 << 31;
    /// The bits that mark the `patch` of intra-cell light on a triangle that other triangles
    /// of the cell divide (a floor under a dividing wall): the rest is the side of them the
    /// point lies on ([`crate::cuts`]), so that each side's light leaves from where it arrived.
    pub(crate) const DIVIDED_INTRA: u32 = 3 << 30;

    /// Whether a `patch` is intra-cell light on a divided triangle ([`Self::DIVIDED_INTRA`]).
    #[inline]
    pub(crate) fn is_divided(patch: u32) -> bool {
        patch != Self::INTRA && patch & Self::DIVIDED_INTRA == Self::DIVIDED_INTRA
    }

    /// The [`IntraKey::piece`] of the triangle's part that light of `patch` arrived on.
    #[inline]
    #[must_use]
    pub(crate) fn piece(patch: u32) -> u8 {
        if Self::is_divided(patch) {
            (patch & !Self::DIVIDED_INTRA) as u8
        } else if Self::is_beams(patch) {
            ((patch >> super::PATCH_BITS) as u8).wrapping_sub(1)
        } else {
            IntraKey::WHOLE
        }
    }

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
    /// The bin merges arrivals of a group of facets ([`Facet::group`](super::Facet::group)) and leaves from above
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
/// [`LOBE_FLOOR`](super::LOBE_FLOOR). Scene 1 (600 small shiny triangles) solved 2.2-2.9 times faster, its image the
/// same to 0.01 points (docs/speed.md).
///
/// The first generation of a balance is the beams' own hits ([`Transport::trace_beam`]),
/// merged the same way but per patch too: a square of the leaf's sexel grid across the
/// triangle ([`Transport::patch_of`]), sent on from the patch's anchor as a tube of the
/// patch's width: the mean of the points where every beam of the cell that meets the patch
/// meets it ([`crate::hit_paths`]; a fixed point, so that where its directions go is traced
/// once per solve). Without the transport's hit paths, and on grouped facets, from the
/// power-weighted mean of the bin's own hit points. A diffuse patch is distributed once however many beams hit it
/// (the paper distributes every beam's hit: 4,000 hits x 192 directions in a lit cell of scene
/// 2), and the light stays where it arrived to within a sexel. Why the mean and not the patch's
/// centroid: a patch of a floor beside a block can have its centroid under the block, and
/// light sent from there lit the block from inside (the Cornell box's tall block read 1 point
/// darker); no beam meets the floor under the block, so the anchor lies beside it. The
/// power-weighted mean made the light of a patch depend on which beams one balance took
/// together; the anchor does not, and read every scene's block error within 0.1 point of it
/// (docs/speed.md, session 27).
///
/// Why merge: every hit sends power into about D/2 directions, and in a cell with several
/// triangles a fraction of those meet another triangle; distributed one by one, the number of
/// hits grows like (D/2 x that fraction)^generation. Merged, a generation has at most
/// `2 x triangles` bins (diffuse) and the work per generation is bounded. An intra-cell bin
/// leaves from a fixed point, so its light is linear in its arrivals. The merge moves light
/// within one triangle of one cell, an error of the order of the cell size; power is conserved
/// exactly.
///
/// Arrivals on a grouped facet ([`Facet::group`](super::Facet::group): small, diffuse, nearly parallel to others of
/// its material) merge with the whole group's, per patch (a beam's hit) or per square of
/// [`GROUP_SQUARES`](super::GROUP_SQUARES) to the leaf's side (intra-cell light), and leave by the representative's normal from
/// the power-weighted mean point lifted to the highest arrival on the lit side, so that no
/// ray starts under a neighbour of the group. Shading still reads the intra-cell light of each
/// facet: those arrivals are recorded by their own facet as well.
#[derive(Clone, Debug, Default)]
pub struct HitBins {
    index: rustc_hash::FxHashMap<BinKey, u32>,
    bins: Vec<Bin>,
    /// The arrivals on grouped facets by their own key, and whether they are beams' hits, for
    /// the books of intra-cell light ([`Self::record`]), in first-arrival order.
    records: Vec<(IntraKey, bool, DVec3)>,
    record_index: rustc_hash::FxHashMap<(BinKey, bool), u32>,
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
                piece: IntraKey::WHOLE,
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
        let piece = Arrival::piece(a.patch);
        let key = |dir| IntraKey {
            triangle: a.triangle,
            back,
            piece,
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

    /// Writes the bins, every field to the bit, in their order ([`crate::wire`]).
    pub fn write(&self, w: &mut crate::wire::Writer) {
        w.len(self.bins.len());
        for b in &self.bins {
            w.u32(b.triangle);
            w.u32(b.dir);
            w.u32(b.patch);
            w.intra_key(&b.key);
            w.u8(match b.part {
                Part::Whole => 0,
                Part::Diffuse => 1,
                Part::Specular => 2,
            });
            w.dvec3(b.power);
            w.dvec3(b.moment);
            w.f64(b.weight);
            w.u8(u8::from(b.grouped));
            w.f32(b.low);
            w.f32(b.high);
        }
        w.len(self.records.len());
        for (key, beams, power) in &self.records {
            w.intra_key(key);
            w.u8(u8::from(*beams));
            w.dvec3(*power);
        }
    }

    /// Reads bins written by [`Self::write`]: the same bins, in the same order, so that
    /// absorbing them merges as absorbing the originals would.
    pub fn read(r: &mut crate::wire::Reader<'_>) -> Result<HitBins, crate::wire::WireError> {
        let mut out = HitBins::default();
        let count = r.len("bins", 82)?;
        for _ in 0..count {
            let triangle = r.u32("bin.triangle")?;
            let dir = r.u32("bin.dir")?;
            let patch = r.u32("bin.patch")?;
            let key = r.intra_key("bin.key")?;
            let part = match r.u8("bin.part")? {
                0 => Part::Whole,
                1 => Part::Diffuse,
                2 => Part::Specular,
                v => {
                    return Err(crate::wire::WireError::Invalid {
                        what: "bin.part",
                        value: u64::from(v),
                    })
                }
            };
            let bin = Bin {
                triangle,
                dir,
                patch,
                key,
                part,
                power: r.dvec3("bin.power")?,
                moment: r.dvec3("bin.moment")?,
                weight: r.f64("bin.weight")?,
                grouped: r.bool("bin.grouped")?,
                low: r.f32("bin.low")?,
                high: r.f32("bin.high")?,
            };
            let next = out.bins.len() as u32;
            if out
                .index
                .insert(bin_key(&bin.key, bin.patch), next)
                .is_some()
            {
                return Err(crate::wire::WireError::Invalid {
                    what: "bin key (twice)",
                    value: u64::from(bin.key.triangle),
                });
            }
            out.bins.push(bin);
        }
        let count = r.len("bin records", 34)?;
        for _ in 0..count {
            let key = r.intra_key("record.key")?;
            let beams = r.bool("record.beams")?;
            let power = r.dvec3("record.power")?;
            out.note(key, beams, power);
        }
        Ok(out)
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
                .filter(|b| !Arrival::is_beams(b.patch) && !b.grouped)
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
        // A diffuse part sends no specular light ([`Self::make_hits`]).
        let specular = b.part != Part::Diffuse;
        let make_hit = |point: Vec3, power: DVec3| {
            tr.make_hit_part(b.triangle, point, b.dir as usize, power, specular)
        };
        if b.grouped && b.weight > 0.0 {
            // A group's bin: from its mean point, lifted along the normal to its highest
            // arrival on the lit side (the mean of a bumpy patch lies under its crests), by
            // the representative's normal; a patch of beams' hits leaves as a tube.
            let n = tr.facets[b.triangle as usize].normal;
            let mean = (b.moment / b.weight).as_vec3();
            let h = if travel.dot(n) < 0.0 { b.high } else { b.low };
            let point = (mean + n * (h - n.dot(mean))).clamp(bounds.min, bounds.max);
            let mut hit = make_hit(point, b.power);
            if Arrival::is_beams(b.patch) {
                let (_, axis, width) = tr.patch_box(leaf, b.triangle, b.patch);
                hit.footprint = Some((axis, width));
            }
            hits.push(hit);
            return;
        }
        if Arrival::is_beams(b.patch) {
            let (patch, axis, width) = tr.patch_box(leaf, b.triangle, b.patch);
            // From the patch's anchor, where the table has it; otherwise from the hits' mean.
            let anchor = tr
                .hit_paths
                .and_then(|p| p.anchor(tr, leaf, b.triangle, b.key.back, b.patch));
            let point = match anchor {
                Some((_, p)) => p,
                None if b.weight > 0.0 => (b.moment / b.weight).as_vec3(),
                None => tri
                    .clipped_centroid(&patch)
                    .or_else(|| tri.clipped_centroid(&bounds))
                    .unwrap_or_else(|| bounds.center()),
            };
            let mut hit = make_hit(point, b.power);
            hit.footprint = Some((axis, width));
            hit.source = anchor.map(|a| a.0);
            hits.push(hit);
            return;
        }
        if Arrival::is_divided(b.patch) && b.weight > 0.0 {
            // One side of a divided triangle: from where its light arrived.
            hits.push(make_hit((b.moment / b.weight).as_vec3(), b.power));
            return;
        }
        if let Some(paths) = tr.hit_paths {
            // The triangle's fixed points in the leaf ([`HitPaths::intra_points`]), each with
            // an equal share.
            let (first, points) = paths.intra_sources(tr, leaf, b.triangle, b.key.back);
            if !points.is_empty() {
                let share = b.power / points.len() as f64;
                for (j, &p) in points.iter().enumerate() {
                    let mut hit = make_hit(p, share);
                    hit.source = Some(first + j as u32);
                    hits.push(hit);
                }
                return;
            }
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
                    hits.push(make_hit(p, share));
                }
                return;
            }
        }
        let point = tri
            .clipped_centroid(&bounds)
            .unwrap_or_else(|| bounds.center());
        hits.push(make_hit(point, b.power));
    }
}
