//! The solver and shading flags that `render` and `accuracy` share, and their parsing: one
//! definition, so the two examples take the same options and refuse bad ones the same way.
//! Every flag is checked when it is parsed, the flag and its range named in the error.

use fiat::{Gather, Normalisation, Reconstruction, ShadeOptions, SolveOptions};

/// The command line parsed into `T`, or the process ended: `--help` and `--version` print and
/// exit 0; bad input prints clap's message (it starts with `error: ` and names the flag) and
/// exits 1, as every other bad input of the examples does.
pub fn parse_or_exit<T: clap::Parser>() -> T {
    match T::try_parse() {
        Ok(args) => args,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprint!("{}", e.render());
            std::process::exit(1);
        }
    }
}

/// Parses the command line into `T` ([`parse_or_exit`]) and runs `run` on it; an error is
/// printed as `error: ` and its message, and the process exits 1. (`render` has its own
/// `main`: its exit status also tells an interrupted run.)
#[allow(dead_code)]
pub fn run_or_exit<T: clap::Parser>(run: impl FnOnce(T) -> Result<(), Box<dyn std::error::Error>>) {
    if let Err(e) = run(parse_or_exit()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// A number in `lo..=hi`, or an error that names the range.
fn in_range<T>(s: &str, lo: T, hi: T) -> Result<T, String>
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy,
{
    let v: T = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number in {lo}..={hi}"))?;
    if v < lo || v > hi {
        return Err(format!("{v} is outside {lo}..={hi}"));
    }
    Ok(v)
}

/// An image width, height or size: 1..=`fiat::camera::MAX_IMAGE_SIDE`.
pub fn image_side(s: &str) -> Result<u32, String> {
    in_range(s, 1, fiat::camera::MAX_IMAGE_SIDE)
}

/// A finite number > 0 (the exposure).
#[allow(dead_code)]
pub fn positive_finite(s: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{v} must be finite and > 0"));
    }
    Ok(v)
}

/// A count of 1..=2^30 (intervals, samples).
pub fn count(s: &str) -> Result<u32, String> {
    in_range(s, 1, 1 << 30)
}

fn directions(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not one of {:?}", fiat::SUPPORTED_DIRECTIONS))?;
    fiat::DirectionSet::check_count(v).map_err(|e| e.to_string())?;
    Ok(v)
}

fn sexels(s: &str) -> Result<usize, String> {
    in_range(s, 1, 256)
}

fn max_depth(s: &str) -> Result<u32, String> {
    in_range(s, 0, fiat::octree::MAX_SUPPORTED_DEPTH)
}

fn max_objects(s: &str) -> Result<usize, String> {
    in_range(s, 1, 1 << 20)
}

fn threshold(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number in (0, 1)"))?;
    if !(v > 0.0 && v < 1.0) {
        return Err(format!("{v} is outside (0, 1)"));
    }
    Ok(v)
}

fn surface_samples(s: &str) -> Result<usize, String> {
    in_range(s, 1, 64)
}

fn threads(s: &str) -> Result<usize, String> {
    let max = fiat::parallel::max_threads();
    in_range(s, 0, max).map_err(|e| {
        format!(
            "{e} (0: one per core; the bound is 64 or 8 per core, of the {} here)",
            fiat::parallel::available_cores()
        )
    })
}

fn strategy(s: &str) -> Result<String, String> {
    if fiat::parallel::NAMES.contains(&s) {
        Ok(s.to_owned())
    } else {
        Err(format!(
            "unknown strategy `{s}`; known: {}",
            fiat::parallel::NAMES.join(", ")
        ))
    }
}

fn parsed<T: std::str::FromStr>(s: &str) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    s.parse::<T>().map_err(|e| e.to_string())
}

/// FIAT's discretisation, stopping, normalisation, shading and strategy flags.
#[derive(clap::Args, Debug)]
pub struct SolveArgs {
    /// Number of directions (12, 48, 192, 768, 3072).
    #[arg(long, value_parser = directions)]
    pub directions: Option<usize>,
    /// Sexels per face side (1..=256).
    #[arg(long, value_parser = sexels)]
    pub sexels: Option<usize>,
    /// Deepest octree subdivision (0..=16).
    #[arg(long, value_parser = max_depth)]
    pub max_depth: Option<u32>,
    /// Triangles a cell may hold before it is split (1..=2^20).
    #[arg(long, value_parser = max_objects)]
    pub max_objects: Option<usize>,
    /// Stop when unprocessed power < threshold x emitted, in (0, 1).
    #[arg(long, value_parser = threshold)]
    pub threshold: Option<f64>,
    /// Lobe normalisation: exact, conserving or upper-bound.
    #[arg(long, default_value = "exact", value_parser = parsed::<Normalisation>)]
    pub normalisation: Normalisation,
    /// Surfaces sampled m x m per triangle where intra-cell light is sent on (1..=64).
    #[arg(long, value_parser = surface_samples)]
    pub surface_samples: Option<usize>,
    /// Rays each area emitter's sample point shoots its first flight as, in continuous
    /// directions (0..=1048576; 0: along the D directions, the paper's DistribLight).
    #[arg(long, value_parser = emission_rays)]
    pub emission_rays: Option<usize>,
    /// Rays across each side of a root face that a directional light's first flight is shot
    /// as, parallel along its exact direction (0..=1024; 0: beams split over the three nearest
    /// of the D directions).
    #[arg(long, value_parser = sun_rays)]
    pub sun_rays: Option<usize>,
    /// Sub-rays per beam side (1..=16): each beam meets its cell's triangles as k x k parallel
    /// rays across its sexel instead of its central ray alone.
    #[arg(long, value_parser = beam_rays)]
    pub beam_rays: Option<usize>,
    /// Send each beam whole to the sexel of its central ray (the paper's FindDestinationSexel)
    /// instead of splitting its footprint over the sexels it covers.
    #[arg(long)]
    pub central_rays: bool,
    /// Reconstruction of beams between sexels: bilinear or nearest.
    #[arg(long, default_value = "bilinear", value_parser = parsed::<Reconstruction>)]
    pub reconstruction: Reconstruction,
    /// How shading reads the solved light: cached (the default: direct light by shadow rays
    /// per eye ray, and on diffuse surfaces the bounced light of a final gather made once per
    /// light at a lattice of sexel spacing, --cache-rays rays a point, and interpolated: fast
    /// views, no grain), final (that gather per pixel, along --gather-rays rays to the surfaces
    /// it sees, which read theirs from the surface light), surface (direct light by shadow
    /// rays, bounced light as the beams deposited it) or beams (the paper's ShadeCell:
    /// FindHitSexel and ShineBeam on the whole field). Also spelt --gather.
    #[arg(
        long = "shading",
        visible_alias = "gather",
        value_name = "MODE",
        default_value = "cached", value_parser = parsed::<Gather>)]
    pub gather: Gather,
    /// Rays of the final gather a pixel (1..=4096; default 64), shared among its eye rays, each
    /// taking its share rounded up to a square.
    #[arg(long, value_parser = gather_rays)]
    pub gather_rays: Option<u32>,
    /// Rays each lattice point of --shading cached gathers along (1..=65536; default 256).
    #[arg(long, value_parser = cache_rays)]
    pub cache_rays: Option<u32>,
    /// Eye rays per side of a pixel, averaged (1..=16; default 2: four rays a pixel, a box
    /// filter; 1 is one ray through the centre, which aliases edges).
    #[arg(long, value_parser = pixel_samples)]
    pub pixel_samples: Option<u32>,
    /// Rays per side of a pixel that count how much of it an emitter covers where a light's
    /// edge crosses it (0..=64; default 8; 0 or 1: the eye rays alone decide).
    #[arg(long, value_parser = edge_samples)]
    pub edge_samples: Option<u32>,
    /// Shade every triangle flat, ignoring the file's vertex normals (OBJ `vn`, glTF
    /// `NORMAL`), which shading otherwise interpolates (the light's transport is always flat).
    #[arg(long, conflicts_with = "smooth_normals")]
    pub flat_normals: bool,
    /// Give triangles without vertex normals smooth ones: shared vertices averaged across
    /// edges no sharper than DEG degrees (0 < DEG < 180; 30 smooths a tessellated curve and
    /// keeps a box's edges).
    #[arg(long, value_name = "DEG", value_parser = crease_deg)]
    pub smooth_normals: Option<f32>,
    /// Balancing strategy: direction-ownership (the paper's scheme, the default), serial,
    /// face-split, sexel-split, locks, private-buffers, pooled-buffers, atomics, rayon-reduce.
    #[arg(long, default_value = "direction-ownership", value_parser = strategy)]
    pub strategy: String,
    /// Worker threads of the strategy (and of shading): 0, the default, is one per core; at
    /// most 64 or 8 per core.
    #[arg(long, default_value_t = 0, value_parser = threads)]
    pub threads: usize,
    /// Memory the run may use, in MiB (1..=2^24): the light field, the image and the
    /// shader's buffers together, estimated and refused before they are allocated.
    #[arg(long, default_value_t = 4096, value_parser = memory_limit_mib)]
    pub memory_limit_mib: u64,
}

fn emission_rays(s: &str) -> Result<usize, String> {
    in_range(s, 0, 1 << 20)
}

fn sun_rays(s: &str) -> Result<usize, String> {
    in_range(s, 0, 1024)
}

fn gather_rays(s: &str) -> Result<u32, String> {
    in_range(s, 1, 4096)
}

fn cache_rays(s: &str) -> Result<u32, String> {
    in_range(s, 1, fiat::shade::MAX_GATHER_RAYS)
}

fn crease_deg(s: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not an angle in degrees, in (0, 180)"))?;
    if !(v > 0.0 && v < 180.0) {
        return Err(format!("{v} is outside (0, 180) degrees"));
    }
    Ok(v)
}

fn pixel_samples(s: &str) -> Result<u32, String> {
    in_range(s, 1, 16)
}

fn edge_samples(s: &str) -> Result<u32, String> {
    in_range(s, 0, fiat::shade::MAX_EDGE_SAMPLES)
}

fn beam_rays(s: &str) -> Result<usize, String> {
    in_range(s, 1, 16)
}

fn memory_limit_mib(s: &str) -> Result<u64, String> {
    in_range(s, 1, 1 << 24)
}

impl SolveArgs {
    /// The solver's options: the defaults, overridden by the flags given.
    pub fn solve_options(&self) -> SolveOptions {
        let d = SolveOptions::default();
        d.with_directions(self.directions.unwrap_or(d.directions))
            .with_sexels(self.sexels.unwrap_or(d.sexels))
            .with_max_depth(self.max_depth.unwrap_or(d.max_depth))
            .with_max_objects(self.max_objects.unwrap_or(d.max_objects))
            .with_threshold(self.threshold.unwrap_or(d.threshold))
            .with_surface_samples(self.surface_samples.unwrap_or(d.surface_samples))
            .with_emission_rays(self.emission_rays.unwrap_or(d.emission_rays))
            .with_sun_rays(self.sun_rays.unwrap_or(d.sun_rays))
            .with_beam_rays(self.beam_rays.unwrap_or(d.beam_rays))
            .with_beam_footprints(!self.central_rays && d.beam_footprints)
            .with_normalisation(self.normalisation)
            .with_memory_limit_bytes(self.memory_limit_bytes())
    }

    /// Applies `--flat-normals` and `--smooth-normals` to `scene`'s vertex normals.
    pub fn apply_normals(&self, scene: &mut fiat::Scene) {
        if self.flat_normals {
            scene.flat_normals();
        } else if let Some(deg) = self.smooth_normals {
            scene.smooth_normals(deg);
        }
    }

    /// Shading's options.
    pub fn shade_options(&self) -> ShadeOptions {
        let d = ShadeOptions::default();
        d.with_reconstruction(self.reconstruction)
            .with_gather(self.gather)
            .with_gather_rays(self.gather_rays.unwrap_or(d.gather_rays))
            .with_pixel_samples(self.pixel_samples.unwrap_or(d.pixel_samples))
            .with_cache_rays(self.cache_rays.unwrap_or(d.cache_rays))
            .with_edge_samples(self.edge_samples.unwrap_or(d.edge_samples))
    }

    /// [`Self::solve_options`] within what `plan` (the run's other allocations, sized by the
    /// flags `inputs` names) leaves of `--memory-limit-mib`: refused when the plan alone is
    /// over it; otherwise the light field may take the rest.
    pub fn solve_options_within(
        &self,
        plan: &fiat::MemoryPlan,
        inputs: &str,
    ) -> Result<SolveOptions, String> {
        let limit = self.memory_limit_bytes();
        plan.check(limit).map_err(|e| {
            format!(
                "{e}; set by {inputs}, within --memory-limit-mib {}",
                self.memory_limit_mib
            )
        })?;
        Ok(self
            .solve_options()
            .with_memory_limit_bytes(plan.left(limit).max(1)))
    }

    /// `--memory-limit-mib` in bytes.
    pub fn memory_limit_bytes(&self) -> u64 {
        self.memory_limit_mib << 20
    }
}
