//! Shading normals: the vertex normals a scene gives its triangles, interpolated across each
//! triangle, and the normal a point is shaded with (issue 14: a tessellated ashtray that does
//! not look faceted).
//!
//! Owns the interpolation, the rule that picks the normal a point is seen with, and the
//! crease-angle smoothing of a mesh that has no normals. FIAT's transport keeps the flat
//! triangles: only shading (direct light, the gathers) and the reference renderer read these.
//! Imports only geometry; knows nothing of cells or light.

use crate::geometry::Triangle;
use glam::Vec3;

/// The barycentric weights (1 - u - v, u, v) of `p`, projected onto the plane of `t`, clamped
/// into the triangle; `None` for a degenerate triangle.
#[must_use]
pub fn barycentric(t: &Triangle, p: Vec3) -> Option<(f32, f32)> {
    let [a, b, c] = t.v;
    let (e1, e2, d) = (b - a, c - a, p - a);
    let (d00, d01, d11) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let (d20, d21) = (d.dot(e1), d.dot(e2));
    let denominator = d00 * d11 - d01 * d01;
    if denominator.is_nan() || denominator <= 0.0 {
        return None;
    }
    let u = ((d11 * d20 - d01 * d21) / denominator).clamp(0.0, 1.0);
    let v = ((d00 * d21 - d01 * d20) / denominator).clamp(0.0, 1.0 - u);
    Some((u, v))
}

/// The interpolated unit normal of `t` at `p` from its vertex normals `n`, turned onto the
/// side of the triangle's geometric normal (right-hand rule) if the file's normals point the
/// other way; the geometric normal where the interpolation is degenerate.
#[must_use]
pub fn interpolated(t: &Triangle, n: &[Vec3; 3], p: Vec3) -> Vec3 {
    interpolated_from(t, t.normal(), n, p)
}

/// [`interpolated`] given the triangle's unit flat normal `g`.
fn interpolated_from(t: &Triangle, g: Vec3, n: &[Vec3; 3], p: Vec3) -> Vec3 {
    let Some((u, v)) = barycentric(t, p) else {
        return g;
    };
    let s = (n[0] * (1.0 - u - v) + n[1] * u + n[2] * v).normalize_or_zero();
    if s == Vec3::ZERO || !s.is_finite() {
        return g;
    }
    if s.dot(g) < 0.0 {
        -s
    } else {
        s
    }
}

/// The unit normal point `p` of triangle `t` is shaded with, seen along `wo` (unit, from the
/// surface towards the eye or the previous vertex of a path): the side of the triangle `wo`
/// lies on decides the sign, as for a flat two-sided surface; with vertex normals `n`, their
/// interpolation on that side, unless `wo` lies below it (a grazing view of a curved
/// surface), where the flat normal is kept so that no point seen is black for want of a
/// hemisphere. FIAT's shading and the reference renderer both shade with this normal, and
/// both count only light arriving on the side of the flat triangle that `wo` is on.
#[must_use]
pub fn facing(t: &Triangle, n: Option<&[Vec3; 3]>, p: Vec3, wo: Vec3) -> Vec3 {
    facing_from(t, t.normal(), n, p, wo)
}

/// [`facing`] given the triangle's unit flat normal `g` ([`Triangle::normal`]).
#[must_use]
pub fn facing_from(t: &Triangle, g: Vec3, n: Option<&[Vec3; 3]>, p: Vec3, wo: Vec3) -> Vec3 {
    let flat = g;
    let g = if g.dot(wo) > 0.0 { g } else { -g };
    let Some(n) = n else {
        return g;
    };
    let s = interpolated_from(t, flat, n, p);
    let s = if s.dot(g) >= 0.0 { s } else { -s };
    if s.dot(wo) > 0.0 {
        s
    } else {
        g
    }
}

/// The vertex normals of a scene's triangles, by triangle index, as shading reads them
/// (`Scene::vertex_normals`); empty: every triangle flat.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VertexNormals(Vec<Option<[Vec3; 3]>>);

impl VertexNormals {
    /// The normals of triangles `0..`, `None` for a flat one.
    #[must_use]
    pub fn new(normals: Vec<Option<[Vec3; 3]>>) -> Self {
        VertexNormals(normals)
    }

    /// Whether no triangle has vertex normals.
    #[must_use]
    pub fn is_flat(&self) -> bool {
        self.0.iter().all(Option::is_none)
    }

    /// Triangle `tri`'s vertex normals, if it has them.
    #[must_use]
    pub fn of(&self, tri: u32) -> Option<&[Vec3; 3]> {
        self.0.get(tri as usize).and_then(Option::as_ref)
    }

    /// [`facing`] for triangle `tri` (geometry `t`, unit flat normal `g`).
    #[must_use]
    pub fn facing(&self, tri: u32, t: &Triangle, g: Vec3, p: Vec3, wo: Vec3) -> Vec3 {
        facing_from(t, g, self.of(tri), p, wo)
    }
}

/// Vertex normals for a mesh that has none, by angle-weighted averaging of the normals of
/// the triangles that share a vertex position, across edges no sharper than `crease_deg`
/// degrees: each corner of each triangle averages the triangles at that position whose normal
/// is within `crease_deg` of its own (Thürmer and Wüthrich's angle weights), so a tessellated
/// curve turns smooth while a box keeps its edges. Positions are matched exactly (bit for
/// bit); the orientation of each triangle's own normal is kept (two-sided surfaces: a
/// neighbour facing the other way is counted by its unsigned normal).
#[must_use]
pub fn smoothed(triangles: &[Triangle], crease_deg: f32) -> Vec<[Vec3; 3]> {
    use std::collections::HashMap;
    let key = |v: Vec3| v.to_array().map(f32::to_bits);
    let mut at: HashMap<[u32; 3], Vec<(u32, f32)>> = HashMap::new();
    let normals: Vec<Vec3> = triangles.iter().map(Triangle::normal).collect();
    for (i, t) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b, c) = (t.v[k], t.v[(k + 1) % 3], t.v[(k + 2) % 3]);
            let angle = (b - a).normalize_or_zero().dot((c - a).normalize_or_zero());
            let angle = angle.clamp(-1.0, 1.0).acos();
            at.entry(key(a)).or_default().push((i as u32, angle));
        }
    }
    let cos_crease = crease_deg.to_radians().cos();
    triangles
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let own = normals[i];
            t.v.map(|p| {
                let mut sum = Vec3::ZERO;
                for &(j, angle) in &at[&key(p)] {
                    let n = normals[j as usize];
                    let n = if n.dot(own) < 0.0 { -n } else { n };
                    if n.dot(own) >= cos_crease - 1e-6 {
                        sum += n * angle;
                    }
                }
                let s = sum.normalize_or_zero();
                if s == Vec3::ZERO {
                    own
                } else {
                    s
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> Triangle {
        Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)
    }

    #[test]
    fn interpolation_reads_each_vertex_at_its_corner() {
        let n = [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 1.0).normalize(),
            Vec3::new(0.0, 1.0, 1.0).normalize(),
        ];
        for (k, p) in tri().v.into_iter().enumerate() {
            assert!(
                (interpolated(&tri(), &n, p) - n[k]).length() < 1e-6,
                "corner {k}"
            );
        }
        // Normals given against the winding are turned onto the geometric side.
        let flipped = n.map(|x| -x);
        let c = Vec3::new(0.3, 0.3, 0.0);
        assert!((interpolated(&tri(), &flipped, c) - interpolated(&tri(), &n, c)).length() < 1e-6);
    }

    #[test]
    fn facing_takes_the_side_of_the_eye_and_falls_back_when_grazing() {
        let n = [Vec3::new(0.6, 0.0, 0.8); 3];
        let p = Vec3::new(0.2, 0.2, 0.0);
        assert_eq!(facing(&tri(), None, p, Vec3::Z), Vec3::Z);
        assert_eq!(facing(&tri(), None, p, -Vec3::Z), -Vec3::Z);
        assert!((facing(&tri(), Some(&n), p, Vec3::Z) - n[0]).length() < 1e-6);
        assert!((facing(&tri(), Some(&n), p, -Vec3::Z) + n[0]).length() < 1e-6);
        // Above the flat plane but below the tilted one: the flat normal.
        let grazing = Vec3::new(-0.9, 0.0, 0.1).normalize();
        assert_eq!(facing(&tri(), Some(&n), p, grazing), Vec3::Z);
    }

    #[test]
    fn smoothing_joins_shallow_edges_and_keeps_creases() {
        // Two triangles meeting at 10 degrees along the y axis, and one at 90 degrees.
        let tilt = 10f32.to_radians();
        let a = Triangle::new(
            Vec3::ZERO,
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(-1.0, 0.0, 0.0),
        );
        let b = Triangle::new(
            Vec3::ZERO,
            Vec3::new(tilt.cos(), 0.0, tilt.sin()),
            Vec3::new(0.0, 1.0, 0.0),
        );
        let wall = Triangle::new(
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 1.0, 0.0),
        );
        let n = smoothed(&[a, b, wall], 30.0);
        // At the shared vertex the two shallow triangles agree, between their normals.
        assert!((n[0][0] - n[1][0]).length() < 1e-6);
        assert!(n[0][0].dot(a.normal()) < 1.0 - 1e-4);
        assert!(n[0][0].dot(a.normal()) > tilt.cos());
        // The wall keeps its own normal: 90 degrees is a crease.
        assert!((n[2][0] - wall.normal()).length() < 1e-6);
        // A corner no other triangle shares keeps the triangle's normal.
        assert!((n[0][2] - a.normal()).length() < 1e-6);
    }
}
