//! Writing a LUB to image files: PNG (tone mapped, sRGB, with an exposure) and OpenEXR
//! (linear float radiance, for other tools).
//!
//! Owns the conversion from radiance to pixels; knows nothing of how the radiance was computed.

use crate::error::{FiatError, Result};
use crate::shade::Lub;
use std::path::Path;

/// The sRGB transfer function of a linear value in [0, 1].
#[must_use]
pub fn srgb_encode(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

fn io_err(path: &Path, e: image::ImageError) -> FiatError {
    match e {
        image::ImageError::IoError(e) => FiatError::io(path, "", e),
        e => FiatError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
            source: None,
        },
    }
}

/// Bytes that writing an image of `width x height` allocates at most at once: the 8-bit PNG
/// buffer, or the EXR's f32 copy and its encoder's (for [`crate::limits::MemoryPlan`]).
#[must_use]
pub fn encoding_bytes(width: u32, height: u32) -> u64 {
    let pixels = u64::from(width) * u64::from(height);
    (pixels * 3).max(pixels * 12 * 2)
}

/// 8-bit sRGB pixels of `lub`: radiance times `exposure`, clipped at 1, sRGB encoded.
#[must_use]
pub fn to_srgb8(lub: &Lub, exposure: f32) -> Vec<u8> {
    lub.pixels()
        .iter()
        .flat_map(|p| (*p * exposure).to_array())
        .map(|c| (srgb_encode(c) * 255.0 + 0.5) as u8)
        .collect()
}

/// Writes `lub` as an 8-bit sRGB PNG, radiance scaled by `exposure` (1 maps radiance 1 to white).
pub fn write_png(lub: &Lub, path: &Path, exposure: f32) -> Result<()> {
    image::save_buffer(
        path,
        &to_srgb8(lub, exposure),
        lub.width(),
        lub.height(),
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| io_err(path, e))
}

/// Writes `lub` as a linear float OpenEXR file (radiance in W/(m^2 sr)).
pub fn write_exr(lub: &Lub, path: &Path) -> Result<()> {
    let data: Vec<f32> = lub.pixels().iter().flat_map(|p| p.to_array()).collect();
    let img = image::Rgb32FImage::from_raw(lub.width(), lub.height(), data).ok_or_else(|| {
        FiatError::Io {
            path: path.display().to_string(),
            message: "image size mismatch".into(),
            source: None,
        }
    })?;
    img.save_with_format(path, image::ImageFormat::OpenExr)
        .map_err(|e| io_err(path, e))
}

/// Reads back an OpenEXR file written by [`write_exr`] (for tests and tools).
pub fn read_exr(path: &Path) -> Result<Lub> {
    let img = image::open(path)
        .map_err(|e| io_err(path, e))?
        .into_rgb32f();
    let mut lub = Lub::new(img.width(), img.height());
    for (dst, src) in lub.pixels_mut().iter_mut().zip(img.pixels()) {
        *dst = glam::Vec3::from(src.0);
    }
    Ok(lub)
}
