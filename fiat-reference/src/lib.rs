//! # fiat-reference
//!
//! An unbiased Monte Carlo path tracer over fiat's [`Scene`](fiat_core::Scene) and
//! [`Camera`](fiat_core::Camera): the independent answer that FIAT's images are measured
//! against (`examples/accuracy.rs`, `docs/accuracy.md`).
//!
//! It shares with FIAT only the scene as plain data, the camera, the ray-triangle test and the
//! image type. It never reads the light field, the direction set, the octree or FIAT's
//! normalised reflectance: its BRDF is the continuous model of docs/design.md section 5.
//!
//! ```
//! use fiat_reference::{PathTracer, ReferenceOptions};
//!
//! let scene = fiat_core::scenes::scene2a();
//! let mut camera = scene.camera.unwrap();
//! (camera.width, camera.height) = (8, 8);
//! let tracer = PathTracer::new(&scene)?;
//! let image = tracer.render(&camera, ReferenceOptions { samples_per_half: 4, ..Default::default() })?;
//! assert_eq!(image.mean().len(), 64);
//! # Ok::<(), fiat_core::FiatError>(())
//! ```
#![deny(missing_docs)]

pub mod brdf;
pub mod bvh;
pub mod compare;
pub mod integrator;
pub mod sampling;

pub use brdf::Brdf;
pub use integrator::{camera_ray, PathTracer, ReferenceImage, ReferenceOptions};
