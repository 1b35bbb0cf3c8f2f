//! The update partitions of a dual-bank STM32G4 (feature `update`): state and DFU in bank 2,
//! written while the image runs from bank 1.
//!
//! Why not embassy-stm32's flash driver: it waits for every erase and program inside a
//! critical section, so a 2 KiB page erase (22 ms typical, 40 ms at most; DS12288, "Flash
//! memory characteristics") would hold off every interrupt, the independent watchdog's pet
//! included, whose 1 ms timeout would reset the chip. In dual-bank mode the CPU keeps fetching
//! from bank 1 while bank 2 is busy (RM0440 §3.3.8, read-while-write), so this driver waits
//! with interrupts on and pets the watchdog while it waits. Every wait is bounded in CPU
//! cycles; a flash that stays busy past it is an error, never a hang.
//!
//! The sequences are RM0440 §3.3.7 ("Flash program and erase operations"): unlock with the two
//! keys, clear the error flags, then a page erase (PER, BKER, PNB, STRT) or a double-word
//! program (PG, two word writes), waiting for BSY to clear. The data cache is switched off
//! during an operation and reset after it (RM0440 §3.3.4: the cache may hold a line of the
//! page that changed).

use core::sync::atomic::{fence, Ordering};
use embassy_stm32::pac;
use embassy_stm32::pac::iwdg::vals::Key;
use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use vlca_image::Region;

/// First address of bank 2 in dual-bank mode (RM0440 §3.3.1, Table 8).
pub const BANK2_ORIGIN: u32 = 0x0804_0000;
/// Bank 2's length on the 512 KiB parts, bytes.
pub const BANK2_LEN: u32 = 256 * 1024;
/// Page (erase unit) in dual-bank mode, bytes.
pub const PAGE: usize = 2048;
/// Programming unit: a double word.
pub const WORD: usize = 8;
/// Longest wait for one page erase, µs: twice the data sheet's 40 ms maximum.
const ERASE_TIMEOUT_US: u32 = 80_000;
/// Longest wait for one double-word program, µs: ten times the data sheet's 90 µs maximum.
const PROGRAM_TIMEOUT_US: u32 = 900;

/// Why an operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum FlashError {
    /// Offset or length outside the partition, or not a whole page or double word.
    OutOfBounds,
    /// The chip runs in single-bank mode (option bit DBANK = 0): the partitions' pages are
    /// 4 KiB there and writing would stall the code, so nothing is written.
    NotDualBank,
    /// The flash stayed busy past the bounded wait.
    Timeout,
    /// The flash reported an error (FLASH_SR: PROGERR, WRPERR, PGAERR, SIZERR or PGSERR).
    Status(u32),
}

impl NorFlashError for FlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            FlashError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            _ => NorFlashErrorKind::Other,
        }
    }
}

/// One partition in bank 2, addressed from its own origin (embassy-boot's partitions are).
/// `Clone`: the update storage builds a fresh updater over copies for every job; all copies
/// drive the one flash controller, from the one context that runs the update jobs.
#[derive(Clone, Copy, Debug)]
pub struct Bank2Partition {
    origin: u32,
    len: u32,
    /// CPU cycles per µs (the system clock), for the bounded waits.
    cycles_per_us: u32,
}

impl Bank2Partition {
    /// The partition `r`, or `None` when it is not whole pages inside bank 2.
    pub fn new(r: Region, sysclk_hz: u32) -> Option<Self> {
        let inside = r.origin >= BANK2_ORIGIN
            && r.end() <= BANK2_ORIGIN + BANK2_LEN
            && r.origin.is_multiple_of(PAGE as u32)
            && r.len.is_multiple_of(PAGE as u32)
            && r.len > 0;
        inside.then_some(Self {
            origin: r.origin,
            len: r.len,
            cycles_per_us: (sysclk_hz / 1_000_000).max(1),
        })
    }

    /// `[offset, offset + len)` inside the partition, as an absolute address.
    fn span(&self, offset: u32, len: usize) -> Result<u32, FlashError> {
        let end = u64::from(offset) + len as u64;
        if end > u64::from(self.len) {
            return Err(FlashError::OutOfBounds);
        }
        Ok(self.origin + offset)
    }

    /// Pets the watchdog until BSY clears, at most `timeout_us`; then the operation's status.
    fn wait(&self, timeout_us: u32) -> Result<(), FlashError> {
        let budget = timeout_us.saturating_mul(self.cycles_per_us);
        let start = cortex_m::peripheral::DWT::cycle_count();
        loop {
            pac::IWDG.kr().write(|w| w.set_key(Key::RESET));
            let sr = pac::FLASH.sr().read();
            if !sr.bsy() {
                let errors =
                    sr.progerr() || sr.wrperr() || sr.pgaerr() || sr.sizerr() || sr.pgserr();
                return if errors {
                    Err(FlashError::Status(sr.0))
                } else {
                    Ok(())
                };
            }
            if cortex_m::peripheral::DWT::cycle_count().wrapping_sub(start) > budget {
                return Err(FlashError::Timeout);
            }
        }
    }

    /// Checks the mode, unlocks, clears stale flags and switches the data cache off; `op`
    /// runs, then the cache is reset and restored and the controller locked again.
    fn with_unlocked(
        &self,
        op: impl FnOnce(&Self) -> Result<(), FlashError>,
    ) -> Result<(), FlashError> {
        if !pac::FLASH.optr().read().dbank() {
            return Err(FlashError::NotDualBank);
        }
        self.wait(ERASE_TIMEOUT_US)?;
        if pac::FLASH.cr().read().lock() {
            pac::FLASH.keyr().write_value(0x4567_0123);
            pac::FLASH.keyr().write_value(0xCDEF_89AB);
        }
        // Write-one-to-clear: every flag set now is cleared.
        let stale = pac::FLASH.sr().read();
        pac::FLASH.sr().write_value(stale);
        let cache = pac::FLASH.acr().read().dcen();
        pac::FLASH.acr().modify(|w| w.set_dcen(false));
        let result = op(self);
        pac::FLASH.cr().modify(|w| {
            w.set_pg(false);
            w.set_per(false);
        });
        pac::FLASH.acr().modify(|w| w.set_dcrst(true));
        pac::FLASH.acr().modify(|w| w.set_dcrst(false));
        pac::FLASH.acr().modify(|w| w.set_dcen(cache));
        pac::FLASH.cr().modify(|w| w.set_lock(true));
        result
    }
}

impl ErrorType for Bank2Partition {
    type Error = FlashError;
}

impl ReadNorFlash for Bank2Partition {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), FlashError> {
        let addr = self.span(offset, bytes.len())?;
        for (i, b) in bytes.iter_mut().enumerate() {
            // SAFETY: `span` keeps the address inside the partition, which is mapped flash.
            *b = unsafe { core::ptr::read_volatile((addr as usize + i) as *const u8) };
        }
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.len as usize
    }
}

impl NorFlash for Bank2Partition {
    const WRITE_SIZE: usize = WORD;
    const ERASE_SIZE: usize = PAGE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), FlashError> {
        if to < from || !(from as usize).is_multiple_of(PAGE) || !(to as usize).is_multiple_of(PAGE)
        {
            return Err(FlashError::OutOfBounds);
        }
        let start = self.span(from, (to - from) as usize)?;
        self.with_unlocked(|p| {
            for page in 0..(to - from) / PAGE as u32 {
                let index = (start - BANK2_ORIGIN) / PAGE as u32 + page;
                pac::FLASH.cr().modify(|w| {
                    w.set_per(true);
                    w.set_bker(true);
                    w.set_pnb(index as u8);
                });
                pac::FLASH.cr().modify(|w| w.set_strt(true));
                let done = p.wait(ERASE_TIMEOUT_US);
                pac::FLASH.cr().modify(|w| w.set_per(false));
                done?;
            }
            Ok(())
        })
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), FlashError> {
        if !(offset as usize).is_multiple_of(WORD) || !bytes.len().is_multiple_of(WORD) {
            return Err(FlashError::OutOfBounds);
        }
        let start = self.span(offset, bytes.len())?;
        self.with_unlocked(|p| {
            pac::FLASH.cr().modify(|w| w.set_pg(true));
            for (i, dw) in bytes.chunks_exact(WORD).enumerate() {
                let addr = start as usize + i * WORD;
                // `chunks_exact(8)`: both halves exist.
                let lo = u32::from_le_bytes(dw.first_chunk::<4>().copied().unwrap_or([0xFF; 4]));
                let hi = u32::from_le_bytes(dw.last_chunk::<4>().copied().unwrap_or([0xFF; 4]));
                // SAFETY: inside the partition (`span`), double-word aligned, PG set: the
                // two writes program one double word (RM0440 §3.3.7).
                unsafe {
                    core::ptr::write_volatile(addr as *mut u32, lo);
                    fence(Ordering::SeqCst);
                    core::ptr::write_volatile((addr + 4) as *mut u32, hi);
                }
                fence(Ordering::SeqCst);
                p.wait(PROGRAM_TIMEOUT_US)?;
            }
            Ok(())
        })
    }
}
