//! `vlca flash`: check a firmware image's header, then flash it with probe-rs.
//!
//! The checks run before anything touches the probe:
//! - the ELF's flash contents carry a vlca image header (`vlca-image`) at its fixed offset;
//! - the header names the chip asked for (`--chip`, optional) and a chip probe-rs can flash;
//! - the protocol hash matches the one this host speaks (`vlca_protocol`), so that a host and a
//!   node never disagree on the wire format;
//! - the image is sealed (length and CRC patched in) and its CRC matches. `--seal` seals an
//!   unsealed image (a plain `cargo build` output) into a copy first.
//!
//! Then it runs `probe-rs download --chip <chip> <elf>` and `probe-rs reset --chip <chip>`.
//! A missing probe-rs or a missing probe gives a typed error with the fix.

use std::path::{Path, PathBuf};
use std::process::Command;
use vlca_image::elf::ElfError;
use vlca_image::{ChipId, Header, ImageError};

/// Arguments of `vlca flash`.
#[derive(Clone, Debug, Default, PartialEq, Eq, clap::Args)]
pub struct FlashArgs {
    /// The firmware ELF (for example the output of `cargo build --release` in a board crate).
    pub elf: PathBuf,
    /// The chip the board carries (stm32g431cb, stm32g474re); refused if the image differs.
    #[arg(long)]
    pub chip: Option<String>,
    /// Seal an unsealed image (write length and CRC into a copy next to it) before flashing.
    #[arg(long)]
    pub seal: bool,
    /// Select one probe (probe-rs `--probe VID:PID[:SERIAL]`) when several are attached.
    #[arg(long)]
    pub probe: Option<String>,
    /// Check the image and print the probe-rs commands without running them.
    #[arg(long)]
    pub dry_run: bool,
}

/// Why `vlca flash` refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum FlashError {
    /// The ELF file could not be read or written.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error (in the message, not chained, so it prints once).
        cause: std::io::Error,
    },
    /// The file is not a usable ELF image.
    #[error("{path}: {cause}")]
    Elf {
        /// The file.
        path: PathBuf,
        /// The error.
        cause: ElfError,
    },
    /// The header check failed.
    #[error("{path}: refusing to flash: {cause}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The error.
        cause: ImageError,
    },
    /// The image is not sealed and `--seal` was not given.
    #[error("{0}: image is not sealed (no length and CRC); rerun with --seal to seal a copy")]
    Unsealed(PathBuf),
    /// `--chip` names no known chip.
    #[error("unknown chip {0:?}; known: stm32g431cb, stm32g474re, mps2-an386")]
    UnknownChip(String),
    /// The image is for a chip probe-rs cannot flash (the QEMU target).
    #[error("the image is for {0}, which runs in QEMU, not on a probe (see docs/flashing.md)")]
    NotFlashable(ChipId),
    /// probe-rs is not installed.
    #[error(
        "probe-rs not found (looked for {0:?}). Install it with \
         `cargo install probe-rs-tools --locked` (about 10 minutes), or set VLCA_PROBE_RS to its path"
    )]
    ProbeRsMissing(String),
    /// probe-rs found no probe.
    #[error(
        "no debug probe found: connect the board's ST-LINK over USB (B-G431B-ESC1: the detachable \
         daughterboard; NUCLEO: CN1), check `probe-rs list`, and on Linux install the probe-rs udev rules"
    )]
    NoProbe,
    /// probe-rs ran and failed.
    #[error("probe-rs {step} failed ({status}): {output}")]
    ProbeRs {
        /// Which command.
        step: &'static str,
        /// Its exit status.
        status: std::process::ExitStatus,
        /// What it printed.
        output: String,
    },
}

/// What a successful (or dry) run did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FlashReport {
    /// The checked header.
    pub header: Header,
    /// The file handed to probe-rs (the sealed copy when `--seal` sealed one).
    pub flashed: PathBuf,
    /// The probe-rs command lines, in order.
    pub commands: Vec<Vec<String>>,
}

/// The protocol hash this host speaks, as image headers store it (u64, zero-extended).
pub const PROTOCOL_HASH: u64 = vlca_protocol::PROTOCOL_HASH as u64;

/// Flash origin and erased-flash value of each chip ([`ChipId::memory_map`]).
fn flash_map(chip: ChipId) -> (u32, u8) {
    let map = chip.memory_map();
    (map.flash_origin, map.fill)
}

/// Reads the header from the flash contents of an ELF file, trying each chip's flash origin.
fn header_from_elf(elf: &[u8]) -> Result<(Header, ChipId), ElfError> {
    let mut last = ElfError::NoFlashSegments;
    for chip in [ChipId::Stm32g431cb, ChipId::Mps2An386] {
        let (origin, fill) = flash_map(chip);
        let size = ChipId::Stm32g474re.flash_bytes().max(chip.flash_bytes());
        match vlca_image::elf::flat_image(elf, origin, size, fill) {
            Ok(flat) => match vlca_image::header_of(&flat) {
                Ok(h) => return Ok((h, chip)),
                Err(e) => last = ElfError::Image(e),
            },
            Err(e) => last = e,
        }
    }
    Err(last)
}

/// Checks an image; seals a copy when asked. Returns the header and the file to flash.
pub fn check(args: &FlashArgs) -> Result<(Header, PathBuf), FlashError> {
    let path = args.elf.clone();
    let io = |cause| FlashError::Io {
        path: path.clone(),
        cause,
    };
    let elf_err = |cause| FlashError::Elf {
        path: path.clone(),
        cause,
    };
    let img_err = |cause| FlashError::Image {
        path: path.clone(),
        cause,
    };
    let mut elf = std::fs::read(&path).map_err(io)?;
    let (header, _) = header_from_elf(&elf).map_err(elf_err)?;
    if let Some(name) = &args.chip {
        let expected =
            ChipId::from_name(name).ok_or_else(|| FlashError::UnknownChip(name.clone()))?;
        if expected != header.chip {
            return Err(img_err(ImageError::WrongChip {
                expected,
                found: header.chip,
            }));
        }
    }
    if header.chip.probe_rs_chip().is_none() {
        return Err(FlashError::NotFlashable(header.chip));
    }
    if header.protocol_hash != PROTOCOL_HASH {
        return Err(img_err(ImageError::WrongProtocol {
            expected: PROTOCOL_HASH,
            found: header.protocol_hash,
        }));
    }
    let (origin, fill) = flash_map(header.chip);
    let size = header.chip.flash_bytes();
    let mut target = path.clone();
    if !header.is_sealed() {
        if !args.seal {
            return Err(FlashError::Unsealed(path));
        }
        vlca_image::elf::seal_elf(&mut elf, origin, size, fill).map_err(elf_err)?;
        target = sealed_path(&path);
        std::fs::write(&target, &elf).map_err(|cause| FlashError::Io {
            path: target.clone(),
            cause,
        })?;
    }
    let flat = vlca_image::elf::flat_image(&elf, origin, size, fill).map_err(elf_err)?;
    let header = vlca_image::verify(&flat, Some(header.chip), PROTOCOL_HASH).map_err(img_err)?;
    Ok((header, target))
}

/// `<name>.sealed.elf` next to the input.
fn sealed_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    path.with_file_name(format!("{stem}.sealed.elf"))
}

/// The probe-rs executable: `$VLCA_PROBE_RS`, else `probe-rs` on `PATH`.
fn probe_rs() -> Result<PathBuf, FlashError> {
    if let Some(p) = std::env::var_os("VLCA_PROBE_RS") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(FlashError::ProbeRsMissing(p.display().to_string()))
        };
    }
    std::env::var_os("PATH")
        .into_iter()
        .flat_map(|paths| std::env::split_paths(&paths).collect::<Vec<_>>())
        .map(|dir| dir.join("probe-rs"))
        .find(|p| p.is_file())
        .ok_or_else(|| FlashError::ProbeRsMissing("probe-rs on PATH".into()))
}

fn commands(args: &FlashArgs, chip: &str, file: &Path) -> Vec<Vec<String>> {
    let probe: Vec<String> = args
        .probe
        .iter()
        .flat_map(|p| ["--probe".to_string(), p.clone()])
        .collect();
    let mut download = vec!["download".into(), "--chip".into(), chip.into()];
    download.extend(probe.iter().cloned());
    download.push(file.display().to_string());
    let mut reset = vec!["reset".into(), "--chip".into(), chip.into()];
    reset.extend(probe);
    vec![download, reset]
}

/// Checks the image, then flashes it and resets the chip (unless `--dry-run`).
pub fn run(args: &FlashArgs) -> Result<FlashReport, FlashError> {
    let (header, flashed) = check(args)?;
    let chip = header
        .chip
        .probe_rs_chip()
        .ok_or(FlashError::NotFlashable(header.chip))?;
    let commands = commands(args, chip, &flashed);
    if !args.dry_run {
        let exe = probe_rs()?;
        for (cmd, step) in commands.iter().zip(["download", "reset"]) {
            let out = Command::new(&exe)
                .args(cmd)
                .output()
                .map_err(|cause| FlashError::Io {
                    path: exe.clone(),
                    cause,
                })?;
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            if text.contains("No connected probes") || text.contains("no probe was found") {
                return Err(FlashError::NoProbe);
            }
            if !out.status.success() {
                return Err(FlashError::ProbeRs {
                    step,
                    status: out.status,
                    output: text.trim().to_string(),
                });
            }
        }
    }
    Ok(FlashReport {
        header,
        flashed,
        commands,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_image::{HEADER_LEN, HEADER_OFFSET};

    /// A minimal ELF32 with one loadable segment at `origin` holding `image`.
    fn elf_with(origin: u32, image: &[u8]) -> Vec<u8> {
        let mut e = vec![0u8; 0x100];
        e[..4].copy_from_slice(b"\x7fELF");
        e[4] = 1; // 32 bit
        e[5] = 1; // little endian
        e[28..32].copy_from_slice(&52u32.to_le_bytes()); // phoff
        e[42..44].copy_from_slice(&32u16.to_le_bytes()); // phentsize
        e[44..46].copy_from_slice(&1u16.to_le_bytes()); // phnum
        let ph = 52;
        e[ph..ph + 4].copy_from_slice(&1u32.to_le_bytes()); // PT_LOAD
        e[ph + 4..ph + 8].copy_from_slice(&0x100u32.to_le_bytes()); // offset
        e[ph + 8..ph + 12].copy_from_slice(&origin.to_le_bytes()); // vaddr
        e[ph + 12..ph + 16].copy_from_slice(&origin.to_le_bytes()); // paddr
        e[ph + 16..ph + 20].copy_from_slice(&(image.len() as u32).to_le_bytes());
        e[ph + 20..ph + 24].copy_from_slice(&(image.len() as u32).to_le_bytes());
        e.extend_from_slice(image);
        e
    }

    fn image(chip: ChipId, hash: u64) -> Vec<u8> {
        let mut img = vec![0x5Au8; 4096];
        img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN]
            .copy_from_slice(&Header::unsealed(chip, hash, [0, 1, 0]).to_bytes());
        img
    }

    fn write(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vlca-flash-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn args(elf: PathBuf) -> FlashArgs {
        FlashArgs {
            elf,
            dry_run: true,
            ..Default::default()
        }
    }

    #[test]
    fn unsealed_needs_seal_then_passes() {
        let p = write(
            "g431.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g431cb, PROTOCOL_HASH)),
        );
        assert!(matches!(
            run(&args(p.clone())),
            Err(FlashError::Unsealed(_))
        ));
        let mut a = args(p);
        a.seal = true;
        a.chip = Some("stm32g431cb".into());
        let r = run(&a).unwrap();
        assert!(r.header.is_sealed());
        assert_eq!(r.commands[0][..3], ["download", "--chip", "STM32G431CBUx"]);
        // The sealed copy passes without --seal.
        let again = run(&args(r.flashed.clone())).unwrap();
        assert_eq!(again.header, r.header);
    }

    #[test]
    fn wrong_chip_and_protocol_are_refused() {
        let p = write(
            "g474.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g474re, PROTOCOL_HASH)),
        );
        let mut a = args(p);
        a.seal = true;
        a.chip = Some("stm32g431cb".into());
        assert!(matches!(
            run(&a),
            Err(FlashError::Image {
                cause: ImageError::WrongChip { .. },
                ..
            })
        ));
        let p = write(
            "proto.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g431cb, PROTOCOL_HASH ^ 1)),
        );
        let mut a = args(p);
        a.seal = true;
        assert!(matches!(
            run(&a),
            Err(FlashError::Image {
                cause: ImageError::WrongProtocol { .. },
                ..
            })
        ));
        a.chip = Some("nonsense".into());
        assert!(matches!(run(&a), Err(FlashError::UnknownChip(_))));
    }

    #[test]
    fn corrupted_and_foreign_images_are_refused() {
        let p = write(
            "c.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g431cb, PROTOCOL_HASH)),
        );
        let mut a = args(p);
        a.seal = true;
        let sealed = run(&a).unwrap().flashed;
        let mut bytes = std::fs::read(&sealed).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0xFF;
        let bad = write("bad.elf", &bytes);
        assert!(matches!(
            run(&args(bad)),
            Err(FlashError::Image {
                cause: ImageError::CrcMismatch { .. },
                ..
            })
        ));
        let q = write(
            "q.elf",
            &elf_with(0, &image(ChipId::Mps2An386, PROTOCOL_HASH)),
        );
        assert!(matches!(run(&args(q)), Err(FlashError::NotFlashable(_))));
        let junk = write("junk.elf", b"not an elf");
        assert!(matches!(run(&args(junk)), Err(FlashError::Elf { .. })));
        assert!(matches!(
            run(&args(PathBuf::from("/nonexistent/x.elf"))),
            Err(FlashError::Io { .. })
        ));
    }

    #[test]
    fn missing_probe_rs_and_missing_probe_give_hints() {
        let p = write(
            "m.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g431cb, PROTOCOL_HASH)),
        );
        let mut a = args(p);
        a.seal = true;
        a.dry_run = false;
        // One test sets the variable, so the tests do not race on it.
        std::env::set_var("VLCA_PROBE_RS", "/nonexistent/probe-rs");
        let e = run(&a).unwrap_err();
        assert!(matches!(e, FlashError::ProbeRsMissing(_)));
        assert!(e
            .to_string()
            .contains("cargo install probe-rs-tools --locked"));
        // A fake probe-rs that behaves like the real one with no probe attached.
        let fake = write(
            "probe-rs",
            b"#!/bin/sh\necho 'Error: No connected probes were found.' >&2\nexit 1\n",
        );
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
            std::env::set_var("VLCA_PROBE_RS", &fake);
            let e = run(&a).unwrap_err();
            assert!(matches!(e, FlashError::NoProbe), "{e}");
            assert!(e.to_string().contains("ST-LINK"));
        }
        std::env::remove_var("VLCA_PROBE_RS");
    }
}
