//! The update demo (feature `update`; docs/flashing.md, "The QEMU demo"): the image runs from
//! the ACTIVE partition behind `firmware/boards/qemu-bootloader` and takes updates over the
//! link into a RAM-backed flash (`qemu-flash.rs`), with the same core logic and embassy-boot
//! storage as the STM32 boards.
//!
//! The reset is emulated: a QEMU system reset would reload the ELF images (QEMU keeps them as
//! ROM blobs and copies them in again at every reset), undoing the swap, so [`reset`] jumps to
//! the bootloader's reset vector instead, as the core does after a reset. The two images
//! re-initialise their own RAM in their startup code; the peripherals this image uses (UART0,
//! SysTick) are set up again from scratch by the next boot.

use crate::flash::RamFlash;
use crate::partitions;
use vlca_firmware::update::embassy::{EmbassyBootStorage, StateGuard};
use vlca_firmware::update::UpdateConfig;
use vlca_firmware::Node;
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{CanFrame, FwVersion, Message};

/// The update storage: DFU and the guarded state partition of the RAM-backed flash.
pub type Storage = EmbassyBootStorage<RamFlash, StateGuard<RamFlash>>;

/// The emulator's test public key (`firmware/boards/keys/qemu-test-key.pub`). Its secret half is
/// published in `tests/pil` so that the harness can sign version 2: it is for QEMU only and must
/// never be given to a board (the boards' key, `update-key.pub`, is the owner's).
const TEST_PUBLIC_KEY: [u8; 32] = *include_bytes!("../../keys/qemu-test-key.pub");

/// The exit code of a `Quit` line that resets the emulated node instead of stopping QEMU: the
/// harness's power cycle (checks that a confirmed update stays).
pub const RESET_CODE: u8 = 0xFE;

/// The line this image sends when it has booted: an SLCAN version answer, unsolicited (the
/// harness waits for it after every emulated reset before it talks again).
pub const BOOT_BANNER: &[u8] = b"V0101\r";

/// Where this image's header lies, in the SSRAM1 alias.
pub const IMAGE_BASE: usize = (partitions::ALIAS + partitions::ACTIVE.0) as usize;

/// Bytes the image may span: the ACTIVE partition.
pub const IMAGE_MAX: usize = partitions::ACTIVE.1 as usize;

/// Configures the node's update and returns its storage.
pub fn init(node: &mut Node) -> Storage {
    node.set_update_config(UpdateConfig {
        chip: ChipId::Mps2An386,
        public_key: TEST_PUBLIC_KEY,
        max_image_len: partitions::ACTIVE.1,
    });
    EmbassyBootStorage::new(
        RamFlash::new(partitions::DFU),
        StateGuard::new(RamFlash::new(partitions::STATE)),
    )
}

/// The version in this image's header (as parsed by `vlca_image::Header`).
fn header_version() -> Option<FwVersion> {
    let mut hdr = [0u8; HEADER_LEN];
    for (i, b) in hdr.iter_mut().enumerate() {
        // SAFETY: inside the ACTIVE partition of SSRAM1 (through its alias), which always exists.
        *b = unsafe { ((IMAGE_BASE + HEADER_OFFSET + i) as *const u8).read_volatile() };
    }
    let [major, minor, patch] = Header::parse(&hdr).ok()?.fw_version;
    Some(FwVersion {
        major,
        minor,
        patch,
    })
}

/// A `VersionReply` reports the version of the image in ACTIVE (its header's), not the core
/// library's: the demo's two images are one build with two header versions. Other frames pass.
pub fn outgoing(frame: CanFrame) -> CanFrame {
    match vlca_protocol::decode(&frame) {
        Ok((node, Message::VersionReply { protocol_hash, .. })) => match header_version() {
            Some(firmware) => {
                let reply = Message::VersionReply {
                    firmware,
                    protocol_hash,
                };
                vlca_protocol::encode(node, &reply, frame.is_fd()).unwrap_or(frame)
            }
            None => frame,
        },
        _ => frame,
    }
}

/// The emulated reset: SysTick stopped (its reset state; this image enables no interrupt), then
/// a jump to the bootloader's reset vector with the bootloader's vector table and stack, whose
/// startup code runs as after a reset.
pub fn reset() -> ! {
    // SAFETY: SYST_CSR and VTOR are the core's SysTick control and vector table offset
    // registers; the bootloader's vector table is at 0x0 (read through the SSRAM1 alias).
    // `bootstrap` switches to the main stack at the bootloader's initial stack pointer and
    // branches to its reset handler; nothing of this image is used afterwards.
    unsafe {
        (*cortex_m::peripheral::SYST::PTR).csr.write(0);
        let vt = (partitions::ALIAS + partitions::BOOTLOADER.0) as *const u32;
        let (msp, entry) = (vt.read_volatile(), vt.add(1).read_volatile());
        (*cortex_m::peripheral::SCB::PTR)
            .vtor
            .write(partitions::BOOTLOADER.0);
        cortex_m::asm::bootstrap(msp as *const u32, entry as *const u32)
    }
}
