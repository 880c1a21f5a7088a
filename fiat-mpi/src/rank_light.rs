//! The light rank 0 shades with after a distributed solve (issue 19), made without gathering
//! the field: the ranks solve the first flight as they solved the field, each replays its
//! own directions' beams into its part of the surface light, and rank 0 adds the parts (the
//! replay is linear) and receives the beams of the cells shading reads one by one
//! ([`fiat_core::shade::beams_read`]: the glossy cells).
//!
//! Owns that assembly and its messages; the parts are fiat-core's
//! ([`SliceSolver::surface_part`], [`fiat_core::held::HeldCells::pack`], [`ShadingLight`]).

use crate::comm::{Comm, Exchange, ExchangeStats, RankError};
use crate::ownership::Ownership;
use crate::rank_solve::{first_flight_ranks, gather_beams, RankOptions, RankOutcome};
use fiat_core::glam::Vec3;
use fiat_core::shade::{Gather, LightView};
use fiat_core::slice::SliceSolver;
use fiat_core::slice_light::ShadingLight;
use fiat_core::wire::{Reader, Writer};
use std::time::Instant;

/// What the assembly of the light to shade measured, on one rank.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LightStats {
    /// The first flight's setup and balances (exchanges as the solve's).
    pub first_flight_exchange: ExchangeStats,
    /// Seconds solving the first flight.
    pub first_flight_seconds: f64,
    /// The parts of the surface light and the held beams sent to rank 0.
    pub gather_exchange: ExchangeStats,
    /// Seconds replaying this rank's beams and gathering the parts.
    pub gather_seconds: f64,
    /// On rank 0, bytes of the held beams (the field's and the first flight's); 0 elsewhere.
    pub held_bytes: u64,
    /// Cells whose beams are held.
    pub held_cells: usize,
}

/// The light to shade with, on rank 0 the assembled [`ShadingLight`].
#[derive(Debug)]
pub struct RankLight {
    /// On rank 0, the light shading reads; `None` elsewhere.
    pub light: Option<ShadingLight>,
    /// What this rank measured.
    pub stats: LightStats,
}

impl RankLight {
    /// On rank 0, the view to shade `outcome` (the solve this light was made of) with.
    #[must_use]
    pub fn view<'a>(&'a self, outcome: &'a RankOutcome) -> Option<LightView<'a>> {
        self.view_of(&outcome.slice)
    }

    /// On rank 0, the view to shade with, over `slice` (this rank's slice of the solve this
    /// light was made of).
    #[must_use]
    pub fn view_of<'a>(&'a self, slice: &'a SliceSolver) -> Option<LightView<'a>> {
        Some(self.light.as_ref()?.view(slice))
    }
}

impl RankOutcome {
    /// The light rank 0 shades this solve with under `mode` (each rank calls it): the first
    /// flight solved on every rank, the surface light's parts added on rank 0 in rank order,
    /// and the beams of the cells shading reads one by one gathered there. Rank 0 never
    /// holds the whole field; the first flight's slices are dropped once sent. A part that
    /// does not read back ends rank 0 with an error.
    pub fn shading_light<C: Comm + ?Sized>(
        &self,
        comm: &C,
        mode: Gather,
    ) -> Result<RankLight, RankError> {
        light_of(comm, &self.slice, self.own, mode)
    }
}

/// [`RankOutcome::shading_light`] of `slice`, this rank's slice of a solve on ranks cut by
/// `ranks`, as it is now (between two balances, for a snapshot: every rank calls it at the
/// same balance).
pub fn shading_light_of<C: Comm + ?Sized>(
    comm: &C,
    slice: &SliceSolver,
    ranks: RankOptions,
    mode: Gather,
) -> Result<RankLight, RankError> {
    let own = Ownership::new(slice.options().directions, ranks.chunks, comm.size());
    light_of(comm, slice, own, mode)
}

/// The light shading reads of `slice` (the ranks' chunks `own`), assembled on rank 0.
fn light_of<C: Comm + ?Sized>(
    comm: &C,
    slice: &SliceSolver,
    own: Ownership,
    mode: Gather,
) -> Result<RankLight, RankError> {
    let rank = comm.rank();
    let error = |message: String| RankError { rank, message };
    let solving = Instant::now();
    let (first, first_flight_exchange) = match first_flight_ranks(comm, slice, own)? {
        Some((f, x)) => (Some(f), x),
        None => (None, ExchangeStats::default()),
    };
    let first_flight_seconds = solving.elapsed().as_secs_f64();
    let gathering = Instant::now();
    let mut x = Exchange::new(comm);
    let mut surface = slice.surface_part(first.as_ref());
    let mut msg = Writer::default();
    surface.write(&mut msg);
    let parts = x.gather(&msg.bytes);
    drop(msg);
    let tr = slice.transport();
    if let Some(parts) = &parts {
        // Rank 0's own part is `surface`; the others' are added in rank order.
        for (r, m) in parts.iter().enumerate().skip(1) {
            let mut rd = Reader::new(m);
            surface
                .add_message(&tr, &mut rd, tr.layout.sexels())
                .map_err(|e| error(format!("rank {r}'s surface light: {e}")))?;
            if !rd.is_done() {
                return Err(error(format!("rank {r}'s surface light has bytes left")));
            }
        }
    }
    drop(parts);
    let held = ShadingLight::cells_for(slice, mode);
    let per = held.per_direction();
    let len_of = |r: usize| own.dirs_of(r).map_or(0, |d| d.len() * per);
    // One array at a time, this rank's packed copy dropped once sent; rank 0 checks that
    // every rank sent what its directions hold.
    let mut gather = |s: &SliceSolver| {
        let layout = s.field().layout();
        let (dirs, offset) = (s.owned(), s.offset());
        let mut one = |beams: &[Vec3]| {
            let packed = held.pack(layout, dirs.clone(), beams, offset);
            gather_beams(&mut x, &packed, len_of)
        };
        let p = one(s.field().pending());
        let g = one(s.field().gathered());
        let all = p.zip(g).map(|(p, g)| (p, g, s.intra_light().clone()));
        if rank == 0 && all.is_none() {
            return Err(error("a rank sent held beams of another size".to_owned()));
        }
        Ok(all)
    };
    let first_beams = first.as_ref().map(&mut gather).transpose()?.flatten();
    drop(first);
    let field = gather(slice)?;
    let gather_exchange = x.stats();
    let held_cells = held.slots().len();
    let light = match field {
        Some(field) => Some(
            ShadingLight::new(held, field, first_beams, surface)
                .map_err(|e| error(e.to_string()))?,
        ),
        None => None,
    };
    Ok(RankLight {
        stats: LightStats {
            first_flight_exchange,
            first_flight_seconds,
            gather_exchange,
            gather_seconds: gathering.elapsed().as_secs_f64(),
            held_bytes: light.as_ref().map_or(0, ShadingLight::bytes),
            held_cells,
        },
        light,
    })
}
