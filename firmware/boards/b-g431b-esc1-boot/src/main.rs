//! The bootloader of the vlca B-G431B-ESC1 image: embassy-boot's power-fail-safe A/B swap with
//! trial boot and rollback, on the partition map of `memory.x` (docs/flashing.md, "Partition
//! maps"). It builds and fits its 16 KiB partition, but the application does not fit the
//! G431's ACTIVE partition yet, so this board still runs its image without a bootloader.
#![no_std]
#![no_main]

/// The G431's flash page (RM0440 §3.3.1).
const PAGE_SIZE: usize = 2048;

/// The six gate-driver inputs of the B-G431B-ESC1 (UM2516; docs/flashing.md, "Pin map").
macro_rules! bridge_pins {
    ($p:ident) => {
        [
            $p.PA8.into(),
            $p.PC13.into(),
            $p.PA9.into(),
            $p.PA12.into(),
            $p.PA10.into(),
            $p.PB15.into(),
        ]
    };
}

/// The chip, for its partition map (the NMI handler's ECC check).
const CHIP: vlca_image::ChipId = vlca_image::ChipId::Stm32g431cb;

#[path = "../../boot-common.rs"]
mod common;
