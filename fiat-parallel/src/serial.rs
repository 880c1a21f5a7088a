//! `Serial`: the fiat-core balancer, unchanged; the reference every strategy must agree with.

use crate::{RunStats, Strategy, ThreadStats};
use fiat_core::glam::Vec3;
use fiat_core::kernel::{Scratch, Tally, Transport};
use std::time::Instant;

/// The serial `BalanceCell` of paper Figure 3(a), on the calling thread.
#[derive(Debug, Default)]
pub struct Serial {
    stats: ThreadStats,
}

impl Serial {
    /// The serial strategy.
    #[must_use]
    pub fn new() -> Self {
        Serial::default()
    }
}

impl Strategy for Serial {
    fn name(&self) -> &'static str {
        "serial"
    }

    fn threads(&self) -> usize {
        1
    }

    fn balance_cell(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        pending: &mut [Vec3],
        gathered: &mut [Vec3],
        tally: &mut Tally,
        scratch: &mut Scratch,
    ) {
        let t = Instant::now();
        tr.balance_cell(leaf, pending, gathered, tally, scratch);
        self.stats.busy += t.elapsed();
        self.stats.beams += tally.beams;
        self.stats.hits += tally.hits;
        self.stats.directions_written += tally.directions_written;
    }

    fn stats(&self) -> RunStats {
        RunStats {
            threads: vec![self.stats],
            barriers: 0,
            buffer_flushes: 0,
        }
    }
}
