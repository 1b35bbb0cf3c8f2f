// The partition map of the QEMU update demo (mps2-an386), shared by the bootloader
// (`qemu-bootloader`), the updatable image (`qemu-update`: `qemu` with feature `update`), the
// harness (`tests/pil`) and the memory map test (`firmware/image/tests/memory_x.rs`),
// each including it with `#[path]`. The "flash" is ZBT SSRAM1 (4 MiB of RAM at 0x0): the
// machine has no flash controller, so `qemu-flash.rs` makes the RAM behave like the STM32G4's
// flash. The two `memory.x` files (`qemu-bootloader`, `qemu-update`) write the same numbers
// out; firmware/image/tests/memory_x.rs checks them against these and against embassy-boot's
// rules. docs/flashing.md, "The QEMU demo".

/// Erase page of the RAM-backed flash, bytes (the STM32G4's 2 KiB page).
pub const PAGE: u32 = 2048;
/// Programming unit, bytes (the STM32G4's double word).
pub const WRITE: u32 = 8;
/// QEMU aliases SSRAM1 at this address: the flash driver and the image check address the
/// partitions through it, so that no pointer is ever formed at address 0.
pub const ALIAS: u32 = 0x0040_0000;

/// The bootloader's code, from address 0 (where the core fetches its vector table at reset).
pub const BOOTLOADER: (u32, u32) = (0x0000_0000, 32 * 1024);
/// embassy-boot's state: magic and swap progress (2 + 4 words per ACTIVE page, 4 KiB needed).
pub const STATE: (u32, u32) = (0x0000_8000, 8 * 1024);
/// The running application.
pub const ACTIVE: (u32, u32) = (0x0001_0000, 256 * 1024);
/// The download slot: one page larger than ACTIVE, for embassy-boot's swap.
pub const DFU: (u32, u32) = (0x0005_0000, 256 * 1024 + 2048);
