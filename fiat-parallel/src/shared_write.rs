//! The first-order strategies of paper section 5.2, which keep the serial algorithm's
//! structure: the cell's beams are divided among threads (by direction, face or sexel), each
//! thread traces its beams and distributes its own hits into every direction, and every write
//! to another cell's sexel is synchronised: under that sexel's (striped) lock, or atomically.
//! One engine; the strategies differ only in how beams are divided and how writes are made.

use crate::drain;
use crate::phase::{self, Clocked};
use crate::shared::{SharedBeams, Stripes};
use crate::{ParallelError, RunStats, Strategy, ThreadStats};
use fiat_core::glam::{DVec3, Vec3};
use fiat_core::kernel::{BeamAt, Hit, HitBins, Outlet, Scratch, Tally, Transport};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How the beams of a cell are divided among threads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Split {
    /// Contiguous ranges of directions.
    Directions,
    /// Whole faces (six per cell), round-robin.
    Faces,
    /// Sexels of every face, round-robin.
    Sexels,
}

/// How a write to a sexel is synchronised.
#[derive(Debug)]
pub(crate) enum Write {
    /// Under the stripe lock of the beam.
    Locked(Stripes),
    /// Lock-free compare-and-swap on each channel's bits.
    Atomic,
    /// Into a thread-private buffer, written back under one global lock when it holds `cap`
    /// updates (and at the end of each phase).
    Private {
        /// Updates a buffer holds before it is written back.
        cap: usize,
        /// The write-back lock.
        lock: parking_lot::Mutex<()>,
    },
    /// Into one buffer per owner (the cell of the destination, dealt round-robin); after each
    /// phase every owner applies the updates for its cells (no locks).
    Pooled,
}

/// A deferred write: (destination slot, beam index, power).
type Deposit = (u32, usize, DVec3);

#[derive(Debug, Default)]
struct Worker {
    tally: Tally,
    bins: HitBins,
    outbox: Vec<Vec<Deposit>>,
    stats: ThreadStats,
    phase_busy: Duration,
}

impl Clocked for Worker {
    fn clock(&mut self) -> (&mut ThreadStats, &mut Duration) {
        (&mut self.stats, &mut self.phase_busy)
    }
}

/// The outlet of one thread: writes to the shared field under the engine's discipline.
struct SharedOutlet<'a, 't> {
    beams: &'a SharedBeams<'a>,
    write: &'a Write,
    tally: &'a mut Tally,
    bins: &'a mut HitBins,
    transport: &'a Transport<'t>,
    stats: &'a mut ThreadStats,
    outbox: &'a mut Vec<Vec<Deposit>>,
}

impl SharedOutlet<'_, '_> {
    /// Writes back this thread's private buffer under the global lock (`Write::Private` only).
    fn flush(&mut self) {
        let Write::Private { lock, .. } = self.write else {
            return;
        };
        let Some(buf) = self.outbox.first_mut() else {
            return;
        };
        if buf.is_empty() {
            return;
        }
        let guard = match lock.try_lock() {
            Some(g) => g,
            None => {
                let t = Instant::now();
                let g = lock.lock();
                self.stats.lock_wait += t.elapsed();
                self.stats.lock_contentions += 1;
                g
            }
        };
        for &(slot, index, power) in buf.iter() {
            // SAFETY: with `Write::Private` every write to another cell's beam happens here,
            // under the one global lock this thread holds.
            let stored = unsafe { self.beams.add(index, power) };
            self.tally.deposit(slot as usize, power, stored);
        }
        drop(guard);
        buf.clear();
        self.stats.buffer_flushes += 1;
    }
}

impl Outlet for SharedOutlet<'_, '_> {
    fn tally(&mut self) -> &mut Tally {
        self.tally
    }

    fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
        let stored = match self.write {
            Write::Locked(stripes) => {
                let lock = stripes.of(index);
                let guard = match lock.try_lock() {
                    Some(g) => g,
                    None => {
                        let t = Instant::now();
                        let g = lock.lock();
                        self.stats.lock_wait += t.elapsed();
                        self.stats.lock_contentions += 1;
                        g
                    }
                };
                // SAFETY: every write to a beam of another cell happens under that beam's
                // stripe lock, which this thread holds; the balanced cell receives no deposits.
                let stored = unsafe { self.beams.add(index, power) };
                drop(guard);
                stored
            }
            Write::Atomic => self.beams.atomic_add(index, power),
            Write::Private { cap, .. } => {
                self.outbox[0].push((slot as u32, index, power));
                if self.outbox[0].len() >= *cap {
                    self.flush();
                }
                return;
            }
            Write::Pooled => {
                let owners = self.outbox.len();
                self.outbox[slot % owners].push((slot as u32, index, power));
                return;
            }
        };
        self.tally.deposit(slot, power, stored);
    }

    fn hit(&mut self, arrival: fiat_core::kernel::Arrival) {
        self.bins.add(arrival, self.transport);
    }
}

/// The engine shared by `Locks`, `Atomics`, `FaceSplit` and `SexelSplit`.
#[derive(Debug)]
pub(crate) struct Engine {
    pub(crate) name: &'static str,
    threads: usize,
    split: Split,
    write: Write,
    pool: Arc<rayon::ThreadPool>,
    workers: Vec<Worker>,
    barriers: u64,
}

impl Engine {
    pub(crate) fn new(
        name: &'static str,
        pool: Arc<rayon::ThreadPool>,
        split: Split,
        write: Write,
    ) -> Self {
        let threads = pool.current_num_threads();
        Engine {
            name,
            threads,
            split,
            write,
            pool,
            workers: (0..threads).map(|_| Worker::default()).collect(),
            barriers: 0,
        }
    }

    /// The pool the engine runs on.
    pub(crate) fn pool(&self) -> &Arc<rayon::ThreadPool> {
        &self.pool
    }

    /// Bytes of synchronisation state (the locks).
    pub(crate) fn lock_bytes(&self) -> usize {
        match &self.write {
            Write::Locked(s) => s.bytes(),
            Write::Atomic | Write::Pooled => 0,
            Write::Private { .. } => std::mem::size_of::<parking_lot::Mutex<()>>(),
        }
    }

    /// Whether thread `i` of `n` owns the beam (direction `d`, face axis, sexel `s`).
    #[allow(clippy::too_many_arguments)]
    fn owns(
        split: Split,
        i: usize,
        n: usize,
        dirs: usize,
        nn: usize,
        d: usize,
        axis: usize,
        s: usize,
        w: Vec3,
    ) -> bool {
        match split {
            Split::Directions => d * n / dirs == i,
            Split::Faces => (axis * 2 + usize::from(w[axis] < 0.0)) % n == i,
            Split::Sexels => ((axis * 2 + usize::from(w[axis] < 0.0)) * nn + s) % n == i,
        }
    }

    /// Runs `f(i, worker)` on every worker, one task per thread; waits for all (a barrier).
    fn phase(&mut self, f: &(dyn Fn(usize, &mut Worker) + Sync)) {
        let mut tasks = vec![(); self.workers.len()];
        phase::run(&self.pool, &mut tasks, &mut self.workers, &|i, _, w| {
            f(i, w)
        });
        self.barriers += 1;
    }

    pub(crate) fn balance_cell(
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
        self.reset(tr);
        let n = self.threads;
        let dirs = tr.dirs.len();
        let nn = tr.layout.sexels() * tr.layout.sexels();
        let per_dir = tr.layout.beams_per_cell_direction();
        let pending = SharedBeams::new(pending);
        let gathered = SharedBeams::new(gathered);
        let write = std::mem::replace(&mut self.write, Write::Atomic);
        {
            let (pending, gathered, write) = (&pending, &gathered, &write);
            let split = self.split;
            let owns = |i: usize, d: usize, axis: usize, s: usize| {
                Self::owns(split, i, n, dirs, nn, d, axis, s, tr.dirs.get(d))
            };
            // Trace every owned beam; its hits go to the thread's bins, distributed with the
            // first generation.
            let body = |i: usize, w: &mut Worker| {
                let Worker {
                    tally,
                    bins,
                    stats,
                    outbox,
                    ..
                } = w;
                for d in 0..dirs {
                    for k in 0..per_dir {
                        let (axis, s) = (k / nn, k % nn);
                        if !owns(i, d, axis, s) {
                            continue;
                        }
                        let idx = tr.layout.index(slot, d, 0, 0) + k;
                        // SAFETY: beam `idx` of the balanced cell belongs to this thread alone
                        // (the split is a partition) and no thread deposits into this cell.
                        let p = unsafe { pending.take(idx) };
                        if p == Vec3::ZERO {
                            continue;
                        }
                        // SAFETY: as above; only the owner of a beam writes its gathered entry.
                        unsafe { gathered.add(idx, p.as_dvec3()) };
                        tally.processed += p.as_dvec3();
                        let mut out = SharedOutlet {
                            beams: pending,
                            write,
                            tally: &mut *tally,
                            bins: &mut *bins,
                            transport: tr,
                            stats: &mut *stats,
                            outbox: &mut *outbox,
                        };
                        tr.trace_beam(
                            leaf,
                            BeamAt {
                                dir: d,
                                axis,
                                sexel: s,
                            },
                            p.as_dvec3(),
                            &mut out,
                        );
                    }
                }
                let mut out = SharedOutlet {
                    beams: pending,
                    write,
                    tally,
                    bins,
                    transport: tr,
                    stats,
                    outbox,
                };
                out.flush();
            };
            self.phase(&body);
        }
        if matches!(write, Write::Pooled) {
            self.apply_pooled(&pending);
        }
        // Intra-cell generations: hits dealt round-robin, each distributed into every direction.
        let mut bins = std::mem::take(&mut scratch.bins);
        bins.clear();
        for w in &mut self.workers {
            bins.absorb(&w.bins);
            w.bins.clear();
        }
        let source: DVec3 = self.workers.iter().map(|w| w.tally.processed).sum();
        let mut hits_store = std::mem::take(&mut scratch.hits);
        tr.generations_with(
            tally,
            &mut bins,
            &mut hits_store,
            source,
            |bins, hits, _| {
                if drain::drain(&self.pool, &mut self.workers, tr, leaf, bins, hits) {
                    self.barriers += 1;
                }
                self.spread(tr, leaf, hits, &pending, &write, true, bins)
            },
        );
        scratch.hits = hits_store;
        scratch.bins = bins;
        self.write = write;
        self.finish(tally);
    }

    /// Clears every worker's books, sized for `tr`.
    fn reset(&mut self, tr: &Transport<'_>) {
        let cells = tr.layout.cells();
        for w in &mut self.workers {
            if w.tally.deposited.len() != cells {
                w.tally = Tally::new(cells);
            }
            w.tally.clear();
            w.bins.clear();
            w.outbox.resize_with(self.threads, Vec::new);
            w.outbox.iter_mut().for_each(Vec::clear);
        }
    }

    /// Merges every worker's books into `tally` (in worker order) and its counters into its
    /// stats.
    fn finish(&mut self, tally: &mut Tally) {
        for w in &mut self.workers {
            let bytes = w
                .outbox
                .iter()
                .map(|b| b.capacity() * std::mem::size_of::<Deposit>())
                .sum::<usize>() as u64;
            w.stats.peak_buffer_bytes = w.stats.peak_buffer_bytes.max(bytes);
            w.stats.beams += w.tally.beams;
            w.stats.hits += w.tally.hits;
            w.stats.directions_written += w.tally.directions_written;
            tally.absorb(&w.tally);
        }
    }

    /// `hits` dealt round-robin to the threads, each distributed into every direction (booked
    /// first when `book`: intra-cell generations are arrivals, emitters are not); arrivals
    /// merged into `bins`.
    #[allow(clippy::too_many_arguments)]
    fn spread(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &SharedBeams<'_>,
        write: &Write,
        book: bool,
        bins: &mut HitBins,
    ) {
        let (n, dirs) = (self.threads, tr.dirs.len());
        self.phase(&|i, w| {
            let Worker {
                tally,
                bins,
                stats,
                outbox,
                ..
            } = w;
            let mut out = SharedOutlet {
                beams: pending,
                write,
                tally,
                bins,
                transport: tr,
                stats,
                outbox,
            };
            for h in hits.iter().skip(i).step_by(n) {
                if book {
                    tr.book_hit(h, out.tally);
                }
                tr.distrib_light(leaf, h, 0..dirs, &mut out);
            }
            out.flush();
        });
        if matches!(write, Write::Pooled) {
            self.apply_pooled(pending);
        }
        for w in &mut self.workers {
            bins.absorb(&w.bins);
            w.bins.clear();
        }
    }

    /// [`Strategy::distribute`]: the emitters' hits dealt round-robin.
    pub(crate) fn distribute(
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
            self.reset(tr);
            let pending = SharedBeams::new(pending);
            let write = std::mem::replace(&mut self.write, Write::Atomic);
            self.spread(tr, leaf, hits, &pending, &write, false, bins);
            self.write = write;
            self.finish(tally);
        });
    }

    /// Pass 2 of pooled buffers: each owner applies every update filed for its cells.
    fn apply_pooled(&mut self, pending: &SharedBeams<'_>) {
        let n = self.threads;
        let boxes: Vec<Vec<Vec<Deposit>>> = self
            .workers
            .iter_mut()
            .map(|w| std::mem::take(&mut w.outbox))
            .collect();
        {
            let boxes = &boxes;
            self.phase(&|i, w| {
                for from in boxes {
                    for &(slot, index, power) in &from[i] {
                        debug_assert_eq!(slot as usize % n, i);
                        // SAFETY: in this phase thread i alone writes the beams of the cells it
                        // owns (slot % n == i); no other access to them happens.
                        let stored = unsafe { pending.add(index, power) };
                        w.tally.deposit(slot as usize, power, stored);
                    }
                }
            });
        }
        for (w, mut b) in self.workers.iter_mut().zip(boxes) {
            b.iter_mut().for_each(Vec::clear);
            w.outbox = b;
        }
    }

    pub(crate) fn stats(&self) -> RunStats {
        RunStats {
            threads: self.workers.iter().map(|w| w.stats).collect(),
            barriers: self.barriers,
            buffer_flushes: self.workers.iter().map(|w| w.stats.buffer_flushes).sum(),
        }
    }

    pub(crate) fn threads(&self) -> usize {
        self.threads
    }
}

macro_rules! shared_strategy {
    ($(#[$doc:meta])* $ty:ident, $name:literal, $split:expr, |$($arg:ident: $argty:ty),*| $write:expr) => {
        $(#[$doc])*
        #[derive(Debug)]
        pub struct $ty {
            engine: Engine,
        }

        impl $ty {
            /// Builds the strategy on a pool of `threads` workers started once.
            pub fn new(threads: usize, $($arg: $argty),*) -> Result<Self, ParallelError> {
                Ok(Self::with_pool(crate::pool(threads, $name)?, $($arg),*))
            }

            /// Builds the strategy on the caller's `pool`, as many workers as it has threads.
            #[must_use]
            pub fn with_pool(pool: Arc<rayon::ThreadPool>, $($arg: $argty),*) -> Self {
                $ty { engine: Engine::new($name, pool, $split, $write) }
            }

            /// The pool the strategy runs on, to share with shading or other work.
            #[must_use]
            pub fn pool(&self) -> &Arc<rayon::ThreadPool> {
                self.engine.pool()
            }

            /// Bytes of synchronisation state (locks).
            #[must_use]
            pub fn lock_bytes(&self) -> usize {
                self.engine.lock_bytes()
            }
        }

        impl Strategy for $ty {
            fn name(&self) -> &'static str {
                self.engine.name
            }

            fn threads(&self) -> usize {
                self.engine.threads()
            }

            fn balance_cell(&mut self, tr: &Transport<'_>, leaf: usize, pending: &mut [Vec3], gathered: &mut [Vec3], tally: &mut Tally, scratch: &mut Scratch) {
                self.engine.balance_cell(tr, leaf, pending, gathered, tally, scratch)
            }

            fn distribute(&mut self, tr: &Transport<'_>, leaf: usize, hits: &[Hit], pending: &mut [Vec3], tally: &mut Tally, bins: &mut HitBins) {
                self.engine.distribute(tr, leaf, hits, pending, tally, bins)
            }

            fn pool(&self) -> Option<&Arc<rayon::ThreadPool>> {
                Some(self.engine.pool())
            }

            fn stats(&self) -> RunStats {
                self.engine.stats()
            }
        }
    };
}

shared_strategy!(
    /// Paper section 5.2, locks: directions divided among threads; each write to a sexel under
    /// that beam's lock, striped over `stripes` parking_lot mutexes (1 byte each, so 4096
    /// stripes cost 4 KiB; per-sexel locks would cost one byte per beam, 1/24 of the field).
    Locks, "locks", Split::Directions, |stripes: usize| Write::Locked(Stripes::new(stripes))
);
shared_strategy!(
    /// Lock-free accumulation: directions divided among threads; each write a compare-and-swap
    /// loop on the bits of each channel.
    Atomics, "atomics", Split::Directions, | | Write::Atomic
);
shared_strategy!(
    /// Paper section 5.2, the first-order static split by faces: the six faces of the cell
    /// dealt round-robin to threads; writes under striped locks (4096 stripes).
    FaceSplit, "face-split", Split::Faces, | | Write::Locked(Stripes::new(4096))
);
shared_strategy!(
    /// Paper section 5.2, the first-order static split by sexels: the sexels of every face dealt
    /// round-robin to threads; writes under striped locks (4096 stripes).
    SexelSplit, "sexel-split", Split::Sexels, | | Write::Locked(Stripes::new(4096))
);
shared_strategy!(
    /// Paper section 5.2, private buffers: directions divided among threads; updates collected
    /// in a thread-private buffer of `capacity` entries, written back under one global lock when
    /// full.
    PrivateBuffers, "private-buffers", Split::Directions, |capacity: usize| Write::Private { cap: capacity.max(1), lock: parking_lot::Mutex::new(()) }
);
shared_strategy!(
    /// Paper section 5.2, pooled buffers: the cells (and so their sexels) preassigned to threads
    /// round-robin; each thread keeps one buffer per owner; pass 1 traces and files updates by
    /// owner, pass 2 each owner applies all updates for its cells.
    PooledBuffers, "pooled-buffers", Split::Directions, | | Write::Pooled
);
