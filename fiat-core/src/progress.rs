//! How far a running solve has come (section 4's loop, one report per balance): the balances
//! made, the power still unprocessed, and the time since this run of the solve began, for a
//! progress bar or a caller that decides when to stop.
//!
//! Owns the report and its progress scale only; the solver fills it, and nothing here reads
//! the solver's light.

use std::time::Duration;

/// A solve's progress after a balance ([`crate::Solver::progress`]; the argument of the
/// observer of [`crate::Solver::solve_observed`]).
///
/// ```
/// use fiat_core::Progress;
/// // Half-way on the log scale from all power unprocessed (1) to the threshold (1e-4).
/// let p = Progress::new(10, 1e-2, 1e-4, std::time::Duration::ZERO);
/// assert!((p.fraction() - 0.5).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct Progress {
    /// Balances made since the solver was built.
    pub balances: usize,
    /// Unprocessed power over emitted power (summed over channels), in `[0, 1]`: already below
    /// 1 before the first balance, since setup distributes the emitters' light (scene 2a at
    /// default settings starts at 0.196), and 0 when nothing is left.
    pub unprocessed: f64,
    /// The solve's convergence threshold ([`crate::SolveOptions::threshold`]).
    pub threshold: f64,
    /// Time since this run of the solve began: its first balance after the solver was built
    /// or last stopped. [`crate::SolveOptions::time_limit`] counts the same time.
    pub elapsed: Duration,
}

impl Progress {
    /// A report of `balances` made, `unprocessed` of the emitted power left, under
    /// `threshold`, `elapsed` into the run.
    #[must_use]
    pub fn new(balances: usize, unprocessed: f64, threshold: f64, elapsed: Duration) -> Self {
        Self {
            balances,
            unprocessed,
            threshold,
            elapsed,
        }
    }

    /// How far the solve is towards convergence, in `[0, 1]`: the unprocessed fraction on a
    /// log scale, 0 with all the power unprocessed and 1 once it is at or below the
    /// threshold. The unprocessed power falls roughly geometrically with the bounces, so
    /// equal steps of this scale take roughly equal work.
    #[must_use]
    pub fn fraction(&self) -> f64 {
        if self.unprocessed <= self.threshold || self.threshold >= 1.0 {
            return 1.0;
        }
        if self.threshold.is_nan() || self.threshold <= 0.0 {
            return 0.0;
        }
        (self.unprocessed.ln() / self.threshold.ln()).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::Progress;
    use std::time::Duration;

    fn at(unprocessed: f64) -> f64 {
        Progress::new(0, unprocessed, 1e-3, Duration::ZERO).fraction()
    }

    #[test]
    fn the_scale_runs_from_nothing_done_to_the_threshold() {
        assert_eq!(at(1.0), 0.0);
        assert_eq!(
            at(2.0),
            0.0,
            "more than emitted (no budget holds it) is clamped"
        );
        assert!((at(0.1) - 1.0 / 3.0).abs() < 1e-12);
        assert!((at(0.01) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(at(1e-3), 1.0);
        assert_eq!(at(0.0), 1.0);
        // Monotone: less unprocessed power is never less progress.
        let mut last = 0.0;
        for k in 0..=60 {
            let f = at(10f64.powf(-k as f64 / 20.0));
            assert!(f >= last, "{f} < {last} at step {k}");
            last = f;
        }
    }

    #[test]
    fn a_degenerate_threshold_reads_as_done_or_not_started() {
        assert_eq!(Progress::new(0, 0.5, 1.0, Duration::ZERO).fraction(), 1.0);
        assert_eq!(Progress::new(0, 0.5, 0.0, Duration::ZERO).fraction(), 0.0);
        assert_eq!(Progress::new(0, 0.0, 0.0, Duration::ZERO).fraction(), 1.0);
    }
}
