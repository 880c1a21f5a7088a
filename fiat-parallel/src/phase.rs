//! One phase of per-thread tasks, ended by a barrier: the scheduling that every pooled strategy
//! shares (direction ownership and the shared-write engine). Owns the timing of a phase (busy
//! time and barrier wait per thread); must not know what the tasks do.
//!
//! Task 0 runs on the calling thread and the others are spawned on the pool. Called from
//! inside `pool.install` (the strategies install once per cell), a phase therefore hands no
//! work across threads when the pool has one thread, and wakes only `n - 1` threads otherwise:
//! handing every phase to the pool from outside cost 0.13 s of 1.15 s on scene 2a at one
//! thread, most of direction ownership's deficit against the serial solver.

use crate::ThreadStats;
use std::time::{Duration, Instant};

/// A worker whose phases are timed.
pub(crate) trait Clocked: Send {
    /// The worker's counters and the busy time of its current phase.
    fn clock(&mut self) -> (&mut ThreadStats, &mut Duration);
}

/// Runs `f(i, &mut items[i], &mut workers[i])` for every `i` (the shorter slice decides) and
/// returns when all are done: one barrier. Books each worker's busy time, its wait for the
/// slowest, and how long after the phase began its task started (a sleeping thread's wake-up).
pub(crate) fn run<A: Send, W: Clocked>(
    pool: &rayon::ThreadPool,
    items: &mut [A],
    workers: &mut [W],
    f: &(dyn Fn(usize, &mut A, &mut W) + Sync),
) {
    fn timed<A, W: Clocked>(
        f: &(dyn Fn(usize, &mut A, &mut W) + Sync),
        start: Instant,
        i: usize,
        a: &mut A,
        w: &mut W,
    ) {
        let t = Instant::now();
        w.clock().0.start_delay += t.duration_since(start);
        f(i, a, w);
        *w.clock().1 = t.elapsed();
    }
    let start = Instant::now();
    let n = items.len().min(workers.len());
    pool.scope(|s| {
        let mut tasks = items.iter_mut().zip(workers.iter_mut()).enumerate();
        let first = tasks.next();
        for (i, (a, w)) in tasks {
            s.spawn(move |_| timed(f, start, i, a, w));
        }
        if let Some((i, (a, w))) = first {
            timed(f, start, i, a, w);
        }
    });
    let wall = start.elapsed();
    for w in &mut workers[..n] {
        let (stats, busy) = w.clock();
        stats.busy += *busy;
        stats.barrier_wait += wall.saturating_sub(*busy);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[derive(Default)]
    struct W {
        stats: ThreadStats,
        busy: Duration,
        seen: usize,
    }

    impl Clocked for W {
        fn clock(&mut self) -> (&mut ThreadStats, &mut Duration) {
            (&mut self.stats, &mut self.busy)
        }
    }

    #[test]
    fn every_task_runs_once_and_the_calling_thread_takes_the_first() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let mut items = vec![0usize; 3];
        let mut workers: Vec<W> = (0..3).map(|_| W::default()).collect();
        let calls = AtomicUsize::new(0);
        let start = std::time::Instant::now();
        pool.install(|| {
            let caller = rayon::current_thread_index();
            for _ in 0..50 {
                run(&pool, &mut items, &mut workers, &|i, a, w| {
                    calls.fetch_add(1, Ordering::Relaxed);
                    *a += i + 1;
                    w.seen += 1;
                    if i == 0 {
                        assert_eq!(rayon::current_thread_index(), caller);
                    }
                });
            }
        });
        let elapsed = start.elapsed();
        assert_eq!(calls.load(Ordering::Relaxed), 150);
        // Every task's start delay and busy time lie inside the run.
        for w in &workers {
            assert!(w.stats.start_delay + w.stats.busy <= elapsed);
            assert!(w.stats.barrier_wait <= elapsed);
        }
        assert_eq!(items, vec![50, 100, 150]);
        assert!(workers.iter().all(|w| w.seen == 50));
    }
}
