//! The light field: per leaf that holds light, per face, N x N sexels, and per direction that
//! enters through that face one beam of RGB power (paper section 2, Figure 2).
//!
//! Owns beam storage, its layout and the sexel geometry of a face. Knows nothing of materials or
//! scheduling; the balancing kernels read and write it through indices.
//!
//! # Layout
//! Direction-major: `index = ((d * cells + cell) * 3 + axis) * N^2 + sexel`. Each direction enters
//! a cell through exactly one face per axis (the one its sign along that axis picks), so a cell
//! stores `3 N^2` beams per direction and no slot is wasted. All beams of one direction, in every
//! cell, are one contiguous run: a strategy that gives each thread a range of directions can hand
//! it a disjoint `&mut` slice, and write without locks.
//!
//! Two arrays share the layout: `pending` (power that arrived and waits to be balanced) and
//! `gathered` (all power that ever arrived, kept for view-independent shading).
//!
//! A field may store only the run of a contiguous range of directions ([`LightField::slice`]):
//! the part of the field one process of a distributed solve owns. Indices stay global; the
//! stored arrays start at [`LightField::offset`].

use crate::directions::Face;
use crate::octree::{Leaf, Octree};
use glam::Vec3;
use std::ops::Range;

/// Bytes per stored beam: two arrays of f32 RGB.
pub const BYTES_PER_BEAM: u64 = 2 * 12;

/// Where each beam lives: the dimensions of the field and the map from leaves to storage slots.
/// Read-only during balancing, so every worker can share it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    directions: usize,
    sexels: usize,
    slot_of_leaf: Vec<u32>,
    leaf_of_slot: Vec<u32>,
}

/// Marks a leaf that holds no light (an empty leaf when misses are carried through).
const NO_SLOT: u32 = u32::MAX;

impl FieldLayout {
    /// The layout for the leaves of `octree` that hold light: every leaf, or with `skip_empty`
    /// only those that overlap a triangle.
    #[must_use]
    pub fn new(octree: &Octree, directions: usize, sexels: usize, skip_empty: bool) -> Self {
        let mut slot_of_leaf = Vec::with_capacity(octree.leaves().len());
        let mut leaf_of_slot = Vec::new();
        for (i, l) in octree.leaves().iter().enumerate() {
            if skip_empty && l.is_empty() {
                slot_of_leaf.push(NO_SLOT);
            } else {
                slot_of_leaf.push(leaf_of_slot.len() as u32);
                leaf_of_slot.push(i as u32);
            }
        }
        FieldLayout {
            directions,
            sexels,
            slot_of_leaf,
            leaf_of_slot,
        }
    }

    /// Number of beams.
    #[must_use]
    pub fn len(&self) -> usize {
        self.leaf_of_slot.len() * self.directions * 3 * self.sexels * self.sexels
    }

    /// Whether there are no beams.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of directions D.
    #[inline]
    #[must_use]
    pub fn directions(&self) -> usize {
        self.directions
    }

    /// Sexels per face side, N.
    #[inline]
    #[must_use]
    pub fn sexels(&self) -> usize {
        self.sexels
    }

    /// Number of cells that hold light.
    #[inline]
    #[must_use]
    pub fn cells(&self) -> usize {
        self.leaf_of_slot.len()
    }

    /// Storage slot of a leaf, if it holds light.
    #[inline]
    #[must_use]
    pub fn slot(&self, leaf: usize) -> Option<usize> {
        let s = self.slot_of_leaf[leaf];
        (s != NO_SLOT).then_some(s as usize)
    }

    /// The leaf stored in `slot`.
    #[inline]
    #[must_use]
    pub fn leaf_of(&self, slot: usize) -> usize {
        self.leaf_of_slot[slot] as usize
    }

    /// Beams per cell and direction, `3 N^2`.
    #[inline]
    #[must_use]
    pub fn beams_per_cell_direction(&self) -> usize {
        3 * self.sexels * self.sexels
    }

    /// Index of the beam of direction `d` in `slot`, entry face normal to `axis`, sexel `s`.
    #[inline]
    #[must_use]
    pub fn index(&self, slot: usize, d: usize, axis: usize, s: usize) -> usize {
        ((d * self.leaf_of_slot.len() + slot) * 3 + axis) * self.sexels * self.sexels + s
    }

    /// The slot of the cell that holds beam `index` (the inverse of [`Self::index`] for the
    /// slot).
    #[inline]
    #[must_use]
    pub fn slot_of_beam(&self, index: usize) -> usize {
        (index / self.beams_per_cell_direction()) % self.leaf_of_slot.len()
    }

    /// The beams of direction `d` in `slot` (all three entry faces).
    #[inline]
    #[must_use]
    pub fn cell_direction(&self, slot: usize, d: usize) -> Range<usize> {
        let start = self.index(slot, d, 0, 0);
        start..start + self.beams_per_cell_direction()
    }

    /// The contiguous run of every beam of directions `dirs`.
    #[must_use]
    pub fn direction_run(&self, dirs: Range<usize>) -> Range<usize> {
        let per = self.leaf_of_slot.len() * self.beams_per_cell_direction();
        dirs.start * per..dirs.end * per
    }
}

/// Beam storage for the cells that hold light: every direction's, or one range's.
#[derive(Clone, Debug)]
pub struct LightField {
    layout: FieldLayout,
    /// The directions stored.
    owned: Range<usize>,
    pending: Vec<Vec3>,
    gathered: Vec<Vec3>,
}

impl LightField {
    /// Size in bytes of a field of `cells` cells, `directions` directions and N = `sexels`.
    #[must_use]
    pub fn estimate_bytes(cells: u64, directions: usize, sexels: usize) -> u64 {
        cells * directions as u64 * 3 * (sexels * sexels) as u64 * BYTES_PER_BEAM
    }

    /// Zeroed storage for `layout`.
    #[must_use]
    pub fn new(layout: FieldLayout) -> Self {
        let all = 0..layout.directions();
        Self::slice(layout, all)
    }

    /// Zeroed storage for the beams of directions `owned` of `layout` alone (clamped to the
    /// layout's directions).
    #[must_use]
    pub fn slice(layout: FieldLayout, owned: Range<usize>) -> Self {
        let d = layout.directions();
        let owned = owned.start.min(d)..owned.end.min(d).max(owned.start.min(d));
        let len = layout.direction_run(owned.clone()).len();
        LightField {
            layout,
            owned,
            pending: vec![Vec3::ZERO; len],
            gathered: vec![Vec3::ZERO; len],
        }
    }

    /// Full storage for `layout` holding `pending` and `gathered` (every direction's beams, in
    /// the layout's order); `None` if either has another length.
    #[must_use]
    pub fn from_beams(
        layout: FieldLayout,
        pending: Vec<Vec3>,
        gathered: Vec<Vec3>,
    ) -> Option<Self> {
        let len = layout.len();
        (pending.len() == len && gathered.len() == len).then(|| LightField {
            owned: 0..layout.directions(),
            layout,
            pending,
            gathered,
        })
    }

    /// This field's beams of directions `owned` alone (a run it stores: clamped to it), the
    /// rest dropped.
    #[must_use]
    pub fn into_slice(self, owned: Range<usize>) -> Self {
        let have = self.owned();
        let owned = owned.start.clamp(have.start, have.end)..owned.end.clamp(have.start, have.end);
        let owned = owned.start..owned.end.max(owned.start);
        let (from, run) = (self.offset(), self.layout.direction_run(owned.clone()));
        let keep = |mut v: Vec<Vec3>| {
            v.truncate(run.end - from);
            v.drain(..run.start - from);
            v.shrink_to_fit();
            v
        };
        LightField {
            pending: keep(self.pending),
            gathered: keep(self.gathered),
            layout: self.layout,
            owned,
        }
    }

    /// The directions whose beams are stored (all of the layout's unless a slice).
    #[inline]
    #[must_use]
    pub fn owned(&self) -> Range<usize> {
        self.owned.clone()
    }

    /// Field index of the first stored beam: `pending()[i]` is beam `offset() + i`.
    #[inline]
    #[must_use]
    pub fn offset(&self) -> usize {
        self.layout.direction_run(self.owned.clone()).start
    }

    /// The layout.
    #[inline]
    #[must_use]
    pub fn layout(&self) -> &FieldLayout {
        &self.layout
    }

    /// Bytes held by the beam arrays.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        self.pending.len() as u64 * BYTES_PER_BEAM
    }

    /// Power waiting to be balanced, per stored beam.
    #[inline]
    #[must_use]
    pub fn pending(&self) -> &[Vec3] {
        &self.pending
    }

    /// Power that ever arrived and was balanced, per stored beam.
    #[inline]
    #[must_use]
    pub fn gathered(&self) -> &[Vec3] {
        &self.gathered
    }

    /// The layout and both arrays, the arrays mutably, for the balancing kernels.
    #[inline]
    pub fn parts_mut(&mut self) -> (&FieldLayout, &mut [Vec3], &mut [Vec3]) {
        (&self.layout, &mut self.pending, &mut self.gathered)
    }

    /// Sum of all pending power, in f64 (for checks; the solver tracks it incrementally).
    #[must_use]
    pub fn pending_total(&self) -> glam::DVec3 {
        self.pending.iter().map(|p| p.as_dvec3()).sum()
    }

    /// Sum of pending power in one cell (in the stored directions).
    #[must_use]
    pub fn pending_in(&self, slot: usize) -> glam::DVec3 {
        let offset = self.offset();
        self.owned()
            .flat_map(|d| {
                let r = self.layout.cell_direction(slot, d);
                self.pending[r.start - offset..r.end - offset].iter()
            })
            .map(|p| p.as_dvec3())
            .sum()
    }
}

/// Sexel geometry on the faces of a leaf: sexel `s = i + N j` of the face normal to `axis` has
/// `i` along axis `(axis + 1) % 3` and `j` along `(axis + 2) % 3`.
pub mod sexel {
    use super::*;

    /// Area of one sexel of `leaf` with N = `n`.
    #[inline]
    #[must_use]
    pub fn area(leaf: &Leaf, n: usize) -> f32 {
        let s = leaf.side() / n as f32;
        s * s
    }

    /// The point of sexel `s` of `face` at fractional position (`fu`, `fv`) in [0, 1)^2 of the
    /// sexel (0.5, 0.5 is the centre).
    #[inline]
    #[must_use]
    pub fn point(leaf: &Leaf, face: Face, n: usize, s: usize, fu: f32, fv: f32) -> Vec3 {
        let (u, v) = ((face.axis + 1) % 3, (face.axis + 2) % 3);
        let (i, j) = (s % n, s / n);
        let b = &leaf.bounds;
        let step = leaf.side() / n as f32;
        let mut p = Vec3::ZERO;
        p[face.axis] = if face.max_side {
            b.max[face.axis]
        } else {
            b.min[face.axis]
        };
        p[u] = b.min[u] + (i as f32 + fu) * step;
        p[v] = b.min[v] + (j as f32 + fv) * step;
        p
    }

    /// The sexel of the face normal to `axis` that contains `p` (a point on that face).
    #[inline]
    #[must_use]
    pub fn containing(leaf: &Leaf, axis: usize, n: usize, p: Vec3) -> usize {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let b = &leaf.bounds;
        let scale = n as f32 / leaf.side();
        let i = (((p[u] - b.min[u]) * scale) as isize).clamp(0, n as isize - 1) as usize;
        let j = (((p[v] - b.min[v]) * scale) as isize).clamp(0, n as isize - 1) as usize;
        i + n * j
    }
}
