//! The bootloader of the vlca STM32G474RE image: embassy-boot's power-fail-safe A/B swap with
//! trial boot and rollback, on the partition map of `memory.x` (docs/flashing.md, "Partition
//! maps"). Flash it once with the probe (`cargo run --release`); the application goes to ACTIVE.
#![no_std]
#![no_main]

/// The G474's flash page in dual-bank mode (RM0440 §3.3.1).
const PAGE_SIZE: usize = 2048;

/// The six gate-driver inputs of the generic G474 board (docs/flashing.md, "Pin map").
macro_rules! bridge_pins {
    ($p:ident) => {
        [
            $p.PA8.into(),
            $p.PB13.into(),
            $p.PA9.into(),
            $p.PB14.into(),
            $p.PA10.into(),
            $p.PB15.into(),
        ]
    };
}

/// The chip, for its partition map (the NMI handler's ECC check).
const CHIP: vlca_image::ChipId = vlca_image::ChipId::Stm32g474re;

#[path = "../../boot-common.rs"]
mod common;
