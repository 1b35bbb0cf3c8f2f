//! # vlca-pil
//!
//! The processor-in-the-loop harness of the board crates under `firmware/boards/` (which are
//! their own workspaces), a std test crate of the main workspace:
//!
//! - [`qemu`]: boots the QEMU image (mps2-an386, `-icount shift=0`) and talks to it over TCP in
//!   the line protocol of `vlca-link` (SLCAN plus lockstep ticks, the crate the image uses too);
//! - [`core`]: the native `vlca_firmware::Node` and the emulated one behind `vlca-sim`'s
//!   [`vlca_sim::ControlCore`], so that one simulation drives both;
//! - [`plant`]: a one-page blocked-output plant behind `vlca-sim`'s [`vlca_sim::Plant`];
//! - [`scenario`]: the closed-loop force-control run on `vlca-sim`'s schedule that the PIL test
//!   compares;
//! - [`bench`]: the instruction counts of the core's two steps (QEMU, mean per call);
//! - [`size`]: flash and RAM use of a linked image, checked against its chip's memory map
//!   (`vlca_image::MemoryMap`);
//! - [`update`]: the QEMU update demo (bootloader, two versions of the image, the host's
//!   update over the emulated UART).
//!
//! The binaries `vlca-board-image` (seal, size) and `vlca-pil-bench` (instruction counts) and
//! the ignored-by-default test `tests/pil.rs` are run by `firmware/boards/build-all.sh` and the
//! QEMU stage of `scripts/test.sh`.

pub mod bench;
pub mod core;
pub mod plant;
pub mod qemu;
pub mod scenario;
pub mod size;
pub mod update;
