//! How many worker threads a strategy may start: the one bound every constructor applies
//! before it spawns anything (`0` means one per core, as in rayon).
//!
//! Owns the bound, its check and the building of a pool; what runs on a pool is the
//! strategies'.

use crate::ParallelError;
use std::sync::Arc;

/// Threads a strategy may use at most: 64, or 8 per core where that is more. Past the cores,
/// threads only take turns (the strategies' barriers then wait on the scheduler), so the bound
/// is generous for experiments and still refuses what cannot be meant.
#[must_use]
pub fn max_threads() -> usize {
    (8 * available_cores()).max(64)
}

/// Cores this process may run on (1 when the system cannot tell).
#[must_use]
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// The worker count for `threads` asked: `0` is one per core; above [`max_threads`] is refused.
pub fn worker_count(threads: usize) -> Result<usize, ParallelError> {
    match threads {
        0 => Ok(available_cores()),
        n if n <= max_threads() => Ok(n),
        n => Err(ParallelError::TooManyThreads {
            asked: n,
            max: max_threads(),
            cores: available_cores(),
        }),
    }
}

/// A rayon pool of `threads` workers (0: one per core; at most [`max_threads`]), its threads
/// named `fiat-{name}-{i}`: what every strategy builds when it is not given a pool of the
/// caller's (the `with_pool` constructors). Share it between strategies and shading with
/// [`Arc::clone`].
///
/// ```
/// let pool = fiat_parallel::pool(2, "mine")?;
/// assert_eq!(pool.current_num_threads(), 2);
/// # Ok::<(), fiat_parallel::ParallelError>(())
/// ```
pub fn pool(threads: usize, name: &'static str) -> Result<Arc<rayon::ThreadPool>, ParallelError> {
    let threads = worker_count(threads)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(move |i| format!("fiat-{name}-{i}"))
        .build()
        .map(Arc::new)
        .map_err(|e| ParallelError::Pool {
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_means_every_core_and_the_bound_is_refused_past() {
        assert_eq!(worker_count(0).unwrap(), available_cores());
        assert_eq!(worker_count(3).unwrap(), 3);
        assert_eq!(worker_count(max_threads()).unwrap(), max_threads());
        let e = worker_count(max_threads() + 1).unwrap_err().to_string();
        assert!(e.contains(&max_threads().to_string()), "{e}");
        assert!(max_threads() >= 64);
    }
}
