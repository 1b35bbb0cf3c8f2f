//! Time to update one node over the bus, classic CAN at 1 Mbit/s and CAN FD at 1/5 Mbit/s:
//! the real core's update logic and embassy-boot on the simulated STM32G4 flash
//! (`vlca_sim::flash`: the data sheet's page-erase and double-word program times), the frames
//! on the simulated bus (`vlca_sim::bus`: their stuffed bit times), and the same transfer from
//! the worst-case frame model of `protocol/src/busload.rs`. Then several nodes at once
//! (`vlca_sim::update::FleetRig`: the stream `vlca flash --bus` sends, broadcast blocks): four
//! nodes on one bus, and twelve on three independent buses (three rigs stepped side by side in
//! simulated time, as the host's one thread per bus runs them), with the bus load during the
//! update. docs/flashing.md ("Update over the bus", "Figures") quotes what this prints.
//!
//! ```text
//! cargo run -p vlca-sim --example update_time
//! ```

use std::mem::size_of;
use vlca_firmware::update::Updater;
use vlca_firmware::Node;
use vlca_image::ChipId;
use vlca_protocol::busload::{cycle_load, TelemetryChoice, CLASSIC_1M, FD_1M_5M};
use vlca_protocol::update::{CLASSIC_BLOCK_LEN, FD_BLOCK_LEN, SIGNATURE_LEN};
use vlca_protocol::NodeId;
use vlca_sim::bus::BusConfig;
use vlca_sim::flash::{PAGE_BYTES, PAGE_ERASE_NS, WORD_BYTES, WORD_PROGRAM_NS};
use vlca_sim::update::{
    host_update, sealed_image, BootOutcome, FleetRig, FleetTiming, HostPhase, Layout, RunEnd,
    RunTiming, Sharing, Signer, UpdateRig, RIG_NODE,
};

/// The G474 figure's image length, bytes: about the G474 image with the update logic
/// (docs/performance.md, "Board images": 148 028 B when this was written), rounded up to pages.
const G474_IMAGE_LEN: usize = 73 * 2048;

/// `vlca flash --bus`'s sharing: broadcast, a node's open window held 60 ms for the others'.
const SHARING: Sharing = Sharing {
    broadcast: true,
    hold_us: 60_000,
};

/// One board of `chip` on `layout` holding `images[0]` (version 0.1.0) updated over the bus to
/// `images[1]` (0.2.0, signed `sig`), then booted: the transfer's timing and the swap's flash
/// time, s.
fn one_node(
    layout: Layout,
    chip: ChipId,
    signer: &Signer,
    images: [&[u8]; 2],
    sig: &[u8; 64],
    fd: bool,
    seed: u64,
) -> (RunTiming, f64) {
    let node = NodeId::actuator(RIG_NODE).expect("an actuator id");
    let rig = UpdateRig::new(layout, chip, signer.public_key(), images[0], seed);
    assert_eq!(
        rig.boot(),
        BootOutcome::Image {
            version: [0, 1, 0],
            trial: false
        }
    );
    let mut app = rig.app();
    let mut host = host_update(node, images[1], sig, fd).unwrap();
    let (end, t) = rig.run_bus(&mut app, &mut host, BusConfig::default(), 120_000);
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
    (t, swap_s)
}

/// A bus of `nodes` boards (flash seeds from `seed`) holding `v1`, ready to take `v2`.
fn fleet(
    nodes: usize,
    seed: u64,
    v1: &[u8],
    v2: &[u8],
    sig: &[u8; 64],
    fd: bool,
    signer: &Signer,
) -> FleetRig {
    let rigs = (0..nodes)
        .map(|i| {
            UpdateRig::new(
                Layout::G431,
                ChipId::Stm32g431cb,
                signer.public_key(),
                v1,
                seed + i as u64,
            )
        })
        .collect();
    FleetRig::new(rigs, v2, sig, fd, SHARING, BusConfig::default()).expect("a valid fleet")
}

/// Checks that every node of `rig` marked the image and boots it as a trial; returns the
/// longest swap, s.
fn check_updated(rig: &FleetRig) -> f64 {
    for s in rig.sessions() {
        assert_eq!(s.phase(), HostPhase::Done, "node {}", s.node());
    }
    let boots = rig.boot_all();
    for (o, _) in &boots {
        assert_eq!(
            *o,
            BootOutcome::Image {
                version: [0, 2, 0],
                trial: true
            }
        );
    }
    boots.iter().map(|b| b.1).fold(0.0, f64::max)
}

fn main() {
    let layout = Layout::G431;
    let len = layout.active_bytes() as usize;
    let signer = Signer::from_seed([42; 32]);
    let v1 = sealed_image(len, ChipId::Stm32g431cb, [0, 1, 0], 1);
    let v2 = sealed_image(len, ChipId::Stm32g431cb, [0, 2, 0], 2);
    let sig = signer.sign(&v2);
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
        let (t, swap_s) = one_node(
            layout,
            ChipId::Stm32g431cb,
            &signer,
            [&v1, &v2],
            &sig,
            fd,
            1,
        );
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

    // The G474: its partition map (232 KiB active), an image of about the G474 image's size.
    let g474 = Layout::of_chip(ChipId::Stm32g474re).expect("the G474 map has 2 KiB pages");
    let g474_len = G474_IMAGE_LEN;
    let g474_v1 = sealed_image(g474_len, ChipId::Stm32g474re, [0, 1, 0], 3);
    let g474_v2 = sealed_image(g474_len, ChipId::Stm32g474re, [0, 2, 0], 4);
    let g474_sig = signer.sign(&g474_v2);
    println!();
    println!(
        "STM32G474 (dual-bank map: state {} KiB, active {} KiB, update {} KiB), a {g474_len}-byte image (about the",
        g474.state_pages * 2,
        g474.active_pages * 2,
        g474.dfu_pages * 2
    );
    println!("G474 image with the update logic, docs/performance.md), the same flash times; the swap covers the whole");
    println!("active partition, whatever the image's length:");
    println!();
    println!("| bus | blocks | transfer (begin to reset) | of which flash stalls | swap at the next boot | total |");
    println!("|---|---|---|---|---|---|");
    for (name, fd) in [("classic 1 Mbit/s", false), ("CAN FD 1/5 Mbit/s", true)] {
        let images = [g474_v1.as_slice(), g474_v2.as_slice()];
        let (t, swap_s) = one_node(g474, ChipId::Stm32g474re, &signer, images, &g474_sig, fd, 5);
        let block = if fd { FD_BLOCK_LEN } else { CLASSIC_BLOCK_LEN };
        println!(
            "| {name} | {} | {:.2} s | {:.2} s | {swap_s:.2} s | **{:.2} s** |",
            (SIGNATURE_LEN + g474_len).div_ceil(block),
            t.elapsed_s,
            t.flash_s,
            t.elapsed_s + swap_s,
        );
    }

    println!();
    println!("Several nodes at once (FleetRig: the host's stream of `vlca flash --bus`, broadcast blocks, a node");
    println!("that fell behind served alone, at most 4000 frames/s: `vlca flash`'s default --rate), the same image");
    println!("and flash; each bus has its own simulated wire and host thread, so three buses run side by side and");
    println!("take the slowest bus's time:");
    println!();
    println!("| bus | nodes | transfer (begin to last reset) | swap at the next boot | total | bus busy during the transfer |");
    println!("|---|---|---|---|---|---|");
    let mut loads = Vec::new();
    for (name, fd) in [("classic 1 Mbit/s", false), ("CAN FD 1/5 Mbit/s", true)] {
        // One bus of four.
        let mut one = fleet(4, 10, &v1, &v2, &sig, fd, &signer);
        let t = one.run(120_000);
        let swap = check_updated(&one);
        println!(
            "| {name} | 4 on 1 bus | {:.2} s | {swap:.2} s | **{:.2} s** | {:.2} s ({:.0} %) |",
            t.elapsed_s,
            t.elapsed_s + swap,
            t.bus_busy_s,
            100.0 * t.bus_load()
        );
        loads.push((name, fd, t.bus_load()));
        // Three buses of four, stepped side by side in simulated time.
        let mut three: Vec<FleetRig> = (0..3)
            .map(|b| fleet(4, 100 * (b + 1), &v1, &v2, &sig, fd, &signer))
            .collect();
        let mut ms = 0;
        while three.iter().any(|r| !r.finished()) && ms < 120_000 {
            for r in three.iter_mut().filter(|r| !r.finished()) {
                r.step_ms();
            }
            ms += 1;
        }
        let times: Vec<FleetTiming> = three.iter().map(FleetRig::timing).collect();
        let swaps: Vec<f64> = three.iter().map(check_updated).collect();
        let slowest = times.iter().map(|t| t.elapsed_s).fold(0.0, f64::max);
        let swap = swaps.iter().copied().fold(0.0, f64::max);
        let load = times.iter().map(FleetTiming::bus_load).fold(0.0, f64::max);
        println!(
            "| {name} | 12 on 3 buses (4 each) | {slowest:.2} s (buses {}) | {swap:.2} s | **{:.2} s** | {:.0} % (busiest bus) |",
            times
                .iter()
                .map(|t| format!("{:.2}", t.elapsed_s))
                .collect::<Vec<_>>()
                .join(", "),
            slowest + swap,
            100.0 * load
        );
    }
    println!();
    for (name, fd, load) in loads {
        let bus = if fd { FD_1M_5M } else { CLASSIC_1M };
        let stream = cycle_load(&bus, 4, TelemetryChoice::Fast, 1000, 10)
            .expect("the stream's frames encode")
            .load();
        println!(
            "{name}: the bus is {:.0} % busy during the update of 4 nodes (blocks, acknowledgements and the nodes' own \
             1 kHz telemetry); a 1 kHz setpoint stream of the same 4 nodes alone needs {:.0} % (worst case).",
            100.0 * load,
            100.0 * stream as f64,
        );
    }
    println!("An update never shares a bus with a running stream: a node takes an update only while disabled (an");
    println!("enabled node, one a stream drives, answers the begin with `not_disabled`), so a robot is updated at rest.");
    println!();
    println!("Not included: the signature check's CPU time (SHA-512 over the image and one Ed25519 verification,");
    println!("not measured on the chip), the reset itself and the new image's start-up.");
    println!(
        "RAM (size_of on the host): the update logic adds {} bytes to the Node ({} bytes in all).",
        size_of::<Updater>(),
        size_of::<Node>()
    );
}
