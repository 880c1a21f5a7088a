//! Stopping a solve (observer, balance limit, time limit) keeps the budget balanced and loses
//! nothing: a stopped solve resumed reaches the same answer as one never stopped.

mod common;

use common::{assert_balanced, rel};
use fiat::{scenes, Camera, ShadeOptions, Shader, SolveOptions, Solver, StopReason};
use proptest::prelude::*;
use std::ops::ControlFlow;

fn options() -> SolveOptions {
    SolveOptions {
        directions: 48,
        sexels: 2,
        max_depth: 2,
        threshold: 1e-3,
        ..SolveOptions::default()
    }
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
    let mut solver = Solver::new(
        &scene,
        SolveOptions {
            max_balances: Some(7),
            ..options()
        },
    )
    .unwrap();
    let report = solver.solve();
    assert_eq!(
        (report.stop, report.balances),
        (StopReason::BalanceLimit, 7)
    );
    assert_balanced(&solver, "balance limit");

    let limit = std::time::Duration::from_millis(1);
    let mut solver = Solver::new(
        &scene,
        SolveOptions {
            time_limit: Some(limit),
            threshold: 1e-9,
            ..SolveOptions::default()
        },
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
