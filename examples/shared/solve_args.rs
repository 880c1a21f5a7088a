//! The solver and shading flags that `render` and `accuracy` share, and their parsing: one
//! definition, so the two examples take the same options and refuse bad ones the same way.

use fiat::{Normalisation, Reconstruction, ShadeOptions, SolveOptions};

/// FIAT's discretisation, stopping, normalisation, shading and strategy flags.
#[derive(clap::Args, Debug)]
pub struct SolveArgs {
    /// Number of directions (12, 48, 192, 768, 3072).
    #[arg(long)]
    pub directions: Option<usize>,
    /// Sexels per face side.
    #[arg(long)]
    pub sexels: Option<usize>,
    /// Deepest octree subdivision.
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Triangles a cell may hold before it is split.
    #[arg(long)]
    pub max_objects: Option<usize>,
    /// Stop when unprocessed power < threshold x emitted.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Lobe normalisation: exact, conserving or upper-bound.
    #[arg(long, default_value = "exact")]
    pub normalisation: String,
    /// Surfaces sampled m x m per triangle where intra-cell light is sent on (1..=64).
    #[arg(long)]
    pub surface_samples: Option<usize>,
    /// Send each beam whole to the sexel of its central ray (the paper's FindDestinationSexel)
    /// instead of splitting its footprint over the sexels it covers.
    #[arg(long)]
    pub central_rays: bool,
    /// Reconstruction of beams between sexels: bilinear or nearest.
    #[arg(long, default_value = "bilinear")]
    pub reconstruction: String,
    /// How shading reads the beams' light: surface (the power they deposited, replayed) or
    /// sexels (the paper's FindHitSexel and ShineBeam).
    #[arg(long, default_value = "surface")]
    pub gather: String,
    /// Balancing strategy: serial, face-split, sexel-split, locks, private-buffers,
    /// pooled-buffers, direction-ownership, atomics, rayon-reduce.
    #[arg(long, default_value = "serial")]
    pub strategy: String,
    /// Worker threads of the strategy.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

impl SolveArgs {
    /// The solver's options: the defaults, overridden by the flags given.
    pub fn solve_options(&self) -> fiat::Result<SolveOptions> {
        let d = SolveOptions::default();
        Ok(SolveOptions {
            directions: self.directions.unwrap_or(d.directions),
            sexels: self.sexels.unwrap_or(d.sexels),
            max_depth: self.max_depth.unwrap_or(d.max_depth),
            max_objects: self.max_objects.unwrap_or(d.max_objects),
            threshold: self.threshold.unwrap_or(d.threshold),
            surface_samples: self.surface_samples.unwrap_or(d.surface_samples),
            beam_footprints: !self.central_rays && d.beam_footprints,
            normalisation: self.normalisation.parse::<Normalisation>()?,
            ..d
        })
    }

    /// Shading's options.
    pub fn shade_options(&self) -> fiat::Result<ShadeOptions> {
        Ok(ShadeOptions {
            reconstruction: self.reconstruction.parse::<Reconstruction>()?,
            gather: self.gather.parse()?,
        })
    }
}
