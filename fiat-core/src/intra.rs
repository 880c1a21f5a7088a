//! Intra-cell light (paper section 4: light that leaves a triangle and meets another triangle
//! of the same cell, which never passes through a sexel): the key of a bin of it, and the
//! record of it that a solve keeps for shading.
//!
//! Owns two plain data types and imports nothing of the crate, so that the kernels
//! ([`crate::balance`]), the books ([`crate::budget`]), the solver and shading can all name
//! them without importing one another.

use glam::DVec3;

/// Which intra-cell light a bin holds, within its cell: the triangle, the side the light
/// arrives on (`back`: against the normal), the piece of the triangle's part in the cell it
/// arrived on, and the incoming direction on glossy materials (`u32::MAX` on diffuse ones,
/// where only the side matters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct IntraKey {
    /// Triangle index.
    pub triangle: u32,
    /// Light arrives on the side opposite the normal.
    pub back: bool,
    /// Where other triangles of the cell divide the triangle's part in it (a floor under a
    /// dividing wall, beside a block), which piece of it the light arrived on: bit `k` set
    /// above the `k`-th dividing plane (fewer than 16 pieces); [`IntraKey::WHOLE`] where the
    /// part is not divided, or the light was merged over all of it.
    pub piece: u8,
    /// Incoming direction (glossy) or `u32::MAX` (diffuse).
    pub dir: u32,
}

impl IntraKey {
    /// The [`IntraKey::piece`] of light spread over the triangle's whole part in the cell.
    pub const WHOLE: u8 = u8::MAX;
}

/// Intra-cell light that arrived, per leaf and bin, accumulated over the solve: what shading
/// needs besides the beams, since it never passes through a sexel.
pub type IntraLight = std::collections::BTreeMap<(u32, IntraKey), DVec3>;
