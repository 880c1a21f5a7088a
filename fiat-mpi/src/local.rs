//! `LocalRanks`: ranks as threads of one process, meeting in the same collectives as MPI
//! ranks do, so the distributed solve runs (and is tested) on a machine without MPI. Each
//! rank's data is its own (its slice of the field); only the messages are shared.
//!
//! Owns the in-process transport alone. A rank that panics ends the group: the others panic
//! at their next collective instead of waiting for it forever.

use crate::comm::Comm;
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};

/// The state the ranks of a group share.
#[derive(Debug)]
struct Shared {
    size: usize,
    state: Mutex<State>,
    turn: Condvar,
}

#[derive(Debug)]
struct State {
    /// Each rank's message of the collective under way.
    slots: Vec<Option<Vec<u8>>>,
    /// Ranks arrived at the current barrier.
    arrived: usize,
    /// Barriers passed: a rank waits until this moves on.
    generation: u64,
    /// A rank panicked.
    dead: bool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Waits until every rank arrived (or one died: then panics).
    fn barrier(&self) {
        let mut s = self.lock();
        assert!(!s.dead, "another rank of the group failed");
        s.arrived += 1;
        if s.arrived == self.size {
            s.arrived = 0;
            s.generation += 1;
            self.turn.notify_all();
            return;
        }
        let generation = s.generation;
        while s.generation == generation && !s.dead {
            s = self.turn.wait(s).unwrap_or_else(PoisonError::into_inner);
        }
        assert!(!s.dead, "another rank of the group failed");
    }

    fn die(&self) {
        self.lock().dead = true;
        self.turn.notify_all();
    }
}

/// One rank of a [`LocalRanks`] group.
#[derive(Debug)]
pub struct LocalComm<'s> {
    rank: usize,
    shared: &'s Shared,
}

impl Comm for LocalComm<'_> {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.shared.size
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        // Every rank has read the last collective's messages before any writes this one's.
        self.shared.barrier();
        self.shared.lock().slots[self.rank] = Some(mine.to_vec());
        self.shared.barrier();
        let s = self.shared.lock();
        s.slots
            .iter()
            .map(|m| m.clone().unwrap_or_default())
            .collect()
    }

    fn gather(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        self.shared.barrier();
        self.shared.lock().slots[self.rank] = Some(mine.to_vec());
        self.shared.barrier();
        if self.rank != 0 {
            return None;
        }
        let mut s = self.shared.lock();
        Some(
            s.slots
                .iter_mut()
                .map(|m| m.take().unwrap_or_default())
                .collect(),
        )
    }
}

/// A group of ranks on threads of this process.
#[derive(Debug, Clone, Copy)]
pub struct LocalRanks {
    size: usize,
}

impl LocalRanks {
    /// A group of `size` ranks (at least 1).
    #[must_use]
    pub fn new(size: usize) -> Self {
        LocalRanks { size: size.max(1) }
    }

    /// Runs `rank` on every rank, each on a thread of its own, and returns their results in
    /// rank order. If a rank panics, the others panic at their next collective, and this
    /// panics with the first rank's message.
    pub fn run<T: Send>(&self, rank: impl Fn(&LocalComm<'_>) -> T + Sync) -> Vec<T> {
        let shared = Shared {
            size: self.size,
            state: Mutex::new(State {
                slots: vec![None; self.size],
                arrived: 0,
                generation: 0,
                dead: false,
            }),
            turn: Condvar::new(),
        };
        let outcomes: Vec<std::thread::Result<T>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..self.size)
                .map(|r| {
                    let (shared, rank) = (&shared, &rank);
                    s.spawn(move || {
                        let comm = LocalComm { rank: r, shared };
                        let out =
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| rank(&comm)));
                        if out.is_err() {
                            shared.die();
                        }
                        out
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(Err))
                .collect()
        });
        outcomes
            .into_iter()
            .map(|o| o.unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::{agree, Exchange};

    #[test]
    fn every_rank_gets_every_message_in_rank_order_round_after_round() {
        for size in 1..=4 {
            let got = LocalRanks::new(size).run(|c| {
                let mut rounds = Vec::new();
                for round in 0..20u8 {
                    let mine = vec![round; c.rank() + usize::from(round % 3)];
                    rounds.push(c.all_gather(&mine));
                }
                let root = c.gather(&[c.rank() as u8]);
                (rounds, root)
            });
            for (r, (rounds, root)) in got.iter().enumerate() {
                for (round, all) in rounds.iter().enumerate() {
                    let want: Vec<Vec<u8>> = (0..size)
                        .map(|k| vec![round as u8; k + round % 3])
                        .collect();
                    assert_eq!(all, &want, "rank {r} of {size}, round {round}");
                }
                let want: Vec<Vec<u8>> = (0..size).map(|k| vec![k as u8]).collect();
                assert_eq!(root.as_ref(), (r == 0).then_some(&want));
            }
        }
    }

    #[test]
    fn one_ranks_error_reaches_every_rank() {
        let out = LocalRanks::new(3).run(|c| {
            let local: Result<u32, String> = if c.rank() == 1 {
                Err("bad scene file".into())
            } else {
                Ok(7)
            };
            agree(c, local)
        });
        for o in &out {
            let e = o.as_ref().unwrap_err();
            assert_eq!((e.rank, e.message.as_str()), (1, "bad scene file"));
        }
        let ok = LocalRanks::new(2).run(|c| agree(c, Ok::<_, String>(c.rank())));
        assert_eq!(ok, vec![Ok(0), Ok(1)]);
    }

    #[test]
    fn a_panicking_rank_ends_the_group_instead_of_hanging_it() {
        let result = std::panic::catch_unwind(|| {
            LocalRanks::new(3).run(|c| {
                if c.rank() == 2 {
                    panic!("rank 2 fails");
                }
                // The others wait in collectives that rank 2 never joins.
                for _ in 0..3 {
                    c.all_gather(&[1]);
                }
            })
        });
        assert!(result.is_err());
    }

    #[test]
    fn the_exchange_counts_what_crossed() {
        let stats = LocalRanks::new(2).run(|c| {
            let mut x = Exchange::new(c);
            x.all_gather(&[0; 10]);
            x.gather(&[0; 3]);
            x.stats()
        });
        assert_eq!(stats[0].collectives, 2);
        assert_eq!(stats[0].bytes_sent, 13);
        assert_eq!(stats[0].bytes_received, 20 + 6);
        assert_eq!(stats[1].bytes_received, 20);
    }
}
