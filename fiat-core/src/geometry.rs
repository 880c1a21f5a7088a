//! Geometric primitives: triangles, rays, boxes; the triangle-box overlap test and a watertight
//! ray-triangle test.
//!
//! Owns pure geometry in f32 (f64 only where the watertight test needs it). Knows nothing of
//! light, cells or materials.

use glam::{DVec3, Vec3};

/// A ray: origin and direction (not necessarily unit length).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin.
    pub origin: Vec3,
    /// Direction.
    pub dir: Vec3,
}

impl Ray {
    /// A ray from `origin` along `dir`.
    #[inline]
    #[must_use]
    pub fn new(origin: Vec3, dir: Vec3) -> Self {
        Ray { origin, dir }
    }

    /// The point at parameter `t`.
    #[inline]
    #[must_use]
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl Aabb {
    /// A box from its corners.
    #[must_use]
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Aabb { min, max }
    }

    /// The smallest box holding every point.
    #[must_use]
    pub fn around(points: impl IntoIterator<Item = Vec3>) -> Self {
        let mut b = Aabb::new(Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for p in points {
            b.min = b.min.min(p);
            b.max = b.max.max(p);
        }
        b
    }

    /// Centre.
    #[must_use]
    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }

    /// Edge lengths.
    #[must_use]
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }

    /// Whether `p` is inside or on the boundary.
    #[must_use]
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Parameter and axis at which a ray starting inside the box leaves it.
    ///
    /// Axes along which the direction is zero never bound the exit.
    #[inline]
    #[must_use]
    pub fn exit(&self, ray: &Ray) -> (f32, usize) {
        let mut best = f32::INFINITY;
        let mut axis = 0;
        for a in 0..3 {
            let d = ray.dir[a];
            let t = if d > 0.0 {
                (self.max[a] - ray.origin[a]) / d
            } else if d < 0.0 {
                (self.min[a] - ray.origin[a]) / d
            } else {
                continue;
            };
            if t < best {
                best = t;
                axis = a;
            }
        }
        (best.max(0.0), axis)
    }

    /// Parameter interval where the ray is inside the box (slab test), if any.
    #[must_use]
    pub fn clip(&self, ray: &Ray) -> Option<(f32, f32)> {
        let mut t0 = 0.0f32;
        let mut t1 = f32::INFINITY;
        for a in 0..3 {
            let inv = 1.0 / ray.dir[a];
            let mut ta = (self.min[a] - ray.origin[a]) * inv;
            let mut tb = (self.max[a] - ray.origin[a]) * inv;
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            if ta.is_nan() || tb.is_nan() {
                // Direction zero along this axis: inside the slab or never.
                if ray.origin[a] < self.min[a] || ray.origin[a] > self.max[a] {
                    return None;
                }
                continue;
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

/// A triangle with its vertices in counter-clockwise order seen from the side its normal faces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    /// The three vertices.
    pub v: [Vec3; 3],
}

impl Triangle {
    /// A triangle from three vertices.
    #[must_use]
    pub fn new(a: Vec3, b: Vec3, c: Vec3) -> Self {
        Triangle { v: [a, b, c] }
    }

    /// Twice the area times the unit normal (right-hand rule), computed in f64.
    #[must_use]
    pub fn scaled_normal(&self) -> DVec3 {
        let a = self.v[0].as_dvec3();
        (self.v[1].as_dvec3() - a).cross(self.v[2].as_dvec3() - a)
    }

    /// Area in square metres.
    #[must_use]
    pub fn area(&self) -> f64 {
        0.5 * self.scaled_normal().length()
    }

    /// True when the area is zero (or not a number) at the precision of the vertices: below
    /// 1e-12 of the squared largest coordinate. Such a triangle has no normal and catches no
    /// light; scenes reject it (or a loader skips it, with a warning).
    #[must_use]
    pub fn is_degenerate(&self) -> bool {
        let area = self.area();
        let scale = self
            .v
            .iter()
            .map(|v| v.abs().max_element())
            .fold(0.0f32, f32::max) as f64;
        area.is_nan() || area <= 1e-12 * scale.max(1e-6).powi(2)
    }

    /// Unit normal (zero for a degenerate triangle).
    #[must_use]
    pub fn normal(&self) -> Vec3 {
        self.scaled_normal().normalize_or_zero().as_vec3()
    }

    /// The point with barycentric weights (1 - u - v, u, v).
    #[must_use]
    pub fn point(&self, u: f32, v: f32) -> Vec3 {
        self.v[0] + u * (self.v[1] - self.v[0]) + v * (self.v[2] - self.v[0])
    }

    /// The centroids of the `m^2` congruent sub-triangles that cutting each edge into `m` equal
    /// parts makes (`m >= 1`; `m = 1` gives the centroid). Each stands for `1 / m^2` of the area.
    pub fn sub_centroids(&self, m: usize) -> impl Iterator<Item = Vec3> + '_ {
        self.sub_centroids_where(m, |_, _| true)
    }

    /// [`Self::sub_centroids`] of the cells `(i, j)` (the `i`-th strip along the first edge,
    /// `j`-th along the second; one or two sub-triangles each) that `keep` keeps.
    pub(crate) fn sub_centroids_where(
        &self,
        m: usize,
        keep: impl Fn(usize, usize) -> bool + Copy + 'static,
    ) -> impl Iterator<Item = Vec3> + '_ {
        let m = m.max(1);
        let mf = m as f32;
        (0..m).flat_map(move |i| {
            (0..m - i).filter(move |&j| keep(i, j)).flat_map(move |j| {
                let up = self.point((i as f32 + 1.0 / 3.0) / mf, (j as f32 + 1.0 / 3.0) / mf);
                let down = (i + j + 2 <= m)
                    .then(|| self.point((i as f32 + 2.0 / 3.0) / mf, (j as f32 + 2.0 / 3.0) / mf));
                std::iter::once(up).chain(down)
            })
        })
    }

    /// Centroid of the part of the triangle inside `b` (Sutherland-Hodgman clipping), or `None`
    /// when nothing of it is inside. For a part of zero area, the mean of its vertices.
    #[must_use]
    pub fn clipped_centroid(&self, b: &Aabb) -> Option<Vec3> {
        self.clipped(b).map(|(c, _)| c)
    }

    /// Centroid and area (m^2) of the part of the triangle inside `b`, or `None` when nothing
    /// of it is inside.
    #[must_use]
    pub fn clipped(&self, b: &Aabb) -> Option<(Vec3, f64)> {
        let (poly, len) = self.clip_polygon(b)?;
        let poly = &poly[..len];
        let (mut area, mut moment) = (0.0f64, glam::DVec3::ZERO);
        let o = poly[0].as_dvec3();
        for i in 1..poly.len().saturating_sub(1) {
            let (p, q) = (poly[i].as_dvec3(), poly[i + 1].as_dvec3());
            let a = (p - o).cross(q - o).length();
            area += a;
            moment += (o + p + q) * (a / 3.0);
        }
        let mean = poly.iter().map(|p| p.as_dvec3()).sum::<glam::DVec3>() / poly.len() as f64;
        let c = if area > 1e-14 * (b.size().max_element() as f64).powi(2) {
            moment / area
        } else {
            mean
        };
        Some((c.as_vec3().clamp(b.min, b.max), 0.5 * area))
    }

    /// The part of the triangle inside `b` (Sutherland-Hodgman clipping) as a convex polygon:
    /// its corners (the first `len` of the array, in order), or `None` when nothing is inside.
    #[must_use]
    pub fn clip_polygon(&self, b: &Aabb) -> Option<([Vec3; 12], usize)> {
        // A triangle clipped by six planes has at most 9 vertices; fixed arrays, no allocation.
        let mut poly = [Vec3::ZERO; 12];
        let mut next = [Vec3::ZERO; 12];
        poly[..3].copy_from_slice(&self.v);
        let mut len = 3;
        for axis in 0..3 {
            for (bound, keep_above) in [(b.min[axis], true), (b.max[axis], false)] {
                let inside = |p: Vec3| {
                    if keep_above {
                        p[axis] >= bound
                    } else {
                        p[axis] <= bound
                    }
                };
                let mut n = 0;
                for i in 0..len {
                    let (p, q) = (poly[i], poly[(i + 1) % len]);
                    let (ip, iq) = (inside(p), inside(q));
                    if ip {
                        next[n] = p;
                        n += 1;
                    }
                    if ip != iq {
                        let t = (bound - p[axis]) / (q[axis] - p[axis]);
                        let mut x = p + (q - p) * t;
                        x[axis] = bound;
                        next[n] = x;
                        n += 1;
                    }
                }
                std::mem::swap(&mut poly, &mut next);
                len = n;
                if len == 0 {
                    return None;
                }
            }
        }
        Some((poly, len))
    }

    /// Watertight ray-triangle intersection (Woop, Benthin, Wald 2013), both sides.
    ///
    /// Returns the ray parameter of the hit when it lies in `(t_min, t_max]`. A ray through a
    /// shared edge or vertex of a mesh hits at least one of the triangles that share it.
    #[inline]
    #[must_use]
    pub fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<f32> {
        WatertightRay::new(ray).intersect(self, t_min, t_max)
    }

    /// Whether the triangle overlaps the closed box (separating-axis test, Akenine-Moeller).
    #[must_use]
    pub fn overlaps(&self, b: &Aabb) -> bool {
        let c = b.center();
        let h = 0.5 * b.size();
        let v = [self.v[0] - c, self.v[1] - c, self.v[2] - c];
        let e = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
        // The box's face normals.
        for a in 0..3 {
            let lo = v[0][a].min(v[1][a]).min(v[2][a]);
            let hi = v[0][a].max(v[1][a]).max(v[2][a]);
            if lo > h[a] || hi < -h[a] {
                return false;
            }
        }
        // The triangle's normal.
        let n = e[0].cross(e[1]);
        let r = h.dot(n.abs());
        let s = n.dot(v[0]);
        if s.abs() > r * (1.0 + 1e-6) + 1e-12 {
            return false;
        }
        // The nine edge cross products.
        for edge in e {
            for a in 0..3 {
                let mut axis = Vec3::ZERO;
                axis[(a + 1) % 3] = -edge[(a + 2) % 3];
                axis[(a + 2) % 3] = edge[(a + 1) % 3];
                if axis.length_squared() < 1e-20 {
                    continue;
                }
                let p0 = axis.dot(v[0]);
                let p1 = axis.dot(v[1]);
                let p2 = axis.dot(v[2]);
                let r = h.dot(axis.abs());
                let lo = p0.min(p1).min(p2);
                let hi = p0.max(p1).max(p2);
                let slack = 1e-6 * r;
                if lo > r + slack || hi < -r - slack {
                    return false;
                }
            }
        }
        true
    }
}

/// The convex polygon `poly` clipped to the half-space where `side(corner) >= 0`
/// (Sutherland-Hodgman, one plane): its corners, at most `N` (more are dropped), and their
/// count. `towards(a, b, t)` is the point `a + (b - a) t`. Lambert's formula and the eye rays'
/// footprints clip with it, in their own precision.
pub(crate) fn clip_convex<V: Copy + Default, const N: usize>(
    poly: &[V],
    side: impl Fn(V) -> f64,
    towards: impl Fn(V, V, f64) -> V,
) -> ([V; N], usize) {
    let mut out = [V::default(); N];
    let mut len = 0;
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let (da, db) = (side(a), side(b));
        if da >= 0.0 && len < N {
            out[len] = a;
            len += 1;
        }
        if (da >= 0.0) != (db >= 0.0) && len < N {
            out[len] = towards(a, b, da / (da - db));
            len += 1;
        }
    }
    (out, len)
}

/// A ray prepared for the watertight test ([`Triangle::intersect`]): its dominant axis and
/// shear, computed once for the many triangles one ray is tested against.
#[derive(Clone, Copy, Debug)]
pub struct WatertightRay {
    origin: Vec3,
    k: [usize; 3],
    s: Vec3,
}

impl WatertightRay {
    /// Prepares `ray`.
    #[inline]
    #[must_use]
    pub fn new(ray: &Ray) -> Self {
        let d = ray.dir;
        let ad = d.abs();
        let kz = if ad.x >= ad.y && ad.x >= ad.z {
            0
        } else if ad.y >= ad.z {
            1
        } else {
            2
        };
        let kx = (kz + 1) % 3;
        let ky = (kx + 1) % 3;
        // Keep the winding: swap x and y if the dominant component is negative.
        let (kx, ky) = if d[kz] < 0.0 { (ky, kx) } else { (kx, ky) };
        WatertightRay {
            origin: ray.origin,
            k: [kx, ky, kz],
            s: Vec3::new(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]),
        }
    }

    /// The ray parameter where it meets `tri`, if in `(t_min, t_max]`.
    #[inline]
    #[must_use]
    pub fn intersect(&self, tri: &Triangle, t_min: f32, t_max: f32) -> Option<f32> {
        let [kx, ky, kz] = self.k;
        let (sx, sy, sz) = (self.s.x, self.s.y, self.s.z);
        let a = tri.v[0] - self.origin;
        let b = tri.v[1] - self.origin;
        let c = tri.v[2] - self.origin;
        let ax = a[kx] - sx * a[kz];
        let ay = a[ky] - sy * a[kz];
        let bx = b[kx] - sx * b[kz];
        let by = b[ky] - sy * b[kz];
        let cx = c[kx] - sx * c[kz];
        let cy = c[ky] - sy * c[kz];
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let (ax, ay, bx, by, cx, cy) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let az = sz * a[kz];
        let bz = sz * b[kz];
        let cz = sz * c[kz];
        let t_scaled = u * az + v * bz + w * cz;
        let t = t_scaled / det;
        (t > t_min && t <= t_max).then_some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed unit cube as 12 triangles, outward normals.
    fn cube() -> Vec<Triangle> {
        let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        let q = |a, b, c, d| [Triangle::new(a, b, c), Triangle::new(a, c, d)];
        let mut t = Vec::new();
        t.extend(q(
            p(0., 0., 0.),
            p(0., 1., 0.),
            p(1., 1., 0.),
            p(1., 0., 0.),
        ));
        t.extend(q(
            p(0., 0., 1.),
            p(1., 0., 1.),
            p(1., 1., 1.),
            p(0., 1., 1.),
        ));
        t.extend(q(
            p(0., 0., 0.),
            p(1., 0., 0.),
            p(1., 0., 1.),
            p(0., 0., 1.),
        ));
        t.extend(q(
            p(0., 1., 0.),
            p(0., 1., 1.),
            p(1., 1., 1.),
            p(1., 1., 0.),
        ));
        t.extend(q(
            p(0., 0., 0.),
            p(0., 0., 1.),
            p(0., 1., 1.),
            p(0., 1., 0.),
        ));
        t.extend(q(
            p(1., 0., 0.),
            p(1., 1., 0.),
            p(1., 1., 1.),
            p(1., 0., 1.),
        ));
        t
    }

    #[test]
    fn hits_front_and_back() {
        let t = Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y);
        let down = Ray::new(Vec3::new(0.2, 0.2, 1.0), -Vec3::Z);
        let up = Ray::new(Vec3::new(0.2, 0.2, -1.0), Vec3::Z);
        assert!((t.intersect(&down, 0.0, 10.0).unwrap() - 1.0).abs() < 1e-6);
        assert!((t.intersect(&up, 0.0, 10.0).unwrap() - 1.0).abs() < 1e-6);
        assert!(t.intersect(&down, 0.0, 0.5).is_none());
        let miss = Ray::new(Vec3::new(0.8, 0.8, 1.0), -Vec3::Z);
        assert!(t.intersect(&miss, 0.0, 10.0).is_none());
    }

    #[test]
    fn no_leaks_through_the_seams_of_a_closed_mesh() {
        // Rays from inside the cube aimed exactly at edges, vertices and the diagonals of the
        // faces (where two triangles of a face meet) must all hit the cube.
        let tris = cube();
        let centre = Vec3::splat(0.5);
        let mut targets = Vec::new();
        let steps = 64;
        for i in 0..=steps {
            let s = i as f32 / steps as f32;
            for (a, b) in [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)] {
                targets.push(Vec3::new(s, a, b));
                targets.push(Vec3::new(a, s, b));
                targets.push(Vec3::new(a, b, s));
            }
            for f in 0..3 {
                for side in [0.0, 1.0] {
                    let mut p = Vec3::splat(s);
                    p[f] = side;
                    targets.push(p);
                    let mut q = Vec3::new(s, 1.0 - s, s);
                    q[f] = side;
                    targets.push(q);
                }
            }
        }
        let origins = [
            centre,
            Vec3::new(0.31, 0.47, 0.73),
            Vec3::new(0.9, 0.1, 0.5),
        ];
        for o in origins {
            for &t in &targets {
                let ray = Ray::new(o, t - o);
                let hits = tris
                    .iter()
                    .filter(|tri| tri.intersect(&ray, 0.0, 2.0).is_some())
                    .count();
                assert!(hits >= 1, "ray from {o} to {t} leaked");
            }
        }
    }

    #[test]
    fn overlap_is_conservative_and_separates() {
        let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
        // Inside, crossing, touching a face, far away, and near a corner but outside.
        assert!(
            Triangle::new(Vec3::splat(0.2), Vec3::splat(0.3), Vec3::new(0.2, 0.4, 0.3))
                .overlaps(&b)
        );
        assert!(Triangle::new(
            Vec3::new(-1., 0.5, 0.5),
            Vec3::new(2., 0.5, 0.5),
            Vec3::new(0.5, 2., 0.5)
        )
        .overlaps(&b));
        assert!(Triangle::new(
            Vec3::new(1., 0., 0.),
            Vec3::new(1., 1., 0.),
            Vec3::new(1., 0., 1.)
        )
        .overlaps(&b));
        assert!(
            !Triangle::new(Vec3::splat(2.), Vec3::splat(3.), Vec3::new(2., 4., 3.)).overlaps(&b)
        );
        assert!(!Triangle::new(
            Vec3::new(1.6, 0.0, 0.0),
            Vec3::new(0.0, 1.6, 0.0),
            Vec3::new(0.0, 0.0, 1.6)
        )
        .overlaps(&Aabb::new(Vec3::ZERO, Vec3::splat(0.5))));
        assert!(Triangle::new(
            Vec3::new(1.4, 0.0, 0.0),
            Vec3::new(0.0, 1.4, 0.0),
            Vec3::new(0.0, 0.0, 1.4)
        )
        .overlaps(&Aabb::new(Vec3::ZERO, Vec3::splat(0.5))));
        // Outside along an edge-cross-product axis only: a thin sliver beyond a box edge.
        assert!(!Triangle::new(
            Vec3::new(1.05, 1.2, 0.2),
            Vec3::new(1.2, 1.05, 0.2),
            Vec3::new(1.2, 1.05, 0.8)
        )
        .overlaps(&b));
    }

    #[test]
    fn clipped_centroid_of_a_triangle_in_a_box() {
        let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
        // Wholly inside: the plain centroid.
        let t = Triangle::new(
            Vec3::splat(0.1),
            Vec3::new(0.7, 0.1, 0.1),
            Vec3::new(0.1, 0.7, 0.1),
        );
        assert!((t.clipped_centroid(&b).unwrap() - Vec3::new(0.3, 0.3, 0.1)).length() < 1e-6);
        // A big triangle covering the face z = 0.5 of the box: the centre of that square.
        let big = Triangle::new(
            Vec3::new(-1., -1., 0.5),
            Vec3::new(3., -1., 0.5),
            Vec3::new(-1., 3., 0.5),
        );
        assert!((big.clipped_centroid(&b).unwrap() - Vec3::new(0.5, 0.5, 0.5)).length() < 1e-5);
        let (_, area) = big.clipped(&b).unwrap();
        assert!((area - 1.0).abs() < 1e-5, "{area}");
        // Outside.
        let far = Triangle::new(Vec3::splat(2.), Vec3::splat(3.), Vec3::new(2., 3., 3.));
        assert!(far.clipped_centroid(&b).is_none());
    }

    #[test]
    fn exit_finds_the_leaving_face() {
        let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
        let r = Ray::new(Vec3::new(0.5, 0.5, 0.5), Vec3::new(0.3, -0.9, 0.1));
        let (t, axis) = b.exit(&r);
        assert_eq!(axis, 1);
        assert!((r.at(t).y).abs() < 1e-6);
    }
}
