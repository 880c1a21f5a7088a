//! Surface light: the power that the balanced beams deposited on each triangle of each leaf, on
//! a grid of texels, and the irradiance shading reads from it (docs/design.md section 6).
//!
//! Why: the paper's `FindHitSexel` + `ShineBeam` read a beam as a uniform flux over its whole
//! sexel. Where a triangle cuts a side face of its cell (every wall a little inside the root
//! cube, every object crossing a cell), light passes through only part of the sexel, and the
//! uniform reading spreads the power over area that is not lit: at depth 3 the closed furnace
//! read 3.3% dark, and the loss grew with the gap between wall and root face. This module reads
//! instead exactly what the balancer deposited: by linearity the accumulated power of every
//! beam, traced again along the balancer's own sub-rays ([`Transport::beam_rays`]), meets the
//! same triangle at the same point, so the irradiance integrated over a triangle equals the
//! power the budget booked on it. Each arrival is spread over its beam's footprint on the
//! triangle's plane (the sub-ray's square, projected along the beam), by area over the texels.
//! Where other triangles of the leaf divide a plane's part (a wall standing on a floor), each
//! piece has its own texels, so that an arrival's footprint stays on its side of the wall.
//!
//! Owns the replay and the texel grids. Reads the light field and never writes it; knows
//! nothing of cameras. Intra-cell light (already a uniform density per triangle and leaf) is not
//! here: shading adds it as before.

use crate::balance::{BeamAt, Transport};
use crate::cuts::{part_area, piece_of, same_plane as same_cut, MAX_CUTS};
use crate::intra::IntraKey;
use crate::wire::{Reader, WireError, Writer};
use glam::{DVec3, Vec3};
use rustc_hash::FxHashMap as HashMap;

/// The texel grid of one side of one plane within one leaf (the coplanar triangles of the leaf
/// together, so that a quad's diagonal is no edge): `res x res` texels over the bounding
/// rectangle of their part in the leaf, in the two axes across the plane's dominant normal
/// axis. An axis-aligned wall is covered whole by every texel.
#[derive(Clone, Debug)]
struct Patch {
    /// The dominant axis of the plane's normal; texels span the other two.
    axis: usize,
    /// Lower corner of the grid in the two axes, and the texel sides.
    origin: [f32; 2],
    step: [f32; 2],
    res: usize,
    /// Area of the triangle (m^2) inside the leaf and each texel's prism.
    area: Vec<f32>,
    /// Power deposited per texel.
    power: Vec<DVec3>,
}

impl Patch {
    fn uv(&self, p: Vec3) -> (f32, f32) {
        let (u, v) = ((self.axis + 1) % 3, (self.axis + 2) % 3);
        (
            (p[u] - self.origin[0]) / self.step[0],
            (p[v] - self.origin[1]) / self.step[1],
        )
    }

    /// The texel with area nearest to grid position (x, y) (texel units).
    fn nearest(&self, x: f32, y: f32) -> Option<usize> {
        let n = self.res;
        let clamp = |c: f32| (c.max(0.0) as usize).min(n - 1);
        let k = clamp(x) + n * clamp(y);
        if self.area[k] > 0.0 {
            return Some(k);
        }
        (0..n * n).filter(|&k| self.area[k] > 0.0).min_by(|&a, &b| {
            let d = |k: usize| {
                let (cx, cy) = ((k % n) as f32 + 0.5 - x, (k / n) as f32 + 0.5 - y);
                cx * cx + cy * cy
            };
            d(a).total_cmp(&d(b))
        })
    }

    /// Spreads `power` over the texels that the rectangle `[x0, x1] x [y0, y1]` (texel units)
    /// covers, weighted by overlap times the triangle's share of each texel, so all of it stays
    /// on the triangle; falls back to the texel nearest the centre.
    fn deposit(&mut self, rect: [f32; 4], centre: (f32, f32), power: DVec3) {
        let n = self.res;
        let [x0, x1, y0, y1] = rect;
        let full = (self.step[0] * self.step[1]) as f64;
        let range = |lo: f32, hi: f32| {
            let a = (lo.floor().max(0.0) as usize).min(n);
            let b = (hi.ceil().max(0.0) as usize).min(n);
            a..b
        };
        let weight = |i: usize, j: usize, area: &[f32]| {
            let ou = (x1.min(i as f32 + 1.0) - x0.max(i as f32)).max(0.0) as f64;
            let ov = (y1.min(j as f32 + 1.0) - y0.max(j as f32)).max(0.0) as f64;
            ou * ov * area[i + n * j] as f64 / full
        };
        let mut total = 0.0;
        for j in range(y0, y1) {
            for i in range(x0, x1) {
                total += weight(i, j, &self.area);
            }
        }
        if total > 0.0 {
            for j in range(y0, y1) {
                for i in range(x0, x1) {
                    let w = weight(i, j, &self.area);
                    if w > 0.0 {
                        self.power[i + n * j] += power * (w / total);
                    }
                }
            }
        } else if let Some(k) = self.nearest(centre.0, centre.1) {
            self.power[k] += power;
        }
    }

    /// Irradiance at `p`: the texel densities interpolated bilinearly between texel centres,
    /// over the texels the triangle covers.
    fn irradiance(&self, p: Vec3) -> DVec3 {
        let n = self.res;
        let (x, y) = self.uv(p);
        let (cx, cy) = (x - 0.5, y - 0.5);
        let (i0, j0) = (cx.floor(), cy.floor());
        let (fx, fy) = ((cx - i0) as f64, (cy - j0) as f64);
        let mut sum = DVec3::ZERO;
        let mut wsum = 0.0;
        for (di, dj, w) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            let (i, j) = (i0 as isize + di, j0 as isize + dj);
            if i < 0 || j < 0 || i >= n as isize || j >= n as isize {
                continue;
            }
            let k = i as usize + n * j as usize;
            if self.area[k] > 0.0 && w > 0.0 {
                sum += self.power[k] / self.area[k] as f64 * w;
                wsum += w;
            }
        }
        if wsum > 0.0 {
            return sum / wsum;
        }
        self.nearest(x, y)
            .map_or(DVec3::ZERO, |k| self.power[k] / self.area[k] as f64)
    }
}

/// The key of a texel grid: leaf, plane (its first triangle), side (`back`), and piece: where
/// other triangles of the leaf divide the plane's part (a wall standing on a floor), which
/// side of them ([`crate::kernel::IntraKey::piece`]; `WHOLE` where none does).
type GridKey = (u32, u32, bool, u8);

/// The replayed surface light of every leaf: per (leaf, plane, side, piece), a texel grid of
/// power.
#[derive(Clone, Debug, Default)]
pub struct SurfaceLight {
    /// The plane of each (leaf, triangle): the first triangle of the leaf in that plane.
    plane: HashMap<(u32, u32), u32>,
    /// The triangles of each (leaf, plane), in the leaf's order.
    members: HashMap<(u32, u32), Vec<u32>>,
    /// The planes that divide each (leaf, plane)'s part where some do: its triangles' cuts
    /// ([`crate::cuts`]), each once, at most [`MAX_CUTS`]. A beam's footprint on a floor
    /// beside a dividing wall is spread over the texels of its own side alone (spread over
    /// both, a room's light read through the wall).
    dividers: HashMap<(u32, u32), Vec<(Vec3, f32)>>,
    patches: HashMap<GridKey, Patch>,
}

/// Whether two unit normals and plane offsets describe the same plane with the same
/// orientation (so the same sides), to `tol` metres.
fn same_plane(n1: Vec3, o1: f32, n2: Vec3, o2: f32, tol: f32) -> bool {
    n1.dot(n2) > 1.0 - 1e-6 && (o1 - o2).abs() <= tol
}

impl SurfaceLight {
    /// Replays every beam of `beams` (accumulated power per beam, the field's layout) in every
    /// leaf: `res x res` texels per triangle side and leaf.
    #[must_use]
    pub fn build(tr: &Transport<'_>, beams: impl Fn(usize) -> Vec3, res: usize) -> Self {
        Self::build_directions(tr, beams, res, 0..tr.dirs.len())
    }

    /// [`SurfaceLight::build`] from the beams of directions `dirs` alone: one process's part
    /// of a distributed field (issue 19). The parts of disjoint ranges, added
    /// ([`SurfaceLight::add_message`]), are the whole field's surface light (replay is linear).
    #[must_use]
    pub fn build_directions(
        tr: &Transport<'_>,
        beams: impl Fn(usize) -> Vec3,
        res: usize,
        dirs: std::ops::Range<usize>,
    ) -> Self {
        let mut out = SurfaceLight::default();
        let res = res.max(1);
        for leaf in 0..tr.octree.leaves().len() {
            let Some(slot) = tr.layout.slot(leaf) else {
                continue;
            };
            if tr.octree.leaf(leaf).is_empty() {
                continue;
            }
            out.group_planes(tr, leaf);
            let nn = tr.layout.sexels() * tr.layout.sexels();
            let k = tr.config.beam_rays.max(1);
            for d in dirs.clone() {
                for (b, index) in tr.layout.cell_direction(slot, d).enumerate() {
                    let p = beams(index);
                    if p == Vec3::ZERO {
                        continue;
                    }
                    let share = p.as_dvec3() / (k * k) as f64;
                    let beam = BeamAt {
                        dir: d,
                        axis: b / nn,
                        sexel: b % nn,
                    };
                    tr.beam_hits(leaf, beam, |ray, width, t, tri| {
                        out.arrive(
                            tr,
                            leaf,
                            tri,
                            ray.at(t),
                            ray.dir,
                            beam.axis,
                            width,
                            share,
                            res,
                        );
                    });
                }
            }
        }
        out
    }

    /// Groups the triangles of `leaf` by plane.
    fn group_planes(&mut self, tr: &Transport<'_>, leaf: usize) {
        let tol = 1e-5 * tr.octree.leaf(leaf).side();
        let tris = tr.octree.leaf_triangles(leaf);
        for (k, &t) in tris.iter().enumerate() {
            let f = &tr.facets[t as usize];
            let first = tris[..k]
                .iter()
                .copied()
                .find(|&o| {
                    let g = &tr.facets[o as usize];
                    same_plane(f.normal, f.plane_offset, g.normal, g.plane_offset, tol)
                })
                .map_or(t, |o| self.plane[&(leaf as u32, o)]);
            self.plane.insert((leaf as u32, t), first);
            self.members
                .entry((leaf as u32, first))
                .or_default()
                .push(t);
        }
        let cuts = tr.octree.cuts();
        for &t in tris {
            let first = self.plane[&(leaf as u32, t)];
            for &q in cuts.planes_of(leaf, t) {
                let kept = self.dividers.entry((leaf as u32, first)).or_default();
                if kept.len() < MAX_CUTS && !kept.iter().any(|&k| same_cut(k, q, tol)) {
                    kept.push(q);
                }
            }
        }
    }

    /// The planes that divide the part of `plane` (its first triangle) in `leaf`.
    fn dividers(&self, leaf: u32, plane: u32) -> &[(Vec3, f32)] {
        self.dividers.get(&(leaf, plane)).map_or(&[], Vec::as_slice)
    }

    /// The triangles of `leaf` in the plane of `plane` (its first triangle).
    fn members(&self, leaf: usize, plane: u32) -> &[u32] {
        self.members
            .get(&(leaf as u32, plane))
            .map_or(&[], Vec::as_slice)
    }

    /// The texel grid of `piece` of `plane` in `leaf`, without power.
    fn patch(&self, tr: &Transport<'_>, leaf: usize, plane: u32, piece: u8, res: usize) -> Patch {
        let l = tr.octree.leaf(leaf);
        let nrm = tr.facets[plane as usize].normal.abs();
        let axis = if nrm.x >= nrm.y && nrm.x >= nrm.z {
            0
        } else if nrm.y >= nrm.z {
            1
        } else {
            2
        };
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        // The bounding rectangle of the plane's triangles, within the leaf.
        let mut lo = [f32::INFINITY; 2];
        let mut hi = [f32::NEG_INFINITY; 2];
        for &t in self.members(leaf, plane) {
            for p in tr.facets[t as usize].triangle.v {
                for (k, a) in [u, v].into_iter().enumerate() {
                    lo[k] = lo[k].min(p[a].max(l.bounds.min[a]));
                    hi[k] = hi[k].max(p[a].min(l.bounds.max[a]));
                }
            }
        }
        let tiny = 1e-6 * l.side();
        let step = [0, 1].map(|k| ((hi[k] - lo[k]).max(tiny)) / res as f32);
        let mut area = vec![0.0f32; res * res];
        for j in 0..res {
            for i in 0..res {
                // The texel's prism within the leaf; the outer texels reach the leaf's faces.
                let mut b = l.bounds;
                for (a, k, c) in [(u, i, 0), (v, j, 1)] {
                    if k > 0 {
                        b.min[a] = lo[c] + k as f32 * step[c];
                    }
                    if k + 1 < res {
                        b.max[a] = lo[c] + (k + 1) as f32 * step[c];
                    }
                }
                let dividers = self.dividers(leaf as u32, plane);
                area[i + res * j] = self
                    .members(leaf, plane)
                    .iter()
                    .map(|&t| {
                        part_area(&tr.facets[t as usize].triangle, &b, dividers, piece) as f32
                    })
                    .sum();
            }
        }
        Patch {
            axis,
            origin: lo,
            step,
            res,
            power: vec![DVec3::ZERO; res * res],
            area,
        }
    }

    /// Books a sub-ray's `power`, travelling along `dir` through a square of side `width` on
    /// the face normal to `face_axis`, arriving at `point` on `tri`.
    #[allow(clippy::too_many_arguments)]
    fn arrive(
        &mut self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        point: Vec3,
        dir: Vec3,
        face_axis: usize,
        width: f32,
        power: DVec3,
        res: usize,
    ) {
        let plane = self.plane[&(leaf as u32, tri)];
        let normal = tr.facets[plane as usize].normal;
        let back = dir.dot(normal) > 0.0;
        let piece = piece_of(self.dividers(leaf as u32, plane), point);
        let key = (leaf as u32, plane, back, piece);
        if !self.patches.contains_key(&key) {
            let p = self.patch(tr, leaf, plane, piece, res);
            self.patches.insert(key, p);
        }
        let Some(patch) = self.patches.get_mut(&key) else {
            return;
        };
        // The square's edges, projected along `dir` onto the triangle's plane, then onto the
        // texel grid's axes: the footprint's bounding rectangle, in texel units.
        let (u, v) = ((patch.axis + 1) % 3, (patch.axis + 2) % 3);
        let nd = normal.dot(dir);
        let mut half = [0.0f32; 2];
        for a in [(face_axis + 1) % 3, (face_axis + 2) % 3] {
            let mut e = Vec3::ZERO;
            e[a] = width;
            let ep = e - dir * (normal.dot(e) / nd);
            half[0] += 0.5 * ep[u].abs();
            half[1] += 0.5 * ep[v].abs();
        }
        let (x, y) = patch.uv(point);
        let (hx, hy) = (half[0] / patch.step[0], half[1] / patch.step[1]);
        patch.deposit([x - hx, x + hx, y - hy, y + hy], (x, y), power);
    }

    /// Irradiance (W/m^2) at `point` on side `back` of `tri` in `leaf` from the beams that
    /// reached it (not the intra-cell light).
    #[must_use]
    pub fn irradiance(&self, leaf: u32, tri: u32, back: bool, point: Vec3) -> DVec3 {
        let Some(&plane) = self.plane.get(&(leaf, tri)) else {
            return DVec3::ZERO;
        };
        let piece = piece_of(self.dividers(leaf, plane), point);
        self.patches
            .get(&(leaf, plane, back, piece))
            .map_or(DVec3::ZERO, |p| p.irradiance(point))
    }

    /// The power held per grid, as (leaf, the plane's first triangle, side, piece, power).
    pub fn planes(&self) -> impl Iterator<Item = (u32, u32, bool, u8, DVec3)> + '_ {
        self.patches.iter().map(|(&(leaf, plane, back, piece), p)| {
            (leaf, plane, back, piece, p.power.iter().sum())
        })
    }

    /// Writes every texel grid's power (not the geometry, which every process derives alike):
    /// the count, then per grid its leaf, plane, side, texel count and powers, in key order.
    pub fn write(&self, w: &mut Writer) {
        let mut keys: Vec<_> = self.patches.keys().copied().collect();
        keys.sort_unstable();
        w.len(keys.len());
        for key in keys {
            let p = &self.patches[&key];
            w.u32(key.0);
            w.u32(key.1);
            w.u8(u8::from(key.2));
            w.u8(key.3);
            w.len(p.power.len());
            for &v in &p.power {
                w.dvec3(v);
            }
        }
    }

    /// Adds the powers of a message of [`SurfaceLight::write`] from a light replayed over the
    /// same leaves at texel resolution `res`, making the grids this light lacks. A grid of a
    /// leaf or plane this light does not know, or of another size, is a [`WireError`].
    pub fn add_message(
        &mut self,
        tr: &Transport<'_>,
        r: &mut Reader<'_>,
        res: usize,
    ) -> Result<(), WireError> {
        let res = res.max(1);
        let count = r.len("surface grids", 14)?;
        for _ in 0..count {
            let leaf = r.u32("surface grid leaf")?;
            let plane = r.u32("surface grid plane")?;
            let back = r.bool("surface grid side")?;
            let piece = r.u8("surface grid piece")?;
            if !self.members.contains_key(&(leaf, plane)) {
                return Err(WireError::Invalid {
                    what: "surface grid plane",
                    value: u64::from(plane),
                });
            }
            let pieces = 1usize << self.dividers(leaf, plane).len();
            if piece != IntraKey::WHOLE && usize::from(piece) >= pieces
                || piece == IntraKey::WHOLE && pieces > 1
            {
                return Err(WireError::Invalid {
                    what: "surface grid piece",
                    value: u64::from(piece),
                });
            }
            let texels = r.len("surface grid texels", 24)?;
            if texels != res * res {
                return Err(WireError::Invalid {
                    what: "surface grid texels",
                    value: texels as u64,
                });
            }
            let key = (leaf, plane, back, piece);
            if !self.patches.contains_key(&key) {
                let p = self.patch(tr, leaf as usize, plane, piece, res);
                self.patches.insert(key, p);
            }
            let Some(patch) = self.patches.get_mut(&key) else {
                continue;
            };
            for t in 0..texels {
                patch.power[t] += r.dvec3("surface grid power")?;
            }
        }
        Ok(())
    }

    /// Total power held (W), for conservation checks.
    #[must_use]
    pub fn power(&self) -> DVec3 {
        self.patches.values().flat_map(|p| p.power.iter()).sum()
    }
}
