//! How a solver's setup schedules the first flight of its area emitters (paper section 2;
//! docs/design.md section 3): the hook through which a parallel strategy runs the setup's
//! kernels on its threads. Owns the [`Setup`] trait only; the kernels it schedules are
//! [`Transport::distribute`] and [`Transport::cast_sample`], and it must not touch the budget.

use crate::balance::{Hit, HitBins, Transport};
use crate::budget::Tally;
use crate::shoot::{Sample, Shot};
use glam::Vec3;

/// The setup's light transport, scheduled by its implementor ([`crate::Solver::new_with`]);
/// [`Serial`] runs it on the calling thread.
pub trait Setup {
    /// `DistribLight` of a batch of `hits` of `leaf` into every direction: what
    /// [`Transport::distribute`] does (the default calls it).
    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        tr.distribute(leaf, hits, pending, tally, bins);
    }

    /// Casts the rays of every sample: `shots[i]` (empty on entry) gets what
    /// [`Transport::cast_sample`] appends for `samples[i]`. The default casts them in turn.
    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        for (s, out) in samples.iter().zip(shots) {
            tr.cast_sample(s, out);
        }
    }

    /// Runs `f` for every index below `n`, in any order: the setup's work that is
    /// independent per item (each cell's sources, [`crate::hit_paths::HitPaths::sources`]),
    /// on the setup's threads. The default runs them in turn.
    fn for_each(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        for i in 0..n {
            f(i);
        }
    }
}

/// The setup of [`crate::Solver::new`]: every kernel in turn, on the calling thread.
#[derive(Clone, Copy, Debug, Default)]
pub struct Serial;

impl Setup for Serial {}

/// A setup lent for one solve: the caller keeps it (and what it counted) afterwards.
impl<S: Setup + ?Sized> Setup for &mut S {
    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        (**self).distribute(tr, leaf, hits, pending, tally, bins);
    }

    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        (**self).cast(tr, samples, shots);
    }

    fn for_each(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        (**self).for_each(n, f);
    }
}
