//! The order in which direction ownership's chunks are claimed in a phase: heaviest first
//! (the longest-processing-time rule), so that the last chunks taken, which decide how long
//! the other threads wait at the barrier, are the light ones. Owns the cost estimates; must not
//! change what a chunk's work is (the order of claims changes no result: each chunk's writes
//! are made by one thread, in one order, whoever takes it).
//!
//! Costs are estimates, cheap next to the work they order: phase 1's is what each chunk traced
//! at the cell's last balance (kept by direction ownership), or before a cell's first balance
//! the count of its pending beams; phase 2's is the number of (hit, direction) pairs above the
//! hit's horizon, since `DistribLight` returns at once below it and intersects and propagates
//! above it. The direction set's stride order makes each chunk sample the whole sphere, but a
//! chunk is a few directions (6 of 192 by default), so how many of them a surface faces varies
//! from chunk to chunk, and the same chunks are heavy for every hit on one surface.

use fiat_core::glam::Vec3;
use fiat_core::kernel::Hit;
use std::ops::Range;

/// Distinct hit normals counted apart; hits with other normals are left out of the estimate
/// (a cell's hits lie on its few triangles, each with one normal a side).
const NORMALS: usize = 16;

/// Reusable storage for a phase's claim order.
#[derive(Debug, Default)]
pub(crate) struct ClaimOrder {
    costs: Vec<u64>,
    order: Vec<usize>,
}

impl ClaimOrder {
    /// Chunks in order of `costs` (one per chunk), heaviest first.
    pub(crate) fn by_cost(&mut self, costs: impl Iterator<Item = u64>) -> &[usize] {
        self.costs.clear();
        self.costs.extend(costs);
        heaviest_first(&self.costs, &mut self.order);
        &self.order
    }

    /// Phase 2's order: chunks (their directions `ranges`, in chunk order) by [`lit_pairs`].
    pub(crate) fn for_hits(
        &mut self,
        dirs: &[Vec3],
        ranges: impl Iterator<Item = Range<usize>>,
        hits: &[Hit],
    ) -> &[usize] {
        lit_pairs(dirs, ranges, hits, &mut self.costs);
        heaviest_first(&self.costs, &mut self.order);
        &self.order
    }
}

/// Writes into `order` the chunk indices `0..costs.len()`, heaviest first (ties in index order).
fn heaviest_first(costs: &[u64], order: &mut Vec<usize>) {
    order.clear();
    order.extend(0..costs.len());
    order.sort_by_key(|&c| std::cmp::Reverse(costs[c]));
}

/// Phase 2's cost of each chunk (its directions `ranges`, in order, covering `dirs`): the
/// number of (hit, direction) pairs with the direction above the hit's horizon.
fn lit_pairs(
    dirs: &[Vec3],
    ranges: impl Iterator<Item = Range<usize>>,
    hits: &[Hit],
    costs: &mut Vec<u64>,
) {
    // Hits per normal: consecutive hits often share a triangle, so the last normal is tried
    // first.
    let mut normals: [(Vec3, u64); NORMALS] = [(Vec3::ZERO, 0); NORMALS];
    let mut len = 0;
    let mut last = 0;
    for h in hits {
        if len > 0 && normals[last].0 == h.m {
            normals[last].1 += 1;
        } else if let Some(i) = normals[..len].iter().position(|n| n.0 == h.m) {
            normals[i].1 += 1;
            last = i;
        } else if len < NORMALS {
            normals[len] = (h.m, 1);
            last = len;
            len += 1;
        }
    }
    costs.clear();
    for range in ranges {
        let lit: u64 = dirs[range]
            .iter()
            .map(|w| {
                normals[..len]
                    .iter()
                    .filter(|n| w.dot(n.0) > 0.0)
                    .map(|n| n.1)
                    .sum::<u64>()
            })
            .sum();
        costs.push(lit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hit(m: Vec3) -> Hit {
        Hit {
            point: Vec3::ZERO,
            m,
            r: m,
            power: Default::default(),
            scales: Default::default(),
            triangle: 0,
            footprint: None,
            books_arrival: true,
            source: None,
            tail: None,
        }
    }

    #[test]
    fn a_floor_lights_the_upper_directions_only() {
        let dirs = [Vec3::Z, Vec3::new(0.6, 0.0, 0.8), Vec3::X, -Vec3::Z];
        let ranges = [0..1, 1..3, 3..4];
        let mut costs = Vec::new();
        let floor = vec![hit(Vec3::Z); 5];
        lit_pairs(&dirs, ranges.iter().cloned(), &floor, &mut costs);
        // Vec3::X is on the horizon: not above it.
        assert_eq!(costs, [5, 5, 0]);
        let mut hits = floor;
        hits.extend([hit(-Vec3::Z), hit(Vec3::X), hit(-Vec3::Z)]);
        lit_pairs(&dirs, ranges.iter().cloned(), &hits, &mut costs);
        // Z: the floor's 5; (0.6, 0, 0.8): the floor's 5 and X's 1; X: X's 1; -Z: the ceiling's 2.
        assert_eq!(costs, [5, 5 + 1 + 1, 2]);
        let mut order = Vec::new();
        heaviest_first(&costs, &mut order);
        assert_eq!(order, [1, 0, 2]);
    }

    #[test]
    fn ties_keep_index_order_and_every_chunk_is_listed_once() {
        let mut order = Vec::new();
        heaviest_first(&[3, 7, 3, 0, 7], &mut order);
        assert_eq!(order, [1, 4, 0, 2, 3]);
    }
}
