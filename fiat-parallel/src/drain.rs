//! Making a generation's hits from its bins on a pool's threads: the parallel form of
//! [`HitBins::drain_into`], shared by the pooled strategies. Owns the cutting of the bins into
//! blocks and the order the blocks' hits are put back in; must not distribute them.
//!
//! Turning a bin into a hit is the one step of intra-cell inter-reflection that every strategy
//! ran on one thread while the others waited: on a glossy material each bin is a hit whose
//! exact normalisation sums its lobe over all D directions.

use crate::phase::{self, Clocked};
use fiat_core::kernel::{Hit, HitBins, Transport};
use rayon::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Bins a thread takes at a time. Blocks of 2, 4 and 8 made no measurable difference (scene 3a
/// at two threads, 15 interleaved runs each: fastest 0.840, 0.839, 0.839 s).
const BLOCK: usize = 8;

/// Fewest bins made on several threads; fewer are made on the calling thread, where a phase's
/// hand-over would cost more than it saves. Scene 3a's generations hold 16 to 63 bins in 206
/// of 273 cases (70% of its bins). Against the drain on one thread, two A/B runs of scene 3a at
/// two threads (15 interleaved runs each) gave medians 0.854 / 0.862 s and 0.855 / 0.852 s,
/// fastest runs 0.839 / 0.846 s and 0.835 / 0.839 s: a gain of about 0.5% (the serial 12 ms it
/// takes off predicts that), seen in the fastest runs, inside the noise of the medians.
const PARALLEL_FROM: usize = 16;

/// Blocks of [`BLOCK`] bins that `len` bins make.
fn block_count(len: usize) -> usize {
    len.div_ceil(BLOCK)
}

/// The bins of block `b` of `len`.
fn block(len: usize, b: usize) -> Range<usize> {
    b * BLOCK..((b + 1) * BLOCK).min(len)
}

/// Drains `bins` into `hits` on the calling thread, and says so, where `threads` or the bins
/// are too few for more.
fn on_one_thread(
    threads: usize,
    tr: &Transport<'_>,
    leaf: usize,
    bins: &mut HitBins,
    hits: &mut Vec<Hit>,
) -> bool {
    let alone = threads <= 1 || bins.len() < PARALLEL_FROM;
    if alone {
        bins.drain_into(tr, leaf, hits);
    }
    alone
}

/// The hits of block `b` of `bins`.
fn made_block(tr: &Transport<'_>, leaf: usize, bins: &HitBins, b: usize) -> Vec<Hit> {
    let mut made = Vec::new();
    bins.make_hits(tr, leaf, block(bins.len(), b), &mut made);
    made
}

/// Empties `bins` into `hits` as [`HitBins::drain_into`] does, the same hits in the same order,
/// made by `workers` (blocks of bins taken from a shared counter) when there are at least
/// [`PARALLEL_FROM`] bins and more than one worker. Returns whether it ran a phase (a barrier).
pub(crate) fn drain<W: Clocked>(
    pool: &rayon::ThreadPool,
    workers: &mut [W],
    tr: &Transport<'_>,
    leaf: usize,
    bins: &mut HitBins,
    hits: &mut Vec<Hit>,
) -> bool {
    let len = bins.len();
    if on_one_thread(workers.len(), tr, leaf, bins, hits) {
        return false;
    }
    let blocks = block_count(len);
    let next = AtomicUsize::new(0);
    // Per worker: the blocks it made, each with its hits.
    let mut made: Vec<Vec<(usize, Vec<Hit>)>> = vec![Vec::new(); workers.len()];
    let shared = &*bins;
    phase::run(pool, &mut made, workers, &|_, mine, _| loop {
        let b = next.fetch_add(1, Ordering::Relaxed);
        if b >= blocks {
            break;
        }
        mine.push((b, made_block(tr, leaf, shared, b)));
    });
    let mut all: Vec<(usize, Vec<Hit>)> = made.into_iter().flatten().collect();
    all.sort_unstable_by_key(|&(b, _)| b);
    debug_assert!(all.iter().enumerate().all(|(i, &(b, _))| i == b));
    for (_, block) in all {
        hits.extend(block);
    }
    bins.clear();
    true
}

/// [`drain`] for a strategy without phases: the blocks made by rayon's work stealing on `pool`
/// (`threads` of them), put back in order by `collect`.
pub(crate) fn drain_stealing(
    pool: &rayon::ThreadPool,
    threads: usize,
    tr: &Transport<'_>,
    leaf: usize,
    bins: &mut HitBins,
    hits: &mut Vec<Hit>,
) -> bool {
    let len = bins.len();
    if on_one_thread(threads, tr, leaf, bins, hits) {
        return false;
    }
    let shared = &*bins;
    let blocks: Vec<Vec<Hit>> = pool.install(|| {
        (0..block_count(len))
            .into_par_iter()
            .map(|b| made_block(tr, leaf, shared, b))
            .collect()
    });
    hits.extend(blocks.into_iter().flatten());
    bins.clear();
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phase::tests::W;
    use fiat_core::glam::DVec3;
    use fiat_core::kernel::Arrival;
    use fiat_core::{SolveOptions, Solver};

    /// Bins of scene 3a's most crowded leaf: light arriving on each of its triangles from
    /// every `step`-th direction (a bin per direction on its glossy mirror).
    fn crowded(solver: &Solver, step: usize) -> (usize, HitBins) {
        let tr = solver.transport();
        let leaves = solver.octree().leaves();
        let leaf = (0..leaves.len())
            .max_by_key(|&l| leaves[l].triangle_count())
            .unwrap();
        let mut bins = HitBins::default();
        for (i, &t) in solver.octree().leaf_triangles(leaf).iter().enumerate() {
            for dir in (i % step..tr.dirs.len()).step_by(step) {
                bins.add(
                    Arrival {
                        triangle: t,
                        dir: dir as u32,
                        point: leaves[leaf].bounds.center(),
                        power: DVec3::new(1.0, 0.5, 0.25) * (1 + dir) as f64,
                        patch: Arrival::INTRA,
                    },
                    &tr,
                );
            }
        }
        (leaf, bins)
    }

    #[test]
    fn hits_made_on_threads_are_the_serial_drain_in_order() {
        let solver = Solver::new(&fiat_core::scenes::scene3a(), SolveOptions::default()).unwrap();
        let tr = solver.transport();
        let mut sizes = Vec::new();
        for step in [1, 7, 40, 400] {
            let (leaf, bins) = crowded(&solver, step);
            sizes.push(bins.len());
            let mut want = Vec::new();
            bins.clone().drain_into(&tr, leaf, &mut want);
            for threads in [1, 2, 4] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let parallel = threads > 1 && bins.len() >= PARALLEL_FROM;
                let mut workers: Vec<W> = (0..threads).map(|_| W::default()).collect();
                let (mut phased, mut stolen) = (bins.clone(), bins.clone());
                let (mut a, mut b) = (Vec::new(), Vec::new());
                let ran =
                    pool.install(|| drain(&pool, &mut workers, &tr, leaf, &mut phased, &mut a));
                assert_eq!(ran, parallel, "{} bins x{threads}", bins.len());
                let ran = drain_stealing(&pool, threads, &tr, leaf, &mut stolen, &mut b);
                assert_eq!(ran, parallel, "{} bins x{threads}", bins.len());
                let what = format!("{} bins on {threads} threads", bins.len());
                assert_eq!(a, want, "{what}: phased drain");
                assert_eq!(b, want, "{what}: work-stealing drain");
                assert!(phased.is_empty() && stolen.is_empty(), "{what}: bins left");
            }
        }
        // Both sides of the threshold were tried.
        assert!(
            sizes.iter().any(|&n| n >= PARALLEL_FROM) && sizes.iter().any(|&n| n < PARALLEL_FROM),
            "bins {sizes:?}"
        );
    }
}
