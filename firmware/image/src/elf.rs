//! Just enough of ELF32 (little endian, as linked for Cortex-M) to find the bytes an image puts
//! into flash: the `PT_LOAD` program headers with file data, by physical (load) address.
//!
//! With the `std` feature, [`flat_image`] assembles them into the byte string the chip will hold
//! and [`seal_elf`] patches the header's length and CRC back into the ELF file.

use crate::ImageError;

/// One loadable segment with file data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    /// Physical (load) address.
    pub paddr: u32,
    /// Offset of the data in the file.
    pub offset: u32,
    /// Bytes of data in the file.
    pub filesz: u32,
    /// Virtual (run-time) address.
    pub vaddr: u32,
    /// Bytes the segment occupies in memory (data plus zero-filled `.bss`).
    pub memsz: u32,
}

/// Why an ELF file was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElfError {
    /// Not an ELF file.
    NotElf,
    /// Not 32-bit little-endian (a Cortex-M image is).
    NotElf32Le,
    /// A header or segment points outside the file.
    Truncated,
    /// No loadable segment lies in the flash range.
    NoFlashSegments,
    /// Segments overlap.
    Overlap,
    /// The flash contents do not fit the output buffer or the flash.
    TooLarge,
    /// A loadable segment lies (partly) outside the flash the image is for: a programmer would
    /// write it (another flash region, the option bytes) without the image CRC covering it.
    OutsideFlash {
        /// Its load address.
        paddr: u32,
        /// Its length in bytes.
        len: u32,
    },
    /// The header in the image is invalid.
    Image(ImageError),
}

impl core::fmt::Display for ElfError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ElfError::NotElf => write!(f, "not an ELF file"),
            ElfError::NotElf32Le => write!(f, "not a 32-bit little-endian ELF file"),
            ElfError::Truncated => write!(f, "ELF file truncated"),
            ElfError::NoFlashSegments => write!(f, "no loadable segment in flash"),
            ElfError::Overlap => write!(f, "loadable segments overlap"),
            ElfError::TooLarge => write!(f, "image larger than the flash"),
            ElfError::OutsideFlash { paddr, len } => write!(
                f,
                "loadable segment at {paddr:#010x} ({len} bytes) lies outside the flash \
                 the image is for, where the image CRC does not cover it"
            ),
            ElfError::Image(e) => write!(f, "{e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ElfError {}

impl From<ImageError> for ElfError {
    fn from(e: ImageError) -> Self {
        ElfError::Image(e)
    }
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, ElfError> {
    let s = b.get(at..at + 2).and_then(|s| s.try_into().ok());
    Ok(u16::from_le_bytes(s.ok_or(ElfError::Truncated)?))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, ElfError> {
    let s = b.get(at..at + 4).and_then(|s| s.try_into().ok());
    Ok(u32::from_le_bytes(s.ok_or(ElfError::Truncated)?))
}

const PT_LOAD: u32 = 1;

/// The loadable segments with file data, in file order.
pub fn load_segments(elf: &[u8]) -> Result<impl Iterator<Item = Segment> + '_, ElfError> {
    if elf.get(..4) != Some(b"\x7fELF".as_slice()) {
        return Err(ElfError::NotElf);
    }
    // EI_CLASS = 1 (32 bit), EI_DATA = 1 (little endian).
    if elf.get(4) != Some(&1) || elf.get(5) != Some(&1) {
        return Err(ElfError::NotElf32Le);
    }
    let phoff = u32_at(elf, 28)? as usize;
    let phentsize = u16_at(elf, 42)? as usize;
    let phnum = u16_at(elf, 44)? as usize;
    if phentsize < 32 {
        return Err(ElfError::Truncated);
    }
    let table_end = phoff
        .checked_add(phentsize.checked_mul(phnum).ok_or(ElfError::Truncated)?)
        .ok_or(ElfError::Truncated)?;
    if table_end > elf.len() {
        return Err(ElfError::Truncated);
    }
    // Validate every entry up front so that the iterator itself cannot fail.
    for i in 0..phnum {
        let at = phoff + i * phentsize;
        let offset = u32_at(elf, at + 4)? as usize;
        let filesz = u32_at(elf, at + 16)? as usize;
        if u32_at(elf, at)? == PT_LOAD && offset.checked_add(filesz).is_none_or(|e| e > elf.len()) {
            return Err(ElfError::Truncated);
        }
    }
    Ok((0..phnum).filter_map(move |i| {
        let at = phoff + i * phentsize;
        let p_type = u32_at(elf, at).ok()?;
        let seg = segment_at(elf, at)?;
        (p_type == PT_LOAD && seg.filesz > 0).then_some(seg)
    }))
}

/// Every loadable segment, those without file data (`.bss`, stacks) included.
pub fn all_load_segments(elf: &[u8]) -> Result<impl Iterator<Item = Segment> + '_, ElfError> {
    // Reuse the validation of `load_segments`, then walk the table again without the filter.
    load_segments(elf)?.for_each(drop);
    let phoff = u32_at(elf, 28)? as usize;
    let phentsize = u16_at(elf, 42)? as usize;
    let phnum = u16_at(elf, 44)? as usize;
    Ok((0..phnum).filter_map(move |i| {
        let at = phoff + i * phentsize;
        (u32_at(elf, at).ok()? == PT_LOAD).then_some(())?;
        segment_at(elf, at)
    }))
}

fn segment_at(elf: &[u8], at: usize) -> Option<Segment> {
    Some(Segment {
        offset: u32_at(elf, at + 4).ok()?,
        vaddr: u32_at(elf, at + 8).ok()?,
        paddr: u32_at(elf, at + 12).ok()?,
        filesz: u32_at(elf, at + 16).ok()?,
        memsz: u32_at(elf, at + 20).ok()?,
    })
}

/// Flash contents of `elf` for a flash at `origin` of `size` bytes, written into `out`.
///
/// Gaps between segments hold `fill`: what the memory holds where nothing is written (0xFF for
/// erased STM32 flash, 0x00 for QEMU's zeroed ROM). Returns the image length (origin to the end
/// of the last segment).
pub fn flat_image_into(
    elf: &[u8],
    origin: u32,
    size: u32,
    fill: u8,
    out: &mut [u8],
) -> Result<usize, ElfError> {
    let end_of = |s: &Segment| s.paddr as u64 + s.filesz as u64;
    let in_flash = |s: &Segment| s.paddr >= origin && end_of(s) <= origin as u64 + size as u64;
    let mut len = 0usize;
    for s in load_segments(elf)?.filter(in_flash) {
        len = len.max((end_of(&s) - origin as u64) as usize);
    }
    if len == 0 {
        return Err(ElfError::NoFlashSegments);
    }
    let dst_all = out.get_mut(..len).ok_or(ElfError::TooLarge)?;
    dst_all.fill(fill);
    // Mark written bytes to detect overlaps without a heap: check pairwise instead.
    let segs = load_segments(elf)?.filter(in_flash);
    for (i, a) in segs.enumerate() {
        for b in load_segments(elf)?.filter(in_flash).skip(i + 1) {
            if (a.paddr as u64) < end_of(&b) && (b.paddr as u64) < end_of(&a) {
                return Err(ElfError::Overlap);
            }
        }
        let start = (a.paddr - origin) as usize;
        let src = elf
            .get(a.offset as usize..a.offset as usize + a.filesz as usize)
            .ok_or(ElfError::Truncated)?;
        dst_all
            .get_mut(start..start + src.len())
            .ok_or(ElfError::TooLarge)?
            .copy_from_slice(src);
    }
    Ok(len)
}

/// The first loadable segment with file data that is not wholly inside the flash at `origin`
/// of `size` bytes, as [`ElfError::OutsideFlash`]: [`flat_image_into`] leaves such a segment
/// out of the image (and so out of its CRC), but a programmer given the ELF file writes it.
pub fn check_in_flash(elf: &[u8], origin: u32, size: u32) -> Result<(), ElfError> {
    let end = origin as u64 + size as u64;
    match load_segments(elf)?.find(|s| s.paddr < origin || s.paddr as u64 + s.filesz as u64 > end) {
        Some(s) => Err(ElfError::OutsideFlash {
            paddr: s.paddr,
            len: s.filesz,
        }),
        None => Ok(()),
    }
}

/// File offset of the flash byte at `addr`, if a segment holds it.
pub fn file_offset_of(elf: &[u8], addr: u32) -> Result<Option<usize>, ElfError> {
    Ok(load_segments(elf)?
        .find(|s| addr >= s.paddr && (addr as u64) < s.paddr as u64 + s.filesz as u64)
        .map(|s| (s.offset + (addr - s.paddr)) as usize))
}

/// The flash contents of `elf` as a vector (see [`flat_image_into`]).
#[cfg(feature = "std")]
pub fn flat_image(
    elf: &[u8],
    origin: u32,
    size: u32,
    fill: u8,
) -> Result<std::vec::Vec<u8>, ElfError> {
    let mut out = std::vec![0u8; size as usize];
    let len = flat_image_into(elf, origin, size, fill, &mut out)?;
    out.truncate(len);
    Ok(out)
}

/// Seals an ELF file in place: computes length and CRC over its flash contents and patches
/// them into the header bytes inside the file. Returns the sealed header. Refuses a loadable
/// segment outside the flash ([`check_in_flash`]): the CRC could not cover it.
#[cfg(feature = "std")]
pub fn seal_elf(
    elf: &mut [u8],
    origin: u32,
    size: u32,
    fill: u8,
) -> Result<crate::Header, ElfError> {
    // Every byte the ELF file loads must be in the image the CRC covers.
    check_in_flash(elf, origin, size)?;
    let mut flat = flat_image(elf, origin, size, fill)?;
    let len = flat.len();
    let header = crate::seal(&mut flat, len)?;
    let hdr_addr = origin + crate::HEADER_OFFSET as u32;
    let at = file_offset_of(elf, hdr_addr)?.ok_or(ElfError::Image(ImageError::TooShort))?;
    let src = flat
        .get(crate::HEADER_OFFSET..crate::HEADER_OFFSET + crate::HEADER_LEN)
        .ok_or(ElfError::Truncated)?;
    elf.get_mut(at..at + crate::HEADER_LEN)
        .ok_or(ElfError::Truncated)?
        .copy_from_slice(src);
    Ok(header)
}
