//! # vlca-image
//!
//! Every vlca firmware image carries a 64-byte header at the fixed offset [`HEADER_OFFSET`] from
//! the start of flash (placed there by the board's `memory.x`, right after the vector table).
//! The header names the chip the image was built for, the hash of the protocol definition it
//! speaks, and, once *sealed* after the link, the image length and a CRC-32 over the image.
//!
//! - The firmware checks it at boot ([`verify`] over its own flash).
//! - `vlca flash` checks it before flashing and refuses a wrong chip or protocol.
//! - The sealing tool ([`seal`], [`elf::seal_elf`]) patches length and CRC into the linked ELF.
//!
//! `no_std`, no heap, no unsafe, and no panics: every parse returns a typed error.
//!
//! ```
//! use vlca_image::{ChipId, Header, HEADER_OFFSET, HEADER_LEN};
//! let header = Header::unsealed(ChipId::Stm32g431cb, 0x1234, [0, 1, 0]);
//! let mut image = [0u8; HEADER_OFFSET + HEADER_LEN + 16];
//! image[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(&header.to_bytes());
//! let len = image.len();
//! vlca_image::seal(&mut image, len).unwrap();
//! let checked = vlca_image::verify(&image, Some(ChipId::Stm32g431cb), 0x1234).unwrap();
//! assert_eq!(checked.image_len as usize, image.len());
//! ```
#![no_std]
#![forbid(unsafe_code)]
// Parsing untrusted bytes must not panic: no unwrap, expect, panic or unchecked indexing
// outside the tests (the few `const fn` exceptions say why they cannot fail).
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

#[cfg(feature = "std")]
extern crate std;

pub mod crc;
pub mod elf;

pub use crc::crc32;

/// Byte offset of the header from the start of the image (the flash origin).
///
/// 0x400 leaves room for a full Cortex-M vector table: 16 exceptions plus up to 240 interrupts
/// (`cortex-m-rt` without a device crate emits all 240; the STM32G4 uses 102).
pub const HEADER_OFFSET: usize = 0x400;
/// Header size in bytes.
pub const HEADER_LEN: usize = 64;
/// The magic number, the ASCII bytes `VLCA` read as a little-endian `u32`.
pub const MAGIC: u32 = u32::from_le_bytes(*b"VLCA");
/// The header layout version this crate writes and accepts.
pub const HEADER_VERSION: u16 = 1;
/// Offset of the `image_len` field inside the header.
pub const IMAGE_LEN_FIELD: usize = 12;
/// Offset of the `crc32` field inside the header (zeroed while the CRC is computed).
pub const CRC_FIELD: usize = 16;
/// Smallest sealed image: the vector table, the header, nothing else.
pub const MIN_IMAGE_LEN: usize = HEADER_OFFSET + HEADER_LEN;

/// The chip an image was built for. The numbers are stable (they are in deployed headers).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u32)]
pub enum ChipId {
    /// STM32G431CBU6, the chip of the ST B-G431B-ESC1 board (128 KiB flash, 32 KiB RAM).
    Stm32g431cb = 1,
    /// STM32G474RET6, a generic STM32G474 board such as the NUCLEO-G474RE (512 KiB, 128 KiB).
    Stm32g474re = 2,
    /// The emulated ARM MPS2-AN386 (Cortex-M4F) of QEMU, the processor-in-the-loop target.
    Mps2An386 = 3,
}

impl ChipId {
    /// Every chip, in numeric order.
    pub const ALL: [ChipId; 3] = [ChipId::Stm32g431cb, ChipId::Stm32g474re, ChipId::Mps2An386];

    /// Decodes the header field.
    pub const fn from_u32(raw: u32) -> Option<Self> {
        match raw {
            1 => Some(ChipId::Stm32g431cb),
            2 => Some(ChipId::Stm32g474re),
            3 => Some(ChipId::Mps2An386),
            _ => None,
        }
    }

    /// A short stable name (CLI arguments, logs).
    pub const fn name(self) -> &'static str {
        match self {
            ChipId::Stm32g431cb => "stm32g431cb",
            ChipId::Stm32g474re => "stm32g474re",
            ChipId::Mps2An386 => "mps2-an386",
        }
    }

    /// Parses [`ChipId::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|c| c.name() == name)
    }

    /// The probe-rs target name, `None` for the emulated chip.
    pub const fn probe_rs_chip(self) -> Option<&'static str> {
        match self {
            ChipId::Stm32g431cb => Some("STM32G431CBUx"),
            ChipId::Stm32g474re => Some("STM32G474RETx"),
            ChipId::Mps2An386 => None,
        }
    }

    /// The `DEV_ID` field of `DBGMCU_IDCODE` (RM0440 §46.6.1: 0x468 for STM32G431/441,
    /// 0x469 for STM32G471/473/474/483/484), which the firmware compares at boot; `None` for QEMU.
    pub const fn stm32_dev_id(self) -> Option<u16> {
        match self {
            ChipId::Stm32g431cb => Some(0x468),
            ChipId::Stm32g474re => Some(0x469),
            ChipId::Mps2An386 => None,
        }
    }

    /// Where the application's flash and RAM lie: the one memory map of the tree. The boards'
    /// `memory.x` files are checked against it (`tests/memory_x.rs`), and the image tools
    /// (sealing, size checks, `vlca flash`) read it. On a chip whose application boots through
    /// the bootloader ([`ChipId::boots_from_active`]) the flash is the ACTIVE partition.
    pub const fn memory_map(self) -> MemoryMap {
        match self {
            // DS12589: 128 KiB flash; 32 KiB SRAM as SRAM1 (16 KiB) + SRAM2 (6 KiB) + CCM SRAM
            // (10 KiB) aliased contiguously from 0x2000_0000 (RM0440 §2.2).
            ChipId::Stm32g431cb => MemoryMap {
                flash_origin: 0x0800_0000,
                flash_len: 128 * 1024,
                ram_origin: 0x2000_0000,
                ram_len: 32 * 1024,
                fill: 0xFF,
            },
            // DS12288: 512 KiB flash (two banks); 128 KiB SRAM as SRAM1 (80 KiB) + SRAM2
            // (16 KiB) + CCM SRAM (32 KiB) aliased contiguously from 0x2000_0000.
            // The application is linked for the ACTIVE partition ([`ChipId::partitions`]); the
            // bootloader owns the flash below it.
            ChipId::Stm32g474re => MemoryMap {
                flash_origin: G474_PARTITIONS.active.origin,
                flash_len: G474_PARTITIONS.active.len,
                ram_origin: 0x2000_0000,
                ram_len: 128 * 1024,
                fill: 0xFF,
            },
            // AN386: the image in ZBT SSRAM1 at 0 (4 MiB), RAM in SSRAM2/3 at 0x2000_0000. The
            // map keeps the STM32G474's sizes, so that an image that links here also fits the
            // larger board; QEMU zeroes unwritten memory.
            ChipId::Mps2An386 => MemoryMap {
                flash_origin: 0,
                flash_len: 512 * 1024,
                ram_origin: 0x2000_0000,
                ram_len: 128 * 1024,
                fill: 0x00,
            },
        }
    }

    /// The bootloader's partition map, for the chips that have a bootloader crate
    /// (`firmware/boards/<board>-boot`). `None` for QEMU.
    pub const fn partitions(self) -> Option<Partitions> {
        match self {
            ChipId::Stm32g431cb => Some(G431_PARTITIONS),
            ChipId::Stm32g474re => Some(G474_PARTITIONS),
            ChipId::Mps2An386 => None,
        }
    }

    /// The whole flash of the chip (for the STM32G4s from 0x0800_0000; DS12589, DS12288).
    pub const fn chip_flash(self) -> Region {
        match self {
            ChipId::Stm32g431cb => Region {
                origin: 0x0800_0000,
                len: 128 * 1024,
            },
            ChipId::Stm32g474re => Region {
                origin: 0x0800_0000,
                len: 512 * 1024,
            },
            ChipId::Mps2An386 => Region {
                origin: 0,
                len: 512 * 1024,
            },
        }
    }

    /// True when the application is linked for the ACTIVE partition and boots through the
    /// bootloader; false when it is linked for the whole flash (QEMU, and the G431 until its
    /// image fits ACTIVE).
    pub const fn boots_from_active(self) -> bool {
        match self.partitions() {
            Some(p) => self.memory_map().flash_origin == p.active.origin,
            None => false,
        }
    }

    /// Flash size in bytes, from [`ChipId::memory_map`].
    pub const fn flash_bytes(self) -> u32 {
        self.memory_map().flash_len
    }

    /// RAM size in bytes, from [`ChipId::memory_map`].
    pub const fn ram_bytes(self) -> u32 {
        self.memory_map().ram_len
    }
}

/// One flash partition: absolute origin and length in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First address.
    pub origin: u32,
    /// Length, bytes.
    pub len: u32,
}

impl Region {
    /// One past the last address.
    pub const fn end(&self) -> u32 {
        self.origin.saturating_add(self.len)
    }
}

/// The bootloader's flash layout of a chip (embassy-boot's four partitions).
/// The bootloader crate's and the application's `memory.x` both write it out, and
/// `tests/memory_x.rs` checks them against it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Partitions {
    /// The bootloader's code, from the flash origin.
    pub bootloader: Region,
    /// embassy-boot's state: the magic word and the swap progress.
    pub state: Region,
    /// The running application.
    pub active: Region,
    /// The download slot, one page larger than ACTIVE (embassy-boot's swap needs the spare page).
    pub dfu: Region,
    /// The flash page (erase unit), bytes; every partition is a whole number of pages.
    pub page: u32,
    /// The flash programming unit, bytes (a double word on the STM32G4).
    pub write: u32,
    /// The flash bank, bytes: the whole flash on a single-bank chip. On a dual-bank chip one
    /// bank can be erased and programmed while the CPU runs from the other (RM0440 §3.3.8,
    /// read-while-write).
    pub bank: u32,
}

impl Partitions {
    /// The four partitions: bootloader, state, active, DFU.
    pub const fn regions(&self) -> [Region; 4] {
        [self.bootloader, self.state, self.active, self.dfu]
    }

    /// Whether the layout meets embassy-boot's rules and ours: partitions page-aligned,
    /// disjoint and inside `flash`, the bootloader at its origin, none across a bank boundary;
    /// DFU at least one page larger than ACTIVE; the state partition large enough for the
    /// swap progress (2 + 4 words per ACTIVE page, `assert_partitions` in embassy-boot's
    /// `boot_loader.rs`); and on a dual-bank flash, the two partitions the application writes
    /// (state and DFU) outside the bank it runs from ([`Partitions::writes_beside_active`]).
    pub const fn check(&self, flash: Region) -> bool {
        let [boot, state, active, dfu] = self.regions();
        let Some(pages) = active.len.checked_div(self.page) else {
            return false;
        };
        let Some(words) = state.len.checked_div(self.write) else {
            return false;
        };
        let inside = self.fits(boot, flash)
            && self.fits(state, flash)
            && self.fits(active, flash)
            && self.fits(dfu, flash);
        let disjoint = disjoint(boot, state)
            && disjoint(boot, active)
            && disjoint(boot, dfu)
            && disjoint(state, active)
            && disjoint(state, dfu)
            && disjoint(active, dfu);
        if !inside || !disjoint {
            return false;
        }
        let dual = (flash.len as u64) > self.bank as u64;
        boot.origin == flash.origin
            && dfu.len as u64 >= active.len as u64 + self.page as u64
            && 2 + 4 * (pages as u64) <= words as u64
            && (!dual || self.writes_beside_active())
    }

    /// True when state and DFU lie in another bank than ACTIVE: the application then writes
    /// the update while it runs, without stalling its own instruction fetches.
    pub const fn writes_beside_active(&self) -> bool {
        let active = self.bank_of(self.active.origin);
        self.bank_of(self.state.origin) != active && self.bank_of(self.dfu.origin) != active
    }

    /// The address of a flash ECC error from the FLASH_ECCR register's value (RM0440, "Flash ECC register"):
    /// ADDR_ECC (bits 0..=18) is the byte offset in the bank that BK_ECC (bit 21) names.
    pub const fn ecc_fail_address(&self, eccr: u32) -> u32 {
        let offset = eccr & ECCR_ADDR_MASK;
        let bank = if eccr & ECCR_BK_ECC != 0 {
            self.bank
        } else {
            0
        };
        self.bootloader
            .origin
            .saturating_add(bank)
            .saturating_add(offset)
    }

    /// Whether a double ECC error (FLASH_ECCR's value `eccr`) may be read through: only in the
    /// state partition of the user flash. A power cut tears the double word being programmed
    /// there (a progress word, the magic), and the STM32G4 raises the NMI when the bootloader
    /// or the image reads it; embassy-boot reads such a word as written or not, which the
    /// power-cut sweep of the simulator (`sim/tests/update.rs`, a torn word reads as random
    /// bytes) shows to be safe. Anywhere else (code, DFU, ACTIVE, system flash) the reset is
    /// the answer.
    pub const fn ecc_error_tolerated(&self, eccr: u32) -> bool {
        let addr = self.ecc_fail_address(eccr);
        eccr & ECCR_ECCD != 0
            && eccr & ECCR_SYSF_ECC == 0
            && addr >= self.state.origin
            && (addr as u64) < end_of(self.state)
    }

    /// The bank an address lies in (0 for the first), counted from the bootloader's origin.
    const fn bank_of(&self, addr: u32) -> u32 {
        match addr
            .saturating_sub(self.bootloader.origin)
            .checked_div(self.bank)
        {
            Some(b) => b,
            None => 0,
        }
    }

    /// Whole pages, page-aligned, inside `flash`, and inside one bank.
    const fn fits(&self, r: Region, flash: Region) -> bool {
        self.whole_pages(r)
            && matches!(r.origin.checked_rem(self.page), Some(0))
            && r.origin >= flash.origin
            && end_of(r) <= end_of(flash)
            && self.bank_of(r.origin) == self.bank_of(r.end().saturating_sub(1))
    }

    /// A non-empty whole number of pages.
    const fn whole_pages(&self, r: Region) -> bool {
        r.len != 0 && matches!(r.len.checked_rem(self.page), Some(0))
    }
}

/// FLASH_ECCR (RM0440, "Flash ECC register"): ECCD, a double error detected (the NMI's cause; write 1 to
/// clear).
pub const ECCR_ECCD: u32 = 1 << 31;
/// FLASH_ECCR: BK_ECC, the error is in bank 2 (dual-bank mode).
pub const ECCR_BK_ECC: u32 = 1 << 21;
/// FLASH_ECCR: SYSF_ECC, the error is in the system flash.
pub const ECCR_SYSF_ECC: u32 = 1 << 22;
/// FLASH_ECCR: ADDR_ECC, the failing byte offset within its bank.
pub const ECCR_ADDR_MASK: u32 = 0x0007_FFFF;

/// Whether two regions share no byte.
const fn disjoint(a: Region, b: Region) -> bool {
    end_of(a) <= b.origin as u64 || end_of(b) <= a.origin as u64
}

/// One past the last address, without overflow.
const fn end_of(r: Region) -> u64 {
    r.origin as u64 + r.len as u64
}

/// STM32G431CB: 128 KiB in 64 pages of 2 KiB, one bank (RM0440 §3.3.1, category 2). The
/// application needs at most 54 KiB for this layout; the image does not fit it yet
/// (docs/flashing.md, "Image sizes"), so on this chip the application is still linked for the
/// whole flash.
const G431_PARTITIONS: Partitions = Partitions {
    bootloader: Region {
        origin: 0x0800_0000,
        len: 16 * 1024,
    },
    state: Region {
        origin: 0x0800_4000,
        len: 2 * 1024,
    },
    active: Region {
        origin: 0x0800_4800,
        len: 54 * 1024,
    },
    dfu: Region {
        origin: 0x0801_2000,
        len: 56 * 1024,
    },
    page: 2 * 1024,
    write: 8,
    bank: 128 * 1024,
};

/// STM32G474RE in dual-bank mode (DBANK = 1, the factory setting): two banks of 256 KiB in
/// pages of 2 KiB (RM0440 §3.3.1, category 3). Bootloader and ACTIVE fill bank 1; state and
/// DFU are in bank 2, so the application writes an update, and marks its boot good, without
/// stalling its own code (RM0440 §3.3.8, read-while-write).
const G474_PARTITIONS: Partitions = Partitions {
    bootloader: Region {
        origin: 0x0800_0000,
        len: 24 * 1024,
    },
    active: Region {
        origin: 0x0800_6000,
        len: 232 * 1024,
    },
    state: Region {
        origin: 0x0804_0000,
        len: 4 * 1024,
    },
    dfu: Region {
        origin: 0x0804_1000,
        len: 234 * 1024,
    },
    page: 2 * 1024,
    write: 8,
    bank: 256 * 1024,
};

/// A chip's memory map as the linker sees it (the `MEMORY` block of its board's `memory.x`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryMap {
    /// Flash origin: where the image, and so the vector table, starts.
    pub flash_origin: u32,
    /// Flash length, bytes.
    pub flash_len: u32,
    /// RAM origin.
    pub ram_origin: u32,
    /// RAM length, bytes.
    pub ram_len: u32,
    /// What unwritten flash holds (0xFF erased STM32 flash, 0x00 QEMU's zeroed SSRAM): the fill
    /// of a flat image, so that its CRC matches the chip's contents.
    pub fill: u8,
}

impl core::fmt::Display for ChipId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The decoded header.
///
/// Layout (little endian, [`HEADER_LEN`] bytes): `magic u32`, `header_version u16`,
/// `header_len u16`, `chip u32`, `image_len u32`, `crc32 u32`, `protocol_hash u64`,
/// `fw_version [u8; 3]`, 1 reserved byte, 32 reserved bytes. Reserved bytes are zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// The chip the image was built for.
    pub chip: ChipId,
    /// Bytes from the flash origin to the end of the image; 0 while unsealed.
    pub image_len: u32,
    /// CRC-32 (ISO-HDLC) of `image[..image_len]` with this field read as zero; 0 while unsealed.
    pub crc32: u32,
    /// The protocol definition hash (`vlca_protocol::PROTOCOL_HASH`) the image speaks.
    pub protocol_hash: u64,
    /// Firmware version, major, minor, patch.
    pub fw_version: [u8; 3],
}

/// Why a header or image was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ImageError {
    /// Fewer bytes than the header needs.
    TooShort,
    /// The magic number is not `VLCA`.
    BadMagic,
    /// A header layout this crate does not know.
    UnsupportedVersion(u16),
    /// The header length field is not [`HEADER_LEN`].
    BadHeaderLen(u16),
    /// The chip field is not a known [`ChipId`].
    UnknownChip(u32),
    /// Reserved bytes are not zero.
    ReservedSet,
    /// Length and CRC were never patched in after the link.
    Unsealed,
    /// The sealed length is shorter than the header or longer than the bytes given.
    BadLength {
        /// Length in the header.
        header: u32,
        /// Bytes available.
        available: usize,
    },
    /// The sealed length ends before the image does: bytes that would be flashed are not
    /// covered by the CRC ([`verify_whole`]).
    NotCovered {
        /// Length in the header.
        sealed: u32,
        /// Bytes the image holds (flash origin to its last loadable byte).
        image: usize,
    },
    /// The CRC does not match the image.
    CrcMismatch {
        /// CRC in the header.
        header: u32,
        /// CRC computed over the image.
        computed: u32,
    },
    /// Built for another chip.
    WrongChip {
        /// The chip the caller expects.
        expected: ChipId,
        /// The chip in the header.
        found: ChipId,
    },
    /// Speaks another protocol definition.
    WrongProtocol {
        /// The hash the caller expects.
        expected: u64,
        /// The hash in the header.
        found: u64,
    },
}

impl core::fmt::Display for ImageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ImageError::TooShort => write!(f, "image shorter than its header"),
            ImageError::BadMagic => write!(f, "no vlca image header (bad magic)"),
            ImageError::UnsupportedVersion(v) => write!(f, "unsupported header version {v}"),
            ImageError::BadHeaderLen(l) => write!(f, "header length {l}, expected {HEADER_LEN}"),
            ImageError::UnknownChip(c) => write!(f, "unknown chip id {c}"),
            ImageError::ReservedSet => write!(f, "reserved header bytes are not zero"),
            ImageError::Unsealed => write!(f, "image is not sealed (no length and CRC)"),
            ImageError::BadLength { header, available } => {
                write!(f, "sealed length {header} but {available} bytes available")
            }
            ImageError::NotCovered { sealed, image } => write!(
                f,
                "sealed length {sealed} covers only part of the {image}-byte image: \
                 {} bytes would be flashed unchecked",
                image.saturating_sub(*sealed as usize)
            ),
            ImageError::CrcMismatch { header, computed } => {
                write!(
                    f,
                    "CRC mismatch: header {header:#010x}, image {computed:#010x}"
                )
            }
            ImageError::WrongChip { expected, found } => {
                write!(f, "image built for {found}, target is {expected}")
            }
            ImageError::WrongProtocol { expected, found } => write!(
                f,
                "image speaks protocol {found:#018x}, expected {expected:#018x}"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ImageError {}

// `const fn` cannot use `get_mut`; every call site passes a constant `at <= 24`, so
// `at + i < 28 < HEADER_LEN`.
#[allow(clippy::indexing_slicing)]
const fn put_u32(buf: &mut [u8; HEADER_LEN], at: usize, v: u32) {
    let b = v.to_le_bytes();
    let mut i = 0;
    while i < 4 {
        buf[at + i] = b[i];
        i += 1;
    }
}

fn get_u32(bytes: &[u8], at: usize) -> Result<u32, ImageError> {
    let raw = bytes.get(at..at + 4).ok_or(ImageError::TooShort)?;
    let mut b = [0u8; 4];
    b.copy_from_slice(raw);
    Ok(u32::from_le_bytes(b))
}

impl Header {
    /// The header a build links in: length and CRC zero until [`seal`] patches them.
    pub const fn unsealed(chip: ChipId, protocol_hash: u64, fw_version: [u8; 3]) -> Self {
        Self {
            chip,
            image_len: 0,
            crc32: 0,
            protocol_hash,
            fw_version,
        }
    }

    /// True once length and CRC are patched in.
    pub const fn is_sealed(&self) -> bool {
        self.image_len != 0
    }

    /// The wire bytes (usable in a `static` initialiser).
    // Constant indices below HEADER_LEN (`const fn` cannot use `get_mut`).
    #[allow(clippy::indexing_slicing)]
    pub const fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut buf = [0u8; HEADER_LEN];
        put_u32(&mut buf, 0, MAGIC);
        let v = HEADER_VERSION.to_le_bytes();
        buf[4] = v[0];
        buf[5] = v[1];
        let l = (HEADER_LEN as u16).to_le_bytes();
        buf[6] = l[0];
        buf[7] = l[1];
        put_u32(&mut buf, 8, self.chip as u32);
        put_u32(&mut buf, IMAGE_LEN_FIELD, self.image_len);
        put_u32(&mut buf, CRC_FIELD, self.crc32);
        put_u32(&mut buf, 20, self.protocol_hash as u32);
        put_u32(&mut buf, 24, (self.protocol_hash >> 32) as u32);
        buf[28] = self.fw_version[0];
        buf[29] = self.fw_version[1];
        buf[30] = self.fw_version[2];
        buf
    }

    /// Parses the first [`HEADER_LEN`] bytes of `bytes`. Does not check length or CRC.
    pub fn parse(bytes: &[u8]) -> Result<Self, ImageError> {
        let hdr = bytes.get(..HEADER_LEN).ok_or(ImageError::TooShort)?;
        if get_u32(hdr, 0)? != MAGIC {
            return Err(ImageError::BadMagic);
        }
        let half = |at: usize| -> u16 {
            let lo = hdr.get(at).copied().unwrap_or(0);
            let hi = hdr.get(at + 1).copied().unwrap_or(0);
            u16::from_le_bytes([lo, hi])
        };
        let version = half(4);
        if version != HEADER_VERSION {
            return Err(ImageError::UnsupportedVersion(version));
        }
        let len = half(6);
        if len as usize != HEADER_LEN {
            return Err(ImageError::BadHeaderLen(len));
        }
        let chip_raw = get_u32(hdr, 8)?;
        let chip = ChipId::from_u32(chip_raw).ok_or(ImageError::UnknownChip(chip_raw))?;
        let reserved = hdr.get(31..).unwrap_or(&[]);
        if reserved.iter().any(|&b| b != 0) {
            return Err(ImageError::ReservedSet);
        }
        let hash_lo = get_u32(hdr, 20)? as u64;
        let hash_hi = get_u32(hdr, 24)? as u64;
        let mut fw_version = [0u8; 3];
        if let Some(v) = hdr.get(28..31) {
            fw_version.copy_from_slice(v);
        }
        Ok(Self {
            chip,
            image_len: get_u32(hdr, IMAGE_LEN_FIELD)?,
            crc32: get_u32(hdr, CRC_FIELD)?,
            protocol_hash: hash_lo | (hash_hi << 32),
            fw_version,
        })
    }
}

/// Parses the header of a whole image (flash origin first).
pub fn header_of(image: &[u8]) -> Result<Header, ImageError> {
    Header::parse(image.get(HEADER_OFFSET..).ok_or(ImageError::TooShort)?)
}

/// CRC-32 of `image[..len]` with the header's CRC field read as zero.
pub fn image_crc(image: &[u8], len: usize) -> Result<u32, ImageError> {
    let body = image.get(..len).ok_or(ImageError::BadLength {
        header: len as u32,
        available: image.len(),
    })?;
    let field = HEADER_OFFSET + CRC_FIELD;
    let (before, rest) = body.split_at(field.min(body.len()));
    let after = rest.get(4..).unwrap_or(&[]);
    let mut crc = crc::Crc32::new();
    crc.update(before);
    crc.update([0u8; 4].get(..rest.len().min(4)).unwrap_or(&[]));
    crc.update(after);
    Ok(crc.finish())
}

/// Checks a whole image: header fields, the sealed length and CRC, and (when given) the chip and
/// protocol hash the caller expects. `Err(ImageError::Unsealed)` for an image never sealed.
pub fn verify(
    image: &[u8],
    expected_chip: Option<ChipId>,
    expected_protocol_hash: u64,
) -> Result<Header, ImageError> {
    let header = header_of(image)?;
    if let Some(expected) = expected_chip {
        if header.chip != expected {
            return Err(ImageError::WrongChip {
                expected,
                found: header.chip,
            });
        }
    }
    if header.protocol_hash != expected_protocol_hash {
        return Err(ImageError::WrongProtocol {
            expected: expected_protocol_hash,
            found: header.protocol_hash,
        });
    }
    if !header.is_sealed() {
        return Err(ImageError::Unsealed);
    }
    let len = header.image_len as usize;
    if len < MIN_IMAGE_LEN || len > image.len() {
        return Err(ImageError::BadLength {
            header: header.image_len,
            available: image.len(),
        });
    }
    let computed = image_crc(image, len)?;
    if computed != header.crc32 {
        return Err(ImageError::CrcMismatch {
            header: header.crc32,
            computed,
        });
    }
    Ok(header)
}

/// Like [`verify`], for an image that ends at its last loadable byte (a flat image built from
/// an ELF file, as `vlca flash` checks it before flashing): the sealed length must cover all of
/// it, so that no byte is flashed without being covered by the CRC
/// ([`ImageError::NotCovered`]). [`verify`] itself allows bytes after the sealed length,
/// because the firmware checks its image inside the whole flash.
pub fn verify_whole(
    image: &[u8],
    expected_chip: Option<ChipId>,
    expected_protocol_hash: u64,
) -> Result<Header, ImageError> {
    let header = verify(image, expected_chip, expected_protocol_hash)?;
    if (header.image_len as usize) < image.len() {
        return Err(ImageError::NotCovered {
            sealed: header.image_len,
            image: image.len(),
        });
    }
    Ok(header)
}

/// Seals `image[..len]` in place: writes `len` and the CRC into its header. Returns the header.
pub fn seal(image: &mut [u8], len: usize) -> Result<Header, ImageError> {
    let mut header = header_of(image)?;
    if len < MIN_IMAGE_LEN || len > image.len() || len > u32::MAX as usize {
        return Err(ImageError::BadLength {
            header: len as u32,
            available: image.len(),
        });
    }
    header.image_len = len as u32;
    header.crc32 = 0;
    let at = HEADER_OFFSET + IMAGE_LEN_FIELD;
    image
        .get_mut(at..at + 4)
        .ok_or(ImageError::TooShort)?
        .copy_from_slice(&header.image_len.to_le_bytes());
    header.crc32 = image_crc(image, len)?;
    let at = HEADER_OFFSET + CRC_FIELD;
    image
        .get_mut(at..at + 4)
        .ok_or(ImageError::TooShort)?
        .copy_from_slice(&header.crc32.to_le_bytes());
    Ok(header)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(len: usize) -> [u8; 2048] {
        let mut img = [0xA5u8; 2048];
        let h = Header::unsealed(ChipId::Stm32g474re, 0xDEAD_BEEF_0123_4567, [1, 2, 3]);
        img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(&h.to_bytes());
        for (i, b) in img.iter_mut().enumerate().skip(MIN_IMAGE_LEN).take(len) {
            *b = i as u8;
        }
        img
    }

    #[test]
    fn round_trip_and_seal() {
        let mut img = image(100);
        let h = header_of(&img).unwrap();
        assert_eq!(h.chip, ChipId::Stm32g474re);
        assert_eq!(h.protocol_hash, 0xDEAD_BEEF_0123_4567);
        assert_eq!(h.fw_version, [1, 2, 3]);
        assert!(!h.is_sealed());
        assert_eq!(
            verify(&img, None, h.protocol_hash),
            Err(ImageError::Unsealed)
        );
        let sealed = seal(&mut img, 1500).unwrap();
        assert_eq!(
            verify(&img, Some(ChipId::Stm32g474re), h.protocol_hash),
            Ok(sealed)
        );
        // Bytes past the sealed length do not matter.
        img[1800] ^= 0xFF;
        assert!(verify(&img, None, h.protocol_hash).is_ok());
    }

    #[test]
    fn every_corruption_is_caught() {
        let mut img = image(100);
        seal(&mut img, 1500).unwrap();
        let hash = 0xDEAD_BEEF_0123_4567;
        for at in 0..1500 {
            let mut bad = img;
            bad[at] ^= 0x01;
            assert!(verify(&bad, None, hash).is_err(), "flip at {at} not caught");
        }
    }

    #[test]
    fn wrong_chip_and_protocol() {
        let mut img = image(10);
        seal(&mut img, 1200).unwrap();
        let hash = 0xDEAD_BEEF_0123_4567;
        assert_eq!(
            verify(&img, Some(ChipId::Stm32g431cb), hash),
            Err(ImageError::WrongChip {
                expected: ChipId::Stm32g431cb,
                found: ChipId::Stm32g474re
            })
        );
        assert!(matches!(
            verify(&img, None, hash + 1),
            Err(ImageError::WrongProtocol { .. })
        ));
    }

    #[test]
    fn whole_image_must_be_covered() {
        let mut img = image(100);
        let hash = 0xDEAD_BEEF_0123_4567;
        seal(&mut img, 1500).unwrap();
        // `verify` accepts bytes after the sealed length (the firmware checks inside its whole
        // flash); `verify_whole` does not: they would be flashed unchecked.
        assert!(verify(&img, None, hash).is_ok());
        assert_eq!(
            verify_whole(&img, None, hash),
            Err(ImageError::NotCovered {
                sealed: 1500,
                image: 2048
            })
        );
        assert!(verify_whole(&img[..1500], None, hash).is_ok());
        let len = img.len();
        seal(&mut img, len).unwrap();
        assert!(verify_whole(&img, None, hash).is_ok());
    }

    #[test]
    fn bad_lengths() {
        let mut img = image(10);
        assert!(seal(&mut img, 10).is_err());
        assert!(seal(&mut img, 4096).is_err());
        assert_eq!(verify(&img[..100], None, 0), Err(ImageError::TooShort));
        assert_eq!(header_of(&[0u8; 2048]), Err(ImageError::BadMagic));
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        // A cheap deterministic fuzz: xorshift bytes through every entry point.
        let mut s: u32 = 0x1234_5678;
        let mut buf = [0u8; 1200];
        for round in 0..200 {
            for b in buf.iter_mut() {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                *b = s as u8;
            }
            if round % 2 == 0 {
                buf[HEADER_OFFSET..HEADER_OFFSET + 4].copy_from_slice(&MAGIC.to_le_bytes());
            }
            let n = (s as usize) % buf.len();
            let _ = verify(&buf[..n], None, 0);
            let _ = header_of(&buf[..n]);
            let _ = seal(&mut buf[..n], n);
            let _ = elf::load_segments(&buf[..n]).map(|s| s.count());
        }
    }
}
