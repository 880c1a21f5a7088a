//! The pinhole camera (docs/design.md section 6), as plain data.
//!
//! Owns the camera description and its validation. Shading (which casts the eye rays) is not
//! here.

use crate::error::{FiatError, Result};
use glam::Vec3;

/// Largest image width or height [`Camera::validate`] accepts: pixel indices stay in `u32`.
pub const MAX_IMAGE_SIDE: u32 = 1 << 15;

/// Image height of a camera a scene file does not size (a glTF camera, a scene's default
/// view, [`crate::Scene::view`]): 256 pixels.
pub const DEFAULT_IMAGE_HEIGHT: u32 = 256;

/// A pinhole camera: position, target, up, vertical field of view, image size.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    /// Eye position.
    pub position: Vec3,
    /// Point looked at.
    pub target: Vec3,
    /// Up direction (not parallel to the view).
    pub up: Vec3,
    /// Vertical field of view in degrees, in (0, 180).
    pub vfov_deg: f32,
    /// Image width in pixels, 1..=[`MAX_IMAGE_SIDE`].
    pub width: u32,
    /// Image height in pixels, 1..=[`MAX_IMAGE_SIDE`].
    pub height: u32,
}

/// The image plane of a [`Camera`]: its frame and scale, from which an eye ray's direction
/// through an image point, and the image point of a direction, both follow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImagePlane {
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit direction of the image's +x.
    pub right: Vec3,
    /// Unit direction of the image's -y (rows go down).
    pub up: Vec3,
    /// Half the height of the image plane at unit distance: `tan(vfov / 2)`.
    pub half_height: f32,
    /// Width over height.
    pub aspect: f32,
    /// Image size in pixels.
    pub size: (f32, f32),
}

impl ImagePlane {
    /// The (unnormalised) direction through image point `(px, py)`, in pixels from the
    /// top-left corner.
    #[inline]
    #[must_use]
    pub fn direction(&self, px: f32, py: f32) -> Vec3 {
        let u = (px / self.size.0 * 2.0 - 1.0) * self.half_height * self.aspect;
        let v = (1.0 - py / self.size.1 * 2.0) * self.half_height;
        self.forward + self.right * u + self.up * v
    }

    /// The image point (pixels from the top-left corner) of a point at `(x, y, z)` in the
    /// camera's frame (`z` along [`Self::forward`], > 0).
    #[inline]
    #[must_use]
    pub fn pixel(&self, x: f32, y: f32, z: f32) -> (f32, f32) {
        let (u, v) = (x / z, y / z);
        (
            (u / (self.half_height * self.aspect) + 1.0) * 0.5 * self.size.0,
            (1.0 - v / self.half_height) * 0.5 * self.size.1,
        )
    }
}

impl Camera {
    /// The image plane eye rays are cast through.
    #[must_use]
    pub fn image_plane(&self) -> ImagePlane {
        let forward = (self.target - self.position).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        let tan = (self.vfov_deg.to_radians() * 0.5).tan();
        let aspect = self.width as f32 / self.height as f32;
        ImagePlane {
            forward,
            right,
            up,
            half_height: tan,
            aspect,
            size: (self.width as f32, self.height as f32),
        }
    }

    /// Checks that the camera can form an image: finite, a view direction, `up` not parallel to
    /// it, a field of view in (0, 180) degrees and an image of 1..=[`MAX_IMAGE_SIDE`] pixels a side.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| FiatError::InvalidCamera { field, reason };
        for (field, v) in [
            ("position", self.position),
            ("target", self.target),
            ("up", self.up),
        ] {
            if !v.is_finite() {
                return Err(bad(field, format!("= {v} is not finite")));
            }
        }
        let view = self.target - self.position;
        if view.length_squared() < 1e-20 {
            return Err(bad("target", "equals position: no view direction".into()));
        }
        if self.up.length_squared() < 1e-20
            || view.normalize().cross(self.up.normalize()).length() < 1e-6
        {
            return Err(bad(
                "up",
                format!(
                    "= {} is zero or parallel to the view direction {view}",
                    self.up
                ),
            ));
        }
        if !(self.vfov_deg > 0.0 && self.vfov_deg < 180.0) {
            return Err(bad(
                "vfov_deg",
                format!("= {} must be in (0, 180)", self.vfov_deg),
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(bad(
                "width",
                format!("image size {}x{} is empty", self.width, self.height),
            ));
        }
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if v > MAX_IMAGE_SIDE {
                return Err(bad(
                    field,
                    format!("= {v} is over the largest image side, {MAX_IMAGE_SIDE}"),
                ));
            }
        }
        Ok(())
    }
}
