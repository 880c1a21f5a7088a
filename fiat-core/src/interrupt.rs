//! A flag that stops a running solve at the next balance (section 4's loop, `BalanceCell` by
//! `BalanceCell`), raised from another thread or a signal handler.
//!
//! Owns the flag only; what stopping means (a balanced budget, the light so far kept) is the
//! solver's.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A shared stop request: clones share one flag. A solver given one
/// ([`crate::Solver::set_interrupt`]) checks it before every balance and stops with
/// [`crate::StopReason::Interrupted`], its budget balanced and its light kept, so the solve can
/// be shaded, saved or continued (after [`Interrupt::clear`]).
#[derive(Clone, Debug, Default)]
pub struct Interrupt(Arc<AtomicBool>);

impl Interrupt {
    /// A flag not raised.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks every solver holding this flag to stop at its next balance. Safe to call from a
    /// signal handler's thread: it only stores an atomic.
    pub fn raise(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether the flag was raised (and not cleared since).
    #[must_use]
    pub fn is_raised(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// Lowers the flag, so a solver holding it can continue.
    pub fn clear(&self) {
        self.0.store(false, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::Interrupt;

    #[test]
    fn clones_share_one_flag_across_threads() {
        let a = Interrupt::new();
        let b = a.clone();
        assert!(!a.is_raised());
        std::thread::spawn(move || b.raise()).join().unwrap();
        assert!(a.is_raised());
        a.clear();
        assert!(!a.is_raised());
    }
}
