//! The serial balancer allocates nothing per beam or per hit: after warm-up, balancing a cell
//! allocates a few times at most (growth of reused buffers, and new entries in the solver's
//! record of intra-cell light), however many beams and hits it handles. (The beam paths are
//! traced once per cell and direction, on first use: the warm-up traces them all.)

use fiat::{scenes, SolveOptions, Solver};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn balancing_does_not_allocate_per_beam_or_hit() {
    let mut solver =
        Solver::new(&scenes::scene3(), SolveOptions::default().with_sexels(2)).unwrap();
    for _ in 0..20 {
        solver.step();
    }
    solver.trace_beam_paths();
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut beams = 0;
    let mut hits = 0;
    for _ in 0..40u64 {
        let Some(leaf) = solver.next_cell() else {
            break;
        };
        solver.balance_with(leaf, |tr, pending, gathered, tally, scratch| {
            tr.balance_cell(leaf, pending, gathered, tally, scratch);
            beams += tally.beams;
            hits += tally.hits;
        });
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - before;
    assert!(
        beams > 10_000 && hits > 1_000,
        "the balances did work: {beams} beams, {hits} hits"
    );
    let balances = 40;
    assert!(
        allocs <= 5 * balances && allocs * 20 <= hits,
        "{allocs} allocations in {balances} balances for {beams} beams and {hits} hits"
    );
}
