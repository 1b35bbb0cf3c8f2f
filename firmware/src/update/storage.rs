//! The seam between the update logic and the flash: what the core asks of the board's update
//! partition and bootloader state. [`super::embassy`] implements it over embassy-boot's
//! blocking updater; the unit tests use a RAM stand-in.

/// Why a storage operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StorageError {
    /// The flash refused an erase, a write or a read (or an offset out of the partition).
    Flash,
    /// The signature does not verify with the public key.
    BadSignature,
    /// The bootloader state forbids it (a trial boot not yet marked good).
    BadState,
    /// The partitions do not suit the update logic (an erase size above [`super::PAGE_LEN`]).
    Unsupported,
}

impl core::fmt::Display for StorageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            StorageError::Flash => "flash operation failed",
            StorageError::BadSignature => "signature does not verify",
            StorageError::BadState => "bootloader state forbids the operation",
            StorageError::Unsupported => "partition layout not supported",
        })
    }
}

/// What the bootloader says of the running image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BootState {
    /// A confirmed image (embassy-boot's `Boot`, `Revert` or `DfuDetach`).
    Confirmed,
    /// The bootloader has just swapped this image in (embassy-boot's `Swap`): unless it is
    /// marked good, the next reset rolls back.
    Trial,
}

/// The update partition and the bootloader state, as the core uses them. Every call is one
/// bounded flash job; the core makes at most one per [`crate::Node::update_service`].
pub trait UpdateStorage {
    /// Writes `data` at `offset` of the update partition, erasing the pages it covers first.
    /// `offset` is a multiple of [`super::PAGE_LEN`]; `data` is at most that long and a
    /// multiple of the flash's write size (8 bytes on the STM32G4).
    fn write_page(&mut self, offset: u32, data: &[u8]) -> Result<(), StorageError>;

    /// Verifies the Ed25519 `signature` over the SHA-512 of the first `image_len` bytes of the
    /// update partition with `public_key`, and only if it verifies marks the swap for the
    /// next boot.
    fn verify_and_mark(
        &mut self,
        public_key: &[u8; 32],
        signature: &[u8; 64],
        image_len: u32,
    ) -> Result<(), StorageError>;

    /// The bootloader's view of the running image.
    fn boot_state(&mut self) -> Result<BootState, StorageError>;

    /// Marks the running image good: the next reset keeps it.
    fn mark_booted(&mut self) -> Result<(), StorageError>;
}
