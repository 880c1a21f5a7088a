//! `DirectionOwnership`: the paper's scheme (section 6, Figure 7), with ownership dealt in
//! chunks.
//!
//! The field is direction-major, so the beams of a contiguous range of directions are one
//! contiguous run of it: whoever holds a range writes its run with no lock. The directions are
//! cut into chunks (contiguous ranges, [`DirectionOwnership::chunks`] of them), and in each
//! phase the threads take chunks from a shared counter, owning each chunk for the phase: one at
//! a time, heaviest first by a cheap estimate of the phase's work in it (`claim_order`), so the
//! last chunks taken, on which the other threads wait, are light ones; a lone thread takes
//! several at a time, in index order, in phase 2.
//! Phase 1: intersect the chunk's beams of the cell, propagate misses (they stay in the chunk's
//! directions) and merge the beams' hits into the chunk's bins, per patch (the paper's
//! intersection buffer; it holds at most a bin per patch and side, so it never fills). Then a
//! barrier, and phase 2: the bins of every chunk, merged in chunk order, are the first
//! generation, each of its hits distributed into each chunk's directions, normalised without
//! knowing other directions (the Pu bound with `UpperBound`; with `Exact` the hit's scale was
//! computed once when it was made). Intra-cell inter-reflection runs the same phase 2 on each
//! later generation of merged arrivals.
//!
//! The paper gives each processor one fixed set of directions. That balances phase 2 (every
//! hit goes to every direction) but not phase 1, whose work is the cell's pending beams, which
//! a directional light or a mirror puts into a few directions only. Chunks taken dynamically
//! balance both. A lone thread owns every chunk and takes each hit of phase 2 over all of them
//! in one pass, so on one processor the scheme is the paper's reorganised serial computation.
//!
//! Determinism: every beam of direction d is written by one thread per phase, in one order (the
//! cell's misses in beam order, then every hit's contribution in the order of the merged
//! bins), and the bookkeeping is kept per direction and merged in direction order. So the
//! budget, the field and the image are bit-identical for every number of threads at one chunk
//! count (a test checks it).

use crate::claim_order::ClaimOrder;
use crate::drain;
use crate::phase::{self, Clocked};
use crate::{ParallelError, RunStats, Strategy, ThreadStats};
use crossbeam_utils::CachePadded;
use fiat_core::glam::{DVec3, Vec3};
use fiat_core::kernel::{
    distribute_ready, run_dirs, DirectionRun, Hit, HitBins, Scratch, Tally, Transport,
};
use parking_lot::{Mutex, MutexGuard};
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Per-thread state, kept across cells.
#[derive(Debug, Default)]
struct Worker {
    stats: ThreadStats,
    phase_busy: Duration,
}

impl Clocked for Worker {
    fn clock(&mut self) -> (&mut ThreadStats, &mut Duration) {
        (&mut self.stats, &mut self.phase_busy)
    }
}

/// A chunk of directions: its run of the field, its books and its arrivals.
type Chunk<'p> = DirectionRun<'p>;

/// (beams, hits, directions written) booked so far on a chunk: what a thread adds to its
/// counters for the work it did on it.
fn counters(c: &Chunk<'_>) -> [u64; 3] {
    let t = &c.tally;
    [t.beams, t.hits, t.directions_written]
}

/// The paper's direction-ownership scheme on a pool of `threads` workers started once.
#[derive(Debug)]
pub struct DirectionOwnership {
    threads: usize,
    /// Chunks the directions are cut into (at most one per direction). As many as threads is
    /// the paper's fixed ownership; more balance the load of phase 1. The count, not the
    /// threads, decides the order of every sum: results are bit-identical across thread counts
    /// at one chunk count.
    pub chunks: usize,
    pool: Arc<rayon::ThreadPool>,
    workers: Vec<Worker>,
    /// Books of each chunk, kept across cells.
    tallies: Vec<CachePadded<Tally>>,
    bins: Vec<CachePadded<HitBins>>,
    order: ClaimOrder,
    /// Phase 1's work in each chunk at each cell's last balance (the sub-rays it traced; slot
    /// by slot, [`DirectionOwnership::chunks`] a slot; [`UNKNOWN`] before a cell's first): the
    /// estimate that cell's next balance claims by. Counting the pending beams instead took
    /// the driving thread 15-20 ms of scene 2's 0.4 s of cells at two threads: it reads every
    /// beam of the cell, the phase's threads then read them again. An estimate only: the claim
    /// order changes no result.
    history: Vec<u64>,
    barriers: u64,
}

/// A slot's [`DirectionOwnership`] history before its first balance.
const UNKNOWN: u64 = u64::MAX;

impl DirectionOwnership {
    /// Default of [`DirectionOwnership::chunks`].
    pub const DEFAULT_CHUNKS: usize = 32;

    /// A pool of `threads` workers (0: one per core; at most [`crate::max_threads`]).
    pub fn new(threads: usize) -> Result<Self, ParallelError> {
        Ok(Self::with_pool(crate::pool(threads, "direction")?))
    }

    /// On the caller's `pool`, as many workers as it has threads: share one pool between a
    /// solve, shading ([`crate::shading::RayonShade::with_pool`]) and the caller's own work.
    ///
    /// ```
    /// use fiat_parallel::{rayon, DirectionOwnership, Strategy};
    /// use std::sync::Arc;
    /// let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
    /// let strategy = DirectionOwnership::with_pool(Arc::clone(&pool));
    /// assert_eq!(strategy.threads(), 2);
    /// assert!(Arc::ptr_eq(strategy.pool(), &pool));
    /// ```
    #[must_use]
    pub fn with_pool(pool: Arc<rayon::ThreadPool>) -> Self {
        let threads = pool.current_num_threads();
        DirectionOwnership {
            threads,
            chunks: Self::DEFAULT_CHUNKS,
            pool,
            workers: (0..threads).map(|_| Worker::default()).collect(),
            tallies: Vec::new(),
            bins: Vec::new(),
            order: ClaimOrder::default(),
            history: Vec::new(),
            barriers: 0,
        }
    }

    /// The pool the strategy runs on, to share with shading or other work.
    #[must_use]
    pub fn pool(&self) -> &Arc<rayon::ThreadPool> {
        &self.pool
    }

    /// [`DirectionOwnership::new`]: results bit-identical for any thread count. (The name is
    /// from when a smaller hit buffer could be chosen, which made them differ in rounding.)
    pub fn deterministic(threads: usize) -> Result<Self, ParallelError> {
        Self::new(threads)
    }

    /// Chunks for `dirs` directions.
    fn chunk_count(&self, dirs: usize) -> usize {
        self.chunks.clamp(1, dirs)
    }
}

/// Chunks a lone thread takes at a time in phase 2 (each hit over all of them in one pass);
/// several threads take one at a time in both phases. All 32 at once touched every chunk's
/// books for every hit: cachegrind counted 12.9 M L1 data misses against the serial solver's
/// 3.1 M on scene 3a (3.4 M with 8), and it ran 1-3.5% slower than serial; 8 at a time ran
/// 3-9% faster (two interleaved runs of 5), with the hit's setup done 4 times instead of 32.
/// Claims that shrink with what is left (8, 6, 4, ... of 32) on two threads did 2% fewer
/// instructions (callgrind, scene 2a: 18.05 G against 18.41 G) but ran slower (three
/// interleaved pairs of 5 repeats: 0.871 / 0.876 / 0.915 s against 0.844 / 0.800 / 0.876 s
/// one at a time).
const SOLO_CLAIM: usize = 8;

/// Takes the next claim of up to `size` of `len` chunks from `next`: a range of chunk
/// indices, or `None` when every chunk is taken.
fn take(next: &AtomicUsize, len: usize, size: usize) -> Option<Range<usize>> {
    let start = next.fetch_add(size, Ordering::Relaxed);
    (start < len).then(|| start..(start + size).min(len))
}

/// A claim's chunks, locked (never contended: the counter hands each chunk to one thread).
type Claimed<'g, 'p> = [MutexGuard<'g, Chunk<'p>>];

/// How the chunks of a phase are claimed: how many at a time, and in which order.
#[derive(Clone, Copy)]
enum Claims<'o> {
    /// Runs of `size` consecutive chunks, in index order (a lone thread).
    Runs(usize),
    /// One chunk at a time, in this order (several threads: heaviest first).
    Each(&'o [usize]),
}

/// Runs `f` on every chunk, the threads taking claims from a shared counter; one barrier.
/// Each thread's counters get the work booked on the chunks it took.
fn claim_phase<'p>(
    pool: &rayon::ThreadPool,
    chunks: &[CachePadded<Mutex<Chunk<'p>>>],
    workers: &mut [Worker],
    claims: Claims<'_>,
    f: &(dyn for<'g> Fn(&mut Claimed<'g, 'p>) + Sync),
) {
    let next = AtomicUsize::new(0);
    let size = match claims {
        Claims::Runs(size) => size,
        Claims::Each(order) => {
            debug_assert_eq!(order.len(), chunks.len());
            1
        }
    };
    let mut units = vec![(); workers.len()];
    phase::run(pool, &mut units, workers, &|_, _, w| {
        let mut guards = Vec::new();
        let mut before = Vec::new();
        while let Some(range) = take(&next, chunks.len(), size) {
            guards.clear();
            match claims {
                Claims::Runs(_) => guards.extend(chunks[range].iter().map(|c| c.lock())),
                Claims::Each(order) => {
                    guards.extend(order[range].iter().map(|&c| chunks[c].lock()))
                }
            }
            before.clear();
            before.extend(guards.iter().map(|c| counters(c)));
            f(&mut guards);
            for (c, b) in guards.iter().zip(&before) {
                let a = counters(c);
                w.stats.beams += a[0] - b[0];
                w.stats.hits += a[1] - b[1];
                w.stats.directions_written += a[2] - b[2];
            }
        }
    });
}

/// Merges the per-direction arrivals into `into`, in direction order.
fn gather_bins(chunks: &mut [CachePadded<Mutex<Chunk<'_>>>], into: &mut HitBins) {
    for c in chunks.iter_mut() {
        let b = &mut c.get_mut().bins;
        into.absorb(b);
        b.clear();
    }
}

/// Phase 2 of `hits` over every chunk, as one claimed phase: on several threads one chunk a
/// claim, the chunks with most directions above the hits' horizons first (`order` is the
/// storage); [`SOLO_CLAIM`] at a time on one. On one thread, taking chunks one at a time redid
/// each hit's setup for each of the 32 chunks: 1.8% more instructions than the serial solver
/// (callgrind, scene 2a).
fn spread(
    pool: &rayon::ThreadPool,
    tr: &Transport<'_>,
    leaf: usize,
    chunks: &[CachePadded<Mutex<Chunk<'_>>>],
    workers: &mut [Worker],
    order: &mut ClaimOrder,
    hits: &[Hit],
) {
    let claims = if workers.len() == 1 {
        Claims::Runs(SOLO_CLAIM)
    } else {
        let count = chunks.len();
        let dirs = tr.dirs.len();
        let ranges = (0..count).map(|i| run_dirs(i, count, dirs));
        Claims::Each(order.for_hits(tr.dirs.as_slice(), ranges, hits))
    };
    // Each hit's setup once, not once a claim (32 a hit at two threads).
    let ready = tr.ready_hits(leaf, hits);
    claim_phase(pool, chunks, workers, claims, &|claimed| {
        distribute_ready(tr, &ready, claimed.iter_mut().map(|c| &mut **c), hits)
    });
}

/// Clears the per-direction books (sized for `tr`) and cuts the field and the books into
/// `count` chunks of contiguous directions. `gathered` may be empty (phase 2 does
/// not touch it).
#[allow(clippy::too_many_arguments)]
fn split<'p>(
    tr: &Transport<'_>,
    count: usize,
    pending: &'p mut [Vec3],
    gathered: &'p mut [Vec3],
    tallies: &'p mut Vec<CachePadded<Tally>>,
    bins: &'p mut Vec<CachePadded<HitBins>>,
) -> Vec<CachePadded<Mutex<Chunk<'p>>>> {
    let dirs = tr.dirs.len();
    let cells = tr.layout.cells();
    if tallies.len() != count || tallies[0].deposited.len() != cells {
        *tallies = (0..count)
            .map(|_| CachePadded::new(Tally::new(cells)))
            .collect();
        *bins = (0..count)
            .map(|_| CachePadded::new(HitBins::default()))
            .collect();
    }
    tallies.iter_mut().for_each(|t| t.clear());
    bins.iter_mut().for_each(|b| b.clear());
    let with_gathered = !gathered.is_empty();
    let mut chunks = Vec::with_capacity(count);
    let (mut p_rest, mut g_rest) = (pending, gathered);
    let mut consumed = 0;
    let books = tallies.iter_mut().zip(bins.iter_mut());
    for (i, (tally, bins)) in books.enumerate().take(count) {
        let range = run_dirs(i, count, dirs);
        let run = tr.layout.direction_run(range.clone());
        debug_assert_eq!(run.start, consumed);
        let (p, pt) = std::mem::take(&mut p_rest).split_at_mut(run.end - consumed);
        let (g, gt) = if with_gathered {
            std::mem::take(&mut g_rest).split_at_mut(run.end - consumed)
        } else {
            (&mut [][..], &mut [][..])
        };
        chunks.push(CachePadded::new(Mutex::new(Chunk {
            pending: p,
            gathered: g,
            offset: run.start,
            dirs: range,
            tally,
            bins,
        })));
        (p_rest, g_rest) = (pt, gt);
        consumed = run.end;
    }
    chunks
}

/// Merges the per-direction books into `tally` (in direction order), and counts the chunks'
/// bins as the buffers they are.
fn finish(chunks: Vec<CachePadded<Mutex<Chunk<'_>>>>, workers: &mut [Worker], tally: &mut Tally) {
    let mut bytes = 0;
    for c in chunks {
        let c = CachePadded::into_inner(c).into_inner();
        bytes += c.bins.bytes();
        tally.absorb(c.tally);
    }
    let w = &mut workers[0].stats;
    w.peak_buffer_bytes = w.peak_buffer_bytes.max(bytes);
}

impl Strategy for DirectionOwnership {
    fn name(&self) -> &'static str {
        "direction-ownership"
    }

    fn threads(&self) -> usize {
        self.threads
    }

    fn balance_cell(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        pending: &mut [Vec3],
        gathered: &mut [Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    ) {
        let pool = Arc::clone(&self.pool);
        let threads = self.threads;
        phase::cell(&pool, threads, || {
            self.balance_installed(tr, leaf, pending, gathered, tally, scratch)
        });
    }

    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        let pool = Arc::clone(&self.pool);
        let threads = self.threads;
        phase::cell(&pool, threads, || {
            let count = self.chunk_count(tr.dirs.len());
            let (tallies, books) = (&mut self.tallies, &mut self.bins);
            let mut chunks = split(tr, count, pending, &mut [], tallies, books);
            let workers = &mut self.workers[..];
            spread(&pool, tr, leaf, &chunks, workers, &mut self.order, hits);
            self.barriers += 1;
            gather_bins(&mut chunks, bins);
            finish(chunks, workers, tally);
        });
    }

    fn pool(&self) -> Option<&Arc<rayon::ThreadPool>> {
        Some(&self.pool)
    }

    fn stats(&self) -> RunStats {
        RunStats {
            threads: self.workers.iter().map(|w| w.stats).collect(),
            barriers: self.barriers,
            buffer_flushes: 0,
        }
    }
}

impl DirectionOwnership {
    /// The body of `balance_cell`, run on a thread of the pool.
    fn balance_installed(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        pending: &mut [Vec3],
        gathered: &mut [Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    ) {
        let Some(slot) = tr.layout.slot(leaf) else {
            return;
        };
        let dirs = tr.dirs.len();
        let count = self.chunk_count(dirs);
        let pool = &*self.pool;
        let (tallies, books) = (&mut self.tallies, &mut self.bins);
        let mut chunks = split(tr, count, pending, gathered, tallies, books);
        let workers = &mut self.workers[..];
        let order = &mut self.order;
        let mut shared: Vec<Hit> = std::mem::take(&mut scratch.hits);
        // Phase 1: the threads take chunks, intersect their beams and merge the hits into the
        // chunk's bins. One chunk a claim, the heaviest first: phase 1's work can sit in a few
        // chunks (a light's or a mirror's directions). Heavy as at the cell's last balance (its
        // light keeps coming from the same neighbours and lights); before its first, by a count
        // of its pending beams.
        let known = slot * count..(slot + 1) * count;
        if self.history.len() != tr.layout.cells() * count {
            self.history.clear();
            self.history.resize(tr.layout.cells() * count, UNKNOWN);
        }
        let claims = if workers.len() == 1 {
            Claims::Runs(1)
        } else if self.history[known.start] != UNKNOWN {
            Claims::Each(order.by_cost(self.history[known.clone()].iter().copied()))
        } else {
            let waiting = chunks.iter_mut().map(|c| c.get_mut().waiting(tr, slot));
            Claims::Each(order.by_cost(waiting))
        };
        claim_phase(pool, &chunks, workers, claims, &|claimed| {
            for c in claimed.iter_mut() {
                c.intersect(tr, leaf, slot);
            }
        });
        for (h, c) in self.history[known].iter_mut().zip(chunks.iter_mut()) {
            *h = c.get_mut().tally.beams;
        }
        self.barriers += 1;
        shared.clear();
        // The beams' hits (the first generation), then intra-cell inter-reflection, generation
        // by generation, with the shared driver: phase 2 for each.
        let mut bins = std::mem::take(&mut scratch.bins);
        bins.clear();
        gather_bins(&mut chunks, &mut bins);
        let source: DVec3 = chunks.iter_mut().map(|c| c.get_mut().tally.processed).sum();
        let barriers = &mut self.barriers;
        tr.generations_with(tally, &mut bins, &mut shared, source, |bins, hits, _| {
            if drain::drain(pool, workers, tr, leaf, bins, hits) {
                *barriers += 1;
            }
            // Book each hit once, in chunk 0's tally (thread 0's counters carry it).
            for h in hits.iter() {
                tr.book_hit(h, chunks[0].get_mut().tally);
            }
            workers[0].stats.hits += hits.len() as u64;
            spread(pool, tr, leaf, &chunks, workers, order, hits);
            *barriers += 1;
            gather_bins(&mut chunks, bins);
        });
        scratch.bins = bins;
        scratch.hits = shared;
        finish(chunks, workers, tally);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fiat_core::{scenes, SolveOptions};

    #[test]
    fn a_cell_claims_by_what_its_last_balance_traced() {
        let options = SolveOptions::default()
            .with_directions(48)
            .with_sexels(2)
            .with_max_depth(2)
            .with_threshold(1e-2);
        let mut strategy = DirectionOwnership::new(2).unwrap();
        strategy.chunks = 8;
        let mut solver = crate::solver(&scenes::scene2a(), options, &mut strategy).unwrap();
        let mut balanced = std::collections::HashSet::new();
        for _ in 0..40 {
            let mut traced = None;
            let stepped = solver.step_with(|tr, leaf, pending, gathered, tally, scratch| {
                strategy.balance_cell(tr, leaf, pending, gathered, tally, scratch);
                traced = Some((
                    tr.layout.slot(leaf).unwrap(),
                    tally.beams,
                    tr.layout.cells(),
                ));
            });
            let Some((slot, beams, cells)) = traced else {
                assert!(stepped.is_none());
                break;
            };
            balanced.insert(slot);
            assert_eq!(strategy.history.len(), cells * 8);
            let row = &strategy.history[slot * 8..(slot + 1) * 8];
            // Phase 1 traces every sub-ray the balance books, each in one chunk.
            assert_eq!(row.iter().sum::<u64>(), beams, "slot {slot}: {row:?}");
            assert!(beams > 0);
            for s in 0..cells {
                let unknown = strategy.history[s * 8] == UNKNOWN;
                assert_eq!(unknown, !balanced.contains(&s), "slot {s}");
            }
        }
        assert!(balanced.len() > 1, "{balanced:?}");
    }

    #[test]
    fn claims_hand_out_every_chunk_once_under_threads() {
        for threads in 1..=4 {
            for size in [1, SOLO_CLAIM] {
                for len in [1, 5, 32, 33, 192] {
                    let next = AtomicUsize::new(0);
                    let mut ranges: Vec<Range<usize>> = std::thread::scope(|s| {
                        let takers: Vec<_> = (0..threads)
                            .map(|_| {
                                s.spawn(|| {
                                    let mut mine = Vec::new();
                                    while let Some(r) = take(&next, len, size) {
                                        mine.push(r);
                                    }
                                    mine
                                })
                            })
                            .collect();
                        takers.into_iter().flat_map(|t| t.join().unwrap()).collect()
                    });
                    ranges.sort_by_key(|r| r.start);
                    let mut at = 0;
                    for r in &ranges {
                        let what = format!("claims of {size} x{threads} of {len}");
                        assert_eq!(r.start, at, "{what}: gap or overlap");
                        assert!(r.end > r.start, "{what}: an empty claim");
                        assert!(r.len() <= size, "{what}: a claim of {}", r.len());
                        at = r.end;
                    }
                    assert_eq!(
                        at, len,
                        "claims of {size} x{threads}: not every chunk taken"
                    );
                }
            }
        }
    }
}
