//! Light stays on its side of a wall: a closed room divided by a wall and lit in one half
//! leaves the other half dark, in the solved light and in the picture, whether the wall lies on
//! the octree's planes or inside its cells (docs/accuracy.md, "Light through a dividing
//! wall"); a closed room keeps its light in, however its beams are traced, and the sun's out
//! ("The sun through a skylight").

use fiat::glam::Vec3;
use fiat::{Camera, Material, Scene, SolveOptions, Solver};

/// The floor, back, front, left and right walls of the unit box (normals inwards): the
/// left and right walls of materials `sides`, the others of `grey`.
fn unit_room_sides(s: &mut Scene, grey: u32, sides: [u32; 2]) {
    let p = Vec3::new;
    s.add_quad(
        p(0., 0., 0.),
        p(0., 0., 1.),
        p(1., 0., 1.),
        p(1., 0., 0.),
        grey,
    );
    s.add_quad(
        p(0., 0., 0.),
        p(1., 0., 0.),
        p(1., 1., 0.),
        p(0., 1., 0.),
        grey,
    );
    s.add_quad(
        p(0., 0., 1.),
        p(0., 1., 1.),
        p(1., 1., 1.),
        p(1., 0., 1.),
        grey,
    );
    s.add_quad(
        p(0., 0., 0.),
        p(0., 1., 0.),
        p(0., 1., 1.),
        p(0., 0., 1.),
        sides[0],
    );
    s.add_quad(
        p(1., 0., 0.),
        p(1., 0., 1.),
        p(1., 1., 1.),
        p(1., 1., 0.),
        sides[1],
    );
}

/// The closed unit box of grey walls (albedo 0.7, normals inwards), lit by a 0.2 x 0.4 m
/// emitter under the ceiling in the half x < 0.3, and, with `wall`, divided by a wall at
/// x = `wall` facing the light (both its sides reflect).
fn divided(wall: Option<f32>) -> Scene {
    let mut s = Scene::new("divided");
    let grey = s.add_material(Material::diffuse("grey", Vec3::splat(0.7)));
    let lamp = s.add_material(Material::diffuse("lamp", Vec3::ZERO).with_emission(Vec3::ONE));
    let p = Vec3::new;
    unit_room_sides(&mut s, grey, [grey; 2]);
    s.add_quad(
        p(0., 1., 0.),
        p(1., 1., 0.),
        p(1., 1., 1.),
        p(0., 1., 1.),
        grey,
    );
    let h = 0.95;
    s.add_quad(
        p(0.1, h, 0.3),
        p(0.3, h, 0.3),
        p(0.3, h, 0.7),
        p(0.1, h, 0.7),
        lamp,
    );
    if let Some(x) = wall {
        s.add_quad(p(x, 0., 0.), p(x, 0., 1.), p(x, 1., 1.), p(x, 1., 0.), grey);
    }
    s
}

/// The light of the far side of x: the power absorbed in the leaves that lie wholly beyond
/// it, and the mean red of a picture taken from just beyond it towards the far wall.
fn far_side(solver: &Solver, x: f32) -> (f64, f64) {
    let absorbed = solver
        .cells()
        .iter()
        .enumerate()
        .filter(|&(leaf, _)| solver.octree().leaf(leaf).bounds.min.x >= x - 1e-6)
        .map(|(_, c)| c.absorbed.x)
        .sum();
    let camera = Camera {
        position: Vec3::new(x + 0.02, 0.5, 0.5),
        target: Vec3::new(1.0, 0.5, 0.5),
        up: Vec3::Y,
        vfov_deg: 90.0,
        width: 24,
        height: 24,
    };
    let picture = solver.shade(camera).expect("the camera is valid");
    let red = picture.pixels().iter().map(|p| f64::from(p.x)).sum::<f64>();
    (absorbed, red / picture.pixels().len() as f64)
}

/// The far side's light with the wall at `x` over the open box's, absorbed and pictured.
fn left_through(x: f32) -> (f64, f64) {
    let options = SolveOptions::default();
    let mut open = Solver::new(&divided(None), options).expect("a valid scene");
    open.solve();
    let mut walled = Solver::new(&divided(Some(x)), options).expect("a valid scene");
    walled.solve();
    let ((a, p), (a0, p0)) = (far_side(&walled, x), far_side(&open, x));
    assert!(
        a0 > 0.05 && p0 > 0.01,
        "the open box lights its far side: {a0} {p0}"
    );
    (a / a0, p / p0)
}

/// The root cube's middle plane along x: the side two leaves share there, to the bit.
fn middle_plane() -> f32 {
    let probe = Solver::new(&divided(None), SolveOptions::default()).expect("a valid scene");
    let tree = probe.octree();
    tree.leaf(tree.locate(tree.root().center(), Vec3::X))
        .bounds
        .min
        .x
}

/// A wall on the cells' common side: listed by the leaves of one side only, it must stop
/// light where a ray leaves those leaves and where it enters them, and shading's rays too.
/// Before the side tolerance, half the far side's light came through (absorbed 51%).
#[test]
fn a_wall_on_the_cells_planes_keeps_the_far_room_dark() {
    let (absorbed, pictured) = left_through(middle_plane());
    assert!(
        absorbed < 1e-3 && pictured < 1e-3,
        "light through the wall: absorbed {absorbed:.2e}, pictured {pictured:.2e} of the open box's"
    );
}

/// A wall 1.3 cm inside its cells, where no sexel of the cells' faces has its centre in the
/// sliver between the wall and the face's edge: the sliver's light must not be launched
/// again from beyond the wall (before: 7.9% of the far side's light came through), nor the
/// light of a floor's patch that the wall divides sent from beyond it (then 2.5%), nor the
/// intra-cell light of the floor's part in the cell (then 0.8%), nor shading read that
/// light over the whole part (then the picture 0.44%), nor the beams' surface light be
/// spread over the texels of both sides of the wall (then 0.25%), nor the sliver's light
/// that leads nowhere be kept in its sexel beyond the wall (then absorbed 0.03%, pictured
/// 0.06%; now both below 1e-4, docs/accuracy.md).
#[test]
fn a_wall_inside_cells_keeps_the_far_room_dark() {
    let (absorbed, pictured) = left_through(middle_plane() + 0.013);
    assert!(
        absorbed < 1e-4 && pictured < 2e-4,
        "light through the wall: absorbed {absorbed:.2e}, pictured {pictured:.2e} of the open box's"
    );
}

/// Scene 2's room is closed, its walls 1 cm inside the root's cells: no light may leave it,
/// however many sub-rays a beam is traced as. Sub-rays spread across a sexel that a wall
/// cuts started beyond the wall, and with 4 x 4 of them 11% of the light escaped the room
/// (1% with 2 x 2).
#[test]
fn no_sub_ray_starts_outside_a_closed_room() {
    let scene = fiat::scenes::by_name("scene2").expect("a built-in scene");
    for k in [2, 4] {
        let options = SolveOptions::default()
            .with_directions(48)
            .with_beam_rays(k);
        let mut solver = Solver::new(&scene, options).expect("a valid scene");
        solver.solve();
        let b = solver.budget();
        assert!(
            b.escaped.max_element() < 1e-9 * b.emitted.max_element(),
            "{k} x {k} sub-rays: {:.3e} of the emitted power escaped the closed room",
            b.escaped.max_element() / b.emitted.max_element()
        );
    }
}

/// The unit room of grey walls (red left, blue right), closed, or with a square skylight
/// x, z in [0.3, 0.7] in its ceiling, lit from outside by the sun.
fn sunlit(skylight: bool) -> Scene {
    let mut s = Scene::new("sunlit");
    let grey = s.add_material(Material::diffuse("grey", Vec3::splat(0.7)));
    let red = s.add_material(Material::diffuse("red", Vec3::new(0.7, 0.1, 0.1)));
    let blue = s.add_material(Material::diffuse("blue", Vec3::new(0.1, 0.1, 0.7)));
    let p = Vec3::new;
    unit_room_sides(&mut s, grey, [red, blue]);
    let ceiling = |s: &mut Scene, (x0, x1): (f32, f32), (z0, z1): (f32, f32)| {
        s.add_quad(
            p(x0, 1., z0),
            p(x1, 1., z0),
            p(x1, 1., z1),
            p(x0, 1., z1),
            grey,
        );
    };
    ceiling(&mut s, (0., 1.), (0., 0.3));
    ceiling(&mut s, (0., 1.), (0.7, 1.));
    ceiling(&mut s, (0., 0.3), (0.3, 0.7));
    ceiling(&mut s, (0.7, 1.), (0.3, 0.7));
    if !skylight {
        ceiling(&mut s, (0.3, 0.7), (0.3, 0.7));
    }
    s.directional_lights.push(fiat::DirectionalLight {
        direction: Vec3::new(0.3, -1.0, 0.2),
        irradiance: Vec3::ONE,
    });
    s
}

/// The mean red of a picture of the sunlit room's far wall and floor, from inside.
fn inside_picture(scene: &Scene) -> f64 {
    let mut solver = Solver::new(scene, SolveOptions::default()).expect("a valid scene");
    solver.solve();
    let camera = Camera {
        position: Vec3::new(0.5, 0.5, 0.98),
        target: Vec3::new(0.5, 0.3, 0.0),
        up: Vec3::Y,
        vfov_deg: 75.0,
        width: 24,
        height: 24,
    };
    let picture = solver.shade(camera).expect("the camera is valid");
    picture.pixels().iter().map(|p| f64::from(p.x)).sum::<f64>() / picture.pixels().len() as f64
}

/// The sun outside a closed room leaves it dark. Its light, reflected off the ceiling's top
/// into the 1 cm sliver between the ceiling and the root cube's side, finds no sexel on its
/// side of the ceiling and no leaf beyond; it was kept in the sexel below, inside the room,
/// which read 33% as bright as with the skylight open.
#[test]
fn the_sun_outside_a_closed_room_leaves_it_dark() {
    let open = inside_picture(&sunlit(true));
    let closed = inside_picture(&sunlit(false));
    assert!(open > 1e-3, "the skylight lights the room: {open}");
    assert!(
        closed < 1e-3 * open,
        "light inside the closed room: {:.2e} of the open room's",
        closed / open
    );
}
