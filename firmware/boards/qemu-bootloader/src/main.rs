//! The bootloader of the vlca QEMU update demo (mps2-an386): embassy-boot's A/B swap with trial
//! boot and rollback, over ZBT SSRAM1 made to behave like flash (`qemu-flash.rs`), then a jump
//! to the image in ACTIVE. docs/flashing.md, "The QEMU demo".
//!
//! QEMU loads this ELF with `-kernel` (the core boots from its vector table at 0x0) and the
//! application's ELF into ACTIVE with `-device loader`. The application never resets the
//! machine (a QEMU system reset would reload both images and undo the swap): it jumps back here
//! through this vector table instead, which is what a reset does to the core.
#![no_std]
#![no_main]

// The bootloader uses every partition but its own.
#[allow(dead_code)]
#[path = "../../qemu-partitions.rs"]
mod partitions;

#[path = "../../qemu-flash.rs"]
mod flash;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use embassy_boot::{BootLoader, BootLoaderConfig, State};
use flash::RamFlash;
use vlca_firmware::update::embassy::StateGuard;

/// The swap's page buffer: one erase page.
const PAGE: usize = partitions::PAGE as usize;

#[repr(C, align(32))]
struct Aligned([u8; PAGE]);

#[entry]
fn main() -> ! {
    let config = BootLoaderConfig {
        active: RamFlash::new(partitions::ACTIVE),
        dfu: RamFlash::new(partitions::DFU),
        // The same guard as the application's update storage (and the STM32 bootloaders).
        state: StateGuard::new(RamFlash::new(partitions::STATE)),
    };
    let mut buf = Aligned([0; PAGE]);
    let mut bl = BootLoader::new(config);
    // What happened is printed over semihosting, for the harness's checks and its failure
    // messages. `prepare_boot` returns the state it found: `Swap` both when it swapped the new
    // image in and when it rolled an unconfirmed one back; a rollback leaves `Revert` behind.
    match bl.prepare_boot(&mut buf.0) {
        Ok(State::Swap) => match bl.read_state(&mut buf.0) {
            Ok(State::Revert) => hprintln!("vlca-boot: rolled back"),
            _ => hprintln!("vlca-boot: swapped (trial boot)"),
        },
        Ok(_) => {}
        Err(_) => {
            hprintln!("vlca-boot: flash error");
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    // SAFETY: the vector table of ACTIVE is read through the SSRAM1 alias, inside the 4 MiB
    // SSRAM1 of mps2-an386.
    let (msp, reset) = unsafe {
        let vt = (partitions::ALIAS + partitions::ACTIVE.0) as *const u32;
        (vt.read_volatile(), vt.add(1).read_volatile())
    };
    // SAFETY: VTOR is the SCB's vector table offset register; ACTIVE holds an image linked for
    // it (vector table first, `firmware/boards/qemu-update/memory.x`). `bootstrap` switches to
    // the main stack at the image's initial stack pointer and branches to its reset handler,
    // which initialises the image's RAM as after a reset.
    unsafe {
        (*cortex_m::peripheral::SCB::PTR)
            .vtor
            .write(partitions::ACTIVE.0);
        cortex_m::asm::bootstrap(msp as *const u32, reset as *const u32)
    }
}

/// A panic (embassy-boot asserts its partition rules) stops the emulator with a failure.
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
