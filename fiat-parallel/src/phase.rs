//! One phase of per-thread tasks, ended by a barrier: the scheduling that every pooled strategy
//! shares (direction ownership and the shared-write engine). Owns the timing of a phase (busy
//! time and barrier wait per thread); must not know what the tasks do.
//!
//! Task 0 runs on the calling thread and the others are spawned on the pool. Called from
//! inside `pool.install` (the strategies install once per cell), a phase wakes only `n - 1`
//! threads: handing every phase to the pool from outside cost 0.13 s of 1.15 s on scene 2a at
//! one thread. With one thread nothing is handed over at all: [`cell`] runs the cell on the
//! calling thread and [`run`] runs its one task there.

use crate::ThreadStats;
use std::sync::atomic::{AtomicBool, Ordering};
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
        let delay = t.duration_since(start);
        let stats = w.clock().0;
        stats.start_delay += delay;
        stats.late_starts += u64::from(delay >= crate::stats::LATE_START);
        f(i, a, w);
        *w.clock().1 = t.elapsed();
    }
    let start = Instant::now();
    let n = items.len().min(workers.len());
    if n <= 1 {
        // One task: run it here; a scope would cost a hand-over to the pool and back.
        if let (Some(a), Some(w)) = (items.first_mut(), workers.first_mut()) {
            timed(f, start, 0, a, w);
        }
    } else {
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
    }
    let wall = start.elapsed();
    for w in &mut workers[..n] {
        let (stats, busy) = w.clock();
        stats.busy += *busy;
        stats.barrier_wait += wall.saturating_sub(*busy);
    }
}

/// Runs `body`, one cell's work, on a thread of `pool` (one hand-over per cell; the phases
/// inside run on the pool's threads), with the pool's other threads kept awake ([`awake`]).
/// With one thread `body` runs on the calling thread: no hand-over at all (measured on scene
/// 3a: 60-100 ms of 1.7 s spent handing 158 cells to a one-thread pool and back).
pub(crate) fn cell<R: Send>(
    pool: &rayon::ThreadPool,
    threads: usize,
    body: impl FnOnce() -> R + Send,
) -> R {
    if threads <= 1 {
        return body();
    }
    pool.install(|| awake(threads, body))
}

/// Runs `body` (a cell's phases, on a thread of the current pool) while `threads - 1` other
/// pool threads stay awake: each runs a job that executes the phases' tasks as they are spawned
/// (`rayon::yield_now`) until `body` returns, instead of falling asleep between phases and
/// waking for the next (measured: 86 us late per phase on scene 2a). Costs a spinning core
/// between phases, so it is used only while a cell is balanced.
pub(crate) fn awake<R: Send>(threads: usize, body: impl FnOnce() -> R + Send) -> R {
    if threads <= 1 {
        return body();
    }
    /// Sets the flag when dropped, so a panic in `body` releases the waiting jobs too.
    struct Release<'a>(&'a AtomicBool);
    impl Drop for Release<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let done = AtomicBool::new(false);
    let driver = rayon::current_thread_index();
    let mut out = None;
    rayon::scope(|s| {
        let release = Release(&done);
        for _ in 1..threads {
            s.spawn(|_| keep_awake(&done, driver));
        }
        out = Some(body());
        drop(release);
    });
    match out {
        Some(r) => r,
        None => unreachable!("rayon::scope returns only after its body ran"),
    }
}

/// The job of [`awake`]: run the pool's pending tasks until `done`. Never on the driving thread
/// (which would spin inside its own phase's wait).
fn keep_awake(done: &AtomicBool, driver: Option<usize>) {
    if rayon::current_thread_index() == driver {
        return;
    }
    while !done.load(Ordering::Acquire) {
        match rayon::yield_now() {
            Some(rayon::Yield::Executed) => {}
            _ => std::thread::yield_now(),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    /// A worker that counts its tasks (for the tests of the modules that run phases too).
    #[derive(Default)]
    pub(crate) struct W {
        stats: ThreadStats,
        busy: Duration,
        seen: usize,
    }

    impl Clocked for W {
        fn clock(&mut self) -> (&mut ThreadStats, &mut Duration) {
            (&mut self.stats, &mut self.busy)
        }
    }

    /// A pool of `n` threads, `n` items and `n` fresh workers.
    fn crew(n: usize) -> (rayon::ThreadPool, Vec<usize>, Vec<W>) {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        (pool, vec![0; n], (0..n).map(|_| W::default()).collect())
    }

    #[test]
    fn every_task_runs_once_and_the_calling_thread_takes_the_first() {
        let (pool, mut items, mut workers) = crew(3);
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

    #[test]
    fn a_task_that_waits_for_a_busy_thread_counts_as_a_late_start() {
        // The pool's other thread sleeps through the phase, so task 1 can start only after
        // task 0 (2 ms) returns: one late start, booked on worker 1 only.
        let (pool, mut items, mut workers) = crew(2);
        pool.install(|| {
            rayon::scope(|s| {
                s.spawn(|_| std::thread::sleep(Duration::from_millis(20)));
                // Let the sleeper be taken by the other thread before the phase starts.
                std::thread::sleep(Duration::from_millis(5));
                run(&pool, &mut items, &mut workers, &|i, _, _| {
                    if i == 0 {
                        let t = Instant::now();
                        while t.elapsed() < Duration::from_millis(2) {
                            std::hint::spin_loop();
                        }
                    }
                });
            });
        });
        assert_eq!(workers[0].stats.late_starts, 0);
        assert_eq!(workers[1].stats.late_starts, 1);
        assert!(workers[1].stats.start_delay >= Duration::from_millis(2));
    }

    #[test]
    fn awake_runs_the_phases_and_a_panic_in_them_does_not_hang() {
        let (pool, mut items, mut workers) = crew(2);
        let sum = pool.install(|| {
            awake(2, || {
                for _ in 0..20 {
                    run(&pool, &mut items, &mut workers, &|i, a, _| *a += i + 1);
                }
                items.iter().sum::<usize>()
            })
        });
        assert_eq!(sum, 60);
        let caught =
            pool.install(|| std::panic::catch_unwind(|| awake(2, || panic!("a kernel failed"))));
        assert!(caught.is_err());
    }
}
