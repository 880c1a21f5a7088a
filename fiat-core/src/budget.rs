//! The power budget (paper section 2, docs/design.md section 1): where every watt went.
//!
//! Owns the bookkeeping types: the global [`Budget`], the per-cell [`CellBudget`], and the
//! [`Tally`] a worker fills while balancing a cell. Knows nothing of geometry.
//!
//! Invariant, per channel and at every moment between balances:
//! `emitted = absorbed + escaped + unprocessed`, to float rounding (f64 accumulators).
//! `absorbed` includes three parts that are also reported on their own: `normalisation_loss`
//! (withheld by the Pu bound), `truncation_loss` (chains of hits inside one cell cut at
//! `max_intra_bounces`) and `rounding` (the difference between the f64 power a kernel computed
//! and the change it made to an f32 beam).

use crate::intra::IntraKey;
use glam::DVec3;

/// The global budget, per channel, in watts.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Budget {
    /// Power put into the light field by area emitters and directional lights.
    pub emitted: DVec3,
    /// Power absorbed by surfaces (including the three losses below).
    pub absorbed: DVec3,
    /// Power that left the root cube.
    pub escaped: DVec3,
    /// Power waiting in sexels.
    pub unprocessed: DVec3,
    /// Part of `absorbed` that the normalisation withheld (zero for `Exact`, to rounding).
    pub normalisation_loss: DVec3,
    /// Part of `absorbed` cut from chains of hits inside a cell longer than the limit.
    pub truncation_loss: DVec3,
    /// Part of `absorbed` lost (or, when negative, gained) to f32 storage of beams.
    pub rounding: DVec3,
    /// Total power that arrived at surfaces (every hit, counted each time).
    pub incident: DVec3,
}

impl Budget {
    /// `emitted - absorbed - escaped - unprocessed`, per channel.
    #[must_use]
    pub fn imbalance(&self) -> DVec3 {
        self.emitted - self.absorbed - self.escaped - self.unprocessed
    }

    /// Largest channel imbalance divided by the largest emitted channel (0 if nothing emitted).
    #[must_use]
    pub fn relative_imbalance(&self) -> f64 {
        let e = self.emitted.max_element();
        if e > 0.0 {
            self.imbalance().abs().max_element() / e
        } else {
            0.0
        }
    }

    /// Unprocessed power as a fraction of emitted power (sum over channels).
    #[must_use]
    pub fn unprocessed_fraction(&self) -> f64 {
        let e = self.emitted.element_sum();
        if e > 0.0 {
            self.unprocessed.element_sum() / e
        } else {
            0.0
        }
    }
}

/// The budget of one cell, per channel, in watts.
///
/// Invariant: `emitted + received = absorbed + escaped + sent + unprocessed`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CellBudget {
    /// Power that sources put into this cell (area emitters inside it, directional light
    /// entering the root cube through its faces).
    pub emitted: DVec3,
    /// Power deposited into this cell's sexels by other cells.
    pub received: DVec3,
    /// Power absorbed in this cell.
    pub absorbed: DVec3,
    /// Power that left the root cube from this cell.
    pub escaped: DVec3,
    /// Power this cell deposited into other cells' sexels.
    pub sent: DVec3,
    /// Power waiting in this cell's sexels.
    pub unprocessed: DVec3,
    /// Normalisation loss in this cell (part of `absorbed`).
    pub normalisation_loss: DVec3,
    /// Number of times the cell was balanced.
    pub balances: u32,
}

impl CellBudget {
    /// `emitted + received - absorbed - escaped - sent - unprocessed`.
    #[must_use]
    pub fn imbalance(&self) -> DVec3 {
        self.emitted + self.received - self.absorbed - self.escaped - self.sent - self.unprocessed
    }
}

/// What one worker booked while balancing (part of) a cell, merged into the budgets after.
///
/// Plain counters, one per worker: counting never contends. `deposited` holds, per destination
/// cell slot, the power written into that cell; `touched` lists the slots with a deposit.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    /// Power read out of the balanced cell's sexels.
    pub processed: DVec3,
    /// Power that arrived at surfaces (each hit).
    pub incident: DVec3,
    /// Power sent out of hits into directions (written, escaped or hitting again).
    pub reflected: DVec3,
    /// Specular lobe power that fell below the horizon (absorbed, physically), or in the lobe's
    /// far tail, below [`crate::balance::LOBE_FLOOR`].
    pub clipped: DVec3,
    /// Power that left the root cube.
    pub escaped: DVec3,
    /// Power written into other cells, as the change to their f32 beams.
    pub sent: DVec3,
    /// Computed minus stored power of every write.
    pub rounding: DVec3,
    /// Power of hits dropped at the intra-cell bounce limit.
    pub truncated: DVec3,
    /// `P (Kd + Ks)` of every hit distributed: what the Exact model sends out, before the
    /// horizon clips the specular lobe. Normalisation loss is `expected - reflected - clipped`.
    pub expected: DVec3,
    /// Power written per destination slot.
    pub deposited: Vec<DVec3>,
    /// Whether a slot is in `touched`.
    marked: Vec<bool>,
    /// Slots with a deposit, in first-touch order.
    pub touched: Vec<u32>,
    /// Beams (or sub-rays) intersected.
    pub beams: u64,
    /// Hits distributed.
    pub hits: u64,
    /// Outgoing directions written (deposits, escapes and new hits).
    pub directions_written: u64,
    /// Intra-cell light that arrived on triangles of the balanced cell, per bin (kept by the
    /// solver for shading: it never passes through a sexel).
    pub intra: Vec<(IntraKey, DVec3)>,
}

impl Tally {
    /// An empty tally for a field of `cells` slots.
    #[must_use]
    pub fn new(cells: usize) -> Self {
        Tally {
            deposited: vec![DVec3::ZERO; cells],
            marked: vec![false; cells],
            ..Tally::default()
        }
    }

    /// Books `power` written into slot `slot` (the f32 change) and the rounding of that write.
    #[inline]
    pub fn deposit(&mut self, slot: usize, computed: DVec3, stored: DVec3) {
        if !self.marked[slot] {
            self.marked[slot] = true;
            self.touched.push(slot as u32);
        }
        self.deposited[slot] += stored;
        self.sent += stored;
        self.rounding += computed - stored;
        self.directions_written += 1;
    }

    /// Adds `power` to the deposit of `slot` alone (a deposit read back from another
    /// process, whose other counters are read with it).
    pub(crate) fn add_deposited(&mut self, slot: usize, power: DVec3) {
        if !self.marked[slot] {
            self.marked[slot] = true;
            self.touched.push(slot as u32);
        }
        self.deposited[slot] += power;
    }

    /// Clears every counter, keeping the allocation.
    pub fn clear(&mut self) {
        for &s in &self.touched {
            self.deposited[s as usize] = DVec3::ZERO;
            self.marked[s as usize] = false;
        }
        let deposited = std::mem::take(&mut self.deposited);
        let marked = std::mem::take(&mut self.marked);
        let mut touched = std::mem::take(&mut self.touched);
        touched.clear();
        *self = Tally {
            deposited,
            marked,
            touched,
            ..Tally::default()
        };
    }

    /// Normalisation loss booked by this tally.
    #[must_use]
    pub fn normalisation_loss(&self) -> DVec3 {
        self.expected - self.reflected - self.clipped
    }

    /// Adds `other` into `self` (merging worker tallies, in worker order).
    pub fn absorb(&mut self, other: &Tally) {
        self.processed += other.processed;
        self.incident += other.incident;
        self.reflected += other.reflected;
        self.clipped += other.clipped;
        self.escaped += other.escaped;
        self.sent += other.sent;
        self.rounding += other.rounding;
        self.truncated += other.truncated;
        self.expected += other.expected;
        for &s in &other.touched {
            if !self.marked[s as usize] {
                self.marked[s as usize] = true;
                self.touched.push(s);
            }
            self.deposited[s as usize] += other.deposited[s as usize];
        }
        self.intra.extend_from_slice(&other.intra);
        self.beams += other.beams;
        self.hits += other.hits;
        self.directions_written += other.directions_written;
    }
}
