//! Where each beam's light goes, traced once per solve: `BeamIntersect` and `PropagateLight`
//! of paper Figure 3(a) for a beam are the same in every balance (a beam is a fixed ray, its
//! sexel and direction), only its power changes, and the kernels are linear in it.
//!
//! Owns the table of every traced beam's outcome: the triangles its sub-rays meet, and
//! otherwise the beams of the neighbouring cells its footprint is split over, with their
//! shares, or the share that leaves the root cube. A run (the beams of one cell and direction)
//! is traced the first time one of its beams is balanced, by the tracing kernel itself
//! (`Transport::trace_beam_rays` into a recording [`Outlet`]), so there is one kernel and
//! this is its memo; runs never lit are never traced. A beam's targets are kept in the narrow
//! form where the field allows (16 bits a target, as the hit paths keep theirs). It also
//! keeps, per cell, what each sub-ray of its beams meets first (`FirstHits`, one byte a
//! sub-ray), which the search for the cell's sources finds anyway ([`crate::hit_paths`]):
//! tracing a run then tests no triangle, and neither does tracing a beam again where the
//! limit left its run unstored. Written only through `OnceLock`s, so any strategy's threads
//! may fill it while they balance; knows nothing of schedules.

use crate::balance::{Arrival, BeamAt, Outlet, Transport};
use crate::budget::Tally;
use crate::geometry::Ray;
use crate::packed::Packed;
use crate::targets::{narrow, narrow_targets, send_narrow, send_shares, ESCAPE};
use glam::DVec3;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::OnceLock;

/// A step of a beam's path as traced: a deposit (`a` the beam index, `b` the share's f32
/// bits), an escape (`a` = [`ESCAPE`], `b` the share), or a hit (`a` = [`HIT`] + the sub-ray's
/// number, `b` the triangle; where the sub-ray meets it is computed again, the same float
/// operations giving the same point). Kept as words, hits first, two words each, then the
/// deposits and escapes as targets ([`crate::targets`]: narrow where the field allows, else
/// wide), the last's share what the others leave ([`encode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Step {
    a: u32,
    b: u32,
}

/// The first hit code: sub-ray numbers run below 16 x 16 (a narrow path's words lie below
/// `2^31`, a wide one's targets below it or at [`ESCAPE`]).
const HIT: u32 = u32::MAX - 1 - 256;

impl Step {
    fn is_hit(self) -> bool {
        is_hit(self.a)
    }
}

/// Whether a step's first word is a hit's.
#[inline]
fn is_hit(a: u32) -> bool {
    (HIT..ESCAPE).contains(&a)
}

/// An outlet that records what the tracing kernel sends instead of sending it: traced with
/// unit power, each deposit's power is its share of the beam.
struct Recorder<'a> {
    steps: &'a mut Vec<Step>,
    /// Counts the sub-rays the kernel books; nothing else of it is touched.
    tally: Tally,
}

impl Outlet for Recorder<'_> {
    fn tally(&mut self) -> &mut Tally {
        &mut self.tally
    }

    fn deposit(&mut self, _slot: usize, index: usize, power: DVec3) {
        self.steps.push(Step {
            a: index as u32,
            b: (power.x as f32).to_bits(),
        });
    }

    fn hit(&mut self, _arrival: Arrival) {
        unreachable!("a beam's hits are recorded by the hit callback");
    }

    fn escape(&mut self, power: DVec3) {
        self.steps.push(Step {
            a: ESCAPE,
            b: (power.x as f32).to_bits(),
        });
    }
}

/// Bytes per beam the estimate of [`BeamPaths::estimate_bytes`] assumes: the start index and
/// three steps (the built-in scenes at default settings take 2.1 to 2.5: a hit takes one, a
/// footprint one per sexel it covers). An upper guess: a start now takes one or two bytes
/// where a run's words fit 8 or 16 bits, a beam's last share none, a narrow target two, and a
/// sub-ray's first hit one (scene 2a: 15 bytes a traced beam in all).
const ESTIMATE_PER_BEAM: u64 = 4 + 3 * 8;

/// Appends the words of a beam's `steps` (hits first) to `words`: two a step, but one for the
/// last where it is not a hit.
fn encode(steps: &[Step], words: &mut Vec<u32>) {
    for (j, s) in steps.iter().enumerate() {
        words.push(s.a);
        if s.is_hit() || j + 1 < steps.len() {
            words.push(s.b);
        }
    }
}

/// The traced beams of one cell and direction: each beam's words ([`encode`]), list `k` beam
/// `k` of the run.
type Run = Packed;

/// Each thread's buffers for the path of a beam whose run the limit left unstored: its steps
/// as traced and its words.
struct Spare {
    steps: Vec<Step>,
    words: Vec<u32>,
}

thread_local! {
    static SPARE: std::cell::RefCell<Spare> = const {
        std::cell::RefCell::new(Spare {
            steps: Vec::new(),
            words: Vec::new(),
        })
    };
}

/// Every beam's path through its cell, traced on first use (see the module docs).
#[derive(Debug)]
pub struct BeamPaths {
    /// Per (direction, slot), in the field's order, the run once traced.
    runs: Box<[OnceLock<Run>]>,
    /// Bytes the runs may take; once a run does not fit, beams of runs not stored are traced
    /// one at a time, each time they are balanced (until [`Self::raise_limit`]).
    limit_bytes: AtomicU64,
    /// Bytes the traced runs take.
    bytes: AtomicU64,
    /// A run did not fit the limit: the rest are traced beam by beam, per call.
    full: AtomicBool,
    /// Per slot, once every beam of its cell was tested against the cell's triangles (by the
    /// search for the cell's sources, [`crate::hit_paths`]), what each sub-ray met
    /// ([`FirstHits`]). Tracing then reads it instead of testing again.
    first_hits: Box<[OnceLock<FirstHits>]>,
}

/// What `BeamIntersect` found for each sub-ray of a cell's beams, one byte each, numbered by
/// [`FirstHits::sub_ray`]: [`FirstHits::MISS`] where it meets no triangle of the cell, else
/// one more than the position in the leaf's list of the nearest triangle it meets, or
/// [`FirstHits::FAR`] where that position does not fit a byte.
#[derive(Debug)]
pub(crate) struct FirstHits(Box<[u8]>);

impl FirstHits {
    /// The code of a sub-ray that meets no triangle of its cell.
    pub(crate) const MISS: u8 = 0;
    /// The code of a sub-ray whose triangle lies past position 253 of the leaf's list.
    pub(crate) const FAR: u8 = u8::MAX;

    /// No sub-ray's outcome known yet, for `tr`'s cells.
    pub(crate) fn new(tr: &Transport<'_>) -> FirstHits {
        FirstHits(vec![Self::FAR; Self::sub_ray(tr, tr.layout.directions(), 0, 0)].into())
    }

    /// The number of sub-ray `sub` of beam `k` (its number among the `3 N^2` of a cell and
    /// direction) of direction `d`, for `tr`'s layout and `beam_rays`.
    #[inline]
    pub(crate) fn sub_ray(tr: &Transport<'_>, d: usize, k: usize, sub: usize) -> usize {
        let rays = tr.config.beam_rays.max(1);
        (d * tr.layout.beams_per_cell_direction() + k) * rays * rays + sub
    }

    /// Records what sub-ray `i` of `leaf` met: `triangle`, or nothing.
    pub(crate) fn set(&mut self, tr: &Transport<'_>, leaf: usize, i: usize, triangle: Option<u32>) {
        self.0[i] = match triangle {
            None => Self::MISS,
            Some(tri) => {
                let list = tr.octree.leaf_triangles(leaf);
                match list.binary_search(&tri) {
                    Ok(pos) if pos + 1 < Self::FAR as usize => (pos + 1) as u8,
                    _ => Self::FAR,
                }
            }
        };
    }

    /// What sub-ray `i` of `leaf` meets: `Some(None)` nothing, `Some(Some(triangle))` that
    /// triangle first; `None` where it is not known (it is then tested).
    #[inline]
    fn get(&self, tr: &Transport<'_>, leaf: usize, i: usize) -> Option<Option<u32>> {
        match self.0[i] {
            Self::MISS => Some(None),
            Self::FAR => None,
            c => Some(Some(tr.octree.leaf_triangles(leaf)[c as usize - 1])),
        }
    }

    fn bytes(&self) -> u64 {
        self.0.len() as u64
    }

    /// The bytes of one cell's first hits for `tr`.
    fn bytes_for(tr: &Transport<'_>) -> u64 {
        Self::sub_ray(tr, tr.layout.directions(), 0, 0) as u64
    }
}

impl BeamPaths {
    /// Most beams a field may have for its paths to be kept: a step names its beam in 32 bits.
    pub const MAX_BEAMS: usize = HIT as usize;

    /// An empty table for `tr`'s field, which may take up to `limit_bytes` ([`Self::bytes`]:
    /// its runs and the slots of all of them); `None` for a field of more than
    /// [`Self::MAX_BEAMS`] beams (its beams are traced each time).
    #[must_use]
    pub fn new(tr: &Transport<'_>, limit_bytes: u64) -> Option<BeamPaths> {
        if tr.layout.len() > Self::MAX_BEAMS {
            return None;
        }
        let runs = tr.layout.directions() * tr.layout.cells();
        let slots = (runs * std::mem::size_of::<OnceLock<Run>>()) as u64;
        Some(BeamPaths {
            runs: (0..runs).map(|_| OnceLock::new()).collect(),
            limit_bytes: AtomicU64::new(limit_bytes.saturating_sub(slots)),
            bytes: AtomicU64::new(0),
            full: AtomicBool::new(false),
            first_hits: (0..tr.layout.cells()).map(|_| OnceLock::new()).collect(),
        })
    }

    /// Raises the limit to `limit_bytes` (counted as in [`Self::new`], with the slots), if that
    /// is more: a table that was full stores runs again. For room another table turned out
    /// not to need ([`crate::Solver`] settles the room of its tables once they stop growing).
    pub(crate) fn raise_limit(&self, limit_bytes: u64) {
        let slots = (self.runs.len() * std::mem::size_of::<OnceLock<Run>>()) as u64;
        let limit = limit_bytes.saturating_sub(slots);
        if limit > self.limit_bytes.fetch_max(limit, Ordering::Relaxed) {
            self.full.store(false, Ordering::Relaxed);
        }
    }

    /// Whether the limit leaves room for one more cell's first hits for `tr` now: else they
    /// are not made at all (with many sub-rays a beam they can outweigh the field).
    pub(crate) fn has_room_for_first_hits(&self, tr: &Transport<'_>) -> bool {
        let bytes = FirstHits::bytes_for(tr);
        self.bytes.load(Ordering::Relaxed) + bytes <= self.limit_bytes.load(Ordering::Relaxed)
    }

    /// Keeps `hits`, the first hits of `slot`'s cell, where the limit leaves room for them
    /// (counted with the runs); without them its beams are tested as before, with the same
    /// outcome.
    pub(crate) fn keep_first_hits(&self, slot: usize, hits: FirstHits) {
        let bytes = hits.bytes();
        let before = self.bytes.fetch_add(bytes, Ordering::Relaxed);
        if before + bytes > self.limit_bytes.load(Ordering::Relaxed)
            || self.first_hits[slot].set(hits).is_err()
        {
            self.bytes.fetch_sub(bytes, Ordering::Relaxed);
        }
    }

    /// The limit on the runs' bytes (without the slots).
    #[cfg(test)]
    pub(crate) fn limit_bytes(&self) -> u64 {
        self.limit_bytes.load(Ordering::Relaxed)
    }

    /// The bytes every cell's first hits take for `tr` (a byte a sub-ray): what the search for
    /// the cells' sources keeps, within the limit, so that no trace of a beam tests a triangle
    /// again. Tables that room shares should keep it for them: where the runs do not all fit,
    /// each run left unstored is traced again in every balance, and then the first hits save
    /// the test of every sub-ray in each (scene 1: 12% of the instructions of its serial solve).
    #[must_use]
    pub(crate) fn first_hit_bytes(tr: &Transport<'_>) -> u64 {
        tr.layout.cells() as u64 * FirstHits::bytes_for(tr)
    }

    /// The bytes the slots of `tr`'s runs take, whatever the limit ([`Self::bytes`] counts
    /// them; [`Self::new`] takes them from its limit).
    #[must_use]
    pub fn slot_bytes(tr: &Transport<'_>) -> u64 {
        (tr.layout.directions() * tr.layout.cells() * std::mem::size_of::<OnceLock<Run>>()) as u64
    }

    /// The bytes the table of a field of `beams` beams is estimated to take, for the memory
    /// limit before it is built (the runs stay within the limit they are given, but for the
    /// run each thread may be storing at the moment it is reached).
    #[must_use]
    pub fn estimate_bytes(beams: usize) -> u64 {
        beams as u64 * ESTIMATE_PER_BEAM
    }

    /// Bytes the table holds: its traced runs and the slots of the others.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
            + (self.runs.len() * std::mem::size_of::<OnceLock<Run>>()) as u64
    }

    /// Runs (cell and direction) traced so far, of all.
    #[must_use]
    pub fn traced(&self) -> (usize, usize) {
        let done = self.runs.iter().filter(|r| r.get().is_some()).count();
        (done, self.runs.len())
    }

    /// Records the path of `beam` of `leaf` onto `words` ([`encode`]; `steps` is scratch; `tr`
    /// must have no paths of its own, or must be tracing them); `first` are the cell's first
    /// hits, where kept; its targets narrow where `narrow` is the transport's [`narrow`] (a
    /// path to store), wide where it is `None` (a path sent at once: narrowing would cost more
    /// than it saves).
    fn trace_path(
        tr: &Transport<'_>,
        leaf: usize,
        beam: BeamAt,
        first: Option<&FirstHits>,
        narrow: Option<usize>,
        steps: &mut Vec<Step>,
        words: &mut Vec<u32>,
    ) {
        steps.clear();
        let mut recorder = Recorder {
            steps,
            tally: Tally::default(),
        };
        let k = beam.axis * tr.layout.sexels() * tr.layout.sexels() + beam.sexel;
        let known = |sub: usize| first?.get(tr, leaf, FirstHits::sub_ray(tr, beam.dir, k, sub));
        tr.trace_beam_rays(
            leaf,
            beam,
            DVec3::ONE,
            &mut recorder,
            known,
            |rec, sub, _ray, _t, tri, _share| {
                rec.steps.push(Step {
                    a: HIT + sub as u32,
                    b: tri,
                });
            },
        );
        // Hits first (a stable sort keeps each kind's order): then the last step of a beam
        // carries a share, and replay gives it what the others leave, so the shares sum to
        // the beam exactly.
        steps.sort_by_key(|s| !s.is_hit());
        let start = words.len();
        encode(steps, words);
        let targets = start + 2 * steps.iter().filter(|s| s.is_hit()).count();
        if let Some(per) = narrow {
            if words.len() > targets {
                narrow_targets(words, targets, beam.dir * per);
            }
        }
    }

    /// Traces the beams of `slot`'s cell in direction `d`.
    fn trace_run(&self, tr: &Transport<'_>, slot: usize, d: usize) -> Run {
        let layout = tr.layout;
        let leaf = layout.leaf_of(slot);
        let nn = layout.sexels() * layout.sexels();
        let per_direction = layout.beams_per_cell_direction();
        let mut starts = Vec::with_capacity(per_direction + 1);
        let mut words = Vec::with_capacity(per_direction * 5);
        let mut steps = Vec::new();
        let (first, narrow) = (self.first_hits[slot].get(), narrow(tr));
        for k in 0..per_direction {
            starts.push(words.len());
            let beam = BeamAt {
                dir: d,
                axis: k / nn,
                sexel: k % nn,
            };
            Self::trace_path(tr, leaf, beam, first, narrow, &mut steps, &mut words);
        }
        starts.push(words.len());
        Packed::pack(&starts, &words)
    }

    /// The stored run of `slot` and `d`, traced and stored now if it is not yet; `None` once
    /// the limit has left no room for a run (the caller then traces the one beam it needs).
    #[inline]
    fn stored_run(&self, tr: &Transport<'_>, slot: usize, d: usize) -> Option<&Run> {
        let cell = &self.runs[d * tr.layout.cells() + slot];
        if let Some(run) = cell.get() {
            return Some(run);
        }
        if self.full.load(Ordering::Relaxed) {
            return None;
        }
        let run = self.trace_run(tr, slot, d);
        let bytes = run.bytes();
        let before = self.bytes.fetch_add(bytes, Ordering::Relaxed);
        if before + bytes > self.limit_bytes.load(Ordering::Relaxed) {
            self.bytes.fetch_sub(bytes, Ordering::Relaxed);
            self.full.store(true, Ordering::Relaxed);
            return None;
        }
        let mut fresh = Some(run);
        let stored = cell.get_or_init(|| fresh.take().expect("initialised once"));
        if fresh.is_some() {
            // Another thread stored the run first (the same steps): count it once.
            self.bytes.fetch_sub(bytes, Ordering::Relaxed);
        }
        Some(stored)
    }

    /// Calls `f` with the steps of `beam` of `leaf` and the [`narrow`] form its targets are in:
    /// from its stored run, or, where the limit leaves no room for the run, traced for this call
    /// alone, its targets wide (the same steps: the light never depends on the limit).
    #[inline]
    fn with_path<R>(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        beam: BeamAt,
        f: impl FnOnce(&[u32], Option<usize>) -> R,
    ) -> R {
        // Beams are balanced only in cells that hold light: every such leaf has a slot.
        let slot = tr
            .layout
            .slot(leaf)
            .expect("a traced beam's leaf holds light");
        let first = self.first_hits[slot].get();
        match self.stored_run(tr, slot, beam.dir) {
            Some(run) => {
                let k = tr.layout.beams_per_cell_direction() / 3;
                f(run.get(beam.axis * k + beam.sexel), narrow(tr))
            }
            None => SPARE.with(|spare| match spare.try_borrow_mut() {
                // The thread's reused buffers: a run beyond the limit costs its tracing, not an
                // allocation per beam (tests/no_alloc.rs).
                Ok(mut spare) => {
                    let Spare { steps, words } = &mut *spare;
                    words.clear();
                    Self::trace_path(tr, leaf, beam, first, None, steps, words);
                    f(words, None)
                }
                // Called again from inside `f`: buffers of its own.
                Err(_) => {
                    let mut words = Vec::new();
                    Self::trace_path(tr, leaf, beam, first, None, &mut Vec::new(), &mut words);
                    f(&words, None)
                }
            }),
        }
    }

    /// Traces every run not traced yet (as far as the limit allows): what the balances would
    /// do on first use, done at once, for a solve whose balances should allocate nothing.
    pub fn trace_all(&self, tr: &Transport<'_>) {
        for d in 0..tr.layout.directions() {
            for slot in 0..tr.layout.cells() {
                if self.stored_run(tr, slot, d).is_none() {
                    return;
                }
            }
        }
    }

    /// Each triangle the sub-rays of `beam` (of `leaf`) meet, to `f`: the sub-ray, its width,
    /// the ray parameter and the triangle.
    pub fn hits(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        beam: BeamAt,
        mut f: impl FnMut(&Ray, f32, f32, u32),
    ) {
        self.with_path(tr, leaf, beam, |path, _| {
            for s in path.chunks_exact(2) {
                if !is_hit(s[0]) {
                    break;
                }
                let (ray, width) = tr.beam_ray(leaf, beam, (s[0] - HIT) as usize);
                f(&ray, width, tr.hit_t(&ray, s[1]), s[1]);
            }
        });
    }

    /// Sends beam `beam` of `leaf`, of power `power`, where the table says it goes: what
    /// `Transport::trace_beam_rays` sends, each share to f32 rounding, the last share taking
    /// what the others leave so that the shares sum to the beam's power.
    #[inline]
    pub fn replay(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        beam: BeamAt,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        self.with_path(tr, leaf, beam, |path, narrow| {
            Self::send(tr, leaf, beam, path, narrow, power, out);
        });
    }

    /// [`Self::replay`] of one beam's steps, its targets in the `narrow` form given.
    #[inline]
    fn send(
        tr: &Transport<'_>,
        leaf: usize,
        beam: BeamAt,
        path: &[u32],
        narrow: Option<usize>,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        let k = tr.config.beam_rays.max(1);
        out.tally().beams += (k * k) as u64;
        let sub_share = 1.0 / (k * k) as f64;
        let share = power * sub_share;
        let mut left = 1.0f64;
        let mut i = 0;
        while i + 1 < path.len() && is_hit(path[i]) {
            let (ray, _) = tr.beam_ray(leaf, beam, (path[i] - HIT) as usize);
            let tri = path[i + 1];
            let t = tr.hit_t(&ray, tri);
            out.hit(tr.beam_arrival(leaf, beam, &ray, t, tri, share));
            left -= sub_share;
            i += 2;
        }
        match narrow {
            Some(per) => send_narrow(tr, beam.dir * per, &path[i..], power, left, out),
            None => send_shares(tr, &path[i..], power, left, out),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// An outlet that keeps every write, to compare the traced and the replayed beam (and
    /// the two forms of targets, [`crate::targets`]).
    #[derive(Default)]
    pub(crate) struct Log {
        pub(crate) tally: Tally,
        pub(crate) deposits: Vec<(usize, usize, DVec3)>,
        pub(crate) escapes: Vec<DVec3>,
        pub(crate) hits: Vec<Arrival>,
    }

    impl Outlet for Log {
        fn tally(&mut self) -> &mut Tally {
            &mut self.tally
        }
        fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
            self.deposits.push((slot, index, power));
        }
        fn hit(&mut self, arrival: Arrival) {
            self.hits.push(arrival);
        }
        fn escape(&mut self, power: DVec3) {
            self.escapes.push(power);
        }
    }

    #[test]
    fn runs_traced_from_the_first_hits_are_the_runs_traced_without() {
        // Two sub-rays a beam, small cells: hits, misses and footprints in every run.
        let options = SolveOptions {
            directions: 48,
            sexels: 3,
            max_depth: 3,
            beam_rays: 2,
            ..SolveOptions::default()
        };
        let solver = Solver::new(&scenes::cornell_box(), options).unwrap();
        let tr = solver.transport();
        let layout = tr.layout;
        let hit_paths = solver.hit_paths().unwrap();
        let kept = solver.beam_paths().unwrap();
        let (mut hits, mut misses) = (0, 0);
        for slot in 0..layout.cells() {
            // The search for the cell's sources keeps what its sub-rays met.
            hit_paths.cell(&tr, layout.leaf_of(slot)).unwrap();
            let first = kept.first_hits[slot]
                .get()
                .expect("the cell's first hits kept");
            for &c in first.0.iter() {
                match c {
                    FirstHits::MISS => misses += 1,
                    FirstHits::FAR => panic!("a short list's position not kept"),
                    _ => hits += 1,
                }
            }
        }
        assert!(hits > 1000 && misses > 1000, "{hits} hits, {misses} misses");
        // The same runs traced by a table that has no first hits, testing every sub-ray.
        let mut bare = solver.transport();
        bare.paths = None;
        let fresh = BeamPaths::new(&bare, u64::MAX).unwrap();
        let beams = layout.beams_per_cell_direction();
        for slot in 0..layout.cells() {
            for d in 0..layout.directions() {
                let (a, b) = (
                    kept.trace_run(&bare, slot, d),
                    fresh.trace_run(&bare, slot, d),
                );
                for k in 0..beams {
                    assert_eq!(a.get(k), b.get(k), "slot {slot}, direction {d}, beam {k}");
                }
            }
        }
    }

    #[test]
    fn replayed_beams_send_what_traced_beams_send_and_conserve_their_power() {
        for beam_rays in [1, 2] {
            let options = SolveOptions {
                directions: 48,
                sexels: 3,
                max_depth: 2,
                beam_rays,
                ..SolveOptions::default()
            };
            let solver = Solver::new(&scenes::cornell_box(), options).unwrap();
            let mut tr = solver.transport();
            tr.paths = None;
            // One table that keeps every run, one that keeps none (each traced per call).
            let paths = BeamPaths::new(&tr, u64::MAX).unwrap();
            let unkept = BeamPaths::new(&tr, 0).unwrap();
            let layout = tr.layout;
            let nn = layout.sexels() * layout.sexels();
            let power = DVec3::new(0.3, 1.7, 2.9);
            let (mut hits, mut splits, mut escapes) = (0, 0, 0);
            for slot in 0..layout.cells() {
                let leaf = layout.leaf_of(slot);
                for d in (0..layout.directions()).step_by(5) {
                    for k in (0..layout.beams_per_cell_direction()).step_by(2) {
                        let beam = BeamAt {
                            dir: d,
                            axis: k / nn,
                            sexel: k % nn,
                        };
                        let (mut traced, mut replayed) = (Log::default(), Log::default());
                        tr.trace_beam(leaf, beam, power, &mut traced);
                        paths.replay(&tr, leaf, beam, power, &mut replayed);
                        // Twice: the second reads the stored run.
                        let mut again = Log::default();
                        paths.replay(&tr, leaf, beam, power, &mut again);
                        let mut fresh = Log::default();
                        unkept.replay(&tr, leaf, beam, power, &mut fresh);
                        for other in [&again, &fresh] {
                            assert_eq!(replayed.deposits, other.deposits);
                            assert_eq!(replayed.escapes, other.escapes);
                            assert_eq!(replayed.hits, other.hits);
                        }
                        assert_eq!(traced.hits, replayed.hits);
                        assert_eq!(traced.tally.beams, replayed.tally.beams);
                        assert_eq!(traced.deposits.len(), replayed.deposits.len());
                        for (a, b) in traced.deposits.iter().zip(&replayed.deposits) {
                            assert_eq!((a.0, a.1), (b.0, b.1));
                            // The same share to f32 rounding of the share itself.
                            assert!((a.2 - b.2).abs().max_element() <= 1e-6 * power.z);
                        }
                        assert_eq!(traced.escapes.len(), replayed.escapes.len());
                        // The replay's writes sum to the beam to f64 rounding.
                        let sent: DVec3 = replayed.deposits.iter().map(|w| w.2).sum::<DVec3>()
                            + replayed.escapes.iter().sum::<DVec3>()
                            + replayed.hits.iter().map(|h| h.power).sum::<DVec3>();
                        assert!((sent - power).abs().max_element() < 1e-12, "{sent} {power}");
                        hits += (!replayed.hits.is_empty()) as usize;
                        splits += (replayed.deposits.len() > 1) as usize;
                        escapes += (!replayed.escapes.is_empty()) as usize;
                    }
                }
            }
            // The sample holds every kind of path; the limit kept the one table empty.
            assert!(hits > 0 && splits > 0, "{hits} {splits} {escapes}");
            assert!(paths.traced().0 > 0);
            assert_eq!(unkept.traced().0, 0);
        }
    }
}
