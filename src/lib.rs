//! # fiat
//!
//! FIAT global illumination (Drettakis, Fiume, Fournier 1990), re-exported from its crates:
//! [`core`] (the serial solver), [`parallel`] (the paper's parallel strategies) and
//! [`reference`](mod@reference) (an independent path tracer that measures their accuracy).
//! [`Error`] holds whatever any of them refuses.
#![deny(missing_docs)]
#![doc = include_str!("../README.md")]

mod facade;

pub use facade::Error;
pub use fiat_core as core;
pub use fiat_core::*;
pub use fiat_parallel as parallel;
pub use fiat_reference as reference;
