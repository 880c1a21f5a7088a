//! Parallel shading (paper section 7): every pixel is independent, so threads need no locks.
//! Also the first flight that shading needs, its shot rays cast on the shading pool.

use fiat_core::glam::Vec3;
use fiat_core::kernel::Transport;
use fiat_core::setup::Setup;
use fiat_core::shade::{LatticePoint, LightView};
use fiat_core::shoot::{Sample, Shot};
use fiat_core::{Camera, Lub, ShadeOptions, Shader, Solver};
use rayon::prelude::*;
use std::sync::Arc;

/// The paper's scheme (Figure 8): on every scan line, thread `i` of `n` shades pixels
/// `i, i + n, i + 2n, ...`. Each thread collects its pixels, which are then written in place.
/// `threads = 0` is one per core, as everywhere in this crate.
pub fn shade_interleaved(shader: &Shader, view: &LightView<'_>, lub: &mut Lub, threads: usize) {
    let n = interleaved_threads(threads);
    let (w, h) = (lub.width() as usize, lub.height() as usize);
    // Before its pixels, each thread gathers its share of the lattice points the view reads
    // and the light lacks ([`Shader::missing_lattice_points`]): threads shading neighbouring
    // pixels would otherwise need the same points at once, and one would wait while the
    // other gathers. A warm view finds none; one thread needs no share.
    let points = if n > 1 {
        merged(on_threads(n, |i| shader.missing_lattice_points(view, i, n)))
    } else {
        Vec::new()
    };
    let parts: Vec<Vec<Vec3>> = on_threads(n, |i| {
        let mine: Vec<LatticePoint> = points.iter().skip(i).step_by(n).copied().collect();
        shader.fill_lattice_points(view, &mine);
        let mut out = Vec::with_capacity(w * h / n + h);
        for y in 0..h {
            let mut x = i;
            while x < w {
                out.push(shader.shade_pixel(view, y * w + x));
                x += n;
            }
        }
        out
    });
    let pixels = lub.pixels_mut();
    for (i, part) in parts.iter().enumerate() {
        let mut values = part.iter();
        for y in 0..h {
            let mut x = i;
            while x < w {
                if let Some(v) = values.next() {
                    pixels[y * w + x] = *v;
                }
                x += n;
            }
        }
    }
}

/// `f(i)` for `i` in `0..n` on `n` scoped threads, in order.
fn on_threads<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let f = &f;
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..n).map(|i| s.spawn(move || f(i))).collect();
        handles
            .into_iter()
            .map(|t| t.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// What [`shade_interleaved`] does before its pixels, as tasks of `pool`: the lattice points
/// the view reads and the light lacks ([`Shader::missing_lattice_points`]), listed by `n`
/// tasks, merged, and gathered in chunks, so that no two threads wait on one point.
fn prefill_rayon(shader: &Shader, view: &LightView<'_>, pool: &rayon::ThreadPool) {
    let n = pool.current_num_threads();
    if n <= 1 {
        return;
    }
    pool.install(|| {
        let lists: Vec<Vec<LatticePoint>> = (0..n)
            .into_par_iter()
            .map(|i| shader.missing_lattice_points(view, i, n))
            .collect();
        let points = merged(lists);
        // Small tasks: a lattice point's gather is a few hundred rays.
        points
            .par_chunks(16)
            .for_each(|chunk| shader.fill_lattice_points(view, chunk));
    });
}

/// The threads' lists of missing lattice points as one, sorted, without repeats.
fn merged(lists: Vec<Vec<LatticePoint>>) -> Vec<LatticePoint> {
    let mut points: Vec<LatticePoint> = lists.into_iter().flatten().collect();
    points.sort_unstable();
    points.dedup();
    points
}

/// Threads of an interleaved pass: `threads`, or one per core for 0.
fn interleaved_threads(threads: usize) -> usize {
    if threads == 0 {
        crate::available_cores()
    } else {
        threads
    }
}

/// Rayon's work stealing over the pixels, on `pool`.
pub fn shade_rayon(shader: &Shader, view: &LightView<'_>, lub: &mut Lub, pool: &rayon::ThreadPool) {
    prefill_rayon(shader, view, pool);
    pool.install(|| {
        lub.pixels_mut()
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, p)| *p = shader.shade_pixel(view, i));
    });
}

/// [`Shader::new`] on `pool`: the eye rays cast by bands of rows as tasks of the pool, each
/// filling its part of one list of visible points, so the shader is the one [`Shader::new`]
/// builds, bit for bit, in the memory it takes.
pub fn shader_on(
    pool: &rayon::ThreadPool,
    tr: &Transport<'_>,
    camera: Camera,
    options: ShadeOptions,
) -> fiat_core::Result<Shader> {
    let mut visible = Shader::blank_eye_rays(&camera, &options)?;
    // Bands of a few rows: enough tasks to balance the threads, few enough to cost nothing.
    const BAND: u32 = 4;
    let band = BAND as usize * camera.width as usize * options.rays_per_pixel() as usize;
    let raster = Shader::eye_raster(tr, &camera);
    pool.install(|| {
        visible
            .par_chunks_mut(band)
            .enumerate()
            .try_for_each(|(b, part)| {
                Shader::eye_rays_in(&raster, tr, &options, b as u32 * BAND, part)
            })
    })?;
    Shader::from_eye_rays_on(&raster, tr, options, visible)
}

/// Casts the setup's shot rays of `samples` ([`fiat_core::setup::Setup::cast`]) on `pool`
/// when it has several threads, in turn otherwise: the same shots either way.
pub fn cast_on(
    pool: Option<&rayon::ThreadPool>,
    tr: &Transport<'_>,
    samples: &[Sample],
    shots: &mut [Vec<Shot>],
) {
    let each = |(s, out): (&Sample, &mut Vec<Shot>)| tr.cast_sample(s, out);
    match pool {
        Some(pool) if pool.current_num_threads() > 1 => {
            pool.install(|| samples.par_iter().zip(shots.par_iter_mut()).for_each(each));
        }
        _ => samples.iter().zip(shots.iter_mut()).for_each(each),
    }
}

/// The setup of a solve on `pool`'s threads: its shot rays cast there, the rest serial.
struct OnPool<'p>(&'p rayon::ThreadPool);

impl Setup for OnPool<'_> {
    fn cast(&mut self, tr: &Transport<'_>, samples: &[Sample], shots: &mut [Vec<Shot>]) {
        cast_on(Some(self.0), tr, samples, shots);
    }
}

/// `solver`'s first flight (the black solve whose light shading replaces by direct light,
/// [`Solver::first_flight`]), its shot rays cast on `pool` if it is made now: call it before
/// the first view so that the view does not make it on one thread. The same solve either way.
pub fn first_flight_on<'s>(pool: &rayon::ThreadPool, solver: &'s Solver) -> Option<&'s Solver> {
    solver.first_flight_with(OnPool(pool))
}

/// What a parallel shading pass did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShadeStats {
    /// Wall time of the pass.
    pub wall: std::time::Duration,
    /// Pixels shaded per thread (work stealing decides for rayon; the split for interleaved).
    pub pixels: Vec<u64>,
}

/// A way of shading the whole LUB, possibly on several threads.
pub trait ShadeStrategy {
    /// Kebab-case name.
    fn name(&self) -> &'static str;
    /// Shades every pixel of `lub` from `view`.
    fn shade(&mut self, shader: &Shader, view: &LightView<'_>, lub: &mut Lub) -> ShadeStats;
}

/// The paper's interleaved pixels (Figure 8) on `threads` scoped threads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interleaved {
    /// Threads (0: one per core).
    pub threads: usize,
}

impl ShadeStrategy for Interleaved {
    fn name(&self) -> &'static str {
        "interleaved"
    }

    fn shade(&mut self, shader: &Shader, view: &LightView<'_>, lub: &mut Lub) -> ShadeStats {
        let t = std::time::Instant::now();
        shade_interleaved(shader, view, lub, self.threads);
        let n = interleaved_threads(self.threads);
        let (w, h) = (lub.width() as u64, lub.height() as u64);
        let pixels = (0..n as u64)
            .map(|i| h * ((w + n as u64 - 1 - i) / n as u64))
            .collect();
        ShadeStats {
            wall: t.elapsed(),
            pixels,
        }
    }
}

/// Rayon's work stealing over pixels, on a pool started once.
#[derive(Debug)]
pub struct RayonShade {
    pool: Arc<rayon::ThreadPool>,
}

impl RayonShade {
    /// A pool of `threads` workers (0: one per core; at most [`crate::max_threads`]).
    pub fn new(threads: usize) -> Result<Self, crate::ParallelError> {
        Ok(Self::with_pool(crate::pool(threads, "shade")?))
    }

    /// On the caller's `pool`: the one a strategy solved on ([`crate::DirectionOwnership::pool`]),
    /// say, so that a solve and its shading share one set of threads.
    #[must_use]
    pub fn with_pool(pool: Arc<rayon::ThreadPool>) -> Self {
        RayonShade { pool }
    }
}

impl ShadeStrategy for RayonShade {
    fn name(&self) -> &'static str {
        "rayon"
    }

    fn shade(&mut self, shader: &Shader, view: &LightView<'_>, lub: &mut Lub) -> ShadeStats {
        let t = std::time::Instant::now();
        let n = self.pool.current_num_threads();
        let counts: Vec<std::sync::atomic::AtomicU64> = (0..n)
            .map(|_| std::sync::atomic::AtomicU64::new(0))
            .collect();
        prefill_rayon(shader, view, &self.pool);
        self.pool.install(|| {
            lub.pixels_mut()
                .par_iter_mut()
                .enumerate()
                .for_each(|(i, p)| {
                    *p = shader.shade_pixel(view, i);
                    let k = rayon::current_thread_index().unwrap_or(0).min(n - 1);
                    counts[k].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                });
        });
        ShadeStats {
            wall: t.elapsed(),
            pixels: counts
                .iter()
                .map(|c| c.load(std::sync::atomic::Ordering::Relaxed))
                .collect(),
        }
    }
}
