//! `SliceSolver`: the solver of one process of a distributed solve, holding the beams of one
//! contiguous range of directions (paper section 6's direction ownership, across processes;
//! issue 19). Every process builds the same octree and books; each stores and balances only
//! its own directions' beams, so the light field is cut among them.
//!
//! Owns the sliced solver's surface: what may be asked of a solver that holds part of the
//! field (balance, books, its slice) and the assembling of the whole field once solved. Must
//! not exchange anything itself: the caller's [`Setup`] and balancer do, so that every
//! process books what all of them stored (`fiat-mpi` schedules them). Shading needs the whole
//! field: [`SliceSolver::into_whole`].

use crate::balance::Transport;
use crate::budget::{Budget, CellBudget};
use crate::error::{FiatError, Result};
use crate::field::LightField;
use crate::progress::Progress;
use crate::scene::Scene;
use crate::setup::Setup;
use crate::solve::{BalanceCell, SolveOptions, SolveReport, Solver};
use glam::Vec3;
use std::ops::{ControlFlow, Range};

/// A solver that holds the beams of directions [`SliceSolver::owned`] alone.
///
/// Its setup and balancer must write only into its directions (the arrays they get are its
/// run of the field, from field index [`SliceSolver::offset`]) and fill the tally with what
/// every slice booked, merged in one order on every process: then every process holds the
/// same books and chooses the same cells.
#[derive(Debug)]
pub struct SliceSolver {
    solver: Solver,
}

impl SliceSolver {
    /// Builds the octree and the dark field of `scene` under `options`, holding directions
    /// `owned`: everything that can fail on one process alone (the memory limit counts the
    /// slice), before any light is exchanged. An empty range, or one beyond the directions,
    /// is [`FiatError::InvalidOption`].
    pub fn prepare(scene: &Scene, options: SolveOptions, owned: Range<usize>) -> Result<Self> {
        Ok(SliceSolver {
            solver: Solver::prepare_slice(scene, options, owned)?,
        })
    }

    /// Puts the light of every source of `scene` (the scene it was prepared for) into the
    /// slice, the area emitters' distributed by `setup` ([`Solver::new_with`]). Fails, on
    /// every process alike, only if the scene emits nothing.
    pub fn light(self, scene: &Scene, setup: impl Setup) -> Result<Self> {
        Ok(SliceSolver {
            solver: self.solver.light(scene, setup)?,
        })
    }

    /// The directions whose beams this solver holds.
    #[must_use]
    pub fn owned(&self) -> Range<usize> {
        self.solver.field().owned()
    }

    /// Field index of the first beam held.
    #[must_use]
    pub fn offset(&self) -> usize {
        self.solver.field_offset()
    }

    /// The held run of the field.
    #[must_use]
    pub fn field(&self) -> &LightField {
        self.solver.field()
    }

    /// The kernels' read-only view.
    #[must_use]
    pub fn transport(&self) -> Transport<'_> {
        self.solver.transport()
    }

    /// Balances the next cell with `balance` ([`Solver::step_with`]); the leaf, or `None`
    /// once the solve stopped.
    pub fn step_with(&mut self, balance: impl BalanceCell) -> Option<usize> {
        let mut balance = balance;
        self.solver
            .step_with(|tr, leaf, p, g, t, s| balance(tr, leaf, p, g, t, s))
    }

    /// Solves to the stop with `balance`, `observe` after every balance
    /// ([`Solver::solve_observed_with`]).
    pub fn solve_observed_with(
        &mut self,
        observe: impl FnMut(&Progress) -> ControlFlow<()>,
        balance: impl BalanceCell,
    ) -> SolveReport {
        self.solver.solve_observed_with(observe, balance)
    }

    /// The state now.
    #[must_use]
    pub fn report(&self) -> SolveReport {
        self.solver.report()
    }

    /// The global budget (every slice's light).
    #[must_use]
    pub fn budget(&self) -> &Budget {
        self.solver.budget()
    }

    /// Per-leaf budgets.
    #[must_use]
    pub fn cells(&self) -> &[CellBudget] {
        self.solver.cells()
    }

    /// The options.
    #[must_use]
    pub fn options(&self) -> &SolveOptions {
        self.solver.options()
    }

    /// Balances made.
    #[must_use]
    pub fn balances(&self) -> usize {
        self.solver.balances()
    }

    /// The solver of the whole field: this one's books with every direction's beams,
    /// `pending` and `gathered` in the layout's order (the slices' runs one after another),
    /// to shade, save or continue. The lengths must be the whole field's.
    pub fn into_whole(self, pending: Vec<Vec3>, gathered: Vec<Vec3>) -> Result<Solver> {
        let len = self.solver.field().layout().len();
        let got = (pending.len(), gathered.len());
        self.solver
            .with_whole_field(pending, gathered)
            .ok_or_else(|| FiatError::InvalidOption {
                field: "assembled light field",
                value: format!("{} pending and {} gathered beams", got.0, got.1),
                bound: format!("{len} beams each"),
            })
    }
}
