//! Intra-cell light (paper section 4: light that leaves a triangle and meets another triangle
//! of the same cell, which never passes through a sexel): the key of a bin of it, and the
//! record of it that a solve keeps for shading.
//!
//! Owns two plain data types and imports nothing of the crate, so that the kernels
//! ([`crate::balance`]), the books ([`crate::budget`]), the solver and shading can all name
//! them without importing one another.

use glam::DVec3;

/// Which intra-cell light a bin holds, within its cell: the triangle, the side the light
/// arrives on (`back`: against the normal), and the incoming direction on glossy materials
/// (`u32::MAX` on diffuse ones, where only the side matters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct IntraKey {
    /// Triangle index.
    pub triangle: u32,
    /// Light arrives on the side opposite the normal.
    pub back: bool,
    /// Incoming direction (glossy) or `u32::MAX` (diffuse).
    pub dir: u32,
}

/// Intra-cell light that arrived, per leaf and bin, accumulated over the solve: what shading
/// needs besides the beams, since it never passes through a sexel.
pub type IntraLight = std::collections::BTreeMap<(u32, IntraKey), DVec3>;
