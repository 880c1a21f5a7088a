//! The recorded form of a split footprint (paper Figure 3a, `PropagateLight`): the beams, or
//! the escape from the root cube, that a traced path's power is split over, with their shares,
//! as the tables of traced paths keep them ([`crate::paths`] for beams, [`crate::hit_paths`]
//! for the directions of a cell's sources), and their replay.
//!
//! Owns two forms of the same targets. The wide one: each target's word (a beam's index in the
//! field, or [`ESCAPE`]), then its share's f32 bits, but the last, which takes what the others
//! leave so that the shares sum to the power exactly. The narrow one ([`narrow`]), used where
//! every direction's beams number fewer than [`NARROW_ESCAPE`]: each target is its index among
//! its direction's beams (or [`NARROW_ESCAPE`]) in 16 bits, two to a word (the first in the
//! low half; an odd count's last high half 0), followed by the shares of all but the last;
//! `n` targets take `ceil(n / 2) + n - 1` words, so a path's length gives its count
//! ([`narrow_count`]). Scene 1's footprints cover one to four sexels: two targets take two
//! words instead of three, four five instead of seven. Both forms replay the same deposits in
//! the same order with the same sums, so the light never depends on the form. Knows nothing
//! of what else a path holds (its hits) nor of the tables' memory.

use crate::balance::{Outlet, Transport};
use glam::DVec3;

/// The target word of power that leaves the root cube.
pub(crate) const ESCAPE: u32 = u32::MAX;

/// The narrow code of [`ESCAPE`], and the bound on a direction's beams for the narrow form.
/// A narrow path's first word is then below `2^31`.
pub(crate) const NARROW_ESCAPE: u32 = 0x7fff;

/// The beams of each direction of `tr` where its targets are kept narrow (fewer than
/// [`NARROW_ESCAPE`]), direction `i`'s from `i` times as many; `None` where they are not.
#[inline]
pub(crate) fn narrow(tr: &Transport<'_>) -> Option<usize> {
    let per = tr.layout.cells() * tr.layout.beams_per_cell_direction();
    (per < NARROW_ESCAPE as usize).then_some(per)
}

/// Targets of a narrow path of `len` words (the inverse of `ceil(n / 2) + n - 1`).
#[inline]
pub(crate) fn narrow_count(len: usize) -> usize {
    (2 * len).div_ceil(3)
}

/// Rewrites the wide targets of `words[start..]` (each target's word, then its share's, but
/// the last's; at least one) in the narrow form, whose first beam is `base`: the narrow words
/// are built after the wide ones, then moved over them (no buffer of its own).
pub(crate) fn narrow_targets(words: &mut Vec<u32>, start: usize, base: usize) {
    let end = words.len();
    debug_assert!(end > start, "no target to narrow");
    let n = (end - start).div_ceil(2);
    let code = |w: u32| {
        if w == ESCAPE {
            NARROW_ESCAPE
        } else {
            let c = w as usize - base;
            debug_assert!(c < NARROW_ESCAPE as usize, "a target outside its direction");
            c as u32
        }
    };
    for j in (0..n).step_by(2) {
        let low = code(words[start + 2 * j]);
        let high = if j + 1 < n {
            code(words[start + 2 * j + 2])
        } else {
            0
        };
        words.push(low | high << 16);
    }
    for j in 0..n - 1 {
        words.push(words[start + 2 * j + 1]);
    }
    words.copy_within(end.., start);
    words.truncate(start + words.len() - end);
}

/// Sends `power` split over the wide targets in `words` (see the module docs), the last taking
/// what the others leave of `left`, so that the shares sum to `left` exactly. Inlined, as
/// [`send_narrow`] is.
#[inline(always)]
pub(crate) fn send_shares(
    tr: &Transport<'_>,
    words: &[u32],
    power: DVec3,
    mut left: f64,
    out: &mut impl Outlet,
) {
    let mut send = |to: u32, w: f64| {
        if to == ESCAPE {
            out.escape(power * w);
        } else {
            let to = to as usize;
            out.deposit(tr.layout.slot_of_beam(to), to, power * w);
        }
    };
    let mut rest = words.chunks_exact(2);
    for s in &mut rest {
        let w = f64::from(f32::from_bits(s[1]));
        left -= w;
        send(s[0], w);
    }
    if let [last] = *rest.remainder() {
        send(last, left);
    }
}

/// [`send_shares`] of a narrow path of a direction whose first beam is `base`: the same
/// targets and shares, sent in the same order with the same sums, so the light is the wide
/// form's. Inlined into each table's replay: as a call of its own (two callers), scene 1's
/// solve took about 4% more instructions.
#[inline(always)]
pub(crate) fn send_narrow(
    tr: &Transport<'_>,
    base: usize,
    path: &[u32],
    power: DVec3,
    mut left: f64,
    out: &mut impl Outlet,
) {
    // A target's slot is its index among the direction's beams over a cell's: one division,
    // where `slot_of_beam` of the field's index takes two.
    let per_cell = tr.layout.beams_per_cell_direction();
    if let [only] = *path {
        // One target (the high half 0), which takes all that is left: the most common path.
        let c = only & 0xffff;
        if c == NARROW_ESCAPE {
            out.escape(power * left);
        } else {
            let c = c as usize;
            out.deposit(c / per_cell, base + c, power * left);
        }
        return;
    }
    let n = narrow_count(path.len());
    let k = n.div_ceil(2);
    for j in 0..n {
        let c = (path[j >> 1] >> ((j & 1) << 4)) & 0xffff;
        let w = if j + 1 < n {
            let w = f64::from(f32::from_bits(path[k + j]));
            left -= w;
            w
        } else {
            left
        };
        if c == NARROW_ESCAPE {
            out.escape(power * w);
        } else {
            let c = c as usize;
            debug_assert_eq!(c / per_cell, tr.layout.slot_of_beam(base + c));
            out.deposit(c / per_cell, base + c, power * w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paths::tests::Log;
    use crate::{scenes, SolveOptions, Solver};

    #[test]
    fn narrow_targets_send_what_wide_targets_send_to_the_bit() {
        // Lists of 1 to 9 targets of a direction (beams of it anywhere in its range, and
        // escapes), with shares that do not sum to one, of all the power or of a part (a beam
        // some of whose sub-rays hit): the narrow words are as many as `narrow_count`
        // inverts, and they send every target the same power, in order.
        let options = SolveOptions {
            directions: 48,
            sexels: 3,
            max_depth: 2,
            ..SolveOptions::default()
        };
        let solver = Solver::new(&scenes::cornell_box(), options).unwrap();
        let tr = solver.transport();
        let per = narrow(&tr).expect("the test scene's targets are narrow");
        assert_eq!(per, tr.layout.len() / tr.dirs.len());
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = |m: usize| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % m as u64) as usize
        };
        let power = DVec3::new(0.3, 1.7, 2.9);
        for case in 0..400 {
            let narrow_base = next(tr.dirs.len()) * per;
            let n: usize = 1 + case % 9;
            let mut wide = Vec::new();
            for j in 0..n {
                let to = if next(5) == 0 {
                    ESCAPE
                } else {
                    // The direction's first and last beams too.
                    let c = match next(8) {
                        0 => 0,
                        1 => per - 1,
                        _ => next(per),
                    };
                    (narrow_base + c) as u32
                };
                wide.push(to);
                if j + 1 < n {
                    wide.push((0.01 + next(1000) as f32 * 1e-4).to_bits());
                }
            }
            let mut words = vec![7, 8];
            words.extend_from_slice(&wide);
            narrow_targets(&mut words, 2, narrow_base);
            assert_eq!(&words[..2], &[7, 8], "the words before the path");
            let path = &words[2..];
            assert_eq!(path.len(), n.div_ceil(2) + n - 1);
            assert_eq!(narrow_count(path.len()), n);
            assert!(path[0] < 1 << 31, "a narrow path reads as no hit");
            let left = if case % 3 == 0 { 0.75 } else { 1.0 };
            let send = |narrow_form: bool| {
                let mut log = Log::default();
                if narrow_form {
                    send_narrow(&tr, narrow_base, path, power, left, &mut log);
                } else {
                    send_shares(&tr, &wide, power, left, &mut log);
                }
                (log.deposits, log.escapes)
            };
            assert_eq!(send(true), send(false), "case {case}: {n} targets");
        }
    }
}
