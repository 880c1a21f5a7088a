//! # fiat
//!
//! FIAT global illumination (Drettakis, Fiume, Fournier 1990), re-exported from its crates:
//! [`core`] (the serial solver), [`parallel`] (the paper's parallel strategies) and
//! [`reference`](mod@reference) (an independent path tracer that measures their accuracy).
#![deny(missing_docs)]
#![doc = include_str!("../README.md")]

pub use fiat_core as core;
pub use fiat_core::*;
pub use fiat_parallel as parallel;
pub use fiat_reference as reference;
