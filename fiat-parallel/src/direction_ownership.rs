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

use crate::{ParallelError, RunStats, Strategy, ThreadStats};
use fiat_core::glam::Vec3;
use fiat_core::{BeamAt, DirectOutlet, Hit, HitBins, Scratch, Tally, Transport};
use std::ops::Range;
use std::time::{Duration, Instant};

/// Per-thread state, kept across cells (allocated once per solve).
#[derive(Debug, Default)]
struct Worker {
    tally: Tally,
    bins: HitBins,
    hits: Vec<Hit>,
    cursor: usize,
    stats: ThreadStats,
    phase_busy: Duration,
}

/// The run of the field a thread owns.
struct Part<'p> {
    pending: &'p mut [Vec3],
    gathered: &'p mut [Vec3],
    offset: usize,
    dirs: Range<usize>,
}

/// The paper's direction-ownership scheme on a pool of `threads` workers started once.
#[derive(Debug)]
pub struct DirectionOwnership {
    threads: usize,
    /// Hits a thread buffers before a distribution phase (the paper's intersection buffer).
    pub buffer_hits: usize,
    pool: rayon::ThreadPool,
    workers: Vec<Worker>,
    barriers: u64,
    flushes: u64,
}

impl DirectionOwnership {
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
            pool,
            workers: (0..threads).map(|_| Worker::default()).collect(),
            barriers: 0,
            flushes: 0,
        })
    }

    /// Runs `f` on every (part, worker, index) pair, one task per thread, and waits for all: one
    /// barrier. Records each worker's busy time and its wait for the slowest.
    fn phase<'p>(
        pool: &rayon::ThreadPool,
        parts: &mut [Part<'p>],
        workers: &mut [Worker],
        f: &(dyn Fn(usize, &mut Part<'p>, &mut Worker) + Sync),
    ) {
        let start = Instant::now();
        pool.scope(|s| {
            for (i, (part, w)) in parts.iter_mut().zip(workers.iter_mut()).enumerate() {
                s.spawn(move |_| {
                    let t = Instant::now();
                    f(i, part, w);
                    w.phase_busy = t.elapsed();
                });
            }
        });
        let wall = start.elapsed();
        for w in workers.iter_mut() {
            w.stats.busy += w.phase_busy;
            w.stats.barrier_wait += wall.saturating_sub(w.phase_busy);
        }
    }
}

/// Phase 1 for one thread: trace its beams of `leaf` from its cursor until its buffer holds
/// `limit` hits or its beams are done.
fn intersect_owned(
    tr: &Transport<'_>,
    leaf: usize,
    slot: usize,
    part: &mut Part<'_>,
    w: &mut Worker,
    limit: usize,
) {
    let hits = &mut w.hits;
    let layout = tr.layout;
    let nn = layout.sexels() * layout.sexels();
    let per_dir = layout.beams_per_cell_direction();
    let total = part.dirs.len() * per_dir;
    while w.cursor < total && hits.len() < limit {
        let d = part.dirs.start + w.cursor / per_dir;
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
        w.tally.processed += power;
        let before = hits.len();
        let mut out = DirectOutlet {
            pending: &mut *part.pending,
            offset: part.offset,
            tally: &mut w.tally,
            bins: &mut w.bins,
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
            hits,
        );
        for h in &hits[before..] {
            tr.book_hit(h, &mut w.tally);
        }
    }
}

/// Phase 2 for one thread: every hit of every buffer, distributed into the thread's directions.
fn distribute_owned<'h>(
    tr: &Transport<'_>,
    leaf: usize,
    part: &mut Part<'_>,
    w: &mut Worker,
    hits: impl Iterator<Item = &'h Hit>,
) {
    let mut out = DirectOutlet {
        pending: &mut *part.pending,
        offset: part.offset,
        tally: &mut w.tally,
        bins: &mut w.bins,
        transport: tr,
    };
    for h in hits {
        tr.distrib_light(leaf, h, part.dirs.clone(), &mut out);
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
        let Some(slot) = tr.layout.slot(leaf) else {
            return;
        };
        let dirs = tr.dirs.len();
        let n = self.threads.min(dirs);
        let cells = tr.layout.cells();
        // Split the field into the runs each thread owns.
        let mut parts = Vec::with_capacity(n);
        let (mut p_rest, mut g_rest) = (pending, gathered);
        let mut consumed = 0;
        for i in 0..n {
            let range = i * dirs / n..(i + 1) * dirs / n;
            let run = tr.layout.direction_run(range.clone());
            debug_assert_eq!(run.start, consumed);
            let (p, pt) = std::mem::take(&mut p_rest).split_at_mut(run.end - consumed);
            let (g, gt) = std::mem::take(&mut g_rest).split_at_mut(run.end - consumed);
            parts.push(Part {
                pending: p,
                gathered: g,
                offset: run.start,
                dirs: range,
            });
            (p_rest, g_rest) = (pt, gt);
            consumed = run.end;
        }
        let workers = &mut self.workers[..n];
        for w in workers.iter_mut() {
            if w.tally.deposited.len() != cells {
                w.tally = Tally::new(cells);
            }
            w.tally.clear();
            w.bins.clear();
            w.cursor = 0;
            w.hits.clear();
        }
        let limit = self.buffer_hits;
        let pool = &self.pool;
        let per_dir = tr.layout.beams_per_cell_direction();
        let mut shared: Vec<Vec<Hit>> = vec![Vec::new(); n];
        loop {
            // Phase 1: each thread intersects its own beams and buffers its hits.
            Self::phase(pool, &mut parts, workers, &|_, part, w| {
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
                Self::phase(pool, &mut parts, workers, &|_, part, w| {
                    distribute_owned(tr, leaf, part, w, all.iter().flatten())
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
        for w in workers.iter_mut() {
            bins.absorb(&w.bins);
            w.bins.clear();
        }
        let source: fiat_core::glam::DVec3 = workers.iter().map(|w| w.tally.processed).sum();
        let barriers = &mut self.barriers;
        tr.generations(
            leaf,
            tally,
            &mut bins,
            &mut scratch.hits,
            source,
            |hits, _tally, bins| {
                // Book each hit once, on the first worker (its counters then sum to the serial ones).
                for h in hits {
                    tr.book_hit(h, &mut workers[0].tally);
                }
                Self::phase(pool, &mut parts, workers, &|_, part, w| {
                    distribute_owned(tr, leaf, part, w, hits.iter())
                });
                *barriers += 1;
                for w in workers.iter_mut() {
                    bins.absorb(&w.bins);
                    w.bins.clear();
                }
            },
        );
        scratch.bins = bins;
        for w in workers.iter_mut() {
            w.stats.beams += w.tally.beams;
            w.stats.hits += w.tally.hits;
            w.stats.directions_written += w.tally.directions_written;
            tally.absorb(&w.tally);
        }
    }

    fn stats(&self) -> RunStats {
        RunStats {
            threads: self.workers.iter().map(|w| w.stats).collect(),
            barriers: self.barriers,
            buffer_flushes: self.flushes,
        }
    }
}
