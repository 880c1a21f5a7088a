//! `PropagateLight` and `FindDestinationSexel` (paper Figure 3a): where power that leaves a
//! hit, or a beam that crosses a leaf, lands: the sexel of the next leaf that holds light, split
//! by area where a beam's footprint covers several, or nowhere (it escapes).
//!
//! Owns the walk from a point to the leaf boundary, the walk of a segment through the leaves it
//! crosses (shared with shading's shadow rays), and the footprint's split over sexels. Writes
//! only through an [`Outlet`]; never schedules cells.

use super::{Destination, Entry, Outlet, SegmentEnd, Transport};
use crate::directions::Face;
use crate::field::sexel;
use crate::geometry::Ray;
use crate::octree::Exit;
use glam::{DVec3, Vec3};

/// How far past a leaf face's edge, as a fraction of the leaf's side, light that no sexel of
/// the face can hold on its side of a triangle is moved into the leaf beyond
/// ([`Transport::beyond_edge`]): ten times [`super::SIDE_TOLERANCE`], clear of the rounding
/// that decides which leaf holds a point on a side.
const BEYOND_EDGE: f32 = 1e-4;

/// Rings of sexels around the one that holds it that light moved past a face's edge looks in
/// for one on its side ([`Transport::beyond_edge`]): it arrives at the leaf's edge, half a
/// sexel from the nearest centre, and a full search of every face it might try cost scene
/// 2a's solve 6% more instructions, its slivers almost all outside the room.
const BEYOND_REACH: usize = 1;

/// The pieces of the interval `[lo, hi]` below `a`, inside `[a, b]` and above `b` (the empty
/// ones left out).
#[inline]
fn parts(lo: f32, hi: f32, a: f32, b: f32) -> impl Iterator<Item = (f32, f32)> {
    [(lo, hi.min(a)), (lo.max(a), hi.min(b)), (lo.max(b), hi)]
        .into_iter()
        .filter(|(x, y)| y > x)
}

/// The interval `[lo, hi]` in sexel units, clipped to the face `[0, n]`, with the first and
/// last sexels it covers. A clip left empty (all of it beyond the face, or float rounding at a
/// corner) becomes the nearest edge sexel.
#[inline]
fn cover(lo: f32, hi: f32, n: usize) -> (f32, f32, usize, usize) {
    let nf = n as f32;
    let (mut a, mut b) = (lo.max(0.0), hi.min(nf));
    if b - a <= 1e-6 {
        let k = (0.5 * (lo + hi)).clamp(0.0, nf - 1.0).floor();
        (a, b) = (k, k + 1.0);
    }
    let first = (a.floor() as usize).min(n - 1);
    let last = ((b.ceil() as usize).max(first + 1) - 1).min(n - 1);
    (a, b, first, last)
}

/// Each covered sexel of a [`cover`] and its share of the interval: the pieces' lengths over
/// their sum, in f64, so the shares sum to 1 to f64 rounding (the f32 pieces need not add up
/// to the f32 length exactly).
#[inline]
fn overlaps((lo, hi, first, last): (f32, f32, usize, usize)) -> impl Iterator<Item = (usize, f64)> {
    let piece = move |k: usize| (hi.min(k as f32 + 1.0) - lo.max(k as f32)).max(0.0) as f64;
    let total: f64 = (first..=last).map(piece).sum();
    (first..=last).filter_map(move |k| {
        let p = piece(k);
        (p > 0.0).then(|| (k, p / total))
    })
}

impl Transport<'_> {
    /// `PropagateLight` (Figure 3a): power travelling along direction `d` on `ray` (origin in
    /// `leaf`) that meets nothing in `leaf` goes to its destination sexel, or escapes.
    #[inline]
    pub fn propagate_light(
        &self,
        leaf: usize,
        ray: &Ray,
        d: usize,
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        match self.destination_sexel(leaf, ray, d) {
            Destination::Beam { slot, index } => out.deposit(slot, index, power),
            Destination::Escaped => out.escape(power),
        }
    }

    /// `FindDestinationSexel` (Figure 3a): the beam of the leaf that `ray` enters when it leaves
    /// `leaf` (through empty leaves too, when misses are carried through them).
    #[must_use]
    pub fn destination_sexel(&self, leaf: usize, ray: &Ray, d: usize) -> Destination {
        match self.entry(leaf, ray) {
            None => Destination::Escaped,
            Some(e) => {
                let l = self.octree.leaf(e.leaf);
                let n = self.layout.sexels();
                let s = sexel::containing(l, e.axis, n, e.point);
                let face = Face::entered_by(ray.dir, e.axis);
                if self.crossings.uncut(e.leaf, face) {
                    return Destination::Beam {
                        slot: e.slot,
                        index: self.layout.index(e.slot, d, e.axis, s),
                    };
                }
                let home = sexel::containing(l, face.axis, n, e.point);
                let source = self.layout.slot(leaf);
                self.stored_beam(e.slot, face, d, e.point, (home % n, home / n), s, source)
            }
        }
    }

    /// The sexel of `leaf`'s `face` that light arriving at `from` (on that face) is stored in:
    /// `s` (the sexel holding `from`), unless a triangle of the leaf separates `from` from the
    /// centre of `s`, where the beam is launched again when the leaf is balanced. Then the
    /// nearest neighbour of `s` whose centre lies on `from`'s side: launched from the other
    /// side, the light would start inside the object the triangle bounds (a block on the
    /// floor of the Cornell box held 2.4% of all beam power inside it).
    #[inline]
    #[must_use]
    pub fn same_side_sexel(&self, leaf: usize, face: Face, from: Vec3, s: usize) -> usize {
        // Both points lie on the face: only a triangle that cuts its plane can separate them.
        if self.crossings.uncut(leaf, face) {
            return s;
        }
        let n = self.layout.sexels();
        let home = sexel::containing(self.octree.leaf(leaf), face.axis, n, from);
        self.same_side_sexel_from(leaf, face, from, (home % n, home / n), s)
            .unwrap_or(s)
    }

    /// [`Self::same_side_sexel`] with the sexel that holds `from` given, as (column, row);
    /// `None` where no sexel of the face has its centre on `from`'s side.
    #[inline]
    fn same_side_sexel_from(
        &self,
        leaf: usize,
        face: Face,
        from: Vec3,
        home: (usize, usize),
        s: usize,
    ) -> Option<usize> {
        self.same_side_within(leaf, face, from, home, s, self.layout.sexels())
    }

    /// [`Self::same_side_sexel_from`] looking at most `reach` rings of sexels around `s`.
    #[inline]
    fn same_side_within(
        &self,
        leaf: usize,
        face: Face,
        from: Vec3,
        home: (usize, usize),
        s: usize,
        reach: usize,
    ) -> Option<usize> {
        if self.crossings.uncut(leaf, face) {
            return Some(s);
        }
        let l = self.octree.leaf(leaf);
        let n = self.layout.sexels();
        let clear = |k: usize| {
            // No triangle meets the sexels between `from` and the centre of `k`: clear.
            if self
                .crossings
                .clear_between(leaf, face, home, (k % n, k / n))
            {
                return true;
            }
            // Otherwise, exactly: whether the segment between them meets a triangle's cut.
            let c = sexel::point(l, face, n, k, 0.5, 0.5);
            !self.crossings.separated(leaf, face, from, c)
        };
        if clear(s) {
            return Some(s);
        }
        // The nearest clear centre, ring by ring outwards: a block can cover every
        // neighbour of `s` on a small cell's face.
        let (i, j) = ((s % n) as isize, (s / n) as isize);
        let mut best: Option<(f32, usize)> = None;
        for r in 1..(n.min(reach + 1)) as isize {
            for dj in -r..=r {
                for di in -r..=r {
                    let (a, b) = (i + di, j + dj);
                    if di.abs().max(dj.abs()) != r
                        || a < 0
                        || b < 0
                        || a >= n as isize
                        || b >= n as isize
                    {
                        continue;
                    }
                    let k = (a + b * n as isize) as usize;
                    let d = (sexel::point(l, face, n, k, 0.5, 0.5) - from).length_squared();
                    if best.is_none_or(|(bd, _)| d < bd) && clear(k) {
                        best = Some((d, k));
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.map(|(_, k)| k)
    }

    /// The beam of direction `d` that light arriving at `from` on the `face` of the leaf of
    /// `slot`, in sexel `s`, is stored in: [`Self::same_side_sexel`]'s, or, where no sexel of
    /// the face has its centre on `from`'s side, the nearest on that side of a leaf beyond the
    /// face's edge ([`Self::beyond_edge`]); the escape where there is none: a sliver that
    /// leads nowhere lies outside the scene's walls, between them and the root cube's side
    /// (above the ceiling of a room lit by the sun through a skylight, the sliver's light,
    /// kept in sexel `s` beneath the ceiling, lit the closed room a third as bright as the
    /// open one). `source`: the slot of the leaf balanced, which light never enters again.
    #[allow(clippy::too_many_arguments)]
    fn stored_beam(
        &self,
        slot: usize,
        face: Face,
        d: usize,
        from: Vec3,
        home: (usize, usize),
        s: usize,
        source: Option<usize>,
    ) -> Destination {
        let leaf = self.layout.leaf_of(slot);
        let beam = |k: usize| Destination::Beam {
            slot,
            index: self.layout.index(slot, d, face.axis, k),
        };
        match self.same_side_sexel_from(leaf, face, from, home, s) {
            Some(k) => beam(k),
            None => self
                .beyond_edge(leaf, face, d, from, source)
                .unwrap_or(Destination::Escaped),
        }
    }

    /// Where light of direction `d` arriving at `from` on `leaf`'s `face` goes when no sexel
    /// of the face has its centre on `from`'s side of the leaf's triangles: a sliver between a
    /// triangle and the face's edge, narrower than half a sexel (a dividing wall 1.3 cm inside
    /// a cell of a room, its light stored on the wall's far side, let a tenth of the light
    /// through). The light moves, in the face's plane, past the nearest edge of the face that
    /// `from` reaches without crossing a triangle, into the leaf there whose face lies in the
    /// same plane and that is not `source` (an empty one it crosses to the next leaf that
    /// holds light): the beam of that leaf's face nearest on `from`'s side
    /// ([`Self::same_side_sexel`]), or the escape. `None` where no edge leads to one.
    fn beyond_edge(
        &self,
        leaf: usize,
        face: Face,
        d: usize,
        from: Vec3,
        source: Option<usize>,
    ) -> Option<Destination> {
        let l = self.octree.leaf(leaf);
        let axis = face.axis;
        let n = self.layout.sexels();
        let dir = self.dirs.get(d);
        let plane = if face.max_side {
            l.bounds.max[axis]
        } else {
            l.bounds.min[axis]
        };
        let past = BEYOND_EDGE * l.side();
        // The four edges: the point of each nearest `from`, outwards, and its distance.
        let mut edges = [(0.0f32, Vec3::ZERO, Vec3::ZERO); 4];
        for (k, edge) in edges.iter_mut().enumerate() {
            let a = (axis + 1 + k / 2) % 3;
            let (bound, out) = if k % 2 == 0 {
                (l.bounds.min[a], -1.0)
            } else {
                (l.bounds.max[a], 1.0)
            };
            let mut on = from;
            on[a] = bound;
            let mut outward = Vec3::ZERO;
            outward[a] = out;
            *edge = ((bound - from[a]).abs(), on, outward);
        }
        edges.sort_by(|x, y| x.0.total_cmp(&y.0));
        // The beam of `leaf`'s face that light arriving at `p` on it is stored in, if one has
        // its centre on `p`'s side.
        let stored = |leaf: usize, slot: usize, axis: usize, p: Vec3| {
            let k = sexel::containing(self.octree.leaf(leaf), axis, n, p);
            let face = Face::entered_by(dir, axis);
            self.same_side_within(leaf, face, p, (k % n, k / n), k, BEYOND_REACH)
                .map(|k| Destination::Beam {
                    slot,
                    index: self.layout.index(slot, d, axis, k),
                })
        };
        edges.into_iter().find_map(|(_, on, outward)| {
            if self.crossings.separated(leaf, face, from, on) {
                return None;
            }
            let beyond = on + outward * past;
            if !self.octree.root().contains(beyond) {
                return None;
            }
            // The leaf on the far side of the plane, the one the light enters.
            let mut travel = Vec3::ZERO;
            travel[axis] = dir[axis];
            let next = self.octree.locate(beyond, travel + outward);
            let nl = self.octree.leaf(next);
            let same_plane = if face.max_side {
                nl.bounds.max[axis] == plane
            } else {
                nl.bounds.min[axis] == plane
            };
            let slot = self.layout.slot(next);
            if next == leaf || (slot.is_some() && slot == source) {
                return None;
            }
            if let (true, Some(slot)) = (same_plane, slot) {
                return stored(next, slot, axis, beyond);
            }
            // Inside `next` (an empty leaf, or a larger one whose inside the plane crosses):
            // the light goes on along its way, if it meets none of the leaf's triangles, to
            // the next leaf that holds light.
            let on = Ray::new(beyond, dir);
            if slot.is_some() && self.beam_intersect(next, &on, 0.0, None).is_some() {
                return None;
            }
            match self.entry(next, &on) {
                None => Some(Destination::Escaped),
                Some(e) if Some(e.slot) != source => stored(e.leaf, e.slot, e.axis, e.point),
                Some(_) => None,
            }
        })
    }

    /// Where `ray`, leaving `leaf`, enters the next leaf that holds light (through empty
    /// leaves too, when misses are carried through them); `None` when it leaves the root cube.
    #[must_use]
    pub fn entry(&self, leaf: usize, ray: &Ray) -> Option<Entry> {
        let mut from = leaf;
        let mut ray = *ray;
        loop {
            match self.octree.exit(from, &ray) {
                Exit::Escaped => return None,
                Exit::Enter {
                    leaf: next,
                    point,
                    axis,
                } => match self.layout.slot(next) {
                    Some(slot) => {
                        return Some(Entry {
                            leaf: next,
                            slot,
                            axis,
                            point,
                        })
                    }
                    None => {
                        from = next;
                        ray = Ray::new(point, ray.dir);
                    }
                },
            }
        }
    }

    /// `PropagateLight` for a beam: a tube of square cross-section `width` on the face normal
    /// to `axis` it entered by, its central ray `ray`, that meets nothing in `leaf`. It arrives
    /// on the next leaf's face as its footprint (the same square moved, through a parallel
    /// face; stretched along `axis`, through a perpendicular one), and its power is split among
    /// the sexels the footprint covers, by area; a part beyond that leaf's face goes to the leaf
    /// beyond, when that leaf's face lies in the same plane (otherwise, or beyond the root cube,
    /// it stays on the face's edge). With `beam_footprints` off, the beam goes whole to the sexel of its central ray
    /// ([`Self::propagate_light`]).
    /// Snapping the square to one sexel aliases when beams cross several cells: on a lit plane
    /// two cells down, sexels alternately took two beams and none (a +-50% checkerboard).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn propagate_beam(
        &self,
        leaf: usize,
        ray: &Ray,
        d: usize,
        power: DVec3,
        axis: usize,
        width: f32,
        out: &mut impl Outlet,
    ) {
        if !self.config.beam_footprints {
            self.propagate_light(leaf, ray, d, power, out);
            return;
        }
        let Some(e) = self.entry(leaf, ray) else {
            out.escape(power);
            return;
        };
        // The leaf balanced, which its light never enters again.
        let source = self.layout.slot(leaf);
        let l = self.octree.leaf(e.leaf);
        let entered = e.axis;
        let (u, v) = ((entered + 1) % 3, (entered + 2) % 3);
        // The square's footprint on the face entered: the same square through a parallel face;
        // through a perpendicular one, stretched by |d_axis / d_entered| along `axis` (the
        // rectangle of the parallelogram's area, its shear by the third component left out).
        let stretch = |a: usize| {
            if a == axis && entered != axis {
                width * (ray.dir[axis] / ray.dir[entered]).abs()
            } else {
                width
            }
        };
        let (hu, hv) = (0.5 * stretch(u), 0.5 * stretch(v));
        let axis = entered;
        let (u0, u1) = (l.bounds.min[u], l.bounds.max[u]);
        let (v0, v1) = (l.bounds.min[v], l.bounds.max[v]);
        // Shares per axis in f64, normalised by the sum of the pieces: they sum to 1 to f64
        // rounding (the f32 footprint area would leak power at 1e-7 of each beam).
        let (pu, pv) = (e.point[u], e.point[v]);
        let length = |lo: f32, hi: f32, a: f32, b: f32| -> f64 {
            parts(lo, hi, a, b).map(|(x, y)| (y - x) as f64).sum()
        };
        let lu = length(pu - hu, pu + hu, u0, u1);
        let lv = length(pv - hv, pv + hv, v0, v1);
        for (ulo, uhi) in parts(pu - hu, pu + hu, u0, u1) {
            for (vlo, vhi) in parts(pv - hv, pv + hv, v0, v1) {
                let share = power * (((uhi - ulo) as f64 / lu) * ((vhi - vlo) as f64 / lv));
                let on_face = ulo >= u0 && uhi <= u1 && vlo >= v0 && vhi <= v1;
                let (mut slot, mut target) = (e.slot, l);
                // Where the part's light is known to be: the central ray's entry, or the part's
                // own centre once it is carried beyond this face.
                let mut from = e.point;
                if !on_face {
                    // The part lies in the same plane, beyond this leaf's face. It goes to the
                    // leaf beyond only if the light gets there unblocked and inside the root
                    // cube ([`Self::clear_path`] checks both): from half way along the central
                    // ray straight to the part's centre. (Its own centre line, from the ray's
                    // origin moved sideways, can start beyond a wall the ray runs beside; a
                    // path half way, sideways, then along that line let light through a wall
                    // on the cells' planes that lay where the two segments meet, inside both
                    // ends' tolerance: tests/leaks.rs.)
                    let mut q = e.point;
                    q[u] = 0.5 * (ulo + uhi);
                    q[v] = 0.5 * (vlo + vhi);
                    let half = ray.at(0.5 * (e.point - ray.origin).dot(ray.dir));
                    // Blocked or outside the root cube: it stays on this face's edge.
                    let next = self
                        .clear_path(half, q, (q - half).normalize_or_zero())
                        .then(|| self.octree.locate(q, ray.dir));
                    if let Some(next) = next {
                        let nl = self.octree.leaf(next);
                        let plane = e.point[axis];
                        // The leaf beyond the plane, on the side the light travels to.
                        let beyond = if ray.dir[axis] > 0.0 {
                            nl.bounds.min[axis] == plane
                        } else {
                            nl.bounds.max[axis] == plane
                        };
                        // Never back into the balanced leaf: the part's centre line is moved
                        // sideways, and a large leaf can reach past the plane beside the one
                        // entered. Light stored there would be leaving it, and the leaf's
                        // books (zeroed after its balance) would lose it.
                        match self.layout.slot(next) {
                            Some(ns) if beyond && next != leaf => {
                                (slot, target, from) = (ns, nl, q);
                            }
                            None if beyond => {
                                // An empty leaf: the part travels on through it.
                                let on = Ray::new(q, ray.dir);
                                match self.destination_sexel(next, &on, d) {
                                    Destination::Beam { slot: s, index } if Some(s) != source => {
                                        out.deposit(s, index, share);
                                        continue;
                                    }
                                    Destination::Escaped => {
                                        out.escape(share);
                                        continue;
                                    }
                                    Destination::Beam { .. } => {} // stays on this face's edge
                                }
                            }
                            _ => {} // stays on this face's edge
                        }
                    }
                }
                self.split_square(
                    slot,
                    target,
                    axis,
                    d,
                    (ulo, uhi),
                    (vlo, vhi),
                    (from, source),
                    share,
                    out,
                );
            }
        }
    }

    /// Whether the segment from `from` to `to` (along unit `dir`) stays inside the root cube
    /// and meets no triangle.
    fn clear_path(&self, from: Vec3, to: Vec3, dir: Vec3) -> bool {
        let root = self.octree.root();
        if !root.contains(from) || !root.contains(to) {
            return false;
        }
        let leaf = self.octree.locate(from, dir);
        self.walk_segment(leaf, from, dir, (to - from).dot(dir), None, None) == SegmentEnd::Clear
    }

    /// Walks the segment from `from` (in `leaf`) along unit `dir` for `length` metres (an
    /// infinite length: to the root cube's boundary) through the leaves it crosses: whether a
    /// triangle other than `exclude` meets it first, it leaves the root cube first, or it gets
    /// there. Hits within `1e-5` of a leaf's side of either end do not count, nor a hit on
    /// `target`, the triangle the segment ends on (the length summed over the leaves crossed
    /// may fall short of the end by more than the tolerance). Shading's shadow rays use it
    /// too ([`crate::direct`]).
    #[must_use]
    pub fn walk_segment(
        &self,
        leaf: usize,
        from: Vec3,
        dir: Vec3,
        length: f32,
        exclude: Option<u32>,
        target: Option<u32>,
    ) -> SegmentEnd {
        let mut leaf = leaf;
        let mut ray = Ray::new(from, dir);
        let mut travelled = 0.0f32;
        loop {
            let (t_exit, _) = self.octree.leaf(leaf).bounds.exit(&ray);
            let eps = self.side_tolerance(leaf);
            // Beyond the first leaf, from a tolerance behind its entry: a triangle on the side
            // it enters by blocks it ([`Self::entering`]); never nearer than `eps` to the start.
            let t_min = (eps - travelled).max(self.entering(leaf));
            if let Some((t, hit)) = self.beam_intersect(leaf, &ray, t_min, exclude) {
                // The nearest hit: on the target, nothing lies before the end.
                if Some(hit) == target {
                    return SegmentEnd::Clear;
                }
                if travelled + t < length - eps {
                    return SegmentEnd::Blocked;
                }
            }
            if travelled + t_exit >= length - eps {
                return SegmentEnd::Clear;
            }
            match self.octree.exit(leaf, &ray) {
                Exit::Escaped => return SegmentEnd::Escaped,
                Exit::Enter {
                    leaf: next, point, ..
                } => {
                    travelled += (point - ray.origin).dot(dir);
                    leaf = next;
                    ray = Ray::new(point, dir);
                }
            }
        }
    }

    /// Deposits `power` over the sexels of `leaf`'s face normal to `axis` (beams of direction
    /// `d`) that the rectangle `u x v` (world coordinates of the face's two axes) covers, by
    /// area; the rectangle is clipped to the face first (what lies beyond goes to the edge).
    /// A sexel whose centre a triangle of the leaf separates from `from` (where the light is
    /// known to be) passes its share to a neighbour on `from`'s side ([`Self::stored_beam`];
    /// `source`, the slot of the leaf balanced, is never given any).
    #[allow(clippy::too_many_arguments)]
    fn split_square(
        &self,
        slot: usize,
        leaf: &crate::octree::Leaf,
        axis: usize,
        d: usize,
        u: (f32, f32),
        v: (f32, f32),
        (from, source): (Vec3, Option<usize>),
        power: DVec3,
        out: &mut impl Outlet,
    ) {
        let n = self.layout.sexels();
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        let step = leaf.side() / n as f32;
        let to = |x: f32, a: usize| (x - leaf.bounds.min[a]) / step;
        let cu = cover(to(u.0, ua), to(u.1, ua), n);
        let cv = cover(to(v.0, va), to(v.1, va), n);
        let face = Face::entered_by(self.dirs.get(d), axis);
        let leaf_index = self.layout.leaf_of(slot);
        // One look-up for the whole footprint: where no triangle of the leaf meets the sexels
        // between `from` and those it covers, none is moved.
        let home = sexel::containing(leaf, axis, n, from);
        let home = (home % n, home / n);
        let clear = self.crossings.clear_rect(
            leaf_index,
            face,
            (cu.2.min(home.0), cu.3.max(home.0)),
            (cv.2.min(home.1), cv.3.max(home.1)),
        );
        for (i, wu) in overlaps(cu) {
            for (j, wv) in overlaps(cv) {
                let share = power * (wu * wv);
                if clear {
                    out.deposit(slot, self.layout.index(slot, d, axis, i + n * j), share);
                    continue;
                }
                match self.stored_beam(slot, face, d, from, home, i + n * j, source) {
                    Destination::Beam { slot, index } => out.deposit(slot, index, share),
                    Destination::Escaped => out.escape(share),
                }
            }
        }
    }
}
