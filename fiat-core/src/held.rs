//! `HeldCells`: the beams of some cells alone, in every direction, packed (issue 19). What one
//! process of a distributed solve keeps of the whole field to shade: the cells whose beams
//! shading reads one by one ([`crate::shade::beams_read`]); every other read of the field is
//! a sum over beams that each process makes over its own directions.
//!
//! Owns the packing of those cells' beams and the index from a field index into it; holds no
//! light itself (the arrays are the caller's, read through [`crate::shade::FieldView`]).

use crate::field::FieldLayout;

/// Marks a slot that is not held.
const NOT_HELD: u32 = u32::MAX;

/// Which cells of a layout are held, and where each one's beams lie in the packed arrays:
/// direction by direction, the held cells in slot order, `3 N^2` beams each (the layout's own
/// order with the other cells left out).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HeldCells {
    /// Per slot of the layout, its place among the held cells or [`NOT_HELD`].
    place: Vec<u32>,
    /// The held slots, ascending.
    slots: Vec<usize>,
    /// Beams per cell and direction.
    per: usize,
    directions: usize,
}

impl HeldCells {
    /// The cells of `layout` in `slots` (any order; repeats and slots beyond the layout are
    /// ignored).
    #[must_use]
    pub fn new(layout: &FieldLayout, slots: &[usize]) -> Self {
        let cells = layout.cells();
        let mut held: Vec<usize> = slots.iter().copied().filter(|&s| s < cells).collect();
        held.sort_unstable();
        held.dedup();
        let mut place = vec![NOT_HELD; cells];
        for (i, &s) in held.iter().enumerate() {
            place[s] = i as u32;
        }
        HeldCells {
            place,
            slots: held,
            per: layout.beams_per_cell_direction(),
            directions: layout.directions(),
        }
    }

    /// The held slots, ascending.
    #[must_use]
    pub fn slots(&self) -> &[usize] {
        &self.slots
    }

    /// Beams held per direction (every held cell's `3 N^2`).
    #[must_use]
    pub fn per_direction(&self) -> usize {
        self.slots.len() * self.per
    }

    /// Beams held in all, every direction's.
    #[must_use]
    pub fn len(&self) -> usize {
        self.per_direction() * self.directions
    }

    /// Whether no beam is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Where field index `k` (the layout's) lies in the packed arrays; `None` if its cell is
    /// not held.
    #[inline]
    #[must_use]
    pub fn index(&self, k: usize) -> Option<usize> {
        let cells = self.place.len();
        let cell_dir = k / self.per;
        let (d, slot) = (cell_dir / cells, cell_dir % cells);
        let place = *self.place.get(slot)?;
        (place != NOT_HELD)
            .then(|| (d * self.slots.len() + place as usize) * self.per + k % self.per)
    }

    /// Copies the held cells' beams of directions `dirs` out of `beams`, a run of the field
    /// that starts at field index `offset` and holds those directions, in the packed order.
    #[must_use]
    pub fn pack(
        &self,
        layout: &FieldLayout,
        dirs: std::ops::Range<usize>,
        beams: &[glam::Vec3],
        offset: usize,
    ) -> Vec<glam::Vec3> {
        let mut out = Vec::with_capacity(dirs.len() * self.per_direction());
        for d in dirs {
            for &s in &self.slots {
                let r = layout.cell_direction(s, d);
                out.extend_from_slice(&beams[r.start - offset..r.end - offset]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::Octree;
    use glam::Vec3;

    #[test]
    fn packed_beams_are_found_where_the_index_says_and_other_cells_are_not_held() {
        let scene = crate::scenes::scene2a();
        let tris: Vec<_> = scene.triangles.iter().map(|t| t.triangle).collect();
        let octree = Octree::build(&tris, 1, 2, usize::MAX).expect("octree");
        let layout = FieldLayout::new(&octree, 12, 2, true);
        assert!(layout.cells() >= 3, "the test needs several cells");
        // Every beam holds its own field index as its value.
        let beams: Vec<Vec3> = (0..layout.len()).map(|k| Vec3::splat(k as f32)).collect();
        let held = HeldCells::new(&layout, &[2, 0, 2, layout.cells() + 5]);
        assert_eq!(held.slots(), &[0, 2]);
        let packed = held.pack(&layout, 0..layout.directions(), &beams, 0);
        assert_eq!(packed.len(), held.len());
        let mut found = 0;
        for (k, beam) in beams.iter().enumerate() {
            let slot = layout.slot_of_beam(k);
            match held.index(k) {
                Some(i) => {
                    assert!(slot == 0 || slot == 2, "beam {k} of slot {slot} held");
                    assert_eq!(packed[i], *beam, "beam {k}");
                    found += 1;
                }
                None => assert!(slot != 0 && slot != 2, "beam {k} of slot {slot} lost"),
            }
        }
        assert_eq!(found, held.len());
        // Packing a run of directions from a slice gives that run of the whole packing.
        let run = layout.direction_run(3..7);
        let part = held.pack(&layout, 3..7, &beams[run.clone()], run.start);
        let from = 3 * held.per_direction();
        assert_eq!(part, packed[from..from + part.len()]);
    }
}
