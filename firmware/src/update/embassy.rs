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
