//! The camera flags that `render` and `mpi_render` share (image size, eye, target, field of
//! view): one definition, so the two take the same flags and refuse bad ones the same way.
//! Every flag is checked when it is parsed, the flag and its range named in the error.

use fiat::glam::Vec3;

/// The image and view flags, each overriding the scene camera's.
#[derive(clap::Args, Debug)]
pub struct CameraArgs {
    /// Image width, 1..=32768 (default: the scene camera's).
    #[arg(long, value_parser = crate::solve_args::image_side)]
    pub width: Option<u32>,
    /// Image height, 1..=32768 (default: the scene camera's).
    #[arg(long, value_parser = crate::solve_args::image_side)]
    pub height: Option<u32>,
    /// Camera position x,y,z (default: the scene camera's).
    #[arg(long, value_parser = point, allow_hyphen_values = true)]
    pub eye: Option<Vec3>,
    /// Point the camera looks at, x,y,z (default: the scene camera's).
    #[arg(long, value_parser = point, allow_hyphen_values = true)]
    pub look_at: Option<Vec3>,
    /// Vertical field of view in degrees, in (0, 180) (default: the scene camera's).
    #[arg(long, value_parser = fov)]
    pub fov: Option<f32>,
}

impl CameraArgs {
    /// `camera` with the flags given, checked (a camera inside out, or an eye on its target,
    /// is an error naming the field).
    pub fn apply(&self, mut camera: fiat::Camera) -> Result<fiat::Camera, fiat::FiatError> {
        camera.width = self.width.unwrap_or(camera.width);
        camera.height = self.height.unwrap_or(camera.height);
        camera.position = self.eye.unwrap_or(camera.position);
        camera.target = self.look_at.unwrap_or(camera.target);
        camera.vfov_deg = self.fov.unwrap_or(camera.vfov_deg);
        camera.validate()?;
        Ok(camera)
    }
}

/// A point `x,y,z` of finite numbers.
fn point(s: &str) -> Result<Vec3, String> {
    let parts: Vec<&str> = s.split(',').collect();
    let values: Vec<f32> = parts
        .iter()
        .filter_map(|p| p.trim().parse::<f32>().ok())
        .filter(|v| v.is_finite())
        .collect();
    match values[..] {
        [x, y, z] if parts.len() == 3 => Ok(Vec3::new(x, y, z)),
        _ => Err(format!("`{s}` is not three finite numbers x,y,z")),
    }
}

/// A field of view in degrees, in (0, 180).
fn fov(s: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number in (0, 180)"))?;
    if !(v > 0.0 && v < 180.0) {
        return Err(format!("{v} is outside (0, 180)"));
    }
    Ok(v)
}
