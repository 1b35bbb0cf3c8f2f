//! A simulated STM32G4 flash that can lose its power at any write: the storage the firmware's
//! update logic and embassy-boot's bootloader run on in `vlca-sim` (docs/flashing.md, "Update
//! over the bus").
//!
//! - **Geometry** (RM0440, section 3.3 "FLASH functional description", "Flash memory
//!   organization" and "Flash main memory programming sequences"): 2 KiB pages, erased to
//!   0xFF; programmed one double word (8 bytes, 64 bits plus the 8 ECC bits) at a time, and
//!   only into an erased double word: programming a double word that is not erased sets
//!   PROGERR (RM0440, FLASH status register) and writes nothing, except a double word of
//!   zeros, which is allowed over any content. Reads are byte-wise.
//! - **Times** are the STM32G431 data sheet's typical figures (DS12589, section 5.3 "Operating
//!   conditions", "Flash memory characteristics" table; the G474's data sheet DS12288 gives the
//!   same): 81.69 µs to program a double word (t_prog), 22.02 ms to erase a page (t_ERASE).
//!   The data sheet is not in the repository; these figures are from it. Each operation adds
//!   its time to [`SimFlash::busy_ns`]: the core is stalled meanwhile (a single-bank chip stalls
//!   every fetch from flash while it erases or programs).
//! - **Power cut** ([`SimFlash::cut_at`]): operations (a page erase, a double-word program) are
//!   numbered from 0. The chosen one is torn, and every later operation fails: a torn erase
//!   leaves the page half-erased (each double word erased, untouched, or garbage), a torn
//!   program leaves the double word garbage. [`SimFlash::power_on`] restores the power, with
//!   the torn contents in place.
//!
//! [`SimPartition`] is an `embedded-storage` `NorFlash` window of a shared [`SimFlash`], the
//! stand-in for embassy's `BlockingPartition` (which borrows its flash for a lifetime; this one
//! shares it, so a test can keep the flash across reboots).

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};

/// Page (erase) size, bytes.
pub const PAGE_BYTES: usize = 2048;
/// Program unit: one double word, bytes.
pub const WORD_BYTES: usize = 8;
/// Typical double-word program time t_prog, ns (STM32G431 data sheet, "Flash memory
/// characteristics": 81.69 µs).
pub const WORD_PROGRAM_NS: u64 = 81_690;
/// Typical page erase time t_ERASE, ns (STM32G431 data sheet, "Flash memory characteristics":
/// 22.02 ms).
pub const PAGE_ERASE_NS: u64 = 22_020_000;

/// Why a flash operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimFlashError {
    /// The power is off (the operation was the cut one, or came after it).
    PowerLost,
    /// Offset or length not aligned to the operation's unit.
    NotAligned,
    /// Outside the flash.
    OutOfBounds,
    /// A double word that is not erased was programmed (PROGERR).
    NotErased,
}

impl NorFlashError for SimFlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            SimFlashError::NotAligned => NorFlashErrorKind::NotAligned,
            SimFlashError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            SimFlashError::PowerLost | SimFlashError::NotErased => NorFlashErrorKind::Other,
        }
    }
}

/// Operation counters and the accumulated busy time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FlashCounts {
    /// Page erases.
    pub page_erases: u64,
    /// Double words programmed.
    pub words: u64,
    /// Time the operations took, ns.
    pub busy_ns: u64,
}

/// The simulated flash (see the module docs).
#[derive(Clone, Debug)]
pub struct SimFlash {
    mem: Vec<u8>,
    /// Operations performed since creation (the cut one included).
    ops: u64,
    cut_at: Option<u64>,
    powered: bool,
    counts: FlashCounts,
    rng: u64,
}

impl SimFlash {
    /// An erased flash of `pages` pages; `seed` drives the garbage of torn operations.
    pub fn new(pages: usize, seed: u64) -> Self {
        Self {
            mem: vec![0xFF; pages * PAGE_BYTES],
            ops: 0,
            cut_at: None,
            powered: true,
            counts: FlashCounts::default(),
            rng: seed | 1,
        }
    }

    /// Size, bytes.
    pub fn len(&self) -> usize {
        self.mem.len()
    }

    /// True for a flash of no pages.
    pub fn is_empty(&self) -> bool {
        self.mem.is_empty()
    }

    /// The contents.
    pub fn bytes(&self) -> &[u8] {
        &self.mem
    }

    /// Writes `data` at `offset` directly (the factory image a probe programs); no time, no
    /// operation counted.
    pub fn load(&mut self, offset: usize, data: &[u8]) {
        if let Some(dst) = self.mem.get_mut(offset..offset + data.len()) {
            dst.copy_from_slice(data);
        }
    }

    /// Cuts the power at operation `op` (counted from creation): it is torn and every later
    /// one fails. `None` keeps the power on.
    pub fn cut_at(&mut self, op: Option<u64>) {
        self.cut_at = op;
    }

    /// True while the power is on.
    pub fn powered(&self) -> bool {
        self.powered
    }

    /// Restores the power (a reboot); no cut is armed afterwards.
    pub fn power_on(&mut self) {
        self.powered = true;
        self.cut_at = None;
    }

    /// Operations so far (page erases plus double-word programs, the torn one included).
    pub fn ops(&self) -> u64 {
        self.ops
    }

    /// Counters since creation.
    pub fn counts(&self) -> FlashCounts {
        self.counts
    }

    /// Busy time since the last call, ns (what stalled the core).
    pub fn take_busy_ns(&mut self) -> u64 {
        core::mem::take(&mut self.counts.busy_ns)
    }

    fn garbage(&mut self) -> u8 {
        // xorshift64: deterministic for a seed.
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 24) as u8
    }

    /// Starts one operation: `Ok(false)` runs it, `Ok(true)` tears it, `Err` when unpowered.
    fn begin_op(&mut self) -> Result<bool, SimFlashError> {
        if !self.powered {
            return Err(SimFlashError::PowerLost);
        }
        let torn = self.cut_at == Some(self.ops);
        self.ops += 1;
        if torn {
            self.powered = false;
        }
        Ok(torn)
    }

    fn erase_page(&mut self, page: usize) -> Result<(), SimFlashError> {
        let at = page * PAGE_BYTES;
        if self.begin_op()? {
            for w in 0..PAGE_BYTES / WORD_BYTES {
                let choice = self.garbage() % 3;
                for i in 0..WORD_BYTES {
                    let g = self.garbage();
                    let b = &mut self.mem[at + w * WORD_BYTES + i];
                    match choice {
                        0 => *b = 0xFF,
                        1 => {}
                        _ => *b = g,
                    }
                }
            }
            return Err(SimFlashError::PowerLost);
        }
        self.mem[at..at + PAGE_BYTES].fill(0xFF);
        self.counts.page_erases += 1;
        self.counts.busy_ns += PAGE_ERASE_NS;
        Ok(())
    }

    fn program_word(&mut self, at: usize, word: &[u8]) -> Result<(), SimFlashError> {
        if self.begin_op()? {
            for i in 0..WORD_BYTES {
                self.mem[at + i] = self.garbage();
            }
            return Err(SimFlashError::PowerLost);
        }
        let erased = self.mem[at..at + WORD_BYTES].iter().all(|&b| b == 0xFF);
        let zeros = word.iter().all(|&b| b == 0);
        self.counts.busy_ns += WORD_PROGRAM_NS;
        if !erased && !zeros {
            return Err(SimFlashError::NotErased);
        }
        self.mem[at..at + WORD_BYTES].copy_from_slice(word);
        self.counts.words += 1;
        Ok(())
    }
}

impl ErrorType for SimFlash {
    type Error = SimFlashError;
}

impl ReadNorFlash for SimFlash {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimFlashError> {
        if !self.powered {
            return Err(SimFlashError::PowerLost);
        }
        let at = offset as usize;
        let src = self
            .mem
            .get(at..at + bytes.len())
            .ok_or(SimFlashError::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.mem.len()
    }
}

impl NorFlash for SimFlash {
    const WRITE_SIZE: usize = WORD_BYTES;
    const ERASE_SIZE: usize = PAGE_BYTES;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimFlashError> {
        let (from, to) = (from as usize, to as usize);
        if from % PAGE_BYTES != 0 || to % PAGE_BYTES != 0 || from > to {
            return Err(SimFlashError::NotAligned);
        }
        if to > self.mem.len() {
            return Err(SimFlashError::OutOfBounds);
        }
        for page in from / PAGE_BYTES..to / PAGE_BYTES {
            self.erase_page(page)?;
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimFlashError> {
        let at = offset as usize;
        if at % WORD_BYTES != 0 || bytes.len() % WORD_BYTES != 0 {
            return Err(SimFlashError::NotAligned);
        }
        if at + bytes.len() > self.mem.len() {
            return Err(SimFlashError::OutOfBounds);
        }
        for (i, word) in bytes.chunks(WORD_BYTES).enumerate() {
            self.program_word(at + i * WORD_BYTES, word)?;
        }
        Ok(())
    }
}

/// A [`SimFlash`] shared by its partitions, the bootloader and the application: behind a mutex
/// so that a served simulation can run on its own thread.
#[derive(Clone, Debug)]
pub struct SharedFlash(std::sync::Arc<std::sync::Mutex<SimFlash>>);

impl SharedFlash {
    /// Shares `flash`.
    pub fn new(flash: SimFlash) -> Self {
        Self(std::sync::Arc::new(std::sync::Mutex::new(flash)))
    }

    /// The flash, to read (a poisoned lock still gives it: the flash has no invariant a panic
    /// elsewhere could break).
    pub fn borrow(&self) -> std::sync::MutexGuard<'_, SimFlash> {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The flash, to change (power cuts, busy time).
    pub fn borrow_mut(&self) -> std::sync::MutexGuard<'_, SimFlash> {
        self.borrow()
    }
}

/// A window `offset .. offset + size` of a shared [`SimFlash`], itself a `NorFlash`.
#[derive(Clone, Debug)]
pub struct SimPartition {
    flash: SharedFlash,
    offset: u32,
    size: u32,
}

impl SimPartition {
    /// The window; `offset` and `size` are whole pages.
    pub fn new(flash: &SharedFlash, offset: u32, size: u32) -> Self {
        assert!(offset as usize % PAGE_BYTES == 0 && size as usize % PAGE_BYTES == 0);
        Self {
            flash: flash.clone(),
            offset,
            size,
        }
    }

    /// The partition's bytes now.
    pub fn contents(&self) -> Vec<u8> {
        let f = self.flash.borrow();
        f.bytes()[self.offset as usize..(self.offset + self.size) as usize].to_vec()
    }

    fn check(&self, offset: u32, len: usize) -> Result<u32, SimFlashError> {
        if u64::from(offset) + len as u64 > u64::from(self.size) {
            return Err(SimFlashError::OutOfBounds);
        }
        Ok(self.offset + offset)
    }
}

impl ErrorType for SimPartition {
    type Error = SimFlashError;
}

impl ReadNorFlash for SimPartition {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimFlashError> {
        let at = self.check(offset, bytes.len())?;
        self.flash.borrow_mut().read(at, bytes)
    }

    fn capacity(&self) -> usize {
        self.size as usize
    }
}

impl NorFlash for SimPartition {
    const WRITE_SIZE: usize = WORD_BYTES;
    const ERASE_SIZE: usize = PAGE_BYTES;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimFlashError> {
        if to < from {
            return Err(SimFlashError::NotAligned);
        }
        let at = self.check(from, (to - from) as usize)?;
        self.flash.borrow_mut().erase(at, at + (to - from))
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimFlashError> {
        let at = self.check(offset, bytes.len())?;
        self.flash.borrow_mut().write(at, bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn program_needs_an_erased_word_and_every_operation_takes_its_time() {
        let mut f = SimFlash::new(2, 1);
        f.write(0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        assert_eq!(f.write(0, &[9; 8]), Err(SimFlashError::NotErased));
        // Zeros may be written over anything (the bootloader's progress marks).
        f.write(0, &[0; 8]).unwrap();
        assert_eq!(&f.bytes()[..8], &[0; 8]);
        assert_eq!(f.write(4, &[0; 8]), Err(SimFlashError::NotAligned));
        f.erase(0, 2048).unwrap();
        assert!(f.bytes()[..2048].iter().all(|&b| b == 0xFF));
        let c = f.counts();
        assert_eq!((c.page_erases, c.words), (1, 2));
        assert_eq!(c.busy_ns, 3 * WORD_PROGRAM_NS + PAGE_ERASE_NS);
        assert_eq!(f.ops(), 4);
    }

    #[test]
    fn a_cut_tears_its_operation_and_loses_every_later_one() {
        let mut f = SimFlash::new(2, 7);
        f.load(0, &[0x11; 4096]);
        // Op 0 erases page 0, op 1 is the torn erase of page 1.
        f.cut_at(Some(1));
        assert_eq!(f.erase(0, 4096), Err(SimFlashError::PowerLost));
        assert!(!f.powered());
        assert!(f.bytes()[..2048].iter().all(|&b| b == 0xFF));
        let page1 = &f.bytes()[2048..];
        let erased = page1
            .chunks(8)
            .filter(|w| w.iter().all(|&b| b == 0xFF))
            .count();
        let kept = page1
            .chunks(8)
            .filter(|w| w.iter().all(|&b| b == 0x11))
            .count();
        // Half-erased: some words erased, some kept, some garbage.
        assert!(
            erased > 0 && kept > 0 && erased + kept < 256,
            "{erased} {kept}"
        );
        assert_eq!(f.write(0, &[0; 8]), Err(SimFlashError::PowerLost));
        let mut b = [0u8; 1];
        assert_eq!(f.read(0, &mut b), Err(SimFlashError::PowerLost));
        f.power_on();
        f.write(0, &[1; 8]).unwrap();
        // A torn program leaves garbage in its double word only.
        f.cut_at(Some(f.ops() + 1));
        assert_eq!(f.write(8, &[2; 16]), Err(SimFlashError::PowerLost));
        assert_eq!(&f.bytes()[8..16], &[2; 8]);
        assert_ne!(&f.bytes()[16..24], &[2; 8]);
        assert!(f.bytes()[24..32].iter().all(|&b| b == 0xFF));
    }

    #[test]
    fn a_partition_stays_inside_its_window() {
        let flash = SharedFlash::new(SimFlash::new(4, 1));
        let mut p = SimPartition::new(&flash, 2048, 4096);
        p.write(0, &[5; 8]).unwrap();
        assert_eq!(&flash.borrow().bytes()[2048..2056], &[5; 8]);
        assert_eq!(p.write(4096, &[5; 8]), Err(SimFlashError::OutOfBounds));
        assert_eq!(p.erase(0, 6144), Err(SimFlashError::OutOfBounds));
        assert_eq!(p.capacity(), 4096);
    }
}
