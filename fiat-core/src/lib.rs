//! # fiat-core
//!
//! The serial heart of FIAT (Drettakis, Fiume, Fournier 1990): light power balanced through an
//! octree of cells whose faces are tiled with sexels holding beams in a fixed global set of
//! directions.
//!
//! Data flows one way: [`Scene`] -> [`Octree`] -> [`LightField`](field::LightField) ->
//! balance ([`Transport`](kernel::Transport) kernels, [`Solver`] loop) -> [`Budget`] ->
//! shading ([`Shader`], [`Lub`]).
//!
//! What a user needs is at the root: [`Scene::load`], [`Solver::new`], [`Solver::solve`] (or
//! [`Solver::solve_observed`] with [`Progress`], stopped by an [`Interrupt`]) and
//! [`Solver::shade`]. The kernels and their data, for authors of strategies, are in
//! [`kernel`]. `docs/design.md` in the repository says what every quantity means.
//!
//! ```
//! use fiat_core::{scenes, SolveOptions, Solver};
//!
//! let scene = scenes::scene2a();
//! let options = SolveOptions::default().with_sexels(2).with_max_depth(2).with_threshold(0.05);
//! let mut solver = Solver::new(&scene, options)?;
//! let report = solver.solve();
//! let b = report.budget;
//! assert!(b.relative_imbalance() < 1e-6);
//! println!("absorbed {:?} of {:?} emitted", b.absorbed, b.emitted);
//! # Ok::<(), fiat_core::FiatError>(())
//! ```
#![deny(missing_docs)]

#[macro_use]
mod setters;

mod cuts;
mod packed;
mod targets;

pub mod bake;
pub mod balance;
pub mod budget;
pub mod camera;
pub mod checkpoint;
pub mod crossing;
pub mod direct;
pub mod directions;
pub mod edge_coverage;
pub mod error;
pub mod facet_groups;
pub mod field;
pub mod gather_cache;
pub mod geometry;
pub mod held;
pub mod hit_paths;
pub mod interrupt;
pub mod intra;
pub mod intra_reach;
pub mod io;
pub mod leaf_bvh;
pub mod lights;
pub mod limits;
pub mod lobe;
pub mod lobe_albedo;
pub mod lobe_sums;
pub mod normals;
pub mod octree;
pub mod output;
pub mod paths;
pub mod progress;
pub mod raster;
pub mod reciprocal;
pub mod reflectance;
pub(crate) mod sampling;
pub mod scene;
pub mod scenes;
pub mod setup;
pub mod shade;
pub mod shoot;
pub mod slice;
pub mod slice_light;
pub mod solve;
pub mod surface;
pub mod wire;

pub use budget::Budget;
pub use camera::Camera;
pub use checkpoint::{CheckpointError, Snapshot};
pub use directions::{DirectionSet, SUPPORTED_DIRECTIONS};
pub use error::{FiatError, IoSource, Result};
pub use geometry::{Aabb, Ray, Triangle};
pub use glam;
pub use interrupt::Interrupt;
pub use io::{LoadOptions, Loaded, Warning};
pub use limits::MemoryPlan;
pub use octree::Octree;
pub use progress::Progress;
pub use reflectance::{Normalisation, Reflectance, Surface};
pub use scene::{DirectionalLight, Material, Scene, SceneTriangle};
pub use shade::{Gather, LightView, Lub, Reconstruction, ShadeOptions, Shader};
pub use solve::{SolveOptions, SolveReport, Solver, StopReason};

/// For authors of strategies (and of benchmarks of the kernels): the balancing kernels of
/// paper Figure 3a, the data they read and the books they fill. A user who loads, solves and
/// shades needs none of this; `fiat-parallel`'s strategies are built on it.
pub mod kernel {
    pub use crate::balance::{
        distribute_ready, distribute_runs, run_dirs, Arrival, BeamAt, Destination, DirectOutlet,
        DirectionRun, Entry, Facet, Hit, HitBins, KernelConfig, Outlet, ReadyHits, Scratch,
        SegmentEnd, Transport, GROUP_SQUARES,
    };
    pub use crate::budget::{CellBudget, Tally};
    pub use crate::crossing::FaceCrossings;
    pub use crate::directions::Face;
    pub use crate::field::{FieldLayout, LightField};
    pub use crate::hit_paths::HitPaths;
    pub use crate::intra::{IntraKey, IntraLight};
    pub use crate::octree::Leaf;
    pub use crate::paths::BeamPaths;
    pub use crate::solve::BalanceCell;
    pub use crate::surface::SurfaceLight;
}
