// A NOR flash over ZBT SSRAM1 of mps2-an386, shared by `qemu-bootloader` and `qemu-update`
// (`qemu` with feature `update`) with `#[path]`; it needs `qemu-partitions.rs` as the sibling
// module `partitions`.
//
// The machine has no flash controller, so RAM stands in for the flash, with the STM32G4's rules
// (RM0440 §3.3.7, "Flash main memory programming sequence"), so that embassy-boot and the update
// storage run here as on the boards: erase in 2 KiB pages to 0xFF; program in aligned 8-byte
// double words, each of which must be erased, except for a double word of zeros, which may
// overwrite anything (the STM32G4 allows it; `StateGuard` relies on it). A write that breaks a
// rule fails without touching the memory, as PROGERR does on the chip.

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};

/// Why a flash operation was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RamFlashError {
    /// Outside the partition.
    OutOfBounds,
    /// Not on a page (erase) or double-word (program) boundary.
    NotAligned,
    /// Programming a double word that is not erased (with anything but zeros).
    NotErased,
}

impl NorFlashError for RamFlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            RamFlashError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            RamFlashError::NotAligned => NorFlashErrorKind::NotAligned,
            RamFlashError::NotErased => NorFlashErrorKind::Other,
        }
    }
}

/// One partition of the RAM-backed flash, addressed from its origin.
#[derive(Clone, Copy, Debug)]
pub struct RamFlash {
    /// Address of the partition's first byte (in the SSRAM1 alias on the target).
    base: usize,
    len: u32,
}

impl RamFlash {
    /// The partition `(origin, len)` of `partitions`.
    pub const fn new(region: (u32, u32)) -> Self {
        Self {
            base: (super::partitions::ALIAS + region.0) as usize,
            len: region.1,
        }
    }

    /// A partition over `memory` (the host tests of these rules, `tests/pil`).
    ///
    /// # Safety
    ///
    /// `memory` must outlive the partition and its copies, and nothing else may access it
    /// meanwhile.
    #[allow(dead_code)]
    pub unsafe fn over(memory: &mut [u8]) -> Self {
        Self {
            base: memory.as_mut_ptr() as usize,
            len: memory.len() as u32,
        }
    }

    /// The address of `offset..offset + n`, if inside the partition.
    fn range(&self, offset: u32, n: usize) -> Result<usize, RamFlashError> {
        let end = u64::from(offset) + n as u64;
        if end > u64::from(self.len) {
            return Err(RamFlashError::OutOfBounds);
        }
        Ok(self.base + offset as usize)
    }
}

fn read_byte(addr: usize) -> u8 {
    // SAFETY: `addr` lies in a partition (`RamFlash::range` checked it): on the target inside
    // the 4 MiB SSRAM1 alias, which always exists on mps2-an386 (`RamFlash::over`: the memory
    // its caller lent).
    unsafe { (addr as *const u8).read_volatile() }
}

fn write_byte(addr: usize, b: u8) {
    // SAFETY: as in `read_byte`; the partitions lie outside the running code and its RAM
    // (the bootloader writes ACTIVE and DFU, the application DFU and the state).
    unsafe { (addr as *mut u8).write_volatile(b) }
}

impl ErrorType for RamFlash {
    type Error = RamFlashError;
}

impl ReadNorFlash for RamFlash {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        let at = self.range(offset, bytes.len())?;
        for (a, b) in (at..).zip(bytes.iter_mut()) {
            *b = read_byte(a);
        }
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.len as usize
    }
}

impl NorFlash for RamFlash {
    const WRITE_SIZE: usize = super::partitions::WRITE as usize;
    const ERASE_SIZE: usize = super::partitions::PAGE as usize;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        let page = super::partitions::PAGE;
        // (`checked_rem`, not `is_multiple_of`: the host tests build this file at the workspace's
        // older MSRV.)
        if from.checked_rem(page) != Some(0) || to.checked_rem(page) != Some(0) {
            return Err(RamFlashError::NotAligned);
        }
        if from > to {
            return Err(RamFlashError::OutOfBounds);
        }
        let at = self.range(from, (to - from) as usize)?;
        for a in at..at + (to - from) as usize {
            write_byte(a, 0xFF);
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        let w = Self::WRITE_SIZE;
        if offset.checked_rem(w as u32) != Some(0) || bytes.len().checked_rem(w) != Some(0) {
            return Err(RamFlashError::NotAligned);
        }
        let at = self.range(offset, bytes.len())?;
        // Checked in full first: a refused write leaves the memory as it was.
        for (a, word) in (at..).step_by(w).zip(bytes.chunks(w)) {
            let erased = (a..a + w).all(|x| read_byte(x) == 0xFF);
            if !erased && word.iter().any(|&b| b != 0) {
                return Err(RamFlashError::NotErased);
            }
        }
        for (a, &b) in (at..).zip(bytes.iter()) {
            write_byte(a, b);
        }
        Ok(())
    }
}
