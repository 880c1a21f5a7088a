//! Who owns which directions (paper section 6): the directions cut into chunks as
//! `DirectionOwnership` cuts them, and the chunks dealt to the ranks in contiguous runs, so a
//! rank's directions are one range and its part of the field one run.
//!
//! Owns the cut alone; the same cut on every rank (it depends on the counts only).

use fiat_core::kernel::run_dirs;
use std::ops::Range;

/// The chunks of the directions and the ranks' shares of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ownership {
    /// Directions D.
    pub directions: usize,
    /// Chunks the directions are cut into (the order of every sum over them).
    pub chunks: usize,
    /// Ranks sharing the chunks.
    pub ranks: usize,
}

/// A rank that would own nothing.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "rank {rank} of {ranks} would own no directions: {ranks} ranks for {chunks} chunks of \
     {directions} directions (start at most {chunks} ranks, or raise --chunks up to \
     {directions})"
)]
pub struct NoDirections {
    /// The rank.
    pub rank: usize,
    /// Ranks started.
    pub ranks: usize,
    /// Chunks.
    pub chunks: usize,
    /// Directions.
    pub directions: usize,
}

impl Ownership {
    /// `directions` cut into `chunks` chunks (clamped to `1..=directions`, as
    /// `DirectionOwnership` clamps them) among `ranks` ranks.
    #[must_use]
    pub fn new(directions: usize, chunks: usize, ranks: usize) -> Self {
        Ownership {
            directions,
            chunks: chunks.clamp(1, directions.max(1)),
            ranks: ranks.max(1),
        }
    }

    /// The chunks rank `rank` owns, or an error if it would own none.
    pub fn chunks_of(&self, rank: usize) -> Result<Range<usize>, NoDirections> {
        let r = run_dirs(rank, self.ranks, self.chunks);
        if r.is_empty() || rank >= self.ranks {
            return Err(NoDirections {
                rank,
                ranks: self.ranks,
                chunks: self.chunks,
                directions: self.directions,
            });
        }
        Ok(r)
    }

    /// The directions of chunk `c`.
    #[must_use]
    pub fn dirs_of_chunk(&self, c: usize) -> Range<usize> {
        run_dirs(c, self.chunks, self.directions)
    }

    /// The directions rank `rank` owns (its chunks' together).
    pub fn dirs_of(&self, rank: usize) -> Result<Range<usize>, NoDirections> {
        let c = self.chunks_of(rank)?;
        Ok(self.dirs_of_chunk(c.start).start..self.dirs_of_chunk(c.end - 1).end)
    }

    /// The chunks of every rank, in rank order (ranks that own none get an empty range).
    #[must_use]
    pub fn all_chunks(&self) -> Vec<Range<usize>> {
        (0..self.ranks)
            .map(|r| run_dirs(r, self.ranks, self.chunks))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ranks_own_every_direction_once_in_order() {
        for (d, c) in [(12, 32), (48, 32), (192, 32), (192, 5), (768, 64)] {
            for ranks in 1..=6 {
                let o = Ownership::new(d, c, ranks);
                if ranks > o.chunks {
                    assert!((0..ranks).any(|r| o.dirs_of(r).is_err()));
                    continue;
                }
                let mut next = 0;
                for r in 0..ranks {
                    let dirs = o.dirs_of(r).unwrap();
                    assert_eq!(dirs.start, next, "D {d} chunks {c} ranks {ranks}");
                    assert!(!dirs.is_empty());
                    next = dirs.end;
                }
                assert_eq!(next, d);
            }
        }
    }

    #[test]
    fn more_ranks_than_chunks_is_named_with_the_way_out() {
        let o = Ownership::new(12, 2, 3);
        let failed: Vec<_> = (0..3).filter_map(|r| o.dirs_of(r).err()).collect();
        assert_eq!(failed.len(), 1, "two chunks keep two of three ranks busy");
        let e = &failed[0];
        let msg = e.to_string();
        assert!(
            msg.contains("3 ranks for 2 chunks of 12 directions"),
            "{msg}"
        );
    }
}
