//! The distributed solve against `DirectionOwnership` (issue 19: "same answer"): for 1 to 4
//! ranks (threads of this process, the same code MPI runs), the budget, every beam and the
//! image are bit-identical to `DirectionOwnership` at the same chunk count; each rank held
//! its share of the field alone.

use fiat_core::glam::Vec3;
use fiat_core::{Camera, Scene, SolveOptions, Solver};
use fiat_mpi::{solve_ranks, Comm, LocalRanks, RankOptions};
use fiat_parallel::{DirectionOwnership, ParallelSolver};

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
        let out = LocalRanks::new(ranks)
            .run(|c| solve_ranks(c, scene, options, RankOptions { chunks }, None).unwrap());
        let what = format!("{name} on {ranks} ranks");
        for o in &out {
            assert_eq!(o.report.balances, want.balances(), "{what}: balances");
            assert_eq!(o.report.stop, want.report().stop, "{what}: stop");
            assert_eq!(o.stats.ranks, ranks);
        }
        // Every rank held its share of the field, and the shares make the whole.
        let held: u64 = out.iter().map(|o| o.stats.field_bytes).sum();
        assert_eq!(held, out[0].stats.whole_field_bytes, "{what}: shares");
        assert!(out[1..].iter().all(|o| o.whole.is_none()));
        let got = out[0].whole.as_ref().expect("rank 0 assembles the field");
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
    let options = SolveOptions::default()
        .with_directions(48)
        .with_max_depth(2)
        .with_threshold(1e-2);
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
        solve_ranks(c, &scene, options, RankOptions::default(), Some(&stop)).unwrap()
    });
    for o in &out {
        assert_eq!(o.report.stop, fiat_core::StopReason::Cancelled);
        assert_eq!(o.report.balances, 5);
    }
    let whole = out[0].whole.as_ref().unwrap();
    assert!(whole.budget().relative_imbalance() < 1e-9);
}
