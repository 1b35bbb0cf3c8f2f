//! [`FwVersion`] from the crate version Cargo gives at compile time, for the firmware and the
//! board images that report it.

use crate::types::FwVersion;

impl FwVersion {
    /// The version from its three decimal parts, as `env!("CARGO_PKG_VERSION_MAJOR")` and the
    /// like give them: digits are read, anything else is skipped, a part above 255 saturates.
    pub const fn from_cargo(major: &str, minor: &str, patch: &str) -> Self {
        Self {
            major: parse_u8(major),
            minor: parse_u8(minor),
            patch: parse_u8(patch),
        }
    }
}

const fn parse_u8(s: &str) -> u8 {
    let mut rest = s.as_bytes();
    let mut v: u32 = 0;
    while let [d, tail @ ..] = rest {
        if d.is_ascii_digit() {
            v = v * 10 + (*d - b'0') as u32;
        }
        if v > 255 {
            return 255;
        }
        rest = tail;
    }
    v as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_parse_and_saturate() {
        let v = FwVersion::from_cargo("0", "12", "255");
        assert_eq!((v.major, v.minor, v.patch), (0, 12, 255));
        assert_eq!(FwVersion::from_cargo("256", "1x", "").major, 255);
        assert_eq!(FwVersion::from_cargo("1", "1x", "").minor, 1);
        assert_eq!(FwVersion::from_cargo("1", "1x", "").patch, 0);
        assert_eq!(FwVersion::from_cargo("99999999999", "0", "0").major, 255);
    }
}
