//! The error measures between an image and a reference (docs/design.md section 8): relative L1 of block means
//! and of pixels, and the reference's own noise from its two halves.
//!
//! Owns the arithmetic only; knows nothing of how either image was made.

use glam::DVec3;

/// Sum over `block x block` blocks and channels of `|a_b - b_b|` (block sums), and of `b_b`.
fn block_sums(a: &[DVec3], b: &[DVec3], width: usize, height: usize, block: usize) -> (f64, f64) {
    let block = block.max(1);
    let (bw, bh) = (width.div_ceil(block), height.div_ceil(block));
    let mut sa = vec![DVec3::ZERO; bw * bh];
    let mut sb = vec![DVec3::ZERO; bw * bh];
    for y in 0..height {
        for x in 0..width {
            let k = (y / block) * bw + x / block;
            sa[k] += a[y * width + x];
            sb[k] += b[y * width + x];
        }
    }
    let diff = sa
        .iter()
        .zip(&sb)
        .map(|(a, b)| (*a - *b).abs().element_sum())
        .sum();
    (diff, sb.iter().map(|b| b.element_sum()).sum())
}

/// Relative L1 of block means: the sum over blocks and RGB of `|F_b - R_b|` over the sum of
/// `R_b`, for `width x height` images in row-major order.
#[must_use]
pub fn block_l1(
    image: &[DVec3],
    reference: &[DVec3],
    width: usize,
    height: usize,
    block: usize,
) -> f64 {
    let (d, s) = block_sums(image, reference, width, height, block);
    d / s
}

/// Relative L1 per pixel: the sum over pixels and RGB of `|F - R|` over the sum of `R`.
#[must_use]
pub fn pixel_l1(image: &[DVec3], reference: &[DVec3]) -> f64 {
    let d: f64 = image
        .iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).abs().element_sum())
        .sum();
    d / reference.iter().map(|b| b.element_sum()).sum::<f64>()
}

/// The expected block L1 error of the mean of two independent halves `a` and `b`: half their
/// block L1 difference, over the mean's block sums (for Gaussian noise, `E|A - B| / 2` is
/// `E|mean - truth|`).
#[must_use]
pub fn noise(a: &[DVec3], b: &[DVec3], width: usize, height: usize, block: usize) -> f64 {
    let (d, sum_b) = block_sums(a, b, width, height, block);
    let sum_a: f64 = a.iter().map(|p| p.element_sum()).sum();
    0.5 * d / (0.5 * (sum_a + sum_b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_of_known_images() {
        let r = vec![DVec3::ONE; 32 * 32];
        let mut f = r.clone();
        // +10% on the left half, -10% on the right: pixels off 10%; 16x16 blocks too.
        for (i, p) in f.iter_mut().enumerate() {
            *p *= if i % 32 < 16 { 1.1 } else { 0.9 };
        }
        assert!((pixel_l1(&f, &r) - 0.1).abs() < 1e-12);
        assert!((block_l1(&f, &r, 32, 32, 16) - 0.1).abs() < 1e-12);
        // Blocks of 32 average the two halves: no block error.
        assert!(block_l1(&f, &r, 32, 32, 32) < 1e-12);
        // Halves 1.1 and 0.9 times the truth: the mean is exact, the estimate of its error 10%
        // / 2 over a mean of 1.
        let (a, b): (Vec<DVec3>, Vec<DVec3>) = r.iter().map(|p| (*p * 1.1, *p * 0.9)).unzip();
        assert!((noise(&a, &b, 32, 32, 16) - 0.1).abs() < 1e-12);
    }
}
