//! The flags of what a run saves and starts from, shared by `render` and `mpi_render`:
//! snapshots of the light so far, checkpoints, a saved solve to resume or shade, and the scene
//! written as glTF (plain or with the light baked in).

use crate::solve_args::count;
use std::path::PathBuf;

/// What a run saves and starts from.
#[derive(clap::Args, Debug)]
pub struct SaveArgs {
    /// Write a PNG of the LUB every `--snapshot-every` balances into this folder (created).
    #[arg(long)]
    pub snapshots: Option<PathBuf>,
    /// Balances between snapshots (1..=2^30).
    #[arg(long, default_value_t = 100, value_parser = count)]
    pub snapshot_every: u32,
    /// Save the solver's state to this file every `--checkpoint-every` balances, when the
    /// solve stops and on Ctrl-C; each write replaces the last atomically.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Balances between checkpoints (1..=2^30).
    #[arg(long, default_value_t = 250, value_parser = count)]
    pub checkpoint_every: u32,
    /// Continue the solve saved in this file (by --checkpoint or --solution). The scene and
    /// the solver flags that shape the light must be those it was saved with.
    #[arg(long, conflicts_with = "from_solution")]
    pub resume: Option<PathBuf>,
    /// Save the solved light to this file at the end: everything shading needs, so
    /// --from-solution shades it without balancing.
    #[arg(long)]
    pub solution: Option<PathBuf>,
    /// Shade the light saved in this file (by --solution or --checkpoint) without balancing.
    /// The scene must be the one it was solved for; the solver settings are the file's.
    #[arg(long)]
    pub from_solution: Option<PathBuf>,
    /// Also write the scene, with the camera this run uses, as glTF 2.0: a .glb, or a .gltf with
    /// a .bin beside it. Its folder must exist.
    #[arg(long)]
    pub write_gltf: Option<PathBuf>,
    /// After the solve, write the scene as glTF with the solved diffuse light baked into its
    /// vertex colours (COLOR_0, unlit materials, linear radiance times --exposure), its triangles
    /// split to the solve's sexel size: a .glb, or a .gltf with a .bin.
    #[arg(long)]
    pub bake: Option<PathBuf>,
}
