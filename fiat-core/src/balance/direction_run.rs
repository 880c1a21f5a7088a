//! The run of a contiguous range of directions (paper section 6, direction ownership): the
//! part of the field, the books and the arrivals that whoever owns those directions writes
//! without a lock, and the two phases of `BalanceCell` over it. Shared by every scheduler of
//! direction ownership (threads in fiat-parallel, processes in fiat-mpi), so the kernels are
//! written once.
//!
//! Owns the loops of the two phases over one run; must not decide who owns which run, nor
//! merge runs (the merging of arrivals is [`HitBins::absorb`], of books [`Tally::absorb`]).

use super::{BeamAt, DirectOutlet, Hit, HitBins, ReadyHits, Transport};
use crate::budget::Tally;
use glam::Vec3;
use std::ops::Range;

/// A range of directions with its run of both beam arrays, its books and its arrivals.
#[derive(Debug)]
pub struct DirectionRun<'p> {
    /// The pending beams of the directions, from field index `offset` on.
    pub pending: &'p mut [Vec3],
    /// The gathered beams, laid out as `pending` (may be empty where phase 1 is not run).
    pub gathered: &'p mut [Vec3],
    /// Field index of `pending[0]`.
    pub offset: usize,
    /// The directions.
    pub dirs: Range<usize>,
    /// What the run's beams and directions booked.
    pub tally: &'p mut Tally,
    /// Arrivals made by the run's beams and directions.
    pub bins: &'p mut HitBins,
}

impl DirectionRun<'_> {
    /// Phase 1 for the run: every pending beam of `leaf` (stored in `slot`) in the run's
    /// directions moved to `gathered` and traced (`BeamIntersect`); its hits merge into the
    /// run's bins, its misses propagate into the same directions of other cells.
    pub fn intersect(&mut self, tr: &Transport<'_>, leaf: usize, slot: usize) {
        let layout = tr.layout;
        let nn = layout.sexels() * layout.sexels();
        let per_dir = layout.beams_per_cell_direction();
        for d in self.dirs.clone() {
            let start = layout.index(slot, d, 0, 0) - self.offset;
            for k in 0..per_dir {
                let idx = start + k;
                let p = self.pending[idx];
                if p == Vec3::ZERO {
                    continue;
                }
                self.pending[idx] = Vec3::ZERO;
                self.gathered[idx] += p;
                let power = p.as_dvec3();
                self.tally.processed += power;
                let mut out = self.outlet(tr);
                let beam = BeamAt {
                    dir: d,
                    axis: k / nn,
                    sexel: k % nn,
                };
                tr.trace_beam(leaf, beam, power, &mut out);
            }
        }
    }

    /// The outlet that writes into the run (for `DistribLight` into its directions).
    pub fn outlet<'a>(&'a mut self, tr: &'a Transport<'a>) -> DirectOutlet<'a> {
        DirectOutlet {
            pending: &mut *self.pending,
            offset: self.offset,
            tally: &mut *self.tally,
            bins: &mut *self.bins,
            transport: tr,
        }
    }

    /// Beams of `leaf` (in `slot`) still holding power in the run's directions: phase 1's
    /// work left.
    #[must_use]
    pub fn waiting(&self, tr: &Transport<'_>, slot: usize) -> u64 {
        let per_dir = tr.layout.beams_per_cell_direction();
        self.dirs
            .clone()
            .map(|d| {
                let start = tr.layout.index(slot, d, 0, 0) - self.offset;
                let run = &self.pending[start..start + per_dir];
                run.iter().filter(|p| **p != Vec3::ZERO).count() as u64
            })
            .sum()
    }
}

/// Phase 2 for some runs: `hits` (in their global order) distributed into the runs'
/// directions, hit by hit (the hit's data stays in cache), each hit over every run in one
/// pass ([`Transport::distrib_ready_parts`]): the same writes, in the same order, as run by
/// run.
pub fn distribute_runs<'a, 'p: 'a>(
    tr: &'a Transport<'a>,
    leaf: usize,
    runs: impl IntoIterator<Item = &'a mut DirectionRun<'p>>,
    hits: &[Hit],
) {
    distribute_ready(tr, &tr.ready_hits(leaf, hits), runs, hits);
}

/// [`distribute_runs`] with the hits' setup made once beforehand (`ready`, from
/// [`Transport::ready_hits`] of the same `hits`), for a phase whose threads take a few runs at
/// a time: the same writes.
pub fn distribute_ready<'a, 'p: 'a>(
    tr: &'a Transport<'a>,
    ready: &ReadyHits<'_>,
    runs: impl IntoIterator<Item = &'a mut DirectionRun<'p>>,
    hits: &[Hit],
) {
    let mut parts: Vec<_> = runs
        .into_iter()
        .map(|r| (r.dirs.clone(), r.outlet(tr)))
        .collect();
    for (i, h) in hits.iter().enumerate() {
        tr.distrib_ready_parts(ready, i, h, &mut parts);
    }
}

/// The directions of run `i` of `count` over `dirs` directions: the cut every scheduler of
/// direction ownership uses, so runs (and the order of every sum over them) agree.
#[must_use]
pub fn run_dirs(i: usize, count: usize, dirs: usize) -> Range<usize> {
    i * dirs / count..(i + 1) * dirs / count
}
