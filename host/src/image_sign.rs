//! Signed firmware images: Ed25519 keys, and the signature embassy-boot checks.
//!
//! What is signed is what the bootloader swaps in: the image's flash contents from the
//! application's start (the ACTIVE partition, [`vlca_image::ChipId::memory_map`]) for the
//! sealed length in its header. embassy-boot's `FirmwareUpdater::verify_and_mark_updated`
//! hashes the DFU partition's first `update_len` bytes with SHA-512 and verifies the
//! signature over that 64-byte digest as the message (plain Ed25519, not Ed25519ph), so
//! [`sign`] signs exactly that digest. Keys are files of 32 raw bytes: the secret seed
//! (`update-key.sec`) and the public key (`update-key.pub`, which the bootloader crates build
//! in from `firmware/boards/keys/update-key.pub`). docs/flashing.md, "Update keys", has the
//! key handling and the rotation.

use std::path::{Path, PathBuf};

use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};
use sha2::{Digest, Sha512};
use vlca_image::{ChipId, Header, ImageError};

/// File name of the secret key [`keygen`] writes.
pub const SECRET_KEY_FILE: &str = "update-key.sec";
/// File name of the public key [`keygen`] writes.
pub const PUBLIC_KEY_FILE: &str = "update-key.pub";
/// Bytes of a signature file.
pub const SIGNATURE_LEN: usize = 64;

/// Why a key, an image or a signature was refused.
#[derive(Debug, thiserror::Error)]
pub enum SignError {
    /// A file could not be read or written.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A key file exists already; [`keygen`] never overwrites one.
    #[error("{}: exists already; keygen never overwrites a key (move it away first)", .0.display())]
    Exists(PathBuf),
    /// A key or signature file has the wrong length or is not a valid key.
    #[error("{}: not {what}: {reason}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What it should hold.
        what: &'static str,
        /// Why it does not.
        reason: String,
    },
    /// The ELF holds no valid, sealed vlca image.
    #[error("{}: {reason}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The signature does not match the image and the public key (a changed byte, another
    /// key, or another image).
    #[error("signature does not match: the image was changed, or signed with another key")]
    BadSignature,
}

impl SignError {
    /// True for a failed check (a bad image or signature), false for a file problem.
    pub fn is_check(&self) -> bool {
        matches!(self, SignError::Image { .. } | SignError::BadSignature)
    }
}

/// The two files [`keygen`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KeyFiles {
    /// The secret seed, 32 bytes, owner-only permissions.
    pub secret: PathBuf,
    /// The public key, 32 bytes.
    pub public: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SignError + '_ {
    move |cause| SignError::Io {
        path: path.to_path_buf(),
        cause,
    }
}

/// Creates a key pair in `dir` (made if missing): [`SECRET_KEY_FILE`] readable by its owner
/// only, and [`PUBLIC_KEY_FILE`]. Refuses to overwrite either.
pub fn keygen(dir: &Path) -> Result<KeyFiles, SignError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let files = KeyFiles {
        secret: dir.join(SECRET_KEY_FILE),
        public: dir.join(PUBLIC_KEY_FILE),
    };
    for p in [&files.secret, &files.public] {
        if p.exists() {
            return Err(SignError::Exists(p.clone()));
        }
    }
    let key = SigningKey::generate(&mut rand_core::OsRng);
    write_new(&files.secret, &key.to_bytes(), true)?;
    write_new(&files.public, key.verifying_key().as_bytes(), false)?;
    Ok(files)
}

/// Writes a file that must not exist yet; `secret` makes it owner-only (0600) from creation.
fn write_new(path: &Path, bytes: &[u8], secret: bool) -> Result<(), SignError> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(if secret { 0o600 } else { 0o644 });
    }
    #[cfg(not(unix))]
    let _ = secret;
    let mut f = o.open(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))
}

fn read_exact<const N: usize>(path: &Path, what: &'static str) -> Result<[u8; N], SignError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    <[u8; N]>::try_from(bytes.as_slice()).map_err(|_| SignError::BadFile {
        path: path.to_path_buf(),
        what,
        reason: format!("{} bytes, expected {N}", bytes.len()),
    })
}

/// Reads a secret key file (32 raw bytes).
pub fn read_secret_key(path: &Path) -> Result<SigningKey, SignError> {
    Ok(SigningKey::from_bytes(&read_exact::<32>(
        path,
        "an Ed25519 secret key",
    )?))
}

/// Reads a public key file (32 raw bytes, a valid curve point).
pub fn read_public_key(path: &Path) -> Result<VerifyingKey, SignError> {
    let bytes = read_exact::<32>(path, "an Ed25519 public key")?;
    VerifyingKey::from_bytes(&bytes).map_err(|e| SignError::BadFile {
        path: path.to_path_buf(),
        what: "an Ed25519 public key",
        reason: e.to_string(),
    })
}

/// Reads a signature file (64 raw bytes).
pub fn read_signature(path: &Path) -> Result<Signature, SignError> {
    Ok(Signature::from_bytes(&read_exact::<SIGNATURE_LEN>(
        path,
        "an Ed25519 signature",
    )?))
}

/// The bytes the bootloader receives from a sealed image ELF: its flash contents from the
/// application's start for the header's sealed length, after the header and CRC check.
pub fn update_bytes(path: &Path) -> Result<(Header, Vec<u8>), SignError> {
    let elf = std::fs::read(path).map_err(io(path))?;
    let bad = |reason: String| SignError::Image {
        path: path.to_path_buf(),
        reason,
    };
    for chip in ChipId::ALL {
        let map = chip.memory_map();
        let at = map.flash_origin + vlca_image::HEADER_OFFSET as u32;
        match vlca_image::elf::file_offset_of(&elf, at) {
            Ok(Some(_)) => {}
            Ok(None) => continue,
            Err(e) => return Err(bad(e.to_string())),
        }
        let flat = vlca_image::elf::flat_image(&elf, map.flash_origin, map.flash_len, map.fill)
            .map_err(|e| bad(e.to_string()))?;
        let header = vlca_image::header_of(&flat).map_err(|e| bad(e.to_string()))?;
        if header.chip != chip {
            return Err(bad(format!(
                "a {} header at the {chip} application's start: linked for the wrong place",
                header.chip
            )));
        }
        if !header.is_sealed() {
            return Err(bad(format!("{}; seal it first", ImageError::Unsealed)));
        }
        vlca_image::verify(&flat, Some(chip), header.protocol_hash)
            .map_err(|e| bad(e.to_string()))?;
        // Every byte the ELF would put in flash lies inside the sealed (and so signed) length.
        vlca_image::elf::check_in_flash(&elf, map.flash_origin, header.image_len)
            .map_err(|e| bad(format!("{e} (outside the sealed length)")))?;
        let mut flat = flat;
        flat.truncate(header.image_len as usize);
        return Ok((header, flat));
    }
    Err(bad("no vlca image header at any application start".into()))
}

/// SHA-512 of the update bytes: the message embassy-boot's verification signs.
pub fn digest(update: &[u8]) -> [u8; 64] {
    Sha512::digest(update).into()
}

/// Signs the update bytes the way embassy-boot verifies them.
pub fn sign(update: &[u8], key: &SigningKey) -> Signature {
    key.sign(&digest(update))
}

/// Checks a signature over the update bytes. Strict verification: it also refuses weak
/// (small-order) public keys and non-canonical signatures, so whatever it accepts, the
/// bootloader's verification accepts too.
pub fn verify(update: &[u8], key: &VerifyingKey, signature: &Signature) -> Result<(), SignError> {
    key.verify_strict(&digest(update), signature)
        .map_err(|_| SignError::BadSignature)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signature_covers_every_byte_and_only_its_key() {
        let key = SigningKey::from_bytes(&[7; 32]);
        let other = SigningKey::from_bytes(&[8; 32]);
        let image: Vec<u8> = (0..2048u32).map(|i| (i * 31 % 251) as u8).collect();
        let sig = sign(&image, &key);
        verify(&image, &key.verifying_key(), &sig).expect("round trip");
        for at in [0, 1, 1023, 2047] {
            let mut t = image.clone();
            t[at] ^= 0x01;
            assert!(matches!(
                verify(&t, &key.verifying_key(), &sig),
                Err(SignError::BadSignature)
            ));
        }
        assert!(matches!(
            verify(&image, &other.verifying_key(), &sig),
            Err(SignError::BadSignature)
        ));
        // A truncated image is another message.
        assert!(verify(&image[..2047], &key.verifying_key(), &sig).is_err());
    }
}
