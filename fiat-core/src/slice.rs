//! `SliceSolver`: the solver of one process of a distributed solve, holding the beams of one
//! contiguous range of directions (paper section 6's direction ownership, across processes;
//! issue 19). Every process builds the same octree and books; each stores and balances only
//! its own directions' beams, so the light field is cut among them.
//!
//! Owns the sliced solver's surface: what may be asked of a solver that holds part of the
//! field (balance, books, its slice) and the assembling of the whole field once solved. Must
//! not exchange anything itself: the caller's [`Setup`] and balancer do, so that every
//! process books what all of them stored (`fiat-mpi` schedules them). To shade, each slice
//! gives its part of the surface light and of the beams shading reads one by one
//! ([`SliceSolver::surface_part`], [`crate::held::HeldCells::pack`] of its run), assembled by
//! [`crate::slice_light::ShadingLight`]; or the whole field is assembled
//! ([`SliceSolver::into_whole`]).

use crate::balance::Transport;
use crate::budget::{Budget, CellBudget};
use crate::error::{FiatError, Result};
use crate::field::LightField;
use crate::progress::Progress;
use crate::scene::Scene;
use crate::setup::Setup;
use crate::solve::{BalanceCell, SolveOptions, SolveReport, Solver};
use crate::surface::SurfaceLight;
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

    /// The slice of directions `owned` of `solver` (a whole solver, loaded from a file by
    /// [`Solver::resume_with`], say): its books, which are every slice's, and those
    /// directions' beams; the rest of its field is dropped. An empty range, or one beyond the
    /// directions, is [`FiatError::InvalidOption`].
    pub fn from_solver(solver: Solver, owned: Range<usize>) -> Result<Self> {
        Ok(SliceSolver {
            solver: solver.into_slice(owned)?,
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

    /// The first flight of this slice ([`Solver::first_flight`]: the same scene solved black,
    /// the same directions held), prepared and lit by `setup` (which exchanges as this
    /// solver's did), to balance as this one was; `None` in a first flight itself.
    pub fn first_flight(&self, setup: impl Setup) -> Option<Result<SliceSolver>> {
        let first = self.solver.first_flight_slice(setup)?;
        Some(first.map(|solver| SliceSolver { solver }))
    }

    /// This slice's part of the surface light that shading reads ([`SurfaceLight`]): its
    /// beams replayed, less their first flight `first` where given (the solved
    /// [`SliceSolver::first_flight`] of this slice), as [`crate::shade::LightView`] replays
    /// the whole field's. The parts of every slice, added, are the whole field's.
    #[must_use]
    pub fn surface_part(&self, first: Option<&SliceSolver>) -> SurfaceLight {
        let tr = self.transport();
        let offset = self.offset();
        let (p, g) = (self.field().pending(), self.field().gathered());
        let fl = first.map(|f| (f.field().pending(), f.field().gathered()));
        let beam = |k: usize| {
            let i = k - offset;
            let all = g[i] + p[i];
            match fl {
                Some((fp, fg)) => all - fg[i] - fp[i],
                None => all,
            }
        };
        SurfaceLight::build_directions(&tr, beam, tr.layout.sexels(), self.owned())
    }

    /// Saves the solve to `path` as [`Solver::checkpoint`] does, from this slice's books and
    /// the whole field's beams `pending` and `gathered` (every slice's run, in the layout's
    /// order); [`Solver::resume`] continues from the file. Arrays of another length than the
    /// whole field's are [`FiatError::InvalidOption`]. Returns the bytes written.
    pub fn checkpoint_with(
        &self,
        pending: &[Vec3],
        gathered: &[Vec3],
        path: impl AsRef<std::path::Path>,
    ) -> Result<u64> {
        crate::checkpoint::save_with_beams(&self.solver, pending, gathered, path.as_ref())
    }

    /// The intra-cell light of every slice (part of the books every process holds).
    #[must_use]
    pub fn intra_light(&self) -> &crate::intra::IntraLight {
        self.solver.intra_light()
    }

    /// The solver, for the view of [`crate::slice_light::ShadingLight`].
    pub(crate) fn solver(&self) -> &Solver {
        &self.solver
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::setup::Serial;
    use crate::wire::{Reader, WireError, Writer};

    /// `s` holding `from`'s beams of its directions.
    fn holding(mut s: SliceSolver, from: &Solver) -> SliceSolver {
        let run = s.field().layout().direction_run(s.owned());
        let (p, g) = s.solver.beams_mut();
        p.copy_from_slice(&from.field().pending()[run.clone()]);
        g.copy_from_slice(&from.field().gathered()[run]);
        s
    }

    #[test]
    fn the_slices_parts_of_the_surface_light_add_up_to_the_whole_fields() {
        let scene = crate::scenes::scene2a();
        let options = SolveOptions::default()
            .with_directions(48)
            .with_sexels(2)
            .with_max_depth(2)
            .with_threshold(0.05);
        let mut whole = Solver::new(&scene, options).unwrap();
        whole.solve();
        let want = whole.light_view().surface.clone();
        let first = whole.first_flight().unwrap();
        let mut merged = None;
        let mut msg = Writer::default();
        for dirs in [0..20, 20..48] {
            let slice = SliceSolver::prepare(&scene, options, dirs).unwrap();
            let first_slice = holding(slice.first_flight(Serial).unwrap().unwrap(), first);
            let slice = holding(slice, &whole);
            let part = slice.surface_part(Some(&first_slice));
            match merged.as_mut() {
                None => merged = Some(part),
                Some(m) => {
                    msg.bytes.clear();
                    part.write(&mut msg);
                    let tr = slice.transport();
                    let mut r = Reader::new(&msg.bytes);
                    m.add_message(&tr, &mut r, tr.layout.sexels()).unwrap();
                    assert!(r.is_done());
                    // A message cut short is refused, not read as less light.
                    let cut = &msg.bytes[..msg.bytes.len() - 3];
                    let mut copy = m.clone();
                    let got = copy.add_message(&tr, &mut Reader::new(cut), tr.layout.sexels());
                    assert!(
                        matches!(
                            got,
                            Err(WireError::Truncated { .. } | WireError::Invalid { .. })
                        ),
                        "{got:?}"
                    );
                }
            }
        }
        let merged = merged.unwrap();
        let (a, b) = (merged.power(), want.power());
        assert!(b.max_element() > 0.0);
        assert!(
            (a - b).abs().max_element() <= 1e-12 * b.max_element(),
            "{a} vs {b}"
        );
        let mut want_planes: Vec<_> = want.planes().collect();
        let mut got_planes: Vec<_> = merged.planes().collect();
        let key = |p: &(u32, u32, bool, u8, glam::DVec3)| (p.0, p.1, p.2, p.3);
        want_planes.sort_by_key(key);
        got_planes.sort_by_key(key);
        assert_eq!(got_planes.len(), want_planes.len());
        for (g, w) in got_planes.iter().zip(&want_planes) {
            assert_eq!(key(g), key(w));
            assert!((g.4 - w.4).abs().max_element() <= 1e-12 * b.max_element());
        }
    }
}
