//! Property tests: the power budget balances after every balance, on random scenes.

mod common;

use common::{assert_balanced, options, scene};
use fiat::{Normalisation, Solver};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn budget_balances_after_every_balance(scene in scene(), options in options()) {
        let mut solver = Solver::new(&scene, options).unwrap();
        assert_balanced(&solver, "after setup");
        while let Some(leaf) = solver.step() {
            assert_balanced(&solver, &format!("after balancing leaf {leaf}"));
            prop_assert_eq!(solver.cells()[leaf].unprocessed, fiat::glam::DVec3::ZERO);
        }
        assert_balanced(&solver, "at the end");
        let b = solver.budget();
        if options.normalisation == Normalisation::Exact {
            prop_assert!(b.normalisation_loss.abs().max_element() <= 1e-9 * b.emitted.max_element());
        }
    }
}
