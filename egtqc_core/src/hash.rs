//! FNV-1a 64: the one non-cryptographic hash of the project, for checksums that catch a torn
//! or edited file (a checkpoint's tensor files) and fingerprints that tell two inputs apart
//! (a run's effective run file, [`crate::run_config::RunConfig::file_hash`]).
//!
//! FNV-1a is tiny, dependency-free and stable across Rust releases and platforms, unlike
//! `std`'s `DefaultHasher`, whose output may change between releases: what it writes into
//! files must read back the same years later. It is no defence against a deliberate
//! collision, and nothing here needs one.
//!
//! The checkpoint module still has its own copy of the same function (`fnv1a` in
//! `checkpoint/layout.rs`, formerly `checkpoint.rs`; it predates this module): [`fnv1a_hex`]
//! gives the same text, so it can switch to this one without changing a byte of any
//! checkpoint.

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// [`fnv1a`] as 16 lower-case hex digits, the form checkpoints and run summaries record.
pub fn fnv1a_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_vectors() {
        // From the FNV reference test suite (isthe.com/chongo/tech/comp/fnv).
        assert_eq!(fnv1a_hex(b""), "cbf29ce484222325");
        assert_eq!(fnv1a_hex(b"a"), "af63dc4c8601ec8c");
        assert_eq!(fnv1a_hex(b"foobar"), "85944171f73967e8");
        assert_eq!(fnv1a_hex(b"a").len(), 16);
    }
}
