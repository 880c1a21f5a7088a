//! The one module with `unsafe`: a beam array shared by threads that each write entries either
//! under that entry's lock, atomically, or only entries no other thread touches.
//!
//! Strategies whose threads write any direction of any sexel (locks, atomics, first-order
//! splits) need the light field shared mutably; Rust's `&mut [Vec3]` cannot be. Each method
//! states the discipline its caller must keep. Tested under threads in `tests` below.

use fiat_core::glam::{DVec3, Vec3};
use parking_lot::Mutex;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU32, Ordering};

/// A `&mut [Vec3]` that several threads may write, each entry by one discipline at a time.
pub(crate) struct SharedBeams<'a> {
    ptr: *mut Vec3,
    len: usize,
    _borrow: PhantomData<&'a mut [Vec3]>,
}

// SAFETY: the wrapper is a borrow of a `[Vec3]` (Send + Sync data); concurrent access is
// governed by the methods' contracts below.
unsafe impl Send for SharedBeams<'_> {}
// SAFETY: as above.
unsafe impl Sync for SharedBeams<'_> {}

impl<'a> SharedBeams<'a> {
    /// Shares `beams` for the lifetime of the borrow.
    pub(crate) fn new(beams: &'a mut [Vec3]) -> Self {
        SharedBeams {
            ptr: beams.as_mut_ptr(),
            len: beams.len(),
            _borrow: PhantomData,
        }
    }

    /// Adds `p` to entry `i` and returns the change stored.
    ///
    /// # Safety
    /// No other thread may access entry `i` during the call: the caller holds the lock that
    /// guards `i`, or `i` belongs to the caller alone.
    pub(crate) unsafe fn add(&self, i: usize, p: DVec3) -> DVec3 {
        assert!(i < self.len);
        // SAFETY: in bounds (checked); exclusive access to entry `i` by the caller's contract.
        let beam = unsafe { &mut *self.ptr.add(i) };
        fiat_core::balance::add_to_beam(beam, p)
    }

    /// Reads entry `i` and sets it to zero.
    ///
    /// # Safety
    /// As for [`SharedBeams::add`].
    pub(crate) unsafe fn take(&self, i: usize) -> Vec3 {
        assert!(i < self.len);
        // SAFETY: in bounds (checked); exclusive access to entry `i` by the caller's contract.
        unsafe { std::mem::replace(&mut *self.ptr.add(i), Vec3::ZERO) }
    }

    /// Adds `p` to entry `i` lock-free (compare-and-swap on the bits of each channel) and
    /// returns the change stored. Safe: every concurrent access to an entry written this way
    /// must also be atomic, which holds as long as entries written atomically are never passed
    /// to [`SharedBeams::add`] or [`SharedBeams::take`] in the same parallel phase.
    pub(crate) fn atomic_add(&self, i: usize, p: DVec3) -> DVec3 {
        assert!(i < self.len);
        // SAFETY: `Vec3` is `#[repr(C)]` of three `f32`, and `AtomicU32` has the size and
        // alignment of `u32` (= `f32`), so entry `i` is three valid `AtomicU32`s; in bounds.
        let cells = unsafe { &*(self.ptr.add(i) as *const [AtomicU32; 3]) };
        let mut stored = [0.0f64; 3];
        for (c, (cell, add)) in cells.iter().zip(p.to_array()).enumerate() {
            let add = add as f32;
            let mut old = cell.load(Ordering::Relaxed);
            loop {
                let new = (f32::from_bits(old) + add).to_bits();
                match cell.compare_exchange_weak(old, new, Ordering::Relaxed, Ordering::Relaxed) {
                    Ok(_) => {
                        stored[c] = f32::from_bits(new) as f64 - f32::from_bits(old) as f64;
                        break;
                    }
                    Err(now) => old = now,
                }
            }
        }
        DVec3::from_array(stored)
    }
}

/// Striped locks over beam indices: entry `i` is guarded by lock `i % stripes`.
#[derive(Debug)]
pub(crate) struct Stripes {
    locks: Vec<Mutex<()>>,
}

impl Stripes {
    /// `count` locks (>= 1).
    pub(crate) fn new(count: usize) -> Self {
        Stripes {
            locks: (0..count.max(1)).map(|_| Mutex::new(())).collect(),
        }
    }

    /// The lock that guards entry `i`.
    pub(crate) fn of(&self, i: usize) -> &Mutex<()> {
        &self.locks[i % self.locks.len()]
    }

    /// Bytes the locks take.
    pub(crate) fn bytes(&self) -> usize {
        self.locks.len() * std::mem::size_of::<Mutex<()>>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locked_and_atomic_adds_from_many_threads_lose_nothing() {
        let mut beams = vec![Vec3::ZERO; 64];
        let stripes = Stripes::new(7);
        {
            let shared = SharedBeams::new(&mut beams);
            std::thread::scope(|s| {
                for t in 0..4 {
                    let (shared, stripes) = (&shared, &stripes);
                    s.spawn(move || {
                        for k in 0..10_000 {
                            let i = (k * 7 + t) % 32;
                            let _g = stripes.of(i).lock();
                            // SAFETY: entry i (< 32) is only touched under its stripe lock.
                            unsafe { shared.add(i, DVec3::splat(1.0)) };
                            // Entries 32.. are only touched atomically.
                            shared.atomic_add(32 + i, DVec3::new(1.0, 2.0, 0.5));
                        }
                    });
                }
            });
        }
        let locked: f32 = beams[..32].iter().map(|b| b.x).sum();
        let atomic: Vec3 = beams[32..].iter().copied().sum();
        assert_eq!(locked, 40_000.0);
        assert_eq!(atomic, Vec3::new(40_000.0, 80_000.0, 20_000.0));
    }
}
