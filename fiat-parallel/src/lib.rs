//! # fiat-parallel
//!
//! The paper's parallel strategies (sections 5 to 7) behind one trait. Not yet implemented:
//! this crate currently only re-exports the serial reference from fiat-core.
#![deny(missing_docs)]

pub use fiat_core::Solver as Serial;
