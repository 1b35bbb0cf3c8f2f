// The bootloader of the STM32G4 images, shared by the `<board>-boot` crates (each includes it
// with `#[path]` and names its bridge pins). embassy-boot does the swap, the trial boot and the
// rollback; this file only wires it to the chip's flash, keeps the bridge off and carries the
// update public key.

use core::cell::RefCell;

use cortex_m_rt::{entry, exception};
use embassy_boot_stm32::{BootLoader, BootLoaderConfig};
use embassy_stm32::flash::{Flash, FLASH_BASE};
use embassy_stm32::gpio::{AnyPin, Level, Output, Speed};
use embassy_stm32::Peri;
use embassy_sync::blocking_mutex::Mutex;

/// The update public key (Ed25519, 32 raw bytes), from `firmware/boards/keys/update-key.pub`.
/// `memory.x` places it at `ORIGIN(BOOTLOADER) + 0x400`, where the application reads it
/// (`__vlca_update_key`) to check an image's signature before it marks the image for swap
/// (embassy-boot's `FirmwareUpdater::verify_and_mark_updated`). Replacing the file and
/// reflashing the bootloader rotates the key (docs/flashing.md, "Update keys").
#[link_section = ".update_key"]
#[used]
pub static UPDATE_KEY: [u8; 32] = *include_bytes!("keys/update-key.pub");

/// Swap page buffer: one flash page of the chip (embassy-boot copies page by page).
const PAGE: usize = crate::PAGE_SIZE;

/// Drives the six gate-driver inputs low for as long as the bootloader runs (a swap takes
/// seconds). At reset they are floating inputs held only by the drivers' pull-downs; the
/// application's glue takes them over as timer outputs.
fn bridge_low(pins: [Peri<'static, AnyPin>; 6]) {
    for pin in pins {
        // Forgotten, not dropped: dropping an `Output` returns the pin to a floating input.
        core::mem::forget(Output::new(pin, Level::Low, Speed::Low));
    }
}

#[entry]
fn main() -> ! {
    let p = embassy_stm32::init(Default::default());
    bridge_low(bridge_pins!(p));
    // The whole flash, addressed from its origin: on the dual-bank G474 the partitions span
    // both banks (ACTIVE in bank 1, state and DFU in bank 2), on the G431 it is the one bank.
    let flash = Mutex::new(RefCell::new(Flash::new_blocking(p.FLASH)));
    let linked = BootLoaderConfig::from_linkerfile_blocking(&flash, &flash, &flash);
    let active_offset = linked.active.offset();
    // The state partition behind the guard the application writes it through: without it a
    // power cut that tears the state page's erase can make the next boot redo a finished swap
    // (found by the power-cut sweep of `vlca-sim`, `sim/tests/update.rs`).
    let config = BootLoaderConfig {
        active: linked.active,
        dfu: linked.dfu,
        state: vlca_firmware::update::embassy::StateGuard::new(linked.state),
    };
    // A flash error here panics, and the panic handler resets: the swap resumes from its
    // progress words at the next boot, which is what makes a cut at any moment safe.
    let bl = BootLoader::prepare::<_, _, _, PAGE>(config);
    // SAFETY: ACTIVE holds an image linked for it (vector table first); `load` sets VTOR and
    // the stack pointer from it and jumps.
    unsafe { bl.load(FLASH_BASE as u32 + active_offset) }
}

/// A flash double ECC error raises the NMI (RM0440, "Error code correction"). A power cut tears
/// the double word being programmed, and `prepare_boot` reads the state partition's progress
/// words: there the read goes on with the word as the flash returns it, which embassy-boot
/// takes for written or not (the case the simulator's power-cut sweep covers). Any other NMI
/// resets the chip.
#[exception]
unsafe fn NonMaskableInt() {
    let eccr = embassy_stm32::pac::FLASH.eccr().read();
    if crate::CHIP
        .partitions()
        .is_some_and(|p| p.ecc_error_tolerated(eccr.0))
    {
        // ECCD is write-one-to-clear; the other bits written as 0 leave them as they are or off.
        embassy_stm32::pac::FLASH.eccr().write(|w| w.set_eccd(true));
        return;
    }
    cortex_m::peripheral::SCB::sys_reset()
}

/// A fault in the bootloader resets the chip; the bridge pins are inputs again during reset.
#[exception]
unsafe fn HardFault(_frame: &cortex_m_rt::ExceptionFrame) -> ! {
    cortex_m::peripheral::SCB::sys_reset()
}

/// A panic (a flash error during the swap) resets the chip, which resumes the swap.
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    cortex_m::peripheral::SCB::sys_reset()
}
