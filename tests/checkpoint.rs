//! Saved solves: a solve saved part-way and resumed ends bit for bit where the uninterrupted
//! solve ends (serial and direction ownership at several thread counts); a saved solution
//! shades the image of the live solver; and every damaged, foreign or mismatched file is
//! refused with an error that names what is wrong, never a panic.

use fiat::parallel::{self, DirectionOwnership, Strategy};
use fiat::{
    scenes, Camera, CheckpointError, FiatError, Scene, ShadeOptions, Shader, SolveOptions, Solver,
};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn options() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3)
}

/// A fresh folder of this test process.
fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-checkpoint-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Bits of every f32 of a beam array.
fn bits(beams: &[fiat::glam::Vec3]) -> Vec<u32> {
    beams
        .iter()
        .flat_map(|v| v.to_array().map(f32::to_bits))
        .collect()
}

/// Asserts that two solvers hold the same state bit for bit.
fn assert_same_state(a: &Solver, b: &Solver, what: &str) {
    assert_eq!(a.balances(), b.balances(), "{what}: balances");
    assert_eq!(a.budget(), b.budget(), "{what}: budget");
    assert_eq!(a.cells(), b.cells(), "{what}: cell budgets");
    assert_eq!(a.intra_light(), b.intra_light(), "{what}: intra-cell light");
    assert!(
        bits(a.field().pending()) == bits(b.field().pending()),
        "{what}: pending beams differ"
    );
    assert!(
        bits(a.field().gathered()) == bits(b.field().gathered()),
        "{what}: gathered beams differ"
    );
}

fn small_camera(scene: &Scene) -> Camera {
    Camera {
        width: 24,
        height: 24,
        ..scene.camera.unwrap()
    }
}

/// Bits of every pixel of the image `solver` shades.
fn image_bits(solver: &Solver, camera: Camera) -> Vec<u32> {
    let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
    solver
        .render(&shader)
        .pixels()
        .iter()
        .flat_map(|p| p.to_array().map(f32::to_bits))
        .collect()
}

/// Solves with `make()`'s strategy straight through, and again stopped after `at` balances,
/// saved, dropped, resumed from the file (with a new strategy) and solved on: the two must end
/// bit for bit the same, image included.
fn resume_matches(scene: &Scene, at: usize, make: impl Fn() -> Box<dyn Strategy>, tag: &str) {
    let mut strategy = make();
    let mut straight = parallel::solver(scene, options(), strategy.as_mut()).unwrap();
    let straight_report = parallel::solve(&mut straight, strategy.as_mut()).unwrap();
    assert!(
        straight_report.balances > at,
        "{tag}: the solve must outlast the stop"
    );

    let dir = temp_dir(tag);
    let path = dir.join("state.fiat");
    {
        let mut strategy = make();
        let stopped = options().with_max_balances(Some(at));
        let mut part = parallel::solver(scene, stopped, strategy.as_mut()).unwrap();
        let r = parallel::solve(&mut part, strategy.as_mut()).unwrap();
        assert_eq!(r.balances, at, "{tag}");
        part.checkpoint(&path).unwrap();
    }
    let mut strategy = make();
    let mut resumed = Solver::resume_with(scene, options(), &path).unwrap();
    assert_eq!(
        resumed.balances(),
        at,
        "{tag}: resumed at the saved balance"
    );
    let report = parallel::solve(&mut resumed, strategy.as_mut()).unwrap();
    assert_eq!(report.stop, straight_report.stop, "{tag}");
    assert_same_state(&straight, &resumed, tag);
    let camera = small_camera(scene);
    assert!(
        image_bits(&straight, camera) == image_bits(&resumed, camera),
        "{tag}: images differ"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_resumed_serial_solve_ends_bit_identical() {
    for (scene, at) in [(scenes::scene2a(), 7), (scenes::cornell_glossy(), 23)] {
        resume_matches(
            &scene,
            at,
            || Box::new(parallel::Serial::new()),
            &format!("serial-{}", scene.name),
        );
    }
}

#[test]
fn a_resumed_direction_ownership_solve_ends_bit_identical_at_any_thread_count() {
    let scene = scenes::scene3a();
    for threads in [1, 2, 3] {
        resume_matches(
            &scene,
            11,
            || Box::new(DirectionOwnership::deterministic(threads).unwrap()),
            &format!("do-{threads}"),
        );
    }
}

#[test]
fn a_solve_saved_twice_and_resumed_twice_still_ends_bit_identical() {
    let scene = scenes::scene2a();
    let mut straight = Solver::new(&scene, options()).unwrap();
    straight.solve();
    let dir = temp_dir("twice");
    let path = dir.join("state.fiat");
    let mut s = Solver::new(&scene, options().with_max_balances(Some(3))).unwrap();
    s.solve();
    s.checkpoint(&path).unwrap();
    for stop in [9, usize::MAX] {
        let o = options().with_max_balances((stop != usize::MAX).then_some(stop));
        let mut s = Solver::resume_with(&scene, o, &path).unwrap();
        s.solve();
        s.checkpoint(&path).unwrap();
    }
    let done = Solver::resume(&scene, &path).unwrap();
    assert_same_state(&straight, &done, "saved at 3 and 9");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_loaded_solution_shades_the_image_of_the_live_solver() {
    for scene in [scenes::scene2a(), scenes::cornell_glossy()] {
        let mut live = Solver::new(&scene, options()).unwrap();
        live.solve();
        let dir = temp_dir(&format!("solution-{}", scene.name));
        let path = dir.join("solution.fiat");
        let bytes = live.save_solution(&path).unwrap();
        assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
        let loaded = Solver::resume(&scene, &path).unwrap();
        assert_same_state(&live, &loaded, &scene.name);
        let (a, b) = (live.first_flight().unwrap(), loaded.first_flight().unwrap());
        assert_same_state(a, b, "first flight");
        // Another view than the scene's, too: the solution is view independent.
        let camera = small_camera(&scene);
        let side = Camera {
            position: camera.position + fiat::glam::Vec3::new(0.05, -0.03, 0.0),
            vfov_deg: camera.vfov_deg * 0.8,
            ..camera
        };
        for c in [camera, side] {
            assert!(
                image_bits(&live, c) == image_bits(&loaded, c),
                "{}",
                scene.name
            );
        }
        // A loaded solution needs no balancing: it reports where the solve stopped.
        assert_eq!(loaded.report(), live.report());
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// A small solve's checkpoint, with its first flight (every section present), as bytes.
fn saved_bytes() -> &'static (Scene, Vec<u8>) {
    static SAVED: OnceLock<(Scene, Vec<u8>)> = OnceLock::new();
    SAVED.get_or_init(|| {
        let scene = scenes::scene2a();
        let o = SolveOptions::default()
            .with_directions(12)
            .with_sexels(1)
            .with_max_depth(1)
            .with_threshold(1e-2);
        let mut s = Solver::new(&scene, o).unwrap();
        s.solve();
        let dir = temp_dir("bytes");
        let path = dir.join("small.fiat");
        s.save_solution(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        (scene, bytes)
    })
}

/// Loads `bytes` written to a file of its own, for `scene`.
fn load_bytes(scene: &Scene, bytes: &[u8], tag: &str) -> Result<Solver, FiatError> {
    let dir = temp_dir(tag);
    let path = dir.join("input.fiat");
    std::fs::write(&path, bytes).unwrap();
    let r = Solver::resume(scene, &path);
    std::fs::remove_dir_all(&dir).ok();
    r
}

fn checkpoint_error(r: Result<Solver, FiatError>) -> CheckpointError {
    match r {
        Err(FiatError::Checkpoint(e)) => *e,
        Err(e) => panic!("expected a checkpoint error, got {e}"),
        Ok(_) => panic!("a bad file was accepted"),
    }
}

#[test]
fn the_small_save_loads_whole() {
    let (scene, bytes) = saved_bytes();
    let loaded = load_bytes(scene, bytes, "whole").unwrap();
    assert!(loaded.balances() > 0);
}

#[test]
fn an_empty_file_and_a_foreign_file_are_refused() {
    let (scene, _) = saved_bytes();
    let e = checkpoint_error(load_bytes(scene, b"", "empty"));
    assert!(matches!(e, CheckpointError::Empty { .. }), "{e}");
    assert!(e.to_string().contains("empty"), "{e}");
    let png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR";
    let e = checkpoint_error(load_bytes(scene, png, "png"));
    assert!(e.to_string().contains("not a saved FIAT solve"), "{e}");
    let e = checkpoint_error(load_bytes(scene, b"FIAT", "short"));
    assert!(matches!(e, CheckpointError::Truncated { .. }), "{e}");
    let dir = temp_dir("absent");
    let r = Solver::resume(scene, dir.join("nothing-here.fiat"));
    let e = checkpoint_error(r);
    assert!(
        matches!(
            &e,
            CheckpointError::Io {
                kind: std::io::ErrorKind::NotFound,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("nothing-here.fiat"), "{e}");
}

#[test]
fn another_format_version_is_refused() {
    let (scene, bytes) = saved_bytes();
    let mut other = bytes.clone();
    other[8..12].copy_from_slice(&2u32.to_le_bytes());
    let e = checkpoint_error(load_bytes(scene, &other, "version"));
    assert_eq!(
        e,
        CheckpointError::Version {
            path: e_path(&e),
            found: 2,
            supported: fiat::checkpoint::FORMAT_VERSION
        }
    );
}

fn e_path(e: &CheckpointError) -> String {
    e.to_string().split(": ").next().unwrap().to_owned()
}

#[test]
fn another_scene_or_other_options_are_refused() {
    let (_, bytes) = saved_bytes();
    let e = checkpoint_error(load_bytes(&scenes::scene3a(), bytes, "scene"));
    assert!(matches!(e, CheckpointError::OtherScene { .. }), "{e}");
    // The same scene with one material changed is another scene.
    let mut changed = scenes::scene2a();
    changed.materials[0].kd *= 0.99;
    let e = checkpoint_error(load_bytes(&changed, bytes, "material"));
    assert!(matches!(e, CheckpointError::OtherScene { .. }), "{e}");

    let (scene, _) = saved_bytes();
    let dir = temp_dir("options");
    let path = dir.join("s.fiat");
    std::fs::write(&path, bytes).unwrap();
    let saved = fiat::checkpoint::saved_options(&path).unwrap();
    assert_eq!((saved.directions, saved.sexels), (12, 1));
    let asked = saved.with_sexels(2);
    let e = checkpoint_error(Solver::resume_with(scene, asked, &path));
    assert!(
        matches!(
            &e,
            CheckpointError::OtherOptions {
                field: "sexels",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("`sexels` = 1"), "{e}");
    let asked = saved.with_normalisation(fiat::Normalisation::UpperBound);
    let e = checkpoint_error(Solver::resume_with(scene, asked, &path));
    assert!(e.to_string().contains("normalisation"), "{e}");
    // What only says when to stop may change.
    let asked = saved.with_threshold(1e-4).with_max_balances(Some(1));
    assert!(Solver::resume_with(scene, asked, &path).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn trailing_bytes_are_refused() {
    let (scene, bytes) = saved_bytes();
    let mut longer = bytes.clone();
    longer.extend_from_slice(b"more");
    let e = checkpoint_error(load_bytes(scene, &longer, "trailing"));
    assert!(
        matches!(e, CheckpointError::Trailing { bytes: 4, .. }),
        "{e}"
    );
}

#[test]
fn a_crash_during_a_write_leaves_the_last_save_whole() {
    // A crash while writing leaves the temporary file the write was filling (here: half of a
    // newer save) beside the destination, which the rename never replaced.
    let scene = scenes::scene2a();
    let mut s = Solver::new(&scene, options().with_max_balances(Some(4))).unwrap();
    s.solve();
    let dir = temp_dir("crash");
    let path = dir.join("state.fiat");
    s.checkpoint(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let newer = {
        let mut more = Solver::resume(&scene, &path).unwrap();
        more.step();
        more.checkpoint(dir.join("newer.fiat")).unwrap();
        std::fs::read(dir.join("newer.fiat")).unwrap()
    };
    std::fs::remove_file(dir.join("newer.fiat")).unwrap();
    std::fs::write(
        dir.join(".fiat-save-crashed.tmp"),
        &newer[..newer.len() / 2],
    )
    .unwrap();
    let loaded = Solver::resume(&scene, &path).unwrap();
    assert_eq!(loaded.balances(), 4);
    assert_eq!(std::fs::read(&path).unwrap(), good);
    // The next save goes through and replaces the file whole.
    let mut more = loaded;
    more.step();
    more.checkpoint(&path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), newer);
    // The temporary files of successful saves do not stay.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".fiat-save-") && n != ".fiat-save-crashed.tmp")
        .collect();
    assert!(left.is_empty(), "{left:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_save_into_a_missing_folder_is_an_error_naming_it() {
    let (scene, _) = saved_bytes();
    let s = Solver::new(
        scene,
        SolveOptions::default()
            .with_directions(12)
            .with_sexels(1)
            .with_max_depth(1),
    )
    .unwrap();
    let path = Path::new("/nonexistent-fiat-folder/state.fiat");
    let e = s.checkpoint(path).unwrap_err();
    assert!(
        e.to_string()
            .contains("/nonexistent-fiat-folder/state.fiat"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Any byte changed anywhere in the file is caught by a check, never loaded and never a
    /// panic.
    #[test]
    fn a_changed_byte_anywhere_is_refused(at in 0.0f64..1.0, flip in 1u8..=255) {
        let (scene, bytes) = saved_bytes();
        let mut damaged = bytes.clone();
        let i = ((at * bytes.len() as f64) as usize).min(bytes.len() - 1);
        damaged[i] ^= flip;
        let r = load_bytes(scene, &damaged, "flip");
        prop_assert!(r.is_err(), "byte {} of {} changed and the file was accepted", i, bytes.len());
        let message = r.err().unwrap().to_string();
        prop_assert!(message.contains("input.fiat"), "{}", message);
    }

    /// A file cut short anywhere is refused.
    #[test]
    fn a_truncated_file_is_refused(at in 0.0f64..1.0) {
        let (scene, bytes) = saved_bytes();
        let keep = (at * bytes.len() as f64) as usize;
        let r = load_bytes(scene, &bytes[..keep], "cut");
        prop_assert!(r.is_err(), "cut to {} of {} bytes and accepted", keep, bytes.len());
    }
}

#[test]
fn a_snapshot_written_later_is_the_checkpoint_of_when_it_was_taken() {
    let scene = scenes::scene2a();
    let mut s = Solver::new(&scene, options().with_max_balances(Some(5))).unwrap();
    s.solve();
    let dir = temp_dir("snapshot");
    let snapshot = s.snapshot().unwrap();
    assert_eq!(snapshot.balances(), 5);
    s.checkpoint(dir.join("now.fiat")).unwrap();
    // The solver goes on; the snapshot keeps the state it was taken at.
    let mut s = Solver::resume_with(&scene, options(), dir.join("now.fiat")).unwrap();
    s.step();
    assert_eq!(s.balances(), 6);
    let written = std::thread::spawn(move || {
        let path = std::env::temp_dir().join(format!(
            "fiat-checkpoint-snapshot-{}/later.fiat",
            std::process::id()
        ));
        (snapshot.write(&path).unwrap(), snapshot.bytes(), path)
    })
    .join()
    .unwrap();
    assert_eq!(written.0, written.1, "bytes() is the size written");
    assert!(
        std::fs::read(&written.2).unwrap() == std::fs::read(dir.join("now.fiat")).unwrap(),
        "the snapshot writes what the checkpoint wrote"
    );
    std::fs::remove_dir_all(&dir).ok();
}
