//! The embedding API a user meets first: the short path from a file to an image, options that
//! read and write as JSON, option enums that parse what they print, and I/O errors that keep
//! the system's error as their source.

use fiat::parallel::{DirectionOwnership, ParallelSolver};
use fiat::{
    scenes, Camera, FiatError, Gather, Normalisation, Reconstruction, Scene, ShadeOptions, Shader,
    SolveOptions, Solver, StopReason,
};
use std::error::Error as _;
use std::path::{Path, PathBuf};

fn small() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-2)
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-api-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

#[test]
fn scene_load_reads_every_format_by_its_extension() {
    let json = Scene::load(repo("scenes/scene2a.json")).unwrap();
    assert_eq!(json.name, "scene2a");
    let obj = Scene::load(repo("scenes/scene2a.obj")).unwrap();
    assert_eq!(
        obj.triangles, json.triangles,
        "the sidecar's mesh is the OBJ"
    );
    assert_eq!(obj.camera, None, "a bare OBJ has no camera");
    // A glTF twin, written here, in both containers and with an upper-case extension.
    let dir = temp_dir("load");
    for name in ["twin.glb", "twin.gltf", "TWIN.GLB"] {
        let path = dir.join(name);
        fiat::io::gltf_write::write_gltf(&json, &path).unwrap();
        let twin = Scene::load(&path).unwrap();
        assert_eq!(twin.triangles, json.triangles, "{name}");
        // glTF keeps the camera's orientation, not its target point: the same eye and view.
        let (a, b) = (twin.view(), json.view());
        assert_eq!(a.position, b.position, "{name}");
        let dir = |c: Camera| (c.target - c.position).normalize();
        assert!(dir(a).dot(dir(b)) > 1.0 - 1e-6, "{name}");
    }
    let e = Scene::load(dir.join("room.fbx")).unwrap_err();
    assert!(matches!(e, FiatError::UnknownFormat { .. }), "{e:?}");
    assert!(e.to_string().contains("room.fbx"), "{e}");
    let e = Scene::load("no-extension").unwrap_err();
    assert!(matches!(e, FiatError::UnknownFormat { .. }), "{e:?}");
}

#[test]
fn a_scene_without_a_camera_is_seen_whole_from_its_default_view() {
    let mut scene = scenes::scene2a();
    assert_eq!(scene.view(), scene.camera.unwrap());
    scene.camera = None;
    let view = scene.view();
    view.validate().unwrap();
    // Every vertex is in front of the eye and inside the vertical field of view.
    let forward = (view.target - view.position).normalize();
    for v in scene.triangles.iter().flat_map(|t| t.triangle.v) {
        let to = v - view.position;
        let depth = to.dot(forward);
        assert!(depth > 0.0);
        let off_axis = (to - depth * forward).length() / depth;
        assert!(
            off_axis <= (0.5 * view.vfov_deg).to_radians().tan() + 1e-4,
            "{v}"
        );
    }
}

#[test]
fn solver_shade_is_the_shader_s_render_and_refuses_a_bad_camera() {
    let scene = scenes::scene2a();
    let mut solver = Solver::new(&scene, small()).unwrap();
    solver.solve();
    let camera = Camera {
        width: 20,
        height: 12,
        ..scene.view()
    };
    let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
    assert_eq!(solver.shade(camera).unwrap(), solver.render(&shader));
    let options = ShadeOptions::default().with_gather(Gather::Surface);
    let shader = Shader::new(&solver.transport(), camera, options).unwrap();
    assert_eq!(
        solver.shade_with(camera, options).unwrap(),
        solver.render(&shader)
    );
    let e = solver
        .shade(Camera {
            vfov_deg: f32::NAN,
            ..camera
        })
        .unwrap_err();
    assert!(
        matches!(
            e,
            FiatError::InvalidCamera {
                field: "vfov_deg",
                ..
            }
        ),
        "{e:?}"
    );
}

#[test]
fn a_parallel_solver_is_the_solver_and_strategy_run_together() {
    let scene = scenes::scene3a();
    let mut strategy = DirectionOwnership::new(2).unwrap();
    let mut apart = fiat::parallel::solver(&scene, small(), &mut strategy).unwrap();
    let expected = fiat::parallel::solve(&mut apart, &mut strategy).unwrap();
    let mut together =
        ParallelSolver::new(&scene, small(), DirectionOwnership::new(2).unwrap()).unwrap();
    let mut seen = 0;
    let report = together
        .solve_observed(|_| {
            seen += 1;
            std::ops::ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(report, expected);
    assert_eq!(seen, report.balances);
    assert_eq!(together.budget(), apart.budget());
    // Boxed, by name, as the render example does.
    let boxed = fiat::parallel::by_name("direction-ownership", 2).unwrap();
    let mut named = ParallelSolver::new(&scene, small(), boxed).unwrap();
    assert_eq!(named.solve().unwrap(), expected);
    let (solver, strategy) = named.into_parts();
    assert_eq!(strategy.name(), "direction-ownership");
    assert_eq!(solver.report(), expected);
}

#[test]
fn options_read_and_write_as_json_and_unknown_fields_are_refused() {
    let options = small()
        .with_normalisation(Normalisation::UpperBound)
        .with_time_limit(Some(std::time::Duration::from_millis(1500)))
        .with_max_balances(Some(7));
    let text = serde_json::to_string(&options).unwrap();
    let back: SolveOptions = serde_json::from_str(&text).unwrap();
    assert_eq!(back, options);
    assert!(text.contains(r#""normalisation":"upper-bound""#), "{text}");
    // A partial file keeps the defaults for what it does not name.
    let partial: SolveOptions = serde_json::from_str(r#"{ "directions": 768 }"#).unwrap();
    assert_eq!(partial, SolveOptions::default().with_directions(768));
    let e = serde_json::from_str::<SolveOptions>(r#"{ "direction": 768 }"#).unwrap_err();
    assert!(e.to_string().contains("direction"), "{e}");
    let shade: ShadeOptions =
        serde_json::from_str(r#"{ "gather": "surface", "reconstruction": "nearest" }"#).unwrap();
    assert_eq!(
        shade,
        ShadeOptions::default()
            .with_gather(Gather::Surface)
            .with_reconstruction(Reconstruction::Nearest)
    );
    let camera = scenes::scene1().camera.unwrap();
    let back: Camera = serde_json::from_str(&serde_json::to_string(&camera).unwrap()).unwrap();
    assert_eq!(back, camera);
    // A report, its budget inside, reads back to itself.
    let mut solver = Solver::new(&scenes::scene2a(), small()).unwrap();
    let report = solver.solve();
    let text = serde_json::to_string(&report).unwrap();
    assert_eq!(
        serde_json::from_str::<fiat::SolveReport>(&text).unwrap(),
        report
    );
    assert!(text.contains(r#""stop":"Converged""#), "{text}");
}

#[test]
fn every_option_enum_parses_what_it_prints_and_serialises_as_it_prints() {
    fn check<T>(all: &[T])
    where
        T: std::fmt::Display
            + std::str::FromStr<Err = FiatError>
            + PartialEq
            + std::fmt::Debug
            + serde::Serialize,
    {
        for v in all {
            let name = v.to_string();
            assert_eq!(&name.parse::<T>().unwrap(), v);
            assert_eq!(serde_json::to_string(v).unwrap(), format!("\"{name}\""));
        }
        let e = "no-such-mode".parse::<T>().unwrap_err();
        assert!(matches!(e, FiatError::InvalidOption { .. }), "{e:?}");
    }
    check(&[
        Normalisation::Exact,
        Normalisation::Conserving,
        Normalisation::UpperBound,
    ]);
    check(&[Reconstruction::Bilinear, Reconstruction::Nearest]);
    check(&[
        Gather::Cached,
        Gather::Final,
        Gather::Surface,
        Gather::Beams,
    ]);
    // The paper's mode was called `sexels` before it was `beams`: both are read.
    assert_eq!("sexels".parse::<Gather>().unwrap(), Gather::Beams);
    assert_eq!(
        serde_json::from_str::<Gather>("\"sexels\"").unwrap(),
        Gather::Beams
    );
    assert_eq!(StopReason::BalanceLimit.to_string(), "balance limit");
}

#[test]
fn a_file_that_cannot_be_read_keeps_the_system_s_error_as_its_source() {
    let missing = temp_dir("io").join("absent.json");
    let e = Scene::load(&missing).unwrap_err();
    let FiatError::Io { source, .. } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(
        source.as_ref().map(|s| s.kind()),
        Some(std::io::ErrorKind::NotFound)
    );
    assert!(e.to_string().contains("absent.json"), "{e}");
    // Through the facade's error too.
    let facade = fiat::Error::from(e);
    let io = facade
        .source()
        .and_then(|s| s.downcast_ref::<fiat::error::IoSource>());
    assert_eq!(
        io.map(|s| s.get().kind()),
        Some(std::io::ErrorKind::NotFound),
        "{facade:?}"
    );
    // A saved solve read from nowhere: the checkpoint's error keeps it as well.
    let scene = scenes::scene2a();
    let e = Solver::resume(&scene, missing.with_extension("fiat")).unwrap_err();
    let mut chain = e.source();
    let mut found = false;
    while let Some(s) = chain {
        found |= s
            .downcast_ref::<fiat::error::IoSource>()
            .is_some_and(|s| s.kind() == std::io::ErrorKind::NotFound);
        chain = s.source();
    }
    assert!(found, "{e:?}");
}
