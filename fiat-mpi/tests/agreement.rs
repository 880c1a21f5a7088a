//! The distributed solve against `DirectionOwnership` (issue 19: "same answer"): for 1 to 4
//! ranks (threads of this process, the same code MPI runs), the budget, every beam and the
//! image are bit-identical to `DirectionOwnership` at the same chunk count; each rank held
//! its share of the field alone.

use fiat_core::glam::Vec3;
use fiat_core::{Camera, Scene, SolveOptions, Solver};
use fiat_mpi::{solve_ranks, Comm, LocalRanks, RankOptions};
use fiat_parallel::{DirectionOwnership, ParallelSolver};

/// Settings small enough for a test: 48 directions, depth 2, threshold 1e-2.
fn small() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_threshold(1e-2)
}

/// `DirectionOwnership` on one thread at `chunks` chunks, solved.
fn reference(scene: &Scene, options: SolveOptions, chunks: usize) -> Solver {
    let mut strategy = DirectionOwnership::new(1).unwrap();
    strategy.chunks = chunks;
    let mut solver = ParallelSolver::new(scene, options, strategy).unwrap();
    solver.solve().unwrap();
    solver.into_parts().0
}

/// Whether two beam arrays hold the same bits.
fn same_bits(a: &[Vec3], b: &[Vec3]) -> bool {
    let a: &[u32] = bytemuck::cast_slice(a);
    let b: &[u32] = bytemuck::cast_slice(b);
    a == b
}

fn budget_bits(s: &Solver) -> Vec<u64> {
    let b = s.budget();
    [
        b.emitted,
        b.absorbed,
        b.escaped,
        b.unprocessed,
        b.normalisation_loss,
        b.truncation_loss,
        b.rounding,
        b.incident,
    ]
    .iter()
    .flat_map(|v| v.to_array())
    .map(f64::to_bits)
    .collect()
}

/// Solves `scene` on 1..=`max_ranks` ranks and checks everything against the reference.
fn agrees(name: &str, scene: &Scene, options: SolveOptions, chunks: usize, max_ranks: usize) {
    let want = reference(scene, options, chunks);
    let camera = Camera {
        width: 12,
        height: 12,
        ..scene.view()
    };
    let want_image = want.shade(camera).unwrap();
    for ranks in 1..=max_ranks {
        let out = LocalRanks::new(ranks).run(|c| {
            let o = solve_ranks(c, scene, options, RankOptions { chunks }, None).unwrap();
            let (report, stats) = (o.report, o.stats);
            (report, stats, o.into_whole(c).unwrap().0)
        });
        let what = format!("{name} on {ranks} ranks");
        for (report, stats, _) in &out {
            assert_eq!(report.balances, want.balances(), "{what}: balances");
            assert_eq!(report.stop, want.report().stop, "{what}: stop");
            assert_eq!(stats.ranks, ranks);
        }
        // Every rank held its share of the field, and the shares make the whole.
        let held: u64 = out.iter().map(|o| o.1.field_bytes).sum();
        assert_eq!(held, out[0].1.whole_field_bytes, "{what}: shares");
        assert!(out[1..].iter().all(|o| o.2.is_none()));
        let got = out[0].2.as_ref().expect("rank 0 assembles the field");
        assert_eq!(budget_bits(got), budget_bits(&want), "{what}: budget");
        assert!(
            got.budget().relative_imbalance() < 1e-9,
            "{what}: imbalance"
        );
        assert!(
            same_bits(got.field().pending(), want.field().pending()),
            "{what}: pending beams"
        );
        assert!(
            same_bits(got.field().gathered(), want.field().gathered()),
            "{what}: gathered beams"
        );
        let image = got.shade(camera).unwrap();
        assert!(
            same_bits(image.pixels(), want_image.pixels()),
            "{what}: image"
        );
    }
}

#[test]
fn scene2a_on_one_to_four_ranks_is_direction_ownership_to_the_bit() {
    let options = small();
    agrees("scene2a", &fiat_core::scenes::scene2a(), options, 32, 4);
}

#[test]
fn a_directional_light_and_glossy_bins_on_three_ranks_agree_to_the_bit() {
    // Scene 1: a directional light (its beams booked by ranks that do not hold them) and a
    // glossy ashtray (arrivals binned per direction).
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(3)
        .with_threshold(2e-2);
    agrees("scene1", &fiat_core::scenes::scene1(), options, 5, 3);
}

#[test]
fn emission_along_the_directions_agrees_too() {
    // Area light distributed by DistribLight into the directions (no shot rays): the setup's
    // own exchange.
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_emission_rays(0)
        .with_threshold(1e-2);
    agrees(
        "cornell-glossy",
        &fiat_core::scenes::cornell_glossy(),
        options,
        8,
        2,
    );
}

#[test]
fn more_ranks_than_chunks_fails_on_every_rank_with_one_message() {
    let scene = fiat_core::scenes::scene2a();
    let options = SolveOptions::default()
        .with_directions(12)
        .with_max_depth(1);
    let out = LocalRanks::new(3)
        .run(|c| solve_ranks(c, &scene, options, RankOptions { chunks: 2 }, None).map(|_| ()));
    let errors: Vec<_> = out.iter().map(|o| o.as_ref().unwrap_err()).collect();
    assert!(errors.windows(2).all(|w| w[0] == w[1]), "{errors:?}");
    assert!(
        errors[0].message.contains("would own no directions"),
        "{}",
        errors[0]
    );
}

#[test]
fn a_slice_over_the_memory_limit_is_refused_on_every_rank() {
    let scene = fiat_core::scenes::scene2a();
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_memory_limit_bytes(1 << 16);
    let out = LocalRanks::new(2)
        .run(|c| solve_ranks(c, &scene, options, RankOptions::default(), None).map(|_| ()));
    for o in &out {
        let e = o.as_ref().unwrap_err();
        assert!(
            e.message.contains("memory") || e.message.contains("limit"),
            "{e}"
        );
    }
}

#[test]
fn a_stop_requested_by_one_rank_stops_all_with_the_budget_balanced() {
    let scene = fiat_core::scenes::scene2a();
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_threshold(1e-4);
    let out = LocalRanks::new(3).run(|c| {
        let rank = c.rank();
        let asked = std::sync::atomic::AtomicUsize::new(0);
        // Rank 2 asks to stop at its fifth check.
        let stop =
            move || rank == 2 && asked.fetch_add(1, std::sync::atomic::Ordering::Relaxed) >= 4;
        let o = solve_ranks(c, &scene, options, RankOptions::default(), Some(&stop)).unwrap();
        (o.report, o.into_whole(c).unwrap().0)
    });
    for (report, _) in &out {
        assert_eq!(report.stop, fiat_core::StopReason::Cancelled);
        assert_eq!(report.balances, 5);
    }
    let whole = out[0].1.as_ref().unwrap();
    assert!(whole.budget().relative_imbalance() < 1e-9);
}

/// How many of a scene's cells shading reads beam by beam.
#[derive(Clone, Copy)]
enum Held {
    None,
    Some,
    All,
}

/// Shades `scene` solved on 1..=`max_ranks` ranks from the light rank 0 assembles without the
/// whole field ([`fiat_mpi::RankOutcome::shading_light`]) and checks it against the image of
/// `DirectionOwnership`'s whole field: the surface light is every rank's part added (in
/// another order than one replay adds it) and the first flight is balanced by direction
/// chunks (the reference's serially), so the pixels agree to rounding, not to the bit.
/// Returns the largest relative difference of a pixel's channel seen. `glossy`: which cells
/// hold a glossy triangle (those rank 0 receives the beams of, with every cell's under the
/// beams gather).
fn shades_alike(
    name: &str,
    scene: &Scene,
    options: SolveOptions,
    shade: fiat_core::ShadeOptions,
    glossy: Held,
    chunks: usize,
    max_ranks: usize,
) -> f64 {
    let want = reference(scene, options, chunks);
    let camera = Camera {
        width: 16,
        height: 16,
        ..scene.view()
    };
    let want_image = want.shade_with(camera, shade).unwrap();
    let brightest = want_image
        .pixels()
        .iter()
        .map(|p| p.max_element())
        .fold(0.0f32, f32::max);
    assert!(brightest > 0.0, "{name}: a black reference");
    let mut worst = 0.0f64;
    for ranks in 1..=max_ranks {
        let what = format!("{name} on {ranks} ranks");
        let out = LocalRanks::new(ranks).run(|c| {
            let o = solve_ranks(c, scene, options, RankOptions { chunks }, None).unwrap();
            let light = o.shading_light(c, shade.gather).unwrap();
            let image = light.view(&o).map(|view| {
                let shader = fiat_core::Shader::new(&o.slice.transport(), camera, shade).unwrap();
                let mut lub = shader.new_lub();
                shader.shade_all(&view, &mut lub);
                lub
            });
            let cells = o.slice.field().layout().cells();
            (image, light.stats, o.stats, cells)
        });
        assert!(
            out[1..].iter().all(|o| o.0.is_none()),
            "{what}: rank 0 shades"
        );
        let (image, light, stats, _) = &out[0];
        let image = image.as_ref().expect("rank 0's image");
        // Rank 0 held the beams of the cells read one by one alone: every cell under the
        // beams gather, the glossy ones under the others.
        let cells = out[0].3;
        let want_held = if shade.gather == fiat_core::shade::Gather::Beams {
            Held::All
        } else {
            glossy
        };
        match want_held {
            Held::None => assert_eq!(light.held_cells, 0, "{what}: cells held"),
            Held::Some => assert!(
                light.held_cells > 0 && light.held_cells < cells,
                "{what}: {} cells held",
                light.held_cells
            ),
            Held::All => assert_eq!(light.held_cells, cells, "{what}: cells held"),
        }
        let per_cell = stats.whole_field_bytes / cells as u64;
        assert_eq!(light.held_bytes, 2 * light.held_cells as u64 * per_cell);
        eprintln!("{what}: {} of {cells} cells held", light.held_cells);
        for (i, (a, b)) in image.pixels().iter().zip(want_image.pixels()).enumerate() {
            for c in 0..3 {
                let (a, b) = (f64::from(a[c]), f64::from(b[c]));
                // Relative to the pixel, with a floor of the image's brightest channel
                // (a pixel in shadow reads 1e-9 of it).
                let scale = b.abs().max(1e-3 * f64::from(brightest));
                let rel = (a - b).abs() / scale;
                worst = worst.max(rel);
                assert!(
                    rel <= 1e-6,
                    "{what}: pixel {i} channel {c}: {a} against {b}"
                );
            }
        }
    }
    worst
}

#[test]
fn scene2a_shaded_from_the_ranks_parts_is_the_whole_fields_image() {
    let options = small();
    let worst = shades_alike(
        "scene2a",
        &fiat_core::scenes::scene2a(),
        options,
        fiat_core::ShadeOptions::default(),
        Held::None,
        32,
        4,
    );
    eprintln!("scene2a: largest relative difference {worst:e}");
}

#[test]
fn glossy_cells_shaded_from_their_gathered_beams_agree_too() {
    // A glossy Cornell box: its glossy block's cells are read beam by beam (held on rank 0),
    // the rest through the surface light; under every gather mode.
    let options = small();
    let scene = fiat_core::scenes::cornell_glossy();
    for gather in [
        fiat_core::shade::Gather::Cached,
        fiat_core::shade::Gather::Surface,
        fiat_core::shade::Gather::Beams,
    ] {
        let shade = fiat_core::ShadeOptions::default()
            .with_gather(gather)
            .with_cache_rays(64);
        let worst = shades_alike("cornell-glossy", &scene, options, shade, Held::Some, 8, 3);
        eprintln!("cornell-glossy {gather}: largest relative difference {worst:e}");
    }
}

#[test]
fn a_directional_light_on_a_glossy_ashtray_shades_alike_from_three_ranks() {
    // Scene 1: direct light of a directional source, the first flight's beams of
    // directions other ranks hold, and the ashtray's glossy cells.
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(3)
        .with_threshold(2e-2);
    let shade = fiat_core::ShadeOptions::default().with_cache_rays(64);
    // Every triangle is the ashtray's: rank 0 receives every cell's beams.
    let scene = fiat_core::scenes::scene1();
    let worst = shades_alike("scene1", &scene, options, shade, Held::All, 5, 3);
    eprintln!("scene1: largest relative difference {worst:e}");
}

#[test]
fn a_solve_resumed_on_ranks_from_a_file_continues_as_direction_ownership_does() {
    let scene = fiat_core::scenes::scene2a();
    let options = small();
    let chunks = 8;
    // Stopped after 30 balances and saved.
    let mut first = DirectionOwnership::new(1).unwrap();
    first.chunks = chunks;
    let mut partial =
        ParallelSolver::new(&scene, options.with_max_balances(Some(30)), first).unwrap();
    partial.solve().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("partial.fiat");
    partial.checkpoint(&path).unwrap();
    // The reference continues it in one process.
    let mut strategy = DirectionOwnership::new(1).unwrap();
    strategy.chunks = chunks;
    let loaded = Solver::resume_with(&scene, options, &path).unwrap();
    assert_eq!(loaded.balances(), 30);
    let mut want = ParallelSolver::from_parts(loaded, strategy);
    want.solve().unwrap();
    let want = want.into_parts().0;
    assert!(want.balances() > 30, "the resumed solve balanced on");
    for ranks in 1..=3 {
        let what = format!("resumed on {ranks} ranks");
        let out = LocalRanks::new(ranks).run(|c| {
            let loaded = Solver::resume_with(&scene, options, &path);
            let o = fiat_mpi::resume_ranks(c, loaded, RankOptions { chunks }, None, None).unwrap();
            let held = o.stats.field_bytes;
            (o.report, held, o.into_whole(c).unwrap().0)
        });
        let held: u64 = out.iter().map(|o| o.1).sum();
        let got = out[0].2.as_ref().expect("rank 0 assembles the field");
        assert_eq!(held, got.field().bytes(), "{what}: the ranks held slices");
        assert_eq!(out[0].0.balances, want.balances(), "{what}: balances");
        assert_eq!(budget_bits(got), budget_bits(&want), "{what}: budget");
        assert!(
            same_bits(got.field().pending(), want.field().pending()),
            "{what}"
        );
        assert!(
            same_bits(got.field().gathered(), want.field().gathered()),
            "{what}"
        );
    }
    // A file that cannot be read fails on every rank with the same message.
    let missing = dir.path().join("missing.fiat");
    let out = LocalRanks::new(2).run(|c| {
        let loaded = Solver::resume_with(&scene, options, &missing);
        fiat_mpi::resume_ranks(c, loaded, RankOptions { chunks }, None, None).map(|_| ())
    });
    let errors: Vec<_> = out.iter().map(|o| o.as_ref().unwrap_err()).collect();
    assert!(errors.windows(2).all(|w| w[0] == w[1]), "{errors:?}");
}

#[test]
fn pausing_for_checkpoints_leaves_the_answer_as_it_was_and_the_files_resume() {
    let scene = fiat_core::scenes::scene2a();
    let options = small();
    let chunks = 8;
    let want = reference(&scene, options, chunks);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("every7.fiat");
    let every = 7;
    let out = LocalRanks::new(3).run(|c| {
        let mut saved = Vec::new();
        let mut save = |slice: &fiat_core::slice::SliceSolver| {
            let ranks = RankOptions { chunks };
            if let Some((p, g)) = fiat_mpi::gather_field(c, slice, ranks).unwrap() {
                slice.checkpoint_with(&p, &g, &path).unwrap();
                saved.push(slice.balances());
            }
        };
        let pause = fiat_mpi::Pause {
            every,
            call: &mut save,
        };
        let ranks = RankOptions { chunks };
        let o = fiat_mpi::solve_ranks_with(c, &scene, options, ranks, None, Some(pause)).unwrap();
        let report = o.report;
        (report, o.into_whole(c).unwrap().0, saved)
    });
    let (report, got, saved) = &out[0];
    let got = got.as_ref().unwrap();
    assert_eq!(report.stop, want.report().stop, "stopped as without pauses");
    assert_eq!(budget_bits(got), budget_bits(&want));
    assert!(same_bits(got.field().pending(), want.field().pending()));
    assert!(same_bits(got.field().gathered(), want.field().gathered()));
    let pauses: Vec<usize> = (1..=want.balances() / every).map(|k| k * every).collect();
    assert_eq!(saved, &pauses, "a checkpoint every {every} balances");
    assert!(out[1..].iter().all(|o| o.2.is_empty()), "rank 0 writes");
    // The last file resumes to the state at its balance, and on to the same answer.
    let last = *pauses.last().unwrap();
    let loaded = Solver::resume_with(&scene, options, &path).unwrap();
    assert_eq!(loaded.balances(), last);
    let mut strategy = DirectionOwnership::new(1).unwrap();
    strategy.chunks = chunks;
    let mut resumed = ParallelSolver::from_parts(loaded, strategy);
    resumed.solve().unwrap();
    assert_eq!(budget_bits(&resumed), budget_bits(&want));
}
