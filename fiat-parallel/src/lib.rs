//! # fiat-parallel
//!
//! The paper's parallel strategies (sections 5 to 7) behind one trait, [`Strategy`]: each
//! balances one cell with the kernels of fiat-core and differs from the others only in how it
//! schedules and synchronises them. The solver loop (which cell next, the budgets) is
//! fiat-core's, the same for every strategy, so they run and compare on the same work.
//!
//! Strategies: [`Serial`] (the reference), [`FaceSplit`], [`SexelSplit`], [`Locks`],
//! [`PrivateBuffers`], [`PooledBuffers`] (the paper's first-order schemes),
//! [`DirectionOwnership`] (the paper's scheme, Figure 7, with ownership dealt in chunks),
//! [`Atomics`] (lock-free accumulation) and [`RayonReduce`] (work stealing with folds and a
//! reduce). [`ParallelSolver`] holds a solver and the strategy that balances it, so that the
//! setup's emitter light ([`Strategy::distribute`]) and every balance run on the same threads;
//! the functions [`solver`], [`solve`], [`solve_observed`], [`step`] and [`solve_progressive`]
//! do the same for a solver and a strategy kept apart. Every strategy builds its own rayon pool,
//! or runs on the caller's (`with_pool`), shared with shading and the caller's own work.
//! `unsafe` lives in one module (`shared`), used only by the strategies whose threads write any
//! sexel; the timing of phases is one module (`phase`), shared by the pooled strategies.
#![deny(missing_docs)]

mod claim_order;
mod direction_ownership;
mod drain;
mod parallel_solver;
mod phase;
mod rayon_reduce;
mod serial;
pub mod shading;
mod shared;
mod shared_write;
mod stats;
mod threads;

pub use direction_ownership::DirectionOwnership;
pub use parallel_solver::ParallelSolver;
/// The rayon of the strategies' pools, so that a caller builds a pool to share
/// (`with_pool` constructors) without a rayon of another version.
pub use rayon;
pub use rayon_reduce::RayonReduce;
pub use serial::Serial;
pub use shared_write::{Atomics, FaceSplit, Locks, PooledBuffers, PrivateBuffers, SexelSplit};
pub use stats::{RunStats, ThreadStats, LATE_START};
pub use threads::{available_cores, max_threads, pool, worker_count};

use fiat_core::glam::Vec3;
use fiat_core::kernel::{Hit, HitBins, Scratch, Tally, Transport};
use fiat_core::setup::Setup;
use fiat_core::shoot::{Sample, Shot};
use fiat_core::{Budget, FiatError, Lub, Scene, Shader, SolveOptions, SolveReport, Solver};
use std::ops::ControlFlow;

/// A way of balancing one cell, possibly on several threads.
///
/// Contract (that of [`Transport::balance_cell`]): move every pending beam of `leaf` to
/// `gathered`, trace it with the fiat-core kernels, and book everything in `tally` (merging
/// per-thread tallies into it). Implement it outside this crate to try a new strategy; the
/// equivalence tests in `tests/` show what it must agree with. `Send`, so that a boxed
/// strategy can solve on a thread of the caller's choosing.
pub trait Strategy: Send {
    /// Kebab-case name, as used on command lines and in reports.
    fn name(&self) -> &'static str;
    /// Worker threads the strategy uses.
    fn threads(&self) -> usize;
    /// Balances `leaf`.
    fn balance_cell(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        pending: &mut [Vec3],
        gathered: &mut [Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    );
    /// `DistribLight` of a batch of `hits` of `leaf` into every direction, the work of the
    /// setup's area emitters ([`Solver::new_with`], used by [`solver`]): what
    /// [`Transport::distribute`] does (the default, serial), on the strategy's threads.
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
    /// Casts the setup's shot rays ([`Setup::cast`]): each sample's with
    /// [`Transport::cast_sample`], on the strategy's pool when it has one (the samples shared
    /// among its threads), in turn otherwise. The shots are the same either way.
    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        shading::cast_on(self.pool().map(|p| &**p), tr, samples, shots);
    }
    /// What the strategy counted so far, per thread.
    fn stats(&self) -> RunStats;
    /// The rayon pool the strategy runs on, if it has one, to share with shading
    /// ([`ParallelSolver::shade`]) or the caller's work. `None` (the default) for a strategy
    /// without a pool.
    fn pool(&self) -> Option<&std::sync::Arc<rayon::ThreadPool>> {
        None
    }
}

/// A boxed strategy is a strategy ([`ParallelSolver`]'s default), whatever its type.
impl<S: Strategy + ?Sized> Strategy for Box<S> {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn threads(&self) -> usize {
        (**self).threads()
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
        (**self).balance_cell(tr, leaf, pending, gathered, tally, scratch);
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
        (**self).distribute(tr, leaf, hits, pending, tally, bins);
    }

    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        (**self).cast(tr, samples, shots);
    }

    fn stats(&self) -> RunStats {
        (**self).stats()
    }

    fn pool(&self) -> Option<&std::sync::Arc<rayon::ThreadPool>> {
        (**self).pool()
    }
}

/// Why a parallel solve failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ParallelError {
    /// A worker panicked; the solve was abandoned (its budget is not trustworthy).
    #[error("a worker of strategy `{strategy}` panicked: {message}")]
    WorkerPanicked {
        /// Strategy name.
        strategy: &'static str,
        /// The panic's message.
        message: String,
    },
    /// No strategy has that name.
    #[error("unknown strategy `{name}`; known: serial, face-split, sexel-split, locks, private-buffers, pooled-buffers, direction-ownership, atomics, rayon-reduce")]
    UnknownStrategy {
        /// The name asked for.
        name: String,
    },
    /// The scene or the options were refused.
    #[error(transparent)]
    Setup(#[from] FiatError),
    /// More threads were asked for than [`max_threads`] allows.
    #[error("{asked} threads asked for, over the bound of {max} (64, or 8 per core of the {cores} here)")]
    TooManyThreads {
        /// Threads asked for.
        asked: usize,
        /// The bound, [`max_threads`].
        max: usize,
        /// Cores of this machine.
        cores: usize,
    },
    /// The worker pool could not be started.
    #[error("could not start the worker pool: {message}")]
    Pool {
        /// The system's reason.
        message: String,
    },
}

/// A strategy scheduling a solver's setup ([`Setup`]).
struct StrategySetup<'s>(&'s mut dyn Strategy);

impl Setup for StrategySetup<'_> {
    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        self.0.distribute(tr, leaf, hits, pending, tally, bins);
    }

    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        self.0.cast(tr, samples, shots);
    }

    fn for_each(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        match self.0.pool() {
            Some(pool) => pool.install(|| {
                use rayon::prelude::*;
                (0..n).into_par_iter().for_each(f);
            }),
            None => (0..n).for_each(f),
        }
    }
}

/// [`Solver::new`] with `strategy` distributing the area emitters' light and casting their shot
/// rays, so that the setup's light transport runs on the strategy's threads too.
pub fn solver(
    scene: &Scene,
    options: SolveOptions,
    strategy: &mut dyn Strategy,
) -> Result<Solver, ParallelError> {
    let name = strategy.name();
    guard(name, || {
        Solver::new_with(scene, options, StrategySetup(strategy))
    })?
    .map_err(ParallelError::from)
}

/// Runs `solver` to its stop with `strategy` balancing every cell. A panicking worker becomes
/// [`ParallelError::WorkerPanicked`], never a hang.
pub fn solve(
    solver: &mut Solver,
    strategy: &mut dyn Strategy,
) -> Result<SolveReport, ParallelError> {
    let name = strategy.name();
    guard(name, || {
        while solver
            .step_with(|tr, leaf, pending, gathered, tally, scratch| {
                strategy.balance_cell(tr, leaf, pending, gathered, tally, scratch)
            })
            .is_some()
        {}
        solver.report()
    })
}

/// [`Solver::step`] with `strategy` balancing the cell: the next cell balanced (`None` once the
/// solve has stopped), for callers that run their own loop (saving, shading, reporting between
/// balances). A panicking worker becomes [`ParallelError::WorkerPanicked`].
pub fn step(
    solver: &mut Solver,
    strategy: &mut dyn Strategy,
) -> Result<Option<usize>, ParallelError> {
    let name = strategy.name();
    guard(name, || {
        solver.step_with(|tr, leaf, pending, gathered, tally, scratch| {
            strategy.balance_cell(tr, leaf, pending, gathered, tally, scratch)
        })
    })
}

/// [`Solver::solve_progressive`] with `strategy` balancing every cell: every `every` balances
/// `lub` is brought up to date and handed to `observe`, which may stop the solve.
pub fn solve_progressive(
    solver: &mut Solver,
    strategy: &mut dyn Strategy,
    shader: &Shader,
    lub: &mut Lub,
    every: usize,
    observe: impl FnMut(&Lub, &Budget, usize) -> ControlFlow<()>,
) -> Result<SolveReport, ParallelError> {
    let name = strategy.name();
    guard(name, || {
        solver.solve_progressive_with(
            shader,
            lub,
            every,
            observe,
            |tr, leaf, pending, gathered, tally, scratch| {
                strategy.balance_cell(tr, leaf, pending, gathered, tally, scratch)
            },
        )
    })
}

/// [`Solver::solve_observed`] with `strategy` balancing every cell: after every balance
/// `observe` gets the [`fiat_core::Progress`] so far, and may stop the solve.
pub fn solve_observed(
    solver: &mut Solver,
    strategy: &mut dyn Strategy,
    observe: impl FnMut(&fiat_core::Progress) -> ControlFlow<()>,
) -> Result<SolveReport, ParallelError> {
    let name = strategy.name();
    guard(name, || {
        solver.solve_observed_with(observe, |tr, leaf, pending, gathered, tally, scratch| {
            strategy.balance_cell(tr, leaf, pending, gathered, tally, scratch)
        })
    })
}

/// Runs `f`, turning a panic (of the caller or, propagated by the pool, of a worker) into an
/// error.
fn guard<T>(strategy: &'static str, f: impl FnOnce() -> T) -> Result<T, ParallelError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|e| {
        ParallelError::WorkerPanicked {
            strategy,
            message: e
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| e.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into()),
        }
    })
}

/// Strategy names accepted by [`by_name`], in the kebab-case used everywhere.
pub const NAMES: [&str; 9] = [
    "serial",
    "face-split",
    "sexel-split",
    "locks",
    "private-buffers",
    "pooled-buffers",
    "direction-ownership",
    "atomics",
    "rayon-reduce",
];

/// The strategy called `name` on `threads` threads (0: one per core; at most
/// [`max_threads`]), with its default tunables.
pub fn by_name(name: &str, threads: usize) -> Result<Box<dyn Strategy>, ParallelError> {
    match name {
        "serial" => Ok(Box::new(Serial::new())),
        "direction-ownership" => Ok(Box::new(DirectionOwnership::deterministic(threads)?)),
        "face-split" => Ok(Box::new(FaceSplit::new(threads)?)),
        "sexel-split" => Ok(Box::new(SexelSplit::new(threads)?)),
        "locks" => Ok(Box::new(Locks::new(threads, 4096)?)),
        "atomics" => Ok(Box::new(Atomics::new(threads)?)),
        "private-buffers" => Ok(Box::new(PrivateBuffers::new(threads, 4096)?)),
        "pooled-buffers" => Ok(Box::new(PooledBuffers::new(threads)?)),
        "rayon-reduce" => Ok(Box::new(RayonReduce::new(threads)?)),
        other => Err(ParallelError::UnknownStrategy {
            name: other.to_owned(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_strategy_can_move_to_another_thread() {
        fn solve_elsewhere(s: Box<dyn Strategy>) -> &'static str {
            std::thread::spawn(move || s.name()).join().unwrap()
        }
        for name in NAMES {
            assert_eq!(solve_elsewhere(by_name(name, 2).unwrap()), name);
        }
    }
}
