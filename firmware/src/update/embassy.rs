//! [`UpdateStorage`] over embassy-boot's [`BlockingFirmwareUpdater`] (feature `embassy-boot`):
//! the update partition is written with `write_firmware`, the signature is verified and the swap
//! marked with `verify_and_mark_updated` (Ed25519 through embassy-boot's `ed25519-dalek`
//! feature), and the boot is marked good with `mark_booted`. The swap itself, the trial boot
//! and the rollback are embassy-boot's `BootLoader::prepare_boot`, in the board's bootloader.

use super::storage::{BootState, StorageError, UpdateStorage};
use super::PAGE_LEN;
use embassy_boot::{
    AlignedBuffer, BlockingFirmwareUpdater, FirmwareUpdaterConfig, FirmwareUpdaterError, State,
};
use embedded_storage::nor_flash::NorFlash;

/// The update partition (`dfu`) and the bootloader's state partition (`state`), for example two
/// `embassy_embedded_hal::flash::partition::BlockingPartition`s of the chip's flash.
///
/// Every operation builds a fresh updater over clones of the partitions, so that its record of
/// the last erased page never outlives one call: each [`UpdateStorage::write_page`] erases the
/// pages it covers, also after an aborted session that had written the same page.
pub struct EmbassyBootStorage<DFU, STATE> {
    dfu: DFU,
    state: STATE,
    // embassy-boot's largest alignment; the state partition's write size must fit it.
    aligned: AlignedBuffer<32>,
}

impl<DFU, STATE> EmbassyBootStorage<DFU, STATE>
where
    DFU: NorFlash + Clone,
    STATE: NorFlash + Clone,
{
    /// The storage over the two partitions.
    pub fn new(dfu: DFU, state: STATE) -> Self {
        Self {
            dfu,
            state,
            aligned: AlignedBuffer([0; 32]),
        }
    }

    /// Capacity of the update partition, bytes.
    pub fn dfu_capacity(&self) -> usize {
        self.dfu.capacity()
    }

    fn with<R>(
        &mut self,
        job: impl FnOnce(
            &mut BlockingFirmwareUpdater<'_, DFU, STATE>,
        ) -> Result<R, FirmwareUpdaterError>,
    ) -> Result<R, StorageError> {
        // `BlockingFirmwareState::new` requires a buffer of exactly the state's write size.
        let aligned = self
            .aligned
            .0
            .get_mut(..STATE::WRITE_SIZE)
            .ok_or(StorageError::Unsupported)?;
        let config = FirmwareUpdaterConfig {
            dfu: self.dfu.clone(),
            state: self.state.clone(),
        };
        let mut updater = BlockingFirmwareUpdater::new(config, aligned);
        job(&mut updater).map_err(|e| match e {
            FirmwareUpdaterError::Flash(_) => StorageError::Flash,
            FirmwareUpdaterError::Signature(_) => StorageError::BadSignature,
            FirmwareUpdaterError::BadState => StorageError::BadState,
        })
    }
}

impl<DFU, STATE> UpdateStorage for EmbassyBootStorage<DFU, STATE>
where
    DFU: NorFlash + Clone,
    STATE: NorFlash + Clone,
{
    fn write_page(&mut self, offset: u32, data: &[u8]) -> Result<(), StorageError> {
        // A fresh updater erases every page a call enters: a call must cover whole erase pages.
        if DFU::ERASE_SIZE > PAGE_LEN || PAGE_LEN % DFU::ERASE_SIZE != 0 {
            return Err(StorageError::Unsupported);
        }
        let end = u64::from(offset) + data.len() as u64;
        if end > self.dfu.capacity() as u64 || data.len() % DFU::WRITE_SIZE != 0 {
            return Err(StorageError::Flash);
        }
        self.with(|u| u.write_firmware(offset as usize, data))
    }

    fn verify_and_mark(
        &mut self,
        public_key: &[u8; 32],
        signature: &[u8; 64],
        image_len: u32,
    ) -> Result<(), StorageError> {
        // embassy-boot asserts this; refuse instead of panicking.
        if image_len as usize > self.dfu.capacity() {
            return Err(StorageError::Flash);
        }
        self.with(|u| u.verify_and_mark_updated(public_key, signature, image_len))
    }

    fn boot_state(&mut self) -> Result<BootState, StorageError> {
        self.with(|u| u.get_state()).map(|s| match s {
            State::Swap => BootState::Trial,
            State::Boot | State::Revert | State::DfuDetach => BootState::Confirmed,
        })
    }

    fn mark_booted(&mut self) -> Result<(), StorageError> {
        self.with(|u| u.mark_booted())
    }
}

/// The state partition as embassy-boot should see it: every erase that covers its first
/// double word (embassy-boot's magic) zeroes that word first.
///
/// Why: embassy-boot 0.7 marks a change of state (`mark_booted`, `mark_updated`, the end of a
/// rollback) by invalidating its swap progress, erasing the state partition, then writing the
/// new magic. A power cut *during* that erase can leave the page half-erased: the old `Swap`
/// magic still in place and some progress words erased again, so that the next
/// `prepare_boot` resumes a swap that was finished and mixes the two images. The power-cut
/// sweep of `vlca-sim` (`sim/tests/update.rs`) found this at the erase of `mark_booted`.
/// Zeroing the magic first makes any torn erase read as `Boot`: the flash keeps the image it
/// had (the new one after a swap, the old one after a rollback). The STM32G4 allows a double
/// word of zeros over any content (RM0440, FLASH status register: PROGERR is not raised for a
/// zero double word). This is not swap logic: the swap and its progress stay embassy-boot's.
///
/// Both sides must use it: the application's [`EmbassyBootStorage`] and the board's
/// bootloader (`BootLoaderConfig { state: StateGuard::new(state), .. }`).
#[derive(Clone, Debug)]
pub struct StateGuard<F> {
    inner: F,
}

impl<F> StateGuard<F> {
    /// Guards the state partition `inner`.
    pub const fn new(inner: F) -> Self {
        Self { inner }
    }
}

impl<F: embedded_storage::nor_flash::ErrorType> embedded_storage::nor_flash::ErrorType
    for StateGuard<F>
{
    type Error = F::Error;
}

impl<F: embedded_storage::nor_flash::ReadNorFlash> embedded_storage::nor_flash::ReadNorFlash
    for StateGuard<F>
{
    const READ_SIZE: usize = F::READ_SIZE;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        self.inner.read(offset, bytes)
    }

    fn capacity(&self) -> usize {
        self.inner.capacity()
    }
}

impl<F: NorFlash> NorFlash for StateGuard<F> {
    const WRITE_SIZE: usize = F::WRITE_SIZE;
    const ERASE_SIZE: usize = F::ERASE_SIZE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        if from == 0 && to > 0 {
            // The magic is one write unit at offset 0; 32 bytes cover every write size
            // embassy-boot supports.
            let zeros = [0u8; 32];
            if let Some(word) = zeros.get(..F::WRITE_SIZE) {
                self.inner.write(0, word)?;
            }
        }
        self.inner.erase(from, to)
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        self.inner.write(offset, bytes)
    }
}
