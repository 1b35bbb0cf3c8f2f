//! Time to update one node over the bus, classic CAN at 1 Mbit/s and CAN FD at 1/5 Mbit/s:
//! the real core's update logic and embassy-boot on the simulated STM32G4 flash
//! (`vlca_sim::flash`: the data sheet's page-erase and double-word program times), the frames
//! on the simulated bus (`vlca_sim::bus`: their stuffed bit times), and the same transfer from
//! the worst-case frame model of `protocol/src/busload.rs`. docs/flashing.md ("Update over the
//! bus") quotes what this prints.
//!
//! ```text
//! cargo run -p vlca-sim --example update_time
//! ```

use std::mem::size_of;
use vlca_firmware::update::Updater;
use vlca_firmware::Node;
use vlca_image::ChipId;
use vlca_protocol::busload::{CLASSIC_1M, FD_1M_5M};
use vlca_protocol::update::{CLASSIC_BLOCK_LEN, FD_BLOCK_LEN, SIGNATURE_LEN};
use vlca_protocol::NodeId;
use vlca_sim::bus::BusConfig;
use vlca_sim::flash::{PAGE_BYTES, PAGE_ERASE_NS, WORD_BYTES, WORD_PROGRAM_NS};
use vlca_sim::update::{
    host_update, sealed_image, BootOutcome, HostPhase, Layout, RunEnd, Signer, UpdateRig, RIG_NODE,
};

fn main() {
    let layout = Layout::G431;
    let len = layout.active_bytes() as usize;
    let signer = Signer::from_seed([42; 32]);
    let v1 = sealed_image(len, ChipId::Stm32g431cb, [0, 1, 0], 1);
    let v2 = sealed_image(len, ChipId::Stm32g431cb, [0, 2, 0], 2);
    let sig = signer.sign(&v2);
    let node = NodeId::actuator(RIG_NODE).expect("an actuator id");
    let pages = len.div_ceil(PAGE_BYTES) as u64;
    let page_ns = PAGE_ERASE_NS + (PAGE_BYTES / WORD_BYTES) as u64 * WORD_PROGRAM_NS;

    println!("Update over the bus: one node, STM32G431 layout (state 2 KiB, active 54 KiB, update 56 KiB),");
    println!("a {len}-byte image (the whole active partition), flash times from the STM32G431 data sheet");
    println!(
        "(page erase {:.2} ms, double word {:.2} us: one 2 KiB page {:.2} ms)",
        PAGE_ERASE_NS as f64 * 1e-6,
        WORD_PROGRAM_NS as f64 * 1e-3,
        page_ns as f64 * 1e-6
    );
    println!();
    println!("| bus | blocks | transfer (begin to reset) | of which flash stalls | bus busy | swap at the next boot | total | worst-case model |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, fd, model) in [
        ("classic 1 Mbit/s", false, CLASSIC_1M),
        ("CAN FD 1/5 Mbit/s", true, FD_1M_5M),
    ] {
        let rig = UpdateRig::new(layout, ChipId::Stm32g431cb, signer.public_key(), &v1, 1);
        assert_eq!(
            rig.boot(),
            BootOutcome::Image {
                version: [0, 1, 0],
                trial: false
            }
        );
        let mut app = rig.app();
        let mut host = host_update(node, &v2, &sig, fd).unwrap();
        let (end, t) = rig.run_bus(&mut app, &mut host, BusConfig::default(), 60_000);
        assert_eq!((end, host.phase()), (RunEnd::Reset, HostPhase::Done));
        rig.flash.borrow_mut().take_busy_ns();
        assert_eq!(
            rig.boot(),
            BootOutcome::Image {
                version: [0, 2, 0],
                trial: true
            }
        );
        let swap_s = rig.flash.borrow_mut().take_busy_ns() as f64 * 1e-9;
        // The worst-case model: every block at its stuffed worst-case length, one acknowledgement
        // per page, each page written after its blocks (the node cannot receive while it is
        // stalled), the swap's flash time: per active page two erases and two page programs.
        let block = if fd { FD_BLOCK_LEN } else { CLASSIC_BLOCK_LEN };
        let blocks = (SIGNATURE_LEN + len).div_ceil(block) as u64;
        let frame_len = block + 2;
        let model_bus = blocks * model.frame_ns(frame_len) + (pages + 2) * CLASSIC_1M.frame_ns(5);
        let model_flash = pages * page_ns;
        let model_swap = u64::from(layout.active_pages) * 2 * page_ns;
        let model = (model_bus + model_flash + model_swap) as f64 * 1e-9;
        println!(
            "| {name} | {blocks} | {:.2} s | {:.2} s | {:.2} s ({:.0} %) | {:.2} s | **{:.2} s** | {:.2} s |",
            t.elapsed_s,
            t.flash_s,
            t.bus_busy_s,
            100.0 * t.bus_busy_s / t.elapsed_s,
            swap_s,
            t.elapsed_s + swap_s,
            model,
        );
    }
    println!();
    println!("Not included: the signature check's CPU time (SHA-512 over the image and one Ed25519 verification,");
    println!("not measured on the chip), the reset itself and the new image's start-up.");
    println!(
        "RAM (size_of on the host): the update logic adds {} bytes to the Node ({} bytes in all).",
        size_of::<Updater>(),
        size_of::<Node>()
    );
}
