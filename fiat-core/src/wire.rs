//! The byte form of a balance's books and arrivals, for the processes of a distributed solve
//! (issue 19): a [`Tally`] and a [`HitBins`](crate::kernel::HitBins) (its `write` and `read`)
//! written by one process and read back by another to the bit, so that every process merges the same numbers in the same order.
//!
//! Owns the encoding alone (little-endian, fixed widths, counts before lists); must not
//! decide what is sent to whom. Nothing here trusts its input: a short or malformed message
//! is a [`WireError`], never a panic.

use crate::balance::{Arrival, Hit};
use crate::budget::Tally;
use crate::intra::IntraKey;
use crate::reflectance::Scales;
use crate::shoot::Shot;
use glam::{DVec3, Vec3};

/// A message that cannot be read back.
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
pub enum WireError {
    /// The message ended inside `what`, at byte `at`.
    #[error("message truncated reading {what} at byte {at}")]
    Truncated {
        /// The field being read.
        what: &'static str,
        /// Where the message ended.
        at: usize,
    },
    /// A field holds a value it cannot hold.
    #[error("message field {what} holds {value}, out of range")]
    Invalid {
        /// The field.
        what: &'static str,
        /// The value read.
        value: u64,
    },
}

/// Appends fields to a message.
#[derive(Debug, Default)]
pub struct Writer {
    /// The message so far.
    pub bytes: Vec<u8>,
}

impl Writer {
    /// A `u8`.
    pub fn u8(&mut self, v: u8) {
        self.bytes.push(v);
    }

    /// A `u32`.
    pub fn u32(&mut self, v: u32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }

    /// A `u64`.
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }

    /// An `f32`, to the bit.
    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }

    /// An `f64`, to the bit.
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }

    /// A `DVec3`, to the bit.
    pub fn dvec3(&mut self, v: DVec3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }

    /// An intra-cell key.
    pub fn intra_key(&mut self, k: &IntraKey) {
        self.u32(k.triangle);
        self.u8(u8::from(k.back));
        self.u8(k.piece);
        self.u32(k.dir);
    }

    /// A `Vec3`, to the bit.
    pub fn vec3(&mut self, v: Vec3) {
        self.f32(v.x);
        self.f32(v.y);
        self.f32(v.z);
    }

    /// A length, as a `u64`.
    pub fn len(&mut self, n: usize) {
        self.u64(n as u64);
    }
}

/// Reads fields back from a message, in the order they were written.
#[derive(Debug)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `bytes`.
    #[must_use]
    pub fn new(bytes: &'a [u8]) -> Self {
        Reader { bytes, at: 0 }
    }

    /// Whether every byte was read.
    #[must_use]
    pub fn is_done(&self) -> bool {
        self.at == self.bytes.len()
    }

    fn take<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], WireError> {
        let end = self.at.checked_add(N).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else {
            return Err(WireError::Truncated { what, at: self.at });
        };
        let mut out = [0; N];
        out.copy_from_slice(&self.bytes[self.at..end]);
        self.at = end;
        Ok(out)
    }

    /// A `u8`.
    pub fn u8(&mut self, what: &'static str) -> Result<u8, WireError> {
        Ok(self.take::<1>(what)?[0])
    }

    /// A `bool` (a `u8` of 0 or 1).
    pub fn bool(&mut self, what: &'static str) -> Result<bool, WireError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(WireError::Invalid {
                what,
                value: u64::from(v),
            }),
        }
    }

    /// A `u32`.
    pub fn u32(&mut self, what: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }

    /// A `u64`.
    pub fn u64(&mut self, what: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }

    /// An `f32`.
    pub fn f32(&mut self, what: &'static str) -> Result<f32, WireError> {
        Ok(f32::from_bits(self.u32(what)?))
    }

    /// An `f64`.
    pub fn f64(&mut self, what: &'static str) -> Result<f64, WireError> {
        Ok(f64::from_bits(self.u64(what)?))
    }

    /// A `DVec3`.
    pub fn dvec3(&mut self, what: &'static str) -> Result<DVec3, WireError> {
        Ok(DVec3::new(
            self.f64(what)?,
            self.f64(what)?,
            self.f64(what)?,
        ))
    }

    /// A `Vec3`.
    pub fn vec3(&mut self, what: &'static str) -> Result<Vec3, WireError> {
        Ok(Vec3::new(self.f32(what)?, self.f32(what)?, self.f32(what)?))
    }

    /// An intra-cell key.
    pub fn intra_key(&mut self, what: &'static str) -> Result<IntraKey, WireError> {
        Ok(IntraKey {
            triangle: self.u32(what)?,
            back: self.bool(what)?,
            piece: self.u8(what)?,
            dir: self.u32(what)?,
        })
    }

    /// A length of a list whose items take at least `item_bytes` each: no larger than what
    /// is left of the message could hold (so a corrupt count allocates nothing).
    pub fn len(&mut self, what: &'static str, item_bytes: usize) -> Result<usize, WireError> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.saturating_mul(item_bytes.max(1) as u64) > left {
            return Err(WireError::Invalid { what, value: n });
        }
        Ok(n as usize)
    }
}

/// Writes `tally` (every counter, its deposits per slot in first-touch order and its
/// intra-cell light).
pub fn write_tally(t: &Tally, w: &mut Writer) {
    for v in [
        t.processed,
        t.incident,
        t.reflected,
        t.clipped,
        t.escaped,
        t.sent,
        t.rounding,
        t.truncated,
        t.expected,
    ] {
        w.dvec3(v);
    }
    w.len(t.touched.len());
    for &s in &t.touched {
        w.u32(s);
        w.dvec3(t.deposited[s as usize]);
    }
    w.u64(t.beams);
    w.u64(t.hits);
    w.u64(t.directions_written);
    w.len(t.intra.len());
    for (k, p) in &t.intra {
        w.intra_key(k);
        w.dvec3(*p);
    }
}

/// Reads a tally written by [`write_tally`] for a field of `cells` slots.
pub fn read_tally(r: &mut Reader<'_>, cells: usize) -> Result<Tally, WireError> {
    let mut t = Tally::new(cells);
    t.processed = r.dvec3("tally.processed")?;
    t.incident = r.dvec3("tally.incident")?;
    t.reflected = r.dvec3("tally.reflected")?;
    t.clipped = r.dvec3("tally.clipped")?;
    t.escaped = r.dvec3("tally.escaped")?;
    t.sent = r.dvec3("tally.sent")?;
    t.rounding = r.dvec3("tally.rounding")?;
    t.truncated = r.dvec3("tally.truncated")?;
    t.expected = r.dvec3("tally.expected")?;
    let touched = r.len("tally.touched", 28)?;
    for _ in 0..touched {
        let slot = r.u32("tally.touched slot")?;
        if slot as usize >= cells {
            return Err(WireError::Invalid {
                what: "tally.touched slot",
                value: u64::from(slot),
            });
        }
        let p = r.dvec3("tally.deposited")?;
        t.add_deposited(slot as usize, p);
    }
    t.beams = r.u64("tally.beams")?;
    t.hits = r.u64("tally.hits")?;
    t.directions_written = r.u64("tally.directions_written")?;
    let intra = r.len("tally.intra", 34)?;
    t.intra.reserve(intra);
    for _ in 0..intra {
        let k = r.intra_key("tally.intra key")?;
        t.intra.push((k, r.dvec3("tally.intra power")?));
    }
    Ok(t)
}

/// Writes `hits` (each field to the bit).
pub fn write_hits(hits: &[Hit], w: &mut Writer) {
    w.len(hits.len());
    for h in hits {
        w.vec3(h.point);
        w.vec3(h.m);
        w.vec3(h.r);
        w.dvec3(h.power);
        w.dvec3(h.scales.diffuse);
        w.dvec3(h.scales.specular);
        w.u32(h.triangle);
        match h.footprint {
            None => w.u8(0),
            Some((axis, side)) => {
                w.u8(1);
                w.u8(axis as u8);
                w.f32(side);
            }
        }
        w.u8(u8::from(h.books_arrival));
        w.u32(h.source.unwrap_or(u32::MAX));
        match h.tail {
            None => w.u8(0),
            Some(t) => {
                w.u8(1);
                w.f64(t);
            }
        }
    }
}

/// Reads hits written by [`write_hits`], appending them to `into`.
pub fn read_hits(r: &mut Reader<'_>, into: &mut Vec<Hit>) -> Result<(), WireError> {
    let count = r.len("hits", 119)?;
    into.reserve(count);
    for _ in 0..count {
        let point = r.vec3("hit.point")?;
        let m = r.vec3("hit.m")?;
        let reflected = r.vec3("hit.r")?;
        let power = r.dvec3("hit.power")?;
        let scales = Scales {
            diffuse: r.dvec3("hit.scales")?,
            specular: r.dvec3("hit.scales")?,
        };
        let triangle = r.u32("hit.triangle")?;
        let footprint = match r.u8("hit.footprint")? {
            0 => None,
            1 => {
                let axis = r.u8("hit.footprint axis")?;
                if axis > 2 {
                    return Err(WireError::Invalid {
                        what: "hit.footprint axis",
                        value: u64::from(axis),
                    });
                }
                Some((usize::from(axis), r.f32("hit.footprint side")?))
            }
            v => {
                return Err(WireError::Invalid {
                    what: "hit.footprint",
                    value: u64::from(v),
                })
            }
        };
        into.push(Hit {
            point,
            m,
            r: reflected,
            power,
            scales,
            triangle,
            footprint,
            books_arrival: r.bool("hit.books_arrival")?,
            source: match r.u32("hit.source")? {
                u32::MAX => None,
                v => Some(v),
            },
            tail: match r.u8("hit.tail")? {
                0 => None,
                1 => Some(r.f64("hit.tail")?),
                v => {
                    return Err(WireError::Invalid {
                        what: "hit.tail",
                        value: u64::from(v),
                    })
                }
            },
        });
    }
    Ok(())
}

fn write_arrival(a: &Arrival, w: &mut Writer) {
    w.u32(a.triangle);
    w.u32(a.dir);
    w.vec3(a.point);
    w.dvec3(a.power);
    w.u32(a.patch);
}

fn read_arrival(r: &mut Reader<'_>) -> Result<Arrival, WireError> {
    Ok(Arrival {
        triangle: r.u32("arrival.triangle")?,
        dir: r.u32("arrival.dir")?,
        point: r.vec3("arrival.point")?,
        power: r.dvec3("arrival.power")?,
        patch: r.u32("arrival.patch")?,
    })
}

/// Writes the shots of one emitter sample, in their order (each field to the bit).
pub fn write_shots(shots: &[Shot], w: &mut Writer) {
    w.len(shots.len());
    for shot in shots {
        match shot {
            Shot::Local(a) => {
                w.u8(0);
                write_arrival(a, w);
            }
            Shot::Remote {
                leaf,
                slot,
                arrival,
            } => {
                w.u8(1);
                w.u64(*leaf as u64);
                w.u64(*slot as u64);
                write_arrival(arrival, w);
            }
            Shot::Escaped => w.u8(2),
        }
    }
}

/// Reads the shots written by [`write_shots`], appending them to `into`.
pub fn read_shots(r: &mut Reader<'_>, into: &mut Vec<Shot>) -> Result<(), WireError> {
    let count = r.len("shots", 1)?;
    into.reserve(count);
    for _ in 0..count {
        into.push(match r.u8("shot")? {
            0 => Shot::Local(read_arrival(r)?),
            1 => {
                let leaf = r.u64("shot.leaf")? as usize;
                let slot = r.u64("shot.slot")? as usize;
                Shot::Remote {
                    leaf,
                    slot,
                    arrival: read_arrival(r)?,
                }
            }
            2 => Shot::Escaped,
            v => {
                return Err(WireError::Invalid {
                    what: "shot",
                    value: u64::from(v),
                })
            }
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tally_reads_back_to_the_bit_and_a_short_message_is_an_error() {
        let mut t = Tally::new(5);
        t.processed = DVec3::new(1.0 / 3.0, 2.5, -0.0);
        t.deposit(3, DVec3::splat(0.1), DVec3::splat(0.1 + 1e-9));
        t.deposit(1, DVec3::splat(7.0), DVec3::splat(7.0));
        t.deposit(3, DVec3::splat(0.2), DVec3::splat(0.2));
        t.intra.push((
            IntraKey {
                triangle: 9,
                back: true,
                piece: 5,
                dir: u32::MAX,
            },
            DVec3::new(0.5, 0.25, 0.125),
        ));
        t.beams = 11;
        let mut w = Writer::default();
        write_tally(&t, &mut w);
        let mut r = Reader::new(&w.bytes);
        let back = read_tally(&mut r, 5).unwrap();
        assert!(r.is_done());
        assert_eq!(back.touched, t.touched);
        for s in 0..5 {
            assert_eq!(back.deposited[s].to_array(), t.deposited[s].to_array());
        }
        assert_eq!(back.processed.x.to_bits(), t.processed.x.to_bits());
        assert_eq!(back.processed.z.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.sent, t.sent);
        assert_eq!(back.rounding, t.rounding);
        assert_eq!(back.intra, t.intra);
        assert_eq!(back.beams, 11);
        for cut in [0, 7, 9 * 24 + 3] {
            let err = read_tally(&mut Reader::new(&w.bytes[..cut]), 5).unwrap_err();
            assert!(matches!(err, WireError::Truncated { .. }), "{err}");
        }
        // Cut inside a list: its count promises more than is left.
        let err = read_tally(&mut Reader::new(&w.bytes[..w.bytes.len() - 1]), 5).unwrap_err();
        assert!(matches!(err, WireError::Invalid { .. }), "{err}");
        // A slot beyond the field is refused.
        let err = read_tally(&mut Reader::new(&w.bytes), 2).unwrap_err();
        assert!(matches!(err, WireError::Invalid { .. }), "{err}");
    }

    #[test]
    fn hits_read_back_to_the_bit() {
        let hit = |k: f32, footprint| Hit {
            point: Vec3::new(k, -k, 1.0 / 3.0),
            m: Vec3::Z,
            r: Vec3::new(0.6, 0.0, 0.8),
            power: DVec3::new(0.1, 0.2, 0.3) * f64::from(k),
            scales: Scales {
                diffuse: DVec3::splat(1.0 / 7.0),
                specular: DVec3::new(0.0, 1e-300, -0.0),
            },
            triangle: 41,
            footprint,
            books_arrival: k > 1.0,
            source: (k > 1.0).then_some(7),
            tail: (k > 1.0).then_some(f64::from(k) * 1e-7 / 3.0),
        };
        let hits = vec![hit(0.5, None), hit(2.0, Some((2, 0.125)))];
        let mut w = Writer::default();
        write_hits(&hits, &mut w);
        let mut back = Vec::new();
        let mut r = Reader::new(&w.bytes);
        read_hits(&mut r, &mut back).unwrap();
        assert!(r.is_done());
        assert_eq!(back, hits);
        assert_eq!(back[1].scales.specular.z.to_bits(), (-0.0f64).to_bits());
        let short = &w.bytes[..w.bytes.len() - 1];
        assert!(read_hits(&mut Reader::new(short), &mut Vec::new()).is_err());
    }

    #[test]
    fn shots_read_back_to_the_bit() {
        let arrival = Arrival {
            triangle: 3,
            dir: 17,
            point: Vec3::new(0.25, -1.5, 1.0 / 3.0),
            power: DVec3::new(1e-9, 0.5, 2.0 / 3.0),
            patch: Arrival::INTRA,
        };
        let shots = vec![
            Shot::Escaped,
            Shot::Local(arrival),
            Shot::Remote {
                leaf: 12,
                slot: 9,
                arrival,
            },
        ];
        let mut w = Writer::default();
        write_shots(&shots, &mut w);
        let mut back = Vec::new();
        let mut r = Reader::new(&w.bytes);
        read_shots(&mut r, &mut back).unwrap();
        assert!(r.is_done());
        assert_eq!(back, shots);
        let mut bad = w.bytes.clone();
        bad[8] = 7;
        assert!(read_shots(&mut Reader::new(&bad), &mut Vec::new()).is_err());
        let short = &w.bytes[..w.bytes.len() - 2];
        assert!(read_shots(&mut Reader::new(short), &mut Vec::new()).is_err());
    }

    #[test]
    fn a_corrupt_count_is_refused_before_anything_is_allocated() {
        let mut w = Writer::default();
        for _ in 0..9 {
            w.dvec3(DVec3::ZERO);
        }
        w.u64(u64::MAX);
        let err = read_tally(&mut Reader::new(&w.bytes), 4).unwrap_err();
        assert_eq!(
            err,
            WireError::Invalid {
                what: "tally.touched",
                value: u64::MAX
            }
        );
    }
}
