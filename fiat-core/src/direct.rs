//! Direct light at a visible point, exactly (docs/design.md section 6): shadow rays to stratified,
//! deterministic points of every area emitter (strata of equal area, or of equal solid angle
//! where the emitter is large seen from the point) and one to every directional light,
//! evaluated with the continuous BRDF of docs/design.md section 6.
//!
//! Why: the light field carries an emitter's light from one point per triangle and cell along
//! 192 directions, and a directional light split over the directions next to it, so direct
//! light (the largest part of most pictures) came out as blotches of cell size, streaks, and
//! light leaking past sharp shadow edges (the shadowed side of scene 1's rim). Shading now adds
//! it here, and reads from the field only the light that has bounced at least once
//! ([`crate::shade::Gather::Surface`]).
//!
//! Visibility is precomputed once per scene where it is cheap to: for every leaf and light, the
//! few triangles that can lie between them ([`Occluders`]); a shadow ray then tests those
//! instead of walking the octree. The answer is the walk's, up to rays that graze a triangle.
//!
//! Owns visibility between two points and the direct-light sum. Reads the scene data of
//! [`Transport`]; knows nothing of the light field.

use crate::balance::{SegmentEnd, Transport};
use crate::geometry::{Ray, Triangle, WatertightRay};
use crate::sampling::{mix, triangle_point, unit, SphericalTriangle};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// Finest stratification of an emitter triangle: `MAX_STRATA^2` points.
pub const MAX_STRATA: usize = 12;

/// Strata per side of an emitter triangle seen from a distance equal to its size (sqrt of its
/// area); more when closer, at least [`MIN_STRATA`].
pub const STRATA_AT_UNIT_DISTANCE: f64 = 4.0;

/// Solid angle (sr) above which an emitter triangle's direct light is stratified by solid
/// angle instead of by area: seen that large, its nearest points are too close for equal
/// areas to weigh alike (a room's corner, where two emitting walls meet).
pub const BY_SOLID_ANGLE_ABOVE: f64 = 0.05;

/// Coarsest stratification of an emitter triangle: `MIN_STRATA^2` points. In a penumbra the
/// points' visibility is the visible fraction: at 2 (4 points) the Cornell box's floor beside
/// the short block read 14% bright and 16% dark against a brute-force quadrature, at 4 by 1.5%
/// and 3%, at 8 by 0.15% (shading the box at 256 x 256 took 0.7 s more on 2 cores).
pub const MIN_STRATA: usize = 8;

/// Most triangles kept as the possible occluders of one leaf and light; beyond it, a shadow
/// ray walks the octree.
pub const MAX_OCCLUDERS: usize = 64;

/// Most triangles of a leaf whose boxes bound where its shaded points lie; a leaf with more
/// is bounded by its own box.
const MAX_SOURCE_BOXES: usize = 8;

/// Largest leaves x lights x triangles for which [`Occluders`] are built (the plane tests they
/// take); a larger scene walks the octree for every shadow ray.
pub const MAX_OCCLUDER_TESTS: u64 = 1 << 28;

/// Most occluders [`DirectLight::occluders_between`] keeps for one point and emitter.
const HULL_OCCLUDERS: usize = 32;

/// The occluders that can hide an emitter from one point ([`DirectLight::occluders_between`]).
struct Between {
    list: [u32; HULL_OCCLUDERS],
    len: usize,
}

impl Between {
    /// [`DirectLight::visible`] against these occluders alone: the same test and tolerance.
    fn clear(&self, tr: &Transport<'_>, leaf: usize, tri: u32, p: Vec3, dir: Vec3, r: f32) -> bool {
        let eps = 1e-5 * tr.octree.leaf(leaf).side();
        // Prepared once for all the occluders (`Triangle::intersect` prepares it per call).
        let ray = WatertightRay::new(&Ray::new(p, dir));
        !self.list[..self.len].iter().any(|&c| {
            c != tri
                && ray
                    .intersect(&tr.facets[c as usize].triangle, eps, r - eps)
                    .is_some()
        })
    }
}

/// How many times farther than a pixel's footprint an unoccluded emitter must lie for the
/// pixel to read its light once ([`DirectLight::unoccluded_smooth`]).
pub(crate) const SMOOTH_AT: f32 = 30.0;

/// Which strata of each emitter one of a pixel's `s x s` eye rays samples for direct light:
/// those of grid cell `(u, v)` with `u % s == a` and `v % s == b`, so that the pixel's rays
/// together take every stratum once, as they share the final gather's grid
/// ([`crate::shade`]). A pixel then costs one ray's shadow rays, not `s^2` times as many, and
/// its rays see the emitter through different points instead of the same ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct StrataShare {
    /// Eye rays per side of the pixel, `s`.
    pub(crate) of: usize,
    /// This ray's offset `(a, b)` in each block of `s x s` strata.
    pub(crate) cell: (usize, usize),
    /// Whether this ray also takes the emitters nothing can hide from a diffuse point (the
    /// polygon formula alone); `false` where its pixel takes them once for all its rays
    /// ([`DirectLight::unoccluded`]).
    pub(crate) unoccluded: bool,
}

impl StrataShare {
    /// Every stratum: one eye ray a pixel.
    pub(crate) const WHOLE: StrataShare = StrataShare {
        of: 1,
        cell: (0, 0),
        unoccluded: true,
    };

    /// Whether this ray takes the stratum of grid cell `(u, v)`.
    fn takes(self, u: usize, v: usize) -> bool {
        u % self.of == self.cell.0 && v % self.of == self.cell.1
    }

    /// [`Self::takes`] as a closure that owns its copy.
    fn keep(self) -> impl Fn(usize, usize) -> bool + Copy + 'static {
        move |u, v| self.takes(u, v)
    }
}

/// The light sources, as shading sees them.
#[derive(Clone, Debug, Default)]
pub struct DirectLight {
    /// Emitting triangles.
    emitters: Vec<u32>,
    /// Directional lights: unit direction towards the light, irradiance.
    directional: Vec<(Vec3, DVec3)>,
    /// Per leaf and light, the triangles that may block a shadow ray.
    occluders: Occluders,
    /// Emitter triangles that make one convex quad with the next emitter (an area light's
    /// two halves): per light, the quad's corners where it is the first of such a pair
    /// ([`emitter_quads`]); [`Self::unoccluded`] takes the pair's light as one polygon.
    quads: Vec<Option<[Vec3; 4]>>,
}

/// Per leaf and light (the emitters, then the directional lights), the triangles that may lie
/// between a point of the leaf's triangles and the light: those whose plane the points and the
/// light are not both on one side of, and whose box meets theirs. A segment from such a point
/// to the light lies in the convex hull of both, so no other triangle can cross it.
#[derive(Clone, Debug, Default)]
pub struct Occluders {
    /// Lights per leaf.
    lights: usize,
    /// Per leaf and light, the range of its list in `lists`; [`WALK`] where it has more than
    /// [`MAX_OCCLUDERS`]. Empty when the lists were not built (walk everywhere).
    spans: Vec<(u32, u32)>,
    /// The lists, one after another.
    lists: Vec<u32>,
}

/// The smallest box around `points`.
fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), &p| {
            (a.min(p), b.max(p))
        })
}

/// The span of a leaf and light whose shadow rays walk the octree.
const WALK: (u32, u32) = (u32::MAX, u32::MAX);

impl Occluders {
    /// The lists of `tr`'s leaves for `emitters` and the directional lights towards `towards`.
    fn build(tr: &Transport<'_>, emitters: &[u32], towards: &[Vec3]) -> Self {
        let leaves = tr.octree.leaves();
        let lights = emitters.len() + towards.len();
        let tests = (leaves.len() as u64)
            .saturating_mul(lights as u64)
            .saturating_mul(tr.facets.len() as u64);
        if tests > MAX_OCCLUDER_TESTS {
            return Occluders::default();
        }
        let root = tr.octree.root();
        let tol = 1e-6 * (root.max - root.min).max_element();
        let mut out = Occluders {
            lights,
            spans: Vec::with_capacity(leaves.len() * lights),
            lists: Vec::new(),
        };
        let mut points: Vec<Vec3> = Vec::with_capacity(8 * MAX_SOURCE_BOXES + 3);
        let mut sources: Vec<Vec3> = Vec::with_capacity(8 * MAX_SOURCE_BOXES);
        for (i, leaf) in leaves.iter().enumerate() {
            let tris = tr.octree.leaf_triangles(i);
            if tris.is_empty() {
                // No point is shaded here; walk if one ever is.
                out.spans.extend(std::iter::repeat_n(WALK, lights));
                continue;
            }
            // Where shaded points of the leaf can be: on its triangles, inside it. Each
            // triangle's box clipped to the leaf (flat for an axis-aligned wall, so the wall's
            // own plane and its neighbours' separate), or the whole leaf for many triangles.
            sources.clear();
            let boxes: Vec<(Vec3, Vec3)> = if tris.len() <= MAX_SOURCE_BOXES {
                tris.iter()
                    .map(|&t| {
                        let (a, b) = bounds(&tr.facets[t as usize].triangle.v);
                        (a.max(leaf.bounds.min), b.min(leaf.bounds.max))
                    })
                    .collect()
            } else {
                vec![(leaf.bounds.min, leaf.bounds.max)]
            };
            for (lo, hi) in boxes {
                let (lo, hi) = (lo.min(hi), hi.max(lo));
                sources.extend((0..8).map(|i| {
                    Vec3::new(
                        if i & 1 == 0 { lo.x } else { hi.x },
                        if i & 2 == 0 { lo.y } else { hi.y },
                        if i & 4 == 0 { lo.z } else { hi.z },
                    )
                }));
            }
            for light in 0..lights {
                points.clear();
                points.extend_from_slice(&sources);
                let emitter = emitters.get(light).copied();
                if let Some(e) = emitter {
                    points.extend_from_slice(&tr.facets[e as usize].triangle.v);
                }
                let (bmin, bmax) = bounds(&points);
                let start = out.lists.len();
                let mut span = (start as u32, 0);
                for (t, f) in tr.facets.iter().enumerate() {
                    if Some(t as u32) == emitter {
                        continue; // a segment to a point of a flat emitter meets it at the end only
                    }
                    let side = |p: &Vec3| f.normal.dot(*p) - f.plane_offset;
                    let (lo_s, hi_s) = points
                        .iter()
                        .map(side)
                        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
                            (a.min(v), b.max(v))
                        });
                    let crosses = match emitter {
                        Some(_) => lo_s < -tol && hi_s > tol,
                        None => {
                            // The ray from p towards the light crosses the plane iff p lies on
                            // the side the light's direction leaves.
                            let k = f.normal.dot(towards[light - emitters.len()]);
                            (k > 0.0 && lo_s < -tol) || (k < 0.0 && hi_s > tol)
                        }
                    };
                    if !crosses {
                        continue;
                    }
                    let apart = match emitter {
                        Some(_) => {
                            let (tmin, tmax) = bounds(&f.triangle.v);
                            (tmin - tol).cmpgt(bmax).any() || (tmax + tol).cmplt(bmin).any()
                        }
                        // Seen along the light's direction, the triangle must overlap the
                        // leaf, and lie ahead of it.
                        None => {
                            let w = towards[light - emitters.len()];
                            let (u, v) = w.any_orthonormal_pair();
                            let frame = |p: &Vec3| Vec3::new(p.dot(u), p.dot(v), p.dot(w));
                            let seen: Vec<Vec3> = sources.iter().map(frame).collect();
                            let (cmin, cmax) = bounds(&seen);
                            let (tmin, tmax) = bounds(&f.triangle.v.map(|c| frame(&c)));
                            (tmin.x - tol > cmax.x)
                                || (tmax.x + tol < cmin.x)
                                || (tmin.y - tol > cmax.y)
                                || (tmax.y + tol < cmin.y)
                                || (tmax.z + tol < cmin.z)
                        }
                    };
                    if apart {
                        continue;
                    }
                    out.lists.push(t as u32);
                    if out.lists.len() - start > MAX_OCCLUDERS {
                        out.lists.truncate(start);
                        span = WALK;
                        break;
                    }
                }
                if span != WALK {
                    span.1 = out.lists.len() as u32;
                }
                out.spans.push(span);
            }
        }
        out
    }

    /// The possible occluders of `leaf` and `light`, or `None` where shadow rays walk.
    fn of(&self, leaf: usize, light: usize) -> Option<&[u32]> {
        let &(a, b) = self.spans.get(leaf * self.lights + light)?;
        ((a, b) != WALK).then(|| &self.lists[a as usize..b as usize])
    }

    /// How many (leaf, light) pairs have lists, and how many walk.
    #[must_use]
    pub fn coverage(&self) -> (usize, usize) {
        let walk = self.spans.iter().filter(|&&s| s == WALK).count();
        (self.spans.len() - walk, walk)
    }

    /// Bytes the lists take.
    #[must_use]
    pub fn bytes(&self) -> usize {
        self.spans.len() * 8 + self.lists.len() * 4
    }
}

impl DirectLight {
    /// The emitters of `tr` and the directional lights (travel direction, irradiance).
    #[must_use]
    pub fn new(tr: &Transport<'_>, directional: &[(Vec3, DVec3)]) -> Self {
        let emitters: Vec<u32> = (0..tr.facets.len() as u32)
            .filter(|&t| {
                let s = tr.reflectance.surface(tr.facets[t as usize].material);
                s.ke.max_element() > 0.0
            })
            .collect();
        let directional: Vec<(Vec3, DVec3)> = directional
            .iter()
            .map(|&(d, e)| (-d.normalize(), e))
            .collect();
        let towards: Vec<Vec3> = directional.iter().map(|&(w, _)| w).collect();
        DirectLight {
            occluders: Occluders::build(tr, &emitters, &towards),
            quads: emitter_quads(tr, &emitters),
            emitters,
            directional,
        }
    }

    /// The precomputed visibility ([`Occluders`]).
    #[must_use]
    pub fn occluders(&self) -> &Occluders {
        &self.occluders
    }

    /// The radiance that direct light reflects towards `to_eye` at `p` on triangle `tri`
    /// (in `leaf`), whose side facing the eye has unit normal `m`, and the direct irradiance
    /// on that side.
    #[must_use]
    pub fn reflected(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
        to_eye: Vec3,
    ) -> (DVec3, DVec3) {
        self.reflected_share(tr, leaf, tri, p, m, to_eye, StrataShare::WHOLE)
    }

    /// [`Self::reflected`] from the strata of each emitter that `share` gives this point, one
    /// of a pixel's eye rays: each estimate is scaled to the whole emitter, and the pixel's
    /// rays together take every stratum once.
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub(crate) fn reflected_share(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
        to_eye: Vec3,
        share: StrataShare,
    ) -> (DVec3, DVec3) {
        let material = tr.facets[tri as usize].material;
        let s = tr.reflectance.surface(material);
        let g = flat_side(tr, tri, m);
        let (mut l, mut irradiance) = (DVec3::ZERO, DVec3::ZERO);
        for (light, &e) in self.emitters.iter().enumerate() {
            if e == tri {
                continue;
            }
            let f = &tr.facets[e as usize];
            let ke = tr.reflectance.surface(f.material).ke;
            let c = centroid(&f.triangle);
            let area = f.triangle.area();
            if !in_front(f, p) {
                continue; // behind the emitting side
            }
            // Nothing in the leaf can hide the emitter and no lobe needs its directions: the
            // samples would all be seen, and the polygon formula is the answer alone.
            let leaf_clear = !s.is_glossy() && self.unblocked(tr, leaf, tri, light);
            if leaf_clear && !share.unoccluded {
                continue; // the pixel takes it once ([`Self::unoccluded`])
            }
            // Else the leaf's occluders of this emitter that can meet a segment from p to it;
            // none, on a diffuse point: the polygon formula alone too.
            let hull = if leaf_clear {
                None
            } else {
                self.occluders_between(tr, leaf, tri, p, &f.triangle, light)
            };
            if leaf_clear || (!s.is_glossy() && hull.as_ref().is_some_and(|h| h.len == 0)) {
                let e = unoccluded_irradiance(tr, f, p, m, g);
                l += s.kd / PI * e;
                irradiance += e;
                continue;
            }
            // Strata by the emitter's size seen from p (its side over the distance).
            let dist = (c - p).length().max(1e-9) as f64;
            let strata = ((STRATA_AT_UNIT_DISTANCE * area.sqrt() / dist).ceil() as usize)
                .clamp(MIN_STRATA, MAX_STRATA);
            // Every share must hold a stratum of the area's triangle of cells (`i + j < m`).
            let share = if 2 * (share.of - 1) < strata {
                share
            } else {
                StrataShare::WHOLE
            };
            // The stratified directions give visibility and the glossy lobe; the diffuse part
            // is scaled to the exact unoccluded irradiance (Lambert's polygon formula), so that
            // a receiver close to an emitter (a room's corner) is not under-sampled.
            let (mut seen, mut all) = (0.0f64, 0.0f64);
            let mut glossy = DVec3::ZERO;
            // Strata this point takes, of the `strata^2` (the solid-angle grid's cells or the
            // area's sub-triangles, a cell of the latter holding one or two).
            let mut taken = 0usize;
            let mut add = |wi: Vec3, r: f32, w: f64| {
                all += w;
                let seen_here = match &hull {
                    Some(h) => h.clear(tr, leaf, tri, p, wi, r),
                    None => self.visible(tr, leaf, tri, p, wi, r, light),
                };
                if seen_here {
                    seen += w;
                    glossy += tr.reflectance.glossy_brdf(material, to_eye, wi, m) * ke * w;
                }
            };
            let near = SphericalTriangle::new(p, &f.triangle.v)
                .filter(|st| st.solid_angle() > BY_SOLID_ANGLE_ABOVE);
            if let Some(st) = near {
                // Large seen from p: strata of equal solid angle, weight cos dOmega. By area,
                // the points next to p would weigh 1 / r^2: a glossy corner read 30% off.
                let d_omega = st.solid_angle() / (strata * strata) as f64;
                let (n, h) = (f.normal.as_dvec3(), (f.triangle.v[0] - p).dot(f.normal));
                let columns: [_; MAX_STRATA] = std::array::from_fn(|u| {
                    (u < strata).then(|| st.column((u as f64 + 0.5) / strata as f64))
                });
                for i in 0..strata * strata {
                    let (u, v) = (i % strata, i / strata);
                    let Some(column) = columns[u].filter(|_| share.takes(u, v)) else {
                        continue;
                    };
                    taken += 1;
                    let wi = column.at((v as f64 + 0.5) / strata as f64);
                    let (cos_e, cos_s) = (-wi.dot(n), wi.dot(m.as_dvec3()));
                    if cos_e <= 0.0 || cos_s <= 0.0 || wi.dot(g.as_dvec3()) <= 0.0 {
                        continue;
                    }
                    add(
                        wi.as_vec3(),
                        (f64::from(h) / wi.dot(n)) as f32,
                        cos_s * d_omega,
                    );
                }
            } else {
                let da = area / (strata * strata) as f64;
                for q in f.triangle.sub_centroids_where(strata, share.keep()) {
                    taken += 1;
                    let d = q - p;
                    let r2 = d.length_squared() as f64;
                    if r2 <= 0.0 {
                        continue;
                    }
                    let wi = d.normalize();
                    let cos_e = -(wi.dot(f.normal)) as f64;
                    let cos_s = wi.dot(m) as f64;
                    if cos_e <= 0.0 || cos_s <= 0.0 || wi.dot(g) <= 0.0 {
                        continue;
                    }
                    add(wi, r2.sqrt() as f32, cos_s * cos_e * da / r2);
                }
            }
            if all > 0.0 {
                let e = ke * (polygon_irradiance(&f.triangle.v, p, m, g) * seen / all);
                // The lobe's part from the strata taken, scaled to all of them.
                l += s.kd / PI * e + glossy * ((strata * strata) as f64 / taken as f64);
                irradiance += e;
            }
        }
        self.each_directional_seen(tr, leaf, tri, p, m, |wi, e| {
            l += tr.reflectance.brdf(material, to_eye, wi, m) * e;
            irradiance += e;
        });
        (l, irradiance)
    }

    /// Whether every light of a point on `tri` in `leaf` is an emitter nothing can hide (no
    /// directional light, no emitter with occluders there): its direct light is then
    /// [`Self::unoccluded`] alone.
    #[must_use]
    pub(crate) fn only_unoccluded(&self, tr: &Transport<'_>, leaf: usize, tri: u32) -> bool {
        self.directional.is_empty()
            && self
                .emitters
                .iter()
                .enumerate()
                .all(|(light, &e)| e == tri || self.unblocked(tr, leaf, tri, light))
    }

    /// Whether the unoccluded emitters' light at a diffuse point on `tri` in `leaf` is smooth
    /// across a disc of radius `r` about `p`: each such emitter lies farther than
    /// [`SMOOTH_AT`] times `r` from `p` (measured to its plane), so that the light there read
    /// at the disc's centre is its mean over the disc to a part in a thousand (the curvature
    /// of an emitter's irradiance is of order one over the square of its distance).
    #[must_use]
    pub(crate) fn unoccluded_smooth(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        r: f32,
    ) -> bool {
        self.emitters.iter().enumerate().all(|(light, &e)| {
            let f = &tr.facets[e as usize];
            let d = (p - f.triangle.v[0]).dot(f.normal);
            e == tri || d <= 0.0 || !self.unblocked(tr, leaf, tri, light) || d > SMOOTH_AT * r
        })
    }

    /// The part of [`Self::reflected`] that a diffuse point at `p` on `tri` (in `leaf`), unit
    /// normal `m`, takes from the emitters nothing can hide from the leaf's points of `tri`
    /// (the polygon formula alone): what the eye rays of a pixel that meet one triangle in one
    /// leaf share, evaluated once at their mean point, the rest of their direct light taken
    /// each with [`StrataShare::unoccluded`] false. Zero on a glossy surface (its emitters are
    /// all sampled per ray, for the lobe).
    #[must_use]
    pub(crate) fn unoccluded(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
    ) -> (DVec3, DVec3) {
        let s = tr.reflectance.surface(tr.facets[tri as usize].material);
        let g = flat_side(tr, tri, m);
        let mut irradiance = DVec3::ZERO;
        if s.is_glossy() {
            return (DVec3::ZERO, DVec3::ZERO);
        }
        let takes = |light: usize| {
            let e = self.emitters[light];
            e != tri && in_front(&tr.facets[e as usize], p) && self.unblocked(tr, leaf, tri, light)
        };
        let mut light = 0;
        while light < self.emitters.len() {
            let f = &tr.facets[self.emitters[light] as usize];
            // An emitter and the next that make one quad, both taken: Lambert's formula once
            // over the quad (the shared edge's terms cancel), as for the two apart.
            if let Some(quad) = self.quads.get(light).copied().flatten() {
                if takes(light) && takes(light + 1) {
                    let ke = tr.reflectance.surface(f.material).ke;
                    irradiance += ke * polygon_irradiance(&quad, p, m, g);
                    light += 2;
                    continue;
                }
            }
            if takes(light) {
                irradiance += unoccluded_irradiance(tr, f, p, m, g);
            }
            light += 1;
        }
        (s.kd / PI * irradiance, irradiance)
    }

    /// The direct irradiance at `p` on triangle `tri` (in `leaf`), on the side of unit normal
    /// `m`, estimated from one point of each emitter triangle, uniform by area and jittered by
    /// `seed`: the exact unoccluded irradiance (Lambert's polygon formula), less the point's
    /// one-sample estimate of it if the point is hidden; and every directional light, by its
    /// shadow ray. Unbiased, and exact where an emitter is wholly seen: what a final gather's
    /// many hits average ([`crate::shade::Gather`]).
    #[must_use]
    pub fn irradiance_sampled(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
        seed: u64,
    ) -> DVec3 {
        let mut irradiance = DVec3::ZERO;
        let g = flat_side(tr, tri, m);
        for (light, &emitter) in self.emitters.iter().enumerate() {
            if emitter == tri {
                continue;
            }
            let f = &tr.facets[emitter as usize];
            if (p - f.triangle.v[0]).dot(f.normal) <= 0.0 {
                continue; // behind the emitting side
            }
            // The unoccluded irradiance exactly, less what one uniform point of the emitter
            // says is hidden (the polygon formula as a control variate): exact where the
            // emitter is wholly seen, unbiased where it is partly hidden.
            let ke = tr.reflectance.surface(f.material).ke;
            let mut e = polygon_irradiance(&f.triangle.v, p, m, g);
            let z = mix(seed ^ mix(light as u64));
            let q = triangle_point(&f.triangle.v, unit(z), unit(mix(z)));
            let d = q - p;
            let r = d.length();
            if r > 0.0 {
                let w = d / r;
                let (cs, ce) = (w.dot(m) as f64, -w.dot(f.normal) as f64);
                let above = cs > 0.0 && ce > 0.0 && w.dot(g) > 0.0;
                if above && !self.visible(tr, leaf, tri, p, w, r, light) {
                    e -= f.triangle.area() * cs * ce / (r as f64 * r as f64);
                }
            }
            irradiance += ke * e;
        }
        self.each_directional_seen(tr, leaf, tri, p, m, |_, e| irradiance += e);
        irradiance
    }

    /// Calls `f(direction towards the light, irradiance on the side m)` for every directional
    /// light whose shadow ray from `p` (on `tri`, in `leaf`) is clear.
    fn each_directional_seen(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        m: Vec3,
        mut f: impl FnMut(Vec3, DVec3),
    ) {
        let g = flat_side(tr, tri, m);
        for (k, &(wi, e)) in self.directional.iter().enumerate() {
            let cos_s = wi.dot(m) as f64;
            let light = self.emitters.len() + k;
            let above = cos_s > 0.0 && wi.dot(g) > 0.0;
            if above && self.visible(tr, leaf, tri, p, wi, f32::INFINITY, light) {
                f(wi, e * cos_s);
            }
        }
    }

    /// The triangles of the leaf's occluders of emitter `light` (geometry `e`) that can meet a
    /// segment from `p` (on `tri`, in `leaf`) to a point of the emitter: those not wholly
    /// outside one face of the tetrahedron of `p` and the emitter (with a tolerance). `None`
    /// where the leaf keeps no list, or where more than [`HULL_OCCLUDERS`] remain (the list
    /// itself is then tested).
    fn occluders_between(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        e: &Triangle,
        light: usize,
    ) -> Option<Between> {
        let list = self
            .occluders
            .of(leaf, light)
            .filter(|_| tr.octree.leaf_holds(leaf, tri))?;
        let tol = 1e-4 * tr.octree.leaf(leaf).side();
        // Faces as (normal, a point on it, the sign of the inside).
        let [a, b, c] = e.v;
        let base = (b - a).cross(c - a);
        let faces = [
            (base, a, (p - a).dot(base)),
            ((a - p).cross(b - p), p, (c - p).dot((a - p).cross(b - p))),
            ((b - p).cross(c - p), p, (a - p).dot((b - p).cross(c - p))),
            ((c - p).cross(a - p), p, (b - p).dot((c - p).cross(a - p))),
        ];
        let mut out = Between {
            list: [0; HULL_OCCLUDERS],
            len: 0,
        };
        for &o in list {
            if o == tri {
                continue;
            }
            let v = &tr.facets[o as usize].triangle.v;
            let outside = faces.iter().any(|&(n, q, inside)| {
                let margin = tol * n.length();
                v.iter().all(|x| (x - q).dot(n) * inside.signum() < -margin)
            });
            if !outside {
                if out.len == HULL_OCCLUDERS {
                    return None;
                }
                out.list[out.len] = o;
                out.len += 1;
            }
        }
        Some(out)
    }

    /// Whether no triangle can lie between `light` and the points of `tri` in `leaf` (its
    /// list of occluders is empty): every shadow ray [`Self::visible`] tests is clear.
    fn unblocked(&self, tr: &Transport<'_>, leaf: usize, tri: u32, light: usize) -> bool {
        self.occluders
            .of(leaf, light)
            .is_some_and(|list| list.is_empty())
            && tr.octree.leaf_holds(leaf, tri)
    }

    /// Whether the segment from `p` (on `tri`, in `leaf`) along unit `dir` for `length`
    /// metres (to the root cube's boundary when infinite) towards `light` meets no triangle:
    /// tested against the leaf's possible occluders of that light, or by walking the octree
    /// where there are too many. Hits within `1e-5` of the leaf's side of either end do not
    /// count (the walk's tolerance).
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub fn visible(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        dir: Vec3,
        length: f32,
        light: usize,
    ) -> bool {
        // The lists bound the points on the leaf's own triangles.
        let listed = || tr.octree.leaf_holds(leaf, tri);
        match self.occluders.of(leaf, light).filter(|_| listed()) {
            Some(list) => {
                let eps = 1e-5 * tr.octree.leaf(leaf).side();
                let ray = WatertightRay::new(&Ray::new(p, dir));
                !list.iter().any(|&c| {
                    c != tri
                        && ray
                            .intersect(&tr.facets[c as usize].triangle, eps, length - eps)
                            .is_some()
                })
            }
            None => self.visible_by_walk(tr, leaf, tri, p, dir, length, light),
        }
    }

    /// [`Self::visible`] by walking the octree, never the lists: what the lists must agree
    /// with (for tests).
    #[doc(hidden)]
    #[must_use]
    #[allow(clippy::too_many_arguments)]
    pub fn visible_by_walk(
        &self,
        tr: &Transport<'_>,
        leaf: usize,
        tri: u32,
        p: Vec3,
        dir: Vec3,
        length: f32,
        light: usize,
    ) -> bool {
        let target = self.emitters.get(light).copied();
        tr.walk_segment(leaf, p, dir, length, Some(tri), target) != SegmentEnd::Blocked
    }
}

/// The flat normal of triangle `tri` on the side of (shading) normal `m`: light is counted
/// only from above both ([`crate::normals::facing`]).
fn flat_side(tr: &Transport<'_>, tri: u32, m: Vec3) -> Vec3 {
    let n = tr.facets[tri as usize].normal;
    if n.dot(m) >= 0.0 {
        n
    } else {
        -n
    }
}

/// The centroid of `t`.
fn centroid(t: &Triangle) -> Vec3 {
    (t.v[0] + t.v[1] + t.v[2]) / 3.0
}

/// Whether `p` lies on the emitting side of emitter `f` (tested at its centroid).
fn in_front(f: &crate::balance::Facet, p: Vec3) -> bool {
    (p - centroid(&f.triangle)).dot(f.normal) > 0.0
}

/// The irradiance at `p` (shading normal `m`, flat normal `g` on its side) from emitter `f`
/// wholly seen: its radiance times Lambert's formula.
fn unoccluded_irradiance(
    tr: &Transport<'_>,
    f: &crate::balance::Facet,
    p: Vec3,
    m: Vec3,
    g: Vec3,
) -> DVec3 {
    tr.reflectance.surface(f.material).ke * polygon_irradiance(&f.triangle.v, p, m, g)
}

/// Polygon `poly` clipped to the half-space `x . m >= 0` (corners relative to the plane's
/// point): at most 6 corners, a quad clipped by two planes.
fn clip(poly: &[DVec3], m: DVec3) -> ([DVec3; 6], usize) {
    crate::geometry::clip_convex(poly, |x| x.dot(m), |a, b, t| a + (b - a) * t)
}

/// Per emitter (index into `emitters`), the corners of the convex quad it makes with the next
/// emitter, where the two share an edge, lie in one plane facing one way, are of one material
/// and their union is convex: an area light's two halves, whose light [`polygon_irradiance`]
/// then takes over four edges instead of six. `None` elsewhere.
fn emitter_quads(tr: &Transport<'_>, emitters: &[u32]) -> Vec<Option<[Vec3; 4]>> {
    let mut out = vec![None; emitters.len()];
    for (i, pair) in emitters.windows(2).enumerate() {
        let (f, h) = (&tr.facets[pair[0] as usize], &tr.facets[pair[1] as usize]);
        let size = f.triangle.area().max(h.triangle.area()).sqrt() as f32;
        let coplanar = f.material == h.material
            && f.normal.dot(h.normal) > 1.0 - 1e-6
            && h.triangle
                .v
                .iter()
                .all(|&v| (v - f.triangle.v[0]).dot(f.normal).abs() <= 1e-6 * size);
        if coplanar {
            out[i] = quad_of(&f.triangle.v, &h.triangle.v, f.normal);
        }
    }
    out
}

/// The convex quad two triangles sharing an edge make (corners in order, counter-clockwise
/// about `n` as `a`'s are), or `None` where they share no edge or the quad is not convex.
fn quad_of(a: &[Vec3; 3], b: &[Vec3; 3], n: Vec3) -> Option<[Vec3; 4]> {
    // The corner of `a` not on the shared edge, and the one of `b`.
    let shared = |v: Vec3, t: &[Vec3; 3]| t.contains(&v);
    let lone_a = (0..3).filter(|&k| !shared(a[k], b)).collect::<Vec<_>>();
    let lone_b = b.iter().copied().find(|&v| !shared(v, a))?;
    let &[k] = lone_a.as_slice() else {
        return None;
    };
    // a[k], a[k+1], (b's lone corner between a[k+1] and a[k+2]), a[k+2].
    let quad = [a[k], a[(k + 1) % 3], lone_b, a[(k + 2) % 3]];
    let orient = (a[1] - a[0]).cross(a[2] - a[0]).dot(n).signum();
    let convex = (0..4).all(|j| {
        let (p, q, r) = (quad[j], quad[(j + 1) % 4], quad[(j + 2) % 4]);
        (q - p).cross(r - q).dot(n) * orient > 0.0
    });
    convex.then_some(quad)
}

/// The irradiance at `p` (unit normal `m`) from a polygon of unit radiance, unoccluded:
/// Lambert's formula, `1/2 sum_k angle_k (g_k . m)` over the edges of the polygon clipped to the
/// half-space above `p`, and, where the flat normal `g` of the receiver differs from its
/// shading normal `m`, to the half-space above the flat surface too.
fn polygon_irradiance<const N: usize>(v: &[Vec3; N], p: Vec3, m: Vec3, g: Vec3) -> f64 {
    let rel = v.map(|q| (q - p).as_dvec3());
    let md = m.as_dvec3();
    // Wholly above the plane (most pixels' emitters): the clip would copy the corners as
    // they are.
    if g == m && rel.iter().all(|q| q.dot(md) >= 0.0) {
        return lambert(&rel, md);
    }
    let (poly, len) = clip(&rel, md);
    let (poly, len) = if g == m {
        (poly, len)
    } else {
        clip(&poly[..len], g.as_dvec3())
    };
    lambert(&poly[..len], md)
}

/// Lambert's formula over the corners `poly` (relative to the receiver, all above its plane)
/// for unit normal `m`: `1/2 |sum_k angle_k (g_k . m)|`.
fn lambert(poly: &[DVec3], m: DVec3) -> f64 {
    let len = poly.len();
    if len < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for k in 0..len {
        let (a, b) = (poly[k], poly[(k + 1) % len]);
        // The edge's angle and the unit normal of its plane through p: the angle and the
        // direction need no unit corners (both parts of the angle scale by |a| |b|).
        let c = a.cross(b);
        let s = c.length();
        let scale = a.length_squared() * b.length_squared();
        if s * s < 1e-30 * scale || scale < 1e-24 {
            continue;
        }
        sum += edge_angle(s, a.dot(b)) * (c.dot(m) / s);
    }
    0.5 * sum.abs()
}

/// `atan2(s, c)` for `s >= 0` (not both zero): the angle, in `[0, pi]`, whose sine and cosine
/// are in the ratio `s : c`. One division and a polynomial, within `3e-14` of it relatively:
/// the edge term of Lambert's formula, four or more a pixel, where libm's `atan2` was a seventh
/// of a view's time.
fn edge_angle(s: f64, c: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    // tan(pi / 8): beyond it the argument is moved by pi / 4, `atan r = pi/4 + atan z` with
    // `z = (r - 1) / (r + 1)`, so that `|z| <= tan(pi / 8)`.
    const TAN_PI_8: f64 = 0.414_213_562_373_095_03;
    // atan(z) / z as a polynomial in z^2 on [0, tan^2(pi / 8)], fitted at Chebyshev nodes
    // (largest relative error 2.7e-14).
    const P: [f64; 9] = [
        0.999_999_999_999_973_8,
        -0.333_333_333_309_078_3,
        0.199_999_996_174_003_1,
        -0.142_856_909_896_088_26,
        0.111_103_976_788_093_61,
        -0.090_785_460_767_686_87,
        0.075_647_481_470_399_4,
        -0.058_782_075_448_358_16,
        0.030_715_879_739_714_493,
    ];
    let b = c.abs();
    // The smaller over the larger: r in [0, 1], and whether the angle is measured from pi/2.
    let (num, den, from_half) = if s <= b { (s, b, false) } else { (b, s, true) };
    let (z, base) = if num <= TAN_PI_8 * den {
        (num / den, 0.0)
    } else {
        ((num - den) / (num + den), FRAC_PI_4)
    };
    // Estrin's scheme: the polynomial in w in three levels of independent products, not a
    // chain of nine (the edges' latency, not their count, bounded the loop).
    let w = z * z;
    let (w2, w4) = (w * w, w * w * (w * w));
    let pairs = [
        P[0] + P[1] * w,
        P[2] + P[3] * w,
        P[4] + P[5] * w,
        P[6] + P[7] * w,
    ];
    let poly = (pairs[0] + pairs[1] * w2) + (pairs[2] + pairs[3] * w2) * w4 + P[8] * (w4 * w4);
    let t = base + z * poly;
    let t = if from_half { FRAC_PI_2 - t } else { t };
    if c < 0.0 {
        PI - t
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Triangle;

    /// The edge angle is libm's `atan2` to within 5e-14 relatively, over the whole half
    /// circle and the magnitudes of a scene's corners, both ends of each branch included.
    #[test]
    fn the_edge_angle_is_atan2() {
        let check = |s: f64, c: f64| {
            let (got, want) = (edge_angle(s, c), s.atan2(c));
            let err = (got - want).abs() / want.abs().max(1e-300);
            assert!(err < 5e-14, "atan2({s}, {c}): {got} vs {want}");
        };
        for k in 0..=20_000 {
            let a = std::f64::consts::PI * f64::from(k) / 20_000.0;
            for r in [1e-6, 1e-3, 1.0, 37.0, 1e4] {
                check(r * a.sin().abs(), r * a.cos());
            }
        }
        for (s, c) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 0.0),
            (1e-12, 1.0),
            (1.0, 1e-12),
        ] {
            check(s, c);
        }
        let t = 0.414_213_562_373_095_03;
        for (s, c) in [
            (t, 1.0),
            (1.0, t),
            (t, -1.0),
            (1.0, -t),
            (1.0, 1.0),
            (1.0, -1.0),
        ] {
            check(s, c);
        }
    }

    #[test]
    fn the_polygon_formula_counts_only_light_above_both_normals() {
        // A receiver at the origin, flat normal +y, shaded with a normal tilted 30 degrees to
        // +x; an emitter that straddles the flat plane on the +x side.
        let g = Vec3::Y;
        let m = Vec3::new(0.5, 0.75f32.sqrt(), 0.0);
        let t = Triangle::new(
            Vec3::new(1.0, -0.5, -0.6),
            Vec3::new(0.4, 0.8, 0.1),
            Vec3::new(1.2, 0.6, 0.7),
        );
        let e = polygon_irradiance(&t.v, Vec3::ZERO, m, g);
        // Independently: midpoints of a fine subdivision of the emitter, cos_m cos_e / r^2 dA
        // where the direction is above both planes.
        let k = 400;
        let n = t.normal();
        let (mut sum, da) = (0.0f64, t.area() / (k * k) as f64);
        for q in t.sub_centroids_where(k, |_, _| true) {
            let r2 = q.length_squared() as f64;
            let w = q.normalize();
            let (cm, cg, ce) = (w.dot(m), w.dot(g), w.dot(n).abs());
            if cm > 0.0 && cg > 0.0 {
                sum += f64::from(cm) * f64::from(ce) * da / r2;
            }
        }
        assert!((e - sum).abs() < 2e-3 * sum, "formula {e}, sum {sum}");
        // Clipped by the flat plane it is less than by the shading plane alone.
        assert!(polygon_irradiance(&t.v, Vec3::ZERO, m, m) > e * 1.05);
    }

    #[test]
    fn the_eye_rays_of_a_pixel_share_every_stratum_of_an_emitter_once() {
        let t = Triangle::new(
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.2, 0.0, 0.9),
        );
        for strata in [MIN_STRATA, 9, MAX_STRATA] {
            let all: Vec<Vec3> = t.sub_centroids(strata).collect();
            // The largest share the shading allows for this many strata.
            for of in (1..=16).filter(|&of| 2 * (of - 1) < strata) {
                let shares = (0..of * of).map(|k| StrataShare {
                    unoccluded: true,
                    of,
                    cell: (k % of, k / of),
                });
                let (mut grid, mut area) = (vec![0; strata * strata], Vec::new());
                for share in shares {
                    let mine: Vec<Vec3> = t.sub_centroids_where(strata, share.keep()).collect();
                    assert!(
                        !mine.is_empty(),
                        "{strata} strata, {of}: {share:?} takes none"
                    );
                    area.extend(mine);
                    for (i, n) in grid.iter_mut().enumerate() {
                        *n += usize::from(share.takes(i % strata, i / strata));
                    }
                }
                assert!(grid.iter().all(|&n| n == 1), "{strata}, {of}: {grid:?}");
                let key = |p: &Vec3| p.to_array().map(f32::to_bits);
                let mut a: Vec<_> = area.iter().map(key).collect();
                let mut b: Vec<_> = all.iter().map(key).collect();
                a.sort_unstable();
                b.sort_unstable();
                assert_eq!(a, b, "{strata} strata, {of} a side");
            }
        }
    }

    #[test]
    fn polygon_formula_matches_a_disc_like_limit_and_a_half_space() {
        // A huge triangle covering the whole plane above p: irradiance pi (radiance 1).
        let big = [
            Vec3::new(-1e4, 1.0, -1e4),
            Vec3::new(1e4, 1.0, -1e4),
            Vec3::new(0.0, 1.0, 2e4),
        ];
        let e = polygon_irradiance(&big, Vec3::ZERO, Vec3::Y, Vec3::Y);
        assert!((e - PI).abs() < 1e-3, "{e}");
        // A small triangle of area a at distance h straight above: about a / h^2.
        let a = 1e-4f32;
        let s = (2.0 * a).sqrt();
        let small = [
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(s, 1.0, 0.0),
            Vec3::new(0.0, 1.0, s),
        ];
        let e = polygon_irradiance(&small, Vec3::ZERO, Vec3::Y, Vec3::Y);
        assert!((e - a as f64).abs() < 1e-3 * a as f64, "{e}");
        // Below the horizon: nothing.
        let below = big.map(|v| Vec3::new(v.x, -1.0, v.z));
        assert_eq!(
            polygon_irradiance(&below, Vec3::ZERO, Vec3::Y, Vec3::Y),
            0.0
        );
    }
}

#[cfg(test)]
mod between_tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// Every triangle that hides a point of the Cornell box's lamp from a surface point is
    /// among the point's occluders between them ([`DirectLight::occluders_between`]): tested
    /// by every triangle of the scene on random segments, and the segments the list calls
    /// clear are clear.
    #[test]
    fn the_occluders_between_a_point_and_an_emitter_hold_every_blocker() {
        let scene = scenes::cornell_box();
        let solver =
            Solver::new(&scene, SolveOptions::default().with_max_balances(Some(0))).unwrap();
        let tr = solver.transport();
        let direct = DirectLight::new(&tr, &[]);
        let mut z = 17u64;
        let mut next = || {
            z = mix(z);
            unit(z)
        };
        let (mut checked, mut narrowed) = (0, 0);
        for (light, &e) in direct.emitters.iter().enumerate() {
            let et = tr.facets[e as usize].triangle;
            for tri in 0..tr.facets.len() as u32 {
                let t = tr.facets[tri as usize].triangle;
                for _ in 0..20 {
                    let p = triangle_point(&t.v, next(), next());
                    let leaf = tr.octree.locate(p, t.normal());
                    if !tr.octree.leaf_holds(leaf, tri) {
                        continue;
                    }
                    let Some(between) = direct.occluders_between(&tr, leaf, tri, p, &et, light)
                    else {
                        continue;
                    };
                    let full = direct.occluders.of(leaf, light).map_or(0, <[u32]>::len);
                    narrowed += usize::from(between.len < full);
                    for _ in 0..8 {
                        let q = triangle_point(&et.v, next(), next());
                        let (d, r) = ((q - p).normalize(), (q - p).length());
                        let eps = 1e-5 * tr.octree.leaf(leaf).side();
                        let ray = Ray::new(p, d);
                        let blocker = (0..tr.facets.len() as u32).find(|&c| {
                            c != tri
                                && c != e
                                && tr.facets[c as usize]
                                    .triangle
                                    .intersect(&ray, eps, r - eps)
                                    .is_some()
                        });
                        if let Some(b) = blocker {
                            assert!(
                                between.list[..between.len].contains(&b),
                                "triangle {b} hides the lamp from {p} on {tri} but is not kept"
                            );
                        }
                        assert_eq!(between.clear(&tr, leaf, tri, p, d, r), blocker.is_none());
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 1000, "{checked} segments");
        assert!(narrowed > 0, "the tetrahedron never narrowed a list");
    }
}

#[cfg(test)]
mod quad_tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// Scene 2's light and the Cornell box's lamp are each two triangles that make one convex
    /// quad, and the unoccluded light read over the quad is the sum over its two triangles,
    /// to 1e-12 of it, at random points of every diffuse triangle of both scenes (few in the
    /// Cornell box: the blocks leave the lamp wholly seen from few leaves).
    #[test]
    fn an_area_light_s_two_halves_light_as_one_quad() {
        for (scene, lit) in [(scenes::scene2(), 300), (scenes::cornell_box(), 5)] {
            let options = SolveOptions::default().with_max_depth(3).with_sexels(2);
            let solver = Solver::new(&scene, options).unwrap();
            let tr = solver.transport();
            let direct = DirectLight::new(&tr, &[]);
            let quads = direct.quads.iter().flatten().count();
            assert_eq!(quads, 1, "{}: {:?}", scene.name, direct.emitters);
            let (mut points, mut worst) = (0, 0.0f64);
            for (tri, f) in tr.facets.iter().enumerate() {
                let tri = tri as u32;
                if tr.reflectance.surface(f.material).ke.max_element() > 0.0 {
                    continue;
                }
                for k in 0..32u64 {
                    let z = mix(u64::from(tri) << 8 | k);
                    let p = triangle_point(&f.triangle.v, unit(z), unit(mix(z)));
                    let leaf = tr.octree.locate(p, f.normal);
                    if !tr.octree.leaf_holds(leaf, tri) {
                        continue;
                    }
                    let (_, merged) = direct.unoccluded(&tr, leaf, tri, p, f.normal);
                    let apart = DirectLight {
                        quads: vec![None; direct.emitters.len()],
                        ..direct.clone()
                    };
                    let (_, each) = apart.unoccluded(&tr, leaf, tri, p, f.normal);
                    let d = (merged - each).abs().max_element() / each.max_element().max(1e-30);
                    worst = worst.max(d);
                    points += usize::from(each.max_element() > 0.0);
                }
            }
            assert!(points > lit, "{}: {points} lit points", scene.name);
            assert!(worst < 1e-12, "{}: worst {worst:e}", scene.name);
        }
    }

    #[test]
    fn two_triangles_make_a_quad_only_when_convex_and_sharing_an_edge() {
        let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y);
        let q = quad_of(&[a, b, c], &[a, c, d], Vec3::Z).unwrap();
        assert_eq!(q.iter().filter(|v| [a, b, c, d].contains(v)).count(), 4);
        // A dart: the fourth corner pulled inside the triangle's side.
        let dart = Vec3::new(0.6, 0.4, 0.0);
        assert!(quad_of(&[a, b, c], &[a, c, dart], Vec3::Z).is_none());
        // No shared edge.
        assert!(quad_of(
            &[a, b, c],
            &[d, Vec3::splat(2.0), Vec3::new(0.0, 2.0, 0.0)],
            Vec3::Z
        )
        .is_none());
    }
}
