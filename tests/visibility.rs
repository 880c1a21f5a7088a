//! Shadow rays: the precomputed occluders of each leaf and light ([`fiat::direct::Occluders`])
//! give the same visibility as walking the octree, and both give that of testing every
//! triangle of the scene, on random segments from surface points to the lights (grazing ones
//! included), for area emitters (the Cornell box, scene 2, the glossy box) and for a
//! directional light (scene 1).

use fiat::direct::DirectLight;
use fiat::glam::{DVec3, Vec3};
use fiat::kernel::Transport;
use fiat::{scenes, Ray, Scene, SolveOptions, Solver};

/// A small deterministic generator (xorshift64), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    /// A uniform point of triangle `v`.
    fn on(&mut self, v: [Vec3; 3]) -> Vec3 {
        let (mut a, mut b) = (self.next(), self.next());
        if a + b > 1.0 {
            (a, b) = (1.0 - a, 1.0 - b);
        }
        v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b
    }
}

/// Whether no triangle but `tri` meets the segment from `p` along `dir` for `length` (hits
/// within `eps` of either end do not count): every triangle tested, no octree.
fn brute_force(tr: &Transport<'_>, tri: u32, p: Vec3, dir: Vec3, length: f32, eps: f32) -> bool {
    let ray = Ray::new(p, dir);
    !(0..tr.facets.len() as u32).filter(|&c| c != tri).any(|c| {
        tr.facets[c as usize]
            .triangle
            .intersect(&ray, eps, length - eps)
            .is_some()
    })
}

fn solver(scene: &Scene) -> Solver {
    let options = SolveOptions::default().with_max_balances(Some(0));
    Solver::new(scene, options).unwrap()
}

/// The emitting triangles.
fn emitters_of(tr: &Transport<'_>) -> Vec<u32> {
    (0..tr.facets.len() as u32)
        .filter(|&t| {
            let m = tr.facets[t as usize].material;
            tr.reflectance.surface(m).ke.max_element() > 0.0
        })
        .collect()
}

/// Counts of segments tested and of disagreements: (tested, lists vs brute force, walk vs
/// brute force).
fn check_emitters(scene: &Scene, segments: usize) -> (usize, usize, usize) {
    let solver = solver(scene);
    let tr = solver.transport();
    let direct = DirectLight::new(&tr, &[]);
    // Every leaf with triangles has its lists here (an empty leaf has nothing to shade).
    let (lists, walks) = direct.occluders().coverage();
    let empty = (0..tr.octree.leaves().len())
        .filter(|&l| tr.octree.leaf_triangles(l).is_empty())
        .count();
    assert!(lists > 0, "{}", scene.name);
    assert_eq!(
        walks,
        empty * emitters_of(&tr).len(),
        "{}: {lists} lists, {walks} walks, {empty} empty leaves",
        scene.name
    );
    let emitters = emitters_of(&tr);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let (mut tested, mut bad_lists, mut bad_walk) = (0, 0, 0);
    while tested < segments {
        let tri = (rng.next() * tr.facets.len() as f32) as u32 % tr.facets.len() as u32;
        let light = (rng.next() * emitters.len() as f32) as usize % emitters.len();
        let e = emitters[light];
        if e == tri {
            continue;
        }
        let f = &tr.facets[tri as usize];
        let p = rng.on(f.triangle.v);
        let q = rng.on(tr.facets[e as usize].triangle.v);
        let dir = (q - p).normalize();
        let length = (q - p).length();
        // As shading sees it: the emitting side faces p, p's side faces the emitter.
        let side = if dir.dot(f.normal) > 0.0 {
            f.normal
        } else {
            -f.normal
        };
        if -dir.dot(tr.facets[e as usize].normal) <= 0.0 {
            continue;
        }
        let leaf = tr.octree.locate(p, side);
        let eps = 1e-5 * tr.octree.leaf(leaf).side();
        let truth = brute_force(&tr, tri, p, dir, length, eps);
        tested += 1;
        bad_lists += usize::from(direct.visible(&tr, leaf, tri, p, dir, length, light) != truth);
        bad_walk +=
            usize::from(direct.visible_by_walk(&tr, leaf, tri, p, dir, length, light) != truth);
    }
    (tested, bad_lists, bad_walk)
}

#[test]
fn occluder_lists_and_the_walk_see_what_every_triangle_shows_for_area_emitters() {
    for scene in [
        scenes::cornell_box(),
        scenes::cornell_glossy(),
        scenes::scene2(),
    ] {
        let (tested, lists, walk) = check_emitters(&scene, 40_000);
        assert_eq!(
            (lists, walk),
            (0, 0),
            "{}: disagreements with brute force in {tested} segments",
            scene.name
        );
    }
}

#[test]
fn occluder_lists_and_the_walk_see_what_every_triangle_shows_for_a_directional_light() {
    let scene = scenes::scene1();
    let solver = solver(&scene);
    let tr = solver.transport();
    let lights: Vec<(Vec3, DVec3)> = scene
        .directional_lights
        .iter()
        .map(|l| (l.direction, l.irradiance.as_dvec3()))
        .collect();
    let direct = DirectLight::new(&tr, &lights);
    let (lists, _) = direct.occluders().coverage();
    assert!(lists > 0, "some leaves have lists");
    let towards = -lights[0].0.normalize();
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let (mut disagree, mut shadowed) = (0, 0);
    let segments = 40_000;
    for _ in 0..segments {
        let tri = (rng.next() * tr.facets.len() as f32) as u32 % tr.facets.len() as u32;
        let f = &tr.facets[tri as usize];
        let p = rng.on(f.triangle.v);
        let side = if towards.dot(f.normal) > 0.0 {
            f.normal
        } else {
            -f.normal
        };
        let leaf = tr.octree.locate(p, side);
        let eps = 1e-5 * tr.octree.leaf(leaf).side();
        let truth = brute_force(&tr, tri, p, towards, f32::INFINITY, eps);
        shadowed += usize::from(!truth);
        let lists = direct.visible(&tr, leaf, tri, p, towards, f32::INFINITY, 0);
        let walk = direct.visible_by_walk(&tr, leaf, tri, p, towards, f32::INFINITY, 0);
        disagree += usize::from(lists != truth) + usize::from(walk != truth);
    }
    assert!(
        shadowed > segments / 20,
        "the test sees shadows: {shadowed}"
    );
    assert_eq!(disagree, 0, "in {segments} segments");
}
