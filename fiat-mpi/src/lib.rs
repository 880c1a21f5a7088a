//! FIAT's direction ownership across processes (paper section 6; issue 19): each rank holds
//! the beams of its own contiguous range of directions, so the light field, which limits
//! FIAT, is cut among the ranks' memories.
//!
//! Every rank builds the same octree and runs the same sequence of balances; in each balance
//! it runs the phases of `BalanceCell` over its own directions and exchanges what each phase
//! made (a generation's merged hits, the books) with one all-gather of variable counts. The
//! answer is bit-identical to [`fiat_parallel::DirectionOwnership`] at the same chunk count,
//! whatever the number of ranks. To shade, the ranks solve the first flight the same way and
//! send rank 0 their parts of the light shading reads ([`RankOutcome::shading_light`]): the
//! surface light, which rank 0 adds up, and the beams of the glossy cells. Rank 0 never holds
//! the whole field; it shades and writes as `render` does. [`RankOutcome::into_whole`]
//! assembles the whole field there instead, to save it.
//!
//! The transport is a [`Comm`]: MPI (`MpiComm`, the `mpi` feature, on the system's OpenMPI:
//! `mpirun -np N target/release/examples/mpi_render`), or ranks on threads of one process
//! ([`LocalRanks`]), which runs and tests the same code without MPI.
//!
//! ```
//! use fiat_mpi::{solve_ranks, LocalRanks, RankOptions};
//! let scene = fiat_core::scenes::scene2a();
//! let options = fiat_core::SolveOptions::default().with_directions(48).with_max_depth(2);
//! let outcomes = LocalRanks::new(2).run(|comm| {
//!     solve_ranks(comm, &scene, options, RankOptions::default(), None)
//! });
//! let rank0 = outcomes[0].as_ref().unwrap();
//! assert!(rank0.report.budget.relative_imbalance() < 1e-6);
//! // Each rank held half of the field.
//! assert_eq!(2 * rank0.stats.field_bytes, rank0.stats.whole_field_bytes);
//! ```

mod comm;
mod local;
#[cfg(feature = "mpi")]
mod mpi_comm;
mod ownership;
mod rank_light;
mod rank_solve;

pub use comm::{agree, Comm, Exchange, ExchangeStats, RankError};
pub use local::{LocalComm, LocalRanks};
#[cfg(feature = "mpi")]
pub use mpi_comm::MpiComm;
pub use ownership::{NoDirections, Ownership};
pub use rank_light::{shading_light_of, LightStats, RankLight};
pub use rank_solve::{
    gather_field, resume_ranks, solve_ranks, solve_ranks_with, Beams, Pause, RankOptions,
    RankOutcome, RankStats, StopRequest,
};
