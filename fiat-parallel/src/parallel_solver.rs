//! A solver bound to the strategy that balances it (sections 5 to 7 run through section 4's
//! loop): the setup's emitter light and every balance go to the same strategy, so a solve
//! cannot be started with one strategy and run with another, and panics of its workers are
//! always turned into errors.
//!
//! Owns the pairing only; the loop is fiat-core's [`Solver`], the kernels are the strategy's.

use crate::shading::{RayonShade, ShadeStrategy};
use crate::{ParallelError, Strategy};
use fiat_core::{
    Camera, Lub, Progress, Scene, ShadeOptions, Shader, SolveOptions, SolveReport, Solver,
};
use std::ops::ControlFlow;

/// A [`Solver`] and its [`Strategy`], built together ([`crate::solver`]) and run together
/// ([`crate::solve`], [`crate::solve_observed`], [`crate::step`]). Reads as the solver it holds
/// (`Deref`): its budget, report, renders and saves.
///
/// ```
/// use fiat_parallel::{DirectionOwnership, ParallelSolver};
/// let scene = fiat_core::scenes::scene2a();
/// let options = fiat_core::SolveOptions::default().with_directions(48).with_max_depth(2);
/// let mut solver = ParallelSolver::new(&scene, options, DirectionOwnership::new(2)?)?;
/// let report = solver.solve()?;
/// assert!(report.budget.relative_imbalance() < 1e-6);
/// let image = solver.shade(fiat_core::Camera { width: 16, height: 16, ..scene.view() })?;
/// assert_eq!(image.width(), 16);
/// # Ok::<(), fiat_parallel::ParallelError>(())
/// ```
#[derive(Debug)]
pub struct ParallelSolver<S: Strategy = Box<dyn Strategy>> {
    solver: Solver,
    strategy: S,
}

impl<S: Strategy> ParallelSolver<S> {
    /// Builds the solver for `scene` under `options`, the area emitters' light distributed on
    /// `strategy`'s threads ([`crate::solver`]).
    pub fn new(
        scene: &Scene,
        options: SolveOptions,
        mut strategy: S,
    ) -> Result<Self, ParallelError> {
        let solver = crate::solver(scene, options, &mut strategy)?;
        Ok(ParallelSolver { solver, strategy })
    }

    /// Pairs a solver built otherwise (resumed from a checkpoint, say) with `strategy`.
    pub fn from_parts(solver: Solver, strategy: S) -> Self {
        ParallelSolver { solver, strategy }
    }

    /// Runs the solve to its stop ([`crate::solve`]).
    pub fn solve(&mut self) -> Result<SolveReport, ParallelError> {
        crate::solve(&mut self.solver, &mut self.strategy)
    }

    /// Runs the solve to its stop, `observe` called after every balance ([`crate::solve_observed`]).
    pub fn solve_observed(
        &mut self,
        observe: impl FnMut(&Progress) -> ControlFlow<()>,
    ) -> Result<SolveReport, ParallelError> {
        crate::solve_observed(&mut self.solver, &mut self.strategy, observe)
    }

    /// Balances the next cell ([`crate::step`]): the cell, or `None` once the solve stopped.
    pub fn step(&mut self) -> Result<Option<usize>, ParallelError> {
        crate::step(&mut self.solver, &mut self.strategy)
    }

    /// The solved light seen from `camera` under the default [`ShadeOptions`], shaded on the
    /// strategy's pool where it has one ([`Strategy::pool`]), on this thread otherwise.
    pub fn shade(&self, camera: Camera) -> Result<Lub, ParallelError> {
        self.shade_with(camera, ShadeOptions::default())
    }

    /// [`ParallelSolver::shade`] under `options`.
    pub fn shade_with(&self, camera: Camera, options: ShadeOptions) -> Result<Lub, ParallelError> {
        Ok(match self.strategy.pool() {
            Some(pool) => {
                crate::shading::first_flight_on(pool, &self.solver);
                let shader =
                    crate::shading::shader_on(pool, &self.solver.transport(), camera, options)?;
                let mut lub = shader.new_lub();
                RayonShade::with_pool(pool.clone()).shade(
                    &shader,
                    &self.solver.light_view(),
                    &mut lub,
                );
                lub
            }
            None => self
                .solver
                .render(&Shader::new(&self.solver.transport(), camera, options)?),
        })
    }

    /// The solver, to change what the strategy does not own (an [`fiat_core::Interrupt`],
    /// the threshold of a continued solve).
    pub fn solver_mut(&mut self) -> &mut Solver {
        &mut self.solver
    }

    /// The strategy, for its statistics ([`Strategy::stats`]).
    pub fn strategy(&self) -> &S {
        &self.strategy
    }

    /// The solver and the strategy, apart.
    pub fn into_parts(self) -> (Solver, S) {
        (self.solver, self.strategy)
    }
}

impl<S: Strategy> std::ops::Deref for ParallelSolver<S> {
    type Target = Solver;

    fn deref(&self) -> &Solver {
        &self.solver
    }
}
