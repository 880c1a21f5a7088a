//! The solver loop (paper section 2, docs/design.md section 4): options, setup (octree, light
//! field, sources), the choice of the next cell, and the bookkeeping after each balance.
//!
//! Owns the order of work and the budgets. The light transport itself is in [`crate::balance`];
//! a parallel strategy replaces only the balancing of one cell ([`Solver::balance_with`]).

use crate::balance::{
    Arrival, DirectOutlet, Facet, Hit, HitBins, KernelConfig, Outlet, Scratch, Transport,
};
use crate::budget::{Budget, CellBudget, Tally};
use crate::crossing::FaceCrossings;
use crate::directions::{DirectionSet, Face};
use crate::error::{FiatError, Result};
use crate::field::{sexel, FieldLayout, LightField};
use crate::geometry::{Ray, Triangle};
use crate::hit_paths::HitPaths;
use crate::lights::{emitter_samples, split_direction};
use crate::lobe_sums::LobeSums;
use crate::octree::{Octree, MAX_SUPPORTED_DEPTH};
use crate::paths::BeamPaths;
use crate::progress::Progress;
use crate::reflectance::{Normalisation, Reflectance};
use crate::scene::Scene;
use crate::setup::{Serial, Setup};
use crate::shoot::{Sample, Shot};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;
use std::ops::ControlFlow;

/// Settings of a solve. Every field is checked by [`SolveOptions::validate`] before anything
/// large is allocated.
///
/// Marked `#[non_exhaustive]`, since settings are added as the solver grows: build one from
/// [`SolveOptions::default`] and its `with_*` setters (or assign its fields).
///
/// ```
/// let options = fiat_core::SolveOptions::default().with_directions(48).with_max_depth(2);
/// assert_eq!((options.directions, options.max_depth, options.sexels), (48, 2, 4));
/// options.validate()?;
/// # Ok::<(), fiat_core::FiatError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct SolveOptions {
    /// Number of directions D, one of [`crate::SUPPORTED_DIRECTIONS`]. Default 192 (the paper's).
    pub directions: usize,
    /// Sexels per face side N (N x N per face), 1..=256. Default 4.
    pub sexels: usize,
    /// A cell with more triangles than this is split, >= 1. Default 4.
    pub max_objects: usize,
    /// Deepest subdivision, 0..=16. Default 3.
    pub max_depth: u32,
    /// Stop when unprocessed power < `threshold` x emitted power; in (0, 1). Default 1e-3.
    /// A directional light's emitted power is what its shot rays bring to the scene's surfaces
    /// (those that meet none are not booked), as beams (`sun_rays` 0) what enters the root
    /// cube.
    pub threshold: f64,
    /// Lobe normalisation. Default [`Normalisation::Exact`].
    pub normalisation: Normalisation,
    /// Stop after this many balances, if set. Default none.
    pub max_balances: Option<usize>,
    /// Each beam is traced as `beam_rays^2` parallel sub-rays, 1..=16. Default 1 (central ray).
    pub beam_rays: usize,
    /// Carry misses straight through empty leaves (no false scattering there, and empty leaves
    /// hold no light). Default true.
    pub skip_empty: bool,
    /// Longest chain of hits inside one cell, 1..=1000. Default 64.
    pub max_intra_bounces: u32,
    /// Spatial sampling of surfaces, `m` in 1..=64: a merged intra-cell bin is sent on from the
    /// centroids of the `m^2` congruent sub-triangles of its triangle that lie in the cell, and
    /// every emitter is sampled at least that finely. Default 1: from the centroid of the
    /// triangle's part in the cell. Larger `m` removes the lumping of intra-cell light by
    /// triangle (what a narrow lobe shows most: the glossy furnace needs 8) at `m^2` times the
    /// work of each intra-cell generation.
    pub surface_samples: usize,
    /// A beam that leaves a cell arrives on the next cell's face as its footprint, split by
    /// area among the sexels it covers ([`crate::kernel::Transport::propagate_beam`]); off, it goes
    /// whole to the sexel of its central ray (the paper's `FindDestinationSexel`). Default
    /// true: a lit plane split over cells is far less lumpy (mean error 41-60% -> 2-19%); a
    /// solve of scene 2a costs 1.8 times the instructions, a render of scene 2 1.36 times.
    pub beam_footprints: bool,
    /// Rays an area emitter's sample point shoots its first flight as, in continuous
    /// cosine-distributed directions, each to its first hit ([`crate::kernel::Transport::cast_sample`]);
    /// 0..=2^20, 0 for the paper's `DistribLight` of the emission over the D directions. A
    /// triangle with more than 64 samples spreads 64 x this over them (at least 16 each).
    /// Default 1024: along the D directions a small emitter's light arrives as shifted spots
    /// (the Cornell box's floor, leaf by leaf against the reference: 16.6% L1 at D = 192).
    pub emission_rays: usize,
    /// Rays across each side of a root cube's face that a directional light's first flight
    /// is shot as: parallel, along its exact direction, on a jittered grid over the faces it
    /// enters, each to its first hit ([`crate::kernel::Transport::cast_sun`]); 0..=1024, 0
    /// for beams split over the three nearest of the D directions, entering at the root's
    /// faces (docs/design.md section 3). Default 256: as beams, an opening is passed or not by
    /// each beam's central ray (a skylight of 0.4 m read 8% small at 4 sexels), and the sunlit
    /// patch below it is three shifted copies of it.
    pub sun_rays: usize,
    /// Largest light field allowed, in bytes. Default 4 GiB.
    pub memory_limit_bytes: u64,
    /// Stop balancing once this much time has passed since this run of the solve began (its
    /// first balance after the solver was built or last stopped), if set: a solve stopped by
    /// it can be continued for as long again. Default none.
    pub time_limit: Option<std::time::Duration>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            directions: 192,
            sexels: 4,
            max_objects: 4,
            max_depth: 3,
            threshold: 1e-3,
            normalisation: Normalisation::Exact,
            max_balances: None,
            beam_rays: 1,
            skip_empty: true,
            max_intra_bounces: 64,
            surface_samples: 1,
            beam_footprints: true,
            emission_rays: 1024,
            sun_rays: 256,
            memory_limit_bytes: 4 << 30,
            time_limit: None,
        }
    }
}

with_setters!(SolveOptions {
    with_directions => directions: usize,
    with_sexels => sexels: usize,
    with_max_objects => max_objects: usize,
    with_max_depth => max_depth: u32,
    with_threshold => threshold: f64,
    with_normalisation => normalisation: Normalisation,
    with_max_balances => max_balances: Option<usize>,
    with_beam_rays => beam_rays: usize,
    with_skip_empty => skip_empty: bool,
    with_max_intra_bounces => max_intra_bounces: u32,
    with_surface_samples => surface_samples: usize,
    with_beam_footprints => beam_footprints: bool,
    with_emission_rays => emission_rays: usize,
    with_sun_rays => sun_rays: usize,
    with_memory_limit_bytes => memory_limit_bytes: u64,
    with_time_limit => time_limit: Option<std::time::Duration>,
});

fn invalid(field: &'static str, value: impl ToString, bound: &str) -> FiatError {
    FiatError::InvalidOption {
        field,
        value: value.to_string(),
        bound: bound.to_owned(),
    }
}

impl SolveOptions {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        DirectionSet::check_count(self.directions)?;
        if !(1..=256).contains(&self.sexels) {
            return Err(invalid("sexels", self.sexels, "must be in 1..=256"));
        }
        if self.max_objects < 1 {
            return Err(invalid("max_objects", self.max_objects, "must be >= 1"));
        }
        if self.max_depth > MAX_SUPPORTED_DEPTH {
            return Err(invalid(
                "max_depth",
                self.max_depth,
                &format!("must be <= {MAX_SUPPORTED_DEPTH}"),
            ));
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(invalid("threshold", self.threshold, "must be in (0, 1)"));
        }
        if !(1..=16).contains(&self.beam_rays) {
            return Err(invalid("beam_rays", self.beam_rays, "must be in 1..=16"));
        }
        if !(1..=1000).contains(&self.max_intra_bounces) {
            return Err(invalid(
                "max_intra_bounces",
                self.max_intra_bounces,
                "must be in 1..=1000",
            ));
        }
        if !(1..=64).contains(&self.surface_samples) {
            return Err(invalid(
                "surface_samples",
                self.surface_samples,
                "must be in 1..=64",
            ));
        }
        if self.emission_rays > 1 << 20 {
            return Err(invalid(
                "emission_rays",
                self.emission_rays,
                "must be in 0..=1048576",
            ));
        }
        if self.sun_rays > 1024 {
            return Err(invalid("sun_rays", self.sun_rays, "must be in 0..=1024"));
        }
        if self.time_limit.is_some_and(|t| t.is_zero()) {
            return Err(invalid("time_limit", "0 s", "must be > 0 when set"));
        }
        if self.memory_limit_bytes == 0 {
            return Err(invalid(
                "memory_limit_bytes",
                self.memory_limit_bytes,
                "must be > 0",
            ));
        }
        Ok(())
    }

    /// Bytes one cell's beams take at these settings: the solve's light field, the field of
    /// its first flight ([`Solver::first_flight`]), which shading allocates once, the
    /// estimate of the cell's beam paths ([`BeamPaths`]) and its face crossings
    /// ([`FaceCrossings`]).
    #[must_use]
    pub fn bytes_per_cell(&self) -> u64 {
        self.bytes_per_cell_for(self.directions)
    }

    /// [`Self::bytes_per_cell`] of a field that holds `directions` of the directions (a slice
    /// of a distributed solve).
    #[must_use]
    pub fn bytes_per_cell_for(&self, directions: usize) -> u64 {
        let beams = directions * 3 * self.sexels * self.sexels;
        FIELDS * LightField::estimate_bytes(1, directions, self.sexels)
            + BeamPaths::estimate_bytes(beams)
            + FaceCrossings::estimate_bytes(1, self.sexels)
    }
}

/// Light fields a solver holds at most: its own and its first flight's.
const FIELDS: u64 = 2;

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum StopReason {
    /// Unprocessed power fell below the threshold.
    Converged,
    /// `max_balances` was reached.
    BalanceLimit,
    /// No cell held power (nothing left to balance).
    Exhausted,
    /// `time_limit` passed.
    TimeLimit,
    /// The observer of a progressive solve asked to stop.
    Cancelled,
    /// The solver's [`crate::Interrupt`] was raised (another thread, or Ctrl-C in `render`).
    Interrupted,
    /// Not stopped: the report was taken between balances of a running solve.
    Running,
}

impl std::fmt::Display for StopReason {
    /// In words: "converged", "balance limit", ...
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StopReason::Converged => "converged",
            StopReason::BalanceLimit => "balance limit",
            StopReason::Exhausted => "exhausted",
            StopReason::TimeLimit => "time limit",
            StopReason::Cancelled => "cancelled",
            StopReason::Interrupted => "interrupted",
            StopReason::Running => "running",
        })
    }
}

/// A balancer of one cell, as the solve loops take it ([`Solver::solve_observed_with`],
/// [`Solver::solve_progressive_with`]): given the kernels' data, the leaf, both beam arrays,
/// the tally to fill and reusable scratch, it must do what [`Transport::balance_cell`] does.
/// Any closure of those arguments is one; a parallel strategy's `balance_cell` is the usual.
pub trait BalanceCell:
    FnMut(&Transport<'_>, usize, &mut [Vec3], &mut [Vec3], &mut Tally, &mut Scratch)
{
}

impl<F> BalanceCell for F where
    F: FnMut(&Transport<'_>, usize, &mut [Vec3], &mut [Vec3], &mut Tally, &mut Scratch)
{
}

/// What a finished [`Solver::solve`] reports.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveReport {
    /// Why it stopped.
    pub stop: StopReason,
    /// Balances made in total.
    pub balances: usize,
    /// The budget at the end.
    pub budget: Budget,
}

/// The serial FIAT solver: owns the octree, light field and budgets of one scene.
pub struct Solver {
    options: SolveOptions,
    dirs: DirectionSet,
    octree: Octree,
    reflectance: Reflectance,
    facets: Vec<Facet>,
    crossings: FaceCrossings,
    /// Where every beam goes ([`BeamPaths`]), shared with the first-flight solve; `None` for
    /// a field too large for them.
    paths: Option<std::sync::Arc<BeamPaths>>,
    /// The cells' sources and where their directions go ([`HitPaths`]); `None` for the
    /// first-flight solve, whose surfaces send nothing on.
    hit_paths: Option<HitPaths>,
    /// The room this solver's two tables share, until it is settled ([`Self::settle_tables`]);
    /// `None` where the beam paths are another solver's or there are not both tables.
    table_room: Option<u64>,
    /// The balance count at which the tables are next looked at, and the hit paths' bytes
    /// then.
    table_check: (usize, u64),
    /// The tables were filled before the solve ([`Self::trace_beam_paths`]): their room stays
    /// as it is, so that the balances store nothing more.
    tables_traced: std::sync::atomic::AtomicBool,
    field: LightField,
    budget: Budget,
    cells: Vec<CellBudget>,
    balances: usize,
    tally: Tally,
    scratch: Scratch,
    intra: IntraLight,
    /// Leaves whose light changed since [`Solver::take_dirty`] was last called.
    dirty: Vec<bool>,
    /// When this run of the solve began: its first step after the solver was built or last
    /// stopped ([`SolveOptions::time_limit`] counts from it); `None` between runs.
    clock: Option<std::time::Instant>,
    /// Why the last run stopped, until the next balance.
    last_stop: Option<StopReason>,
    cancelled: bool,
    /// Checked before every balance ([`Solver::set_interrupt`]).
    interrupt: Option<crate::interrupt::Interrupt>,
    /// Directional lights (travel direction, irradiance), for shading's direct light.
    directional: Vec<(Vec3, DVec3)>,
    /// The scene's vertex normals, which shading reads ([`crate::normals`]).
    normals: std::sync::Arc<crate::normals::VertexNormals>,
    /// The scene with every surface black, whose solve is the light's first flight alone
    /// ([`Solver::first_flight`]); `None` in that solver itself.
    black: Option<Box<Scene>>,
    /// Whether this is a first-flight solve itself.
    is_first_flight: bool,
    /// Some source's first flight is shot: some triangle emits and `emission_rays > 0`, or
    /// some directional light shines and `sun_rays > 0`.
    shot_emission: bool,
    first_flight: std::sync::OnceLock<Option<Box<Solver>>>,
    /// [`Scene::fingerprint`] of the scene it was built for.
    fingerprint: u64,
    /// Shading's light sources and their visibility, built on first use (they depend on the
    /// scene alone).
    direct: std::sync::OnceLock<std::sync::Arc<crate::direct::DirectLight>>,
    /// The surface light and the gather lattices of the last view, and the balance count they
    /// belong to, so views of the same light share them.
    surface: std::sync::Mutex<Option<SharedLight>>,
}

/// What the views of one light share: the balance count, the surface light replayed from the
/// beams, the lattices of [`crate::shade::Gather::Cached`], and where the intra-cell light
/// arrives ([`crate::intra_reach::IntraReach`], built on first use).
type SharedLight = (
    usize,
    std::sync::Arc<crate::surface::SurfaceLight>,
    std::sync::Arc<crate::gather_cache::GatherCache>,
    crate::shade::SharedReach,
);

/// Emitter samples of one triangle that each shoot the full `emission_rays`.
const FULL_SAMPLES: usize = 64;

/// Leaves whose first-flight arrivals are binned at once on the setup's threads (their bins
/// held together until distributed).
const BINNED_LEAVES: usize = 64;

/// Shot rays cast at a time in the setup (their ends are held until booked: 64 bytes each).
const CAST_RAYS: usize = 1 << 16;

/// The fewest rays an emitter sample shoots when its triangle's budget is spread (scene 2a's
/// emitter, 4,096 samples: block L1 2.84% at 16 rays a sample as at 256).
const MIN_SAMPLE_RAYS: usize = 16;

/// The generations of intra-cell light that a leaf's first-flight arrivals start (the bins of
/// `light`, with its tally and hit storage): each generation's hits booked, then sent on by
/// `distribute`; `source` sets the cut-off ([`Transport::generations`]).
fn arrivals_generations(
    tr: &Transport<'_>,
    leaf: usize,
    light: (&mut Tally, &mut HitBins, &mut Vec<Hit>),
    source: DVec3,
    pending: &mut [Vec3],
    setup: &mut impl Setup,
) {
    let (tally, bins, store) = light;
    tr.generations(leaf, tally, bins, store, source, |hits, tally, bins| {
        for h in hits {
            tr.book_hit(h, tally);
        }
        setup.distribute(tr, leaf, hits, pending, tally, bins);
    });
}

/// `scene` with every material black (emission kept): its light stops at the first hit.
fn black_copy(scene: &Scene) -> Scene {
    let mut black = scene.clone();
    for m in &mut black.materials {
        m.kd = Vec3::ZERO;
        m.ks = Vec3::ZERO;
    }
    black.camera = None;
    black
}

pub use crate::intra::IntraLight;

/// Beam `index`: in `pending` (the held run from field index `offset`) if held there, else
/// its copy in `shadow` (a beam of a direction another slice holds).
fn held_or_shadow<'a>(
    pending: &'a mut [Vec3],
    offset: usize,
    shadow: &'a mut std::collections::HashMap<usize, Vec3>,
    index: usize,
) -> &'a mut Vec3 {
    match index.checked_sub(offset) {
        Some(i) if i < pending.len() => &mut pending[i],
        _ => shadow.entry(index).or_default(),
    }
}

/// The outlet of a directional light's beams carried through empty leaves: the held run of
/// the field, and shadow copies of the beams of the directions a slice does not hold.
struct InjectOutlet<'a> {
    pending: &'a mut [Vec3],
    offset: usize,
    shadow: &'a mut std::collections::HashMap<usize, Vec3>,
    tally: &'a mut Tally,
    bins: &'a mut HitBins,
    transport: &'a Transport<'a>,
}

impl Outlet for InjectOutlet<'_> {
    fn tally(&mut self) -> &mut Tally {
        self.tally
    }

    fn deposit(&mut self, slot: usize, index: usize, power: DVec3) {
        let beam = held_or_shadow(self.pending, self.offset, self.shadow, index);
        let stored = crate::balance::add_to_beam(beam, power);
        self.tally.deposit(slot, power, stored);
    }

    fn hit(&mut self, arrival: Arrival) {
        self.bins.add(arrival, self.transport);
    }
}

impl std::fmt::Debug for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solver")
            .field("options", &self.options)
            .field("leaves", &self.octree.leaves().len())
            .field("light_field_bytes", &self.field.bytes())
            .field("beam_paths_bytes", &self.paths.as_ref().map(|p| p.bytes()))
            .field(
                "hit_paths_bytes",
                &self.hit_paths.as_ref().map(HitPaths::bytes),
            )
            .field("balances", &self.balances)
            .field("budget", &self.budget)
            .finish_non_exhaustive()
    }
}

impl Solver {
    /// Validates scene and options, builds the octree and light field, and puts the power of
    /// every source into the field.
    pub fn new(scene: &Scene, options: SolveOptions) -> Result<Solver> {
        Self::new_with(scene, options, Serial)
    }

    /// [`Solver::new`] with `setup` scheduling the first flight of the area emitters: the
    /// `DistribLight` of their light (and of its intra-cell generations), a batch of hits per
    /// leaf, and the casting of their shot rays ([`Setup`]). The hook through which a parallel
    /// strategy shares the setup's light transport; it must do what the kernels do, and the
    /// solver is then the same whatever it is ([`Serial`] runs it on the calling thread).
    pub fn new_with(scene: &Scene, options: SolveOptions, setup: impl Setup) -> Result<Solver> {
        Self::construct(scene, options, setup, false, None)
    }

    /// [`Solver::prepare`] holding the beams of directions `owned` alone
    /// ([`crate::slice::SliceSolver`]); lit by [`Solver::light`] with a setup that
    /// distributes into those directions only and books what every slice's distribution
    /// booked.
    pub(crate) fn prepare_slice(
        scene: &Scene,
        options: SolveOptions,
        owned: std::ops::Range<usize>,
    ) -> Result<Solver> {
        Self::prepare_owned(scene, options, false, None, Some(owned))
    }

    /// [`Solver::new_with`]; `first_flight` builds the black solve of
    /// [`Solver::first_flight`] (its intra-cell light binned by direction, no black copy of
    /// its own).
    fn construct(
        scene: &Scene,
        options: SolveOptions,
        setup: impl Setup,
        first_flight: bool,
        shared_paths: Option<Option<std::sync::Arc<BeamPaths>>>,
    ) -> Result<Solver> {
        Self::prepare(scene, options, first_flight, shared_paths)?.light(scene, setup)
    }

    /// Puts the light of every source of `scene` (the scene this solver was prepared for)
    /// into the dark field, the area emitters' distributed by `setup`.
    pub(crate) fn light(mut self, scene: &Scene, mut setup: impl Setup) -> Result<Solver> {
        // Every cell's sources, on the setup's threads: found lazily, the first thread to
        // reach a cell finds them while the others wait for it.
        let tr = self.transport();
        if let Some(paths) = tr.hit_paths {
            setup.for_each(tr.layout.cells(), &|slot| {
                let _ = paths.sources(&tr, tr.layout.leaf_of(slot));
            });
        }
        let solver = &mut self;
        // Directional light first, into a dark field: a slice then books the beams of other
        // directions as their owners store them, from shadow copies of those beams alone.
        let mut shadow = std::collections::HashMap::new();
        for (i, l) in scene.directional_lights.iter().enumerate() {
            let (w, e) = (l.direction, l.irradiance.as_dvec3());
            if solver.options.sun_rays > 0 {
                solver.shoot_directional(i as u64, w, e, &mut setup);
            } else {
                solver.inject_directional(w, e, &mut shadow);
            }
        }
        drop(shadow);
        solver.emit_area_lights(scene, setup);
        if solver.budget.emitted.max_element() <= 0.0 {
            return Err(FiatError::NoLight);
        }
        Ok(self)
    }

    /// Validates scene and options and builds the octree, the light field (dark) and the
    /// reflectance: everything but the light. What [`crate::checkpoint`] fills from a file.
    /// `shared_paths`: the beam paths of a solver of the same geometry and options (the
    /// first flight's parent), instead of tracing them again.
    pub(crate) fn prepare(
        scene: &Scene,
        options: SolveOptions,
        first_flight: bool,
        shared_paths: Option<Option<std::sync::Arc<BeamPaths>>>,
    ) -> Result<Solver> {
        Self::prepare_owned(scene, options, first_flight, shared_paths, None)
    }

    /// [`Solver::prepare`], the field holding directions `owned` alone (all with `None`).
    fn prepare_owned(
        scene: &Scene,
        options: SolveOptions,
        first_flight: bool,
        shared_paths: Option<Option<std::sync::Arc<BeamPaths>>>,
        owned: Option<std::ops::Range<usize>>,
    ) -> Result<Solver> {
        options.validate()?;
        scene.validate()?;
        let dirs = DirectionSet::new(options.directions)?;
        let owned = owned.unwrap_or(0..options.directions);
        if owned.start >= owned.end || owned.end > options.directions {
            return Err(FiatError::InvalidOption {
                field: "owned directions",
                value: format!("{}..{}", owned.start, owned.end),
                bound: format!("a non-empty range within 0..{}", options.directions),
            });
        }
        let per_cell = options.bytes_per_cell_for(owned.len());
        let max_cells = options.memory_limit_bytes / per_cell.max(1);
        // Empty leaves hold no light when misses are carried through them, but still cost
        // octree memory; allow some of them.
        let max_leaves = if options.skip_empty {
            max_cells.saturating_mul(8)
        } else {
            max_cells
        };
        let triangles: Vec<Triangle> = scene.triangles.iter().map(|t| t.triangle).collect();
        let too_large = |leaves: u64| FiatError::TooLarge {
            estimate_bytes: leaves * per_cell,
            limit_bytes: options.memory_limit_bytes,
            leaves,
            directions: options.directions,
            sexels: options.sexels,
        };
        let octree = Octree::build(
            &triangles,
            options.max_objects,
            options.max_depth,
            max_leaves.min(usize::MAX as u64) as usize,
        )
        .map_err(|e| too_large(e.leaves as u64))?;
        let layout = FieldLayout::new(
            &octree,
            options.directions,
            options.sexels,
            options.skip_empty,
        );
        // The light field (pending and gathered, and a copy of each for the first flight or a
        // checkpoint), the beam paths and the face crossings of the cells that hold light,
        // before any of them is allocated (the crossings of empty leaves are a few bytes).
        // The exact normalisation keeps a lobe sum per glossy side and incoming direction.
        let glossy_sides = if options.normalisation == Normalisation::Exact {
            let glossy = |t: &&crate::scene::SceneTriangle| {
                scene.materials[t.material as usize].ks.max_element() > 0.0
            };
            2 * scene.triangles.iter().filter(glossy).count()
        } else {
            0
        };
        let estimate = layout.cells() as u64 * per_cell
            + FaceCrossings::estimate_cut_bytes(octree.face_triangle_count())
            + LobeSums::estimate_bytes(glossy_sides, options.directions);
        if estimate > options.memory_limit_bytes {
            return Err(too_large(layout.cells() as u64));
        }
        let field = LightField::slice(layout, owned);
        let mut reflectance = Reflectance::new(&scene.materials, &dirs, options.normalisation);
        let mut facets = Facet::prepare(scene, &dirs, &mut reflectance);
        // Facets small enough to be cut into half-sexel patches in every leaf may share their
        // hits with nearly parallel neighbours ([`crate::facet_groups`]).
        let finest = octree
            .leaves()
            .iter()
            .map(|l| l.side())
            .fold(f32::INFINITY, f32::min)
            / options.sexels as f32;
        crate::facet_groups::assign(
            &mut facets,
            &reflectance,
            crate::balance::LARGE_TRIANGLE * finest * finest,
        );
        let crossings = FaceCrossings::build(&octree, &triangles, options.sexels);
        // The tables may take what the field and the crossings leave of the limit, within the
        // light field's own size, with the crossings and the lobe sums (issue 15: the field
        // and its tables within twice the field).
        let room = {
            let rest = FIELDS * field.bytes() + crossings.bytes();
            let cap = field
                .bytes()
                .saturating_sub(crossings.bytes() + reflectance.sums_bytes());
            options.memory_limit_bytes.saturating_sub(rest).min(cap)
        };
        // The paths depend on the geometry and on the beam settings alone, not on the
        // settings of the bins (`intra_by_direction`, `shot_emission`).
        let tr = Transport {
            dirs: &dirs,
            octree: &octree,
            reflectance: &reflectance,
            facets: &facets,
            layout: field.layout(),
            crossings: &crossings,
            paths: None,
            hit_paths: None,
            config: Self::kernel_config_of(&options, false, false),
        };
        // The hit paths first, as much as they are expected to need: a source's run serves
        // every hit of the source in every balance and generation, where a beam's path serves
        // one beam a balance (scene 1 solved in 12 s with every run kept and no beam paths, 21 s
        // with the room shared half and half). The first-flight solve sends nothing on.
        let kept = tr.layout.len() < HitPaths::MAX_BEAMS
            && tr.facets.len() < HitPaths::MAX_TRIANGLES as usize;
        let hit_paths = (!first_flight && kept).then(|| {
            let sources = HitPaths::source_bytes(HitPaths::source_bound(&tr), options.directions);
            // The beam paths keep their slots and the cells' first hits, where those take
            // at most an eighth of the room (a byte a sub-ray: with one sub-ray a beam, a
            // twenty-fourth of the field).
            let first = BeamPaths::first_hit_bytes(&tr);
            let first = if first <= room / 8 { first } else { 0 };
            let room = room.saturating_sub(BeamPaths::slot_bytes(&tr) + first);
            let limit = (HitPaths::expected_run_bytes(&tr) + sources).min(room);
            (sources, limit)
        });
        if let Some((sources, _)) = hit_paths {
            let estimate = estimate + sources;
            if estimate > options.memory_limit_bytes {
                return Err(FiatError::OverMemory {
                    estimate_bytes: estimate,
                    limit_bytes: options.memory_limit_bytes,
                    largest: format!(
                        "the light field and its tables, then the cells' sources \
                         ({sources} bytes at most, for {} cells that hold light)",
                        field.layout().cells()
                    ),
                });
            }
        }
        let owns_paths = shared_paths.is_none();
        let paths = match shared_paths {
            Some(p) => p,
            // Runs beyond the limit are traced each time they are balanced.
            None => {
                let limit = room.saturating_sub(hit_paths.map_or(0, |h| h.1));
                BeamPaths::new(&tr, limit).map(std::sync::Arc::new)
            }
        };
        let hit_paths =
            hit_paths.map(|(sources, limit)| HitPaths::new(field.layout().cells(), limit, sources));
        let table_room = (owns_paths && paths.is_some() && hit_paths.is_some()).then_some(room);
        let cells = vec![CellBudget::default(); octree.leaves().len()];
        let tally = Tally::new(field.layout().cells());
        let leaves = octree.leaves().len();
        Ok(Solver {
            options,
            dirs,
            octree,
            reflectance,
            facets,
            crossings,
            paths,
            hit_paths,
            table_room,
            table_check: (field.layout().cells().max(1), 0),
            tables_traced: std::sync::atomic::AtomicBool::new(false),
            field,
            budget: Budget::default(),
            cells,
            balances: 0,
            tally,
            scratch: Scratch::default(),
            intra: IntraLight::new(),
            dirty: vec![true; leaves],
            clock: None,
            last_stop: None,
            cancelled: false,
            interrupt: None,
            directional: scene
                .directional_lights
                .iter()
                .map(|l| (l.direction, l.irradiance.as_dvec3()))
                .collect(),
            normals: std::sync::Arc::new(scene.vertex_normals()),
            black: (!first_flight).then(|| Box::new(black_copy(scene))),
            is_first_flight: first_flight,
            shot_emission: (options.emission_rays > 0
                && scene
                    .triangles
                    .iter()
                    .any(|t| scene.materials[t.material as usize].ke.max_element() > 0.0))
                || (options.sun_rays > 0 && !scene.directional_lights.is_empty()),
            first_flight: std::sync::OnceLock::new(),
            fingerprint: scene.fingerprint(),
            direct: std::sync::OnceLock::new(),
            surface: std::sync::Mutex::new(None),
        })
    }

    /// The options of this solver's first flight: its own, without the limits that would stop
    /// it early.
    fn first_flight_options(&self) -> SolveOptions {
        SolveOptions {
            max_balances: None,
            time_limit: None,
            ..self.options
        }
    }

    /// The solve of the same scene with every surface black, run once on first use: the light
    /// of the emitters and directional lights up to its first hit, beam for beam as this
    /// solver's field holds it (the kernels are linear, and black surfaces send nothing on).
    /// Shading subtracts it from the field and adds direct light exactly instead
    /// ([`crate::direct`]). `None` in a first-flight solver itself.
    pub fn first_flight(&self) -> Option<&Solver> {
        self.first_flight_with(Serial)
    }

    /// [`Self::first_flight`], its setup scheduled by `setup` if it is made now (a parallel
    /// caller's pool casting its shot rays): the same solve either way.
    pub fn first_flight_with(&self, setup: impl Setup) -> Option<&Solver> {
        let black = self.black.as_ref()?;
        self.first_flight
            .get_or_init(|| {
                // The same geometry and options as this solver, which validated them; a
                // failure here leaves shading without the split (the field's light as it is).
                let mut first = self.black_solver(black, None, setup).ok()?;
                first.solve();
                Some(Box::new(first))
            })
            .as_deref()
    }

    /// The kernels' view of this solver's data, and the field arrays to write.
    fn parts(
        &mut self,
    ) -> (
        Transport<'_>,
        &mut [Vec3],
        &mut [Vec3],
        &mut Tally,
        &mut Scratch,
    ) {
        let config = self.kernel_config();
        let (layout, pending, gathered) = self.field.parts_mut();
        let t = Transport {
            dirs: &self.dirs,
            octree: &self.octree,
            reflectance: &self.reflectance,
            facets: &self.facets,
            layout,
            crossings: &self.crossings,
            paths: self.paths.as_deref(),
            hit_paths: self.hit_paths.as_ref(),
            config,
        };
        (t, pending, gathered, &mut self.tally, &mut self.scratch)
    }

    /// Each area emitter sends `pi Ke A` from its sample points (docs/design.md section 3). The
    /// samples are batched per leaf (in leaf order, triangle order within a leaf) and each batch
    /// is shot ([`Setup::cast`]) or distributed ([`Setup::distribute`]) by `setup`, then
    /// inter-reflected within the leaf.
    fn emit_area_lights(&mut self, scene: &Scene, mut setup: impl Setup) {
        let n = self.options.sexels;
        let rays = self.options.emission_rays;
        let spacing = self
            .octree
            .leaves()
            .iter()
            .map(|l| l.side())
            .fold(f32::INFINITY, f32::min)
            / n as f32;
        let mut batches: Vec<(usize, Hit)> = Vec::new();
        let mut remote: Vec<(usize, Arrival)> = Vec::new();
        let offset = self.field.offset();
        // Rays a sample of each triangle shoots: `rays`, for up to [`FULL_SAMPLES`] samples;
        // a triangle with more spreads that budget over them, at least [`MIN_SAMPLE_RAYS`] each.
        let mut per_sample = vec![0usize; scene.triangles.len()];
        {
            let (tr, ..) = self.parts();
            for (ti, t) in scene.triangles.iter().enumerate() {
                let ke = scene.materials[t.material as usize].ke.as_dvec3();
                if ke.max_element() <= 0.0 {
                    continue;
                }
                let total = ke * PI * t.triangle.area();
                let normal = tr.facets[ti].normal;
                let samples = emitter_samples(&t.triangle, spacing, 64, tr.config.surface_samples);
                per_sample[ti] = (rays * FULL_SAMPLES / samples.len().max(1))
                    .clamp(MIN_SAMPLE_RAYS.min(rays), rays);
                for (point, share) in samples {
                    let leaf = tr.octree.locate(point, normal);
                    batches.push((leaf, tr.emission(ti as u32, point, total * share)));
                }
            }
        }
        batches.sort_by_key(|&(leaf, _)| leaf);
        let mut hits: Vec<Hit> = Vec::new();
        let mut samples: Vec<Sample> = Vec::new();
        let mut shots: Vec<Vec<Shot>> = Vec::new();
        let mut start = 0;
        while start < batches.len() {
            let leaf = batches[start].0;
            let end = start + batches[start..].partition_point(|&(l, _)| l == leaf);
            hits.clear();
            hits.extend(batches[start..end].iter().map(|&(_, h)| h));
            start = end;
            let (tr, pending, _, tally, scratch) = self.parts();
            tally.clear();
            let mut bins = std::mem::take(&mut scratch.bins);
            bins.clear();
            if rays > 0 {
                // Shots deposit into no beam (they book remote arrivals as sent): any slice
                // books every shot alike.
                let mut out = DirectOutlet {
                    pending: &mut *pending,
                    offset,
                    tally: &mut *tally,
                    bins: &mut bins,
                    transport: &tr,
                };
                let mut hand_over = |at: usize, a: Arrival| remote.push((at, a));
                samples.clear();
                samples.extend(hits.iter().map(|h| Sample {
                    leaf,
                    triangle: h.triangle,
                    point: h.point,
                    power: h.power,
                    rays: per_sample[h.triangle as usize],
                    seed: (u64::from(h.triangle) << 32)
                        ^ u64::from(h.point.x.to_bits())
                        ^ u64::from(h.point.y.to_bits()).rotate_left(21)
                        ^ u64::from(h.point.z.to_bits()).rotate_left(42),
                }));
                // Cast a bounded number of rays at a time (their shots are held until booked),
                // then book them in the samples' order: the same light however they were cast.
                let mut first = 0;
                while first < samples.len() {
                    let (mut last, mut count) = (first, 0);
                    while last < samples.len()
                        && (last == first || count + samples[last].rays <= CAST_RAYS)
                    {
                        count += samples[last].rays;
                        last += 1;
                    }
                    shots.iter_mut().for_each(Vec::clear);
                    shots.resize_with(last - first, Vec::new);
                    setup.cast(&tr, &samples[first..last], &mut shots);
                    for (s, shot) in samples[first..last].iter().zip(&shots) {
                        tr.book_shots(shot, s.share(), &mut out, &mut hand_over);
                    }
                    first = last;
                }
            } else {
                setup.distribute(&tr, leaf, &hits, pending, tally, &mut bins);
            }
            // The shot rays' arrivals are held by no beam: kept as the cell's intra light.
            if rays > 0 {
                bins.record_all(tally);
            }
            // What the emitters sent is emitted power, not reflected power.
            let emitted = std::mem::take(&mut tally.reflected);
            let mut store = std::mem::take(&mut scratch.hits);
            let light = (&mut *tally, &mut bins, &mut store);
            arrivals_generations(&tr, leaf, light, emitted, pending, &mut setup);
            scratch.hits = store;
            scratch.bins = bins;
            self.cells[leaf].emitted += emitted;
            self.budget.emitted += emitted;
            self.merge(leaf, DVec3::ZERO);
        }
        self.distribute_arrivals(remote, &mut setup);
    }

    /// Shot rays' arrivals in leaves that did not shoot them, each booked as sent to its leaf,
    /// distributed leaf by leaf (in leaf order, then in the order they were shot) as a balance
    /// would its beams' hits. Each leaf's arrivals are binned apart from the others', so a
    /// batch of leaves is binned on the setup's threads first (the same bins, in the same
    /// order, as one by one).
    fn distribute_arrivals(&mut self, mut remote: Vec<(usize, Arrival)>, setup: &mut impl Setup) {
        remote.sort_by_key(|&(leaf, _)| leaf);
        let mut groups: Vec<std::ops::Range<usize>> = Vec::new();
        let mut start = 0;
        while start < remote.len() {
            let leaf = remote[start].0;
            let end = start + remote[start..].partition_point(|&(l, _)| l == leaf);
            groups.push(start..end);
            start = end;
        }
        for batch in groups.chunks(BINNED_LEAVES) {
            let binned: Vec<std::sync::OnceLock<(HitBins, DVec3)>> =
                batch.iter().map(|_| std::sync::OnceLock::new()).collect();
            {
                let tr = self.transport();
                setup.for_each(batch.len(), &|g| {
                    let mut bins = HitBins::default();
                    let mut source = DVec3::ZERO;
                    for &(_, a) in &remote[batch[g].clone()] {
                        source += a.power;
                        bins.add(a, &tr);
                    }
                    let _ = binned[g].set((bins, source));
                });
            }
            for (range, cell) in batch.iter().zip(binned) {
                let leaf = remote[range.start].0;
                let (tr, pending, _, tally, scratch) = self.parts();
                tally.clear();
                let (mut bins, source) = match cell.into_inner() {
                    Some(b) => b,
                    None => unreachable!("Setup::for_each runs every index"),
                };
                bins.record_all(tally);
                tally.processed += source;
                let mut store = std::mem::take(&mut scratch.hits);
                let light = (&mut *tally, &mut bins, &mut store);
                arrivals_generations(&tr, leaf, light, source, pending, setup);
                scratch.hits = store;
                self.merge(leaf, source);
            }
        }
    }

    /// Directional light `light` (travelling along `direction`, of irradiance `irradiance`)
    /// shot as `sun_rays^2` parallel rays over each root face its exact direction enters (a
    /// face of area A with inward normal n takes `E A |w . n|`, docs/design.md section 3),
    /// each to its first hit ([`Transport::cast_sun`], cast on the setup's threads a batch of
    /// rows at a time, booked in the rays' order). The leaf a ray enters by emits its power
    /// and sends it to the leaf it arrives in; a ray that meets nothing is not booked (the
    /// light never enters the scene, [`SolveOptions::threshold`]); each batch's arrivals are
    /// distributed before the next is cast ([`Self::distribute_arrivals`]), so that what is
    /// held at once stays within [`CAST_RAYS`] rays' worth.
    fn shoot_directional(
        &mut self,
        light: u64,
        direction: Vec3,
        irradiance: DVec3,
        setup: &mut impl Setup,
    ) {
        let side = self.options.sun_rays;
        let w = direction.normalize();
        let extent = self.octree.root().max - self.octree.root().min;
        let rows_per_batch = (CAST_RAYS / side).max(1);
        let split = split_direction(&self.dirs, w);
        for axis in 0..3 {
            if w[axis] == 0.0 {
                continue;
            }
            let area = f64::from(extent[(axis + 1) % 3]) * f64::from(extent[(axis + 2) % 3]);
            let power = irradiance * (area * f64::from(w[axis].abs()) / (side * side) as f64);
            let seed = crate::sampling::mix(light << 2 | axis as u64);
            let mut first = 0;
            while first < side {
                let last = (first + rows_per_batch).min(side);
                let rows: Vec<std::sync::OnceLock<Vec<(usize, Shot)>>> =
                    (first..last).map(|_| std::sync::OnceLock::new()).collect();
                {
                    let tr = self.transport();
                    setup.for_each(last - first, &|r| {
                        let row = (first + r) * side..(first + r + 1) * side;
                        let shots = row
                            .map(|i| tr.cast_sun(tr.sun_ray(w, axis, side, i, seed), power))
                            .collect();
                        let _ = rows[r].set(shots);
                    });
                }
                let mut arrivals = Vec::new();
                for row in rows {
                    for (entry, shot) in row.into_inner().unwrap_or_default() {
                        self.book_sun_ray(entry, shot, power, (w, &split), &mut arrivals);
                    }
                }
                self.distribute_arrivals(arrivals, setup);
                first = last;
            }
        }
    }

    /// The books of one ray of [`Self::shoot_directional`], of `power`, that entered the root
    /// by leaf `entry` and ended as `shot`. The light travels along `w`, split over the
    /// directions of the set as `split` ([`split_direction`]): its arrival is kept as one
    /// arrival per direction of the split that meets the triangle from `w`'s side, its power
    /// shared by their weights times their cosines, so that a glossy surface reflects the
    /// lobes the beams of a split direction would (their mean about `w`), not the lobe of
    /// `w`'s nearest direction alone.
    fn book_sun_ray(
        &mut self,
        entry: usize,
        shot: Shot,
        power: DVec3,
        (w, split): (Vec3, &[(usize, f64)]),
        arrivals: &mut Vec<(usize, Arrival)>,
    ) {
        let (leaf, arrival) = match shot {
            // A ray that meets no surface never enters the scene's light: booked as emitted
            // and escaped, it would scale the emitted power, and with it the stop threshold,
            // by the empty part of the root cube, so that a scene turned in its cube (its
            // cube larger) stopped with more of its light unprocessed.
            Shot::Escaped => return,
            Shot::Local(a) => (entry, a),
            Shot::Remote { leaf, arrival, .. } => (leaf, arrival),
        };
        self.cells[entry].emitted += power;
        self.budget.emitted += power;
        self.cells[entry].sent += power;
        self.cells[leaf].received += power;
        self.cells[leaf].unprocessed += power;
        self.budget.unprocessed += power;
        self.dirty[leaf] = true;
        let n = self.facets[arrival.triangle as usize].normal;
        let side = w.dot(n);
        let weight = |d: usize| {
            let c = f64::from(self.dirs.get(d).dot(n));
            if (c > 0.0) == (side > 0.0) && c != 0.0 {
                c.abs()
            } else {
                0.0
            }
        };
        let total: f64 = split.iter().map(|&(d, k)| k * weight(d)).sum();
        if split.len() < 2 || total <= 0.0 {
            arrivals.push((leaf, arrival));
            return;
        }
        let mut left = arrival.power;
        let last = split.iter().rposition(|&(d, k)| k * weight(d) > 0.0);
        for (j, &(d, k)) in split.iter().enumerate() {
            let share = k * weight(d) / total;
            if share <= 0.0 {
                continue;
            }
            // The last share takes what the others leave: the arrivals sum to the ray's power.
            let p = if Some(j) == last {
                left
            } else {
                arrival.power * share
            };
            left -= p;
            arrivals.push((
                leaf,
                Arrival {
                    dir: d as u32,
                    power: p,
                    ..arrival
                },
            ));
        }
    }

    /// A directional light enters the root cube through the faces its (split) directions enter;
    /// a face of area A with inward normal n takes `E w_k A |d_k . n|` (docs/design.md section 3).
    /// Beams of directions the field does not hold (a slice's) are written into `shadow`
    /// instead, so every slice books what the beams' owners store.
    fn inject_directional(
        &mut self,
        direction: Vec3,
        irradiance: DVec3,
        shadow: &mut std::collections::HashMap<usize, Vec3>,
    ) {
        let n = self.options.sexels;
        let k = self.options.beam_rays;
        let offset = self.field.offset();
        for (d, weight) in split_direction(&self.dirs, direction) {
            let w = self.dirs.get(d);
            for leaf in 0..self.octree.leaves().len() {
                for axis in 0..3 {
                    let face = Face::entered_by(w, axis);
                    if !self.octree.on_root_boundary(leaf, face) {
                        continue;
                    }
                    let l = *self.octree.leaf(leaf);
                    let power =
                        irradiance * weight * (sexel::area(&l, n) as f64) * (w[axis].abs() as f64);
                    for s in 0..n * n {
                        self.cells[leaf].emitted += power;
                        self.budget.emitted += power;
                        let (tr, pending, _, tally, scratch) = self.parts();
                        match tr.layout.slot(leaf) {
                            Some(slot) => {
                                let idx = tr.layout.index(slot, d, axis, s);
                                let beam = held_or_shadow(pending, offset, &mut *shadow, idx);
                                let stored = crate::balance::add_to_beam(beam, power);
                                self.cells[leaf].unprocessed += stored;
                                self.cells[leaf].absorbed += power - stored;
                                self.budget.unprocessed += stored;
                                self.budget.absorbed += power - stored;
                                self.budget.rounding += power - stored;
                            }
                            None => {
                                // An empty boundary leaf holds no light: carry the beam on.
                                tally.clear();
                                let share = power / (k * k) as f64;
                                let mut out = InjectOutlet {
                                    pending,
                                    offset,
                                    shadow: &mut *shadow,
                                    tally,
                                    bins: &mut scratch.bins,
                                    transport: &tr,
                                };
                                for a in 0..k {
                                    for b in 0..k {
                                        let p = sexel::point(
                                            &l,
                                            face,
                                            n,
                                            s,
                                            (a as f32 + 0.5) / k as f32,
                                            (b as f32 + 0.5) / k as f32,
                                        );
                                        tr.propagate_beam(
                                            leaf,
                                            &Ray::new(p, w),
                                            d,
                                            share,
                                            face.axis,
                                            l.side() / (n * k) as f32,
                                            &mut out,
                                        );
                                    }
                                }
                                out.tally().processed += power;
                                self.cells[leaf].unprocessed += power;
                                self.budget.unprocessed += power;
                                self.merge(leaf, power);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Books `self.tally` (the balance of `leaf`, which held `tracked` unprocessed power by the
    /// books) into the budgets, and clears it.
    fn merge(&mut self, leaf: usize, tracked: DVec3) {
        let t = &self.tally;
        let residue = tracked - t.processed;
        let absorbed = t.incident - t.reflected + t.truncated + t.rounding + residue;
        let nl = t.normalisation_loss();
        let b = &mut self.budget;
        b.absorbed += absorbed;
        b.escaped += t.escaped;
        b.unprocessed += t.sent - tracked;
        b.normalisation_loss += nl;
        b.truncation_loss += t.truncated;
        b.rounding += t.rounding + residue;
        b.incident += t.incident;
        let c = &mut self.cells[leaf];
        c.absorbed += absorbed;
        c.escaped += t.escaped;
        c.sent += t.sent;
        c.unprocessed -= tracked;
        c.normalisation_loss += nl;
        for &s in &t.touched {
            let dest = self.field.layout().leaf_of(s as usize);
            let p = t.deposited[s as usize];
            self.cells[dest].received += p;
            self.cells[dest].unprocessed += p;
            self.dirty[dest] = true;
        }
        self.dirty[leaf] = true;
        for &(key, p) in &t.intra {
            *self.intra.entry((leaf as u32, key)).or_default() += p;
        }
        self.tally.clear();
    }

    /// The leaf with the most unprocessed power (sum of channels); ties go to the lower index.
    /// `None` when no cell holds power.
    #[must_use]
    ///
    /// Powers within 1e-9 relative of the largest count as ties, so that strategies whose f32
    /// writes round in another order still balance the same cells in the same order.
    pub fn next_cell(&self) -> Option<usize> {
        let best = self
            .cells
            .iter()
            .map(|c| c.unprocessed.element_sum())
            .fold(0.0, f64::max);
        if best <= 0.0 {
            return None;
        }
        self.cells
            .iter()
            .position(|c| c.unprocessed.element_sum() >= best * (1.0 - 1e-9))
    }

    /// Whether unprocessed power is below `threshold` x emitted.
    #[must_use]
    pub fn is_converged(&self) -> bool {
        self.budget.unprocessed.element_sum()
            < self.options.threshold * self.budget.emitted.element_sum()
    }

    /// Balances `leaf` with the serial `BalanceCell`.
    pub fn balance(&mut self, leaf: usize) {
        self.balance_with(leaf, |tr, pending, gathered, tally, scratch| {
            tr.balance_cell(leaf, pending, gathered, tally, scratch)
        });
    }

    /// Balances `leaf` with `f`, which must move every pending beam of the leaf to `gathered`
    /// and book everything in the tally, as [`Transport::balance_cell`] does. This is where a
    /// parallel strategy plugs in; the bookkeeping after it is the same for every strategy.
    pub fn balance_with(
        &mut self,
        leaf: usize,
        f: impl FnOnce(&Transport<'_>, &mut [Vec3], &mut [Vec3], &mut Tally, &mut Scratch),
    ) {
        let tracked = self.cells[leaf].unprocessed;
        {
            let (tr, pending, gathered, tally, scratch) = self.parts();
            tally.clear();
            f(&tr, pending, gathered, tally, scratch);
        }
        self.merge(leaf, tracked);
        self.cells[leaf].unprocessed = DVec3::ZERO;
        self.cells[leaf].balances += 1;
        self.balances += 1;
        self.settle_tables();
    }

    /// Once the hit paths stop growing, gives the room they were given and do not use to the
    /// beam paths. The hit paths get their expected need first ([`HitPaths::expected_run_bytes`]),
    /// a guess that read 1.2 to 2 times what they took on the built-in scenes, so that the beam
    /// paths of scene 2 kept 8.2 of their 10.2 MB while 2.1 MB lay unused. Every
    /// [`FieldLayout::cells`] balances the hit paths are looked at; when they grew by less than
    /// a 64th since the last look, their limit drops to what they hold and an eighth more, and the
    /// beam paths may take the rest. Which runs are stored changes, never the light.
    fn settle_tables(&mut self) {
        let Some(room) = self.table_room else {
            return;
        };
        if self
            .tables_traced
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            return;
        }
        if self.balances < self.table_check.0 {
            return;
        }
        let (Some(hits), Some(beams)) = (&self.hit_paths, &self.paths) else {
            return;
        };
        let used = hits.counted_bytes();
        let grown = used.saturating_sub(self.table_check.1);
        self.table_check = (self.balances + self.field.layout().cells().max(1), used);
        if grown.saturating_mul(64) > used {
            return;
        }
        let limit = hits.settle(used / 8);
        beams.raise_limit(room.saturating_sub(limit));
        self.table_room = None;
    }

    /// Why the solve would stop now, if it would.
    fn stop_reason(&self) -> Option<StopReason> {
        if self.is_converged() {
            Some(StopReason::Converged)
        } else if self.cancelled {
            Some(StopReason::Cancelled)
        } else if self.interrupt.as_ref().is_some_and(|i| i.is_raised()) {
            Some(StopReason::Interrupted)
        } else if self
            .options
            .max_balances
            .is_some_and(|m| self.balances >= m)
        {
            Some(StopReason::BalanceLimit)
        } else if self
            .options
            .time_limit
            .is_some_and(|t| self.clock.is_some_and(|c| c.elapsed() >= t))
        {
            Some(StopReason::TimeLimit)
        } else if self.next_cell().is_none() {
            Some(StopReason::Exhausted)
        } else {
            None
        }
    }

    /// Balances the next cell, if the solve is not finished; returns the leaf balanced. A
    /// stopped solve keeps its budget balanced: unprocessed power stays booked as such.
    pub fn step(&mut self) -> Option<usize> {
        self.step_with(|tr, leaf, pending, gathered, tally, scratch| {
            tr.balance_cell(leaf, pending, gathered, tally, scratch)
        })
    }

    /// [`Solver::step`] with another balancer of one cell (a parallel strategy): `f` gets the
    /// kernels' data, the leaf, both beam arrays, the tally to fill and reusable scratch.
    pub fn step_with(
        &mut self,
        f: impl FnOnce(&Transport<'_>, usize, &mut [Vec3], &mut [Vec3], &mut Tally, &mut Scratch),
    ) -> Option<usize> {
        self.clock.get_or_insert_with(std::time::Instant::now);
        let next = match self.stop_reason() {
            None => self.next_cell(),
            Some(_) => None,
        };
        let Some(leaf) = next else {
            // The run ends here: the next step starts a new one, with its own clock.
            self.last_stop = Some(self.stop_reason().unwrap_or(StopReason::Exhausted));
            self.clock = None;
            return None;
        };
        self.balance_with(leaf, |tr, pending, gathered, tally, scratch| {
            f(tr, leaf, pending, gathered, tally, scratch)
        });
        self.last_stop = None;
        Some(leaf)
    }

    /// How far the solve has come: balances made, the unprocessed fraction of the emitted
    /// power, and the time since this run began (zero between runs).
    #[must_use]
    pub fn progress(&self) -> Progress {
        Progress::new(
            self.balances,
            self.budget.unprocessed_fraction(),
            self.options.threshold,
            self.clock
                .map_or(std::time::Duration::ZERO, |c| c.elapsed()),
        )
    }

    /// Stops this solve at its next balance once `interrupt` is raised (from any thread), with
    /// [`StopReason::Interrupted`]: the budget stays balanced and the light so far is kept.
    /// A raised flag stops every later step too, until it is cleared.
    pub fn set_interrupt(&mut self, interrupt: crate::interrupt::Interrupt) {
        self.interrupt = Some(interrupt);
    }

    /// Balances cells, largest unprocessed power first, until converged or a limit is hit.
    pub fn solve(&mut self) -> SolveReport {
        self.solve_observed(|_| ControlFlow::Continue(()))
    }

    /// Solves like [`Solver::solve`], calling `observe` after every balance with the
    /// [`Progress`] so far; [`ControlFlow::Break`] stops the solve there
    /// ([`StopReason::Cancelled`]), its budget balanced, to be shaded, saved or continued.
    /// To stop it from another thread, give it an [`crate::Interrupt`].
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// let scene = fiat_core::scenes::scene2a();
    /// let options = fiat_core::SolveOptions::default().with_directions(48).with_max_depth(2);
    /// let mut solver = fiat_core::Solver::new(&scene, options)?;
    /// let report = solver.solve_observed(|p| {
    ///     eprintln!("{} balances, {:.0}% done", p.balances, 100.0 * p.fraction());
    ///     ControlFlow::Continue(())
    /// });
    /// assert_eq!(report.stop, fiat_core::StopReason::Converged);
    /// # Ok::<(), fiat_core::FiatError>(())
    /// ```
    pub fn solve_observed(
        &mut self,
        observe: impl FnMut(&Progress) -> ControlFlow<()>,
    ) -> SolveReport {
        self.solve_observed_with(observe, |tr, leaf, pending, gathered, tally, scratch| {
            tr.balance_cell(leaf, pending, gathered, tally, scratch)
        })
    }

    /// [`Solver::solve_observed`] with another balancer of one cell (a parallel strategy),
    /// as in [`Solver::step_with`].
    pub fn solve_observed_with(
        &mut self,
        mut observe: impl FnMut(&Progress) -> ControlFlow<()>,
        mut balance: impl BalanceCell,
    ) -> SolveReport {
        self.cancelled = false;
        while self.step_with(&mut balance).is_some() {
            if observe(&self.progress()).is_break() {
                self.cancel_run();
                break;
            }
        }
        self.report()
    }

    /// Ends the run at an observer's request: the report says [`StopReason::Cancelled`], and
    /// the next step starts a new run.
    fn cancel_run(&mut self) {
        self.cancelled = true;
        self.last_stop = Some(StopReason::Cancelled);
        self.clock = None;
    }

    /// The state now, as a report.
    #[must_use]
    pub fn report(&self) -> SolveReport {
        SolveReport {
            stop: self
                .stop_reason()
                .or(self.last_stop)
                .unwrap_or(StopReason::Running),
            balances: self.balances,
            budget: self.budget,
        }
    }

    /// The kernels' read-only view of this solver's data (for benchmarks and strategies that
    /// run kernels outside [`Solver::balance_with`]).
    #[must_use]
    pub fn transport(&self) -> Transport<'_> {
        Transport {
            dirs: &self.dirs,
            octree: &self.octree,
            reflectance: &self.reflectance,
            facets: &self.facets,
            layout: self.field.layout(),
            crossings: &self.crossings,
            paths: self.paths.as_deref(),
            hit_paths: self.hit_paths.as_ref(),
            config: self.kernel_config(),
        }
    }

    fn kernel_config(&self) -> KernelConfig {
        Self::kernel_config_of(&self.options, self.is_first_flight, self.shot_emission)
    }

    fn kernel_config_of(
        options: &SolveOptions,
        intra_by_direction: bool,
        shot_emission: bool,
    ) -> KernelConfig {
        KernelConfig {
            beam_rays: options.beam_rays,
            max_intra_bounces: options.max_intra_bounces,
            surface_samples: options.surface_samples,
            beam_footprints: options.beam_footprints,
            intra_by_direction,
            shot_emission,
        }
    }

    /// The light sources' visibility for direct light, made on first use and shared by
    /// every view.
    pub(crate) fn direct_light(&self) -> std::sync::Arc<crate::direct::DirectLight> {
        self.direct
            .get_or_init(|| {
                std::sync::Arc::new(crate::direct::DirectLight::new(
                    &self.transport(),
                    &self.directional,
                ))
            })
            .clone()
    }

    /// The scene's vertex normals, which shading reads.
    pub(crate) fn vertex_normals(&self) -> std::sync::Arc<crate::normals::VertexNormals> {
        self.normals.clone()
    }

    /// The first flight of this solver's slice of the field ([`Solver::first_flight`], the
    /// same directions held), prepared and lit by `setup`, not yet balanced; `None` in a
    /// first-flight solver itself.
    pub(crate) fn first_flight_slice(&self, setup: impl Setup) -> Option<Result<Solver>> {
        let black = self.black.as_ref()?;
        Some(self.black_solver(black, Some(self.field.owned()), setup))
    }

    /// The solver of this one's first flight (of `black`, its scene solved black, the
    /// directions `owned` held, all with `None`), prepared with this solver's beam paths and
    /// facet groups and lit by `setup`, not yet balanced. Black, every small facet is diffuse
    /// and would be grouped ([`crate::facet_groups`]), but shading subtracts the first
    /// flight's intra-cell light from this solve's bin by bin, so it must bin its arrivals
    /// under the same keys: with glossy facets grouped in the first flight alone, scene 1's
    /// ashtray, its sunlight shot as rays, read 6% bright.
    fn black_solver(
        &self,
        black: &Scene,
        owned: Option<std::ops::Range<usize>>,
        setup: impl Setup,
    ) -> Result<Solver> {
        let paths = Some(self.paths.clone());
        let mut first =
            Self::prepare_owned(black, self.first_flight_options(), true, paths, owned)?;
        for (f, parent) in first.facets.iter_mut().zip(&self.facets) {
            f.group = parent.group;
        }
        first.light(black, setup)
    }

    /// What shading reads: the beams (balanced and pending) and the intra-cell light.
    #[must_use]
    pub fn light_view(&self) -> crate::shade::LightView<'_> {
        let first = self.first_flight().map(|f| crate::shade::FieldView {
            pending: f.field.pending(),
            gathered: f.field.gathered(),
            intra: &f.intra,
            held: None,
        });
        let transport = self.transport();
        let direct = self.direct_light();
        // The surface light changes only with a balance (and the first flight, solved above
        // before any view): reuse the last one replayed at this balance count.
        let mut cache = self
            .surface
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let reuse = cache
            .as_ref()
            .filter(|(balances, ..)| *balances == self.balances)
            .map(|(_, s, g, r)| (s.clone(), (g.clone(), r.clone())));
        let (surface, shared) = reuse.unzip();
        let view = crate::shade::LightView::with_direct(
            transport,
            crate::shade::FieldView {
                pending: self.field.pending(),
                gathered: self.field.gathered(),
                intra: &self.intra,
                held: None,
            },
            first,
            direct,
            surface,
        );
        let view = view.with_normals(self.normals.clone());
        let view = match shared {
            Some((l, r)) => view.with_cache(l).with_reach(r),
            None => view,
        };
        *cache = Some((
            self.balances,
            view.surface.clone(),
            view.gather_cache().clone(),
            view.shared_reach().clone(),
        ));
        view
    }

    /// Shades the whole image of `shader` from the light field as it is now.
    ///
    /// # Panics
    /// If `shader` was built for another octree ([`crate::shade::Shader::fits`]); see
    /// [`Solver::try_render`].
    #[must_use]
    pub fn render(&self, shader: &crate::shade::Shader) -> crate::shade::Lub {
        let mut lub = shader.new_lub();
        shader.shade_all(&self.light_view(), &mut lub);
        lub
    }

    /// The solved light seen from `camera` under the default [`crate::ShadeOptions`]: builds
    /// the shader ([`crate::Shader::new`]) and shades every pixel on this thread. For another
    /// shading mode use [`Solver::shade_with`]; to shade many views, or a progressive image,
    /// keep a [`crate::Shader`] and call [`Solver::render`].
    ///
    /// ```
    /// use fiat_core::{scenes, Camera, SolveOptions, Solver};
    /// let scene = scenes::scene2a();
    /// let mut solver = Solver::new(&scene, SolveOptions::default().with_directions(48).with_max_depth(2))?;
    /// solver.solve();
    /// let image = solver.shade(Camera { width: 16, height: 16, ..scene.view() })?;
    /// assert!(image.pixels().iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
    /// # Ok::<(), fiat_core::FiatError>(())
    /// ```
    pub fn shade(&self, camera: crate::Camera) -> Result<crate::shade::Lub> {
        self.shade_with(camera, crate::ShadeOptions::default())
    }

    /// [`Solver::shade`] under `options`.
    pub fn shade_with(
        &self,
        camera: crate::Camera,
        options: crate::ShadeOptions,
    ) -> Result<crate::shade::Lub> {
        let shader = crate::shade::Shader::new(&self.transport(), camera, options)?;
        Ok(self.render(&shader))
    }

    /// [`Solver::render`], refusing a shader built for another octree (another scene or
    /// settings) with [`FiatError::ShaderMismatch`] instead of panicking.
    pub fn try_render(&self, shader: &crate::shade::Shader) -> Result<crate::shade::Lub> {
        if !shader.fits(&self.transport()) {
            return Err(FiatError::ShaderMismatch);
        }
        Ok(self.render(shader))
    }

    /// The leaves whose light changed since the last call (all of them the first time), so a
    /// progressive shader re-shades only their pixels.
    pub fn take_dirty(&mut self) -> Vec<usize> {
        let out = self
            .dirty
            .iter()
            .enumerate()
            .filter(|(_, &d)| d)
            .map(|(i, _)| i)
            .collect();
        self.dirty.iter_mut().for_each(|d| *d = false);
        out
    }

    /// Solves like [`Solver::solve`], and every `every` balances (and at the end) brings `lub`
    /// up to date by re-shading the cells whose light changed (every cell under a final
    /// gather), then calls `observe` with it.
    /// `observe` returns [`std::ops::ControlFlow::Break`] to stop the solve early.
    pub fn solve_progressive(
        &mut self,
        shader: &crate::shade::Shader,
        lub: &mut crate::shade::Lub,
        every: usize,
        observe: impl FnMut(&crate::shade::Lub, &Budget, usize) -> std::ops::ControlFlow<()>,
    ) -> SolveReport {
        self.solve_progressive_with(
            shader,
            lub,
            every,
            observe,
            |tr, leaf, pending, gathered, tally, scratch| {
                tr.balance_cell(leaf, pending, gathered, tally, scratch)
            },
        )
    }

    /// [`Solver::solve_progressive`] with another balancer of one cell (a parallel strategy),
    /// as in [`Solver::step_with`].
    pub fn solve_progressive_with(
        &mut self,
        shader: &crate::shade::Shader,
        lub: &mut crate::shade::Lub,
        every: usize,
        mut observe: impl FnMut(&crate::shade::Lub, &Budget, usize) -> std::ops::ControlFlow<()>,
        mut balance: impl BalanceCell,
    ) -> SolveReport {
        let every = every.max(1);
        self.cancelled = false;
        loop {
            let stepped = self.step_with(&mut balance).is_some();
            if !stepped || self.balances % every == 0 {
                if shader.options().gather.reads_other_cells() {
                    // A final gather reads other cells' light: every pixel may have changed.
                    self.dirty.iter_mut().for_each(|d| *d = true);
                }
                let view = self.light_view();
                for leaf in self
                    .dirty
                    .iter()
                    .enumerate()
                    .filter(|(_, &d)| d)
                    .map(|(i, _)| i)
                {
                    shader.shade_cell(&view, leaf, lub);
                }
                self.dirty.iter_mut().for_each(|d| *d = false);
                if observe(lub, &self.budget, self.balances).is_break() {
                    self.cancel_run();
                    break;
                }
                if !stepped {
                    break;
                }
            }
        }
        self.report()
    }

    /// Intra-cell light that arrived so far, per (leaf, bin).
    #[must_use]
    pub fn intra_light(&self) -> &IntraLight {
        &self.intra
    }

    /// The global budget.
    #[must_use]
    pub fn budget(&self) -> &Budget {
        &self.budget
    }

    /// Per-leaf budgets, indexed like [`Octree::leaves`].
    #[must_use]
    pub fn cells(&self) -> &[CellBudget] {
        &self.cells
    }

    /// The light field.
    #[must_use]
    pub fn field(&self) -> &LightField {
        &self.field
    }

    /// Where every beam goes, traced once ([`BeamPaths`]; shared with the first flight);
    /// `None` for a field of more than [`BeamPaths::MAX_BEAMS`] beams.
    #[must_use]
    pub fn beam_paths(&self) -> Option<&BeamPaths> {
        self.paths.as_deref()
    }

    /// The cells' sources and where their directions go ([`HitPaths`]); `None` for the
    /// first-flight solve.
    #[must_use]
    pub fn hit_paths(&self) -> Option<&HitPaths> {
        self.hit_paths.as_ref()
    }

    /// Traces the path of every beam now ([`BeamPaths::trace_all`]) and records the run of
    /// every cell's source ([`HitPaths::record_all`]) instead of each on its first use: for
    /// timings or a solve that must not allocate while it balances (as far as the tables'
    /// limits allow).
    pub fn trace_beam_paths(&self) {
        self.tables_traced
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let tr = self.transport();
        if let Some(p) = &self.paths {
            p.trace_all(&tr);
        }
        if let Some(h) = &self.hit_paths {
            h.record_all(&tr);
        }
    }

    /// The sexels of each leaf face that its triangles cross ([`FaceCrossings`]).
    #[must_use]
    pub fn face_crossings(&self) -> &FaceCrossings {
        &self.crossings
    }

    /// The octree.
    #[must_use]
    pub fn octree(&self) -> &Octree {
        &self.octree
    }

    /// The direction set.
    #[must_use]
    pub fn directions(&self) -> &DirectionSet {
        &self.dirs
    }

    /// The reflectance model.
    #[must_use]
    pub fn reflectance(&self) -> &Reflectance {
        &self.reflectance
    }

    /// The options the solver runs with.
    #[must_use]
    pub fn options(&self) -> &SolveOptions {
        &self.options
    }

    /// Balances made so far.
    #[must_use]
    pub fn balances(&self) -> usize {
        self.balances
    }

    /// [`Scene::fingerprint`] of the scene this solver was built for.
    #[must_use]
    pub fn scene_fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// The first flight if it was solved already (never solves it).
    pub(crate) fn solved_first_flight(&self) -> Option<&Solver> {
        self.first_flight.get().and_then(|f| f.as_deref())
    }

    /// The first flight's solver, prepared (dark) but not lit: what a saved first flight is
    /// loaded into. `None` in a first-flight solver itself.
    pub(crate) fn prepare_first_flight(&self) -> Option<Result<Solver>> {
        let black = self.black.as_ref()?;
        Some(Solver::prepare(
            black,
            self.first_flight_options(),
            true,
            Some(self.paths.clone()),
        ))
    }

    /// Installs a first flight loaded from a file; ignored if one is solved already.
    pub(crate) fn set_first_flight(&mut self, first: Solver) {
        // A solved first flight is the same light (the solve is deterministic): keep it.
        let _ = self.first_flight.set(Some(Box::new(first)));
    }

    /// The field's stored run of beams replaced by every direction's beams, `pending` and
    /// `gathered` in the layout's order (a slice's solve assembled); `None` if they have
    /// another length. The books are kept: they are every slice's.
    pub(crate) fn with_whole_field(
        mut self,
        pending: Vec<Vec3>,
        gathered: Vec<Vec3>,
    ) -> Option<Solver> {
        let layout = self.field.layout().clone();
        self.field = LightField::from_beams(layout, pending, gathered)?;
        self.dirty.iter_mut().for_each(|d| *d = true);
        Some(self)
    }

    /// This solver holding the beams of directions `owned` alone (its books kept: every
    /// slice's), its first flight and shading caches dropped; an empty range, or one beyond
    /// the directions the field holds, is [`FiatError::InvalidOption`].
    pub(crate) fn into_slice(mut self, owned: std::ops::Range<usize>) -> Result<Solver> {
        let have = self.field.owned();
        if owned.start >= owned.end || owned.start < have.start || owned.end > have.end {
            return Err(FiatError::InvalidOption {
                field: "owned directions",
                value: format!("{}..{}", owned.start, owned.end),
                bound: format!("a non-empty range within {}..{}", have.start, have.end),
            });
        }
        let layout = self.field.layout().clone();
        let field = std::mem::replace(&mut self.field, LightField::slice(layout, 0..0));
        self.field = field.into_slice(owned);
        self.first_flight = std::sync::OnceLock::new();
        self.surface = std::sync::Mutex::new(None);
        self.dirty.iter_mut().for_each(|d| *d = true);
        Ok(self)
    }

    /// Field index of the first beam the field stores (0 unless it holds a slice): where
    /// the arrays a balancer gets begin ([`crate::slice::SliceSolver::offset`]).
    pub(crate) fn field_offset(&self) -> usize {
        self.field.offset()
    }

    /// Both beam arrays, pending and gathered, to fill from a file.
    pub(crate) fn beams_mut(&mut self) -> (&mut [Vec3], &mut [Vec3]) {
        let (_, pending, gathered) = self.field.parts_mut();
        (pending, gathered)
    }

    /// Replaces the books (budgets, balances, intra-cell light) with saved ones; every leaf
    /// counts as changed, so a progressive shader starts from a full image.
    pub(crate) fn restore(&mut self, books: Books) {
        self.budget = books.budget;
        self.cells = books.cells;
        self.balances = books.balances;
        self.intra = books.intra;
        self.dirty.iter_mut().for_each(|d| *d = true);
        *self
            .surface
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = None;
    }
}

/// A solver's books between balances: what [`crate::checkpoint`] saves besides the beams.
#[derive(Debug)]
pub(crate) struct Books {
    /// The global budget.
    pub(crate) budget: Budget,
    /// Per-leaf budgets (the choice of the next cell reads their unprocessed power).
    pub(crate) cells: Vec<CellBudget>,
    /// Balances made.
    pub(crate) balances: usize,
    /// Intra-cell light that arrived.
    pub(crate) intra: IntraLight,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scene 2 at small settings, where the hit paths' expected need is more than they take.
    fn scene2() -> Solver {
        let options = SolveOptions {
            directions: 48,
            sexels: 3,
            max_depth: 2,
            ..SolveOptions::default()
        };
        Solver::new(&crate::scenes::scene2(), options).unwrap()
    }

    #[test]
    fn the_room_the_hit_paths_leave_goes_to_the_beam_paths_and_the_light_stays() {
        let mut settled = scene2();
        let room = settled.table_room.expect("the solver owns both tables");
        let beams = settled.paths.clone().expect("beam paths");
        let first_limit = beams.limit_bytes();
        let mut kept = scene2();
        kept.table_room = None;
        settled.solve();
        kept.solve();
        assert!(settled.table_room.is_none(), "not settled");
        let limit = beams.limit_bytes();
        assert!(limit > first_limit, "{limit} <= {first_limit}");
        // The two tables stay within their room.
        let hits = settled.hit_paths.as_ref().unwrap();
        assert!(hits.counted_bytes() + beams.bytes() <= room);
        assert!(beams.bytes() > kept.paths.as_ref().unwrap().bytes());
        // Which runs are kept changes no light.
        assert_eq!(settled.budget(), kept.budget());
        assert_eq!(settled.field().pending(), kept.field().pending());
    }

    #[test]
    fn tables_filled_before_the_solve_keep_their_room() {
        // A solve prepared not to allocate while it balances (trace_beam_paths) must not give
        // the beam paths room to store more runs in the middle of it.
        let mut solver = scene2();
        solver.trace_beam_paths();
        let beams = solver.paths.clone().expect("beam paths");
        let limit = beams.limit_bytes();
        let bytes = beams.bytes();
        solver.solve();
        assert_eq!(beams.limit_bytes(), limit);
        assert_eq!(beams.bytes(), bytes);
    }
}
