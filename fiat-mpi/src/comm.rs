//! The collectives a distributed solve needs, behind one trait: an all-gather of messages of
//! any length, a gather onto rank 0, and the agreement on errors built on them. Implemented on
//! MPI (`MpiComm`, feature `mpi`) and on threads of one process ([`crate::LocalRanks`]).
//!
//! Owns the transport-neutral interface and the counting of what crosses it ([`Exchange`]);
//! must not know what the messages hold.

use std::time::{Duration, Instant};

/// A group of ranks that run the same program and meet in collectives: every rank calls
/// every collective, in the same order.
pub trait Comm {
    /// This rank, `0..size()`.
    fn rank(&self) -> usize;
    /// Ranks in the group.
    fn size(&self) -> usize;
    /// Every rank's `mine`, in rank order, on every rank (an all-gather of variable counts).
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>>;
    /// Every rank's `mine`, in rank order, on rank 0; `None` on the others.
    fn gather(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>>;
}

/// What crossed a [`Comm`]: collectives, bytes and the time spent in them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExchangeStats {
    /// Collectives called.
    pub collectives: u64,
    /// Bytes this rank sent (its messages, once per collective).
    pub bytes_sent: u64,
    /// Bytes this rank received (every rank's messages it got back, its own included).
    pub bytes_received: u64,
    /// Time spent inside collectives (waiting for the slowest rank included).
    pub seconds: f64,
}

/// A [`Comm`] with its traffic counted.
#[derive(Debug)]
pub struct Exchange<'c, C: Comm + ?Sized> {
    comm: &'c C,
    stats: ExchangeStats,
}

impl<'c, C: Comm + ?Sized> Exchange<'c, C> {
    /// Counts the traffic of `comm` from now.
    pub fn new(comm: &'c C) -> Self {
        Exchange {
            comm,
            stats: ExchangeStats::default(),
        }
    }

    /// The communicator.
    pub fn comm(&self) -> &'c C {
        self.comm
    }

    /// What crossed so far.
    pub fn stats(&self) -> ExchangeStats {
        self.stats
    }

    /// [`Comm::all_gather`], counted.
    pub fn all_gather(&mut self, mine: &[u8]) -> Vec<Vec<u8>> {
        let start = Instant::now();
        let all = self.comm.all_gather(mine);
        self.count(mine.len(), all.iter().map(Vec::len).sum(), start.elapsed());
        all
    }

    /// [`Comm::gather`], counted.
    pub fn gather(&mut self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        let start = Instant::now();
        let all = self.comm.gather(mine);
        let got = all.as_ref().map_or(0, |a| a.iter().map(Vec::len).sum());
        self.count(mine.len(), got, start.elapsed());
        all
    }

    fn count(&mut self, sent: usize, received: usize, took: Duration) {
        self.stats.collectives += 1;
        self.stats.bytes_sent += sent as u64;
        self.stats.bytes_received += received as u64;
        self.stats.seconds += took.as_secs_f64();
    }
}

/// An error of one rank, known to all.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("rank {rank}: {message}")]
pub struct RankError {
    /// The lowest rank that failed.
    pub rank: usize,
    /// Its error, as it printed it.
    pub message: String,
}

/// Every rank's outcome of a step that may fail on some ranks only: `Ok` on every rank if
/// every rank succeeded, else the same [`RankError`] (the lowest failing rank's) on every
/// rank, so that all stop together instead of waiting for the failed one in the next
/// collective. Every rank must call it at the same point.
pub fn agree<T, E: std::fmt::Display>(
    comm: &(impl Comm + ?Sized),
    local: Result<T, E>,
) -> Result<T, RankError> {
    let mine = match &local {
        Ok(_) => Vec::new(),
        Err(e) => {
            let mut m = vec![1];
            m.extend_from_slice(e.to_string().as_bytes());
            m
        }
    };
    let all = comm.all_gather(&mine);
    let failed = all.iter().enumerate().find(|(_, m)| !m.is_empty());
    match (failed, local) {
        (None, Ok(v)) => Ok(v),
        (Some((rank, m)), _) => Err(RankError {
            rank,
            message: String::from_utf8_lossy(&m[1..]).into_owned(),
        }),
        // Unreachable: this rank's own error is in the gather.
        (None, Err(e)) => Err(RankError {
            rank: comm.rank(),
            message: e.to_string(),
        }),
    }
}
