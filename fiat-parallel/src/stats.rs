//! Instrumentation: what each thread of a strategy did, counted in thread-private slots and
//! read after the run (counting never contends).

use std::time::Duration;

/// The start delay from which a task counts in [`ThreadStats::late_starts`]: 100 us, some
/// twenty times a hand-over to a running thread (measured: under 5 us for 93% of the tasks of
/// direction ownership on scene 2a at two threads).
pub const LATE_START: Duration = Duration::from_micros(100);

/// Counters of one worker thread.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ThreadStats {
    /// Beams (sub-rays) intersected.
    pub beams: u64,
    /// Hits distributed (each hit counted once, by the thread that found it).
    pub hits: u64,
    /// Outgoing directions written.
    pub directions_written: u64,
    /// Time working.
    pub busy: Duration,
    /// Time waiting at the end of a phase for the slowest thread (the barrier).
    pub barrier_wait: Duration,
    /// Time from the start of a phase to the start of this thread's task in it: the hand-over
    /// (and, for a sleeping thread, its wake-up). Part of the other threads' barrier wait.
    pub start_delay: Duration,
    /// Tasks that began [`LATE_START`] or more after their phase did: the thread was not
    /// running when the phase began (descheduled by the system, or asleep), so the phase's
    /// work fell to the others, or the task was run by the thread that spawned it.
    pub late_starts: u64,
    /// Time waiting for locks held by other threads.
    pub lock_wait: Duration,
    /// Lock acquisitions that found the lock taken.
    pub lock_contentions: u64,
    /// Private buffers written back.
    pub buffer_flushes: u64,
    /// Largest number of bytes this thread held in update or hit buffers.
    pub peak_buffer_bytes: u64,
}

/// Counters of a run, per thread, and the phases (barriers) it went through.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// One entry per worker thread.
    pub threads: Vec<ThreadStats>,
    /// Barriers crossed (phase ends).
    pub barriers: u64,
    /// Hit-buffer fills that triggered a distribution phase before the cell's beams were done.
    pub buffer_flushes: u64,
}

impl RunStats {
    /// Beams over all threads.
    #[must_use]
    pub fn beams(&self) -> u64 {
        self.threads.iter().map(|t| t.beams).sum()
    }

    /// Hits over all threads.
    #[must_use]
    pub fn hits(&self) -> u64 {
        self.threads.iter().map(|t| t.hits).sum()
    }

    /// Directions written over all threads.
    #[must_use]
    pub fn directions_written(&self) -> u64 {
        self.threads.iter().map(|t| t.directions_written).sum()
    }

    /// Bytes of buffers held at once, over all threads (sum of each thread's peak).
    #[must_use]
    pub fn buffer_bytes(&self) -> u64 {
        self.threads.iter().map(|t| t.peak_buffer_bytes).sum()
    }

    /// Load imbalance: the busiest thread's directions written over the mean (1 = even).
    #[must_use]
    pub fn imbalance(&self) -> f64 {
        let n = self.threads.len().max(1) as f64;
        let mean = self.directions_written() as f64 / n;
        let max = self
            .threads
            .iter()
            .map(|t| t.directions_written)
            .max()
            .unwrap_or(0) as f64;
        if mean > 0.0 {
            max / mean
        } else {
            1.0
        }
    }
}
