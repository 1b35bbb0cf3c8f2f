//! `vlca flash`: check a firmware image's header, then flash it with probe-rs.
//!
//! The checks run before anything touches the probe:
//! - the ELF's flash contents carry a vlca image header (`vlca-image`) at its fixed offset;
//! - the header names the chip asked for (`--chip`, optional) and a chip probe-rs can flash;
//! - the protocol hash matches the one this host speaks (`vlca_protocol`), so that a host and a
//!   node never disagree on the wire format;
//! - the image is sealed (length and CRC patched in) and its CRC matches. `--seal` seals an
//!   unsealed image (a plain `cargo build` output) into a copy first (in a dry run, in memory
//!   only: a dry run writes nothing);
//! - every byte the ELF file loads is covered by that CRC: each loadable segment lies in the
//!   chip's flash (none in another region or the option bytes), none overlap, and the sealed
//!   length reaches the last loadable byte.
//!
//! Then it runs `probe-rs download --chip <chip> <elf>` and `probe-rs reset --chip <chip>`.
//! A missing probe-rs or a missing probe gives a typed error with the fix.

use std::path::{Path, PathBuf};
use std::process::Command;
use vlca_image::elf::ElfError;
use vlca_image::{ChipId, Header, ImageError};

/// Arguments of `vlca flash`.
#[derive(Clone, Debug, Default, PartialEq, clap::Args)]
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
    /// Update over the bus (`--bus`) instead of the probe: this node id, or `all` for every
    /// node that answers a scan (on every bus of a map of several, one thread per bus); also a
    /// comma-separated list of BUS/NODE, BUS/all and joint names. Needs `--sig` and `--key`.
    #[arg(
        long,
        value_name = "N|all|BUS/NODE,...",
        help_heading = "Update over the bus"
    )]
    pub node: Option<String>,
    /// The image's signature file (`vlca image sign`).
    #[arg(long, value_name = "SIGFILE", help_heading = "Update over the bus")]
    pub sig: Option<PathBuf>,
    /// The public key the signature must verify with (`update-key.pub`), checked before
    /// anything is sent.
    #[arg(long, value_name = "PUBKEY", help_heading = "Update over the bus")]
    pub key: Option<PathBuf>,
    /// Send the image in CAN FD blocks (62 bytes a frame instead of 6).
    #[arg(long, help_heading = "Update over the bus")]
    pub fd: bool,
    /// Confirm the new image after the reboot (`UpdateControl confirm`); without it the trial
    /// image confirms itself after 2 s enabled without a fault, or rolls back at the next reset.
    #[arg(long, help_heading = "Update over the bus")]
    pub confirm: bool,
    /// Update the nodes one after another instead of sharing broadcast blocks.
    #[arg(long, help_heading = "Update over the bus")]
    pub sequential: bool,
    /// Begin every node at block 0 instead of resuming an interrupted update from the last
    /// page the node wrote.
    #[arg(long, help_heading = "Update over the bus")]
    pub no_resume: bool,
    /// Frames per second the host sends at most.
    #[arg(long, default_value_t = 4000.0, help_heading = "Update over the bus")]
    pub rate: f64,
    /// Skip the host's signature check (the nodes still check): to test that a node refuses
    /// a bad signature.
    #[arg(long, help_heading = "Update over the bus")]
    pub no_verify: bool,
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
    /// The ELF file's layout would flash bytes the image check does not cover (a segment
    /// outside the chip's flash) or is ambiguous (overlapping segments).
    #[error("{path}: refusing to flash: {cause}")]
    Layout {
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
    /// The file handed to probe-rs, or that would be in a dry run (the sealed copy when
    /// `--seal` sealed one).
    pub flashed: PathBuf,
    /// The sealed copy `--seal` made.
    pub sealed_copy: Option<SealedCopy>,
    /// True when nothing was flashed (`--dry-run`).
    pub dry_run: bool,
    /// The probe-rs command lines, in order.
    pub commands: Vec<Vec<String>>,
}

/// The sealed copy of an unsealed image that `--seal` makes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SealedCopy {
    /// `<name>.sealed.elf` next to the input.
    pub path: PathBuf,
    /// Whether it was written: a dry run seals in memory only and writes nothing.
    pub written: bool,
}

/// What [`check`] found: the header, the file to flash, the sealed copy if one was made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Checked {
    /// The verified header.
    pub header: Header,
    /// The file to hand to probe-rs.
    pub flashed: PathBuf,
    /// The sealed copy `--seal` made.
    pub sealed_copy: Option<SealedCopy>,
}

/// The protocol hash this host speaks, as image headers store it (u64, zero-extended).
pub const PROTOCOL_HASH: u64 = vlca_protocol::PROTOCOL_HASH as u64;

/// Flash origin and erased-flash value of each chip ([`ChipId::memory_map`]).
fn flash_map(chip: ChipId) -> (u32, u8) {
    let map = chip.memory_map();
    (map.flash_origin, map.fill)
}

/// The flash origins an image can start at: each chip's application origin (the G474's is
/// its ACTIVE partition, behind the bootloader), each with the largest flash of the chips, so
/// the header can be found before the chip is known.
fn origins() -> [(u32, u32, u8); 3] {
    ChipId::ALL.map(|c| {
        let (origin, fill) = flash_map(c);
        let size = ChipId::Stm32g474re.chip_flash().len.max(c.flash_bytes());
        (origin, size, fill)
    })
}

/// Reads the header from the flash contents of an ELF file: at the flash origin whose header
/// address a segment holds, so that a bad header or an overlap is reported as itself, not as
/// "no loadable segment" from the origin the image is not for.
fn header_from_elf(elf: &[u8]) -> Result<Header, ElfError> {
    let mut seen_segment = false;
    for (origin, size, fill) in origins() {
        let hdr = origin + vlca_image::HEADER_OFFSET as u32;
        if vlca_image::elf::file_offset_of(elf, hdr)?.is_none() {
            let end = origin as u64 + size as u64;
            seen_segment |= vlca_image::elf::load_segments(elf)?
                .any(|s| s.paddr >= origin && (s.paddr as u64) < end);
            continue;
        }
        let flat = vlca_image::elf::flat_image(elf, origin, size, fill)?;
        return Ok(vlca_image::header_of(&flat)?);
    }
    Err(if seen_segment {
        // Flash contents, but none where the header belongs.
        ElfError::Image(ImageError::TooShort)
    } else {
        ElfError::NoFlashSegments
    })
}

/// Checks an image; seals a copy when asked (in memory only in a dry run).
pub fn check(args: &FlashArgs) -> Result<Checked, FlashError> {
    let path = args.elf.clone();
    let io = |cause| FlashError::Io {
        path: path.clone(),
        cause,
    };
    // Header problems refuse the image (exit 7); layout problems too; the rest is a bad file.
    let elf_err = |cause| match cause {
        ElfError::Image(cause) => FlashError::Image {
            path: path.clone(),
            cause,
        },
        ElfError::Overlap | ElfError::OutsideFlash { .. } => FlashError::Layout {
            path: path.clone(),
            cause,
        },
        cause => FlashError::Elf {
            path: path.clone(),
            cause,
        },
    };
    let img_err = |cause| FlashError::Image {
        path: path.clone(),
        cause,
    };
    let mut elf = std::fs::read(&path).map_err(io)?;
    let header = header_from_elf(&elf).map_err(elf_err)?;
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
    // Every byte probe-rs would write must be in the image the CRC covers.
    vlca_image::elf::check_in_flash(&elf, origin, size).map_err(elf_err)?;
    let mut target = path.clone();
    let mut sealed_copy = None;
    if !header.is_sealed() {
        if !args.seal {
            return Err(FlashError::Unsealed(path));
        }
        vlca_image::elf::seal_elf(&mut elf, origin, size, fill).map_err(elf_err)?;
        target = sealed_path(&path);
        if !args.dry_run {
            write_replacing(&target, &elf).map_err(|cause| FlashError::Io {
                path: target.clone(),
                cause,
            })?;
        }
        sealed_copy = Some(SealedCopy {
            path: target.clone(),
            written: !args.dry_run,
        });
    }
    let flat = vlca_image::elf::flat_image(&elf, origin, size, fill).map_err(elf_err)?;
    let header =
        vlca_image::verify_whole(&flat, Some(header.chip), PROTOCOL_HASH).map_err(img_err)?;
    Ok(Checked {
        header,
        flashed: target,
        sealed_copy,
    })
}

/// Writes `bytes` to `path` through a temporary file renamed over it: an existing sealed copy
/// is replaced (it is derived from its input and made anew each time), and a symlink at `path`
/// is replaced, never written through.
fn write_replacing(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::options()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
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
    let Checked {
        header,
        flashed,
        sealed_copy,
    } = check(args)?;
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
        sealed_copy,
        dry_run: args.dry_run,
        commands,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_image::{HEADER_LEN, HEADER_OFFSET};

    /// A minimal ELF32 with one loadable segment at `origin` holding `image`.
    fn elf_with(origin: u32, image: &[u8]) -> Vec<u8> {
        elf_segments(&[(origin, image)])
    }

    /// A minimal ELF32 with one loadable segment per `(load address, bytes)`.
    fn elf_segments(segs: &[(u32, &[u8])]) -> Vec<u8> {
        let mut e = vec![0u8; 0x100];
        e[..4].copy_from_slice(b"\x7fELF");
        e[4] = 1; // 32 bit
        e[5] = 1; // little endian
        e[28..32].copy_from_slice(&52u32.to_le_bytes()); // phoff
        e[42..44].copy_from_slice(&32u16.to_le_bytes()); // phentsize
        e[44..46].copy_from_slice(&(segs.len() as u16).to_le_bytes()); // phnum
        for (i, (addr, data)) in segs.iter().enumerate() {
            let ph = 52 + 32 * i;
            let offset = e.len() as u32;
            e[ph..ph + 4].copy_from_slice(&1u32.to_le_bytes()); // PT_LOAD
            e[ph + 4..ph + 8].copy_from_slice(&offset.to_le_bytes());
            e[ph + 8..ph + 12].copy_from_slice(&addr.to_le_bytes()); // vaddr
            e[ph + 12..ph + 16].copy_from_slice(&addr.to_le_bytes()); // paddr
            e[ph + 16..ph + 20].copy_from_slice(&(data.len() as u32).to_le_bytes());
            e[ph + 20..ph + 24].copy_from_slice(&(data.len() as u32).to_le_bytes());
            e.extend_from_slice(data);
        }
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
        // The dry run sealed in memory only; the check of a real run writes the copy, which
        // then passes without --seal.
        assert!(!r.flashed.exists());
        a.dry_run = false;
        assert_eq!(check(&a).unwrap().flashed, r.flashed);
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
        a.dry_run = false;
        let sealed = check(&a).unwrap().flashed;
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

    /// A sealed G431 image whose flat contents are `image` at the flash origin.
    fn sealed(mut img: Vec<u8>) -> Vec<u8> {
        let len = img.len();
        vlca_image::seal(&mut img, len).unwrap();
        img
    }

    fn refusal(elf: &[u8], name: &str) -> FlashError {
        run(&args(write(name, elf))).unwrap_err()
    }

    #[test]
    fn every_loadable_byte_is_covered_or_refused() {
        let img = sealed(image(ChipId::Stm32g431cb, PROTOCOL_HASH));
        assert!(run(&args(write("ok.elf", &elf_with(0x0800_0000, &img)))).is_ok());
        // Sealed over the first 2 KiB only: the rest would be flashed unchecked.
        let mut short = image(ChipId::Stm32g431cb, PROTOCOL_HASH);
        vlca_image::seal(&mut short, 2048).unwrap();
        let e = refusal(&elf_with(0x0800_0000, &short), "short.elf");
        assert!(
            matches!(
                e,
                FlashError::Image {
                    cause: ImageError::NotCovered {
                        sealed: 2048,
                        image: 4096
                    },
                    ..
                }
            ),
            "{e}"
        );
        // A second segment beyond the G431's 128 KiB, and one in the option bytes.
        for (addr, name) in [
            (0x0803_0000u32, "beyond.elf"),
            (0x1FFF_7800, "optbytes.elf"),
        ] {
            let extra = [0u8; 16];
            let e = refusal(&elf_segments(&[(0x0800_0000, &img), (addr, &extra)]), name);
            assert!(
                matches!(
                    e,
                    FlashError::Layout {
                        cause: ElfError::OutsideFlash { paddr, len: 16 },
                        ..
                    } if paddr == addr
                ),
                "{name}: {e}"
            );
            assert!(e.to_string().contains("outside the flash"), "{e}");
        }
    }

    #[test]
    fn each_header_and_layout_fault_has_its_own_error() {
        let base = image(ChipId::Stm32g431cb, PROTOCOL_HASH);
        let at = HEADER_OFFSET;
        let mut version = base.clone();
        version[at + 4] = 2;
        let mut reserved = base.clone();
        reserved[at + 40] = 1;
        let mut chip = base.clone();
        chip[at + 8] = 9;
        for (img, name, want) in [
            (version, "version.elf", ImageError::UnsupportedVersion(2)),
            (reserved, "reserved.elf", ImageError::ReservedSet),
            (chip, "chip.elf", ImageError::UnknownChip(9)),
        ] {
            let e = refusal(&elf_with(0x0800_0000, &img), name);
            assert!(
                matches!(&e, FlashError::Image { cause, .. } if *cause == want),
                "{name}: {e}"
            );
        }
        let e = refusal(
            &elf_segments(&[(0x0800_0000, &base), (0x0800_0800, &[0u8; 16])]),
            "overlap.elf",
        );
        assert!(
            matches!(
                e,
                FlashError::Layout {
                    cause: ElfError::Overlap,
                    ..
                }
            ),
            "{e}"
        );
        // Still the old answer for what it means: nothing in any flash.
        let e = refusal(&elf_with(0x2000_0000, &base), "ram.elf");
        assert!(
            matches!(
                e,
                FlashError::Elf {
                    cause: ElfError::NoFlashSegments,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_dry_run_writes_nothing_not_even_through_a_symlink() {
        let p = write(
            "dry.elf",
            &elf_with(0x0800_0000, &image(ChipId::Stm32g431cb, PROTOCOL_HASH)),
        );
        let link = sealed_path(&p);
        let victim = write("victim.txt", b"must stay");
        std::fs::remove_file(&link).ok();
        #[cfg(unix)]
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let mut a = args(p);
        a.seal = true;
        let r = run(&a).unwrap();
        assert!(r.dry_run);
        assert_eq!(
            r.sealed_copy,
            Some(SealedCopy {
                path: link.clone(),
                written: false
            })
        );
        assert_eq!(r.flashed, link);
        assert_eq!(std::fs::read(&victim).unwrap(), b"must stay");
        #[cfg(unix)]
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        // A real run writes the sealed copy by replacing the link, never through it.
        a.dry_run = false;
        let c = check(&a).unwrap();
        let target = c.flashed;
        assert_eq!(
            c.sealed_copy,
            Some(SealedCopy {
                path: link.clone(),
                written: true
            })
        );
        assert_eq!(std::fs::read(&victim).unwrap(), b"must stay");
        assert!(std::fs::symlink_metadata(&target).unwrap().is_file());
        assert!(run(&args(target)).unwrap().header.is_sealed());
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
