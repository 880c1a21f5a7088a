//! The solve of one rank (paper section 6, direction ownership across processes): every rank
//! builds the same octree, holds the beams of its own chunks of directions alone, and runs
//! the phases of `BalanceCell` over them as `DirectionOwnership` runs them over a thread's
//! chunks; where the threads meet at a barrier, the ranks exchange what the phase made.
//!
//! Per balance: phase 1 (the rank's beams of the cell intersected, misses propagated into its
//! own directions), then one all-gather of every chunk's merged hits and read-out power; for
//! each generation of intra-cell light, phase 2 (every hit distributed into the rank's
//! directions) and one all-gather of the arrivals; at the end one all-gather of the chunks'
//! books. Every rank merges the chunks' messages in chunk order, as `DirectionOwnership`
//! merges its chunks, so the books, the choice of the next cell and every beam are the same,
//! bit for bit, as `DirectionOwnership` at the same chunk count (a test checks it). The setup
//! distributes the area emitters' light the same way; their shot rays (which write no beam)
//! are cast a block of samples a rank and all-gathered, so every rank books every shot.
//!
//! Owns the scheduling across ranks and the messages; the kernels are fiat-core's
//! ([`DirectionRun`], [`distribute_runs`]), the encoding [`fiat_core::wire`]'s.

use crate::comm::{agree, Comm, Exchange, ExchangeStats, RankError};
use crate::ownership::Ownership;
use fiat_core::glam::{DVec3, Vec3};
use fiat_core::kernel::run_dirs;
use fiat_core::kernel::{distribute_runs, DirectionRun, Hit, HitBins, Scratch, Tally, Transport};
use fiat_core::setup::Setup;
use fiat_core::shoot::{Sample, Shot};
use fiat_core::slice::SliceSolver;
use fiat_core::wire::{
    read_hits, read_shots, read_tally, write_hits, write_shots, write_tally, Reader, Writer,
};
use fiat_core::{Scene, SolveOptions, SolveReport, Solver};
use std::cell::RefCell;
use std::ops::{ControlFlow, Range};
use std::time::Instant;

/// How the ranks share the solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RankOptions {
    /// Chunks the directions are cut into and dealt to the ranks ([`Ownership`]); the
    /// default is `DirectionOwnership`'s, whose answer the ranks then give to the bit.
    pub chunks: usize,
}

impl Default for RankOptions {
    fn default() -> Self {
        RankOptions {
            chunks: fiat_parallel::DirectionOwnership::DEFAULT_CHUNKS,
        }
    }
}

/// What one rank measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RankStats {
    /// This rank.
    pub rank: usize,
    /// Ranks in the solve.
    pub ranks: usize,
    /// The directions this rank owned.
    pub directions: (usize, usize),
    /// Bytes of this rank's slice of the light field (pending and gathered beams).
    pub field_bytes: u64,
    /// Bytes of the whole light field, for comparison.
    pub whole_field_bytes: u64,
    /// The setup's and the balances' exchanges.
    pub solve_exchange: ExchangeStats,
    /// Balances made.
    pub balances: usize,
    /// Seconds building the octree and putting the sources' light in.
    pub setup_seconds: f64,
    /// Seconds balancing.
    pub solve_seconds: f64,
}

/// What a rank's solve ends with.
#[derive(Debug)]
pub struct RankOutcome {
    /// The solve's report (the same on every rank).
    pub report: SolveReport,
    /// This rank's solver: its slice of the field and every slice's books.
    pub slice: SliceSolver,
    /// What this rank measured.
    pub stats: RankStats,
    /// The ranks' chunks.
    pub(crate) own: Ownership,
}

impl RankOutcome {
    /// Gathers every rank's slice onto rank 0 (each rank calls it): there, the solver of the
    /// whole field, to save or continue as one process; `None` elsewhere. With the exchange's
    /// figures. Shading needs less ([`RankOutcome::shading_light`]).
    pub fn into_whole<C: Comm + ?Sized>(
        self,
        comm: &C,
    ) -> Result<(Option<Solver>, ExchangeStats), RankError> {
        let mut x = Exchange::new(comm);
        let layout = self.slice.field().layout().clone();
        let sizes = |r: usize| {
            self.own
                .dirs_of(r)
                .map_or(0, |d| layout.direction_run(d).len())
        };
        let field = self.slice.field();
        let pending = gather_beams(&mut x, field.pending(), sizes);
        let gathered = gather_beams(&mut x, field.gathered(), sizes);
        let stats = x.stats();
        let error = |message: String| RankError {
            rank: comm.rank(),
            message,
        };
        if comm.rank() != 0 {
            return Ok((None, stats));
        }
        let (Some(p), Some(g)) = (pending, gathered) else {
            return Err(error("a rank sent a slice of another size".to_owned()));
        };
        let whole = self
            .slice
            .into_whole(p, g)
            .map_err(|e| error(e.to_string()))?;
        Ok((Some(whole), stats))
    }
}

/// Whether a rank asks the solve to stop at the next balance (Ctrl-C, a time limit). The
/// ranks agree after every balance: any rank's request stops all of them.
pub type StopRequest<'a> = &'a (dyn Fn() -> bool + Sync);

/// Solves `scene` under `options` on every rank of `comm` (each calls it, with the same
/// arguments): each holds its directions' slice of the field. An error on any rank (a slice
/// over the memory limit, more ranks than chunks) is returned on every rank.
/// `options.time_limit` is kept by rank 0's clock.
pub fn solve_ranks<C: Comm + ?Sized>(
    comm: &C,
    scene: &Scene,
    options: SolveOptions,
    ranks: RankOptions,
    stop: Option<StopRequest<'_>>,
) -> Result<RankOutcome, RankError> {
    solve_ranks_with(comm, scene, options, ranks, stop, None)
}

/// [`solve_ranks`], calling `pause` every `pause.every` balances (a checkpoint, say).
pub fn solve_ranks_with<C: Comm + ?Sized>(
    comm: &C,
    scene: &Scene,
    options: SolveOptions,
    ranks: RankOptions,
    stop: Option<StopRequest<'_>>,
    pause: Option<Pause<'_>>,
) -> Result<RankOutcome, RankError> {
    let start = Instant::now();
    let plan = Plan::new(comm, options.directions, ranks)?;
    let local = SliceSolver::prepare(scene, options.with_time_limit(None), plan.dirs.clone());
    let solver = agree(comm, local)?;
    let offset = solver.offset();
    let lit = |owner: &mut Owner<'_, C>| {
        // Every rank books the same light, so the outcome is the same on every rank.
        solver.light(scene, owner).map_err(|e| RankError {
            rank: 0,
            message: e.to_string(),
        })
    };
    let between = Between {
        time_limit: options.time_limit,
        stop,
        pause,
    };
    plan.run(comm, offset, between, start, lit)
}

/// Continues on every rank of `comm` the solve `solver` holds whole (each rank calls it with
/// its own copy: a file loaded by [`Solver::resume_with`] on every rank, say): each keeps its
/// directions' slice of the field, drops the rest, and the ranks balance on from the saved
/// books, as [`solve_ranks`] balances. An error on any rank (its copy failed to load: pass it
/// in, it reaches every rank) is returned on every rank. The whole field is held on every
/// rank until it is sliced.
pub fn resume_ranks<C: Comm + ?Sized>(
    comm: &C,
    solver: Result<Solver, fiat_core::FiatError>,
    ranks: RankOptions,
    stop: Option<StopRequest<'_>>,
    pause: Option<Pause<'_>>,
) -> Result<RankOutcome, RankError> {
    let start = Instant::now();
    let solver = agree(comm, solver)?;
    let options = *solver.options();
    let plan = Plan::new(comm, options.directions, ranks)?;
    let slice = agree(comm, SliceSolver::from_solver(solver, plan.dirs.clone()))?;
    let offset = slice.offset();
    let between = Between {
        time_limit: options.time_limit,
        stop,
        pause,
    };
    plan.run(comm, offset, between, start, |_| Ok(slice))
}

/// What happens between balances: rank 0's clock keeps `time_limit`, any rank's `stop`
/// stops all, `pause` is called every so many balances.
struct Between<'s, 'p> {
    time_limit: Option<std::time::Duration>,
    stop: Option<StopRequest<'s>>,
    pause: Option<Pause<'p>>,
}

/// Which directions this rank holds.
struct Plan {
    own: Ownership,
    mine: Range<usize>,
    dirs: Range<usize>,
}

impl Plan {
    /// The ranks' chunks of `directions`, agreed (more ranks than chunks fails everywhere).
    fn new<C: Comm + ?Sized>(
        comm: &C,
        directions: usize,
        ranks: RankOptions,
    ) -> Result<Self, RankError> {
        let own = Ownership::new(directions, ranks.chunks, comm.size());
        let mine = agree(comm, own.chunks_of(comm.rank()))?;
        let dirs = own.dirs_of_chunk(mine.start).start..own.dirs_of_chunk(mine.end - 1).end;
        Ok(Plan { own, mine, dirs })
    }

    /// Makes this rank's slice, at field index `offset`, with `make` (its setup's exchanges
    /// scheduled by the owner it is given) and balances it to the stop, `between` the
    /// balances as it says (the time limit counted from the first balance).
    fn run<C: Comm + ?Sized>(
        self,
        comm: &C,
        offset: usize,
        between: Between<'_, '_>,
        start: Instant,
        make: impl FnOnce(&mut Owner<'_, C>) -> Result<SliceSolver, RankError>,
    ) -> Result<RankOutcome, RankError> {
        let Between {
            time_limit,
            stop,
            pause,
        } = between;
        let (rank, size) = (comm.rank(), comm.size());
        let clock = std::cell::Cell::new(None::<Instant>);
        // Rank 0's clock keeps the time limit; any rank may ask to stop.
        let wants_stop = || {
            let late = |t| clock.get().is_some_and(|c: Instant| c.elapsed() >= t);
            let late = rank == 0 && time_limit.is_some_and(late);
            late || stop.is_some_and(|s| s())
        };
        let mut owner = Owner::new(comm, self.own, self.mine.clone(), offset, &wants_stop);
        let mut solver = make(&mut owner)?;
        let setup_seconds = start.elapsed().as_secs_f64();
        let solving = Instant::now();
        clock.set(Some(solving));
        let (report, solve_exchange) = balance_ranks(owner, &mut solver, pause);
        let solve_seconds = solving.elapsed().as_secs_f64();
        let field_bytes = solver.field().bytes();
        let whole_field_bytes =
            solver.field().layout().len() as u64 * fiat_core::field::BYTES_PER_BEAM;
        let balances = solver.balances();
        Ok(RankOutcome {
            report,
            stats: RankStats {
                rank,
                ranks: size,
                directions: (self.dirs.start, self.dirs.end),
                field_bytes,
                whole_field_bytes,
                solve_exchange,
                balances,
                setup_seconds,
                solve_seconds,
            },
            slice: solver,
            own: self.own,
        })
    }
}

/// Balances `solver` to its stop, every balance scheduled by `owner` (whose exchange's
/// figures are returned), the ranks agreeing after each whether to stop; every
/// `pause.every` balances (the same on every rank) it calls `pause.call` between balances.
pub(crate) fn balance_ranks<C: Comm + ?Sized>(
    owner: Owner<'_, C>,
    solver: &mut SliceSolver,
    mut pause: Option<Pause<'_>>,
) -> (SolveReport, ExchangeStats) {
    let owner = RefCell::new(owner);
    let every = pause.as_ref().map_or(0, |p| p.every);
    loop {
        let mut paused = false;
        let report = solver.solve_observed_with(
            |progress| {
                let mut owner = owner.borrow_mut();
                let any = match owner.agreed_stop.take() {
                    Some(any) => any,
                    // A balance that exchanged nothing: agree here.
                    None => {
                        let want = (owner.wants_stop)();
                        let all = owner.x.all_gather(&[u8::from(want)]);
                        all.iter().any(|m| m.first() == Some(&1))
                    }
                };
                // A pause ends this run of the solve; the next run goes on from the same
                // state, so the balances are those of one run.
                paused = !any && every > 0 && progress.balances % every == 0;
                if any || paused {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
            |tr: &Transport<'_>,
             leaf: usize,
             pending: &mut [Vec3],
             gathered: &mut [Vec3],
             tally: &mut Tally,
             scratch: &mut Scratch| {
                owner
                    .borrow_mut()
                    .balance(tr, leaf, pending, gathered, tally, scratch)
            },
        );
        match pause.as_mut() {
            Some(p) if paused => (p.call)(solver),
            _ => return (report, owner.into_inner().x.stats()),
        }
    }
}

/// What the caller does every `every` balances of a solve on ranks: `call`, on every rank,
/// between two balances (it may exchange: every rank calls it at the same balance). A
/// checkpoint, say ([`gather_field`], [`SliceSolver::checkpoint_with`]).
pub struct Pause<'a> {
    /// Balances between calls (0: never).
    pub every: usize,
    /// The call, with this rank's slice as it is.
    pub call: &'a mut dyn FnMut(&SliceSolver),
}

impl std::fmt::Debug for Pause<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pause").field("every", &self.every).finish()
    }
}

/// Both beam arrays of a field, (pending, gathered), in the layout's order.
pub type Beams = (Vec<Vec3>, Vec<Vec3>);

/// Every rank's slice of the field (each rank calls it, with its slice of a solve on ranks
/// cut by `ranks`), assembled on rank 0: (pending, gathered) in the layout's order; `None`
/// elsewhere. For a checkpoint; the slices stay as they are.
pub fn gather_field<C: Comm + ?Sized>(
    comm: &C,
    slice: &SliceSolver,
    ranks: RankOptions,
) -> Result<Option<Beams>, RankError> {
    let own = Ownership::new(slice.options().directions, ranks.chunks, comm.size());
    let layout = slice.field().layout();
    let sizes = |r: usize| own.dirs_of(r).map_or(0, |d| layout.direction_run(d).len());
    let mut x = Exchange::new(comm);
    let pending = gather_beams(&mut x, slice.field().pending(), sizes);
    let gathered = gather_beams(&mut x, slice.field().gathered(), sizes);
    if comm.rank() != 0 {
        return Ok(None);
    }
    match pending.zip(gathered) {
        Some(both) => Ok(Some(both)),
        None => Err(RankError {
            rank: 0,
            message: "a rank sent a slice of another size".to_owned(),
        }),
    }
}

/// The first flight of `slice` ([`SliceSolver::first_flight`]; the ranks' chunks `own`) solved on every
/// rank, as the solve was (the same chunks, the same exchanges; it has no stop of its own,
/// as the single-process solver's has none), with the exchange's figures; `None` where the
/// solver has none.
pub(crate) fn first_flight_ranks<C: Comm + ?Sized>(
    comm: &C,
    slice: &SliceSolver,
    own: Ownership,
) -> Result<Option<(SliceSolver, ExchangeStats)>, RankError> {
    let never = || false;
    let mine = agree(comm, own.chunks_of(comm.rank()))?;
    let mut owner = Owner::new(comm, own, mine, slice.offset(), &never);
    let Some(first) = slice.first_flight(&mut owner) else {
        return Ok(None);
    };
    let mut first = agree(comm, first)?;
    let (_, stats) = balance_ranks(owner, &mut first, None);
    Ok(Some((first, stats)))
}

/// Bytes a rank sends per collective when the field is gathered (so no message nears the
/// 2 GiB that MPI's counts can address).
const ASSEMBLE_ROUND_BYTES: usize = 1 << 28;

/// Every rank's `beams` (rank `r` holding `len_of(r)` of them) concatenated in rank order on
/// rank 0, in rounds of at most [`ASSEMBLE_ROUND_BYTES`] a rank, each round's messages copied
/// into place as they come (no second copy of the whole); `None` elsewhere, and on rank 0 if
/// a rank sent more than `len_of` said.
pub(crate) fn gather_beams<C: Comm + ?Sized>(
    x: &mut Exchange<'_, C>,
    beams: &[Vec3],
    len_of: impl Fn(usize) -> usize,
) -> Option<Vec<Vec3>> {
    let ranks = x.comm().size();
    let lens: Vec<usize> = (0..ranks).map(len_of).collect();
    let largest = lens.iter().max().copied().unwrap_or(0) * std::mem::size_of::<Vec3>();
    let rounds = largest.div_ceil(ASSEMBLE_ROUND_BYTES).max(1);
    let bytes: &[u8] = bytemuck::cast_slice(beams);
    let mut whole: Option<Vec<Vec3>> = None;
    // Where each rank's next bytes go in `whole`.
    let mut at: Vec<usize> = lens
        .iter()
        .scan(0, |sum, &n| {
            let start = *sum;
            *sum += n * std::mem::size_of::<Vec3>();
            Some(start)
        })
        .collect();
    let ends: Vec<usize> = at
        .iter()
        .zip(&lens)
        .map(|(a, n)| a + n * std::mem::size_of::<Vec3>())
        .collect();
    let mut fits = true;
    for k in 0..rounds {
        let from = (k * ASSEMBLE_ROUND_BYTES).min(bytes.len());
        let to = ((k + 1) * ASSEMBLE_ROUND_BYTES).min(bytes.len());
        if let Some(all) = x.gather(&bytes[from..to]) {
            let out = whole.get_or_insert_with(|| vec![Vec3::ZERO; lens.iter().sum()]);
            let out: &mut [u8] = bytemuck::cast_slice_mut(out);
            for (r, m) in all.iter().enumerate() {
                if at[r] + m.len() > ends[r] {
                    fits = false;
                    continue;
                }
                out[at[r]..at[r] + m.len()].copy_from_slice(m);
                at[r] += m.len();
            }
        }
    }
    whole.filter(|_| fits && at == ends)
}

/// A rank's share of the scheduling: its chunks' books and the exchange.
pub(crate) struct Owner<'c, C: Comm + ?Sized> {
    x: Exchange<'c, C>,
    own: Ownership,
    /// This rank's chunks.
    mine: Range<usize>,
    /// Every rank's chunks, in rank order.
    all: Vec<Range<usize>>,
    /// Field index of this rank's slice.
    offset: usize,
    tallies: Vec<Tally>,
    bins: Vec<HitBins>,
    msg: Writer,
    /// Whether this rank asks to stop, asked at the end of each balance and sent with its
    /// books (one collective a balance fewer than an agreement of its own).
    wants_stop: &'c dyn Fn() -> bool,
    /// Whether any rank asked to stop, as the last balance's exchange of books said; `None`
    /// until a balance exchanged them.
    agreed_stop: Option<bool>,
}

/// The chunks' books, cleared (sized for `cells` slots).
fn fresh_books(tallies: &mut Vec<Tally>, bins: &mut Vec<HitBins>, count: usize, cells: usize) {
    if tallies.len() != count || tallies[0].deposited.len() != cells {
        *tallies = (0..count).map(|_| Tally::new(cells)).collect();
        *bins = (0..count).map(|_| HitBins::default()).collect();
    }
    tallies.iter_mut().for_each(Tally::clear);
    bins.iter_mut().for_each(HitBins::clear);
}

/// Cuts this rank's slice (`pending` and `gathered`, the latter possibly empty) and books
/// into the runs of its chunks.
#[allow(clippy::too_many_arguments)]
fn cut<'p>(
    tr: &Transport<'_>,
    own: &Ownership,
    mine: Range<usize>,
    offset: usize,
    pending: &'p mut [Vec3],
    gathered: &'p mut [Vec3],
    tallies: &'p mut [Tally],
    bins: &'p mut [HitBins],
) -> Vec<DirectionRun<'p>> {
    let with_gathered = !gathered.is_empty();
    let mut runs = Vec::with_capacity(mine.len());
    let (mut p_rest, mut g_rest) = (pending, gathered);
    let mut consumed = offset;
    for ((c, tally), bins) in mine.zip(tallies.iter_mut()).zip(bins.iter_mut()) {
        let dirs = own.dirs_of_chunk(c);
        let run = tr.layout.direction_run(dirs.clone());
        debug_assert_eq!(run.start, consumed);
        let (p, pt) = std::mem::take(&mut p_rest).split_at_mut(run.end - consumed);
        let (g, gt) = if with_gathered {
            std::mem::take(&mut g_rest).split_at_mut(run.end - consumed)
        } else {
            (&mut [][..], &mut [][..])
        };
        runs.push(DirectionRun {
            pending: p,
            gathered: g,
            offset: run.start,
            dirs,
            tally,
            bins,
        });
        (p_rest, g_rest) = (pt, gt);
        consumed = run.end;
    }
    runs
}

/// What each chunk's message holds.
#[derive(Clone, Copy)]
struct Parts {
    /// The power its beams read out (phase 1).
    processed: bool,
    /// Its arrivals.
    bins: bool,
    /// Its books.
    tally: bool,
    /// This rank's wish to stop, sent after its chunks' parts (`None`: not sent).
    stop: Option<bool>,
}

/// The exchange of a balance's messages: this rank's side of the collectives.
struct Swapper<'s, 'c, C: Comm + ?Sized> {
    x: &'s mut Exchange<'c, C>,
    msg: &'s mut Writer,
    /// Every rank's chunks, in rank order.
    all: &'s [Range<usize>],
}

/// Fewest bins of a generation whose hits the ranks make together, each a block of them, then
/// exchanged; fewer are made by every rank alone (the choice depends on the count only, so
/// every rank makes it alike). Making a glossy bin's hit sums its lobe over every direction:
/// left to each rank, it was work every rank repeated.
const SHARED_DRAIN_FROM: usize = 16;

impl<C: Comm + ?Sized> Swapper<'_, '_, C> {
    /// Empties `bins` into `hits` as [`HitBins::drain_into`] does (the same hits, in the same
    /// order): with many bins on several ranks, each rank makes the hits of its block of the
    /// bins and the blocks are exchanged.
    fn drain(&mut self, tr: &Transport<'_>, leaf: usize, bins: &mut HitBins, hits: &mut Vec<Hit>) {
        let comm = self.x.comm();
        let (rank, ranks) = (comm.rank(), comm.size());
        if ranks == 1 || bins.len() < SHARED_DRAIN_FROM {
            bins.drain_into(tr, leaf, hits);
            return;
        }
        let mut mine = Vec::new();
        bins.make_hits(tr, leaf, run_dirs(rank, ranks, bins.len()), &mut mine);
        bins.clear();
        self.msg.bytes.clear();
        write_hits(&mine, self.msg);
        let got = self.x.all_gather(&self.msg.bytes);
        for m in &got {
            let mut rd = Reader::new(m);
            // As in `swap`: the program's own messages, the same on every rank.
            read_hits(&mut rd, hits).expect("a rank's block of hits");
            assert!(
                rd.is_done(),
                "a rank's hits message holds more than its hits"
            );
        }
    }

    /// Sends this rank's chunks' `parts` and merges every chunk's, in chunk order: the
    /// arrivals into `into_bins`, the books into `into_tally`; returns the read-out power,
    /// summed in chunk order, and whether any rank asked to stop (if `parts.stop` was sent).
    /// This rank's bins are emptied.
    fn swap(
        &mut self,
        runs: &mut [DirectionRun<'_>],
        parts: Parts,
        mut into_bins: Option<&mut HitBins>,
        mut into_tally: Option<&mut Tally>,
    ) -> (DVec3, bool) {
        let msg = &mut *self.msg;
        msg.bytes.clear();
        for r in runs.iter_mut() {
            if parts.processed {
                msg.dvec3(r.tally.processed);
            }
            if parts.bins {
                r.bins.write(msg);
                r.bins.clear();
            }
            if parts.tally {
                write_tally(r.tally, msg);
            }
        }
        if let Some(stop) = parts.stop {
            msg.u8(u8::from(stop));
        }
        let got = self.x.all_gather(&msg.bytes);
        let mut any_stop = false;
        let cells = runs.first().map_or(0, |r| r.tally.deposited.len());
        let mut source = DVec3::ZERO;
        for (chunks, m) in self.all.iter().zip(&got) {
            let mut rd = Reader::new(m);
            for _ in chunks.clone() {
                // The messages are this program's own, the same on every rank: one that does
                // not read back is a defect, not bad input.
                if parts.processed {
                    source += rd.dvec3("processed").expect("a chunk's read-out power");
                }
                if parts.bins {
                    let b = HitBins::read(&mut rd).expect("a chunk's arrivals");
                    if let Some(into) = into_bins.as_deref_mut() {
                        into.absorb(&b);
                    }
                }
                if parts.tally {
                    let t = read_tally(&mut rd, cells).expect("a chunk's books");
                    if let Some(into) = into_tally.as_deref_mut() {
                        into.absorb(&t);
                    }
                }
            }
            if parts.stop.is_some() {
                any_stop |= rd.bool("stop").expect("a rank's wish to stop");
            }
            assert!(rd.is_done(), "a rank's message holds more than its chunks");
        }
        (source, any_stop)
    }
}

impl<'c, C: Comm + ?Sized> Owner<'c, C> {
    /// The scheduling of this rank's chunks `mine` of `own`, its slice at field index
    /// `offset`; `wants_stop` is asked after every balance.
    fn new(
        comm: &'c C,
        own: Ownership,
        mine: Range<usize>,
        offset: usize,
        wants_stop: &'c dyn Fn() -> bool,
    ) -> Self {
        Owner {
            x: Exchange::new(comm),
            own,
            mine,
            all: own.all_chunks(),
            offset,
            tallies: Vec::new(),
            bins: Vec::new(),
            msg: Writer::default(),
            wants_stop,
            agreed_stop: None,
        }
    }

    /// The runs of this rank's chunks over its slice (`pending`, and `gathered` or nothing),
    /// their books cleared, and the exchange to swap their messages with.
    fn split<'s>(
        &'s mut self,
        tr: &Transport<'_>,
        pending: &'s mut [Vec3],
        gathered: &'s mut [Vec3],
    ) -> (Vec<DirectionRun<'s>>, Swapper<'s, 'c, C>) {
        let count = self.mine.len();
        fresh_books(&mut self.tallies, &mut self.bins, count, tr.layout.cells());
        let runs = cut(
            tr,
            &self.own,
            self.mine.clone(),
            self.offset,
            pending,
            gathered,
            &mut self.tallies,
            &mut self.bins,
        );
        let swapper = Swapper {
            x: &mut self.x,
            msg: &mut self.msg,
            all: &self.all,
        };
        (runs, swapper)
    }

    /// `BalanceCell` of `leaf` over this rank's chunks, exchanging after each phase.
    fn balance(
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
        let owns_first = self.mine.start == 0;
        let wants_stop = self.wants_stop;
        let (mut runs, mut x) = self.split(tr, pending, gathered);
        for r in runs.iter_mut() {
            r.intersect(tr, leaf, slot);
        }
        let mut bins = std::mem::take(&mut scratch.bins);
        bins.clear();
        let first = Parts {
            processed: true,
            bins: true,
            tally: false,
            stop: None,
        };
        let (source, _) = x.swap(&mut runs, first, Some(&mut bins), None);
        let mut shared: Vec<Hit> = std::mem::take(&mut scratch.hits);
        shared.clear();
        let arrivals = Parts {
            processed: false,
            bins: true,
            tally: false,
            stop: None,
        };
        tr.generations_with(tally, &mut bins, &mut shared, source, |bins, hits, _| {
            x.drain(tr, leaf, bins, hits);
            // Each hit booked once, in chunk 0's books (as `DirectionOwnership` books it).
            if owns_first {
                for h in hits.iter() {
                    tr.book_hit(h, runs[0].tally);
                }
            }
            distribute_runs(tr, leaf, runs.iter_mut(), hits);
            x.swap(&mut runs, arrivals, Some(bins), None);
        });
        let books_only = Parts {
            processed: false,
            bins: false,
            tally: true,
            stop: Some(wants_stop()),
        };
        let (_, any_stop) = x.swap(&mut runs, books_only, None, Some(tally));
        self.agreed_stop = Some(any_stop);
        scratch.bins = bins;
        scratch.hits = shared;
    }
}

impl<C: Comm + ?Sized> Setup for Owner<'_, C> {
    fn distribute(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        hits: &[Hit],
        pending: &mut [Vec3],
        tally: &mut Tally,
        bins: &mut HitBins,
    ) {
        let (mut runs, mut x) = self.split(tr, pending, &mut []);
        distribute_runs(tr, leaf, runs.iter_mut(), hits);
        let both = Parts {
            processed: false,
            bins: true,
            tally: true,
            stop: None,
        };
        x.swap(&mut runs, both, Some(bins), Some(tally));
    }

    /// Each rank casts the rays of its block of the samples; the blocks' shots are
    /// all-gathered, so every rank books every shot, in the samples' order, as one rank
    /// casting them all would (casting reads the geometry alone).
    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        let comm = self.x.comm();
        let (rank, ranks) = (comm.rank(), comm.size());
        let mine = run_dirs(rank, ranks, samples.len());
        for i in mine.clone() {
            tr.cast_sample(&samples[i], &mut shots[i]);
        }
        if ranks == 1 {
            return;
        }
        self.msg.bytes.clear();
        for shot in &shots[mine] {
            write_shots(shot, &mut self.msg);
        }
        let got = self.x.all_gather(&self.msg.bytes);
        for (r, m) in got.iter().enumerate() {
            if r == rank {
                continue;
            }
            let mut rd = Reader::new(m);
            for i in run_dirs(r, ranks, samples.len()) {
                // As in `swap`: the program's own messages, the same on every rank.
                read_shots(&mut rd, &mut shots[i]).expect("a rank's block of shots");
            }
            assert!(
                rd.is_done(),
                "a rank's shots message holds more than its samples"
            );
        }
    }
}
