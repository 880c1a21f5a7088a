//! Stopping a solve (observer, balance limit, time limit) keeps the budget balanced and loses
//! nothing: a stopped solve resumed reaches the same answer as one never stopped.

mod common;

use common::{assert_balanced, rel};
use fiat::{scenes, Camera, ShadeOptions, Shader, SolveOptions, Solver, StopReason};
use proptest::prelude::*;
use std::ops::ControlFlow;

fn options() -> SolveOptions {
    SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(2)
        .with_threshold(1e-3)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn cancelling_at_any_point_leaves_a_balanced_budget(stop_after in 1usize..30, every in 1usize..5) {
        let scene = scenes::scene3a();
        let camera = Camera { width: 16, height: 16, ..scene.camera.unwrap() };
        let mut solver = Solver::new(&scene, options()).unwrap();
        let shader = Shader::new(&solver.transport(), camera, ShadeOptions::default()).unwrap();
        let mut lub = shader.new_lub();
        let mut calls = 0;
        let report = solver.solve_progressive(&shader, &mut lub, every, |_, budget, _| {
            calls += 1;
            assert!(budget.relative_imbalance() < 1e-6);
            if calls == stop_after { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        });
        if report.stop == StopReason::Cancelled {
            prop_assert_eq!(report.balances, stop_after * every);
            prop_assert!(report.budget.unprocessed.element_sum() > 0.0, "unprocessed power is still counted");
        }
        assert_balanced(&solver, "after cancelling");
        // The LUB so far is the image of the field so far.
        prop_assert_eq!(&lub, &solver.render(&shader));
        // Resumed, it ends where an uninterrupted solve ends.
        let resumed = solver.solve();
        let straight = Solver::new(&scene, options()).unwrap().solve();
        prop_assert_eq!(resumed.balances, straight.balances);
        prop_assert!(rel(resumed.budget.absorbed, straight.budget.absorbed) < 1e-9);
    }
}

#[test]
fn balance_and_time_limits_stop_with_a_balanced_budget() {
    let scene = scenes::scene2();
    let mut solver = Solver::new(&scene, options().with_max_balances(Some(7))).unwrap();
    let report = solver.solve();
    assert_eq!(
        (report.stop, report.balances),
        (StopReason::BalanceLimit, 7)
    );
    assert_balanced(&solver, "balance limit");

    let limit = std::time::Duration::from_millis(1);
    let mut solver = Solver::new(
        &scene,
        SolveOptions::default()
            .with_time_limit(Some(limit))
            .with_threshold(1e-9),
    )
    .unwrap();
    let report = solver.solve();
    assert_eq!(report.stop, StopReason::TimeLimit);
    assert_balanced(&solver, "time limit");
    assert!(report.budget.unprocessed.element_sum() > 0.0);
}

#[test]
fn an_interrupt_from_another_thread_stops_at_a_balance_and_the_solve_continues() {
    let scene = scenes::scene3a();
    let straight = Solver::new(&scene, options()).unwrap().solve();
    let mut solver = Solver::new(&scene, options()).unwrap();
    let interrupt = fiat::Interrupt::new();
    solver.set_interrupt(interrupt.clone());
    // Raised before the first balance: nothing is balanced, and the budget holds.
    interrupt.raise();
    let report = solver.solve();
    assert_eq!((report.stop, report.balances), (StopReason::Interrupted, 0));
    assert_balanced(&solver, "interrupted before balancing");
    // Raised by another thread while a parallel strategy balances.
    interrupt.clear();
    let mut strategy = fiat::parallel::DirectionOwnership::deterministic(2).unwrap();
    let raiser = {
        let interrupt = interrupt.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(5));
            interrupt.raise();
        })
    };
    let report = fiat::parallel::solve(&mut solver, &mut strategy).unwrap();
    raiser.join().unwrap();
    if report.stop == StopReason::Interrupted {
        assert!(report.balances < straight.balances);
        assert!(report.budget.unprocessed.element_sum() > 0.0);
    } else {
        // The solve was quicker than the raising thread.
        assert_eq!(report.stop, straight.stop);
    }
    assert_balanced(&solver, "interrupted by a thread");
    // Cleared, it goes on to where an uninterrupted solve ends.
    interrupt.clear();
    let resumed = solver.solve();
    assert_eq!(resumed.stop, straight.stop);
    // Part of it ran on another strategy, whose sums round in another order.
    assert!(rel(resumed.budget.absorbed, straight.budget.absorbed) < 1e-6);
}

/// Solves `scene` under `options`, serially or with two-thread direction ownership, raising
/// `interrupt` from another thread once `at` balances are made; the observer waits until that
/// thread has raised it. Returns the report and every observed progress.
fn solve_raised_at(
    solver: &mut Solver,
    interrupt: &fiat::Interrupt,
    parallel: bool,
    at: usize,
) -> (fiat::SolveReport, Vec<fiat::Progress>) {
    let (ask, asked) = std::sync::mpsc::channel::<()>();
    let (done, raised) = std::sync::mpsc::channel::<()>();
    let raiser = {
        let interrupt = interrupt.clone();
        std::thread::spawn(move || {
            if asked.recv().is_ok() {
                interrupt.raise();
                done.send(()).unwrap();
            }
        })
    };
    let mut seen = Vec::new();
    let observe = |p: &fiat::Progress| {
        seen.push(*p);
        if p.balances == at {
            ask.send(()).unwrap();
            raised.recv().unwrap();
        }
        ControlFlow::Continue(())
    };
    let report = if parallel {
        let mut strategy = fiat::parallel::DirectionOwnership::deterministic(2).unwrap();
        fiat::parallel::solve_observed(solver, &mut strategy, observe).unwrap()
    } else {
        solver.solve_observed(observe)
    };
    drop(ask);
    raiser.join().unwrap();
    (report, seen)
}

#[test]
fn a_raise_from_another_thread_stops_before_the_next_balance_and_the_solve_continues_exactly() {
    let scene = scenes::scene3a();
    for parallel in [false, true] {
        let run = |solver: &mut Solver| {
            if parallel {
                let mut strategy = fiat::parallel::DirectionOwnership::deterministic(2).unwrap();
                fiat::parallel::solve(solver, &mut strategy).unwrap()
            } else {
                solver.solve()
            }
        };
        let mut straight = Solver::new(&scene, options()).unwrap();
        let whole = run(&mut straight);
        let at = whole.balances / 3;
        assert!(at >= 2, "{} balances in all", whole.balances);

        let mut solver = Solver::new(&scene, options()).unwrap();
        let interrupt = fiat::Interrupt::new();
        solver.set_interrupt(interrupt.clone());
        let (report, seen) = solve_raised_at(&mut solver, &interrupt, parallel, at);
        // The raise happened before the next balance's check: not one balance more.
        assert_eq!(
            (report.stop, report.balances),
            (StopReason::Interrupted, at),
            "parallel {parallel}"
        );
        assert_balanced(&solver, "interrupted by another thread");
        // One progress report a balance, in order, each what the budget said then.
        assert_eq!(seen.len(), at);
        for (k, p) in seen.iter().enumerate() {
            assert_eq!(p.balances, k + 1);
            assert!((0.0..=1.0).contains(&p.fraction()));
            assert_eq!(p.threshold, options().threshold);
        }
        assert!(seen.windows(2).all(|w| w[1].elapsed >= w[0].elapsed));
        let last = seen.last().unwrap();
        assert_eq!(last.unprocessed, report.budget.unprocessed_fraction());
        assert!(last.unprocessed > 0.0 && last.fraction() < 1.0);

        // Cleared, it goes on to exactly the light of the solve never stopped.
        interrupt.clear();
        let resumed = run(&mut solver);
        assert_eq!(resumed.stop, whole.stop);
        assert_eq!(resumed.balances, whole.balances);
        assert_eq!(resumed.budget, whole.budget, "parallel {parallel}");
        assert!(
            solver.field().gathered() == straight.field().gathered(),
            "parallel {parallel}: the resumed field differs"
        );
    }
}

#[test]
fn a_time_limit_counts_from_the_start_of_solving_and_a_stopped_solve_continues() {
    let scene = scenes::scene2();
    let limit = std::time::Duration::from_millis(150);
    let options = options().with_time_limit(Some(limit)).with_threshold(1e-12);
    let mut solver = Solver::new(&scene, options).unwrap();
    // Built long before it is solved: the limit counts from the solve, not from building.
    std::thread::sleep(2 * limit);
    assert_eq!(solver.progress().elapsed, std::time::Duration::ZERO);
    let first = solver.solve();
    assert!(first.balances >= 1, "the first run balanced nothing");
    assert_balanced(&solver, "stopped by the time limit");
    if first.stop == StopReason::TimeLimit {
        // Stopped by the limit, the next run gets as long again.
        let second = solver.solve();
        assert!(
            second.balances > first.balances,
            "a stopped solve did not continue: {} then {} balances",
            first.balances,
            second.balances
        );
        assert!(matches!(
            second.stop,
            StopReason::TimeLimit | StopReason::Converged
        ));
    } else {
        // A fast machine: it converged within the limit.
        assert_eq!(first.stop, StopReason::Converged);
    }
}
