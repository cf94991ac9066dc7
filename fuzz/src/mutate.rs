//! The mutations: each case picks one real input and applies one to four of them.

use crate::rng::Rng;

/// Lengths and counts at the edges: what a decoder that trusts a length field must survive.
pub const BOUNDARY_U32: [u32; 14] = [
    0,
    1,
    2,
    3,
    0x7f,
    0x80,
    0xff,
    0x100,
    0xffff,
    0x10000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
];

/// 64-bit lengths, offsets and counts at the edges.
pub const BOUNDARY_U64: [u64; 10] = [
    0,
    1,
    0xff,
    0x7fff_ffff,
    0xffff_ffff,
    0x1_0000_0000,
    i64::MAX as u64,
    1 << 63,
    u64::MAX - 1,
    u64::MAX,
];

/// Floats a numeric decoder must not trust: non-finite, extreme, subnormal, signed zero.
const F32_BITS: [u32; 7] = [
    0x7fc0_0000, // NaN
    0x7f80_0000, // +inf
    0xff80_0000, // -inf
    0x8000_0000, // -0
    0x7f7f_ffff, // MAX
    0x0000_0001, // smallest subnormal
    0xff7f_ffff, // MIN
];
const F64_BITS: [u64; 7] = [
    0x7ff8_0000_0000_0000,
    0x7ff0_0000_0000_0000,
    0xfff0_0000_0000_0000,
    0x8000_0000_0000_0000,
    0x7fef_ffff_ffff_ffff,
    0x0000_0000_0000_0001,
    0xffef_ffff_ffff_ffff,
];

/// Numbers a text decoder must not trust.
const NUMBERS: [&str; 27] = [
    "0",
    "-0",
    "1",
    "-1",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775809",
    "18446744073709551615",
    "18446744073709551616",
    "1e308",
    "1e309",
    "-1e309",
    "1e-400",
    "NaN",
    "nan",
    "inf",
    "-inf",
    ".inf",
    ".nan",
    "0x7fffffff",
    "1.7976931348623157e308",
    "99999999999999999999999999999999999999",
];

/// Tokens that change the structure of JSON, YAML, TOML, launch substitutions and argv.
const TOKENS: [&str; 36] = [
    "{",
    "}",
    "[",
    "]",
    "\"",
    "'",
    ":",
    ",",
    "\n",
    "- ",
    "  ",
    "\t",
    "#",
    "&a ",
    "*a",
    "!!str ",
    "!!int ",
    "$(",
    ")",
    "$(var x)",
    "=",
    "\\",
    "\0",
    "\u{feff}",
    "\u{e9}",
    "---\n",
    "...\n",
    ":=",
    "? ",
    "|\n",
    ">\n",
    "~",
    "null",
    "true",
    "[[a]]\n",
    "\"\\u0000\"",
];

/// How a target's inputs are mutated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Binary formats: byte-level mutations only.
    Binary,
    /// Text formats: mostly token-level mutations (the result may still hold invalid UTF-8,
    /// which the decoder must reject or the harness converts lossily).
    Text,
}

/// The mutation engine of one case (see the crate docs).
#[derive(Clone, Debug)]
pub struct Mutator {
    /// The case's random source; targets with their own structure-aware steps draw from it.
    pub rng: Rng,
    mode: Mode,
}

impl Mutator {
    /// An engine drawing from `rng`.
    pub fn new(rng: Rng, mode: Mode) -> Self {
        Self { rng, mode }
    }

    /// One case: a copy of a random seed with one to four mutations applied (splices take
    /// their second input from `seeds` too).
    pub fn case(&mut self, seeds: &[Vec<u8>]) -> Vec<u8> {
        let mut data = self.rng.pick(seeds).clone();
        let n = self.rng.range(1, 4);
        for _ in 0..n {
            self.mutate(&mut data, seeds);
        }
        data
    }

    /// Applies one random mutation to `data` in place.
    pub fn mutate(&mut self, data: &mut Vec<u8>, seeds: &[Vec<u8>]) {
        if self.mode == Mode::Text && !self.rng.one_in(4) {
            self.text_step(data);
        } else {
            self.binary_step(data, seeds);
        }
    }

    fn binary_step(&mut self, data: &mut Vec<u8>, seeds: &[Vec<u8>]) {
        let r = &mut self.rng;
        match r.below(11) {
            0 if !data.is_empty() => {
                let i = r.below(data.len());
                data[i] ^= 1 << r.below(8);
            }
            1 if !data.is_empty() => {
                let i = r.below(data.len());
                let random = r.next_u64() as u8;
                data[i] = *r.pick(&[0u8, 1, 0x7f, 0x80, 0xff, random]);
            }
            2 => {
                let at = r.below(data.len() + 1);
                let n = r.range(1, 16);
                let bytes: Vec<u8> = (0..n).map(|_| r.next_u64() as u8).collect();
                data.splice(at..at, bytes);
            }
            3 if !data.is_empty() => {
                let at = r.below(data.len());
                let n = r.range(1, (data.len() - at).min(64));
                data.drain(at..at + n);
            }
            4 => data.truncate(r.below(data.len() + 1)),
            5 => {
                // Splice: a prefix of this input, then a suffix of another.
                let other = r.pick(seeds);
                let cut = r.below(data.len() + 1);
                let from = r.below(other.len() + 1);
                data.truncate(cut);
                data.extend_from_slice(&other[from..]);
            }
            6 => self.overwrite_u32(data),
            7 => self.overwrite_u64(data),
            8 => self.overwrite_float(data),
            9 if !data.is_empty() => {
                // Repeat a short range, now and then many times (amplification, nesting).
                let at = r.below(data.len());
                let n = r.range(1, (data.len() - at).min(16));
                let times = if r.one_in(16) {
                    r.range(100, 5000)
                } else {
                    r.range(1, 8)
                };
                let piece = data[at..at + n].repeat(times);
                data.splice(at..at, piece);
            }
            _ if data.len() >= 2 => {
                // Copy one range over another.
                let n = r.range(1, (data.len() / 2).min(32));
                let from = r.below(data.len() - n + 1);
                let to = r.below(data.len() - n + 1);
                data.copy_within(from..from + n, to);
            }
            _ => data.push(r.next_u64() as u8),
        }
    }

    /// An offset where `width` bytes fit, aligned to `width` half of the time (CDR and MCAP
    /// fields are aligned).
    fn field_at(&mut self, len: usize, width: usize) -> Option<usize> {
        if len < width {
            return None;
        }
        let at = self.rng.below(len - width + 1);
        Some(if self.rng.one_in(2) {
            at - at % width
        } else {
            at
        })
    }

    fn overwrite_u32(&mut self, data: &mut [u8]) {
        let Some(at) = self.field_at(data.len(), 4) else {
            return;
        };
        let v = *self.rng.pick(&BOUNDARY_U32);
        let bytes = if self.rng.one_in(4) {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        data[at..at + 4].copy_from_slice(&bytes);
    }

    fn overwrite_u64(&mut self, data: &mut [u8]) {
        let Some(at) = self.field_at(data.len(), 8) else {
            return;
        };
        let v = *self.rng.pick(&BOUNDARY_U64);
        let bytes = if self.rng.one_in(4) {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        data[at..at + 8].copy_from_slice(&bytes);
    }

    fn overwrite_float(&mut self, data: &mut [u8]) {
        if self.rng.one_in(2) {
            if let Some(at) = self.field_at(data.len(), 8) {
                let v = *self.rng.pick(&F64_BITS);
                data[at..at + 8].copy_from_slice(&v.to_le_bytes());
            }
        } else if let Some(at) = self.field_at(data.len(), 4) {
            let v = *self.rng.pick(&F32_BITS);
            data[at..at + 4].copy_from_slice(&v.to_le_bytes());
        }
    }

    fn text_step(&mut self, data: &mut Vec<u8>) {
        let r = &mut self.rng;
        match r.below(6) {
            0 => {
                // Replace a number (a run of digits, with its sign) by a boundary one: the
                // first digit at or after a random position, else insert one there.
                let value = r.pick(&NUMBERS).as_bytes().to_vec();
                let from = r.below(data.len() + 1);
                let found = data[from..]
                    .iter()
                    .position(u8::is_ascii_digit)
                    .map(|i| from + i)
                    .or_else(|| data.iter().position(u8::is_ascii_digit));
                let Some(mut start) = found else {
                    let at = char_boundary(data, from);
                    data.splice(at..at, value);
                    return;
                };
                let mut end = start;
                while start > 0 && matches!(data[start - 1], b'0'..=b'9' | b'.' | b'-' | b'+') {
                    start -= 1;
                }
                while end < data.len() && matches!(data[end], b'0'..=b'9' | b'.' | b'e' | b'E') {
                    end += 1;
                }
                data.splice(start..end, value);
            }
            1 => {
                let at = char_boundary(data, r.below(data.len() + 1));
                let token = r.pick(&TOKENS).as_bytes().to_vec();
                data.splice(at..at, token);
            }
            2 | 3 => {
                let lines = line_starts(data);
                let i = r.below(lines.len());
                let (start, end) = (lines[i], lines.get(i + 1).copied().unwrap_or(data.len()));
                match r.below(3) {
                    0 => {
                        data.drain(start..end);
                    }
                    1 => {
                        let line = data[start..end].to_vec();
                        let times = if r.one_in(16) { r.range(50, 2000) } else { 1 };
                        // At most 64 KiB of copies: big enough for any amplification.
                        let times = times.min((64 << 10) / line.len().max(1)).max(1);
                        let mut piece = Vec::new();
                        for _ in 0..times {
                            piece.extend_from_slice(&line);
                            if !line.ends_with(b"\n") {
                                piece.push(b'\n');
                            }
                        }
                        data.splice(end..end, piece);
                    }
                    _ => {
                        // Move the line elsewhere.
                        let line: Vec<u8> = data.drain(start..end).collect();
                        let at = line_starts(data)[r.below(line_starts(data).len())];
                        data.splice(at..at, line);
                    }
                }
            }
            4 => {
                // Deep nesting: many openers (unbalanced or balanced).
                let at = char_boundary(data, r.below(data.len() + 1));
                let (open, close) = *r.pick(&[
                    ("[", "]"),
                    ("{", "}"),
                    ("- ", ""),
                    ("$(var ", ")"),
                    ("a:\n ", ""),
                ]);
                // Now and then deep enough to overflow a recursive parser's stack.
                let depth = if r.one_in(4) {
                    r.range(8_000, 20_000)
                } else {
                    r.range(64, 1_000)
                };
                let mut piece = open.repeat(depth);
                if r.one_in(2) {
                    piece.push_str(&close.repeat(depth));
                }
                data.splice(at..at, piece.into_bytes());
            }
            _ => {
                // Change indentation of a line (YAML structure).
                let lines = line_starts(data);
                let at = lines[r.below(lines.len())];
                if r.one_in(2) {
                    data.splice(at..at, b"  ".iter().copied());
                } else if data.get(at) == Some(&b' ') {
                    data.remove(at);
                }
            }
        }
    }
}

/// The nearest position at or before `at` that starts a UTF-8 character.
fn char_boundary(data: &[u8], mut at: usize) -> usize {
    while at > 0 && at < data.len() && (data[at] & 0xc0) == 0x80 {
        at -= 1;
    }
    at
}

/// Offsets where lines start (always at least `[0]`).
fn line_starts(data: &[u8]) -> Vec<usize> {
    let mut out = vec![0];
    out.extend(
        data.iter()
            .enumerate()
            .filter(|(i, &b)| b == b'\n' && i + 1 < data.len())
            .map(|(i, _)| i + 1),
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_mutating() {
        let seeds = vec![b"{\"a\": [1, 2.5, 3]}\n".to_vec(), vec![0u8; 64]];
        for mode in [Mode::Binary, Mode::Text] {
            let run = |seed| {
                let mut m = Mutator::new(Rng::new(seed), mode);
                (0..200).map(|_| m.case(&seeds)).collect::<Vec<_>>()
            };
            let (a, b) = (run(3), run(3));
            assert_eq!(a, b, "{mode:?}: the same seed gives the same cases");
            let changed = a.iter().filter(|c| !seeds.contains(c)).count();
            // A few text steps are no-ops (unindenting a line that has no indent).
            assert!(
                changed > 180,
                "{mode:?}: only {changed} of 200 cases changed"
            );
        }
    }

    #[test]
    fn boundary_fields_land_in_cases() {
        let seeds = vec![vec![0x11u8; 32]];
        let mut m = Mutator::new(Rng::new(1), Mode::Binary);
        let max = 0xffff_ffffu32.to_le_bytes();
        let hit = (0..2000)
            .map(|_| m.case(&seeds))
            .any(|c| c.windows(4).any(|w| w == max));
        assert!(hit, "no case wrote 0xffffffff into a field");
    }
}
