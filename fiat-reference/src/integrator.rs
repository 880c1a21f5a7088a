//! The path tracer: next-event estimation of area emitters and directional lights, multiple
//! importance sampling (power heuristic) between light and BRDF sampling, Russian roulette,
//! rayon over rows, and two independent halves of the samples so that an image reports its
//! own noise.
//!
//! Owns the estimator of radiance along a ray and the progressive image. Reads the scene as
//! plain data ([`Scene`], [`Camera`]); never FIAT's light field, direction set or octree.

use crate::brdf::Brdf;
use crate::bvh::Bvh;
use crate::sampling::{uniform_triangle, Rng};
use fiat_core::geometry::Ray;
use fiat_core::{Camera, FiatError, Lub, Result, Scene};
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Bounces before Russian roulette may end a path.
const ROULETTE_AFTER: u32 = 3;

/// Settings of a reference render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceOptions {
    /// Paths per pixel in each of the two halves (the image averages `2 x` this many).
    pub samples_per_half: u32,
    /// Seed of every random stream; the same seed gives the same image on any thread count.
    pub seed: u64,
    /// Longest path in bounces (Russian roulette usually ends paths long before).
    pub max_bounces: u32,
    /// Jitter eye rays over the pixel (a box filter). Off by default: eye rays through pixel
    /// centres, as FIAT's shading casts them, so both images see the same points.
    pub antialias: bool,
}

impl Default for ReferenceOptions {
    fn default() -> Self {
        ReferenceOptions {
            samples_per_half: 64,
            seed: 0x5eed,
            max_bounces: 256,
            antialias: false,
        }
    }
}

impl ReferenceOptions {
    /// Checks the ranges: at least one sample per half, at least one bounce.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: u32, bound: &str| FiatError::InvalidOption {
            field,
            value: value.to_string(),
            bound: bound.to_owned(),
        };
        if self.samples_per_half == 0 {
            return Err(bad("samples_per_half", 0, "must be at least 1"));
        }
        if self.max_bounces == 0 {
            return Err(bad("max_bounces", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// A scene prepared for path tracing: its BVH, BRDFs, emitters and directional lights.
#[derive(Clone, Debug)]
pub struct PathTracer {
    bvh: Bvh,
    normals: Vec<Vec3>,
    /// The scene's vertex normals, shaded with as FIAT shades ([`fiat_core::normals::facing`]).
    vertex_normals: Vec<Option<[Vec3; 3]>>,
    brdfs: Vec<Brdf>,
    /// Per triangle: index into `brdfs` and emitted radiance.
    material: Vec<u32>,
    emission: Vec<Vec3>,
    /// Emitting triangles and their cumulative selection probability (by emitted power).
    emitters: Vec<(u32, f32)>,
    /// Probability of picking each triangle as the emitter, over its area (0 if it is dark).
    pick_density: Vec<f32>,
    directional: Vec<(Vec3, Vec3)>,
    eps: f32,
}

fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

impl PathTracer {
    /// Prepares `scene` (validated as the solver validates it).
    pub fn new(scene: &Scene) -> Result<Self> {
        scene.validate()?;
        let tris: Vec<_> = scene.triangles.iter().map(|t| t.triangle).collect();
        let normals = tris.iter().map(|t| t.normal()).collect();
        let material: Vec<u32> = scene.triangles.iter().map(|t| t.material).collect();
        let emission: Vec<Vec3> = material
            .iter()
            .map(|&m| scene.materials[m as usize].ke)
            .collect();
        let mut emitters = Vec::new();
        let mut total = 0.0f64;
        let mut weights = Vec::new();
        for (i, t) in tris.iter().enumerate() {
            let w = t.area() * luminance(emission[i]).max(0.0) as f64;
            if w > 0.0 {
                total += w;
                weights.push((i as u32, w));
            }
        }
        let mut pick_density = vec![0.0f32; tris.len()];
        let mut acc = 0.0f64;
        for &(i, w) in &weights {
            acc += w;
            emitters.push((i, (acc / total) as f32));
            pick_density[i as usize] = (w / total / tris[i as usize].area()) as f32;
        }
        if let Some(last) = emitters.last_mut() {
            last.1 = 1.0;
        }
        let bounds = fiat_core::Aabb::around(tris.iter().flat_map(|t| t.v));
        let eps = 1e-5 * bounds.size().max_element().max(1e-3);
        Ok(PathTracer {
            bvh: Bvh::build(tris),
            normals,
            vertex_normals: scene.triangles.iter().map(|t| t.normals).collect(),
            brdfs: scene.materials.iter().map(Brdf::new).collect(),
            material,
            emission,
            emitters,
            pick_density,
            directional: scene
                .directional_lights
                .iter()
                .map(|l| (-l.direction.normalize(), l.irradiance))
                .collect(),
            eps,
        })
    }

    /// The BVH (for tests and tools that need visibility).
    #[must_use]
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    fn pick_emitter(&self, u: f32) -> u32 {
        let k = self.emitters.partition_point(|&(_, c)| c < u);
        self.emitters[k.min(self.emitters.len() - 1)].0
    }

    /// One path's estimate of the radiance arriving along `ray` (unit direction) at its origin.
    #[must_use]
    pub fn radiance(&self, ray: Ray, max_bounces: u32, rng: &mut Rng) -> Vec3 {
        self.radiance_from(ray, None, max_bounces, rng)
    }

    /// One estimate of the irradiance (W/m^2) on side `m` (unit normal) of the point `p` of
    /// triangle `tri`: pi times the radiance along a cosine-distributed direction.
    #[must_use]
    pub fn irradiance(&self, p: Vec3, m: Vec3, tri: u32, max_bounces: u32, rng: &mut Rng) -> Vec3 {
        let w = crate::sampling::cosine_hemisphere(m, rng.uniform(), rng.uniform());
        std::f32::consts::PI * self.radiance_from(Ray::new(p, w), Some(tri), max_bounces, rng)
    }

    /// [`Self::radiance`] for a ray leaving triangle `skip`.
    fn radiance_from(&self, ray: Ray, skip: Option<u32>, max_bounces: u32, rng: &mut Rng) -> Vec3 {
        let mut l = Vec3::ZERO;
        let mut beta = Vec3::ONE;
        let mut ray = ray;
        let mut skip = skip;
        // Density of the BRDF draw that made `ray`, for MIS on emitters it hits (None: an eye ray).
        let mut bsdf_pdf: Option<f32> = None;
        for bounce in 0..max_bounces {
            let Some(hit) = self.bvh.closest(&ray, self.eps, f32::INFINITY, skip) else {
                break;
            };
            let tri = hit.triangle as usize;
            let p = ray.at(hit.t);
            let n = self.normals[tri];
            let wo = -ray.dir;
            let ke = self.emission[tri];
            let cos_l = n.dot(wo);
            if cos_l > 0.0 && ke.max_element() > 0.0 {
                let w = match bsdf_pdf {
                    None => 1.0,
                    Some(pb) => {
                        let pl = self.pick_density[tri] * hit.t * hit.t / cos_l;
                        power_heuristic(pb, pl)
                    }
                };
                l += beta * ke * w;
            }
            let brdf = &self.brdfs[self.material[tri] as usize];
            if brdf.is_black() {
                break;
            }
            // The flat side of `wo`, and the normal the point is shaded with on it.
            let g = if cos_l > 0.0 { n } else { -n };
            let m = match &self.vertex_normals[tri] {
                Some(vn) => fiat_core::normals::facing(&self.bvh.triangles()[tri], Some(vn), p, wo),
                None => g,
            };
            l += beta * self.direct(p, wo, m, g, tri as u32, brdf, rng);
            let Some(s) = brdf.sample(wo, m, [rng.uniform(), rng.uniform(), rng.uniform()]) else {
                break;
            };
            if s.wi.dot(g) <= 0.0 {
                break; // below the flat surface: the light would pass through it
            }
            beta *= s.f * (s.wi.dot(m) / s.pdf);
            if bounce >= ROULETTE_AFTER {
                let q = beta.max_element().min(0.95);
                if q <= 0.0 || rng.uniform() >= q {
                    break;
                }
                beta /= q;
            }
            bsdf_pdf = Some(s.pdf);
            ray = Ray::new(p, s.wi);
            skip = Some(tri as u32);
        }
        l
    }

    /// Next-event estimation at `p`: one point on one area emitter (MIS-weighted against the
    /// BRDF's draw) and every directional light (a delta: light sampling only). `m` is the
    /// shading normal, `g` the flat one on the same side: light comes from above both.
    #[allow(clippy::too_many_arguments)]
    fn direct(
        &self,
        p: Vec3,
        wo: Vec3,
        m: Vec3,
        g: Vec3,
        tri: u32,
        brdf: &Brdf,
        rng: &mut Rng,
    ) -> Vec3 {
        let mut l = Vec3::ZERO;
        if !self.emitters.is_empty() {
            let e = self.pick_emitter(rng.uniform());
            let t = &self.bvh.triangles()[e as usize];
            let (u, v) = uniform_triangle(rng.uniform(), rng.uniform());
            let q = t.point(u, v);
            let d = q - p;
            let dist2 = d.length_squared();
            if dist2 > 0.0 {
                let dist = dist2.sqrt();
                let wi = d / dist;
                let cos_l = -wi.dot(self.normals[e as usize]);
                let cos_s = wi.dot(m);
                if cos_l > 0.0 && cos_s > 0.0 && wi.dot(g) > 0.0 && e != tri {
                    let f = brdf.eval(wo, wi, m);
                    let ray = Ray::new(p, wi);
                    if f.max_element() > 0.0
                        && !self
                            .bvh
                            .occluded(&ray, self.eps, dist * (1.0 - 1e-4), Some(tri))
                    {
                        let pl = self.pick_density[e as usize] * dist2 / cos_l;
                        let w = power_heuristic(pl, brdf.pdf(wo, wi, m));
                        l += f * self.emission[e as usize] * (cos_s * w / pl);
                    }
                }
            }
        }
        for &(wi, e) in &self.directional {
            let cos_s = wi.dot(m);
            if cos_s > 0.0 && wi.dot(g) > 0.0 {
                let ray = Ray::new(p, wi);
                if !self.bvh.occluded(&ray, self.eps, f32::INFINITY, Some(tri)) {
                    l += brdf.eval(wo, wi, m) * e * cos_s;
                }
            }
        }
        l
    }

    /// Renders `camera`'s view with `options`: both halves, from sample 0.
    pub fn render(&self, camera: &Camera, options: ReferenceOptions) -> Result<ReferenceImage> {
        let mut image = ReferenceImage::new(camera, options)?;
        image.refine(self, options.samples_per_half);
        Ok(image)
    }
}

/// The power heuristic (beta = 2) weight of a strategy of density `a` against one of `b`.
#[inline]
fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 {
        a2 / (a2 + b2)
    } else {
        0.0
    }
}

/// The eye ray through the point (`x + jx`, `y + jy`) of the image plane, `jx, jy` in [0, 1)
/// (0.5: the pixel centre, where FIAT casts its eye rays).
#[must_use]
pub fn camera_ray(c: &Camera, x: u32, y: u32, jx: f32, jy: f32) -> Ray {
    let forward = (c.target - c.position).normalize();
    let right = forward.cross(c.up).normalize();
    let up = right.cross(forward);
    let tan = (c.vfov_deg.to_radians() * 0.5).tan();
    let aspect = c.width as f32 / c.height as f32;
    let u = ((x as f32 + jx) / c.width as f32 * 2.0 - 1.0) * tan * aspect;
    let v = (1.0 - (y as f32 + jy) / c.height as f32 * 2.0) * tan;
    Ray::new(c.position, (forward + right * u + up * v).normalize())
}

/// A progressive reference image: per pixel, the sums of two independent halves of the paths.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceImage {
    camera: Camera,
    options: ReferenceOptions,
    sums: [Vec<DVec3>; 2],
    samples_per_half: u32,
}

impl ReferenceImage {
    /// An image with no samples yet.
    pub fn new(camera: &Camera, options: ReferenceOptions) -> Result<Self> {
        camera.validate()?;
        options.validate()?;
        let n = camera.width as usize * camera.height as usize;
        Ok(ReferenceImage {
            camera: *camera,
            options,
            sums: [vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]],
            samples_per_half: 0,
        })
    }

    /// Adds `more` paths per pixel to each half, continuing the sample sequence: refining by
    /// `a` then `b` gives the same image, bit for bit, as rendering `a + b` at once.
    pub fn refine(&mut self, tracer: &PathTracer, more: u32) {
        let (w, first) = (self.camera.width as usize, self.samples_per_half);
        let (camera, o) = (self.camera, self.options);
        for (half, sums) in self.sums.iter_mut().enumerate() {
            sums.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                for (x, sum) in row.iter_mut().enumerate() {
                    let pixel = (y * w + x) as u64;
                    for s in first..first + more {
                        let mut rng = Rng::new(&[o.seed, half as u64, pixel, s as u64]);
                        let (jx, jy) = if o.antialias {
                            (rng.uniform(), rng.uniform())
                        } else {
                            (0.5, 0.5)
                        };
                        let ray = camera_ray(&camera, x as u32, y as u32, jx, jy);
                        *sum += tracer.radiance(ray, o.max_bounces, &mut rng).as_dvec3();
                    }
                }
            });
        }
        self.samples_per_half += more;
    }

    /// The camera.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The options it was started with.
    #[must_use]
    pub fn options(&self) -> &ReferenceOptions {
        &self.options
    }

    /// Paths per pixel in each half so far.
    #[must_use]
    pub fn samples_per_half(&self) -> u32 {
        self.samples_per_half
    }

    /// Mean radiance of half `h` (0 or 1) per pixel.
    #[must_use]
    pub fn half(&self, h: usize) -> Vec<DVec3> {
        let k = self.samples_per_half.max(1) as f64;
        self.sums[h].iter().map(|s| *s / k).collect()
    }

    /// Mean radiance of both halves per pixel.
    #[must_use]
    pub fn mean(&self) -> Vec<DVec3> {
        let k = 2.0 * self.samples_per_half.max(1) as f64;
        self.sums[0]
            .iter()
            .zip(&self.sums[1])
            .map(|(a, b)| (*a + *b) / k)
            .collect()
    }

    /// The mean as a LUB (f32 radiance), for writing and comparing.
    #[must_use]
    pub fn to_lub(&self) -> Lub {
        let mut lub = Lub::new(self.camera.width, self.camera.height);
        for (d, s) in lub.pixels_mut().iter_mut().zip(self.mean()) {
            *d = s.as_vec3();
        }
        lub
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_are_fiats_eye_rays() {
        let c = Camera {
            position: Vec3::new(0.1, 0.2, 0.3),
            target: Vec3::new(0.5, -0.2, -1.0),
            up: Vec3::Y,
            vfov_deg: 60.0,
            width: 17,
            height: 9,
        };
        for (x, y) in [(0, 0), (16, 8), (5, 3)] {
            let a = camera_ray(&c, x, y, 0.5, 0.5);
            let b = fiat_core::shade::eye_ray(&c, x, y);
            assert!((a.dir - b.dir).length() < 1e-6 && a.origin == b.origin);
        }
    }

    #[test]
    fn power_heuristic_weights_sum_to_one() {
        for (a, b) in [(1.0, 2.0), (0.3, 0.0), (5.0, 5.0)] {
            assert!((power_heuristic(a, b) + power_heuristic(b, a) - 1.0).abs() < 1e-6);
        }
    }
}
