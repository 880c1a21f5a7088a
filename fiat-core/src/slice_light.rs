//! `ShadingLight`: the light one process shades with after a distributed solve (issue 19),
//! without the whole field. Shading reads the field in two ways: as the surface light, a sum
//! over every beam that each slice makes over its own directions
//! ([`SliceSolver::surface_part`]) and the parts add up; and beam by beam, in the cells
//! [`beams_read`] names (glossy cells, or every cell under [`Gather::Beams`]), whose beams
//! every slice sends ([`HeldCells::pack`] of its run). With both, and the books every process
//! holds (intra-cell light, light sources), the view shades as the whole field's does.
//!
//! Owns the assembled parts and the view over them; must not exchange anything (the caller
//! gathers the parts) nor balance.

use crate::error::{FiatError, Result};
use crate::field::BYTES_PER_BEAM;
use crate::held::HeldCells;
use crate::intra::IntraLight;
use crate::shade::{beams_read, FieldView, Gather, LightView};
use crate::slice::SliceSolver;
use crate::surface::SurfaceLight;
use glam::Vec3;
use std::sync::Arc;

/// The packed beams of the held cells (the field's or its first flight's), with the
/// intra-cell light of their solve.
#[derive(Clone, Debug)]
struct Packed {
    pending: Vec<Vec3>,
    gathered: Vec<Vec3>,
    intra: IntraLight,
}

/// What a process shades with after a distributed solve: the whole surface light and the
/// beams of the cells shading reads one by one, of the field and of its first flight.
#[derive(Clone, Debug)]
pub struct ShadingLight {
    held: HeldCells,
    field: Packed,
    first: Option<Packed>,
    surface: Arc<SurfaceLight>,
}

impl ShadingLight {
    /// The cells whose beams shading under `mode` reads one by one, in `slice`'s layout
    /// ([`beams_read`]): what every slice sends ([`HeldCells::pack`] of its run).
    #[must_use]
    pub fn cells_for(slice: &SliceSolver, mode: Gather) -> HeldCells {
        let tr = slice.transport();
        HeldCells::new(tr.layout, &beams_read(&tr, mode))
    }

    /// The light of `held`'s cells and the whole surface light `surface` (every slice's part
    /// added): `field`, pending and gathered, every slice's packed runs in direction order,
    /// with the solve's intra-cell light ([`SliceSolver::intra_light`]); `first`, the same of
    /// the first flight. Arrays of another length than `held` holds are
    /// [`FiatError::InvalidOption`].
    pub fn new(
        held: HeldCells,
        field: (Vec<Vec3>, Vec<Vec3>, IntraLight),
        first: Option<(Vec<Vec3>, Vec<Vec3>, IntraLight)>,
        surface: SurfaceLight,
    ) -> Result<Self> {
        let len = held.len();
        let check = |(p, g, intra): (Vec<Vec3>, Vec<Vec3>, IntraLight), what: &'static str| {
            if p.len() == len && g.len() == len {
                Ok(Packed {
                    pending: p,
                    gathered: g,
                    intra,
                })
            } else {
                Err(FiatError::InvalidOption {
                    field: what,
                    value: format!("{} pending and {} gathered beams", p.len(), g.len()),
                    bound: format!("{len} beams each"),
                })
            }
        };
        Ok(ShadingLight {
            field: check(field, "assembled beams of the shaded cells")?,
            first: first
                .map(|f| check(f, "assembled first flight of the shaded cells"))
                .transpose()?,
            held,
            surface: Arc::new(surface),
        })
    }

    /// Bytes of the held beams (the field's and the first flight's).
    #[must_use]
    pub fn bytes(&self) -> u64 {
        let copies = 1 + u64::from(self.first.is_some());
        copies * self.held.len() as u64 * BYTES_PER_BEAM
    }

    /// The view to shade with: the kernels' data and light sources of `slice` (any slice of
    /// the solve this light was made of), this light's beams, intra-cell light and surface
    /// light.
    #[must_use]
    pub fn view<'a>(&'a self, slice: &'a SliceSolver) -> LightView<'a> {
        let solver = slice.solver();
        let packed = |p: &'a Packed| FieldView {
            pending: &p.pending,
            gathered: &p.gathered,
            intra: &p.intra,
            held: Some(&self.held),
        };
        let field = packed(&self.field);
        let first = self.first.as_ref().map(packed);
        LightView::with_direct(
            slice.transport(),
            field,
            first,
            solver.direct_light(),
            Some(self.surface.clone()),
        )
        .with_normals(solver.vertex_normals())
    }
}
