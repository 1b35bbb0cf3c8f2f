//! FNV-1a, 32 bit: the one hash of the project, `const` so that [`crate::PROTOCOL_HASH`] is
//! computed at compile time, and used by the firmware for its heartbeat instance nonce.
//!
//! Written here rather than taken from a crate: it is four lines, and it must be a `const fn`
//! in a `no_std` crate (the `fnv` crate's hasher is neither).
//!
//! ```
//! use vlca_protocol::fnv::{fnv_bytes, FNV_OFFSET};
//! // The published test vectors of FNV-1a 32.
//! assert_eq!(fnv_bytes(FNV_OFFSET, b""), 0x811c_9dc5);
//! assert_eq!(fnv_bytes(FNV_OFFSET, b"a"), 0xe40c_292c);
//! assert_eq!(fnv_bytes(FNV_OFFSET, b"foobar"), 0xbf9c_f968);
//! ```

/// The FNV-1a 32 offset basis: the hash of nothing.
pub const FNV_OFFSET: u32 = 0x811c_9dc5;
/// The FNV 32-bit prime.
pub const FNV_PRIME: u32 = 0x0100_0193;

/// `h` extended by the bytes `b`.
pub const fn fnv_bytes(mut h: u32, b: &[u8]) -> u32 {
    let mut i = 0;
    while i < b.len() {
        h ^= b[i] as u32;
        h = h.wrapping_mul(FNV_PRIME);
        i += 1;
    }
    h
}

/// `h` extended by `v` as 4 little-endian bytes.
pub const fn fnv_u32(h: u32, v: u32) -> u32 {
    fnv_bytes(h, &v.to_le_bytes())
}

/// `h` extended by the length of `s` (as [`fnv_u32`]), then its bytes.
pub const fn fnv_str(h: u32, s: &str) -> u32 {
    // The length separates adjacent strings ("ab","c" != "a","bc").
    fnv_bytes(fnv_u32(h, s.len() as u32), s.as_bytes())
}

/// `h` extended by the number of `names`, then each name as [`fnv_str`].
pub const fn fnv_names(mut h: u32, names: &[&str]) -> u32 {
    h = fnv_u32(h, names.len() as u32);
    let mut i = 0;
    while i < names.len() {
        h = fnv_str(h, names[i]);
        i += 1;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_are_length_prefixed() {
        let ab_c = fnv_str(fnv_str(FNV_OFFSET, "ab"), "c");
        let a_bc = fnv_str(fnv_str(FNV_OFFSET, "a"), "bc");
        assert_ne!(ab_c, a_bc);
        assert_eq!(
            fnv_names(FNV_OFFSET, &["ab", "c"]),
            fnv_str(fnv_str(fnv_u32(FNV_OFFSET, 2), "ab"), "c")
        );
    }
}
