//! The paper's five test scenes (section 4.2.1), built in code so the library runs without
//! files. They match `scenes/*.obj|mtl|json` (same vertices, faces, order and materials).
//!
//! Owns scene construction only.

mod terrain;

pub use terrain::terrain_room;

use crate::camera::Camera;
use crate::scene::{DirectionalLight, Material, Scene};
use glam::Vec3;

fn grey() -> Vec3 {
    Vec3::splat(0.7)
}

/// The emitting front wall of the rooms: black, radiance 1 on its -z side.
fn light() -> Material {
    Material::diffuse("light", Vec3::ZERO).with_emission(Vec3::ONE)
}

fn red() -> Material {
    Material::diffuse("left", Vec3::new(0.7, 0.1, 0.1))
}

fn blue() -> Material {
    Material::diffuse("right", Vec3::new(0.1, 0.1, 0.7))
}

fn shiny(name: &str) -> Material {
    Material::glossy(name, Vec3::splat(0.28), Vec3::splat(0.42), 50.0)
}

/// The camera of the rooms: inside the front wall, looking at the back wall.
fn room_camera() -> Camera {
    Camera {
        position: Vec3::new(0.5, 0.5, 0.99),
        target: Vec3::new(0.5, 0.5, 0.0),
        up: Vec3::Y,
        vfov_deg: 75.0,
        width: 256,
        height: 256,
    }
}

/// The room of scenes 2 and 3, with `floor` as the floor's material.
fn room(name: &str, floor: Material) -> Scene {
    let v = [
        Vec3::new(0., 0., 0.),
        Vec3::new(0., 0., 1.),
        Vec3::new(1., 0., 1.),
        Vec3::new(1., 0., 0.),
        Vec3::new(0., 1., 0.),
        Vec3::new(1., 1., 0.),
        Vec3::new(1., 1., 1.),
        Vec3::new(0., 1., 1.),
    ];
    let mut s = Scene::new(name);
    let mats = [
        floor,
        Material::diffuse("ceiling", grey()),
        Material::diffuse("back", grey()),
        red(),
        blue(),
        light(),
    ];
    let faces: [[usize; 3]; 12] = [
        [1, 2, 3],
        [1, 3, 4], // floor
        [5, 6, 7],
        [5, 7, 8], // ceiling
        [1, 4, 6],
        [1, 6, 5], // back
        [1, 5, 8],
        [1, 8, 2], // left
        [4, 3, 7],
        [4, 7, 6], // right
        [2, 8, 7],
        [2, 7, 3], // light
    ];
    let ids: Vec<u32> = mats.into_iter().map(|m| s.add_material(m)).collect();
    for (k, f) in faces.iter().enumerate() {
        s.add_triangle(v[f[0] - 1], v[f[1] - 1], v[f[2] - 1], ids[k / 2]);
    }
    s.camera = Some(room_camera());
    s
}

/// The open room of scenes 2a and 3a (no floor, no back wall), with `ceiling` on top.
fn open_room(name: &str, ceiling: Material) -> Scene {
    let v = [
        Vec3::new(0., 1., 0.),
        Vec3::new(1., 1., 0.),
        Vec3::new(1., 1., 1.),
        Vec3::new(0., 1., 1.),
        Vec3::new(0., 0., 0.),
        Vec3::new(0., 0., 1.),
        Vec3::new(1., 0., 0.),
        Vec3::new(1., 0., 1.),
    ];
    let mut s = Scene::new(name);
    let mats = [ceiling, red(), blue(), light()];
    let faces: [[usize; 3]; 8] = [
        [1, 2, 3],
        [1, 3, 4], // ceiling
        [5, 1, 4],
        [5, 4, 6], // left
        [7, 8, 3],
        [7, 3, 2], // right
        [6, 4, 3],
        [6, 3, 8], // light
    ];
    let ids: Vec<u32> = mats.into_iter().map(|m| s.add_material(m)).collect();
    for (k, f) in faces.iter().enumerate() {
        s.add_triangle(v[f[0] - 1], v[f[1] - 1], v[f[2] - 1], ids[k / 2]);
    }
    s.camera = Some(room_camera());
    s
}

/// The crease angle of scene 1's vertex normals, in degrees.
pub const SCENE1_CREASE_DEG: f32 = 20.0;

/// Scene 1: the shiny ashtray (Kd 0.32, Ks 0.48, Ns 50), 600 triangles, under a directional
/// light travelling (1, -1, 0)/sqrt 2 with irradiance 1 W/m^2: a caustic in the bowl. Shaded
/// smooth around its axis ([`Scene::smooth_normals`] at [`SCENE1_CREASE_DEG`]: the 9 degrees
/// between segments are smoothed, the profile's corners of 27 degrees and more kept).
#[must_use]
pub fn scene1() -> Scene {
    const PROFILE: [(f32, f32); 9] = [
        (0.0, 0.02),
        (0.15, 0.02),
        (0.30, 0.02),
        (0.31, 0.12),
        (0.32, 0.22),
        (0.36, 0.24),
        (0.40, 0.24),
        (0.41, 0.0),
        (0.36, 0.0),
    ];
    const SEGMENTS: usize = 40;
    let point = |i: usize, j: usize| {
        let (r, h) = PROFILE[i];
        let a = 2.0 * std::f64::consts::PI * (j % SEGMENTS) as f64 / SEGMENTS as f64;
        Vec3::new(
            (r as f64 * a.cos()) as f32,
            h,
            (-(r as f64) * a.sin()) as f32,
        )
    };
    let mut s = Scene::new("scene1");
    let m = s.add_material(Material::glossy(
        "ashtray",
        Vec3::splat(0.32),
        Vec3::splat(0.48),
        50.0,
    ));
    for i in 0..PROFILE.len() - 1 {
        for j in 0..SEGMENTS {
            s.add_triangle(point(i, j), point(i + 1, j), point(i + 1, j + 1), m);
            if i > 0 {
                s.add_triangle(point(i, j), point(i + 1, j + 1), point(i, j + 1), m);
            }
        }
    }
    s.directional_lights.push(DirectionalLight {
        direction: Vec3::new(1.0, -1.0, 0.0).normalize(),
        irradiance: Vec3::ONE,
    });
    s.smooth_normals(SCENE1_CREASE_DEG);
    s.camera = Some(Camera {
        position: Vec3::new(0.0, 1.1, 1.1),
        target: Vec3::new(0.0, 0.04, 0.0),
        up: Vec3::Y,
        vfov_deg: 40.0,
        width: 256,
        height: 256,
    });
    s
}

/// Scene 2: the diffuse room, red left wall, blue right wall, lit by its front wall. 12 triangles.
#[must_use]
pub fn scene2() -> Scene {
    room("scene2", Material::diffuse("floor", grey()))
}

/// Scene 3: scene 2 with a shiny floor (Kd 0.28, Ks 0.42, Ns 50).
#[must_use]
pub fn scene3() -> Scene {
    room("scene3", shiny("floor"))
}

/// Scene 2a: scene 2 without floor and back wall. 8 triangles.
#[must_use]
pub fn scene2a() -> Scene {
    open_room("scene2a", Material::diffuse("ceiling", grey()))
}

/// Scene 3a: scene 2a with a shiny ceiling.
#[must_use]
pub fn scene3a() -> Scene {
    open_room("scene3a", shiny("ceiling"))
}

/// The Cornell box in metres, from the published Cornell measurements (floor, ceiling, back,
/// red and green walls, the two rotated blocks; 32 triangles), open at the front, lit by its
/// ceiling light. The light is lowered 0.5 mm below the ceiling so that the two do not share a
/// plane. Reflectances are the usual RGB fits of the measured spectra; `tall` is the tall
/// block's material.
fn cornell(name: &str, tall: Material) -> Scene {
    let mut s = Scene::new(name);
    let white = s.add_material(Material::diffuse("white", Vec3::new(0.725, 0.71, 0.68)));
    let red = s.add_material(Material::diffuse("red", Vec3::new(0.63, 0.065, 0.05)));
    let green = s.add_material(Material::diffuse("green", Vec3::new(0.14, 0.45, 0.091)));
    let lamp = s.add_material(
        Material::diffuse("light", Vec3::splat(0.78)).with_emission(Vec3::new(17.0, 12.0, 4.0)),
    );
    let tall = s.add_material(tall);
    let mm = |x: f32, y: f32, z: f32| Vec3::new(x, y, z) * 1e-3;
    let quads: [([f32; 12], u32); 17] = [
        (
            [
                552.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 559.2, 549.6, 0.0, 559.2,
            ],
            white,
        ), // floor
        (
            [
                556.0, 548.8, 0.0, 556.0, 548.8, 559.2, 0.0, 548.8, 559.2, 0.0, 548.8, 0.0,
            ],
            white,
        ), // ceiling
        (
            [
                549.6, 0.0, 559.2, 0.0, 0.0, 559.2, 0.0, 548.8, 559.2, 556.0, 548.8, 559.2,
            ],
            white,
        ), // back
        (
            [
                0.0, 0.0, 559.2, 0.0, 0.0, 0.0, 0.0, 548.8, 0.0, 0.0, 548.8, 559.2,
            ],
            green,
        ), // right
        (
            [
                552.8, 0.0, 0.0, 549.6, 0.0, 559.2, 556.0, 548.8, 559.2, 556.0, 548.8, 0.0,
            ],
            red,
        ), // left
        (
            [
                343.0, 548.3, 227.0, 343.0, 548.3, 332.0, 213.0, 548.3, 332.0, 213.0, 548.3, 227.0,
            ],
            lamp,
        ),
        (
            [
                130.0, 165.0, 65.0, 82.0, 165.0, 225.0, 240.0, 165.0, 272.0, 290.0, 165.0, 114.0,
            ],
            white,
        ),
        (
            [
                290.0, 0.0, 114.0, 290.0, 165.0, 114.0, 240.0, 165.0, 272.0, 240.0, 0.0, 272.0,
            ],
            white,
        ),
        (
            [
                130.0, 0.0, 65.0, 130.0, 165.0, 65.0, 290.0, 165.0, 114.0, 290.0, 0.0, 114.0,
            ],
            white,
        ),
        (
            [
                82.0, 0.0, 225.0, 82.0, 165.0, 225.0, 130.0, 165.0, 65.0, 130.0, 0.0, 65.0,
            ],
            white,
        ),
        (
            [
                240.0, 0.0, 272.0, 240.0, 165.0, 272.0, 82.0, 165.0, 225.0, 82.0, 0.0, 225.0,
            ],
            white,
        ),
        (
            [
                423.0, 330.0, 247.0, 265.0, 330.0, 296.0, 314.0, 330.0, 456.0, 472.0, 330.0, 406.0,
            ],
            tall,
        ),
        (
            [
                423.0, 0.0, 247.0, 423.0, 330.0, 247.0, 472.0, 330.0, 406.0, 472.0, 0.0, 406.0,
            ],
            tall,
        ),
        (
            [
                472.0, 0.0, 406.0, 472.0, 330.0, 406.0, 314.0, 330.0, 456.0, 314.0, 0.0, 456.0,
            ],
            tall,
        ),
        (
            [
                314.0, 0.0, 456.0, 314.0, 330.0, 456.0, 265.0, 330.0, 296.0, 265.0, 0.0, 296.0,
            ],
            tall,
        ),
        (
            [
                265.0, 0.0, 296.0, 265.0, 330.0, 296.0, 423.0, 330.0, 247.0, 423.0, 0.0, 247.0,
            ],
            tall,
        ),
        ([0.0; 12], u32::MAX), // (no more quads)
    ];
    for (q, m) in quads.iter().filter(|(_, m)| *m != u32::MAX) {
        let v = |k: usize| mm(q[3 * k], q[3 * k + 1], q[3 * k + 2]);
        s.add_quad(v(0), v(1), v(2), v(3), *m);
    }
    s.camera = Some(Camera {
        position: mm(278.0, 273.0, -800.0),
        target: mm(278.0, 273.0, 0.0),
        up: Vec3::Y,
        // A 35 mm lens on a 25 mm film.
        vfov_deg: 39.3077,
        width: 256,
        height: 256,
    });
    s
}

/// The Cornell box with diffuse blocks (not one of the paper's scenes; for accuracy studies).
#[must_use]
pub fn cornell_box() -> Scene {
    cornell(
        "cornell",
        Material::diffuse("tall block", Vec3::new(0.725, 0.71, 0.68)),
    )
}

/// The Cornell box with a glossy tall block (Kd 0.2, Ks 0.6, Ns 30).
#[must_use]
pub fn cornell_glossy() -> Scene {
    cornell(
        "cornell-glossy",
        Material::glossy("glossy block", Vec3::splat(0.2), Vec3::splat(0.6), 30.0),
    )
}

/// The built-in scene called `name`: one of [`NAMES`], [`EXTRA_NAMES`] or [`LARGE_NAMES`].
#[must_use]
pub fn by_name(name: &str) -> Option<Scene> {
    match name {
        "scene1" => Some(scene1()),
        "scene2" => Some(scene2()),
        "scene3" => Some(scene3()),
        "scene2a" => Some(scene2a()),
        "scene3a" => Some(scene3a()),
        "cornell" => Some(cornell_box()),
        "cornell-glossy" => Some(cornell_glossy()),
        "terrain-1k" => Some(terrain_room(name, 22)),
        "terrain-10k" => Some(terrain_room(name, 71)),
        "terrain-100k" => Some(terrain_room(name, 224)),
        _ => None,
    }
}

/// Names of the paper's five built-in scenes (each also in `scenes/` as files).
pub const NAMES: [&str; 5] = ["scene1", "scene2", "scene3", "scene2a", "scene3a"];

/// Names of the built-in scenes that are not the paper's (accuracy studies).
pub const EXTRA_NAMES: [&str; 2] = ["cornell", "cornell-glossy"];

/// Names of the built-in rooms with a floor of many triangles ([`terrain_room`]: about 1k, 10k
/// and 100k triangles), for measuring how a solve grows with the triangle count.
pub const LARGE_NAMES: [&str; 3] = ["terrain-1k", "terrain-10k", "terrain-100k"];
