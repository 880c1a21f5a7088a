//! # fiat-core
//!
//! The serial heart of FIAT (Drettakis, Fiume, Fournier 1990): light power balanced through an
//! octree of cells whose faces are tiled with sexels holding beams in a fixed global set of
//! directions.
//!
//! Data flows one way: [`Scene`] -> [`Octree`] -> [`LightField`] -> balance ([`Transport`]
//! kernels, [`Solver`] loop) -> [`Budget`].
//!
//! ```
//! use fiat_core::{scenes, SolveOptions, Solver};
//!
//! let scene = scenes::scene2a();
//! let options = SolveOptions { sexels: 2, max_depth: 2, threshold: 0.05, ..SolveOptions::default() };
//! let mut solver = Solver::new(&scene, options)?;
//! let report = solver.solve();
//! let b = report.budget;
//! assert!(b.relative_imbalance() < 1e-6);
//! println!("absorbed {:?} of {:?} emitted", b.absorbed, b.emitted);
//! # Ok::<(), fiat_core::FiatError>(())
//! ```
#![deny(missing_docs)]

pub mod bake;
pub mod balance;
pub mod budget;
pub mod camera;
pub mod checkpoint;
pub mod crossing;
pub mod direct;
pub mod directions;
pub mod error;
pub mod field;
pub mod geometry;
pub mod interrupt;
pub mod intra;
pub mod io;
pub mod leaf_bvh;
pub mod lights;
pub mod limits;
pub mod lobe;
pub mod octree;
pub mod output;
pub mod paths;
pub mod progress;
pub mod reciprocal;
pub mod reflectance;
pub(crate) mod sampling;
pub mod scene;
pub mod scenes;
pub mod shade;
pub mod shoot;
pub mod solve;
pub mod surface;

pub use balance::{
    Arrival, BeamAt, Destination, DirectOutlet, Entry, Facet, Hit, HitBins, IntraKey, KernelConfig,
    Outlet, Scratch, SegmentEnd, Transport,
};
pub use budget::{Budget, CellBudget, Tally};
pub use camera::Camera;
pub use checkpoint::{CheckpointError, Snapshot};
pub use crossing::FaceCrossings;
pub use directions::{DirectionSet, Face, SUPPORTED_DIRECTIONS};
pub use error::{FiatError, Result};
pub use field::{FieldLayout, LightField};
pub use geometry::{Aabb, Ray, Triangle};
pub use glam;
pub use interrupt::Interrupt;
pub use limits::MemoryPlan;
pub use octree::{Leaf, Octree};
pub use paths::BeamPaths;
pub use progress::Progress;
pub use reflectance::{Normalisation, Reflectance, Surface};
pub use scene::{DirectionalLight, Material, Scene, SceneTriangle};
pub use shade::{Gather, Lub, Reconstruction, ShadeOptions, Shader};
pub use solve::{BalanceCell, IntraLight, SolveOptions, SolveReport, Solver, StopReason};
pub use surface::SurfaceLight;
