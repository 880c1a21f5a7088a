//! The global set of D directions shared by every sexel and hit point (paper section 2, design
//! note section 2).
//!
//! Owns the direction set: HEALPix equal-area cells, rotated by one fixed generic rotation so
//! that no direction is parallel to an axis plane, with O(1) lookup. Knows nothing of cells.

use crate::error::{FiatError, Result};
use glam::{DMat3, DVec3, Vec3};
use std::f64::consts::PI;

/// The direction counts that HEALPix gives (12 Nside^2 for Nside = 1, 2, 4, 8, 16).
pub const SUPPORTED_DIRECTIONS: [usize; 5] = [12, 48, 192, 768, 3072];

/// A face of an axis-aligned cell: the axis (0 = x, 1 = y, 2 = z) and which side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Face {
    /// Axis normal to the face.
    pub axis: usize,
    /// `false`: the face at the cell's minimum along `axis`; `true`: at its maximum.
    pub max_side: bool,
}

impl Face {
    /// All six faces, min then max for x, y, z.
    pub const ALL: [Face; 6] = [
        Face {
            axis: 0,
            max_side: false,
        },
        Face {
            axis: 0,
            max_side: true,
        },
        Face {
            axis: 1,
            max_side: false,
        },
        Face {
            axis: 1,
            max_side: true,
        },
        Face {
            axis: 2,
            max_side: false,
        },
        Face {
            axis: 2,
            max_side: true,
        },
    ];

    /// The face through which direction `d` enters a cell along `axis`.
    #[inline]
    #[must_use]
    pub fn entered_by(d: Vec3, axis: usize) -> Face {
        Face {
            axis,
            max_side: d[axis] < 0.0,
        }
    }

    /// The face through which direction `d` leaves a cell along `axis`.
    #[inline]
    #[must_use]
    pub fn left_by(d: Vec3, axis: usize) -> Face {
        Face {
            axis,
            max_side: d[axis] > 0.0,
        }
    }

    /// Unit normal pointing into the cell.
    #[must_use]
    pub fn inward_normal(self) -> Vec3 {
        let mut n = Vec3::ZERO;
        n[self.axis] = if self.max_side { -1.0 } else { 1.0 };
        n
    }

    /// Whether direction `d` enters the cell through this face.
    #[inline]
    #[must_use]
    pub fn is_entered_by(self, d: Vec3) -> bool {
        d.dot(self.inward_normal()) > 0.0
    }
}

/// D unit directions of equal solid angle covering the sphere (HEALPix, ring scheme).
///
/// Direction `i` stands for its HEALPix cell, of solid angle `4 pi / D`.
#[derive(Clone, Debug)]
pub struct DirectionSet {
    nside: u32,
    dirs: Vec<Vec3>,
    /// World-from-HEALPix rotation.
    rotation: DMat3,
    /// Direction index of each HEALPix (ring scheme) pixel.
    index_of_pixel: Vec<u32>,
    /// The directions that may be nearest to a point, by the cube-map cell it falls in.
    nearest: NearestMap,
    /// Index of `-d_i` for each `i` (HEALPix centres are antipodally symmetric).
    antipodes: Vec<u32>,
}

/// The fixed generic rotation applied to the HEALPix centres. The Euler angles came from a search
/// over 20 000 rotations for the largest smallest |component| over every supported set: no
/// direction lies within 1e-3 of an axis plane (0.057 for D = 48, 0.0036 for 192, 0.0011 for
/// 3072); a test checks it.
fn generic_rotation() -> DMat3 {
    DMat3::from_rotation_z(0.566_f64)
        * DMat3::from_rotation_y(0.435_f64)
        * DMat3::from_rotation_x(0.263_f64)
}

impl DirectionSet {
    /// Builds the set of `count` directions; `count` must be one of [`SUPPORTED_DIRECTIONS`].
    pub fn new(count: usize) -> Result<Self> {
        let nside = Self::check_count(count)?;
        let rotation = generic_rotation();
        // Index k holds HEALPix pixel (k * stride) mod D, stride coprime to D near D / golden
        // ratio^2: consecutive indices then sample the whole sphere, so a contiguous range of
        // directions (what a thread owns under direction ownership) carries a fair share of the
        // light, where ring order would hand each thread a band of latitudes.
        let mut stride = ((count as f64) * 0.381_966).round().max(1.0) as usize;
        while gcd(stride, count) != 1 {
            stride += 1;
        }
        let pixel_of = |k: usize| (k * stride) % count;
        let mut index_of_pixel = vec![0u32; count];
        for k in 0..count {
            index_of_pixel[pixel_of(k)] = k as u32;
        }
        let dirs: Vec<Vec3> = (0..count)
            .map(|k| (rotation * pix2vec_ring(nside, pixel_of(k) as u64)).as_vec3())
            .collect();
        let mut set = DirectionSet {
            nside,
            dirs,
            rotation,
            index_of_pixel,
            nearest: NearestMap::default(),
            antipodes: Vec::new(),
        };
        set.nearest = NearestMap::build(&set.dirs);
        set.antipodes = (0..count)
            .map(|i| set.nearest(-set.dirs[i]) as u32)
            .collect();
        Ok(set)
    }

    /// The HEALPix Nside for `count` directions, or the error naming the supported counts.
    pub fn check_count(count: usize) -> Result<u32> {
        match count {
            12 => Ok(1),
            48 => Ok(2),
            192 => Ok(4),
            768 => Ok(8),
            3072 => Ok(16),
            _ => Err(FiatError::InvalidOption {
                field: "directions",
                value: count.to_string(),
                bound: format!("must be one of {SUPPORTED_DIRECTIONS:?} (HEALPix 12 Nside^2)"),
            }),
        }
    }

    /// Number of directions D.
    #[inline]
    #[must_use]
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// Always false: a set has at least 12 directions.
    #[inline]
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    /// HEALPix resolution parameter.
    #[must_use]
    pub fn nside(&self) -> u32 {
        self.nside
    }

    /// Unit direction `i`.
    #[inline]
    #[must_use]
    pub fn get(&self, i: usize) -> Vec3 {
        self.dirs[i]
    }

    /// The index of `-d_i`: the direction a beam travelling along `d_i` comes from.
    #[inline]
    #[must_use]
    pub fn antipode(&self, i: usize) -> usize {
        self.antipodes[i] as usize
    }

    /// All directions, in index order.
    #[inline]
    #[must_use]
    pub fn as_slice(&self) -> &[Vec3] {
        &self.dirs
    }

    /// Solid angle that each direction stands for, `4 pi / D` steradians.
    #[must_use]
    pub fn solid_angle(&self) -> f64 {
        4.0 * PI / self.dirs.len() as f64
    }

    /// The direction whose equal-area cell contains `w` (O(1)). `w` need not be normalised.
    #[must_use]
    pub fn cell_of(&self, w: Vec3) -> usize {
        let local = self.rotation.transpose() * w.as_dvec3().normalize_or(DVec3::Z);
        self.index_of_pixel[vec2pix_ring(self.nside, local) as usize] as usize
    }

    /// The direction nearest to `w` (largest dot product; of equal ones the first), in O(1):
    /// among the few that can be nearest anywhere in the cube-map cell `w` falls in.
    #[must_use]
    pub fn nearest(&self, w: Vec3) -> usize {
        let w = w.normalize_or(Vec3::Z);
        let mut best = 0;
        let mut best_dot = f32::NEG_INFINITY;
        for &c in self.nearest.candidates(w) {
            let d = self.dirs[c as usize].dot(w);
            if d > best_dot {
                best_dot = d;
                best = c as usize;
            }
        }
        best
    }

    /// The directions that enter a cell through `face`, in index order.
    pub fn entering(&self, face: Face) -> impl Iterator<Item = usize> + '_ {
        self.dirs
            .iter()
            .enumerate()
            .filter(move |(_, d)| face.is_entered_by(**d))
            .map(|(i, _)| i)
    }
}

/// The lookup of [`DirectionSet::nearest`]: the cube around the sphere, each face cut into
/// `side x side` squares, and for each square the directions that can be the nearest to a
/// point whose central projection falls in it, ascending. A point's square takes a division
/// and a few comparisons and holds one to six candidates (2.2 on average for 192
/// directions), where the search from the point's own HEALPix cell found that cell in f64
/// (an `atan2` and a square root) and then tried every neighbour that could be nearer.
#[derive(Clone, Debug, Default)]
struct NearestMap {
    side: usize,
    /// Square `q`'s candidates are `list[starts[q]..starts[q + 1]]`.
    starts: Vec<u32>,
    list: Vec<u16>,
}

impl NearestMap {
    /// The map for `dirs`, with squares of about half a direction's cell across: built from
    /// a map of squares four times as large, whose candidates hold those of each of their
    /// squares (a point of the small square is one of the large square's), so that each
    /// square tries a few dozen directions instead of all.
    fn build(dirs: &[Vec3]) -> NearestMap {
        let coarse = ((dirs.len() as f64).sqrt() * 0.3).ceil() as usize;
        let dirs: Vec<DVec3> = dirs.iter().map(|d| d.as_dvec3()).collect();
        let all: Vec<u16> = (0..dirs.len() as u16).collect();
        let large = Self::build_within(&dirs, coarse, |_, _, _| &all);
        Self::build_within(&dirs, 4 * coarse, |face, i, j| {
            large.square(face, i / 4, j / 4)
        })
    }

    /// The map of `side x side` squares a face for `dirs`, the candidates of square `(face, i,
    /// j)` taken from those `pool` gives it, which must hold every direction that can be the
    /// nearest to a point of the square.
    fn build_within<'p>(
        dirs: &[DVec3],
        side: usize,
        pool: impl Fn(usize, usize, usize) -> &'p [u16],
    ) -> NearestMap {
        let mut starts = vec![0u32];
        let mut list = Vec::new();
        for face in 0..6 {
            for j in 0..side {
                for i in 0..side {
                    let at = |a: f64, b: f64| {
                        let u = -1.0 + 2.0 * (i as f64 + a) / side as f64;
                        let v = -1.0 + 2.0 * (j as f64 + b) / side as f64;
                        Self::point(face, u, v)
                    };
                    // A point of the square lies within `radius` of its centre `c` (the
                    // farthest points of a spherical quadrilateral from one inside it are
                    // corners), and its nearest direction within `radius + near` of it, where
                    // `near` is the angle from `c` to the direction nearest `c`. So that
                    // direction lies within `near + 2 radius` of `c`; the margin covers the f32
                    // rounding of the directions and of the dot products compared.
                    let c = at(0.5, 0.5);
                    let radius = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                        .iter()
                        .map(|&(a, b)| c.dot(at(a, b)).clamp(-1.0, 1.0).acos())
                        .fold(0.0, f64::max);
                    let pool = pool(face, i, j);
                    let near = pool
                        .iter()
                        .map(|&q| dirs[q as usize].dot(c))
                        .fold(-1.0, f64::max)
                        .clamp(-1.0, 1.0)
                        .acos();
                    let reach = (near + 2.0 * radius + 1e-3).min(PI).cos();
                    list.extend(pool.iter().filter(|&&q| dirs[q as usize].dot(c) >= reach));
                    starts.push(list.len() as u32);
                }
            }
        }
        NearestMap { side, starts, list }
    }

    /// The unit vector whose central projection is `(u, v)` on cube face `face` (its axis
    /// `face / 2`, at `+1` for odd faces, `-1` for even ones).
    fn point(face: usize, u: f64, v: f64) -> DVec3 {
        let a = face / 2;
        let mut p = DVec3::ZERO;
        p[a] = if face % 2 == 1 { 1.0 } else { -1.0 };
        p[(a + 1) % 3] = u;
        p[(a + 2) % 3] = v;
        p.normalize()
    }

    /// The candidates of square `(i, j)` of `face`.
    fn square(&self, face: usize, i: usize, j: usize) -> &[u16] {
        let q = (face * self.side + j) * self.side + i;
        &self.list[self.starts[q] as usize..self.starts[q + 1] as usize]
    }

    /// The candidates of the square that `w` (non-zero) falls in.
    #[inline]
    fn candidates(&self, w: Vec3) -> &[u16] {
        let m = w.abs();
        let a = if m.x >= m.y && m.x >= m.z {
            0
        } else if m.y >= m.z {
            1
        } else {
            2
        };
        let face = 2 * a + usize::from(w[a] > 0.0);
        let n = self.side as f32;
        let cell = |x: f32| (((x / m[a] + 1.0) * 0.5 * n) as usize).min(self.side - 1);
        self.square(face, cell(w[(a + 1) % 3]), cell(w[(a + 2) % 3]))
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Centre of HEALPix ring-scheme pixel `p` as a unit vector (Gorski et al. 2005).
fn pix2vec_ring(nside: u32, p: u64) -> DVec3 {
    let ns = nside as u64;
    let npix = 12 * ns * ns;
    let ncap = 2 * ns * (ns - 1);
    let nsf = nside as f64;
    let (z, phi) = if p < ncap {
        let iring = ((1.0 + (1.0 + 2.0 * p as f64).sqrt()) / 2.0).floor() as u64;
        let iphi = p + 1 - 2 * iring * (iring - 1);
        let z = 1.0 - (iring * iring) as f64 / (3.0 * nsf * nsf);
        let phi = (iphi as f64 - 0.5) * PI / (2.0 * iring as f64);
        (z, phi)
    } else if p < npix - ncap {
        let ip = p - ncap;
        let iring = ip / (4 * ns) + ns;
        let iphi = ip % (4 * ns) + 1;
        let fodd = if (iring + ns) & 1 == 1 { 1.0 } else { 0.5 };
        let z = (2.0 * nsf - iring as f64) * 2.0 / (3.0 * nsf);
        let phi = (iphi as f64 - fodd) * PI / (2.0 * nsf);
        (z, phi)
    } else {
        let ip = npix - p;
        let iring = ((1.0 + (2.0 * ip as f64 - 1.0).sqrt()) / 2.0).floor() as u64;
        let iphi = 4 * iring + 1 - (ip - 2 * iring * (iring - 1));
        let z = -1.0 + (iring * iring) as f64 / (3.0 * nsf * nsf);
        let phi = (iphi as f64 - 0.5) * PI / (2.0 * iring as f64);
        (z, phi)
    };
    let s = (1.0 - z * z).max(0.0).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z)
}

/// HEALPix ring-scheme pixel containing unit vector `v` (Gorski et al. 2005).
fn vec2pix_ring(nside: u32, v: DVec3) -> u64 {
    let ns = nside as i64;
    let nsf = nside as f64;
    let z = v.z.clamp(-1.0, 1.0);
    let za = z.abs();
    let mut phi = v.y.atan2(v.x);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    let tt = (phi / (0.5 * PI)).rem_euclid(4.0);
    let ncap = 2 * ns * (ns - 1);
    let npix = 12 * ns * ns;
    if za <= 2.0 / 3.0 {
        let temp1 = nsf * (0.5 + tt);
        let temp2 = nsf * z * 0.75;
        let jp = (temp1 - temp2).floor() as i64;
        let jm = (temp1 + temp2).floor() as i64;
        let ir = ns + 1 + jp - jm;
        let kshift = 1 - (ir & 1);
        let ip = (jp + jm - ns + kshift + 1) / 2;
        let ip = ip.rem_euclid(4 * ns);
        (ncap + (ir - 1) * 4 * ns + ip) as u64
    } else {
        let tp = tt - tt.floor();
        let tmp = nsf * (3.0 * (1.0 - za)).sqrt();
        let jp = (tp * tmp).floor() as i64;
        let jm = ((1.0 - tp) * tmp).floor() as i64;
        let ir = (jp + jm + 1).max(1);
        let ip = ((tt * ir as f64).floor() as i64).rem_euclid(4 * ir);
        if z > 0.0 {
            (2 * ir * (ir - 1) + ip) as u64
        } else {
            (npix - 2 * ir * (ir + 1) + ip) as u64
        }
    }
}

/// Unrotated HEALPix centres at resolution `nside` (any power of two), for dense searches.
pub(crate) fn healpix_centres(nside: u32) -> Vec<DVec3> {
    (0..12 * (nside as u64) * (nside as u64))
        .map(|p| pix2vec_ring(nside, p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
    }

    fn random_unit(seed: &mut u64) -> Vec3 {
        let z = 2.0 * lcg(seed) - 1.0;
        let phi = 2.0 * PI * lcg(seed);
        let s = (1.0 - z * z).sqrt();
        DVec3::new(s * phi.cos(), s * phi.sin(), z).as_vec3()
    }

    #[test]
    fn unsupported_counts_are_errors() {
        for bad in [0, 1, 100, 191, 193, 4096] {
            let err = DirectionSet::new(bad).unwrap_err();
            assert!(err.to_string().contains("directions"), "{err}");
        }
    }

    #[test]
    fn each_centre_lies_in_its_own_cell() {
        for &d in &SUPPORTED_DIRECTIONS {
            let set = DirectionSet::new(d).unwrap();
            for i in 0..d {
                assert_eq!(set.cell_of(set.get(i)), i, "D = {d}, direction {i}");
            }
        }
    }

    #[test]
    fn directions_cover_the_sphere_evenly() {
        for &d in &SUPPORTED_DIRECTIONS {
            let set = DirectionSet::new(d).unwrap();
            let sum: Vec3 = set.as_slice().iter().copied().sum();
            assert!(sum.length() < 1e-3, "D = {d}: sum of directions {sum}");
            // Equal area: random points fall into cells in equal proportion.
            let mut counts = vec![0u32; d];
            let mut seed = 7;
            let samples = 400 * d;
            for _ in 0..samples {
                counts[set.cell_of(random_unit(&mut seed))] += 1;
            }
            let expect = (samples / d) as f64;
            let worst = counts
                .iter()
                .map(|&c| (c as f64 - expect).abs() / expect)
                .fold(0.0, f64::max);
            assert!(worst < 0.35, "D = {d}: worst cell off by {worst}");
        }
    }

    #[test]
    fn no_direction_is_parallel_to_an_axis_plane() {
        for &d in &SUPPORTED_DIRECTIONS {
            let set = DirectionSet::new(d).unwrap();
            for v in set.as_slice() {
                assert!(
                    v.abs().min_element() > 1e-3,
                    "D = {d}: {v} too close to an axis plane"
                );
            }
        }
    }

    #[test]
    fn every_direction_has_its_antipode_in_the_set() {
        for count in SUPPORTED_DIRECTIONS {
            let set = DirectionSet::new(count).unwrap();
            for i in 0..count {
                let a = set.antipode(i);
                let dot = set.get(i).dot(set.get(a));
                assert!(dot < -1.0 + 1e-6, "D {count}: {i} and {a}: {dot}");
                assert_eq!(set.antipode(a), i);
            }
        }
    }

    #[test]
    fn nearest_agrees_with_brute_force() {
        for &d in &[12, 48, 192, 768] {
            let set = DirectionSet::new(d).unwrap();
            let mut seed = 99;
            for _ in 0..20_000 {
                let w = random_unit(&mut seed);
                let brute = (0..d)
                    .max_by(|&a, &b| set.get(a).dot(w).total_cmp(&set.get(b).dot(w)))
                    .unwrap();
                let fast = set.nearest(w);
                assert!(
                    fast == brute || (set.get(fast).dot(w) - set.get(brute).dot(w)).abs() < 1e-6,
                    "D = {d}: {w} nearest {brute}, got {fast}"
                );
            }
        }
    }

    #[test]
    fn nearest_agrees_with_brute_force_on_the_squares_sides() {
        // Points on and beside the sides of the lookup's squares, its cube's edges and
        // corners among them: where a point's square is decided by rounding.
        for &d in &SUPPORTED_DIRECTIONS {
            let set = DirectionSet::new(d).unwrap();
            let side = set.nearest.side;
            let mut tried = 0;
            for face in 0..6 {
                for k in 0..=side {
                    for m in 0..=side {
                        for (du, dv) in [(0.0, 0.0), (1e-6, -1e-6), (-1e-6, 1e-6), (0.3, 0.0)] {
                            let u = -1.0 + 2.0 * (k as f64 + du) / side as f64;
                            let v = -1.0 + 2.0 * (m as f64 + dv) / side as f64;
                            if u.abs() > 1.0 || v.abs() > 1.0 {
                                continue;
                            }
                            let w = NearestMap::point(face, u, v).as_vec3();
                            let best = (0..d).map(|i| set.get(i).dot(w)).fold(-2.0, f32::max);
                            let fast = set.nearest(w);
                            assert!(
                                set.get(fast).dot(w) >= best - 1e-6,
                                "D = {d}: {w} nearest dot {best}, got {fast}"
                            );
                            tried += 1;
                        }
                    }
                }
            }
            assert!(tried > 6 * side * side, "D = {d}: {tried}");
        }
    }

    #[test]
    fn each_face_is_entered_by_half_the_directions() {
        let set = DirectionSet::new(192).unwrap();
        for face in Face::ALL {
            assert_eq!(set.entering(face).count(), 96, "{face:?}");
        }
    }
}
