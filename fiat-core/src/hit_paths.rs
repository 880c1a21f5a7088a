//! Where a hit's light goes in each direction, traced once per solve (paper Figure 3a,
//! `DistribLight`: `BeamIntersect` and `PropagateLight` of each direction of a hit).
//!
//! Light that a cell's triangles reflect leaves from fixed points, the *sources* of the cell:
//! - a patch of beams' hits leaves from its *anchor*, the mean of the points where every beam
//!   of the cell that can meet the patch meets it, counted once each (the centroid of the
//!   patch's part that light can reach: beside a block on a floor it lies outside the block);
//! - intra-cell light leaves from the triangle's centroids inside the cell
//!   ([`crate::balance::HitBins`]).
//!
//! A source's point, normal and footprint never change, so what each of its directions meets
//! (another triangle of the cell, or the sexels of the next cell its tube is split over, or
//! nothing) is the same in every balance and generation; only the power changes, and the
//! kernels are linear in it. This module owns the sources of each cell (found on first use)
//! and the memo of their directions' outcomes (a *run* per source, in chunks of [`CHUNK`]
//! directions, each recorded by the tracing kernels into a recording [`Outlet`] when one of
//! its directions is first sent, within a memory limit). The light never depends on the
//! limit: a direction whose chunk does not fit is recorded for the one call and sent the same
//! way. Written only through `OnceLock`s, so any strategy's threads may fill it while
//! they balance; knows nothing of schedules. Facets of a group
//! ([`crate::balance::Facet::group`]) leave from their bins' means and have no source.

use crate::balance::{Arrival, BeamAt, Fan, Hit, Outlet, Transport, PATCH_SQUARE};
use crate::budget::Tally;
use crate::geometry::Ray;
use crate::packed::Packed;
use crate::paths::FirstHits;
use crate::targets::{narrow, narrow_targets, send_narrow, send_shares, ESCAPE};
use glam::{DVec3, Vec3};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::OnceLock;

/// The words of a direction's outcome: a hit is [`HIT_AT`] plus the triangle, then the bits of
/// the ray parameter `t` at which the direction's ray from the source meets it (where that
/// gives the point met to the bit), or else [`HIT`] plus the triangle, then the bits of the
/// point; its patch code is not kept, being a function of the cell, the triangle and the point
/// ([`Transport::intra_patch`]). Otherwise the targets its power is split over
/// ([`crate::targets`]: wide, each below [`HIT_AT`], or narrow, whose first word is too).
const HIT_AT: u32 = 1 << 31;
const HIT: u32 = 3 << 30;

/// Whether a direction's first word is a hit's; its triangle then follows from the word.
#[inline]
fn hit_code(word: u32) -> Option<(u32, u32)> {
    match word {
        ESCAPE => None,
        w if w >= HIT => Some((HIT, w - HIT)),
        w if w >= HIT_AT => Some((HIT_AT, w - HIT_AT)),
        _ => None,
    }
}

/// Words a direction of a run takes, for [`HitPaths::expected_run_bytes`] (a guess: a hit
/// takes two, rarely four, a footprint about one and a half per sexel it covers, narrow, two
/// wide; scene 1 took about 3.4 when a hit took four and its targets were wide).
const WORDS_PER_DIRECTION: f64 = 3.5;

/// The bit of a source key's code that marks an intra-cell point (the rest: its number among
/// the triangle's points in the cell); without it the code is a beams' patch
/// ([`Transport::patch_of`], below 2^31).
const INTRA_POINT: u32 = 1 << 31;

fn key(triangle: u32, back: bool, code: u32) -> u64 {
    (u64::from(triangle) << 33) | (u64::from(back) << 32) | u64::from(code)
}

/// Directions to a chunk of a source's run: each chunk is recorded when one of its directions
/// is first sent, so that threads that own different directions (direction ownership) record
/// different chunks, and a glossy hit's lobe records only the chunks it reaches.
pub const CHUNK: usize = 24;

/// The recorded outcomes of a chunk of one source's directions, for each direction of the
/// chunk its words ([`Packed`], list `k` direction `k`). Directions outside the source's
/// hemisphere have none.
type Chunk = Packed;

/// The sources of one cell: their keys (ascending), points, and the chunks of their runs
/// (`chunks` per source) once recorded.
#[derive(Debug)]
pub(crate) struct CellSources {
    keys: Box<[u64]>,
    points: Box<[Vec3]>,
    chunks: usize,
    runs: Box<[OnceLock<Box<Chunk>>]>,
}

impl CellSources {
    fn bytes(&self) -> u64 {
        (self.keys.len() * 8
            + self.points.len() * 12
            + self.runs.len() * std::mem::size_of::<OnceLock<Box<Chunk>>>()) as u64
    }

    fn find(&self, key: u64) -> Option<usize> {
        self.keys.binary_search(&key).ok()
    }
}

/// An outlet that records what the propagation kernels send, traced with unit power: each
/// deposit's power is its share.
struct Recorder<'a> {
    words: &'a mut Vec<u32>,
    tally: Tally,
    /// The direction's ray from the source.
    ray: Ray,
    /// The source's cell, and the transport (for the patch a hit's words leave out).
    leaf: usize,
    tr: &'a Transport<'a>,
}

impl Outlet for Recorder<'_> {
    fn tally(&mut self) -> &mut Tally {
        &mut self.tally
    }

    fn deposit(&mut self, _slot: usize, index: usize, power: DVec3) {
        self.words
            .extend([index as u32, (power.x as f32).to_bits()]);
    }

    fn hit(&mut self, a: Arrival) {
        debug_assert!(a.triangle < HitPaths::MAX_TRIANGLES);
        debug_assert_eq!(a.patch, self.tr.intra_patch(self.leaf, a.triangle, a.point));
        if let Some(t) = parameter_of(&self.ray, a.point) {
            self.words.extend([HIT_AT + a.triangle, t.to_bits()]);
            return;
        }
        self.words.extend([
            HIT + a.triangle,
            a.point.x.to_bits(),
            a.point.y.to_bits(),
            a.point.z.to_bits(),
        ]);
    }

    fn escape(&mut self, power: DVec3) {
        self.words.extend([ESCAPE, (power.x as f32).to_bits()]);
    }
}

/// The ray parameter at which `ray` gives `point` to the bit, if one near the projection does
/// (the kernel's point is `ray.at(t)` for the `t` it found, which the projection recovers to
/// within an ulp or two).
fn parameter_of(ray: &Ray, point: Vec3) -> Option<f32> {
    // Along the direction's largest component, whose division loses least.
    let d = ray.dir.abs();
    let a = if d.x >= d.y && d.x >= d.z {
        0
    } else if d.y >= d.z {
        1
    } else {
        2
    };
    let t = (point[a] - ray.origin[a]) / ray.dir[a];
    if !(t.is_finite() && t > 0.0) {
        return None;
    }
    [0i32, -1, 1, -2, 2, -3, 3]
        .into_iter()
        .map(|d| f32::from_bits(t.to_bits().wrapping_add_signed(d)))
        .find(|&t| ray.at(t) == point)
}

thread_local! {
    /// Each thread's buffer for a direction whose chunk the limit left unstored.
    static SPARE: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Every cell's sources and their runs (see the module docs).
#[derive(Debug)]
pub struct HitPaths {
    /// Per slot of the field, the cell's sources once found.
    cells: Box<[OnceLock<CellSources>]>,
    /// Bytes the table may take, its sources with the runs; a chunk of a run that does not
    /// fit is recorded for each call. Lowered by [`Self::settle`].
    limit_bytes: AtomicU64,
    /// Bytes kept for the sources of the cells not found yet: the bound on all sources'
    /// bytes, less those found.
    reserve_bytes: u64,
    /// Bytes the sources and the stored runs take.
    bytes: AtomicU64,
    /// Bytes the sources found take.
    source_bytes: AtomicU64,
    /// Cells whose sources are found.
    found_cells: std::sync::atomic::AtomicUsize,
    /// A chunk did not fit the limit: no more are stored.
    full: AtomicBool,
}

impl HitPaths {
    /// Most beams a field may have for its hits' paths to be kept: a word names a beam in 31
    /// bits, below the hits' codes.
    pub const MAX_BEAMS: usize = HIT_AT as usize;

    /// Most triangles a scene may have for its hits' paths to be kept: a hit's first word is
    /// its code plus the triangle, in 30 bits (below the code of an escape).
    pub const MAX_TRIANGLES: u32 = (1 << 30) - 1;

    /// An empty table for a field of `cells` cells, which may take up to `limit_bytes` with
    /// its sources, whose bytes are at most `reserve_bytes` ([`Self::source_bytes`] of the
    /// [`Self::source_bound`]): runs are stored only while the sources not yet found still
    /// fit. The slots of the cells count in the limit, as in [`Self::bytes`].
    #[must_use]
    pub fn new(cells: usize, limit_bytes: u64, reserve_bytes: u64) -> HitPaths {
        let slots = (cells * std::mem::size_of::<OnceLock<CellSources>>()) as u64;
        HitPaths {
            cells: (0..cells).map(|_| OnceLock::new()).collect(),
            limit_bytes: AtomicU64::new(limit_bytes.saturating_sub(slots)),
            reserve_bytes,
            bytes: AtomicU64::new(0),
            source_bytes: AtomicU64::new(0),
            found_cells: std::sync::atomic::AtomicUsize::new(0),
            full: AtomicBool::new(false),
        }
    }

    /// Bytes the table holds: the cells' sources and the stored runs, and the cells' slots.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
            + (self.cells.len() * std::mem::size_of::<OnceLock<CellSources>>()) as u64
    }

    /// The most sources `tr`'s cells can have, counted per cell that holds light and ungrouped
    /// triangle: its intra-cell points and every patch its bounding box covers, on either
    /// side. For the memory limit ([`Self::source_bytes`]) and for sharing the room the field
    /// leaves between these runs and the beam paths ([`Self::expected_run_bytes`]).
    #[must_use]
    pub fn source_bound(tr: &Transport<'_>) -> u64 {
        let mut sources = 0u64;
        for slot in 0..tr.layout.cells() {
            let leaf = tr.layout.leaf_of(slot);
            let bounds = tr.octree.leaf(leaf).bounds;
            for &tri in tr.octree.leaf_triangles(leaf) {
                let f = &tr.facets[tri as usize];
                if f.group.is_some() {
                    continue;
                }
                let v = f.triangle.v;
                let lo = v[0].min(v[1]).min(v[2]).max(bounds.min);
                let hi = v[0].max(v[1]).max(v[2]).min(bounds.max);
                let square = |p: Vec3| tr.patch_of(leaf, tri, p) & PATCH_SQUARE;
                let (first, last) = (square(lo), square(hi));
                let n = (tr.layout.sexels() * tr.patch_split(leaf, tri)) as u32;
                let du = u64::from((last % n).abs_diff(first % n) + 1);
                let dv = u64::from((last / n).abs_diff(first / n) + 1);
                // Each patch on every side of the planes that divide the triangle's part.
                let sides = 1u64 << tr.octree.cuts().count(leaf, tri);
                let points = tr.config.surface_samples.max(1).pow(2) as u64;
                sources += 2 * (du * dv * sides + points);
            }
        }
        sources
    }

    /// The bytes `sources` sources take before any run is stored, with `directions`
    /// directions (a slot for each [`CHUNK`] of them).
    #[must_use]
    pub fn source_bytes(sources: u64, directions: usize) -> u64 {
        let slots = directions.div_ceil(CHUNK) * std::mem::size_of::<OnceLock<Box<Chunk>>>();
        sources * (8 + 12 + slots as u64)
    }

    /// The bytes the runs of `tr`'s cells are expected to take: half the
    /// [`Self::source_bound`] (one side of each triangle lit), a hemisphere of directions each
    /// at 18 bytes (four and a half words, a direction's share of a chunk as guessed when a
    /// hit took four words and a start two), and the allocation of half the chunks. A guess,
    /// for sharing the room the field leaves between these runs and the beam paths, not a
    /// bound. With the chunks' 8-bit offsets and four-word hits, read with the room's cap
    /// lifted: scene 2's whole table, with its sources, 4.7 MB against 5.8 expected (and 1.0
    /// bound on the sources), scene 1's 32.8 against 47.9 (7.9); the Cornell box's filled the
    /// 12.9 its guess gives (11.1 and 1.8).
    #[must_use]
    pub fn expected_run_bytes(tr: &Transport<'_>) -> u64 {
        let d = tr.dirs.len() as f64;
        let run = 4.0 * (1.0 + WORDS_PER_DIRECTION) * d / 2.0 + 16.0 * (d / CHUNK as f64 / 2.0);
        (Self::source_bound(tr) / 2) * run as u64
    }

    /// The bytes the table counts against its limit: its sources and stored runs, and the
    /// reserve for the sources not found yet.
    pub(crate) fn counted_bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed) + self.reserve()
    }

    /// The bytes held for the sources not found yet: the bound less those found, and none
    /// once every cell's are (the bound read twice what scene 1's sources took).
    fn reserve(&self) -> u64 {
        if self.found_cells.load(Ordering::Relaxed) == self.cells.len() {
            return 0;
        }
        self.reserve_bytes
            .saturating_sub(self.source_bytes.load(Ordering::Relaxed))
    }

    /// Lowers the limit to what the table counts now and `headroom` more, if that is less,
    /// and returns the most bytes the table may now hold, its cells' slots with the limit:
    /// the rest of the room it was given may go to another table. Chunks beyond the limit are
    /// recorded per call, as at any limit.
    pub(crate) fn settle(&self, headroom: u64) -> u64 {
        let to = self.counted_bytes().saturating_add(headroom);
        let limit = self.limit_bytes.fetch_min(to, Ordering::Relaxed).min(to);
        limit + (self.cells.len() * std::mem::size_of::<OnceLock<CellSources>>()) as u64
    }

    /// Sources found so far, and stored runs, over all cells.
    #[must_use]
    pub fn counts(&self) -> (usize, usize) {
        self.cells
            .iter()
            .filter_map(|c| c.get())
            .fold((0, 0), |(s, r), c| {
                (
                    s + c.keys.len(),
                    r + c.runs.iter().filter(|r| r.get().is_some()).count(),
                )
            })
    }

    /// The sources of `leaf` ([`Self::run_in`]'s `cell`), found now if they were not; `None`
    /// where `leaf` holds no light.
    pub(crate) fn cell(&self, tr: &Transport<'_>, leaf: usize) -> Option<&CellSources> {
        let slot = tr.layout.slot(leaf)?;
        Some(self.cells[slot].get_or_init(|| {
            let keep = tr.paths.filter(|p| p.has_room_for_first_hits(tr));
            let (c, first) = Self::find_sources(tr, leaf, keep.is_some());
            if let (Some(paths), Some(first)) = (keep, first) {
                paths.keep_first_hits(slot, first);
            }
            self.bytes.fetch_add(c.bytes(), Ordering::Relaxed);
            self.source_bytes.fetch_add(c.bytes(), Ordering::Relaxed);
            self.found_cells.fetch_add(1, Ordering::Relaxed);
            c
        }))
    }

    /// The sources of `leaf`: every patch that a beam of the leaf meets (on an ungrouped
    /// facet), at the mean of those beams' points, and the intra-cell points of every
    /// ungrouped triangle side; with what each sub-ray of the cell's beams met, where `first`
    /// asks for it, which the beam paths keep ([`FirstHits`]).
    fn find_sources(
        tr: &Transport<'_>,
        leaf: usize,
        first: bool,
    ) -> (CellSources, Option<FirstHits>) {
        let mut found: std::collections::BTreeMap<u64, (DVec3, u32)> = Default::default();
        let mut first = first.then(|| FirstHits::new(tr));
        let nn = tr.layout.sexels() * tr.layout.sexels();
        for dir in 0..tr.layout.directions() {
            for k in 0..3 * nn {
                let beam = BeamAt {
                    dir,
                    axis: k / nn,
                    sexel: k % nn,
                };
                // The beam's hits alone (what `BeamIntersect` finds for each sub-ray, as the
                // beam paths would, without their propagation of the misses).
                for (sub, (ray, _)) in tr.beam_rays(leaf, beam).enumerate() {
                    let met = tr.beam_intersect(leaf, &ray, tr.entering(leaf), None);
                    if let Some(first) = &mut first {
                        first.set(
                            tr,
                            leaf,
                            FirstHits::sub_ray(tr, dir, k, sub),
                            met.map(|m| m.1),
                        );
                    }
                    let Some((t, tri)) = met else {
                        continue;
                    };
                    let f = &tr.facets[tri as usize];
                    if f.group.is_some() {
                        continue;
                    }
                    let a = tr.beam_arrival(leaf, beam, &ray, t, tri, DVec3::ZERO);
                    let back = ray.dir.dot(f.normal) > 0.0;
                    let e = found
                        .entry(key(tri, back, a.patch))
                        .or_insert((DVec3::ZERO, 0));
                    e.0 += a.point.as_dvec3();
                    e.1 += 1;
                }
            }
        }
        let mut sources: Vec<(u64, Vec3)> = found
            .into_iter()
            .map(|(k, (sum, count))| (k, (sum / f64::from(count)).as_vec3()))
            .collect();
        for &tri in tr.octree.leaf_triangles(leaf) {
            if tr.facets[tri as usize].group.is_some() {
                continue;
            }
            for (j, p) in Self::intra_points(tr, leaf, tri).into_iter().enumerate() {
                for back in [false, true] {
                    sources.push((key(tri, back, INTRA_POINT | j as u32), p));
                }
            }
        }
        sources.sort_by_key(|s| s.0);
        let chunks = tr.dirs.len().div_ceil(CHUNK);
        let sources = CellSources {
            keys: sources.iter().map(|s| s.0).collect(),
            points: sources.iter().map(|s| s.1).collect(),
            chunks,
            runs: (0..sources.len() * chunks)
                .map(|_| OnceLock::new())
                .collect(),
        };
        (sources, first)
    }

    /// The points intra-cell light on `tri` leaves `leaf` from: the centroids of its
    /// `surface_samples^2` sub-triangles inside the leaf, or (none inside, or one sample) the
    /// centroid of its part in the leaf; float rounding that leaves the clip empty falls back
    /// to the leaf's centre.
    #[must_use]
    pub fn intra_points(tr: &Transport<'_>, leaf: usize, tri: u32) -> Vec<Vec3> {
        let bounds = tr.octree.leaf(leaf).bounds;
        let t = &tr.facets[tri as usize].triangle;
        let m = tr.config.surface_samples;
        if m > 1 {
            let inside: Vec<Vec3> = t.sub_centroids(m).filter(|&p| bounds.contains(p)).collect();
            if !inside.is_empty() {
                return inside;
            }
        }
        vec![t
            .clipped_centroid(&bounds)
            .unwrap_or_else(|| bounds.center())]
    }

    /// The source of the beams' hits on `patch` of `tri`'s side `back` in `leaf`: its number
    /// and anchor; `None` where no beam of the leaf meets the patch or the facet is grouped.
    #[must_use]
    pub fn anchor(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        back: bool,
        patch: u32,
    ) -> Option<(u32, Vec3)> {
        let c = self.cell(tr, leaf)?;
        let i = c.find(key(tri, back, patch))?;
        Some((i as u32, c.points[i]))
    }

    /// The intra-cell sources of `tri`'s side `back` in `leaf`: the number of the first and
    /// the points, in the order of [`Self::intra_points`] (the others numbered on from the
    /// first); none for a grouped facet.
    #[must_use]
    pub fn intra_sources(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        back: bool,
    ) -> (u32, &[Vec3]) {
        let Some(c) = self.cell(tr, leaf) else {
            return (0, &[]);
        };
        let first = key(tri, back, INTRA_POINT);
        let start = c.keys.partition_point(|&k| k < first);
        let len = c.keys[start..]
            .iter()
            .take_while(|&&k| k >> 31 == first >> 31)
            .count();
        (start as u32, &c.points[start..start + len])
    }

    /// The number of sources of `leaf` (found now if they are not yet); zero for a leaf that
    /// holds no light.
    #[must_use]
    pub fn sources(&self, tr: &Transport<'_>, leaf: usize) -> usize {
        self.cell(tr, leaf).map_or(0, |c| c.keys.len())
    }

    /// A hit of unit power on source `source` of `leaf`, arriving along its side's normal:
    /// what a bin of the source makes, but for its power and incoming direction.
    #[must_use]
    pub fn source_hit(&self, tr: &Transport<'_>, leaf: usize, source: u32) -> Hit {
        let c = self
            .cell(tr, leaf)
            .expect("a source belongs to a cell that holds light");
        let k = c.keys[source as usize];
        let (tri, back, code) = ((k >> 33) as u32, (k >> 32) & 1 == 1, k as u32);
        let n = tr.facets[tri as usize].normal;
        let travel = if back { n } else { -n };
        let mut hit = tr.make_hit(tri, c.points[source as usize], travel, DVec3::ONE);
        if code & INTRA_POINT == 0 {
            let (_, axis, width) = tr.patch_box(leaf, tri, code);
            hit.footprint = Some((axis, width));
        }
        hit.source = Some(source);
        hit
    }

    /// Records the run of every source of every cell that holds light, as far as the limit
    /// allows: what the balances would do on first use, done at once.
    pub fn record_all(&self, tr: &Transport<'_>) {
        for slot in 0..tr.layout.cells() {
            let leaf = tr.layout.leaf_of(slot);
            for source in 0..self.sources(tr, leaf) as u32 {
                if self.full.load(Ordering::Relaxed) {
                    return;
                }
                let hit = self.source_hit(tr, leaf, source);
                if let Some(mut run) = self.run(tr, leaf, source) {
                    for c in 0..tr.dirs.len().div_ceil(CHUNK) {
                        run.chunk(tr, &hit, c);
                    }
                }
            }
        }
    }

    /// Records the outcome of chunk `c` of `hit`'s directions (of `leaf`, `fan` its cell's
    /// triangles as seen from the hit) in its hemisphere.
    fn record(tr: &Transport<'_>, leaf: usize, hit: &Hit, fan: Option<&Fan>, c: usize) -> Chunk {
        let dirs = tr.dirs.as_slice();
        let range = c * CHUNK..((c + 1) * CHUNK).min(dirs.len());
        // Every chunk has CHUNK + 1 starts (the last chunk's missing directions empty), so
        // that a path's place does not depend on the chunk's length.
        let mut starts = [0usize; CHUNK + 1];
        let mut steps = Vec::new();
        for (k, i) in range.clone().enumerate() {
            starts[k] = steps.len();
            if dirs[i].dot(hit.m).max(0.0) > 0.0 {
                Self::record_direction(tr, leaf, hit, fan, i, &mut steps);
            }
        }
        for start in &mut starts[range.len()..] {
            *start = steps.len();
        }
        Chunk::pack(&starts, &steps)
    }

    /// Appends the outcome of direction `i` of `hit` (of `leaf`, `fan` its cell's triangles
    /// as seen from it) to `words`: what the direction's kernel
    /// ([`Transport::trace_direction`]) sends of unit power, recorded.
    fn record_direction(
        tr: &Transport<'_>,
        leaf: usize,
        hit: &Hit,
        fan: Option<&Fan>,
        i: usize,
        words: &mut Vec<u32>,
    ) {
        let eps = 1e-5 * tr.octree.leaf(leaf).side();
        let start = words.len();
        let mut rec = Recorder {
            words,
            tally: Tally::default(),
            ray: Ray::new(hit.point, tr.dirs.as_slice()[i]),
            leaf,
            tr,
        };
        tr.trace_direction(leaf, hit, fan, eps, i, DVec3::ONE, &mut rec);
        // The last target's share is what the others leave.
        if words.len() > start && hit_code(words[start]).is_none() {
            words.pop();
            if let Some(per) = narrow(tr) {
                narrow_targets(words, start, i * per);
            }
        }
    }

    /// What sends the directions of source `source` of `leaf` where they go ([`RunRef`]);
    /// `None` where `leaf` holds no light or has no such source (a hit read from elsewhere
    /// whose number is not this table's: it is traced direction by direction instead).
    pub(crate) fn run<'a>(
        &'a self,
        tr: &Transport<'_>,
        leaf: usize,
        source: u32,
    ) -> Option<RunRef<'a>> {
        self.run_in(self.cell(tr, leaf)?, tr, leaf, source)
    }

    /// [`Self::run`] in `cell`, the sources of `leaf` ([`Self::cell`]), looked up once
    /// for many hits.
    pub(crate) fn run_in<'a>(
        &'a self,
        cell: &'a CellSources,
        tr: &Transport<'_>,
        leaf: usize,
        source: u32,
    ) -> Option<RunRef<'a>> {
        ((source as usize) < cell.keys.len()).then_some(RunRef {
            paths: self,
            cell,
            leaf,
            source: source as usize,
            narrow: narrow(tr),
            fan: None,
            last: None,
        })
    }

    /// Stores `chunk` in `slot` if it fits the limit: the stored chunk, or `None` (the limit is
    /// reached, and stays so).
    fn store<'a>(&self, slot: &'a OnceLock<Box<Chunk>>, chunk: Chunk) -> Result<&'a Chunk, Chunk> {
        let bytes = chunk.bytes();
        let before = self.bytes.fetch_add(bytes, Ordering::Relaxed);
        if before + bytes + self.reserve() > self.limit_bytes.load(Ordering::Relaxed) {
            self.bytes.fetch_sub(bytes, Ordering::Relaxed);
            self.full.store(true, Ordering::Relaxed);
            return Err(chunk);
        }
        let mut fresh = Some(Box::new(chunk));
        let stored = slot.get_or_init(|| fresh.take().expect("initialised once"));
        if fresh.is_some() {
            // Another thread stored the chunk first (the same words): count it once.
            self.bytes.fetch_sub(bytes, Ordering::Relaxed);
        }
        Ok(stored)
    }
}

/// A source's run as one hit sends it: each direction's power goes where the run's stored
/// chunk says, recorded and stored when first needed; where the limit leaves no room, the one
/// direction is recorded as it is sent (the same words: the light never depends on the limit).
pub(crate) struct RunRef<'a> {
    paths: &'a HitPaths,
    cell: &'a CellSources,
    leaf: usize,
    source: usize,
    /// [`narrow`] of the transport, read once per hit.
    narrow: Option<usize>,
    /// The cell's triangles as seen from the hit, built when a direction is first recorded.
    fan: Option<Option<Fan>>,
    /// The chunk last sent from, and its number: a hit's directions are sent in order, 24 a
    /// chunk, so the chunk's slot is read once for all of them.
    last: Option<(usize, &'a Chunk)>,
}

impl<'a> RunRef<'a> {
    fn fan(&mut self, tr: &Transport<'_>, hit: &Hit) -> Option<&Fan> {
        let leaf = self.leaf;
        self.fan
            .get_or_insert_with(|| Fan::build(tr, leaf, hit.point, hit.m, hit.triangle))
            .as_ref()
    }

    /// Chunk `c` of the run, recorded and stored now if it is not yet and fits.
    fn chunk(&mut self, tr: &Transport<'_>, hit: &Hit, c: usize) -> Option<&'a Chunk> {
        if let Some((at, chunk)) = self.last {
            if at == c {
                return Some(chunk);
            }
        }
        let cell: &'a CellSources = self.cell;
        let slot = &cell.runs[self.source * cell.chunks + c];
        let paths: &'a HitPaths = self.paths;
        let chunk = match slot.get() {
            Some(b) => Some(&**b),
            None if !paths.full.load(Ordering::Relaxed) => {
                let leaf = self.leaf;
                let chunk = HitPaths::record(tr, leaf, hit, self.fan(tr, hit), c);
                paths.store(slot, chunk).ok()
            }
            None => None,
        };
        self.last = chunk.map(|k| (c, k));
        chunk
    }

    /// Sends `power` of `hit` along direction `i` where the run says: what the direction's
    /// kernel sends, each share to f32 rounding, the last share taking what the others leave
    /// so that the shares sum to the power.
    #[inline]
    pub(crate) fn send(
        &mut self,
        tr: &Transport<'_>,
        hit: &Hit,
        i: usize,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        let at = (self.leaf, self.narrow);
        if let Some(chunk) = self.chunk(tr, hit, i / CHUNK) {
            send_path(tr, at, hit, i, chunk.get(i % CHUNK), power, out);
            return;
        }
        let leaf = self.leaf;
        let fan = self.fan(tr, hit);
        SPARE.with(|spare| match spare.try_borrow_mut() {
            Ok(mut words) => {
                words.clear();
                HitPaths::record_direction(tr, leaf, hit, fan, i, &mut words);
                send_path(tr, at, hit, i, &words, power, out);
            }
            Err(_) => {
                let mut words = Vec::new();
                HitPaths::record_direction(tr, leaf, hit, fan, i, &mut words);
                send_path(tr, at, hit, i, &words, power, out);
            }
        });
    }
}

/// Sends `power` of `hit` along direction `i` where `path` (the direction's recorded words)
/// says; `at` is the hit's leaf and [`narrow`] of the transport.
#[inline]
fn send_path(
    tr: &Transport<'_>,
    at: (usize, Option<usize>),
    hit: &Hit,
    i: usize,
    path: &[u32],
    power: DVec3,
    out: &mut impl Outlet,
) {
    let point = match (path.first().and_then(|&w| hit_code(w)), path) {
        (Some((HIT_AT, triangle)), &[_, t]) => {
            let ray = Ray::new(hit.point, tr.dirs.as_slice()[i]);
            Some((triangle, ray.at(f32::from_bits(t))))
        }
        (Some((HIT, triangle)), &[_, x, y, z]) => Some((
            triangle,
            Vec3::new(f32::from_bits(x), f32::from_bits(y), f32::from_bits(z)),
        )),
        _ => None,
    };
    if let Some((triangle, point)) = point {
        out.tally().directions_written += 1;
        out.hit(Arrival {
            triangle,
            dir: i as u32,
            point,
            power,
            patch: tr.intra_patch(at.0, triangle, point),
        });
        return;
    }
    match at.1 {
        Some(per) => send_narrow(tr, i * per, path, power, 1.0, out),
        None => send_shares(tr, path, power, 1.0, out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// An outlet that keeps every write, to compare a run's writes with tracing's.
    #[derive(Debug, Default, PartialEq)]
    struct Log {
        deposits: Vec<(usize, usize, DVec3)>,
        escapes: Vec<DVec3>,
        hits: Vec<Arrival>,
        reflected: DVec3,
        written: u64,
    }

    struct LogOutlet<'a> {
        log: &'a mut Log,
        tally: Tally,
    }

    impl Outlet for LogOutlet<'_> {
        fn tally(&mut self) -> &mut Tally {
            &mut self.tally
        }
        fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
            self.log.deposits.push((slot, index, power));
        }
        fn hit(&mut self, arrival: Arrival) {
            self.log.hits.push(arrival);
        }
        fn escape(&mut self, power: DVec3) {
            self.log.escapes.push(power);
        }
    }

    fn distribute(tr: &Transport<'_>, leaf: usize, hit: &Hit) -> Log {
        let mut log = Log::default();
        let mut out = LogOutlet {
            log: &mut log,
            tally: Tally::default(),
        };
        tr.distrib_light(leaf, hit, 0..tr.dirs.len(), &mut out);
        let (reflected, written) = (out.tally.reflected, out.tally.directions_written);
        log.reflected = reflected;
        log.written = written;
        log
    }

    fn solver(scene: &crate::Scene) -> Solver {
        let options = SolveOptions {
            directions: 48,
            sexels: 3,
            max_depth: 2,
            ..SolveOptions::default()
        };
        Solver::new(scene, options).unwrap()
    }

    #[test]
    fn a_sources_run_sends_what_tracing_sends_whatever_the_limit() {
        // The Cornell box (a closed block on a floor: hits inside the cell) and scene 1
        // (glossy, small triangles, footprints split over many sexels).
        for scene in [scenes::cornell_box(), scenes::scene1()] {
            let solver = solver(&scene);
            let base = solver.transport();
            let kept = HitPaths::new(base.layout.cells(), u64::MAX, 0);
            let unkept = HitPaths::new(base.layout.cells(), 0, 0);
            let with = |paths| Transport {
                hit_paths: paths,
                ..base
            };
            let (tr_kept, tr_unkept, tr_traced) =
                (with(Some(&kept)), with(Some(&unkept)), with(None));
            let (mut checked, mut arrivals, mut splits) = (0, 0, 0);
            for slot in (0..base.layout.cells()).step_by(3) {
                let leaf = base.layout.leaf_of(slot);
                for source in (0..kept.sources(&tr_kept, leaf) as u32).step_by(2) {
                    let hit = kept.source_hit(&tr_kept, leaf, source);
                    let stored = distribute(&tr_kept, leaf, &hit);
                    // Twice: the second reads the stored run.
                    assert_eq!(stored, distribute(&tr_kept, leaf, &hit));
                    // Where the limit keeps no run, each direction is recorded as it is sent:
                    // the same writes, to the bit.
                    let unkept_hit = Hit {
                        source: Some(source),
                        ..hit
                    };
                    assert_eq!(
                        unkept.sources(&tr_unkept, leaf),
                        kept.sources(&tr_kept, leaf)
                    );
                    assert_eq!(stored, distribute(&tr_unkept, leaf, &unkept_hit));
                    // Traced direction by direction, with f64 shares: the same targets in the
                    // same order, each share to f32 rounding.
                    let traced = distribute(&tr_traced, leaf, &hit);
                    assert_eq!(stored.hits, traced.hits);
                    assert_eq!(stored.written, traced.written);
                    assert_eq!(stored.reflected, traced.reflected);
                    assert_eq!(stored.escapes.len(), traced.escapes.len());
                    assert_eq!(stored.deposits.len(), traced.deposits.len());
                    for (a, b) in stored.deposits.iter().zip(&traced.deposits) {
                        assert_eq!((a.0, a.1), (b.0, b.1));
                        // (The last share of a direction takes what the others leave.)
                        let scale = traced.reflected.max_element();
                        assert!(
                            (a.2 - b.2).abs().max_element() <= 1e-6 * scale,
                            "{} {}",
                            a.2,
                            b.2
                        );
                    }
                    // What the run sends sums to what the hit reflects, to f64 rounding.
                    let sent: DVec3 = stored.deposits.iter().map(|d| d.2).sum::<DVec3>()
                        + stored.escapes.iter().sum::<DVec3>()
                        + stored.hits.iter().map(|h| h.power).sum::<DVec3>();
                    assert!(
                        (sent - stored.reflected).abs().max_element() < 1e-12,
                        "{sent} {}",
                        stored.reflected
                    );
                    checked += 1;
                    arrivals += usize::from(!stored.hits.is_empty());
                    splits += usize::from(stored.deposits.len() > stored.written as usize);
                }
            }
            assert!(
                checked > 50 && arrivals > 0 && splits > 0,
                "{checked} {arrivals} {splits}"
            );
            assert!(kept.counts().1 > 0);
            assert_eq!(unkept.counts().1, 0);
        }
    }

    #[test]
    fn most_hits_inside_a_cell_are_kept_as_their_ray_parameter() {
        // A hit is kept in two words where the ray from the source at the parameter gives
        // the point to the bit, in four otherwise (a point near its source, whose parameter the
        // difference of coordinates gives to a few ulps only; 537 of 6744 here); the run test
        // checks the points sent.
        let scene = scenes::cornell_box();
        let solver = solver(&scene);
        let tr = solver.transport();
        let paths = tr.hit_paths.unwrap();
        paths.record_all(&tr);
        let (mut short, mut long) = (0, 0);
        for cell in paths.cells.iter().filter_map(|c| c.get()) {
            for chunk in cell.runs.iter().filter_map(|r| r.get()) {
                for k in 0..CHUNK {
                    match chunk.get(k).first().and_then(|&w| hit_code(w)) {
                        Some((HIT_AT, _)) => short += 1,
                        Some((HIT, _)) => long += 1,
                        _ => {}
                    }
                }
            }
        }
        assert!(
            short > 100 && long * 8 < short,
            "{short} short, {long} long"
        );
    }

    #[test]
    fn a_hit_whose_source_is_not_the_tables_is_traced_not_a_panic() {
        // A hit read from another process (crate::wire) names its source by number; a number
        // this table does not have is traced from the hit's own point.
        let scene = scenes::cornell_box();
        let solver = solver(&scene);
        let tr = solver.transport();
        let paths = tr.hit_paths.unwrap();
        let leaf = tr.layout.leaf_of(0);
        let hit = paths.source_hit(&tr, leaf, 0);
        let stray = Hit {
            source: Some(paths.sources(&tr, leaf) as u32 + 5),
            ..hit
        };
        let traced = distribute(
            &Transport {
                hit_paths: None,
                ..tr
            },
            leaf,
            &stray,
        );
        assert_eq!(distribute(&tr, leaf, &stray), traced);
        assert!(traced.reflected.max_element() > 0.0);
    }

    #[test]
    fn every_patch_a_beam_meets_has_an_anchor_inside_the_patch() {
        let scene = scenes::cornell_box();
        let solver = solver(&scene);
        let tr = solver.transport();
        let paths = tr.hit_paths.unwrap();
        let nn = tr.layout.sexels() * tr.layout.sexels();
        let mut met = 0;
        for slot in 0..tr.layout.cells() {
            let leaf = tr.layout.leaf_of(slot);
            let side = tr.octree.leaf(leaf).side();
            for dir in (0..tr.layout.directions()).step_by(7) {
                for k in 0..3 * nn {
                    let beam = BeamAt {
                        dir,
                        axis: k / nn,
                        sexel: k % nn,
                    };
                    tr.beam_hits(leaf, beam, |ray, _, t, tri| {
                        let f = &tr.facets[tri as usize];
                        if f.group.is_some() {
                            return;
                        }
                        let a = tr.beam_arrival(leaf, beam, ray, t, tri, DVec3::ONE);
                        let back = ray.dir.dot(f.normal) > 0.0;
                        let (_, anchor) = paths
                            .anchor(&tr, leaf, tri, back, a.patch)
                            .expect("a patch a beam meets has a source");
                        // The mean of points of the triangle in the patch's box lies there.
                        let (b, _, _) = tr.patch_box(leaf, tri, a.patch);
                        let slack = Vec3::splat(1e-5 * side);
                        assert!(
                            anchor.cmpge(b.min - slack).all() && anchor.cmple(b.max + slack).all()
                        );
                        assert!((f.normal.dot(anchor) - f.plane_offset).abs() < 1e-5 * side);
                        met += 1;
                    });
                }
            }
        }
        assert!(met > 1000, "{met}");
    }

    #[test]
    fn the_bound_on_sources_holds_every_source_found() {
        for scene in [scenes::cornell_box(), scenes::scene1(), scenes::scene2()] {
            let solver = solver(&scene);
            let tr = solver.transport();
            let paths = tr.hit_paths.unwrap();
            let found: usize = (0..tr.layout.cells())
                .map(|s| paths.sources(&tr, tr.layout.leaf_of(s)))
                .sum();
            let bound = HitPaths::source_bound(&tr);
            assert!(
                found > 0 && found as u64 <= bound,
                "{found} sources, bound {bound}"
            );
        }
    }

    #[test]
    fn threads_that_fill_the_runs_together_send_what_one_thread_sends() {
        let scene = scenes::cornell_box();
        let solver = solver(&scene);
        let base = solver.transport();
        let serial = HitPaths::new(base.layout.cells(), u64::MAX, 0);
        let shared = HitPaths::new(base.layout.cells(), u64::MAX, 0);
        let tr_serial = Transport {
            hit_paths: Some(&serial),
            ..base
        };
        let tr_shared = Transport {
            hit_paths: Some(&shared),
            ..base
        };
        let leaves: Vec<usize> = (0..base.layout.cells())
            .step_by(5)
            .map(|s| base.layout.leaf_of(s))
            .collect();
        let run_all = |tr: &Transport<'_>, paths: &HitPaths| -> Vec<Log> {
            let mut logs = Vec::new();
            for &leaf in &leaves {
                for source in 0..paths.sources(tr, leaf) as u32 {
                    logs.push(distribute(tr, leaf, &paths.source_hit(tr, leaf, source)));
                }
            }
            logs
        };
        let expect = run_all(&tr_serial, &serial);
        let got: Vec<Vec<Log>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4)
                .map(|_| s.spawn(|| run_all(&tr_shared, &shared)))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for logs in &got {
            assert_eq!(logs, &expect);
        }
        // Each run is counted once, however many threads recorded it.
        assert_eq!(shared.bytes(), serial.bytes());
    }
}
