//! Seals board images and checks that they fit their chip.
//!
//! ```text
//! vlca-board-image seal <elf> --chip <chip> [-o <out.elf>]   patch length and CRC into the header
//! vlca-board-image size <elf> --chip <chip> [--name <label>] [--bootloader] print flash/RAM use; exit 1 if too big
//! ```
//! Chips: stm32g431cb, stm32g474re, mps2-an386.
use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use vlca_image::ChipId;
use vlca_pil::size::{measure, memory_map};

#[derive(Parser)]
#[command(about = "Seal vlca board images and check their size")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Patch image length and CRC into the header.
    Seal {
        /// The linked ELF.
        elf: PathBuf,
        /// The chip the image is for.
        #[arg(long)]
        chip: String,
        /// Where to write the sealed ELF (default: in place).
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Print flash and RAM use as a markdown table row; fail if the image does not fit.
    Size {
        /// The linked ELF.
        elf: PathBuf,
        /// The chip the image is for.
        #[arg(long)]
        chip: String,
        /// Label for the row (default: the file name).
        #[arg(long)]
        name: Option<String>,
        /// The ELF is the chip's bootloader: measure it against the BOOTLOADER partition
        /// (`ChipId::partitions`) instead of the application's flash.
        #[arg(long)]
        bootloader: bool,
    },
}

fn chip(name: &str) -> anyhow::Result<ChipId> {
    ChipId::from_name(name).with_context(|| format!("unknown chip {name:?}"))
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Seal { elf, chip: c, out } => {
            let chip = chip(&c)?;
            let map = memory_map(chip);
            let mut bytes = std::fs::read(&elf).with_context(|| elf.display().to_string())?;
            let header =
                vlca_image::elf::seal_elf(&mut bytes, map.flash_origin, map.flash_len, map.fill)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", elf.display()))?;
            if header.chip != chip {
                bail!("{}: header says {}, not {chip}", elf.display(), header.chip);
            }
            let out = out.unwrap_or(elf);
            std::fs::write(&out, bytes).with_context(|| out.display().to_string())?;
            println!(
                "sealed {}: {} bytes, crc {:#010x}, chip {}",
                out.display(),
                header.image_len,
                header.crc32,
                header.chip
            );
        }
        Cmd::Size {
            elf,
            chip: c,
            name,
            bootloader,
        } => {
            let chip = chip(&c)?;
            let bytes = std::fs::read(&elf).with_context(|| elf.display().to_string())?;
            // Limits are the application's flash (the ACTIVE partition behind a bootloader)
            // and the chip's RAM (for QEMU, the sizes its memory.x gives).
            let mut map = memory_map(chip);
            let parts = chip.partitions();
            if bootloader {
                let p = parts.with_context(|| format!("{chip} has no bootloader partitions"))?;
                map.flash_origin = p.bootloader.origin;
                map.flash_len = p.bootloader.len;
            }
            let size =
                measure(&bytes, &map).map_err(|e| anyhow::anyhow!("{}: {e}", elf.display()))?;
            let label = name.unwrap_or_else(|| {
                elf.file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            });
            let pct = |a: u64, b: u32| 100.0 * a as f64 / b as f64;
            println!(
                "| {label} | {chip} | {} | {} | {:.1} % | {} | {} | {:.1} % |",
                size.flash_bytes,
                map.flash_len,
                pct(size.flash_bytes, map.flash_len),
                size.ram_bytes,
                map.ram_len,
                pct(size.ram_bytes, map.ram_len)
            );
            if !size.fits(&map) {
                bail!("{label} does not fit {chip}");
            }
            // An application still linked for the whole flash: how far it is from ACTIVE.
            if let (false, false, Some(p)) = (bootloader, chip.boots_from_active(), parts) {
                let over = size.flash_bytes as i64 - p.active.len as i64;
                eprintln!(
                    "note: {label} is linked for the whole flash; the A/B ACTIVE partition is \
                     {} B, {} by {} B",
                    p.active.len,
                    if over > 0 { "too large" } else { "fits" },
                    over.abs()
                );
            }
        }
    }
    Ok(())
}
