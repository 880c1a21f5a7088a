//! Shading (paper Figure 3b, docs/design.md section 6): eye rays, `RayIntersect`, `FindHitSexel`,
//! `ShineBeam`, and the light update buffer (LUB) they write.
//!
//! Owns the view-dependent half of FIAT. Reads the balanced light field (accumulated power per
//! beam, plus the intra-cell light the solver recorded) and never writes it, so a solved scene
//! can be shaded from any camera without balancing again.

use crate::balance::Transport;
use crate::camera::Camera;
use crate::direct::{DirectLight, StrataShare};
use crate::error::{FiatError, Result};
use crate::field::sexel;
use crate::gather_cache::GatherCache;
use crate::geometry::Ray;
use crate::held::HeldCells;
use crate::intra::{IntraKey, IntraLight};
use crate::intra_reach::IntraReach;
use crate::normals::VertexNormals;
use crate::octree::Exit;
use crate::raster::EyeRaster;
use crate::reflectance::mirror;
use crate::sampling::{cosine_direction, jittered, lobe_direction, mix, JitterCell};
use crate::surface::SurfaceLight;
use glam::{DVec3, Vec3};
use rustc_hash::FxHashMap as HashMap;
use std::f64::consts::PI;
use std::sync::{Arc, OnceLock};

/// How the power of beams is read at a point of a sexel (paper section 10, reconstruction).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Reconstruction {
    /// The beam of the sexel that contains the point: blocky, one constant per sexel.
    Nearest,
    /// Bilinear interpolation between the centres of the four nearest sexels of the face, held
    /// constant beyond the outer centres. The interpolant's integral over the face equals the
    /// sum of the sexels (in 1D: `h (v0/2 + sum (vi + vi+1)/2 + vn/2) = h sum vi`), so it
    /// moves light but conserves it. The default: smoother, and closer to a reference (the
    /// reconstruction test measures both).
    #[default]
    Bilinear,
}

impl Reconstruction {
    /// Every mode, in the order `--help` lists them.
    pub const ALL: [Reconstruction; 2] = [Reconstruction::Bilinear, Reconstruction::Nearest];

    /// The name used on command lines and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Reconstruction::Nearest => "nearest",
            Reconstruction::Bilinear => "bilinear",
        }
    }
}

impl std::fmt::Display for Reconstruction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Reconstruction {
    type Err = crate::FiatError;

    /// Parses a [`Reconstruction::name`]: `nearest` or `bilinear`.
    fn from_str(s: &str) -> Result<Self> {
        Reconstruction::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| crate::FiatError::InvalidOption {
                field: "reconstruction",
                value: s.to_owned(),
                bound: "must be bilinear or nearest".to_owned(),
            })
    }
}

/// The light update buffer: linear radiance, W/(m^2 sr), per pixel, row-major from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Lub {
    width: u32,
    height: u32,
    pixels: Vec<Vec3>,
}

impl Lub {
    /// A black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Lub {
            width,
            height,
            pixels: vec![Vec3::ZERO; width as usize * height as usize],
        }
    }

    /// Bytes a LUB of `width x height` holds (for [`crate::limits::MemoryPlan`]).
    #[must_use]
    pub fn bytes_for(width: u32, height: u32) -> u64 {
        u64::from(width) * u64::from(height) * std::mem::size_of::<Vec3>() as u64
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Radiance of pixel (x, y).
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        self.pixels[(y * self.width + x) as usize]
    }

    /// All pixels, row-major.
    #[must_use]
    pub fn pixels(&self) -> &[Vec3] {
        &self.pixels
    }

    /// All pixels, mutably (strategies that shade in parallel split this).
    pub fn pixels_mut(&mut self) -> &mut [Vec3] {
        &mut self.pixels
    }
}

/// How shading reads the light that beams bring to a visible point.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Gather {
    /// The paper's `ShadeCell`, `FindHitSexel` + `ShineBeam`: every direction's beam read as a
    /// uniform flux over its sexel. Reads dark where a triangle cuts a cell's side face (light
    /// passes only part of the sexel): the closed furnace at depth 3 by 3.3%. Named `beams`
    /// (`sexels`, its earlier name, is still read).
    #[serde(alias = "sexels")]
    Beams,
    /// The power the beams deposited on the triangle, replayed along the balancer's own rays
    /// ([`crate::surface`]): the irradiance integrates to what the budget booked. Glossy
    /// surfaces keep the sexels' directional distribution, scaled to that irradiance.
    Surface,
    /// A final gather: a point's bounced light arrives along rays to the surfaces it sees
    /// (cosine distributed, and as many again from a glossy lobe, combined by the balance
    /// heuristic; [`ShadeOptions::gather_rays`]), whose outgoing light is read as
    /// [`Gather::Surface`] reads it: direct light exact, bounced light from their surface
    /// light. Light that bounced once reaches the point along exact rays instead of through
    /// sexels and directions: the near-field transfer between surfaces a sexel or two apart
    /// (a block standing on a lit floor) and the cell-sized steps of the surface light, at the
    /// cost of the rays and some noise.
    Final,
    /// [`Gather::Final`]'s bounced irradiance gathered once per light at a lattice of sexel
    /// spacing on every triangle ([`ShadeOptions::cache_rays`] rays a point) and interpolated
    /// between ([`crate::gather_cache`]), for the diffuse part of the reflection; a glossy
    /// surface's lobe, which depends on the eye, gathered per pixel along the lobe's rays
    /// alone; direct light exact per eye ray as always. The gather rays' diffuse hits read
    /// the direct light they reflect from a second lattice of the same spacing, of exact
    /// stratified direct light (one evaluation a lattice point instead of one a ray): light
    /// that has bounced once, blurred by at most a lattice spacing where a shadow's edge
    /// crosses the hit's triangle. Every view after the first reads the lattices back: a tenth
    /// of the final gather's cost a view or less, and no grain, at the price of the lattice's
    /// resolution. The default.
    #[default]
    Cached,
}

impl Gather {
    /// Every mode, in the order `--help` lists them.
    pub const ALL: [Gather; 4] = [
        Gather::Cached,
        Gather::Final,
        Gather::Surface,
        Gather::Beams,
    ];

    /// The name used on command lines and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Gather::Beams => "beams",
            Gather::Surface => "surface",
            Gather::Final => "final",
            Gather::Cached => "cached",
        }
    }

    /// Whether a point's reading depends on the light of other cells than its own (the final
    /// gather's rays): re-shading only the cells whose light changed is then not enough.
    #[must_use]
    pub fn reads_other_cells(self) -> bool {
        matches!(self, Gather::Final | Gather::Cached)
    }
}

impl std::fmt::Display for Gather {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Gather {
    type Err = crate::FiatError;

    /// Parses a [`Gather::name`]: `cached`, `final`, `surface` or `beams` (or `sexels`, the earlier
    /// name of `beams`).
    fn from_str(s: &str) -> Result<Self> {
        let s = if s == "sexels" { "beams" } else { s };
        Gather::ALL
            .into_iter()
            .find(|g| g.name() == s)
            .ok_or_else(|| crate::FiatError::InvalidOption {
                field: "gather",
                value: s.to_owned(),
                bound: "must be cached, final, surface or beams".to_owned(),
            })
    }
}

/// One solve's light, as shading reads it: both beam arrays and the intra-cell light.
#[derive(Clone, Copy, Debug)]
pub struct FieldView<'a> {
    /// Pending power per beam.
    pub pending: &'a [Vec3],
    /// Balanced power per beam.
    pub gathered: &'a [Vec3],
    /// Intra-cell light per (leaf, bin).
    pub intra: &'a IntraLight,
    /// Which cells the arrays hold, packed ([`HeldCells`]); `None`: every beam, in the
    /// layout's order. A beam of a cell not held reads as dark.
    pub held: Option<&'a HeldCells>,
}

impl FieldView<'_> {
    /// The (balanced, pending) power of beam `k` (a field index).
    #[inline]
    #[must_use]
    pub fn beam(&self, k: usize) -> (Vec3, Vec3) {
        match self.held {
            None => (self.gathered[k], self.pending[k]),
            Some(h) => h.index(k).map_or((Vec3::ZERO, Vec3::ZERO), |i| {
                (self.gathered[i], self.pending[i])
            }),
        }
    }
}

/// The table of [`IntraReach`] that the views of one light share, built by the first that
/// needs it.
pub type SharedReach = Arc<std::sync::OnceLock<IntraReach>>;

/// What shading reads: the kernels' scene data, the solve's light, its first flight (the same
/// scene solved black, [`crate::Solver::first_flight`]), the light sources, and the surface
/// light replayed from the beams that have bounced at least once.
#[derive(Clone, Debug)]
pub struct LightView<'a> {
    /// Scene data.
    pub transport: Transport<'a>,
    /// The solve's light.
    pub field: FieldView<'a>,
    /// Its first flight, if known: [`Gather::Surface`] and [`Gather::Final`] subtract it and
    /// add direct light.
    pub first: Option<FieldView<'a>>,
    /// The light sources, for direct light (view and light independent: shared between views).
    pub direct: Arc<DirectLight>,
    /// The bounced beams' power on each triangle side and leaf ([`Gather::Surface`]), shared
    /// between views of the same light.
    pub surface: Arc<SurfaceLight>,
    /// The bounced intra-cell irradiance per (leaf, triangle, back side), for the final
    /// gather's hits.
    intra_irradiance: Arc<HashMap<PieceKey, DVec3>>,
    /// Where each directional bin of intra-cell light can arrive on its part: glossy
    /// reflections read a bin only there ([`IntraReach`]). Built on first use, shared between
    /// views of the same light.
    reach: SharedReach,
    /// The lattices of [`Gather::Cached`], shared between views of the same light.
    cache: Arc<GatherCache>,
    /// The scene's vertex normals: direct light and the gathers shade with them
    /// ([`crate::normals::facing`]); the field is read on the flat triangles.
    normals: Arc<VertexNormals>,
}

impl<'a> LightView<'a> {
    /// A view of `field` (and its first flight `first`) as they are now, with the directional
    /// lights (travel direction, irradiance); replays the bounced beams into the surface light.
    #[must_use]
    pub fn new(
        transport: Transport<'a>,
        field: FieldView<'a>,
        first: Option<FieldView<'a>>,
        directional: &[(Vec3, DVec3)],
    ) -> Self {
        let direct = Arc::new(DirectLight::new(&transport, directional));
        Self::with_direct(transport, field, first, direct, None)
    }

    /// [`LightView::new`] with the light sources' precomputed visibility `direct`, and the
    /// surface light `surface` if it was replayed already from this same light.
    #[must_use]
    pub fn with_direct(
        transport: Transport<'a>,
        field: FieldView<'a>,
        first: Option<FieldView<'a>>,
        direct: Arc<DirectLight>,
        surface: Option<Arc<SurfaceLight>>,
    ) -> Self {
        let mut view = LightView {
            transport,
            field,
            first,
            direct,
            surface: Arc::new(SurfaceLight::default()),
            intra_irradiance: Arc::default(),
            reach: Arc::default(),
            cache: Arc::default(),
            normals: Arc::default(),
        };
        view.intra_irradiance = Arc::new(intra_irradiance(&view));
        view.surface = surface.unwrap_or_else(|| {
            Arc::new(SurfaceLight::build(
                &transport,
                |k| view.beam(k, true),
                transport.layout.sexels(),
            ))
        });
        view
    }

    /// This view shading with the vertex normals `normals` (by triangle index, as the
    /// scene's: [`crate::Scene::vertex_normals`]); a new view shades flat.
    #[must_use]
    pub fn with_normals(mut self, normals: Arc<VertexNormals>) -> Self {
        self.normals = normals;
        self
    }

    /// This view with the table of intra-cell light's reach of an earlier view of the same
    /// light.
    #[must_use]
    pub(crate) fn with_reach(mut self, reach: SharedReach) -> Self {
        self.reach = reach;
        self
    }

    /// The table of where the intra-cell light arrives, shared or still to build.
    #[must_use]
    pub(crate) fn shared_reach(&self) -> &SharedReach {
        &self.reach
    }

    /// Where each directional bin of intra-cell light arrives ([`IntraReach`]), built on
    /// first use.
    #[must_use]
    pub fn reach(&self) -> &IntraReach {
        self.reach
            .get_or_init(|| IntraReach::build(&self.transport, self.field.intra))
    }

    /// This view with the lattices `cache` of an earlier view of the same light.
    #[must_use]
    pub(crate) fn with_cache(mut self, cache: Arc<GatherCache>) -> Self {
        self.cache = cache;
        self
    }

    /// The lattices of [`Gather::Cached`] this view fills and reads.
    #[must_use]
    pub fn gather_cache(&self) -> &Arc<GatherCache> {
        &self.cache
    }

    /// The accumulated power (balanced + pending) of beam `k`; with `bounced`, less its first
    /// flight when that is known.
    #[inline]
    #[must_use]
    pub fn beam(&self, k: usize, bounced: bool) -> Vec3 {
        let (g, p) = self.field.beam(k);
        let all = g + p;
        match (&self.first, bounced) {
            (Some(f), true) => {
                let (fg, fp) = f.beam(k);
                all - fg - fp
            }
            _ => all,
        }
    }

    /// Whether shading in `mode` adds direct light and reads only bounced light from the field:
    /// the surface gather, and every gather once the emitters' first flight was shot (the
    /// beams hold no direct light of theirs to read).
    #[must_use]
    pub fn splits_direct(&self, mode: Gather) -> bool {
        self.first.is_some() && (mode != Gather::Beams || self.transport.config.shot_emission)
    }
}

/// The slots of the cells whose beams shading under `mode` reads one beam at a time: under
/// [`Gather::Beams`] every cell's, under the other gathers those of the cells that hold a
/// glossy triangle (its lobe reads the beams' directions). Every other read of the field is
/// the surface light, a sum over beams ([`SurfaceLight::build`]). What a process of a
/// distributed solve gathers to shade ([`HeldCells`]).
#[must_use]
pub fn beams_read(tr: &Transport<'_>, mode: Gather) -> Vec<usize> {
    (0..tr.octree.leaves().len())
        .filter(|&leaf| {
            mode == Gather::Beams
                || tr.octree.leaf_triangles(leaf).iter().any(|&t| {
                    let material = tr.facets[t as usize].material;
                    tr.reflectance.surface(material).is_glossy()
                })
        })
        .filter_map(|leaf| tr.layout.slot(leaf))
        .collect()
}

/// The eye ray through the centre of pixel (x, y), unit direction.
#[must_use]
pub fn eye_ray(c: &Camera, x: u32, y: u32) -> Ray {
    eye_ray_at(c, x as f32 + 0.5, y as f32 + 0.5)
}

/// The eye ray through the point `(px, py)` of the image, in pixels from its top-left corner
/// (`(x + 0.5, y + 0.5)` is pixel `(x, y)`'s centre).
#[must_use]
pub fn eye_ray_at(c: &Camera, px: f32, py: f32) -> Ray {
    Ray::new(c.position, c.image_plane().direction(px, py).normalize())
}

/// `RayIntersect` (Figure 3b): the first triangle `ray` meets in the whole scene, marching the
/// octree from the ray's origin (or its entry into the root cube): (t, leaf, triangle).
#[must_use]
pub fn ray_intersect(tr: &Transport<'_>, ray: &Ray) -> Option<(f32, usize, u32)> {
    let (t0, _) = tr.octree.root().clip(ray)?;
    let origin = ray.at(t0);
    let leaf = tr.octree.locate(origin, ray.dir);
    march(tr, leaf, Ray::new(origin, ray.dir), t0, 0.0, None)
}

/// The first triangle `ray` meets from its origin in `leaf` on, marching the octree: in `leaf`
/// beyond `eps`, then in the leaves it enters, `skip` (the flat triangle the ray leaves, which
/// it cannot meet again) excluded; `t` counted from `t_base`.
fn march(
    tr: &Transport<'_>,
    mut leaf: usize,
    ray: Ray,
    mut t_base: f32,
    eps: f32,
    skip: Option<u32>,
) -> Option<(f32, usize, u32)> {
    let mut origin = ray.origin;
    if let Some((t, tri)) = tr.beam_intersect(leaf, &ray, eps, skip) {
        return Some((t_base + t, leaf, tri));
    }
    loop {
        let r = Ray::new(origin, ray.dir);
        match tr.octree.exit(leaf, &r) {
            Exit::Escaped => return None,
            Exit::Enter {
                leaf: next, point, ..
            } => {
                t_base += (point - origin).dot(ray.dir) / ray.dir.length_squared();
                origin = point;
                leaf = next;
            }
        }
        let r = Ray::new(origin, ray.dir);
        if let Some((t, tri)) = tr.beam_intersect(leaf, &r, tr.entering(leaf), skip) {
            return Some((t_base + t, leaf, tri));
        }
    }
}

/// The leaf that lists `tri` where a ray travelling along `dir` meets the triangle at
/// `point`: `hint` if it holds the point and lists the triangle, else
/// [`Transport::leaf_meeting`], a step of the point's leaf's [`Transport::side_tolerance`]
/// either way. `None` where rounding puts the point in no leaf that lists the triangle.
fn hit_leaf(
    tr: &Transport<'_>,
    point: Vec3,
    dir: Vec3,
    tri: u32,
    hint: Option<usize>,
) -> Option<usize> {
    let holds = |l: usize| tr.octree.leaf_holds(l, tri);
    hint.filter(|&l| tr.octree.leaf(l).bounds.contains(point) && holds(l))
        .or_else(|| {
            let step = tr.side_tolerance(tr.octree.locate(point, -dir));
            tr.leaf_meeting(point, dir, tri, step)
        })
}

/// The first triangle `ray` meets from its origin in `leaf` (on triangle `skip`, which it
/// leaves and cannot meet again): (t, leaf, triangle). The scene's hierarchy finds the
/// triangle ([`Transport::scene_intersect`]), the leaf is located at the hit; where rounding
/// puts the hit in no leaf that lists its triangle, the octree is marched instead.
fn first_hit(
    tr: &Transport<'_>,
    leaf: usize,
    ray: Ray,
    skip: Option<u32>,
) -> Option<(f32, usize, u32)> {
    let (t, tri) = tr.scene_intersect(&ray, 0.0, skip)?;
    match hit_leaf(tr, ray.at(t), ray.dir, tri, None) {
        Some(at) => Some((t, at, tri)),
        None => march(tr, leaf, ray, 0.0, 0.0, skip),
    }
}

/// A visible point: where an eye ray first meets the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Visible {
    /// Leaf that holds the point.
    pub leaf: u32,
    /// Triangle seen.
    pub triangle: u32,
    /// The point.
    pub point: Vec3,
    /// Unit direction from the point to the eye.
    pub to_eye: Vec3,
}

/// `FindHitSexel` (Figure 3b): for light travelling along direction `d` that reaches `p` (on
/// triangle `tri`, in `leaf`), the face and position on it (in sexel units) of the sexel its
/// beam came through: `p` projected back along `-d` onto the leaf's boundary. `None` when another
/// triangle of the leaf blocks the way.
#[must_use]
pub fn find_hit_sexel(
    tr: &Transport<'_>,
    leaf: usize,
    tri: u32,
    p: Vec3,
    d: usize,
) -> Option<(usize, f32, f32)> {
    if crate::intra_reach::blocked(tr, leaf, tri, p, d) {
        return None;
    }
    let back = Ray::new(p, -tr.dirs.get(d));
    let l = tr.octree.leaf(leaf);
    let (t, axis) = l.bounds.exit(&back);
    let x = back.at(t);
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let scale = tr.layout.sexels() as f32 / l.side();
    Some((
        axis,
        (x[u] - l.bounds.min[u]) * scale,
        (x[v] - l.bounds.min[v]) * scale,
    ))
}

/// Power of the beam of direction `d` in `slot` at `(axis, pu, pv)`: on the face normal to
/// `axis` at sexel coordinates (`pu`, `pv`), as [`find_hit_sexel`] gives it; accumulated
/// (balanced + pending, less the first flight when `bounced`), reconstructed by `recon`.
fn beam_power(
    view: &LightView<'_>,
    slot: usize,
    d: usize,
    (axis, pu, pv): (usize, f32, f32),
    recon: Reconstruction,
    bounced: bool,
) -> DVec3 {
    let layout = view.transport.layout;
    let n = layout.sexels();
    let at = |i: usize, j: usize| {
        let k = layout.index(slot, d, axis, i + n * j);
        view.beam(k, bounced).as_dvec3()
    };
    let cell = |x: f32| (x.max(0.0) as usize).min(n - 1);
    match recon {
        Reconstruction::Nearest => at(cell(pu), cell(pv)),
        Reconstruction::Bilinear => {
            let axis_weights = |x: f32| {
                let c = (x - 0.5).clamp(0.0, (n - 1) as f32);
                let i0 = (c.floor() as usize).min(n - 1);
                let i1 = (i0 + 1).min(n - 1);
                let f = (c - i0 as f32) as f64;
                (i0, i1, f)
            };
            let (i0, i1, fu) = axis_weights(pu);
            let (j0, j1, fv) = axis_weights(pv);
            at(i0, j0) * (1.0 - fu) * (1.0 - fv)
                + at(i1, j0) * fu * (1.0 - fv)
                + at(i0, j1) * (1.0 - fu) * fv
                + at(i1, j1) * fu * fv
        }
    }
}

/// `ShineBeam` (Figure 3b): the irradiance at a visible point with normal `m` (facing the
/// light) from a beam of power `power` travelling along `travel` through a sexel of area `area`
/// on a face normal to `axis`: `power / (area |d . n_face|) x (-d . m)`.
#[inline]
#[must_use]
pub fn shine_beam(travel: Vec3, m: Vec3, axis: usize, area: f32, power: DVec3) -> DVec3 {
    power / (area as f64 * travel[axis].abs() as f64) * (-travel.dot(m)) as f64
}

/// The radiance leaving a visible point towards the eye: emission if the eye sees the emitting
/// side, and the reflection of the irradiance from every direction: beams that reach the point
/// (`FindHitSexel`, `ShineBeam`) and the intra-cell light on its triangle.
///
/// The reflection is the discrete counterpart of the BRDF `Kd / pi + Ks (n+1)/(2 pi)
/// (w.r)+^n / (w.m)`: diffuse `Kd / pi x sum E_d`; specular `Ks x sum_d l_d E_d / sum_d l_d
/// |d.m| dOmega` with `l_d = (w . mirror(d))+^n`, the lobe weights normalised over the direction
/// set as the balancer normalises them. Evaluating the continuous lobe at D sample directions
/// instead misses a uniform field by 5-6% at n = 20 (measured with the furnace); normalised, a
/// uniform field reflects exactly `Ks`.
#[must_use]
pub fn shade_point(view: &LightView<'_>, v: &Visible, options: ShadeOptions) -> DVec3 {
    gather(view, v, options, GatherGrid::whole(options.gather_rays)).0
}

/// The irradiance (W/m^2) on the side of a visible point that the eye sees: every beam that
/// reaches it and the intra-cell light on its triangle. View independent, unlike the radiance.
#[must_use]
pub fn irradiance(view: &LightView<'_>, v: &Visible, options: ShadeOptions) -> DVec3 {
    gather(view, v, options, GatherGrid::whole(options.gather_rays)).1
}

/// Which cells of the final gather's jittered grid a visible point samples. One eye ray a
/// pixel takes the whole `side x side` grid. The `s x s` eye rays of a pixel share one grid of
/// `(s side) x (s side)` cells: ray `(a, b)` takes the cells `(p s + a, q s + b)`, one in each
/// block of `s x s`, so that together they sample the hemisphere as finely as one ray with all
/// the pixel's gather rays would (split into independent grids of `side x side`, the strata
/// are `s` times coarser, and the image grainier: pixel L1 3.4% against 2.6% on scene 2a).
#[derive(Clone, Copy, Debug)]
struct GatherGrid {
    /// Cells per side that this point samples.
    side: usize,
    /// Eye rays per side of the pixel, `s`.
    interleave: usize,
    /// This point's offset `(a, b)` in each block.
    cell: (usize, usize),
    /// Whether this point takes its own light from the emitters nothing can hide (false:
    /// its pixel takes it once, [`Shader::shade_pixel`]).
    unoccluded: bool,
}

impl GatherGrid {
    /// The whole grid of `rays` rounded up to a square: one eye ray a pixel.
    fn whole(rays: u32) -> Self {
        GatherGrid {
            side: f64::from(rays.max(1)).sqrt().ceil() as usize,
            interleave: 1,
            cell: (0, 0),
            unoccluded: true,
        }
    }

    /// Eye ray `k` of the `s x s` of a pixel that gathers along `rays` rays in all.
    fn of_eye_ray(rays: u32, s: usize, k: usize) -> Self {
        let whole = f64::from(rays.max(1)).sqrt().ceil() as usize;
        GatherGrid {
            side: whole.div_ceil(s).max(1),
            interleave: s,
            cell: (k % s, k / s),
            unoccluded: true,
        }
    }

    /// The strata of each emitter this point takes for its direct light: the same share of
    /// them as of the grid.
    fn strata(self) -> StrataShare {
        StrataShare {
            of: self.interleave,
            cell: self.cell,
            unoccluded: self.unoccluded,
        }
    }

    /// Rays this point casts.
    fn count(self) -> usize {
        self.side * self.side
    }

    /// The jittered point of this point's `i`-th cell in the unit square.
    fn point(self, i: usize, seed: u64) -> (f32, f32) {
        if self.interleave == 1 {
            return jittered(i, self.side, seed);
        }
        let total = self.side * self.interleave;
        let u = (i % self.side) * self.interleave + self.cell.0;
        let v = (i / self.side) * self.interleave + self.cell.1;
        jittered(v * total + u, total, seed)
    }
}

/// The most directions a set holds ([`crate::directions::SUPPORTED_DIRECTIONS`]): the size of
/// [`gather`]'s bit set of blocked directions.
const MAX_DIRECTIONS: usize = {
    let s = crate::directions::SUPPORTED_DIRECTIONS;
    s[s.len() - 1]
};

/// The least share of a glossy point's deposited bounced irradiance that the sexels' beams
/// must read for their directions to shape its lobe ([`Gather::Surface`]). Below it they read
/// a rounding (bounced light is the field less its first flight, two sums taken apart) or
/// nothing, and the deposit is read as arriving evenly: a glossy point that its beams read at
/// 1e-7 of its deposit took the direction of that rounding, and read 14% apart on four
/// threads from one.
const SEXELS_KNOW: f64 = 1e-3;

/// (radiance to the eye, irradiance) of a visible point.
fn gather(
    view: &LightView<'_>,
    v: &Visible,
    options: ShadeOptions,
    grid: GatherGrid,
) -> (DVec3, DVec3) {
    let recon = options.reconstruction;
    let surface = options.gather != Gather::Beams;
    let split = view.splits_direct(options.gather);
    let tr = &view.transport;
    let leaf = v.leaf as usize;
    let facet = &tr.facets[v.triangle as usize];
    let front = facet.normal.dot(v.to_eye) > 0.0;
    let m = if front { facet.normal } else { -facet.normal };
    // Direct light and the gathers shade with the vertex normals; the field is read flat.
    let ms = view
        .normals
        .facing(v.triangle, &facet.triangle, facet.normal, v.point, v.to_eye);
    let s = tr.reflectance.surface(facet.material);
    let mut radiance = if front { s.ke } else { DVec3::ZERO };
    let Some(slot) = tr.layout.slot(leaf) else {
        return (radiance, DVec3::ZERO);
    };
    if options.gather == Gather::Cached && split {
        if let Some(e) = cached_gather(view, v, m, options.cache_rays) {
            let (ld, ed) = view.direct.reflected_share(
                tr,
                leaf,
                v.triangle,
                v.point,
                ms,
                v.to_eye,
                grid.strata(),
            );
            // A glossy surface's lobe depends on the eye: gathered here, along its rays alone.
            let specular = if s.is_glossy() {
                final_gather(view, v, ms, grid, GatherRays::Lobe, HitDirect::Lattice).0
            } else {
                DVec3::ZERO
            };
            return (radiance + s.kd / PI * e + specular + ld, e + ed);
        }
    }
    if matches!(options.gather, Gather::Final | Gather::Cached) && split {
        let hits = if options.gather == Gather::Cached {
            HitDirect::Lattice
        } else {
            HitDirect::Sampled
        };
        let (l, e) = final_gather(view, v, ms, grid, GatherRays::Both, hits);
        let (ld, ed) =
            view.direct
                .reflected_share(tr, leaf, v.triangle, v.point, ms, v.to_eye, grid.strata());
        return (radiance + l + ld, e + ed);
    }
    let l = tr.octree.leaf(leaf);
    let area = sexel::area(l, tr.layout.sexels());
    let glossy = s.is_glossy();
    // The side's reciprocal factors (`Conserving`), indexed by the direction light comes from.
    let factors = tr.reflectance.lobe_factors(facet.lobe[!front as usize]);
    let lobe = |d: usize| {
        if glossy {
            let w = s.ns.lobe(v.to_eye.dot(mirror(tr.dirs.get(d), m))) as f64;
            match factors {
                Some(t) => w * t[tr.dirs.antipode(d)] as f64,
                None => w,
            }
        } else {
            0.0
        }
    };
    let mut irradiance = DVec3::ZERO;
    let mut specular = DVec3::ZERO;
    let mut lobe_norm = 0.0;
    // The directions that reach the point from another triangle of the leaf: intra-cell light
    // of those directions arrives here, of the others through a sexel.
    let mut blocked = [0u64; MAX_DIRECTIONS / 64];
    // Diffuse surfaces read the surface light alone; glossy ones need the beams' directions.
    let directions = if glossy || !surface { tr.dirs.len() } else { 0 };
    for d in 0..directions {
        let travel = tr.dirs.get(d);
        if travel.dot(m) >= 0.0 {
            continue; // arrives on the other side
        }
        let w = lobe(d);
        lobe_norm += w * (-travel.dot(m)) as f64;
        match find_hit_sexel(tr, leaf, v.triangle, v.point, d) {
            Some((axis, pu, pv)) => {
                let power = beam_power(view, slot, d, (axis, pu, pv), recon, split);
                if power != DVec3::ZERO {
                    let e = shine_beam(travel, m, axis, area, power);
                    irradiance += e;
                    specular += e * w;
                }
            }
            None => blocked[d / 64] |= 1 << (d % 64),
        }
    }
    if surface {
        let e = view.surface.irradiance(v.leaf, v.triangle, !front, v.point);
        // The directions as the sexels read them, the amount as deposited: per channel. Where
        // the sexels read under [`SEXELS_KNOW`] of the deposit, they know no direction: the
        // light is read as arriving evenly, of radiance e / pi (the lobe's weight over the
        // hemisphere, `lobe_norm` times the solid angle, times e / pi).
        let even = lobe_norm * tr.dirs.solid_angle() / PI;
        let share = |e: f64, beams: f64, specular: f64| {
            if beams > SEXELS_KNOW * e {
                specular * e / beams
            } else {
                e * even
            }
        };
        specular = DVec3::new(
            share(e.x, irradiance.x, specular.x),
            share(e.y, irradiance.y, specular.y),
            share(e.z, irradiance.z, specular.z),
        );
        irradiance = e;
    }
    // Intra-cell light on this side of the triangle, spread over its part inside the leaf (as
    // the balancer's bins spread it); the lobe reads a directional bin only where its direction
    // arrives from inside the leaf, over that share of the part (the part's total is the same).
    // Where other triangles of the leaf divide the part, the light of the point's piece and
    // the light merged over the whole part.
    let piece = tr.octree.cuts().piece(leaf, v.triangle, v.point);
    let pieces: &[u8] = if piece == IntraKey::WHOLE {
        &[IntraKey::WHOLE]
    } else {
        &[piece, IntraKey::WHOLE]
    };
    for &piece in pieces {
        let shares = if glossy {
            view.reach().side(v.leaf, v.triangle, !front, piece)
        } else {
            None
        };
        intra_bins(view, v.leaf, v.triangle, !front, piece, split, |dir, e| {
            irradiance += e;
            if dir == u32::MAX {
                return;
            }
            let d = dir as usize;
            let share = shares.and_then(|s| s.get(d)).copied().unwrap_or(f32::NAN);
            // Where the loop above did not trace `d` (light from the other side), or no point
            // of the part is reached from inside, the bin is read evenly.
            let here = if share > 0.0 && d < directions && tr.dirs.get(d).dot(m) < 0.0 {
                if blocked[d / 64] & (1 << (d % 64)) != 0 {
                    e / f64::from(share)
                } else {
                    DVec3::ZERO
                }
            } else {
                e
            };
            specular += here * lobe(d);
        });
    }
    radiance += s.kd / PI * irradiance;
    if split {
        let (l, e) =
            view.direct
                .reflected_share(tr, leaf, v.triangle, v.point, ms, v.to_eye, grid.strata());
        radiance += l;
        irradiance += e;
    }
    lobe_norm *= tr.dirs.solid_angle();
    if glossy && lobe_norm > 1e-12 {
        radiance += s.ks * specular / lobe_norm;
    }
    (radiance, irradiance)
}

/// The intra-cell light of `piece` ([`IntraKey::piece`]) on side `back` of `tri` in `leaf`,
/// bin by bin: `f(dir, irradiance)`, each bin's power (less its first flight where `split`)
/// spread over that piece of the triangle's part inside the leaf (the whole part for
/// [`IntraKey::WHOLE`]), where the balancer's bins gathered it; `dir` is `u32::MAX` for a
/// diffuse bin.
fn intra_bins(
    view: &LightView<'_>,
    leaf: u32,
    tri: u32,
    back: bool,
    piece: u8,
    split: bool,
    mut f: impl FnMut(u32, DVec3),
) {
    let key = |dir| {
        (
            leaf,
            IntraKey {
                triangle: tri,
                back,
                piece,
                dir,
            },
        )
    };
    let (lo, hi) = (key(0), key(u32::MAX));
    let mut bins = view.field.intra.range(lo..=hi).peekable();
    if bins.peek().is_none() {
        return;
    }
    let tr = &view.transport;
    let bounds = tr.octree.leaf(leaf as usize).bounds;
    let t = &tr.facets[tri as usize].triangle;
    let cuts = tr.octree.cuts();
    let whole = cuts.piece_area(leaf as usize, tri, t, &bounds, IntraKey::WHOLE);
    // A sliver of a piece (a wall's foot near the leaf's edge) reads at most a hundred times
    // the part's mean: its few arrivals would otherwise stand for a spot of glare.
    let clip_area = cuts
        .piece_area(leaf as usize, tri, t, &bounds, piece)
        .max(whole * PIECE_FLOOR);
    if clip_area <= 0.0 {
        return;
    }
    for (&(_, k), &power) in bins {
        // The first flight's bins are per direction on every material
        // ([`crate::KernelConfig::intra_by_direction`]): a diffuse bin takes them all.
        let first = match (&view.first, split) {
            (Some(fl), true) if k.dir == u32::MAX => {
                fl.intra.range(lo..=hi).map(|(_, p)| *p).sum::<DVec3>()
            }
            (Some(fl), true) => fl.intra.get(&(leaf, k)).copied().unwrap_or_default(),
            _ => DVec3::ZERO,
        };
        f(k.dir, (power - first) / clip_area);
    }
}

/// The smallest share of a triangle's part in a leaf that a piece of it is read over
/// ([`intra_bins`]).
const PIECE_FLOOR: f64 = 0.01;

/// The key of [`LightView`]'s intra-cell irradiance: leaf, triangle, back side, piece.
type PieceKey = (u32, u32, bool, u8);

/// The intra-cell irradiance of every (leaf, triangle, back side, piece) that holds some,
/// bounced light only ([`intra_bins`] summed): what a final gather's hits read without
/// searching the bins ([`intra_irradiance_at`]).
fn intra_irradiance(view: &LightView<'_>) -> HashMap<PieceKey, DVec3> {
    let split = view.first.is_some();
    let mut out = HashMap::default();
    let mut last = None;
    for &(leaf, k) in view.field.intra.keys() {
        let id = (leaf, k.triangle, k.back, k.piece);
        if last == Some(id) {
            continue;
        }
        last = Some(id);
        let mut e = DVec3::ZERO;
        intra_bins(view, leaf, k.triangle, k.back, k.piece, split, |_, x| {
            e += x
        });
        out.insert(id, e);
    }
    out
}

/// The intra-cell irradiance at `point` of side `back` of `tri` in `leaf`, bounced light only:
/// its piece's ([`IntraKey::piece`]) and the light merged over the whole part.
fn intra_irradiance_at(
    view: &LightView<'_>,
    leaf: u32,
    tri: u32,
    back: bool,
    point: Vec3,
) -> DVec3 {
    let read = |piece| {
        view.intra_irradiance
            .get(&(leaf, tri, back, piece))
            .copied()
            .unwrap_or_default()
    };
    let piece = view
        .transport
        .octree
        .cuts()
        .piece(leaf as usize, tri, point);
    if piece == IntraKey::WHOLE {
        read(piece)
    } else {
        read(piece) + read(IntraKey::WHOLE)
    }
}

/// The bounced light of visible point `v`, whose side facing the eye has normal `m`
/// ([`Gather::Final`]): (the radiance it reflects to the eye, the irradiance). `rays`
/// cosine-distributed rays (and as many again from the glossy lobe about the eye's mirror
/// direction, combined by the balance heuristic) meet surfaces whose outgoing radiance
/// towards `v`, less emission (direct light is added exactly apart), is read with
/// [`Gather::Surface`]; the reflection uses the continuous BRDF of direct light. The jittered
/// grids are seeded by the point itself: a pixel shades the same on every run and thread. A
/// ray that escapes brings nothing.
fn final_gather(
    view: &LightView<'_>,
    v: &Visible,
    m: Vec3,
    grid: GatherGrid,
    rays: GatherRays,
    hits: HitDirect,
) -> (DVec3, DVec3) {
    let tr = &view.transport;
    let facet = &tr.facets[v.triangle as usize];
    let s = tr.reflectance.surface(facet.material);
    // The flat side of `m` (a shading normal): rays below the flat surface bring nothing.
    let g = if facet.normal.dot(m) >= 0.0 {
        facet.normal
    } else {
        -facet.normal
    };
    let count = grid.count();
    let seed = mix(u64::from(v.triangle)
        ^ mix(u64::from(v.point.x.to_bits()) << 32 | u64::from(v.point.y.to_bits()))
        ^ mix(u64::from(v.point.z.to_bits())));
    let hit_options = ShadeOptions {
        gather: Gather::Surface,
        ..ShadeOptions::default()
    };
    // The lobe's axis and exponent, where the surface is glossy and the eye above it.
    let lobe = (rays != GatherRays::Cosine && s.is_glossy() && v.to_eye.dot(m) > 0.0)
        .then(|| (mirror(-v.to_eye, m), s.ns.value()));
    // Rays that meet the back of a surface: many, and the point is inside something (a
    // lattice point under a floor that meets a wall, inside a block standing on one).
    let backs = std::cell::Cell::new(0usize);
    let incoming = |w: Vec3, i: usize| -> DVec3 {
        if w.dot(g) <= 0.0 {
            return DVec3::ZERO; // through the surface, from below its flat side
        }
        let ray = Ray::new(v.point, w);
        // Only the point's own triangle is skipped, at any distance: a triangle that meets the
        // ray however near is a hit. (Skipping every triangle nearer than 1e-5 of the cell let
        // the rays of a point 2 um from a concave edge pass the adjacent wall and leave a closed
        // cube: that point read 1.81 of the furnace's 2.)
        let Some((t, leaf, tri)) = first_hit(tr, v.leaf as usize, ray, Some(v.triangle)) else {
            return DVec3::ZERO;
        };
        let hit = Visible {
            leaf: leaf as u32,
            triangle: tri,
            point: ray.at(t),
            to_eye: -w,
        };
        let facet = &tr.facets[tri as usize];
        let front = facet.normal.dot(hit.to_eye) > 0.0;
        backs.set(backs.get() + usize::from(!front));
        let hs = tr.reflectance.surface(facet.material);
        if hs.is_glossy() {
            let emitted = if front { hs.ke } else { DVec3::ZERO };
            return gather(view, &hit, hit_options, GatherGrid::whole(1)).0 - emitted;
        }
        // A diffuse hit reflects Kd / pi of its irradiance: the surface light, the intra-cell
        // light, and direct light from one point of each emitter (the rays average it).
        let n = view
            .normals
            .facing(tri, &facet.triangle, facet.normal, hit.point, hit.to_eye);
        let direct = match hits {
            HitDirect::Lattice => lattice_direct(view, tri, !front, hit.point),
            HitDirect::Sampled => None,
        };
        let direct = direct.unwrap_or_else(|| {
            view.direct
                .irradiance_sampled(tr, leaf, tri, hit.point, n, mix(seed ^ i as u64))
        });
        let e = view.surface.irradiance(hit.leaf, tri, !front, hit.point)
            + intra_irradiance_at(view, hit.leaf, tri, !front, hit.point)
            + direct;
        hs.kd / PI * e
    };
    let (mut radiance, mut irradiance) = (DVec3::ZERO, DVec3::ZERO);
    if let (GatherRays::Lobe, Some((axis, n))) = (rays, lobe) {
        // The lobe's rays alone, for the specular part of the BRDF: each weighs
        // (f - Kd / pi) cos / p_lobe. The irradiance is not estimated (zero).
        let n64 = f64::from(n);
        let mut radiance = DVec3::ZERO;
        for i in 0..count {
            let (a, b) = grid.point(i, seed ^ 1);
            let w = lobe_direction(axis, n, a, b);
            let cos = f64::from(w.dot(m));
            let p = (n64 + 1.0) / (2.0 * PI) * f64::from(s.ns.lobe(w.dot(axis)));
            if cos <= 0.0 || p <= 0.0 {
                continue; // a lobe ray below the surface
            }
            let l = incoming(w, count + i);
            radiance += tr.reflectance.glossy_brdf(facet.material, v.to_eye, w, m)
                * l
                * (cos / (count as f64 * p));
        }
        return (radiance, DVec3::ZERO);
    }
    let Some((axis, n)) = lobe else {
        // Cosine sampling alone: f cos / pdf = Kd.
        for i in 0..count {
            let (a, b) = grid.point(i, seed);
            irradiance += incoming(cosine_direction(m, a, b), i);
        }
        irradiance *= PI / count as f64;
        if rays == GatherRays::Cosine && backs.get() * INSIDE_BACKS > count {
            return (DVec3::ZERO, DVec3::NAN);
        }
        return (s.kd / PI * irradiance, irradiance);
    };
    // Both strategies, `count` rays each: every ray weighs f cos / (count (p_cos + p_lobe)).
    let n64 = f64::from(n);
    let pdf = |w: Vec3| {
        let c = f64::from(w.dot(m).max(0.0));
        let l = f64::from(s.ns.lobe(w.dot(axis)));
        (c / PI, (n64 + 1.0) / (2.0 * PI) * l)
    };
    for i in 0..2 * count {
        let (a, b) = grid.point(i % count, seed ^ (i / count) as u64);
        let w = if i < count {
            cosine_direction(m, a, b)
        } else {
            lobe_direction(axis, n, a, b)
        };
        let cos = f64::from(w.dot(m));
        if cos <= 0.0 {
            continue; // a lobe ray below the surface
        }
        let l = incoming(w, i);
        let (pc, pl) = pdf(w);
        radiance += tr.reflectance.brdf(facet.material, v.to_eye, w, m)
            * l
            * (cos / (count as f64 * (pc + pl)));
        if i < count {
            irradiance += l;
        }
    }
    (radiance, irradiance * (PI / count as f64))
}

/// The bounced irradiance at visible point `v` (side facing the eye of normal `m`), from the
/// lattice of its triangle ([`Gather::Cached`]): each lattice point a final gather of `rays`
/// rays from the leaf that holds it. `None` where a lattice point lies in no leaf that lists
/// the triangle or inside something, or where this light's lattices gather along another count
/// of rays (the pixel is then gathered itself).
fn cached_gather(view: &LightView<'_>, v: &Visible, m: Vec3, rays: u32) -> Option<DVec3> {
    cached_gather_mean(view, v, &[v.point], m, rays)
}

/// [`cached_gather`]'s mean over the points `ps` of `v`'s triangle and leaf (a pixel's eye
/// rays), each lattice point read once.
fn cached_gather_mean(
    view: &LightView<'_>,
    v: &Visible,
    ps: &[Vec3],
    m: Vec3,
    rays: u32,
) -> Option<DVec3> {
    let tr = &view.transport;
    let facet = &tr.facets[v.triangle as usize];
    let back = facet.normal.dot(m) < 0.0;
    let lattices = view.cache.lattices(tr, rays)?;
    lattices.mean_irradiance(&facet.triangle, v.triangle, back, ps, |q| {
        gather_lattice_point(view, v.triangle, back, q, lattices.rays())
    })
}

/// The bounced irradiance of lattice point `q` on side `back` of `tri`: a final gather of
/// `rays` cosine rays from the leaf that holds it, its diffuse hits reading the direct-light
/// lattice. `None` where no leaf at `q` lists the triangle or `q` seems inside something.
fn gather_lattice_point(
    view: &LightView<'_>,
    tri: u32,
    back: bool,
    q: Vec3,
    rays: u32,
) -> Option<DVec3> {
    let tr = &view.transport;
    let facet = &tr.facets[tri as usize];
    let m = if back { -facet.normal } else { facet.normal };
    // The leaf on the side the point is read from, else the other (a point on a leaf's face
    // belongs to both).
    let leaf = [-m, m]
        .into_iter()
        .map(|d| tr.octree.locate(q, d))
        .find(|&l| tr.octree.leaf_holds(l, tri))?;
    let at = Visible {
        leaf: leaf as u32,
        triangle: tri,
        point: q,
        to_eye: m,
    };
    // The point's own shading normal: its value depends on where it is alone.
    let mq = view
        .normals
        .facing(tri, &facet.triangle, facet.normal, q, m);
    let grid = GatherGrid::whole(rays);
    Some(final_gather(view, &at, mq, grid, GatherRays::Cosine, HitDirect::Lattice).1)
        .filter(|e| !e.is_nan())
}

/// One point of a triangle side's gather lattice ([`Gather::Cached`]) that a view reads:
/// what [`Shader::missing_lattice_points`] lists and [`Shader::fill_lattice_points`] gathers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct LatticePoint {
    triangle: u32,
    back: bool,
    index: u32,
}

/// [`Shader::missing_lattice_points`] looks at one pixel in this many, along the rows, and at
/// its first eye ray: enough to find nearly every lattice point a view reads (a lattice cell
/// spans several pixels), for a small part of a warm view's cost. A point it misses is gathered
/// when a pixel first reads it, as before.
const MISSING_STRIDE: usize = 4;

/// The direct irradiance at `p` on side `back` of the diffuse triangle `tri`, interpolated
/// from the direct-light lattice of that side ([`GatherCache::direct_lattices`]): each lattice
/// point holds the exact stratified direct light there ([`DirectLight::reflected`], with its
/// own shading normal), evaluated on first use. `None` where a lattice point lies in no leaf
/// that lists the triangle, and where the three lattice points read differ by more than
/// [`DIRECT_EDGE_SPREAD`] (an edge of a shadow or of a sunlit patch crosses that small
/// triangle): the caller then samples the emitters itself.
fn lattice_direct(view: &LightView<'_>, tri: u32, back: bool, p: Vec3) -> Option<DVec3> {
    lattice_direct_within(view, tri, back, p, DIRECT_EDGE_SPREAD)
}

/// How far apart (a fraction of the largest, summed over the channels) the three lattice
/// points around a hit may read before [`lattice_direct`] leaves the hit to sample the
/// emitters: the direct light is a step at a shadow's or sunlit patch's edge, and a linear
/// interpolation across it moves light from the lit side to the dark one. The window room
/// turned 30 degrees (`scenes/checks/window-turned.json`, its sunlit patch's edges oblique to
/// the lattice) read its back wall 3.4% dark with interpolation everywhere and 1.1% with this
/// fallback; spreads from 0.02 to 0.5 read the same in the test of a holed roof (the sun's
/// lattice points read lit or dark), and the smooth light of a lamp or a sky stays
/// interpolated.
const DIRECT_EDGE_SPREAD: f64 = 0.5;

/// [`lattice_direct`] with the fallback's threshold given (`f64::MAX`: never).
fn lattice_direct_within(
    view: &LightView<'_>,
    tri: u32,
    back: bool,
    p: Vec3,
    spread: f64,
) -> Option<DVec3> {
    let tr = &view.transport;
    let facet = &tr.facets[tri as usize];
    let m = if back { -facet.normal } else { facet.normal };
    let lattices = view.cache.direct_lattices(tr);
    lattices.smooth_irradiance(&facet.triangle, tri, back, p, spread, |q| {
        let leaf = [-m, m]
            .into_iter()
            .map(|d| tr.octree.locate(q, d))
            .find(|&l| tr.octree.leaf_holds(l, tri))?;
        if inside_something(tr, leaf, tri, q, m) {
            return None;
        }
        let mq = view
            .normals
            .facing(tri, &facet.triangle, facet.normal, q, m);
        Some(view.direct.reflected(tr, leaf, tri, q, mq, m).1)
    })
}

/// Cosine rays per side of the grid that [`inside_something`] casts: 9 rays.
const INSIDE_RAYS_SIDE: usize = 3;

/// Whether the point `p` on side `m` of `tri` (in `leaf`) seems to lie inside something (a
/// floor's lattice point under a block standing on it): one of [`INSIDE_RAYS_SIDE`]^2 cosine
/// rays (a fixed grid) meets the back of a surface, which no ray from a point in a room of
/// surfaces facing in does. Its direct light would be the shadow's inside the block, and
/// interpolated it would darken the floor's strip beside the block that the block's sides
/// see most; such a point has no value, and the hits near it sample the emitters themselves.
fn inside_something(tr: &Transport<'_>, leaf: usize, tri: u32, p: Vec3, m: Vec3) -> bool {
    let n = INSIDE_RAYS_SIDE;
    (0..n * n).any(|i| {
        let (a, b) = (
            ((i % n) as f32 + 0.5) / n as f32,
            ((i / n) as f32 + 0.5) / n as f32,
        );
        let w = cosine_direction(m, a, b);
        first_hit(tr, leaf, Ray::new(p, w), Some(tri))
            .is_some_and(|(_, _, hit)| tr.facets[hit as usize].normal.dot(w) > 0.0)
    })
}

/// How [`final_gather`]'s rays take the direct light their diffuse hits reflect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum HitDirect {
    /// Each ray samples one point of each emitter at its hit, with a shadow ray
    /// ([`DirectLight::irradiance_sampled`]): unbiased ([`Gather::Final`]).
    Sampled,
    /// Read from the direct-light lattice of the hit's triangle ([`lattice_direct`]), where
    /// there is one and the light is smooth across the small triangle the hit lies in (else
    /// sampled): what [`Gather::Cached`] keeps, made once per scene and light.
    Lattice,
}

/// A lattice point more than one in this many of whose gather rays meet the back of a surface
/// is taken to lie inside something (under a floor that meets a wall, inside a block): it has
/// no value, and the pixels next to it are gathered themselves ([`GatherRays::Cosine`]).
/// Interpolated, its darkness bled across the line where the surfaces meet. In a room of
/// surfaces facing in, a point that can be seen meets fronts only.
const INSIDE_BACKS: usize = 10;

/// Which rays [`final_gather`] casts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GatherRays {
    /// Cosine rays, and on a glossy surface as many from the lobe, combined by the balance
    /// heuristic: radiance and irradiance.
    Both,
    /// Cosine rays only: the irradiance (and the diffuse radiance); NaN where the point seems
    /// to lie inside something ([`INSIDE_BACKS`]).
    Cosine,
    /// Lobe rays only, on a glossy surface: the specular part of the radiance alone.
    Lobe,
}

/// Options of shading.
///
/// `#[non_exhaustive]`: build one from [`ShadeOptions::default`] and its `with_*` setters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct ShadeOptions {
    /// How beams are read between sexel centres.
    pub reconstruction: Reconstruction,
    /// How the light of beams is read at a visible point.
    pub gather: Gather,
    /// Rays a pixel gathers its bounced light along under [`Gather::Final`] (default 64),
    /// rounded up to a square, shared among its eye rays ([`ShadeOptions::pixel_samples`]):
    /// each takes every `s`-th cell of the pixel's grid in both directions (the grid's side
    /// rounded up to a multiple of `s`).
    pub gather_rays: u32,
    /// Eye rays per side of a pixel, in `1..=`[`MAX_PIXEL_SAMPLES`]: for `s > 1`, one ray
    /// through a jittered point of each cell of an `s x s` grid over the pixel (stratified, the
    /// same on every run), their radiance averaged: a box filter over the pixel's area, as a
    /// renderer's pixel is. 1 is one ray through the pixel's centre, which aliases every edge.
    pub pixel_samples: u32,
    /// Rays each lattice point of [`Gather::Cached`] gathers along (default 256, in
    /// `1..=`[`MAX_GATHER_RAYS`]), rounded up to a square.
    pub cache_rays: u32,
    /// Rays per side of a pixel that count how much of it an emitter covers, where an
    /// emitter's edge may cross it ([`crate::edge_coverage`]; default 8, at most
    /// [`MAX_EDGE_SAMPLES`]; 0 or 1: not counted, the eye rays alone decide).
    pub edge_samples: u32,
}

/// The most counting rays per side of a pixel ([`ShadeOptions::edge_samples`]).
pub const MAX_EDGE_SAMPLES: u32 = 64;

/// The most final-gather rays a pixel may ask for ([`ShadeOptions::gather_rays`]).
pub const MAX_GATHER_RAYS: u32 = 1 << 16;

/// The most eye rays per side of a pixel ([`ShadeOptions::pixel_samples`]): 256 rays a pixel.
pub const MAX_PIXEL_SAMPLES: u32 = 16;

/// Seeds the jitter of the eye rays, with the pixel's index: the same rays on every run.
const EYE_RAY_SEED: u64 = 0x0e1e_5eed;

impl ShadeOptions {
    /// Refuses options no shading can honour: `gather_rays` or `cache_rays` outside
    /// `1..=MAX_GATHER_RAYS`,
    /// `pixel_samples` outside `1..=MAX_PIXEL_SAMPLES`, `edge_samples` above
    /// `MAX_EDGE_SAMPLES`.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_GATHER_RAYS).contains(&self.gather_rays) {
            return Err(FiatError::InvalidOption {
                field: "gather_rays",
                value: self.gather_rays.to_string(),
                bound: format!("must be in 1..={MAX_GATHER_RAYS}"),
            });
        }
        if !(1..=MAX_GATHER_RAYS).contains(&self.cache_rays) {
            return Err(FiatError::InvalidOption {
                field: "cache_rays",
                value: self.cache_rays.to_string(),
                bound: format!("must be in 1..={MAX_GATHER_RAYS}"),
            });
        }
        if !(1..=MAX_PIXEL_SAMPLES).contains(&self.pixel_samples) {
            return Err(FiatError::InvalidOption {
                field: "pixel_samples",
                value: self.pixel_samples.to_string(),
                bound: format!("must be in 1..={MAX_PIXEL_SAMPLES}"),
            });
        }
        if self.edge_samples > MAX_EDGE_SAMPLES {
            return Err(FiatError::InvalidOption {
                field: "edge_samples",
                value: self.edge_samples.to_string(),
                bound: format!("must be in 0..={MAX_EDGE_SAMPLES}"),
            });
        }
        Ok(())
    }

    /// Eye rays a pixel casts: `pixel_samples^2`.
    #[must_use]
    pub fn rays_per_pixel(&self) -> u32 {
        self.pixel_samples * self.pixel_samples
    }
}

with_setters!(ShadeOptions {
    with_reconstruction => reconstruction: Reconstruction,
    with_gather => gather: Gather,
    with_gather_rays => gather_rays: u32,
    with_pixel_samples => pixel_samples: u32,
    with_cache_rays => cache_rays: u32,
    with_edge_samples => edge_samples: u32,
});

impl Default for ShadeOptions {
    fn default() -> Self {
        ShadeOptions {
            reconstruction: Reconstruction::default(),
            gather: Gather::default(),
            gather_rays: 64,
            pixel_samples: 2,
            cache_rays: 256,
            edge_samples: 8,
        }
    }
}

/// A camera's view of a scene: the visible points of every pixel's eye rays, and the pixels
/// of each leaf. Built once per camera; shading it again after more balancing costs only the
/// gathers.
#[derive(Clone, Debug)]
pub struct Shader {
    /// The fingerprint of the octree its visible points index ([`Shader::fits`]).
    octree: u64,
    camera: Camera,
    options: ShadeOptions,
    /// Eye rays per pixel; the visible points of pixel `i` are `visible[i * rays..][..rays]`.
    rays: usize,
    visible: Vec<Option<Visible>>,
    /// Leaves of the octree.
    leaves: usize,
    /// The pixels of each leaf, sorted on first use (only `ShadeCell` asks; a walkthrough's
    /// views never do).
    pixels_of_leaf: OnceLock<Vec<Vec<u32>>>,
    /// The pixels an emitter's edge crosses, with its coverage, by pixel.
    edges: Vec<(u32, crate::edge_coverage::Coverage)>,
}

impl Shader {
    /// Casts every eye ray of `camera` once (`RayIntersect`; [`ShadeOptions::pixel_samples`]
    /// squared a pixel) (the pixels of each leaf are sorted when `ShadeCell` first asks).
    pub fn new(tr: &Transport<'_>, camera: Camera, options: ShadeOptions) -> Result<Self> {
        let mut visible = Self::blank_eye_rays(&camera, &options)?;
        camera.validate()?;
        let raster = Self::eye_raster(tr, &camera);
        Self::eye_rays_in(&raster, tr, &options, 0, &mut visible)?;
        Self::from_eye_rays_on(&raster, tr, options, visible)
    }

    /// One empty visible point per eye ray of `camera`, row by row and pixel by pixel, in one
    /// allocation (refused, not aborted, where it fails): what [`Shader::eye_rays`] fills.
    pub fn blank_eye_rays(camera: &Camera, options: &ShadeOptions) -> Result<Vec<Option<Visible>>> {
        camera.validate()?;
        options.validate()?;
        let count =
            camera.width as usize * camera.height as usize * options.rays_per_pixel() as usize;
        let mut visible = Vec::new();
        visible
            .try_reserve_exact(count)
            .map_err(|_| FiatError::AllocationFailed {
                what: "visible points of the eye rays",
                bytes: Self::bytes_for(camera, options),
            })?;
        visible.resize(count, None);
        Ok(visible)
    }

    /// Fills `out` with the visible points of the eye rays of whole rows of `camera` from row
    /// `first_row` on, pixel by pixel, [`ShadeOptions::rays_per_pixel`] each: the part of
    /// [`Shader::new`] that threads can share out by rows, each filling its own part of one
    /// [`Shader::blank_eye_rays`] ([`Shader::from_eye_rays`] then sorts them by leaf).
    /// Refused unless `out` holds whole rows of the camera.
    pub fn eye_rays(
        tr: &Transport<'_>,
        camera: &Camera,
        options: &ShadeOptions,
        first_row: u32,
        out: &mut [Option<Visible>],
    ) -> Result<()> {
        camera.validate()?;
        let raster = Self::eye_raster(tr, camera);
        Self::eye_rays_in(&raster, tr, options, first_row, out)
    }

    /// The footprints of `tr`'s triangles on `camera`'s image, which [`Shader::eye_rays_in`]
    /// finds each eye ray's triangle by: made once for all the bands of an image.
    #[must_use]
    pub fn eye_raster(tr: &Transport<'_>, camera: &Camera) -> EyeRaster {
        // A millionth of the scene's size: no eye sits that close to a surface it sees.
        let near = 1e-6 * tr.octree.root().size().max_element();
        EyeRaster::new(tr.facets.iter().map(|f| &f.triangle), camera, near)
    }

    /// [`Shader::eye_rays`] on the footprints `raster` of its camera ([`Shader::eye_raster`]).
    pub fn eye_rays_in(
        raster: &EyeRaster,
        tr: &Transport<'_>,
        options: &ShadeOptions,
        first_row: u32,
        out: &mut [Option<Visible>],
    ) -> Result<()> {
        let camera = raster.camera();
        camera.validate()?;
        options.validate()?;
        let side = options.pixel_samples;
        let rays = options.rays_per_pixel() as usize;
        let row = camera.width as usize * rays;
        let rows = out.len() / row;
        if out.len() % row != 0 || first_row as usize + rows > camera.height as usize {
            return Err(FiatError::InvalidOption {
                field: "visible",
                value: format!("{} visible points from row {first_row}", out.len()),
                bound: format!(
                    "must be whole rows of {row} eye rays within the camera's {} rows",
                    camera.height
                ),
            });
        }
        let plane = camera.image_plane();
        // A pixel's cells of its `side x side` grid, the same in every pixel.
        let cells: Vec<JitterCell> = (0..rays)
            .map(|k| JitterCell::new(k, side as usize))
            .collect();
        let mut eye: Vec<Ray> = Vec::with_capacity(out.len());
        for y in first_row..first_row + rows as u32 {
            for x in 0..camera.width {
                let seed = mix(u64::from(y * camera.width + x) ^ EYE_RAY_SEED);
                for cell in &cells {
                    let (jx, jy) = if rays == 1 {
                        (0.5, 0.5)
                    } else {
                        cell.point(seed)
                    };
                    // `eye_ray_at`, the image plane made once.
                    let d = plane.direction(x as f32 + jx, y as f32 + jy);
                    eye.push(Ray::new(camera.position, d.normalize()));
                }
            }
        }
        let hits = raster.nearest(|i| &tr.facets[i as usize].triangle, rays, first_row, &eye);
        // The leaf of the last hit, tried first (each row starts afresh, so that bands of rows
        // find the leaves one pass over the image finds).
        let mut last: Option<usize> = None;
        for (r, ((slot, ray), hit)) in out.iter_mut().zip(&eye).zip(hits).enumerate() {
            if r % row == 0 {
                last = None;
            }
            *slot = hit.and_then(|(t, tri)| {
                let point = ray.at(t);
                match hit_leaf(tr, point, ray.dir, tri, last) {
                    Some(leaf) => {
                        last = Some(leaf);
                        Some(Visible {
                            leaf: leaf as u32,
                            triangle: tri,
                            point,
                            to_eye: -ray.dir,
                        })
                    }
                    // No leaf that lists the triangle holds the point (rounding at a leaf's
                    // side): the march finds where it enters the leaves that do.
                    None => ray_intersect(tr, ray).map(|(t, leaf, tri)| Visible {
                        leaf: leaf as u32,
                        triangle: tri,
                        point: ray.at(t),
                        to_eye: -ray.dir,
                    }),
                }
            });
        }
        Ok(())
    }

    /// The shader of every eye ray's visible point `visible` ([`Shader::eye_rays`] of all the
    /// rows, in order): refused unless there is one per eye ray of `camera` and each names a
    /// leaf and triangle of `tr`.
    pub fn from_eye_rays(
        tr: &Transport<'_>,
        camera: Camera,
        options: ShadeOptions,
        visible: Vec<Option<Visible>>,
    ) -> Result<Self> {
        camera.validate()?;
        Self::from_eye_rays_with(tr, camera, options, visible, None)
    }

    /// [`Self::from_eye_rays`] with the footprints the eye rays were found on
    /// ([`Self::eye_raster`]), which the counting of emitter edges reuses
    /// ([`ShadeOptions::edge_samples`]).
    pub fn from_eye_rays_on(
        raster: &EyeRaster,
        tr: &Transport<'_>,
        options: ShadeOptions,
        visible: Vec<Option<Visible>>,
    ) -> Result<Self> {
        let camera = *raster.camera();
        camera.validate()?;
        Self::from_eye_rays_with(tr, camera, options, visible, Some(raster))
    }

    fn from_eye_rays_with(
        tr: &Transport<'_>,
        camera: Camera,
        options: ShadeOptions,
        visible: Vec<Option<Visible>>,
        raster: Option<&EyeRaster>,
    ) -> Result<Self> {
        options.validate()?;
        let rays = options.rays_per_pixel() as usize;
        let expected = camera.width as usize * camera.height as usize * rays;
        let leaves = tr.octree.leaves().len();
        // The largest leaf and triangle any point names, plus one (0: no point), in one pass.
        let (leaf, triangle) = visible.iter().flatten().fold((0u64, 0u64), |(l, t), v| {
            (
                l.max(u64::from(v.leaf) + 1),
                t.max(u64::from(v.triangle) + 1),
            )
        });
        if visible.len() != expected || leaf > leaves as u64 || triangle > tr.facets.len() as u64 {
            return Err(FiatError::InvalidOption {
                field: "visible",
                value: format!("{} visible points", visible.len()),
                bound: format!(
                    "must be the {expected} eye rays of this camera, on this octree's leaves"
                ),
            });
        }
        let edges = if options.edge_samples > 1
            && tr
                .facets
                .iter()
                .any(|f| tr.reflectance.surface(f.material).ke.max_element() > 0.0)
        {
            let own;
            let raster = match raster {
                Some(r) => r,
                None => {
                    own = Self::eye_raster(tr, &camera);
                    &own
                }
            };
            crate::edge_coverage::measure(tr, raster, &camera, rays, &visible, options.edge_samples)
        } else {
            Vec::new()
        };
        Ok(Shader {
            octree: tr.octree.fingerprint(),
            camera,
            options,
            rays,
            visible,
            leaves,
            pixels_of_leaf: OnceLock::new(),
            edges,
        })
    }

    /// Bytes a shader of `camera` under `options` holds at most: a visible point per eye ray,
    /// and a leaf-list entry per pixel and leaf its rays meet (at most one per ray) (for
    /// [`crate::limits::MemoryPlan`]).
    #[must_use]
    pub fn bytes_for(camera: &Camera, options: &ShadeOptions) -> u64 {
        let per_ray = (std::mem::size_of::<Option<Visible>>() + std::mem::size_of::<u32>()) as u64;
        u64::from(camera.width)
            * u64::from(camera.height)
            * u64::from(options.rays_per_pixel())
            * per_ray
    }

    /// The camera.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The options it shades with.
    #[must_use]
    pub fn options(&self) -> ShadeOptions {
        self.options
    }

    /// A black LUB of this camera's size.
    #[must_use]
    pub fn new_lub(&self) -> Lub {
        Lub::new(self.camera.width, self.camera.height)
    }

    /// The visible point of pixel `i`'s first eye ray (row-major; the pixel's centre under
    /// one ray a pixel), if that ray meets the scene.
    #[must_use]
    pub fn visible(&self, i: usize) -> Option<&Visible> {
        self.visible[i * self.rays].as_ref()
    }

    /// The visible points of all of pixel `i`'s eye rays (`None` for a ray that meets nothing).
    #[must_use]
    pub fn samples(&self, i: usize) -> &[Option<Visible>] {
        &self.visible[i * self.rays..(i + 1) * self.rays]
    }

    /// The points of the gather lattices ([`Gather::Cached`]) that this view's eye rays read
    /// and that `view`'s light has not gathered yet, found from a sample of the eye rays (one
    /// in 4 pixels), of the sampled pixels `part, part + parts, ...`: sorted,
    /// without repeats. Empty under another mode. A strategy gathers them ahead, split among
    /// its threads ([`Shader::fill_lattice_points`]), so that threads shading neighbouring
    /// pixels do not wait on each other's gather of the same point.
    #[must_use]
    pub fn missing_lattice_points(
        &self,
        view: &LightView<'_>,
        part: usize,
        parts: usize,
    ) -> Vec<LatticePoint> {
        let tr = &view.transport;
        if self.options.gather != Gather::Cached || !view.splits_direct(Gather::Cached) {
            return Vec::new();
        }
        let Some(lattices) = view.cache.lattices(tr, self.options.cache_rays) else {
            return Vec::new();
        };
        let pixels = self.visible.len() / self.rays.max(1);
        let mut out = Vec::new();
        let step = MISSING_STRIDE * parts.max(1);
        for i in (part * MISSING_STRIDE..pixels).step_by(step) {
            let Some(v) = self.visible[i * self.rays] else {
                continue;
            };
            let facet = &tr.facets[v.triangle as usize];
            let back = facet.normal.dot(v.to_eye) <= 0.0;
            lattices.each_missing(&facet.triangle, v.triangle, back, v.point, |index| {
                out.push(LatticePoint {
                    triangle: v.triangle,
                    back,
                    index: index as u32,
                });
            });
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Gathers the lattice points `points` ([`Shader::missing_lattice_points`]) of `view`'s
    /// light that are not known yet, as a pixel reading them would.
    pub fn fill_lattice_points(&self, view: &LightView<'_>, points: &[LatticePoint]) {
        let tr = &view.transport;
        let Some(lattices) = view.cache.lattices(tr, self.options.cache_rays) else {
            return;
        };
        for p in points {
            let Some(facet) = tr.facets.get(p.triangle as usize) else {
                continue;
            };
            lattices.fill(&facet.triangle, p.triangle, p.back, p.index as usize, |q| {
                gather_lattice_point(view, p.triangle, p.back, q, lattices.rays())
            });
        }
    }

    /// The pixels whose visible point lies in `leaf`.
    #[must_use]
    pub fn pixels_of(&self, leaf: usize) -> &[u32] {
        &self.pixels_by_leaf()[leaf]
    }

    /// The pixels of every leaf, each pixel listed once in each leaf its rays meet, sorted on
    /// first use.
    fn pixels_by_leaf(&self) -> &[Vec<u32>] {
        self.pixels_of_leaf.get_or_init(|| {
            let mut pixels_of_leaf: Vec<Vec<u32>> = vec![Vec::new(); self.leaves];
            for (i, v) in self.visible.iter().enumerate() {
                if let Some(v) = v {
                    let pixel = (i / self.rays) as u32;
                    let list = &mut pixels_of_leaf[v.leaf as usize];
                    if list.last() != Some(&pixel) {
                        list.push(pixel);
                    }
                }
            }
            pixels_of_leaf
        })
    }

    /// Whether this shader fits the octree of `tr`: built from a solver of the same scene and
    /// settings (the same [`crate::Octree::fingerprint`]), so that its visible points, which
    /// index that octree's leaves and triangles, are valid there. A solve resumed from a saved
    /// solution fits the shader of the solver it was saved from.
    #[must_use]
    pub fn fits(&self, tr: &Transport<'_>) -> bool {
        self.octree == tr.octree.fingerprint()
    }

    /// Panics unless the shader fits `view` ([`Shader::fits`]): its visible points would
    /// read another octree's leaves, which is wrong light or an index out of bounds.
    #[inline]
    fn check(&self, view: &LightView<'_>) {
        assert!(
            self.fits(&view.transport),
            "this Shader was built for another octree (another scene or settings): build it \
             from the solver that shades it, Shader::new(&solver.transport(), ..), or check \
             Shader::fits first"
        );
    }

    /// The radiance of pixel `i`.
    ///
    /// # Panics
    /// If the shader does not fit `view` ([`Shader::fits`]).
    #[must_use]
    pub fn shade_pixel(&self, view: &LightView<'_>, i: usize) -> Vec3 {
        self.check(view);
        if let Some(l) = self.shade_pixel_on_edge(view, i) {
            return l.as_vec3();
        }
        if let Some(l) = self.shade_pixel_shared(view, i) {
            return l.as_vec3();
        }
        self.mean(i, |v, grid| gather(view, v, self.options, grid).0)
            .as_vec3()
    }

    /// [`Self::shade_pixel`] where all of the pixel's eye rays meet one diffuse triangle in
    /// one leaf under [`Gather::Cached`]: what is smooth across the pixel, the lattice's
    /// bounced light and the light of the emitters nothing there can hide (Lambert's formula
    /// alone), is read once at the rays' mean point; what has edges, the shadowed emitters
    /// and directional lights, per ray. `None` where the pixel does not qualify, or where the
    /// lattice has no value there (the pixel is gathered ray by ray).
    fn shade_pixel_shared(&self, view: &LightView<'_>, i: usize) -> Option<DVec3> {
        let rays = self.samples(i);
        let first = rays.first()?.as_ref()?;
        if rays.len() < 2
            || self.options.gather != Gather::Cached
            || !view.splits_direct(Gather::Cached)
        {
            return None;
        }
        let tr = &view.transport;
        let facet = &tr.facets[first.triangle as usize];
        if tr.reflectance.surface(facet.material).is_glossy() {
            return None;
        }
        let mut mean = Vec3::ZERO;
        for v in rays {
            let v = v.as_ref()?;
            if v.triangle != first.triangle || v.leaf != first.leaf {
                return None;
            }
            mean += v.point;
        }
        let p = mean / rays.len() as f32;
        let (leaf, tri) = (first.leaf as usize, first.triangle);
        let r = rays
            .iter()
            .flatten()
            .map(|v| (v.point - p).length())
            .fold(0.0f32, f32::max);
        if !view.direct.unoccluded_smooth(tr, leaf, tri, p, r) {
            return None; // next to an emitter: its light curves within the pixel
        }
        let surface = tr.reflectance.surface(facet.material);
        // The eye sees one side of the plane from all of a pixel's rays.
        let front = facet.normal.dot(first.to_eye) > 0.0;
        let m = if front { facet.normal } else { -facet.normal };
        // The lattice's light: the mean of the rays' readings, each lattice point read once
        // (read at the mean point instead, it moved a pixel by up to 0.7% where the rays
        // straddle a lattice cell's edge: scene 2, 40 x 40).
        let mut points = [Vec3::ZERO; crate::gather_cache::MAX_MEAN_POINTS];
        let e = if rays.len() <= points.len() {
            for (slot, v) in points.iter_mut().zip(rays.iter().flatten()) {
                *slot = v.point;
            }
            cached_gather_mean(
                view,
                first,
                &points[..rays.len()],
                m,
                self.options.cache_rays,
            )?
        } else {
            let mut e = DVec3::ZERO;
            for v in rays.iter().flatten() {
                e += cached_gather(view, v, m, self.options.cache_rays)? / rays.len() as f64;
            }
            e
        };
        let mut l = surface.kd / PI * e;
        if front {
            l += surface.ke;
        }
        // Each ray's own direct light: none where every light is an unoccluded emitter.
        if !view.direct.only_unoccluded(tr, leaf, tri) {
            let side = self.options.pixel_samples as usize;
            let mut sum = DVec3::ZERO;
            for (k, v) in rays.iter().flatten().enumerate() {
                let grid = GatherGrid {
                    unoccluded: false,
                    ..GatherGrid::of_eye_ray(self.options.gather_rays, side, k)
                };
                let ms = view
                    .normals
                    .facing(tri, &facet.triangle, facet.normal, v.point, v.to_eye);
                sum += view
                    .direct
                    .reflected_share(tr, leaf, tri, v.point, ms, v.to_eye, grid.strata())
                    .0;
            }
            l += sum / rays.len() as f64;
        }
        let ms = view
            .normals
            .facing(tri, &facet.triangle, facet.normal, p, first.to_eye);
        Some(l + view.direct.unoccluded(tr, leaf, tri, p, ms).0)
    }

    /// [`Self::shade_pixel`] where an emitter's edge crosses pixel `i` ([`crate::edge_coverage`]):
    /// the mean radiance of its eye rays that see the emitter (or the emitter's own, where
    /// none does) and of those that do not, weighed by the share of the pixel the emitter
    /// covers. `None` where the pixel is not on an edge, or where every eye ray sees the
    /// emitter (the other side's light is unknown there: the rays' mean stands).
    fn shade_pixel_on_edge(&self, view: &LightView<'_>, i: usize) -> Option<DVec3> {
        let k = self.edges.binary_search_by_key(&(i as u32), |e| e.0).ok()?;
        let cover = self.edges[k].1;
        let tr = &view.transport;
        let s = self.options.pixel_samples as usize;
        let (mut lit, mut dark) = ((DVec3::ZERO, 0usize), (DVec3::ZERO, 0usize));
        for (n, v) in self.samples(i).iter().enumerate() {
            let grid = if self.rays == 1 {
                GatherGrid::whole(self.options.gather_rays)
            } else {
                GatherGrid::of_eye_ray(self.options.gather_rays, s, n)
            };
            match v {
                Some(v) if crate::edge_coverage::sees_emitter(tr, v) => {
                    lit.0 += gather(view, v, self.options, grid).0;
                    lit.1 += 1;
                }
                Some(v) => {
                    dark.0 += gather(view, v, self.options, grid).0;
                    dark.1 += 1;
                }
                None => dark.1 += 1,
            }
        }
        if dark.1 == 0 {
            return None;
        }
        let lit = if lit.1 > 0 {
            lit.0 / lit.1 as f64
        } else {
            cover.radiance
        };
        let dark = dark.0 / dark.1 as f64;
        Some(lit * cover.fraction + dark * (1.0 - cover.fraction))
    }

    /// The mean of `f` over pixel `i`'s eye rays, each with its cells of the pixel's gather
    /// grid ([`GatherGrid`]), zero for a ray that meets nothing.
    fn mean(&self, i: usize, f: impl Fn(&Visible, GatherGrid) -> DVec3) -> DVec3 {
        let rays = self.samples(i);
        if rays.len() == 1 {
            let grid = GatherGrid::whole(self.options.gather_rays);
            return rays[0].as_ref().map_or(DVec3::ZERO, |v| f(v, grid));
        }
        let s = self.options.pixel_samples as usize;
        let sum: DVec3 = rays
            .iter()
            .enumerate()
            .filter_map(|(k, v)| {
                let grid = GatherGrid::of_eye_ray(self.options.gather_rays, s, k);
                v.as_ref().map(|v| f(v, grid))
            })
            .sum();
        sum / rays.len() as f64
    }

    /// The irradiance at the visible points of pixel `i`, averaged over its eye rays (zero for
    /// a ray that meets nothing).
    ///
    /// # Panics
    /// If the shader does not fit `view` ([`Shader::fits`]).
    #[must_use]
    pub fn irradiance_at(&self, view: &LightView<'_>, i: usize) -> DVec3 {
        self.check(view);
        self.mean(i, |v, grid| gather(view, v, self.options, grid).1)
    }

    /// `ShadeCell` (Figure 3b): re-shades the pixels whose visible point lies in `leaf`.
    pub fn shade_cell(&self, view: &LightView<'_>, leaf: usize, lub: &mut Lub) {
        for &i in &self.pixels_by_leaf()[leaf] {
            lub.pixels[i as usize] = self.shade_pixel(view, i as usize);
        }
    }

    /// Shades every pixel.
    pub fn shade_all(&self, view: &LightView<'_>, lub: &mut Lub) {
        for i in 0..lub.pixels.len() {
            lub.pixels[i] = self.shade_pixel(view, i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::GatherGrid;

    /// The cell of the unit square a point of the grid lies in, on a grid of `total` a side.
    fn cell(p: (f32, f32), total: usize) -> (usize, usize) {
        ((p.0 * total as f32) as usize, (p.1 * total as f32) as usize)
    }

    #[test]
    fn the_eye_rays_of_a_pixel_share_one_gather_grid_each_cell_once() {
        for (rays, s) in [
            (64, 1),
            (64, 2),
            (64, 3),
            (64, 4),
            (50, 2),
            (1, 3),
            (4096, 16),
        ] {
            let whole = GatherGrid::whole(rays).side;
            let grids: Vec<GatherGrid> = (0..s * s)
                .map(|k| {
                    if s == 1 {
                        GatherGrid::whole(rays)
                    } else {
                        GatherGrid::of_eye_ray(rays, s, k)
                    }
                })
                .collect();
            let side = grids[0].side;
            let total = side * s;
            assert!(
                total >= whole,
                "{rays} rays, {s}: at least the rays asked for"
            );
            assert!(
                total < whole + s,
                "{rays} rays, {s}: rounded up by less than s"
            );
            let mut seen = vec![0u32; total * total];
            for (k, g) in grids.iter().enumerate() {
                for i in 0..g.count() {
                    let p = g.point(i, 0x5eed ^ k as u64);
                    assert!((0.0..1.0).contains(&p.0) && (0.0..1.0).contains(&p.1));
                    let (u, v) = cell(p, total);
                    seen[v * total + u] += 1;
                }
            }
            assert!(
                seen.iter().all(|&n| n == 1),
                "{rays} rays, {s} a side: {seen:?}"
            );
        }
    }
}

#[cfg(test)]
mod shared_pixel_tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// A pixel that reads its smooth light once at its rays' mean point is the pixel whose
    /// rays each read it (the lattice is linear between its points, the unoccluded emitters'
    /// light smooth across a pixel), in scene 2 (every emitter unoccluded) and the Cornell box
    /// (the blocks shadow the lamp: per-ray shadow rays kept).
    #[test]
    fn a_pixel_read_once_at_its_mean_point_is_the_mean_of_its_rays() {
        for (scene, shared_at_least) in [(scenes::scene2(), 0.6), (scenes::cornell_box(), 0.4)] {
            let options = SolveOptions::default()
                .with_max_depth(2)
                .with_sexels(2)
                .with_threshold(2e-2);
            let mut solver = Solver::new(&scene, options).unwrap();
            solver.solve();
            let camera = Camera {
                width: 40,
                height: 40,
                ..scene.camera.unwrap()
            };
            let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
            let view = solver.light_view();
            let (mut shared, mut worst) = (0, 0.0f64);
            for i in 0..(camera.width * camera.height) as usize {
                let Some(once) = shader.shade_pixel_shared(&view, i) else {
                    continue;
                };
                shared += 1;
                let each = shader.mean(i, |v, grid| gather(&view, v, shader.options, grid).0);
                let d = ((once - each).abs() / each.max(DVec3::splat(1e-3))).max_element();
                worst = worst.max(d);
            }
            let n = (camera.width * camera.height) as f64;
            println!(
                "{}: {shared} of {n} pixels shared, worst {worst:.2e}",
                scene.name
            );
            assert!(
                shared as f64 > shared_at_least * n,
                "{}: {shared} pixels shared",
                scene.name
            );
            assert!(worst < 1e-3, "{}: worst pixel {worst}", scene.name);
        }
    }
}

#[cfg(test)]
mod first_hit_tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// Gather rays from points of every triangle, in cosine directions about both of its
    /// sides: the scene's hierarchy and the leaf located at its hit give the triangle, leaf
    /// and distance the octree's march gives. Scene 2 has too few triangles for a hierarchy
    /// (the plain loop), the Cornell box and scene 1 have one.
    #[test]
    fn the_scene_hierarchy_meets_what_the_march_meets() {
        for scene in [scenes::scene2(), scenes::cornell_box(), scenes::scene1()] {
            let options = SolveOptions::default().with_max_depth(4).with_sexels(2);
            let solver = Solver::new(&scene, options).unwrap();
            let tr = solver.transport();
            let has = tr.octree.scene_bvh().has(0);
            assert_eq!(has, tr.facets.len() > crate::leaf_bvh::BVH_ABOVE);
            let (mut rays, mut met, mut differ) = (0usize, 0usize, Vec::new());
            let size = tr.octree.root().size().max_element();
            for leaf in 0..tr.octree.leaves().len() {
                let bounds = tr.octree.leaf(leaf).bounds;
                for &tri in tr.octree.leaf_triangles(leaf) {
                    let f = &tr.facets[tri as usize];
                    let v = f.triangle.v;
                    for (i, (a, b)) in [(0.3f32, 0.2f32), (0.1, 0.7), (0.6, 0.3)]
                        .into_iter()
                        .enumerate()
                    {
                        let p = v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b;
                        if !bounds.contains(p) {
                            continue;
                        }
                        for (side, m) in [f.normal, -f.normal].into_iter().enumerate() {
                            for k in 0..8u64 {
                                let seed = mix(u64::from(tri) << 12
                                    | (i as u64) << 8
                                    | (side as u64) << 5
                                    | k);
                                let (a, b) = (
                                    crate::sampling::unit(seed),
                                    crate::sampling::unit(mix(seed)),
                                );
                                let ray = Ray::new(p, cosine_direction(m, a, b));
                                let ours = first_hit(&tr, leaf, ray, Some(tri));
                                let theirs = march(&tr, leaf, ray, 0.0, 0.0, Some(tri));
                                rays += 1;
                                met += usize::from(theirs.is_some());
                                let same = match (ours, theirs) {
                                    (Some((t, l, a)), Some((u, j, b))) => {
                                        a == b && l == j && (t - u).abs() <= 1e-5 * size
                                    }
                                    (None, None) => true,
                                    _ => false,
                                };
                                if !same {
                                    differ.push((leaf, tri, ray, ours, theirs));
                                }
                            }
                        }
                    }
                }
            }
            let name = &scene.name;
            println!("{name}: {rays} rays, {met} met, hierarchy {has}");
            assert!(
                rays > 500 && met > rays / 4,
                "{name}: {rays} rays, {met} met"
            );
            assert!(
                differ.is_empty(),
                "{name}: {} of {rays} differ: {:?}",
                differ.len(),
                &differ[..differ.len().min(4)]
            );
        }
    }
}

#[cfg(test)]
mod lattice_direct_tests {
    use super::*;
    use crate::{scenes, SolveOptions, Solver};

    /// The direct light a gather ray's diffuse hit reads from its triangle's lattice is the
    /// exact stratified direct light ([`DirectLight::reflected`]) interpolated: on scene 2
    /// (every emitter wholly seen, the light smooth) within 0.2% of it in the mean at random
    /// points of both sides of every diffuse triangle; on the Cornell box (the blocks'
    /// shadows, interpolated across a lattice spacing) within 1% (measured: 0.07% and 0.3%).
    #[test]
    fn the_hits_direct_light_is_the_exact_one_interpolated() {
        for (scene, mean_at_most) in [(scenes::scene2(), 0.002), (scenes::cornell_box(), 0.01)] {
            let options = SolveOptions::default().with_max_depth(3).with_sexels(3);
            let solver = Solver::new(&scene, options).unwrap();
            let view = solver.light_view();
            let tr = &view.transport;
            let (mut n, mut sum, mut total) = (0usize, 0.0f64, 0.0f64);
            for (tri, f) in tr.facets.iter().enumerate() {
                let s = tr.reflectance.surface(f.material);
                if s.is_glossy() || s.ke.max_element() > 0.0 {
                    continue;
                }
                for back in [false, true] {
                    let m = if back { -f.normal } else { f.normal };
                    for k in 0..64u64 {
                        let z = mix((tri as u64) << 8 | u64::from(back) << 7 | k);
                        let (a, b) = (crate::sampling::unit(z), crate::sampling::unit(mix(z)));
                        let p = crate::sampling::triangle_point(&f.triangle.v, a, b);
                        let Some(leaf) = hit_leaf(tr, p, -m, tri as u32, None) else {
                            continue;
                        };
                        let exact = view.direct.reflected(tr, leaf, tri as u32, p, m, m).1;
                        let Some(read) = lattice_direct(&view, tri as u32, back, p) else {
                            continue;
                        };
                        n += 1;
                        sum += (read - exact).abs().element_sum();
                        total += exact.element_sum();
                    }
                }
            }
            let mean = sum / total;
            println!("{}: {n} points, mean relative error {mean:.2e}", scene.name);
            assert!(n > 300 && total > 0.0, "{}: {n} points", scene.name);
            assert!(mean < mean_at_most, "{}: mean error {mean}", scene.name);
        }
    }

    /// A sunlit patch's edges are steps, which a linear interpolation moves light across
    /// (found in a window room turned 30 degrees: its back wall, lit by the patch, read 3.4%
    /// dark): over a floor under a roof holed by a square, the sun oblique to both, the direct
    /// light the gather rays' hits take (from the lattice where it is smooth there, else the
    /// exact light) sums to the exact light's sum at the same points within 1%, where
    /// interpolating everywhere misses it by more than 2%. Readings: 0.60% dark with the
    /// fallback (the same at spreads 0.02 to 0.5: the corners read lit or dark; what is left
    /// are the patch's corners inside small triangles whose three points all read dark), 4.1%
    /// dark without.
    #[test]
    fn a_sunlit_patch_keeps_its_light_in_the_hits_direct_light() {
        let mut scene = crate::Scene::new("patch under a hole");
        let white = scene.add_material(crate::Material::diffuse("white", Vec3::splat(0.5)));
        let black = scene.add_material(crate::Material::diffuse("black", Vec3::ZERO));
        let at = |x0: f32, x1: f32, z0: f32, z1: f32, y: f32| {
            [
                Vec3::new(x0, y, z0),
                Vec3::new(x0, y, z1),
                Vec3::new(x1, y, z1),
                Vec3::new(x1, y, z0),
            ]
        };
        let [a, b, c, d] = at(0.0, 1.0, 0.0, 1.0, 0.0);
        scene.add_quad(a, b, c, d, white);
        for (x0, x1, z0, z1) in [
            (0.0, 1.0, 0.0, 0.37),
            (0.0, 1.0, 0.71, 1.0),
            (0.0, 0.33, 0.37, 0.71),
            (0.62, 1.0, 0.37, 0.71),
        ] {
            // The roof faces down, into the room.
            let [a, b, c, d] = at(x0, x1, z0, z1, 0.6);
            scene.add_quad(d, c, b, a, black);
        }
        scene.directional_lights.push(crate::DirectionalLight {
            direction: Vec3::new(0.35, -1.0, 0.22).normalize(),
            irradiance: Vec3::ONE,
        });
        let options = SolveOptions::default().with_max_depth(3).with_sexels(4);
        let solver = Solver::new(&scene, options).unwrap();
        let view = solver.light_view();
        let tr = &view.transport;
        let (mut with, mut without, mut exact, mut sampled) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for (tri, f) in tr.facets.iter().enumerate() {
            if f.material != white {
                continue;
            }
            let m = f.normal;
            for k in 0..4096u64 {
                let z = mix((tri as u64) << 16 | k);
                let (a, b) = (crate::sampling::unit(z), crate::sampling::unit(mix(z)));
                let q = crate::sampling::triangle_point(&f.triangle.v, a, b);
                let Some(leaf) = hit_leaf(tr, q, -m, tri as u32, None) else {
                    continue;
                };
                let e = view.direct.reflected(tr, leaf, tri as u32, q, m, m).1.x;
                let read = lattice_direct(&view, tri as u32, false, q);
                sampled += usize::from(read.is_none());
                with += read.map_or(e, |r| r.x);
                without +=
                    lattice_direct_within(&view, tri as u32, false, q, f64::MAX).map_or(e, |r| r.x);
                exact += e;
            }
        }
        let (with, without) = (with / exact - 1.0, without / exact - 1.0);
        println!("read / exact - 1: {with:.2e} with the fallback ({sampled} points sampled), {without:.2e} without");
        assert!(exact > 10.0, "the patch is lit: {exact}");
        assert!(with.abs() < 0.01, "with the fallback: {with:.2e}");
        assert!(
            without.abs() > 0.02,
            "the scene tests no edge: {without:.2e}"
        );
    }
}
