//! [`Comm`] on MPI (rsmpi): the all-gather of variable counts is `MPI_Allgather` of the
//! lengths then `MPI_Allgatherv`; the gather onto rank 0 is `MPI_Gather` then `MPI_Gatherv`.
//!
//! Owns the binding to MPI alone. Messages above 2 GiB are not split here: the callers keep
//! theirs below it (the field is gathered in rounds). Every message travels with one byte
//! more: OpenMPI refuses (`MPI_ERR_ARG`) an all-gather whose every count is zero.

use crate::comm::Comm;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, CommunicatorCollectives, Root};

/// The ranks of an MPI communicator (usually the world of `mpirun -np N`).
pub struct MpiComm {
    world: SimpleCommunicator,
}

impl std::fmt::Debug for MpiComm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpiComm")
            .field("rank", &self.rank())
            .field("size", &self.size())
            .finish()
    }
}

impl MpiComm {
    /// The ranks of `world`.
    #[must_use]
    pub fn new(world: SimpleCommunicator) -> Self {
        MpiComm { world }
    }
}

/// Counts and displacements of messages of `lengths` bytes, as MPI takes them.
fn partition(lengths: &[i32]) -> (Vec<i32>, usize) {
    let mut at = 0i32;
    let displs = lengths
        .iter()
        .map(|&n| {
            let d = at;
            at += n;
            d
        })
        .collect();
    (displs, at as usize)
}

/// The received buffer cut back into each rank's message (each without its padding byte).
fn split(buf: &[u8], lengths: &[i32], displs: &[i32]) -> Vec<Vec<u8>> {
    lengths
        .iter()
        .zip(displs)
        .map(|(&n, &d)| buf[d as usize..(d + n - 1) as usize].to_vec())
        .collect()
}

/// A message with its padding byte, and its length as MPI counts it.
fn padded(mine: &[u8]) -> (Vec<u8>, i32) {
    let mut m = Vec::with_capacity(mine.len() + 1);
    m.extend_from_slice(mine);
    m.push(0);
    let n = i32::try_from(m.len()).expect("a message under 2 GiB (callers split larger ones)");
    (m, n)
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let (mine, n) = padded(mine);
        let mut lengths = vec![0i32; self.size()];
        self.world.all_gather_into(&n, &mut lengths[..]);
        let (displs, total) = partition(&lengths);
        let mut buf = vec![0u8; total];
        {
            let mut part = PartitionMut::new(&mut buf[..], &lengths[..], &displs[..]);
            self.world.all_gather_varcount_into(&mine[..], &mut part);
        }
        split(&buf, &lengths, &displs)
    }

    fn gather(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        let root = self.world.process_at_rank(0);
        let (mine, n) = padded(mine);
        if self.rank() != 0 {
            root.gather_into(&n);
            root.gather_varcount_into(&mine[..]);
            return None;
        }
        let mut lengths = vec![0i32; self.size()];
        root.gather_into_root(&n, &mut lengths[..]);
        let (displs, total) = partition(&lengths);
        let mut buf = vec![0u8; total];
        {
            let mut part = PartitionMut::new(&mut buf[..], &lengths[..], &displs[..]);
            root.gather_varcount_into_root(&mine[..], &mut part);
        }
        Some(split(&buf, &lengths, &displs))
    }
}
