//! Rooms with a floor of many triangles, for measuring how a solve grows with the triangle
//! count at fixed octree settings.
//!
//! Owns the construction of these scenes only.

use crate::camera::Camera;
use crate::scene::{Material, Scene};
use glam::Vec3;

/// Height of the floor at `(x, z)` in the unit room: gentle hills and a ridge, at most 0.12 m
/// high, so that the floor's triangles face many directions and shade one another.
fn height(x: f32, z: f32) -> f32 {
    use std::f32::consts::PI;
    let hills = 0.5 + 0.5 * (3.0 * PI * x).sin() * (2.0 * PI * z).cos();
    let ridge = (-((x - z) * 6.0).powi(2)).exp();
    0.06 * hills + 0.06 * ridge
}

/// A closed room `[0, 1]^3` whose floor is a height field of `quads x quads` quads (2 x quads^2
/// triangles, at least 1), lit by a square lamp under the ceiling; the walls are diffuse, red
/// on the left and green on the right, and the camera looks in from the front wall.
/// `quads` = 22, 71 and 224 give rooms of about 1k, 10k and 100k triangles.
#[must_use]
pub fn terrain_room(name: &str, quads: usize) -> Scene {
    let quads = quads.max(1);
    let mut s = Scene::new(name);
    let white = s.add_material(Material::diffuse("white", Vec3::splat(0.7)));
    let red = s.add_material(Material::diffuse("red", Vec3::new(0.63, 0.065, 0.05)));
    let green = s.add_material(Material::diffuse("green", Vec3::new(0.14, 0.45, 0.091)));
    let ground = s.add_material(Material::diffuse("ground", Vec3::new(0.5, 0.45, 0.35)));
    let lamp =
        s.add_material(Material::diffuse("lamp", Vec3::ZERO).with_emission(Vec3::splat(8.0)));
    let v = Vec3::new;
    // Walls, counter-clockwise seen from inside (their normals point in).
    s.add_quad(
        v(0., 0., 0.),
        v(0., 1., 0.),
        v(0., 1., 1.),
        v(0., 0., 1.),
        red,
    );
    s.add_quad(
        v(1., 0., 0.),
        v(1., 0., 1.),
        v(1., 1., 1.),
        v(1., 1., 0.),
        green,
    );
    s.add_quad(
        v(0., 0., 0.),
        v(1., 0., 0.),
        v(1., 1., 0.),
        v(0., 1., 0.),
        white,
    );
    s.add_quad(
        v(0., 0., 1.),
        v(0., 1., 1.),
        v(1., 1., 1.),
        v(1., 0., 1.),
        white,
    );
    s.add_quad(
        v(0., 1., 0.),
        v(1., 1., 0.),
        v(1., 1., 1.),
        v(0., 1., 1.),
        white,
    );
    // The lamp just below the ceiling, facing down.
    let y = 0.99;
    s.add_quad(
        v(0.4, y, 0.4),
        v(0.6, y, 0.4),
        v(0.6, y, 0.6),
        v(0.4, y, 0.6),
        lamp,
    );
    // The floor: quads split along alternating diagonals, normals up.
    let n = quads as f32;
    let p = |i: usize, j: usize| {
        let (x, z) = (i as f32 / n, j as f32 / n);
        v(x, height(x, z), z)
    };
    for j in 0..quads {
        for i in 0..quads {
            let (a, b, c, d) = (p(i, j), p(i, j + 1), p(i + 1, j + 1), p(i + 1, j));
            s.add_quad(a, b, c, d, ground);
        }
    }
    s.camera = Some(Camera {
        position: v(0.5, 0.55, 0.98),
        target: v(0.5, 0.3, 0.0),
        up: Vec3::Y,
        vfov_deg: 70.0,
        width: 256,
        height: 256,
    });
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rooms_have_the_triangles_they_promise_and_face_the_right_way() {
        for (quads, triangles) in [(22, 980), (71, 10_094), (224, 100_364)] {
            let s = terrain_room("t", quads);
            assert_eq!(s.triangles.len(), triangles);
            s.validate().unwrap();
        }
        let s = terrain_room("t", 4);
        // Walls and lamp first (12 triangles), then the floor.
        let inside = Vec3::splat(0.5);
        for t in &s.triangles[..10] {
            let c = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
            assert!(t.triangle.normal().dot(inside - c) > 0.0, "a wall faces in");
        }
        assert!(
            s.triangles[10].triangle.normal().y < -0.99,
            "the lamp faces down"
        );
        assert!(
            s.triangles[12..]
                .iter()
                .all(|t| t.triangle.normal().y > 0.5),
            "the floor faces up"
        );
    }
}
