//! `DirectionOwnership`: the paper's scheme (section 6, Figure 7).
//!
//! Each thread owns a contiguous range of directions, and with it the contiguous run of the
//! light field that holds every beam of those directions (the field is direction-major), so it
//! writes with no lock. Phase 1: each thread intersects the beams of its directions, propagates
//! misses (they stay in its directions) and buffers hits. When a buffer fills, or the cell's
//! beams are done: a barrier (the end of a rayon scope), then phase 2: every thread runs through
//! every buffer and distributes each hit into the directions it owns, normalised without
//! knowing the other threads' directions (the Pu bound with `UpperBound`; with `Exact` the
//! hit's scale was computed once when it was found). Intra-cell inter-reflection runs the same
//! phase 2 on each generation of merged arrivals.
//!
//! Determinism: every beam of direction d is written by d's owner in one order (its own misses
//! in beam order, then every hit's contribution in the global beam order of the hits), and the
//! bookkeeping is kept per direction and merged in direction order. So with a buffer that holds
//! all of a cell's hits (the default) the budget, the field and the image are bit-identical for
//! every number of threads (a test checks it). With a smaller buffer the rounds depend on how
//! the directions are divided, and results agree to rounding only.

use crate::phase::{self, Clocked};
use crate::{ParallelError, RunStats, Strategy, ThreadStats};
use fiat_core::glam::{DVec3, Vec3};
use fiat_core::{
    balance::add_to_beam, Arrival, BeamAt, DirectOutlet, Hit, HitBins, Outlet, Scratch, Tally,
    Transport,
};
use std::ops::Range;
use std::sync::Arc;
use std::time::Duration;

/// Per-thread state, kept across cells.
#[derive(Debug, Default)]
struct Worker {
    hits: Vec<Hit>,
    cursor: usize,
    stats: ThreadStats,
    phase_busy: Duration,
}

impl Clocked for Worker {
    fn clock(&mut self) -> (&mut ThreadStats, &mut Duration) {
        (&mut self.stats, &mut self.phase_busy)
    }
}

/// What a thread owns: its run of the field, and the bookkeeping of its directions.
struct Part<'p> {
    pending: &'p mut [Vec3],
    gathered: &'p mut [Vec3],
    offset: usize,
    dirs: Range<usize>,
    tallies: &'p mut [Tally],
    bins: &'p mut [HitBins],
}

/// The paper's direction-ownership scheme on a pool of `threads` workers started once.
#[derive(Debug)]
pub struct DirectionOwnership {
    threads: usize,
    /// Hits a thread buffers before a distribution phase (the paper's intersection buffer);
    /// `usize::MAX` (the default of [`DirectionOwnership::deterministic`]) buffers a whole cell.
    pub buffer_hits: usize,
    /// An intra-cell generation with fewer than this many (hit, direction) pairs is
    /// distributed by the calling thread alone, without a phase (same result; see
    /// [`DirectionOwnership::DEFAULT_INLINE_BELOW`]).
    pub inline_below: usize,
    pool: Arc<rayon::ThreadPool>,
    workers: Vec<Worker>,
    tallies: Vec<Tally>,
    bins: Vec<HitBins>,
    barriers: u64,
    flushes: u64,
}

impl DirectionOwnership {
    /// Default of [`DirectionOwnership::inline_below`].
    pub const DEFAULT_INLINE_BELOW: usize = 0;

    /// A pool of `threads` workers (>= 1) and buffers of `buffer_hits` hits (>= 1).
    pub fn new(threads: usize, buffer_hits: usize) -> Result<Self, ParallelError> {
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fiat-direction-{i}"))
            .build()
            .map_err(|e| ParallelError::Pool {
                message: e.to_string(),
            })?;
        Ok(DirectionOwnership {
            threads,
            buffer_hits: buffer_hits.max(1),
            inline_below: Self::DEFAULT_INLINE_BELOW,
            pool: Arc::new(pool),
            workers: (0..threads).map(|_| Worker::default()).collect(),
            tallies: Vec::new(),
            bins: Vec::new(),
            barriers: 0,
            flushes: 0,
        })
    }

    /// Buffers that hold a whole cell's hits: bit-identical results for any thread count.
    pub fn deterministic(threads: usize) -> Result<Self, ParallelError> {
        Self::new(threads, usize::MAX)
    }
}

/// Phase 1 for one thread: trace its beams of `leaf` from its cursor until its buffer holds
/// `limit` hits or its beams are done. Bookkeeping goes to the beam's direction.
fn intersect_owned(
    tr: &Transport<'_>,
    leaf: usize,
    slot: usize,
    part: &mut Part<'_>,
    w: &mut Worker,
    limit: usize,
) {
    let layout = tr.layout;
    let nn = layout.sexels() * layout.sexels();
    let per_dir = layout.beams_per_cell_direction();
    let total = part.dirs.len() * per_dir;
    while w.cursor < total && w.hits.len() < limit {
        let local = w.cursor / per_dir;
        let d = part.dirs.start + local;
        let k = w.cursor % per_dir;
        w.cursor += 1;
        let idx = layout.index(slot, d, 0, 0) + k - part.offset;
        let p = part.pending[idx];
        if p == Vec3::ZERO {
            continue;
        }
        part.pending[idx] = Vec3::ZERO;
        part.gathered[idx] += p;
        let power = p.as_dvec3();
        let tally = &mut part.tallies[local];
        tally.processed += power;
        let before = w.hits.len();
        let mut out = DirectOutlet {
            pending: &mut *part.pending,
            offset: part.offset,
            tally: &mut *tally,
            bins: &mut part.bins[local],
            transport: tr,
        };
        tr.trace_beam(
            leaf,
            BeamAt {
                dir: d,
                axis: k / nn,
                sexel: k % nn,
            },
            power,
            &mut out,
            &mut w.hits,
        );
        for h in &w.hits[before..] {
            tr.book_hit(h, tally);
        }
    }
}

/// The outlet of phase 2: writes into the thread's run of the field, and books each direction
/// in that direction's tally and bins (switched by `begin_direction`).
struct OwnedOutlet<'a, 't> {
    pending: &'a mut [Vec3],
    offset: usize,
    first: usize,
    tallies: &'a mut [Tally],
    bins: &'a mut [HitBins],
    current: usize,
    transport: &'a Transport<'t>,
}

impl Outlet for OwnedOutlet<'_, '_> {
    #[inline]
    fn tally(&mut self) -> &mut Tally {
        &mut self.tallies[self.current]
    }

    #[inline]
    fn begin_direction(&mut self, d: usize) {
        self.current = d - self.first;
    }

    #[inline]
    fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
        let stored = add_to_beam(&mut self.pending[index - self.offset], power);
        self.tallies[self.current].deposit(slot, power, stored);
    }

    #[inline]
    fn hit(&mut self, arrival: Arrival) {
        self.bins[self.current].add(arrival, self.transport);
    }
}

/// Phase 2 for one thread: `hits` (in their global order) distributed into the thread's
/// directions. Hit by hit, as the serial balancer does (the hit's data stays in cache); each
/// direction still sees its writes and bookkeeping in hit order.
fn distribute_owned<'h>(
    tr: &Transport<'_>,
    leaf: usize,
    part: &mut Part<'_>,
    hits: impl Iterator<Item = &'h Hit>,
) {
    let mut out = OwnedOutlet {
        pending: &mut *part.pending,
        offset: part.offset,
        first: part.dirs.start,
        tallies: &mut *part.tallies,
        bins: &mut *part.bins,
        current: 0,
        transport: tr,
    };
    for h in hits {
        tr.distrib_light(leaf, h, part.dirs.clone(), &mut out);
    }
}

/// Merges the per-direction arrivals into `into`, in direction order.
fn gather_bins(parts: &mut [Part<'_>], into: &mut HitBins) {
    for part in parts.iter_mut() {
        for b in part.bins.iter_mut() {
            into.absorb(b);
            b.clear();
        }
    }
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
        // One hand-over to the pool per cell; the phases inside run on its threads.
        let pool = Arc::clone(&self.pool);
        pool.install(|| self.balance_installed(tr, leaf, pending, gathered, tally, scratch));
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
        pool.install(|| {
            let n = self.threads.min(tr.dirs.len());
            let mut parts = split(tr, n, pending, &mut [], &mut self.tallies, &mut self.bins);
            let workers = &mut self.workers[..n];
            phase::run(&pool, &mut parts, workers, &|_, part, _| {
                distribute_owned(tr, leaf, part, hits.iter())
            });
            self.barriers += 1;
            gather_bins(&mut parts, bins);
            finish(&parts, workers, tally);
        });
    }

    fn stats(&self) -> RunStats {
        RunStats {
            threads: self.workers.iter().map(|w| w.stats).collect(),
            barriers: self.barriers,
            buffer_flushes: self.flushes,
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
        let n = self.threads.min(tr.dirs.len());
        let mut parts = split(tr, n, pending, gathered, &mut self.tallies, &mut self.bins);
        let workers = &mut self.workers[..n];
        for w in workers.iter_mut() {
            w.cursor = 0;
            w.hits.clear();
        }
        let limit = self.buffer_hits;
        let pool = &*self.pool;
        let per_dir = tr.layout.beams_per_cell_direction();
        let mut shared: Vec<Vec<Hit>> = vec![Vec::new(); n];
        loop {
            // Phase 1: each thread intersects its own beams and buffers its hits.
            phase::run(pool, &mut parts, workers, &|_, part, w| {
                intersect_owned(tr, leaf, slot, part, w, limit)
            });
            self.barriers += 1;
            let done = workers
                .iter()
                .zip(&parts)
                .all(|(w, p)| w.cursor >= p.dirs.len() * per_dir);
            if workers.iter().any(|w| !w.hits.is_empty()) {
                if !done {
                    self.flushes += 1;
                }
                // Phase 2: every thread distributes every buffered hit into its directions.
                for (b, w) in shared.iter_mut().zip(workers.iter_mut()) {
                    std::mem::swap(b, &mut w.hits);
                }
                let all: &[Vec<Hit>] = &shared;
                phase::run(pool, &mut parts, workers, &|_, part, _| {
                    distribute_owned(tr, leaf, part, all.iter().flatten())
                });
                self.barriers += 1;
                for (b, w) in shared.iter_mut().zip(workers.iter_mut()) {
                    b.clear();
                    std::mem::swap(b, &mut w.hits);
                }
            }
            if done {
                break;
            }
        }
        // Intra-cell inter-reflection, generation by generation, with the shared driver.
        let mut bins = std::mem::take(&mut scratch.bins);
        bins.clear();
        gather_bins(&mut parts, &mut bins);
        let source: DVec3 = parts
            .iter()
            .flat_map(|p| p.tallies.iter())
            .map(|t| t.processed)
            .sum();
        let barriers = &mut self.barriers;
        let (dirs, inline_below) = (tr.dirs.len(), self.inline_below);
        tr.generations(
            leaf,
            tally,
            &mut bins,
            &mut scratch.hits,
            source,
            |hits, _tally, bins| {
                // Book each hit once, in direction 0's tally (so thread 0's counters carry it).
                for h in hits {
                    tr.book_hit(h, &mut parts[0].tallies[0]);
                }
                if hits.len() * dirs < inline_below {
                    // Too little work to pay for waking the other threads: the calling thread
                    // runs every part (same order per direction, so the same result).
                    for part in parts.iter_mut() {
                        distribute_owned(tr, leaf, part, hits.iter());
                    }
                } else {
                    phase::run(pool, &mut parts, workers, &|_, part, _| {
                        distribute_owned(tr, leaf, part, hits.iter())
                    });
                    *barriers += 1;
                }
                gather_bins(&mut parts, bins);
            },
        );
        scratch.bins = bins;
        finish(&parts, workers, tally);
    }
}

/// Clears the per-direction books (sized for `tr`) and splits the field and the books into what
/// each of `n` threads owns: contiguous direction ranges. `gathered` may be empty (phase 2 does
/// not touch it).
fn split<'p>(
    tr: &Transport<'_>,
    n: usize,
    pending: &'p mut [Vec3],
    gathered: &'p mut [Vec3],
    tallies: &'p mut Vec<Tally>,
    bins: &'p mut Vec<HitBins>,
) -> Vec<Part<'p>> {
    let dirs = tr.dirs.len();
    let cells = tr.layout.cells();
    if tallies.len() != dirs || tallies[0].deposited.len() != cells {
        *tallies = (0..dirs).map(|_| Tally::new(cells)).collect();
        *bins = (0..dirs).map(|_| HitBins::default()).collect();
    }
    tallies.iter_mut().for_each(Tally::clear);
    bins.iter_mut().for_each(HitBins::clear);
    let with_gathered = !gathered.is_empty();
    let mut parts = Vec::with_capacity(n);
    let (mut p_rest, mut g_rest) = (pending, gathered);
    let (mut t_rest, mut b_rest) = (&mut tallies[..], &mut bins[..]);
    let mut consumed = 0;
    for i in 0..n {
        let range = i * dirs / n..(i + 1) * dirs / n;
        let run = tr.layout.direction_run(range.clone());
        debug_assert_eq!(run.start, consumed);
        let (p, pt) = std::mem::take(&mut p_rest).split_at_mut(run.end - consumed);
        let (g, gt) = if with_gathered {
            std::mem::take(&mut g_rest).split_at_mut(run.end - consumed)
        } else {
            (&mut [][..], &mut [][..])
        };
        let (t, tt) = std::mem::take(&mut t_rest).split_at_mut(range.len());
        let (b, bt) = std::mem::take(&mut b_rest).split_at_mut(range.len());
        parts.push(Part {
            pending: p,
            gathered: g,
            offset: run.start,
            dirs: range,
            tallies: t,
            bins: b,
        });
        (p_rest, g_rest, t_rest, b_rest) = (pt, gt, tt, bt);
        consumed = run.end;
    }
    parts
}

/// Merges the per-direction books into `tally` (in direction order) and each thread's
/// counters into its stats.
fn finish(parts: &[Part<'_>], workers: &mut [Worker], tally: &mut Tally) {
    for (part, w) in parts.iter().zip(workers.iter_mut()) {
        let bytes = (w.hits.capacity() * std::mem::size_of::<Hit>()) as u64;
        w.stats.peak_buffer_bytes = w.stats.peak_buffer_bytes.max(bytes);
        for t in part.tallies.iter() {
            w.stats.beams += t.beams;
            w.stats.hits += t.hits;
            w.stats.directions_written += t.directions_written;
            tally.absorb(t);
        }
    }
}
