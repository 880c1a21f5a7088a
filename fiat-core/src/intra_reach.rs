//! Where a cell's intra-cell light of one direction can arrive on a triangle (paper section 4's
//! intra-cell inter-reflection, as shading reads it back).
//!
//! Light travelling along direction `d` reaches a point of a triangle either through a sexel
//! of the leaf's boundary (a beam) or from another triangle of the same leaf (intra-cell
//! light), and which of the two is decided by the point: traced back along `-d`, its ray meets
//! another triangle of the leaf first, or the boundary. The balancer keeps a glossy
//! triangle's intra-cell light per incoming direction and per part of the triangle in the
//! leaf; spread evenly over the whole part, light of direction `d` also lands where `d` comes
//! through a sexel, and is thinned out where it truly arrives. Near a concave corner of a
//! glossy room, where most of a lobe's directions meet the walls next to the point, the
//! glossy reflection read 17-20% dark (the glossy furnace). This module measures, for each
//! bin, the share of its part from which `d` is blocked inside the leaf, so that shading
//! spreads the bin over that share alone; the part's total is unchanged.
//!
//! Owns the table of shares and the test of one point ([`blocked`]); reads the scene's
//! geometry through the kernels' [`Transport`], never the light, and never the shading.

use crate::balance::Transport;
use crate::geometry::{Aabb, Ray, Triangle};
use crate::intra::{IntraKey, IntraLight};
use glam::Vec3;
use std::collections::HashMap;

/// Whether light travelling along direction `d` that reaches `p` (on triangle `tri`, in
/// `leaf`) came from another triangle of the leaf: `p` traced back along `-d` meets one before
/// the leaf's boundary (the test of `FindHitSexel`, Figure 3b). Only `tri` itself is skipped, at
/// any distance: a wall that meets the point's own at a concave edge blocks the point however
/// near the edge it lies (skipping triangles nearer than 1e-5 of the leaf let the points of a
/// closed box's edges read the empty sexels beyond the adjacent wall).
#[inline]
#[must_use]
pub fn blocked(tr: &Transport<'_>, leaf: usize, tri: u32, p: Vec3, d: usize) -> bool {
    let back = Ray::new(p, -tr.dirs.get(d));
    tr.beam_intersect(leaf, &back, 0.0, Some(tri)).is_some()
}

/// A point of a triangle's part and the share of the part's area it stands for.
pub type PartPoint = (Vec3, f32);

/// About this many points of a triangle's part in a leaf decide the shares of its bins.
pub const POINTS: usize = 64;

/// Points of the part of `t` inside `b`, about [`POINTS`] of them spread evenly by area, each
/// with the share of the part's area it stands for (summing to 1). Empty where nothing of `t`
/// is inside `b`, or the part has no area.
#[must_use]
pub fn part_points(t: &Triangle, b: &Aabb) -> Vec<PartPoint> {
    let Some((poly, len)) = t.clip_polygon(b) else {
        return Vec::new();
    };
    let fan: Vec<(Triangle, f64)> = (1..len.saturating_sub(1))
        .map(|i| {
            let f = Triangle::new(poly[0], poly[i], poly[i + 1]);
            let a = f.area();
            (f, a)
        })
        .filter(|&(_, a)| a > 0.0)
        .collect();
    let total: f64 = fan.iter().map(|f| f.1).sum();
    if total <= 0.0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(POINTS + 2 * fan.len());
    for (f, a) in &fan {
        // m x m sub-triangles of equal area: about POINTS x a / total of them.
        let m = ((POINTS as f64 * a / total).sqrt().ceil() as usize).max(1);
        let w = (a / total / (m * m) as f64) as f32;
        out.extend(f.sub_centroids(m).map(|p| (p, w)));
    }
    out
}

/// For every bin of directional intra-cell light of a solve, the share of its triangle's part
/// in the leaf from which the bin's direction is [`blocked`]: where its light can arrive. Kept
/// per (leaf, triangle, side) as one share per direction (NaN where the side has no bin of
/// that direction), so that shading finds a side's shares with one look-up.
#[derive(Clone, Debug, Default)]
pub struct IntraReach {
    sides: HashMap<(u32, u32, bool, u8), Box<[f32]>>,
    bins: usize,
}

impl IntraReach {
    /// The shares of the bins of `intra` that hold a direction (glossy materials'; a diffuse
    /// bin, `u32::MAX`, is read evenly over its part and needs none).
    #[must_use]
    pub fn build(tr: &Transport<'_>, intra: &IntraLight) -> Self {
        let mut sides: HashMap<(u32, u32, bool, u8), Box<[f32]>> = HashMap::new();
        let mut bins = 0;
        let cuts = tr.octree.cuts();
        // The (leaf, triangle, piece) whose points are at hand, the points, and their weight.
        let mut part: (Option<(u32, u32, u8)>, Vec<PartPoint>, f32) = (None, Vec::new(), 0.0);
        for &(leaf, key) in intra.keys() {
            let d = key.dir as usize;
            if d >= tr.dirs.len() {
                continue; // a diffuse bin
            }
            // The keys come sorted by leaf, triangle and piece: one piece's points at a time.
            let id = (leaf, key.triangle, key.piece);
            if part.0 != Some(id) {
                let facet = &tr.facets[key.triangle as usize];
                let bounds = tr.octree.leaf(leaf as usize).bounds;
                let mut points = part_points(&facet.triangle, &bounds);
                if key.piece != IntraKey::WHOLE {
                    points
                        .retain(|&(p, _)| cuts.piece(leaf as usize, key.triangle, p) == key.piece);
                }
                let weight = points.iter().map(|&(_, w)| w).sum();
                part = (Some(id), points, weight);
            }
            let blocked_weight: f32 = part
                .1
                .iter()
                .filter(|&&(p, _)| blocked(tr, leaf as usize, key.triangle, p, d))
                .map(|&(_, w)| w)
                .sum();
            // The whole part's weights sum to 1; a piece with no point of its own (a sliver)
            // reads evenly.
            let share = if key.piece == IntraKey::WHOLE {
                blocked_weight
            } else if part.2 > 0.0 {
                blocked_weight / part.2
            } else {
                f32::NAN
            };
            sides
                .entry((leaf, key.triangle, key.back, key.piece))
                .or_insert_with(|| vec![f32::NAN; tr.dirs.len()].into_boxed_slice())[d] = share;
            bins += 1;
        }
        IntraReach { sides, bins }
    }

    /// The shares of `piece` ([`IntraKey::piece`]) of side `back` of triangle `tri` in `leaf`,
    /// by direction (in `[0, 1]`, of the piece's area; NaN for a direction without a bin), or
    /// `None` for a side without directional bins there.
    #[inline]
    #[must_use]
    pub fn side(&self, leaf: u32, tri: u32, back: bool, piece: u8) -> Option<&[f32]> {
        self.sides.get(&(leaf, tri, back, piece)).map(|s| &s[..])
    }

    /// The share of bin `key` of `leaf`, or `None` for a bin not in the table.
    #[must_use]
    pub fn share(&self, leaf: u32, key: IntraKey) -> Option<f32> {
        let s = *self
            .side(leaf, key.triangle, key.back, key.piece)?
            .get(key.dir as usize)?;
        (!s.is_nan()).then_some(s)
    }

    /// Number of bins in the table.
    #[must_use]
    pub fn len(&self) -> usize {
        self.bins
    }

    /// Whether the table is empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.bins == 0
    }

    /// Bytes the table holds.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        let entry = std::mem::size_of::<((u32, u32, bool, u8), Box<[f32]>)>() + 1;
        let shares: usize = self.sides.values().map(|s| s.len() * 4).sum();
        (self.sides.capacity() * entry + shares) as u64
    }
}
