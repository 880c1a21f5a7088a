//! Lists of words packed in one allocation, each found by its offset: the form in which the
//! traced tables ([`crate::paths`], [`crate::hit_paths`]) keep a recorded path per beam or per
//! direction. Owns the layout of the offsets (as narrow as the words allow); must not know what
//! the words mean.
//!
//! With 16-bit offsets for every chunk of a source's directions, the offsets took 13 of the 57
//! words of a chunk on scene 1; with 32-bit offsets and two-word steps, a beam's path took 23
//! bytes there.

/// `starts.len() - 1` lists of words: list `k` is `words[starts[k]..starts[k + 1]]`. The
/// offsets come first, 8-bit four to a word where every offset fits, else 16-bit two to a
/// word, else 32-bit; then the words.
#[derive(Clone, Debug, Default)]
pub(crate) struct Packed {
    words: Box<[u32]>,
    /// Words the offsets take.
    header: u32,
    /// Log2 of the offsets to a word: 2 (8-bit), 1 (16-bit) or 0 (32-bit).
    per_word_log: u8,
}

impl Packed {
    /// Packs the lists `words[starts[k]..starts[k + 1]]` (`starts` ascending, from 0, the
    /// last `words.len()`).
    pub(crate) fn pack(starts: &[usize], words: &[u32]) -> Packed {
        debug_assert_eq!(starts.last().copied().unwrap_or(0), words.len());
        let per_word_log = match words.len() {
            0..=0xff => 2,
            0x100..=0xffff => 1,
            _ => 0,
        };
        let header = starts.len().div_ceil(1 << per_word_log);
        let bits = 32 >> per_word_log;
        let mut packed = vec![0u32; header + words.len()];
        for (k, &start) in starts.iter().enumerate() {
            let shift = bits * (k & ((1 << per_word_log) - 1));
            packed[k >> per_word_log] |= (start as u32) << shift;
        }
        packed[header..].copy_from_slice(words);
        Packed {
            words: packed.into_boxed_slice(),
            header: header as u32,
            per_word_log,
        }
    }

    /// Bytes the offsets and the words take.
    pub(crate) fn bytes(&self) -> u64 {
        (self.words.len() * 4) as u64
    }

    /// Log2 of the offsets to a word (for the tests of the tables).
    #[cfg(test)]
    pub(crate) fn per_word_log(&self) -> u8 {
        self.per_word_log
    }

    #[inline]
    fn start(&self, k: usize) -> usize {
        let log = self.per_word_log;
        let bits = 32u32 >> log;
        let shift = bits * (k & ((1 << log) - 1)) as u32;
        ((self.words[k >> log] >> shift) & (u32::MAX >> (32 - bits))) as usize
    }

    /// List `k`.
    #[inline]
    pub(crate) fn get(&self, k: usize) -> &[u32] {
        let header = self.header as usize;
        &self.words[header + self.start(k)..header + self.start(k + 1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_list_comes_back_with_byte_half_word_or_word_offsets() {
        // 25 lists, list k of k % 5 words, numbered by place: 46 words (8-bit offsets); each
        // list 20 times as long: 920 words (16-bit); 1500 times: 69 k words (32-bit).
        for (scale, log) in [(1, 2), (20, 1), (1500, 0)] {
            let list = |k: usize| (0..(k % 5) * scale).map(move |j| (k * 100_000 + j) as u32);
            let mut starts = vec![0];
            let mut words = Vec::new();
            for k in 0..24 {
                words.extend(list(k));
                starts.push(words.len());
            }
            let packed = Packed::pack(&starts, &words);
            assert_eq!(packed.per_word_log(), log, "{} words", words.len());
            let header = starts.len().div_ceil(1 << log);
            assert_eq!(packed.bytes(), 4 * (header + words.len()) as u64);
            for k in 0..24 {
                let want: Vec<u32> = list(k).collect();
                assert_eq!(packed.get(k), &want[..], "list {k}, scale {scale}");
            }
        }
        let empty = Packed::pack(&[0], &[]);
        assert_eq!(empty.bytes(), 4);
    }
}
