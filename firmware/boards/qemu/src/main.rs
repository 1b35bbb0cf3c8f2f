//! The vlca firmware core on QEMU's mps2-an386 (Cortex-M4F), processor in the loop.
//!
//! The image boots, checks its own header, and then serves the line protocol of `vlca-link` on
//! UART0: SLCAN frames go to `Node::handle_frame`, lockstep ticks run `Node::current_step` and
//! `Node::force_step` with the samples the host's plant sent, and every frame from
//! `Node::poll_tx` goes back as an SLCAN line. No plant, no clock and no scheduling live here:
//! the host owns time, so a run is deterministic whatever the emulator's speed.
#![no_std]
#![no_main]

mod uart;

#[cfg(feature = "update")]
#[path = "../../qemu-flash.rs"]
mod flash;
#[cfg(feature = "update")]
#[allow(dead_code)] // the image uses the partitions it writes and its own
#[path = "../../qemu-partitions.rs"]
mod partitions;
#[cfg(feature = "update")]
mod update;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_image::{ChipId, Header, ImageError, HEADER_LEN, HEADER_OFFSET};
use vlca_link::{HostLine, TargetLine};

/// The protocol hash this image speaks, as the header stores it (u64, zero-extended).
pub const PROTOCOL_HASH: u64 = vlca_protocol::PROTOCOL_HASH as u64;

/// The header placed by `memory.x` at `HEADER_OFFSET`; length and CRC are patched after the link.
#[link_section = ".image_header"]
#[used]
static IMAGE_HEADER: [u8; HEADER_LEN] = Header::unsealed(
    ChipId::Mps2An386,
    PROTOCOL_HASH,
    [VERSION.major, VERSION.minor, VERSION.patch],
)
.to_bytes();

/// This image's version (from the crate version).
const VERSION: vlca_protocol::FwVersion = vlca_protocol::FwVersion::from_cargo(
    env!("CARGO_PKG_VERSION_MAJOR"),
    env!("CARGO_PKG_VERSION_MINOR"),
    env!("CARGO_PKG_VERSION_PATCH"),
);

/// QEMU aliases ZBT SSRAM1 (the image, at 0x0) at 0x0040_0000; reading through the alias avoids
/// forming a slice at address 0.
#[cfg(not(feature = "update"))]
const IMAGE_ALIAS: usize = 0x0040_0000;

/// Where the image starts (its vector table), in the alias, and how far it may extend: the
/// whole linked flash, or (feature `update`) the ACTIVE partition behind the bootloader.
#[cfg(not(feature = "update"))]
const IMAGE_BASE: usize = IMAGE_ALIAS;
#[cfg(not(feature = "update"))]
const IMAGE_MAX: usize = ChipId::Mps2An386.flash_bytes() as usize;
#[cfg(feature = "update")]
use update::{IMAGE_BASE, IMAGE_MAX};

fn check_image() -> Result<Header, ImageError> {
    // The header is read with volatile loads: the compiler would otherwise fold the unsealed
    // constant into the check.
    let mut hdr = [0u8; HEADER_LEN];
    for (i, b) in hdr.iter_mut().enumerate() {
        // SAFETY: inside the 4 MiB SSRAM1 alias, which always exists on mps2-an386.
        *b = unsafe { ((IMAGE_BASE + HEADER_OFFSET + i) as *const u8).read_volatile() };
    }
    let header = Header::parse(&hdr)?;
    let len = (header.image_len as usize).min(IMAGE_MAX);
    // SAFETY: `len` is clamped to the linked flash length (512 KiB, `ChipId::memory_map`), inside
    // the 4 MiB SSRAM1 alias; the image is never written at run time.
    let image = unsafe { core::slice::from_raw_parts(IMAGE_BASE as *const u8, len) };
    if !header.is_sealed() {
        return Err(ImageError::Unsealed);
    }
    vlca_image::verify(image, Some(ChipId::Mps2An386), PROTOCOL_HASH)
}

fn send(line: &TargetLine) {
    uart::write(vlca_link::encode_target(line).as_bytes());
}

fn drain_tx(node: &mut Node) {
    // Bounded: the node's transmit queue is finite; the bound only guards against a bug.
    for _ in 0..64 {
        match node.poll_tx() {
            Some(frame) => {
                #[cfg(feature = "update")]
                let frame = update::outgoing(frame);
                send(&TargetLine::Frame(frame))
            }
            None => break,
        }
    }
}

/// 1 + 1000 * (100 + 2) instructions exactly: the calibration of SysTick against instructions.
#[inline(never)]
fn calibration_block() {
    // SAFETY: touches only r0 (declared clobbered) and the flags.
    unsafe {
        core::arch::asm!(
            "movw r0, #1000",
            "2:",
            ".rept 100",
            "nop",
            ".endr",
            "subs r0, r0, #1",
            "bne 2b",
            out("r0") _,
            options(nomem, nostack),
        );
    }
}

/// Instructions in [`calibration_block`], for the host's conversion.
#[allow(dead_code)]
const CALIBRATION_INSTRUCTIONS: u32 = 1 + 1000 * 102;

struct Bench<'a> {
    syst: &'a mut cortex_m::peripheral::SYST,
}

impl Bench<'_> {
    /// SysTick counts down; elapsed ticks modulo its 24 bits.
    fn time(&mut self, f: impl FnOnce()) -> u32 {
        self.syst.clear_current();
        let start = cortex_m::peripheral::SYST::get_current();
        f();
        let end = cortex_m::peripheral::SYST::get_current();
        start.wrapping_sub(end) & 0x00FF_FFFF
    }
}

/// Ticks of one call, without touching the counter (it free-runs over 2^24 ticks, far longer
/// than a step), with what the call returned.
fn time_call<T>(f: impl FnOnce() -> T) -> (T, u32) {
    let start = cortex_m::peripheral::SYST::get_current();
    let r = f();
    let end = cortex_m::peripheral::SYST::get_current();
    (r, start.wrapping_sub(end) & 0x00FF_FFFF)
}

#[entry]
fn main() -> ! {
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::bkpt();
        }
    };
    match check_image() {
        Ok(_) => {}
        Err(ImageError::Unsealed) => {
            hprintln!("vlca: unsealed image (development build); header CRC not checked");
        }
        Err(e) => {
            hprintln!("vlca: image header invalid: {}", e);
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(0x00FF_FFFF);
    cp.SYST.clear_current();
    cp.SYST.enable_counter();
    uart::init();

    let mut node = Node::new(Config::default());
    #[cfg(feature = "update")]
    let mut storage = update::init(&mut node);
    #[cfg(feature = "update")]
    uart::write(update::BOOT_BANNER);
    let mut now = Instant::default();
    let mut last_current = CurrentSample::default();
    let mut last_force = ForceSample::default();
    // The longest single current and force step since boot, SysTick ticks (timing included):
    // the worst case over the closed-loop run, which the bench reports.
    let mut worst = [0u32; 2];
    let mut line = [0u8; vlca_link::MAX_LINE];
    let mut len = 0usize;
    loop {
        let b = uart::read_byte();
        if len == 0 {
            if let Some(n) = vlca_link::raw_len(b) {
                // A binary tick line: the letter, then exactly `n` raw bytes (which may contain
                // `\r`), then the terminating `\r`.
                for slot in line.iter_mut().take(n + 1) {
                    *slot = 0;
                }
                if let Some(first) = line.first_mut() {
                    *first = b;
                }
                for slot in line.iter_mut().skip(1).take(n) {
                    *slot = uart::read_byte();
                }
                len = n + 1;
                continue;
            }
        }
        if b != b'\r' {
            match line.get_mut(len) {
                Some(slot) => {
                    *slot = b;
                    len += 1;
                }
                None => len = usize::MAX, // overlong: discard until the next `\r`
            }
            continue;
        }
        let decoded = match line.get(..len) {
            Some(s) => vlca_link::decode_host(s),
            None => Err(vlca_link::WireError::BadLength),
        };
        len = 0;
        match decoded {
            Ok(HostLine::Open | HostLine::Close | HostLine::Bitrate(_)) => uart::write(b"\r"),
            Ok(HostLine::Version) => uart::write(b"V0101\r"),
            Ok(HostLine::Status) => uart::write(b"F00\r"),
            Ok(HostLine::Frame(frame)) => {
                node.handle_frame(now, &frame);
                uart::write(b"z\r");
                drain_tx(&mut node);
            }
            Ok(HostLine::Current(t, sample)) => {
                now = t;
                last_current = sample;
                let (duties, ticks) = time_call(|| node.current_step(now, &sample));
                worst[0] = worst[0].max(ticks);
                drain_tx(&mut node);
                send(&TargetLine::Duties(duties));
            }
            Ok(HostLine::Force(t, sample)) => {
                now = t;
                last_force = sample;
                let ((), ticks) = time_call(|| node.force_step(now, &sample));
                worst[1] = worst[1].max(ticks);
                // One bounded flash job per force tick, as the STM32 glue runs them.
                #[cfg(feature = "update")]
                node.update_service(now, &mut storage);
                drain_tx(&mut node);
                // The reset for the swap or the rollback: the tick is answered with an ack
                // instead of its force-done, and the next line comes from the rebooted image
                // (its boot banner).
                #[cfg(feature = "update")]
                if node.take_reset_request() {
                    uart::write(b"\r");
                    update::reset();
                }
                send(&TargetLine::ForceDone);
            }
            Ok(HostLine::Bench { kind, n }) => {
                let mut bench = Bench { syst: &mut cp.SYST };
                let calibration = bench.time(calibration_block);
                let mut t = now;
                // Time advances by one period of the loop being timed (20 kHz, 1 kHz defaults).
                let period_us = if kind == 1 { 1000 } else { 50 };
                let steps = bench.time(|| {
                    for _ in 0..n {
                        t.micros = t.micros.wrapping_add(period_us);
                        match kind {
                            0 => {
                                let d = node.current_step(t, &last_current);
                                core::hint::black_box(d);
                            }
                            1 => node.force_step(t, &last_force),
                            _ => {
                                core::hint::black_box(t);
                            }
                        }
                    }
                });
                // The frames the timed steps queued are dropped: the bench only times.
                for _ in 0..64 {
                    if node.poll_tx().is_none() {
                        break;
                    }
                }
                let worst = match kind {
                    0 => worst[0],
                    1 => worst[1],
                    _ => time_call(|| core::hint::black_box(())).1,
                };
                send(&TargetLine::Bench {
                    steps,
                    calibration,
                    worst,
                });
            }
            #[cfg(feature = "update")]
            Ok(HostLine::Quit(update::RESET_CODE)) => update::reset(),
            Ok(HostLine::Quit(code)) => {
                if code == 0 {
                    debug::exit(debug::EXIT_SUCCESS);
                } else {
                    debug::exit(debug::EXIT_FAILURE);
                }
            }
            Err(_) => uart::write(&[0x07]),
        }
    }
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
