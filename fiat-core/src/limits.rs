//! What a run will allocate, estimated from its inputs before anything large is allocated,
//! and checked against one memory limit (the paper's conclusion, section 9: memory, not time,
//! bounds FIAT).
//!
//! Owns the plan (a list of estimated allocations) and its check. Each estimate comes from the
//! type that allocates (`Lub::bytes_for`, `Shader::bytes_for`, `LightField::estimate_bytes`);
//! this module never allocates what it estimates.

use crate::camera::Camera;
use crate::error::{FiatError, Result};
use crate::shade::{Lub, ShadeOptions, Shader};

/// One allocation a run will make: what it is, the input that sizes it, its bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Allocation {
    /// What is allocated ("the LUB image").
    pub what: &'static str,
    /// The input that drives its size, as the user gave it ("image 640x480").
    pub input: String,
    /// Estimated bytes.
    pub bytes: u64,
}

/// The allocations of a run, estimated before any is made, and their check against a limit.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryPlan {
    allocations: Vec<Allocation>,
}

impl MemoryPlan {
    /// An empty plan.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// What an image of `camera`'s size shaded under `shading` costs: the LUB, the shader's
    /// visible points (one per eye ray) and leaf lists, and the PNG and EXR encoding buffers
    /// (`crate::output`).
    #[must_use]
    pub fn for_image(camera: &Camera, shading: &ShadeOptions) -> Self {
        let size = format!("image {}x{}", camera.width, camera.height);
        let mut plan = Self::new();
        plan.add(
            "the LUB image",
            size.clone(),
            Lub::bytes_for(camera.width, camera.height),
        );
        plan.add(
            "visible points of the eye rays",
            size.clone(),
            Shader::bytes_for(camera, shading),
        );
        plan.add(
            "PNG and EXR encoding buffers",
            size,
            crate::output::encoding_bytes(camera.width, camera.height),
        );
        plan
    }

    /// Adds what shading `scene` under `shading` keeps beside the image, for a solve under
    /// `solve`: under [`crate::shade::Gather::Cached`], the gather lattices of one light
    /// ([`crate::gather_cache::bytes_bound`]); nothing otherwise.
    pub fn add_shading(
        &mut self,
        scene: &crate::Scene,
        solve: &crate::SolveOptions,
        shading: &ShadeOptions,
    ) -> &mut Self {
        if shading.gather == crate::shade::Gather::Cached {
            self.add(
                "the gather lattices of --shading cached",
                format!(
                    "the scene's triangles, max depth {}, {} sexels",
                    solve.max_depth, solve.sexels
                ),
                crate::gather_cache::bytes_bound(scene, solve.max_depth, solve.sexels),
            );
        }
        self
    }

    /// Adds an allocation of `bytes`, sized by `input`.
    pub fn add(&mut self, what: &'static str, input: impl Into<String>, bytes: u64) -> &mut Self {
        self.allocations.push(Allocation {
            what,
            input: input.into(),
            bytes,
        });
        self
    }

    /// The allocations so far.
    #[must_use]
    pub fn allocations(&self) -> &[Allocation] {
        &self.allocations
    }

    /// Bytes of all allocations (saturating: an estimate past `u64` is simply too large).
    #[must_use]
    pub fn total(&self) -> u64 {
        self.allocations
            .iter()
            .fold(0u64, |s, a| s.saturating_add(a.bytes))
    }

    /// What `limit_bytes` leaves after this plan (0 when the plan exceeds it).
    #[must_use]
    pub fn left(&self, limit_bytes: u64) -> u64 {
        limit_bytes.saturating_sub(self.total())
    }

    /// Refuses a plan over `limit_bytes`, naming its largest allocation and the input that
    /// sizes it.
    pub fn check(&self, limit_bytes: u64) -> Result<()> {
        let total = self.total();
        if total <= limit_bytes {
            return Ok(());
        }
        let largest = self
            .allocations
            .iter()
            .max_by_key(|a| a.bytes)
            .map_or_else(String::new, |a| {
                format!("{} ({} bytes, from {})", a.what, a.bytes, a.input)
            });
        Err(FiatError::OverMemory {
            estimate_bytes: total,
            limit_bytes,
            largest,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn camera(width: u32, height: u32) -> Camera {
        Camera {
            position: Vec3::ZERO,
            target: Vec3::Z,
            up: Vec3::Y,
            vfov_deg: 60.0,
            width,
            height,
        }
    }

    #[test]
    fn an_image_costs_what_its_buffers_hold() {
        let one_ray = ShadeOptions::default().with_pixel_samples(1);
        let plan = MemoryPlan::for_image(&camera(64, 32), &one_ray);
        let pixels = 64 * 32;
        // The LUB is one Vec3 of f32 per pixel.
        assert_eq!(plan.allocations()[0].bytes, pixels * 12);
        // The shader holds at least a leaf index per pixel besides the visible point.
        assert!(plan.allocations()[1].bytes >= pixels * (32 + 4));
        assert!(plan.total() > pixels * 48);
        assert!(plan.check(plan.total()).is_ok());
        // Four eye rays a pixel hold four visible points.
        let four = MemoryPlan::for_image(&camera(64, 32), &one_ray.with_pixel_samples(2));
        assert!(four.allocations()[1].bytes >= pixels * (4 * 32 + 4));
    }

    #[test]
    fn a_plan_over_the_limit_names_its_largest_part_and_input() {
        let plan = MemoryPlan::for_image(&camera(60_000, 60_000), &ShadeOptions::default());
        let e = plan.check(4 << 30).unwrap_err().to_string();
        assert!(
            e.contains("visible points") && e.contains("image 60000x60000"),
            "{e}"
        );
        assert!(e.contains(&(4u64 << 30).to_string()), "{e}");
        assert_eq!(plan.left(1 << 30), 0);
    }
}
