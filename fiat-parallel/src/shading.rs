//! Parallel shading (paper section 7): every pixel is independent, so threads need no locks.

use fiat_core::glam::Vec3;
use fiat_core::shade::LightView;
use fiat_core::{Lub, Shader};
use rayon::prelude::*;

/// The paper's scheme (Figure 8): on every scan line, thread `i` of `n` shades pixels
/// `i, i + n, i + 2n, ...`. Each thread collects its pixels, which are then written in place.
pub fn shade_interleaved(shader: &Shader, view: &LightView<'_>, lub: &mut Lub, threads: usize) {
    let n = threads.max(1);
    let (w, h) = (lub.width() as usize, lub.height() as usize);
    let parts: Vec<Vec<Vec3>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .map(|i| {
                s.spawn(move || {
                    let mut out = Vec::with_capacity(w * h / n + h);
                    for y in 0..h {
                        let mut x = i;
                        while x < w {
                            out.push(shader.shade_pixel(view, y * w + x));
                            x += n;
                        }
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|t| t.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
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

/// Rayon's work stealing over the pixels, on `pool`.
pub fn shade_rayon(shader: &Shader, view: &LightView<'_>, lub: &mut Lub, pool: &rayon::ThreadPool) {
    pool.install(|| {
        lub.pixels_mut()
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, p)| *p = shader.shade_pixel(view, i));
    });
}
