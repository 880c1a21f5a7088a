//! `RayonReduce`: what a Rust engineer tries first today. Rayon's work stealing over the cell's
//! beams (and over each generation's hits), each task folding into its own tally, arrivals and
//! list of deferred writes; the folds are reduced, and the writes applied on one thread.

use crate::drain;
use crate::{ParallelError, RunStats, Strategy, ThreadStats};
use fiat_core::glam::{DVec3, Vec3};
use fiat_core::kernel::{Arrival, BeamAt, Hit, HitBins, Outlet, Scratch, Tally, Transport};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// A deferred write: (destination slot, beam index, power).
type Deposit = (u32, usize, DVec3);

/// What one fold task collected.
struct Fold {
    tally: Tally,
    bins: HitBins,
    deposits: Vec<Deposit>,
    /// Beams, hits and directions written, per pool thread (work stealing decides who).
    per_thread: Vec<[u64; 3]>,
}

struct DeferOutlet<'a, 't> {
    fold: &'a mut Fold,
    transport: &'a Transport<'t>,
}

impl Outlet for DeferOutlet<'_, '_> {
    fn tally(&mut self) -> &mut Tally {
        &mut self.fold.tally
    }

    fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
        // Booked when applied: the stored change is known only then.
        self.fold.deposits.push((slot as u32, index, power));
    }

    fn hit(&mut self, arrival: Arrival) {
        self.fold.bins.add(arrival, self.transport);
    }
}

/// Rayon work stealing with per-task folds and a reduce, on a pool started once.
#[derive(Debug)]
pub struct RayonReduce {
    threads: usize,
    pool: Arc<rayon::ThreadPool>,
    stats: Vec<ThreadStats>,
    barriers: u64,
    beams: Vec<(usize, BeamAt, DVec3)>,
}

impl RayonReduce {
    /// A rayon pool of `threads` workers (0: one per core; at most [`crate::max_threads`]).
    pub fn new(threads: usize) -> Result<Self, ParallelError> {
        Ok(Self::with_pool(crate::pool(threads, "rayon")?))
    }

    /// On the caller's `pool`, as many workers as it has threads.
    #[must_use]
    pub fn with_pool(pool: Arc<rayon::ThreadPool>) -> Self {
        let threads = pool.current_num_threads();
        RayonReduce {
            threads,
            pool,
            stats: vec![ThreadStats::default(); threads],
            barriers: 0,
            beams: Vec::new(),
        }
    }

    /// The pool the strategy runs on, to share with shading or other work.
    #[must_use]
    pub fn pool(&self) -> &Arc<rayon::ThreadPool> {
        &self.pool
    }

    /// Every hit of `hits` distributed into every direction (booked first when `book`), as
    /// tasks of the pool, folded and reduced.
    fn spread(&self, tr: &Transport<'_>, leaf: usize, hits: &[Hit], book: bool) -> Fold {
        let dirs = tr.dirs.len();
        self.fold_reduce(tr, hits, |acc, h| {
            if book {
                tr.book_hit(h, &mut acc.tally);
            }
            let mut out = DeferOutlet {
                fold: acc,
                transport: tr,
            };
            tr.distrib_light(leaf, h, 0..dirs, &mut out);
        })
    }

    /// Folds `work` over the pool and reduces the folds into one.
    fn fold_reduce<T: Sync>(
        &self,
        tr: &Transport<'_>,
        work: &[T],
        f: impl Fn(&mut Fold, &T) + Sync,
    ) -> Fold {
        let cells = tr.layout.cells();
        let n = self.threads;
        let new = || Fold {
            tally: Tally::new(cells),
            bins: HitBins::default(),
            deposits: Vec::new(),
            per_thread: vec![[0; 3]; n],
        };
        self.pool.install(|| {
            work.par_iter()
                .fold(new, |mut acc, item| {
                    let before = [
                        acc.tally.beams,
                        acc.tally.hits,
                        acc.tally.directions_written + acc.deposits.len() as u64,
                    ];
                    f(&mut acc, item);
                    let after = [
                        acc.tally.beams,
                        acc.tally.hits,
                        acc.tally.directions_written + acc.deposits.len() as u64,
                    ];
                    let t = rayon::current_thread_index().unwrap_or(0).min(n - 1);
                    for c in 0..3 {
                        acc.per_thread[t][c] += after[c] - before[c];
                    }
                    acc
                })
                .reduce(new, |mut a, b| {
                    a.tally.absorb(&b.tally);
                    a.bins.absorb(&b.bins);
                    a.deposits.extend_from_slice(&b.deposits);
                    for (x, y) in a.per_thread.iter_mut().zip(&b.per_thread) {
                        for c in 0..3 {
                            x[c] += y[c];
                        }
                    }
                    a
                })
        })
    }
}

/// Applies the deferred writes of `fold` and merges its counters into `tally` and `stats`.
fn apply(
    fold: &Fold,
    pending: &mut [Vec3],
    tally: &mut Tally,
    bins: &mut HitBins,
    stats: &mut [ThreadStats],
) {
    let bytes = (fold.deposits.len() * std::mem::size_of::<Deposit>()) as u64;
    stats[0].peak_buffer_bytes = stats[0].peak_buffer_bytes.max(bytes);
    for (s, c) in stats.iter_mut().zip(&fold.per_thread) {
        s.beams += c[0];
        s.hits += c[1];
        s.directions_written += c[2];
    }
    for &(slot, index, power) in &fold.deposits {
        let stored = fiat_core::balance::add_to_beam(&mut pending[index], power);
        tally.deposit(slot as usize, power, stored);
    }
    tally.absorb(&fold.tally);
    bins.absorb(&fold.bins);
}

impl Strategy for RayonReduce {
    fn name(&self) -> &'static str {
        "rayon-reduce"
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
        let t = Instant::now();
        let nn = tr.layout.sexels() * tr.layout.sexels();
        // Take the cell's beams (serially: a copy, cheap next to tracing them).
        let mut beams = std::mem::take(&mut self.beams);
        beams.clear();
        for d in 0..tr.dirs.len() {
            for (k, idx) in tr.layout.cell_direction(slot, d).enumerate() {
                let p = pending[idx];
                if p != Vec3::ZERO {
                    pending[idx] = Vec3::ZERO;
                    gathered[idx] += p;
                    tally.processed += p.as_dvec3();
                    beams.push((
                        leaf,
                        BeamAt {
                            dir: d,
                            axis: k / nn,
                            sexel: k % nn,
                        },
                        p.as_dvec3(),
                    ));
                }
            }
        }
        let fold = self.fold_reduce(tr, &beams, |acc, &(leaf, beam, power)| {
            let mut out = DeferOutlet {
                fold: acc,
                transport: tr,
            };
            tr.trace_beam(leaf, beam, power, &mut out);
        });
        let mut bins = std::mem::take(&mut scratch.bins);
        bins.clear();
        let mut stats = std::mem::take(&mut self.stats);
        apply(&fold, pending, tally, &mut bins, &mut stats);
        let source = tally.processed;
        let mut hits_store = std::mem::take(&mut scratch.hits);
        let mut phases = 1;
        let this = &*self;
        tr.generations_with(
            tally,
            &mut bins,
            &mut hits_store,
            source,
            |bins, hits, tally| {
                if drain::drain_stealing(&this.pool, this.threads, tr, leaf, bins, hits) {
                    phases += 1;
                }
                let fold = this.spread(tr, leaf, hits, true);
                phases += 1;
                apply(&fold, pending, tally, bins, &mut stats);
            },
        );
        self.barriers += phases;
        scratch.hits = hits_store;
        scratch.bins = bins;
        self.beams = beams;
        // Work stealing: the time is the pool's, shared; charged to every thread alike.
        let busy = t.elapsed();
        for s in &mut stats {
            s.busy += busy;
        }
        self.stats = stats;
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
        let t = Instant::now();
        let fold = self.spread(tr, leaf, hits, false);
        let mut stats = std::mem::take(&mut self.stats);
        apply(&fold, pending, tally, bins, &mut stats);
        self.barriers += 1;
        let busy = t.elapsed();
        for s in &mut stats {
            s.busy += busy;
        }
        self.stats = stats;
    }

    fn pool(&self) -> Option<&Arc<rayon::ThreadPool>> {
        Some(&self.pool)
    }

    fn stats(&self) -> RunStats {
        RunStats {
            threads: self.stats.clone(),
            barriers: self.barriers,
            buffer_flushes: 0,
        }
    }
}
