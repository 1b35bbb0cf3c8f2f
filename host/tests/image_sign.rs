//! `vlca image keygen / sign / verify` end to end through the binary, and the signature
//! checked by embassy-boot's own verification (`FirmwareUpdater::verify_and_mark_updated`),
//! so the tool and the bootloader agree on what is signed.

mod common;

use common::elf_with;
use std::path::{Path, PathBuf};
use std::process::Command;

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};

/// Exit codes of `vlca` (`vlca_host::error::exit`).
const CHECK: i32 = 7;
const FILE: i32 = 4;

fn vlca(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vlca"))
        .args(args)
        .output()
        .expect("run vlca");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlca-image-sign-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A sealed G474 image ELF, linked for the ACTIVE partition.
fn sealed_image(path: &Path) -> Vec<u8> {
    let chip = ChipId::Stm32g474re;
    let map = chip.memory_map();
    let mut img: Vec<u8> = (0..4096u32).map(|i| (i * 7 % 253) as u8).collect();
    img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(
        &Header::unsealed(chip, vlca_protocol::PROTOCOL_HASH as u64, [1, 2, 3]).to_bytes(),
    );
    let mut elf = elf_with(map.flash_origin, &img);
    vlca_image::elf::seal_elf(&mut elf, map.flash_origin, map.flash_len, map.fill).unwrap();
    std::fs::write(path, &elf).unwrap();
    elf
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn keygen_sign_verify_round_trip_and_refusals() {
    let d = dir("cli");
    let keys = d.join("keys");
    let (code, out, err) = vlca(&["image", "keygen", "--out", s(&keys)]);
    assert_eq!(code, 0, "{out}{err}");
    let sec = keys.join("update-key.sec");
    let public = keys.join("update-key.pub");
    assert_eq!(std::fs::read(&sec).unwrap().len(), 32);
    assert_eq!(std::fs::read(&public).unwrap().len(), 32);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&sec).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "the secret key is owner-only: {mode:o}");
    }
    // A second keygen into the same place never overwrites the key.
    let (code, _, err) = vlca(&["image", "keygen", "--out", s(&keys)]);
    assert_eq!(code, FILE, "{err}");
    assert!(err.contains("exists already"), "{err}");

    let image = d.join("app.elf");
    let elf = sealed_image(&image);
    let sig = d.join("app.sig");
    let (code, out, err) = vlca(&["image", "sign", s(&image), "--key", s(&sec), "-o", s(&sig)]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(std::fs::read(&sig).unwrap().len(), 64);
    let verify = |img: &Path, key: &Path| {
        vlca(&["image", "verify", s(img), "--pub", s(key), "--sig", s(&sig)])
    };
    let (code, out, err) = verify(&image, &public);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("signature ok"), "{out}");

    // One changed byte inside the sealed image: refused. Sealing the change again (so the
    // CRC passes) is still refused by the signature.
    let mut tampered = elf.clone();
    let at = tampered.len() - 100;
    tampered[at] ^= 0x01;
    let map = ChipId::Stm32g474re.memory_map();
    vlca_image::elf::seal_elf(&mut tampered, map.flash_origin, map.flash_len, map.fill).unwrap();
    let bad = d.join("tampered.elf");
    std::fs::write(&bad, &tampered).unwrap();
    let (code, _, err) = verify(&bad, &public);
    assert_eq!(code, CHECK, "{err}");
    assert!(err.contains("signature does not match"), "{err}");

    // Another key pair's public key: refused.
    let other = d.join("other");
    assert_eq!(vlca(&["image", "keygen", "--out", s(&other)]).0, 0);
    let (code, _, err) = verify(&image, &other.join("update-key.pub"));
    assert_eq!(code, CHECK, "{err}");
    assert!(err.contains("signature does not match"), "{err}");

    // A missing key file: a file error that names the file.
    let missing = d.join("nowhere.sec");
    let (code, _, err) = vlca(&[
        "image",
        "sign",
        s(&image),
        "--key",
        s(&missing),
        "-o",
        s(&d.join("x.sig")),
    ]);
    assert_eq!(code, FILE, "{err}");
    assert!(err.contains("nowhere.sec"), "{err}");
    // A key file of the wrong length: a file error that says so.
    let short = d.join("short.sec");
    std::fs::write(&short, [0u8; 31]).unwrap();
    let (code, _, err) = vlca(&[
        "image",
        "sign",
        s(&image),
        "--key",
        s(&short),
        "-o",
        s(&d.join("y.sig")),
    ]);
    assert_eq!(code, FILE, "{err}");
    assert!(err.contains("31 bytes, expected 32"), "{err}");
    // An unsealed image is not signed.
    let mut unsealed = elf_with(map.flash_origin, &vec![0u8; 2048]);
    unsealed[0x100 + HEADER_OFFSET..0x100 + HEADER_OFFSET + HEADER_LEN]
        .copy_from_slice(&Header::unsealed(ChipId::Stm32g474re, 0, [0, 0, 1]).to_bytes());
    let u = d.join("unsealed.elf");
    std::fs::write(&u, &unsealed).unwrap();
    let (code, _, err) = vlca(&[
        "image",
        "sign",
        s(&u),
        "--key",
        s(&sec),
        "-o",
        s(&d.join("z.sig")),
    ]);
    assert_eq!(code, CHECK, "{err}");
    assert!(err.contains("seal it first"), "{err}");
}

/// A RAM flash with the STM32G4's geometry: 8-byte writes, 4 KiB pages, erased to 0xFF.
struct RamFlash<const N: usize>(Box<[u8; N]>);

#[derive(Debug)]
struct RamFlashError;

impl NorFlashError for RamFlashError {
    fn kind(&self) -> NorFlashErrorKind {
        NorFlashErrorKind::Other
    }
}

impl<const N: usize> ErrorType for RamFlash<N> {
    type Error = RamFlashError;
}

impl<const N: usize> ReadNorFlash for RamFlash<N> {
    const READ_SIZE: usize = 1;
    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), RamFlashError> {
        let o = offset as usize;
        bytes.copy_from_slice(self.0.get(o..o + bytes.len()).ok_or(RamFlashError)?);
        Ok(())
    }
    fn capacity(&self) -> usize {
        N
    }
}

impl<const N: usize> NorFlash for RamFlash<N> {
    const WRITE_SIZE: usize = 8;
    const ERASE_SIZE: usize = 4096;
    fn erase(&mut self, from: u32, to: u32) -> Result<(), RamFlashError> {
        self.0
            .get_mut(from as usize..to as usize)
            .ok_or(RamFlashError)?
            .fill(0xFF);
        Ok(())
    }
    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), RamFlashError> {
        let o = offset as usize;
        self.0
            .get_mut(o..o + bytes.len())
            .ok_or(RamFlashError)?
            .copy_from_slice(bytes);
        Ok(())
    }
}

#[test]
fn embassy_boot_accepts_what_the_tool_signs_and_nothing_else() {
    use embassy_boot::{BlockingFirmwareUpdater, FirmwareUpdaterConfig, FirmwareUpdaterError};
    let d = dir("embassy");
    let image = d.join("app.elf");
    sealed_image(&image);
    let (_, update) = vlca_host::image_sign::update_bytes(&image).unwrap();
    let key = ed25519_dalek::SigningKey::from_bytes(&[42; 32]);
    let sig = vlca_host::image_sign::sign(&update, &key).to_bytes();
    let public = key.verifying_key().to_bytes();

    let check = |dfu_bytes: &[u8], public: &[u8; 32]| {
        let mut dfu = RamFlash::<{ 16 * 4096 }>(Box::new([0xFF; 16 * 4096]));
        dfu.0[..dfu_bytes.len()].copy_from_slice(dfu_bytes);
        let state = RamFlash::<4096>(Box::new([0xFF; 4096]));
        let mut aligned = [0u8; 8];
        let mut updater =
            BlockingFirmwareUpdater::new(FirmwareUpdaterConfig { dfu, state }, &mut aligned);
        updater.verify_and_mark_updated(public, &sig, dfu_bytes.len() as u32)
    };
    // The DFU partition holds the update bytes: embassy-boot verifies and marks the swap.
    check(&update, &public).expect("embassy-boot verifies the tool's signature");
    // One changed byte, or another key: embassy-boot refuses and marks nothing.
    let mut t = update.clone();
    t[HEADER_OFFSET + HEADER_LEN + 5] ^= 0x80;
    assert!(matches!(
        check(&t, &public),
        Err(FirmwareUpdaterError::Signature(_))
    ));
    let other = ed25519_dalek::SigningKey::from_bytes(&[43; 32])
        .verifying_key()
        .to_bytes();
    assert!(matches!(
        check(&update, &other),
        Err(FirmwareUpdaterError::Signature(_))
    ));
}
