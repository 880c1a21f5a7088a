//! The specular lobe sums of the exact normalisation (paper section 5, `PowerCalc`'s `S_s`), per
//! side of a glossy triangle and incoming direction: computed on first use and kept.
//!
//! A glossy hit's lobe is normalised by `sum_i (d_i . r)+^Ns` over the direction set, where `r`
//! mirrors the incoming direction about the side's normal: a sum over every direction, for every
//! hit. The merged hits of one side and incoming direction (one per patch, and again in every
//! balance) all share it. Beside each sum the table keeps the part of it in the lobe's far tail
//! (the directions a balance does not trace, whose power it books at once). Owns the table and
//! its fill; knows nothing of materials beyond the key it is given, and is written only through
//! [`LobeSums::get_or_compute`], by any thread: every writer stores the same bits.

use glam::Vec3;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// The bits of an entry not computed yet (a NaN no sum of non-negative terms produces).
const EMPTY: u64 = u64::MAX;

/// Lobe sums per (side, incoming direction), in blocks of one per direction (see the module
/// docs). Sides with the same normal and exponent share a block.
#[derive(Debug)]
pub struct LobeSums {
    directions: usize,
    block_of: HashMap<([u32; 3], u32), u32>,
    sums: Vec<AtomicU64>,
    /// Beside each sum, the part of it in the lobe's far tail (the second value the fill
    /// gives).
    tails: Vec<AtomicU64>,
}

impl Clone for LobeSums {
    fn clone(&self) -> Self {
        LobeSums {
            directions: self.directions,
            block_of: self.block_of.clone(),
            sums: self
                .sums
                .iter()
                .map(|s| AtomicU64::new(s.load(Ordering::Relaxed)))
                .collect(),
            tails: self
                .tails
                .iter()
                .map(|s| AtomicU64::new(s.load(Ordering::Relaxed)))
                .collect(),
        }
    }
}

impl LobeSums {
    /// An empty table for a set of `directions` directions.
    #[must_use]
    pub fn new(directions: usize) -> Self {
        LobeSums {
            directions,
            block_of: HashMap::new(),
            sums: Vec::new(),
            tails: Vec::new(),
        }
    }

    /// The block of the side with unit normal `normal` and lobe exponent `exponent` (its
    /// value's bits), made on first use.
    pub fn side(&mut self, normal: Vec3, exponent: u32) -> u32 {
        let key = (
            [normal.x.to_bits(), normal.y.to_bits(), normal.z.to_bits()],
            exponent,
        );
        let next = (self.sums.len() / self.directions.max(1)) as u32;
        let block = *self.block_of.entry(key).or_insert(next);
        if block == next {
            self.sums
                .extend((0..self.directions).map(|_| AtomicU64::new(EMPTY)));
            self.tails
                .extend((0..self.directions).map(|_| AtomicU64::new(EMPTY)));
        }
        block
    }

    /// Frees the storage the blocks' growth left beyond them (the memory estimate counts the
    /// blocks themselves): called once every side is added.
    pub fn shrink_to_fit(&mut self) {
        self.sums.shrink_to_fit();
        self.tails.shrink_to_fit();
        self.block_of.shrink_to_fit();
    }

    /// The sum of `block` for incoming direction `dir` and its far tail: the ones kept, or
    /// `compute()`'s, kept. A reader that finds either missing computes both (another
    /// writer stores the same bits).
    #[inline]
    pub fn get_or_compute(
        &self,
        block: u32,
        dir: usize,
        compute: impl FnOnce() -> (f64, f64),
    ) -> (f64, f64) {
        let at = block as usize * self.directions + dir;
        let (sum, tail) = (&self.sums[at], &self.tails[at]);
        let bits = (sum.load(Ordering::Relaxed), tail.load(Ordering::Relaxed));
        if bits.0 != EMPTY && bits.1 != EMPTY {
            return (f64::from_bits(bits.0), f64::from_bits(bits.1));
        }
        let (s, t) = compute();
        sum.store(s.to_bits(), Ordering::Relaxed);
        tail.store(t.to_bits(), Ordering::Relaxed);
        (s, t)
    }

    /// Bytes the table holds.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        ((self.sums.capacity() + self.tails.capacity()) * std::mem::size_of::<AtomicU64>()
            + self.block_of.capacity() * (std::mem::size_of::<([u32; 3], u32, u32)>() + 1))
            as u64
    }

    /// An upper bound on [`Self::bytes`] for `sides` sides of `directions` directions, for
    /// the memory limit.
    #[must_use]
    pub fn estimate_bytes(sides: usize, directions: usize) -> u64 {
        // The map's storage at most doubles its entries (and its control bytes).
        (2 * sides * directions * std::mem::size_of::<AtomicU64>()
            + 2 * (sides + 4) * (std::mem::size_of::<([u32; 3], u32, u32)>() + 1)) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sum_is_computed_once_and_shared_by_sides_of_one_normal_and_exponent() {
        let mut t = LobeSums::new(4);
        let a = t.side(Vec3::Y, 50.0f32.to_bits());
        let b = t.side(Vec3::Y, 50.0f32.to_bits());
        let c = t.side(Vec3::X, 50.0f32.to_bits());
        let d = t.side(Vec3::Y, 20.0f32.to_bits());
        assert_eq!(a, b);
        assert_eq!(vec![a, c, d], vec![0, 1, 2]);
        let calls = std::cell::Cell::new(0);
        let f = |v: f64| {
            calls.set(calls.get() + 1);
            (v, v / 8.0)
        };
        assert_eq!(t.get_or_compute(a, 3, || f(2.5)), (2.5, 2.5 / 8.0));
        assert_eq!(t.get_or_compute(b, 3, || f(9.0)), (2.5, 2.5 / 8.0));
        assert_eq!(t.get_or_compute(a, 2, || f(0.0)), (0.0, 0.0));
        assert_eq!(t.get_or_compute(c, 3, || f(7.0)), (7.0, 7.0 / 8.0));
        assert_eq!(calls.get(), 3);
        t.shrink_to_fit();
        assert!(t.bytes() <= LobeSums::estimate_bytes(3, 4));
        assert_eq!(t.clone().get_or_compute(c, 3, || f(1.0)), (7.0, 7.0 / 8.0));
    }

    #[test]
    fn threads_filling_one_table_read_the_same_sums() {
        let mut t = LobeSums::new(64);
        let blocks: Vec<u32> = (0..8)
            .map(|k| t.side(Vec3::new(k as f32, 1.0, 0.0).normalize(), 7))
            .collect();
        let value = |b: u32, d: usize| {
            let v = f64::from(b) * 100.0 + d as f64 + 0.25;
            (v, v / 3.0)
        };
        let reads: Vec<Vec<f64>> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..4)
                .map(|w| {
                    let (t, blocks) = (&t, &blocks);
                    s.spawn(move || {
                        let mut out = Vec::new();
                        for i in 0..blocks.len() * 64 {
                            let k = (i * (2 * w + 1)) % (blocks.len() * 64);
                            let (b, d) = (blocks[k / 64], k % 64);
                            let (got, want) = (t.get_or_compute(b, d, || value(b, d)), value(b, d));
                            out.push((got.0 - want.0).abs() + (got.1 - want.1).abs());
                        }
                        out
                    })
                })
                .collect();
            workers.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(reads.iter().flatten().all(|&x| x == 0.0));
    }
}
