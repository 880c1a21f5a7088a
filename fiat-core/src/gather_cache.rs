//! The final gather's bounced irradiance kept at a lattice on every triangle and interpolated
//! between its points ([`crate::shade::Gather::Cached`], docs/design.md section 6): view
//! independent, so each point is gathered once per light and every view after the first reads
//! it back for the cost of a look-up.
//!
//! A triangle is cut into `k x k` congruent small ones, `k` its longest edge over the side of
//! a sexel of the deepest leaf (as [`crate::bake`] cuts it), and a point's irradiance is the
//! linear interpolation of the three lattice points of the small triangle it lies in. Each
//! lattice point is gathered the first time a shaded point needs it, on whichever thread
//! shades that point: its value depends only on where it is and on the light, never on the
//! view or the order, so an image is the same on any number of threads.
//!
//! A second set of the same lattices keeps the direct irradiance of the surfaces the gather
//! rays meet, so that a lattice point's 256 rays interpolate it at their hits instead of each
//! evaluating the emitters, except where the three points around a hit differ much (a
//! shadow's or a sunlit patch's edge: `Lattices::smooth_irradiance`).
//!
//! Owns the lattices and their filling; the gather itself is handed in by the caller
//! (`crate::shade`), so this module knows nothing of cameras, fields or rays.

use crate::balance::Transport;
use crate::geometry::Triangle;
use glam::{DVec3, Vec3};
use std::sync::OnceLock;

/// The most lattice points the lattices of one light may hold; above it the lattice is
/// coarsened (each is a 16-byte cell: 64 MiB in all).
pub const MAX_CACHE_POINTS: usize = 1 << 22;

/// The lattices of one light, shared by the views of that light. One set: its points gather
/// along the rays the first view asked for ([`crate::ShadeOptions::cache_rays`]); a view of the
/// same light that asks for another count gathers its pixels itself, as
/// [`crate::shade::Gather::Final`] does, so the memory is that of one set (what
/// [`bytes_bound`] counts, with the second set below). Reading it takes no lock.
///
/// A second set of the same lattices holds the direct irradiance of the surfaces the gather
/// rays meet (`GatherCache::direct_lattices`): a lattice point's rays read the light their
/// diffuse hits reflect from it, interpolated, instead of evaluating the emitters once a ray.
#[derive(Debug, Default)]
pub struct GatherCache {
    set: OnceLock<Lattices>,
    direct: OnceLock<Lattices>,
}

impl GatherCache {
    /// The lattices, made (empty) on first use with `rays` rays a point; `None` if they were
    /// made with another count.
    pub(crate) fn lattices(&self, tr: &Transport<'_>, rays: u32) -> Option<&Lattices> {
        let set = self.set.get_or_init(|| Lattices::new(tr, rays));
        (set.rays == rays).then_some(set)
    }

    /// The lattices of direct irradiance (light straight from the emitters and directional
    /// lights, through shadow rays), made (empty) on first use; their `rays` are unused (0).
    pub(crate) fn direct_lattices(&self, tr: &Transport<'_>) -> &Lattices {
        self.direct.get_or_init(|| Lattices::new(tr, 0))
    }

    /// Lattice points gathered so far, and the bytes the lattices hold.
    #[must_use]
    pub fn filled(&self) -> (usize, usize) {
        self.set.get().map_or((0, 0), Lattices::filled)
    }

    /// Points of the direct-light lattices evaluated so far, and the bytes they hold.
    #[must_use]
    pub fn direct_filled(&self) -> (usize, usize) {
        self.direct.get().map_or((0, 0), Lattices::filled)
    }
}

/// No value: a lattice point whose triangle no leaf at that point lists.
const NONE: [f32; 3] = [f32::NAN; 3];

/// One side of a triangle's lattice: the triangle's basis (`None` if it is degenerate) and
/// its points, each gathered on first use.
#[derive(Debug)]
struct Side {
    basis: Option<Basis>,
    points: Box<[OnceLock<[f32; 3]>]>,
}

/// Every triangle's lattice, for one count of gather rays.
#[derive(Debug)]
pub(crate) struct Lattices {
    rays: u32,
    /// Per triangle, the cuts `k` of each edge.
    cuts: Vec<u32>,
    /// Per triangle and side (`2 t + back`), its `(k + 1)(k + 2) / 2` points, row by row,
    /// allocated on first use and each gathered on first use.
    sides: Vec<OnceLock<Side>>,
}

/// The longest edge of `t`.
fn longest(t: &Triangle) -> f32 {
    (t.v[1] - t.v[0])
        .length()
        .max((t.v[2] - t.v[1]).length())
        .max((t.v[0] - t.v[2]).length())
}

/// Points of a lattice of `k` cuts a side.
fn points(k: usize) -> usize {
    (k + 1) * (k + 2) / 2
}

/// The cuts of the edges of `t` for lattice points `spacing` apart.
fn cuts_of(t: &Triangle, spacing: f32) -> u32 {
    ((longest(t) / spacing).ceil() as u32).clamp(1, 4096)
}

/// The cuts of each of `triangles` for lattice points `spacing` apart, the spacing grown until
/// both sides of every triangle fit [`MAX_CACHE_POINTS`] (or every triangle is one cut).
fn lattice_cuts<'t>(
    triangles: impl Iterator<Item = &'t Triangle> + Clone,
    mut spacing: f32,
) -> Vec<u32> {
    let cuts =
        |spacing: f32| -> Vec<u32> { triangles.clone().map(|t| cuts_of(t, spacing)).collect() };
    let mut k = cuts(spacing);
    while 2 * k.iter().map(|&k| points(k as usize)).sum::<usize>() > MAX_CACHE_POINTS
        && k.iter().any(|&k| k > 1)
    {
        spacing *= 1.25;
        k = cuts(spacing);
    }
    k
}

/// The most bytes the lattices of one light can take for `scene` solved to `max_depth` with
/// `sexels` a side, before the octree is built (for [`crate::limits::MemoryPlan`]): the
/// spacing of a leaf at `max_depth` of a root cube the scene's extent wide, which no octree's
/// deepest leaf is finer than, and both sides of every triangle, for both sets (the gathered
/// irradiance and the direct irradiance at the gather rays' hits).
#[must_use]
pub fn bytes_bound(scene: &crate::Scene, max_depth: u32, sexels: usize) -> u64 {
    let triangles: Vec<Triangle> = scene.triangles.iter().map(|t| t.triangle).collect();
    let extent = crate::geometry::Aabb::around(triangles.iter().flat_map(|t| t.v))
        .size()
        .max_element()
        .max(1e-3);
    let depth = max_depth.min(crate::octree::MAX_SUPPORTED_DEPTH);
    let spacing = extent / (1u64 << depth) as f32 / sexels.max(1) as f32;
    // Finer cuts than any octree's, or what the coarsening leaves: at most MAX_CACHE_POINTS,
    // or one cut a triangle where even that is more.
    let finest: u64 = triangles
        .iter()
        .map(|t| 2 * points(cuts_of(t, spacing) as usize) as u64)
        .sum();
    let coarsest = 2 * points(1) as u64 * triangles.len() as u64;
    let most = finest.min((MAX_CACHE_POINTS as u64).max(coarsest));
    let cell = std::mem::size_of::<OnceLock<[f32; 3]>>() as u64;
    let side = std::mem::size_of::<OnceLock<Side>>() as u64;
    2 * (most * cell + 2 * side * triangles.len() as u64)
}

impl Lattices {
    /// Empty lattices over `tr`'s triangles, gathering `rays` rays a point.
    fn new(tr: &Transport<'_>, rays: u32) -> Self {
        let deepest = tr
            .octree
            .leaves()
            .iter()
            .map(|l| l.side())
            .fold(f32::INFINITY, f32::min);
        let spacing = deepest / tr.layout.sexels() as f32;
        let k = lattice_cuts(tr.facets.iter().map(|f| &f.triangle), spacing);
        Lattices {
            rays,
            sides: (0..2 * k.len()).map(|_| OnceLock::new()).collect(),
            cuts: k,
        }
    }

    /// Rays each lattice point gathers along.
    pub(crate) fn rays(&self) -> u32 {
        self.rays
    }

    /// Points gathered, and bytes held.
    fn filled(&self) -> (usize, usize) {
        let cell = std::mem::size_of::<OnceLock<[f32; 3]>>();
        self.sides
            .iter()
            .filter_map(OnceLock::get)
            .fold((0, 0), |(n, b), side| {
                let got = side.points.iter().filter(|p| p.get().is_some()).count();
                (n + got, b + side.points.len() * cell)
            })
    }

    /// Side `back` of triangle `tri`'s lattice (geometry `t`), allocated on first use.
    fn side(&self, t: &Triangle, tri: u32, back: bool) -> &Side {
        let k = self.cuts[tri as usize];
        self.sides[2 * tri as usize + usize::from(back)].get_or_init(|| Side {
            basis: Basis::of(t, k),
            points: (0..points(k as usize)).map(|_| OnceLock::new()).collect(),
        })
    }

    /// The three lattice points (index, weight) whose linear interpolation gives the value at
    /// `p` on the triangle of `basis` ([`Basis::of`]): the corners of the small triangle it
    /// lies in (projected onto the triangle's plane, clamped into it).
    fn corners(basis: &Basis, p: Vec3) -> [(usize, f32); 3] {
        let xy = basis.coordinates(p);
        basis.weights(basis.cell(xy), xy)
    }

    /// The value of lattice point `index` of side `back` of `tri` (geometry `t`), gathered
    /// with `gather(point)` if not yet known (`None` where it cannot); NaN where it has none.
    fn value(
        &self,
        t: &Triangle,
        tri: u32,
        back: bool,
        index: usize,
        gather: impl FnOnce(Vec3) -> Option<DVec3>,
    ) -> [f32; 3] {
        self.value_in(self.side(t, tri, back), t, tri, index, gather)
    }

    /// [`Self::value`] on `side`, side `back` of `tri`.
    fn value_in(
        &self,
        side: &Side,
        t: &Triangle,
        tri: u32,
        index: usize,
        gather: impl FnOnce(Vec3) -> Option<DVec3>,
    ) -> [f32; 3] {
        *side.points[index].get_or_init(|| {
            let k = self.cuts[tri as usize] as usize;
            // The lattice point (i, j) of `index`, row by row.
            let mut j = 0;
            while j < k && row(k, j + 1) <= index {
                j += 1;
            }
            let i = index - row(k, j);
            let [a, b, c] = t.v;
            let q = a + (b - a) * (i as f32 / k as f32) + (c - a) * (j as f32 / k as f32);
            // A thousandth of the way to the centroid: a point of an edge inside the
            // triangle, as the bake reads its corners.
            let centroid = (a + b + c) / 3.0;
            let q = q + 1e-3 * (centroid - q);
            gather(q).map_or(NONE, |e| e.as_vec3().to_array())
        })
    }

    /// The lattice points of side `back` of `tri` (geometry `t`) that the value at `p` is
    /// interpolated from and that have not been gathered yet: `f(index)` for each.
    pub(crate) fn each_missing(
        &self,
        t: &Triangle,
        tri: u32,
        back: bool,
        p: Vec3,
        mut f: impl FnMut(usize),
    ) {
        let side = self.side(t, tri, back);
        let Some(basis) = side.basis else {
            return;
        };
        for (index, _) in Self::corners(&basis, p) {
            if side.points[index].get().is_none() {
                f(index);
            }
        }
    }

    /// Gathers lattice point `index` of side `back` of `tri` (geometry `t`) with
    /// `gather(point)` if it is not yet known: what [`Self::mean_irradiance`] would, ahead.
    /// A triangle or index these lattices do not have is passed over.
    pub(crate) fn fill(
        &self,
        t: &Triangle,
        tri: u32,
        back: bool,
        index: usize,
        gather: impl FnOnce(Vec3) -> Option<DVec3>,
    ) {
        let known = self
            .cuts
            .get(tri as usize)
            .is_some_and(|&k| index < points(k as usize));
        if known {
            self.value(t, tri, back, index, gather);
        }
    }

    /// The interpolated value at `p` on side `back` of `tri` (geometry `t`), as
    /// [`Self::mean_irradiance`] reads one point, but `None` also where the three lattice
    /// points it is read from differ by more than `spread` of the largest (their sums over
    /// the channels): an edge of a shadow or of a sunlit patch crosses that small triangle,
    /// and the linear interpolation of a step would move light across the edge.
    pub(crate) fn smooth_irradiance(
        &self,
        t: &Triangle,
        tri: u32,
        back: bool,
        p: Vec3,
        spread: f64,
        gather: impl Fn(Vec3) -> Option<DVec3>,
    ) -> Option<DVec3> {
        let side = self.side(t, tri, back);
        let basis = side.basis?;
        let (mut sum, mut least, mut most) = (DVec3::ZERO, f64::INFINITY, 0.0f64);
        for (index, w) in Self::corners(&basis, p) {
            let value = self.value_in(side, t, tri, index, &gather);
            if value[0].is_nan() {
                return None;
            }
            let value = Vec3::from_array(value).as_dvec3();
            least = least.min(value.element_sum());
            most = most.max(value.element_sum());
            sum += value * f64::from(w);
        }
        (most - least <= spread * most).then_some(sum)
    }

    /// The mean of the interpolated irradiance at the points `ps` (at most
    /// [`MAX_MEAN_POINTS`]: a pixel's eye rays) on side `back` of triangle `tri` (geometry
    /// `t`), each lattice point they need read once, and gathered with `gather(point)` if not
    /// yet known (`None` where it cannot). `None` if a point the interpolation needs has no
    /// value.
    pub(crate) fn mean_irradiance(
        &self,
        t: &Triangle,
        tri: u32,
        back: bool,
        ps: &[Vec3],
        gather: impl Fn(Vec3) -> Option<DVec3>,
    ) -> Option<DVec3> {
        if ps.len() > MAX_MEAN_POINTS {
            return None;
        }
        let side = self.side(t, tri, back);
        let basis = side.basis?;
        let mut xy = [(0.0f32, 0.0f32); MAX_MEAN_POINTS];
        for (slot, &p) in xy.iter_mut().zip(ps) {
            *slot = basis.coordinates(p);
        }
        let xy = &xy[..ps.len()];
        // Where every point lies in one small triangle (a pixel is mostly smaller than one),
        // the interpolation is linear over them: its mean is its value at their mean.
        let first = basis.cell(*xy.first()?);
        if xy.iter().all(|&c| basis.cell(c) == first) {
            let n = xy.len() as f32;
            let (sx, sy) = xy.iter().fold((0.0, 0.0), |(a, b), c| (a + c.0, b + c.1));
            let mut sum = DVec3::ZERO;
            for (index, w) in basis.weights(first, (sx / n, sy / n)) {
                let value = self.value_in(side, t, tri, index, &gather);
                if value[0].is_nan() {
                    return None;
                }
                sum += Vec3::from_array(value).as_dvec3() * f64::from(w);
            }
            return Some(sum);
        }
        // The weight of each lattice point the points need, summed over them.
        let mut weights = [(usize::MAX, 0.0f64); 3 * MAX_MEAN_POINTS];
        let mut used = 0;
        for &c in xy {
            for (index, w) in basis.weights(basis.cell(c), c) {
                let w = f64::from(w);
                match weights[..used].iter_mut().find(|(at, _)| *at == index) {
                    Some(slot) => slot.1 += w,
                    None => {
                        weights[used] = (index, w);
                        used += 1;
                    }
                }
            }
        }
        let mut sum = DVec3::ZERO;
        for &(index, w) in &weights[..used] {
            let value = self.value_in(side, t, tri, index, &gather);
            if value[0].is_nan() {
                return None;
            }
            sum += Vec3::from_array(value).as_dvec3() * w;
        }
        Some(sum / ps.len() as f64)
    }
}

/// A triangle's corner `a` and the gradients of its lattice coordinates: `(p - a) . gu` and
/// `(p - a) . gv` are `k` times the barycentric coordinates of `p` for corners b and c (the
/// plane's projection). Made once a lattice side, when its points are allocated.
#[derive(Clone, Copy, Debug)]
struct Basis {
    a: Vec3,
    gu: Vec3,
    gv: Vec3,
    /// The lattice's cuts a side, and as a float.
    k: usize,
    kf: f32,
}

/// The small triangle of a lattice a point lies in: `(i, j)` its lattice square's corner, and
/// whether it is the upright one or the inverted one beside it.
type Cell = (usize, usize, bool);

impl Basis {
    /// The lattice coordinates of `p` (`k` times its barycentric coordinates of b and c),
    /// clamped into the triangle: non-negative, so a cast is their floor (and a NaN goes to
    /// 0).
    fn coordinates(&self, p: Vec3) -> (f32, f32) {
        let d = p - self.a;
        let x = d.dot(self.gu).clamp(0.0, self.kf);
        let y = d.dot(self.gv).clamp(0.0, self.kf - x);
        (x, y)
    }

    /// The small triangle that the point of lattice coordinates `(x, y)` lies in.
    fn cell(&self, (x, y): (f32, f32)) -> Cell {
        let k = self.k;
        let j = (y as usize).min(k - 1);
        let i = (x as usize).min(k - 1 - j);
        let (fx, fy) = (x - i as f32, y - j as f32);
        (i, j, fx + fy <= 1.0 || i + j + 1 >= k)
    }

    /// The corners (index, weight) of `cell` whose linear interpolation gives the value at
    /// lattice coordinates `(x, y)`.
    fn weights(&self, (i, j, upright): Cell, (x, y): (f32, f32)) -> [(usize, f32); 3] {
        let (fx, fy) = (x - i as f32, y - j as f32);
        let corners = if upright {
            [(i, j, 1.0 - fx - fy), (i + 1, j, fx), (i, j + 1, fy)]
        } else {
            [
                (i + 1, j, 1.0 - fy),
                (i + 1, j + 1, fx + fy - 1.0),
                (i, j + 1, 1.0 - fx),
            ]
        };
        corners.map(|(i, j, w)| (row(self.k, j) + i, w.max(0.0)))
    }

    /// The basis of `t` cut `k` times a side; `None` for a degenerate triangle.
    fn of(t: &Triangle, k: u32) -> Option<Basis> {
        let [a, b, c] = t.v;
        let (e1, e2) = (b - a, c - a);
        let (d00, d01, d11) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let denominator = d00 * d11 - d01 * d01;
        let kf = k.max(1) as f32;
        (denominator > 0.0).then(|| {
            let s = kf / denominator;
            Basis {
                a,
                gu: (e1 * d11 - e2 * d01) * s,
                gv: (e2 * d00 - e1 * d01) * s,
                k: k.max(1) as usize,
                kf,
            }
        })
    }
}

/// The index of the first point of row `j` of a lattice of `k` cuts (rows of `k + 1`, `k`,
/// ... points).
fn row(k: usize, j: usize) -> usize {
    j * (k + 1) - j * j.saturating_sub(1) / 2
}

/// Most points [`Lattices::mean_irradiance`] averages: the eye rays of a pixel of up to 4 x 4
/// (larger pixels read theirs one by one).
pub(crate) const MAX_MEAN_POINTS: usize = 16;

#[cfg(test)]
mod tests {
    use super::{points, row, Lattices};
    use crate::geometry::Triangle;
    use glam::{DVec3, Vec3};
    use std::sync::OnceLock;

    /// The mean over a pixel's points of the interpolated value is the mean of each point's
    /// own interpolation, whether the points share one small triangle of the lattice (read at
    /// their mean) or straddle several (each lattice point weighed once): points scattered
    /// over a lattice of 7 cuts, in groups of 4 a few hundredths of a cell to two cells
    /// apart, with lattice values that are not linear in the point.
    #[test]
    fn a_pixels_mean_is_the_mean_of_its_points_readings() {
        let t = Triangle::new(
            Vec3::new(0.1, 0.0, 0.2),
            Vec3::new(1.3, 0.1, 0.0),
            Vec3::new(0.4, 0.2, 1.1),
        );
        let lattices = Lattices {
            rays: 0,
            cuts: vec![7],
            sides: (0..2).map(|_| OnceLock::new()).collect(),
        };
        let gather = |q: Vec3| {
            Some(DVec3::new(
                f64::from((3.0 * q.x).sin() + 2.0),
                f64::from(q.z * q.z + 0.5),
                f64::from(q.y + q.x * q.z + 1.0),
            ))
        };
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut unit = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let [a, b, c] = t.v;
        let (mut together, mut apart) = (0, 0);
        for spread in [0.003f32, 0.02, 0.1, 0.3] {
            for _ in 0..200 {
                let (u, v) = (unit(), unit());
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                let centre = a + (b - a) * u + (c - a) * v;
                let ps: Vec<Vec3> = (0..4)
                    .map(|_| {
                        let (du, dv) = (unit() - 0.5, unit() - 0.5);
                        centre + ((b - a) * du + (c - a) * dv) * spread
                    })
                    .collect();
                let mean = lattices.mean_irradiance(&t, 0, false, &ps, gather).unwrap();
                let each: DVec3 = ps
                    .iter()
                    .map(|&p| {
                        lattices
                            .mean_irradiance(&t, 0, false, &[p], gather)
                            .unwrap()
                    })
                    .sum::<DVec3>()
                    / 4.0;
                assert!(
                    (mean - each).abs().max_element() < 1e-5 * each.max_element(),
                    "{ps:?}: {mean} vs {each}"
                );
                let basis = super::Basis::of(&t, 7).unwrap();
                let cells: Vec<_> = ps
                    .iter()
                    .map(|&p| basis.cell(basis.coordinates(p)))
                    .collect();
                if cells.iter().all(|&c| c == cells[0]) {
                    together += 1;
                } else {
                    apart += 1;
                }
            }
        }
        assert!(
            together > 100 && apart > 100,
            "{together} together, {apart} apart"
        );
    }

    #[test]
    fn rows_of_the_lattice_index_every_point_once() {
        for k in 1..20usize {
            let mut seen = vec![0; points(k)];
            for j in 0..=k {
                for i in 0..=k - j {
                    seen[row(k, j) + i] += 1;
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{k}: {seen:?}");
        }
    }
}
