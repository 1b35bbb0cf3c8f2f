//! What keeps the bridge off when the CPU stops running the current loop: the timer's off
//! state, the debug freeze, the break input's system sources, the panic and HardFault paths and
//! the independent watchdog.
//!
//! Every path ends with MOE clear. With OSSI = 1 and all OISx/OISxN = 0 (set by
//! [`configure_bridge_off_state`]) a clear MOE drives all six gate signals to their inactive
//! (low) level instead of letting the pins float onto the gate drivers' pull-downs
//! (RM0440, advanced-control timers, "Using the break function").

use embassy_stm32::pac;
use embassy_stm32::pac::timer::vals::{Bkinp, Bkp, Lock, Ossi, Ossr};
use vlca_board_config::BoardConfig;

/// Opens the bridge at once: TIM1_BDTR.MOE cleared, all six outputs to their idle (low) level.
/// One register read-modify-write; safe from any context, including fault handlers.
#[inline(always)]
pub fn open_bridge() {
    pac::TIM1.bdtr().modify(|w| w.set_moe(false));
}

/// Programs TIM1's dead time and safe state from the board's data, before any output is
/// enabled, and locks them (LOCK level 1: DTG, BKE, BKP, AOE and OISx can no longer change until
/// reset, while MOE stays writable). Returns `false` when the dead time has no encoding (the
/// board's data is refused by [`BoardConfig::validate`] already).
///
/// - DTG: the board's dead time ([`vlca_board_config::Bridge::dtg`]).
/// - OSSI = 1, OSSR = 1, OISx = OISxN = 0: with MOE clear (off, break, debug halt) every output
///   is driven low; in run mode a disabled channel is driven inactive too.
/// - BKE = 1 with the BKIN pin disconnected (AF1.BKINE = 0): the system break sources (the
///   core lockup, SRAM parity and flash ECC links set in [`link_system_faults_to_break`]) and
///   the over-current comparators of the board data (AF1.BKCMPxE, polarity not inverted, so
///   a comparator output high breaks; [`crate::over_current`] enables them) reach the break
///   input. AOE = 0: after a break only software sets MOE again. AF1 is written here, before
///   the LOCK write, whether or not LOCK level 1 covers it.
pub fn configure_bridge_off_state(board: &BoardConfig) -> bool {
    let Ok(dtg) = board.bridge.dtg() else {
        return false;
    };
    let tim = pac::TIM1;
    tim.cr2().modify(|w| {
        for n in 0..3 {
            w.set_ois(n, false);
            w.set_oisn(n, false);
        }
    });
    tim.af1().modify(|w| {
        w.set_bkine(false);
        // COMP1..4 only: `BoardConfig::validate` refuses any other, and the fields exist
        // for x = 1..=4 (BKCMPxP).
        for &n in &board.over_current.comparators {
            if (1..=4).contains(&n) {
                let i = usize::from(n - 1);
                w.set_bkcmpe(i, true);
                w.set_bkcmpp(i, Bkinp::NOT_INVERTED);
            }
        }
    });
    tim.bdtr().modify(|w| {
        w.set_moe(false);
        w.set_dtg(dtg);
        w.set_ossi(Ossi::IDLE_LEVEL);
        w.set_ossr(Ossr::IDLE_LEVEL);
        w.set_bkp(0, Bkp::ACTIVE_HIGH);
        w.set_bke(0, true);
        w.set_aoe(false);
    });
    // A break flag raised while the input settled would block nothing (MOE is set by software
    // later), but it would show in the read-back report as a break that never happened.
    tim.sr().modify(|w| w.set_bif(0, false));
    // LOCK is write-once after reset: a separate write once everything it protects is set.
    tim.bdtr().modify(|w| w.set_lock(Lock::LEVEL1));
    true
}

/// SYSCFG_CFGR2: CLL (Cortex-M4 LOCKUP), SPL (SRAM parity error) and ECCL (flash double ECC
/// error) into the break input of TIM1 (RM0440, SYSCFG_CFGR2). A core that locks up, for example on a
/// fault inside the HardFault handler, then clears MOE in hardware. The bits are write-once.
pub fn link_system_faults_to_break() {
    pac::RCC.apb2enr().modify(|w| w.set_syscfgen(true));
    pac::SYSCFG.cfgr2().modify(|w| {
        w.set_cll(true);
        w.set_spl(true);
        w.set_eccl(true);
    });
}

/// DBGMCU: stop TIM1 and the IWDG while the core is halted by the probe (a breakpoint, or the
/// halt before `probe-rs download` writes the next image). For TIM1 a stopped counter also
/// disables the outputs as if MOE were clear (RM0440, advanced-control timers, "Debug mode"), so with OSSI = 1
/// a halted core leaves all six gates low instead of at the last duties; the IWDG freeze keeps
/// a halted session from resetting the chip under the probe.
pub fn freeze_in_debug() {
    pac::DBGMCU.apb2fzr().modify(|w| w.set_tim1(true));
    pac::DBGMCU.apb1lfzr().modify(|w| w.set_iwdg(true));
}

/// The panic path: bridge off first, then the location, then a HardFault (`udf`), which
/// `probe-rs run` reports with a backtrace and which ends in [`HardFault`]'s loop until the
/// IWDG resets the chip.
///
/// The message is not formatted: that would link `core::fmt` (about 3 KiB of flash) for a path
/// the control code never takes. The file and line, and the backtrace, find the panic.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    open_bridge();
    match info.location() {
        Some(at) => defmt::error!(
            "vlca: panic at {=str}:{=u32}, bridge off",
            at.file(),
            at.line()
        ),
        None => defmt::error!("vlca: panic, bridge off"),
    }
    cortex_m::asm::udf()
}

/// `defmt::panic!` (used by the HAL's asserts) takes the same path as a core panic.
#[defmt::panic_handler]
fn defmt_panic() -> ! {
    open_bridge();
    cortex_m::asm::udf()
}

/// HardFault: bridge off, then wait for the IWDG reset (1 ms). A fault in here locks the core
/// up, and the lockup link clears MOE in hardware.
#[cortex_m_rt::exception]
unsafe fn HardFault(_frame: &cortex_m_rt::ExceptionFrame) -> ! {
    open_bridge();
    loop {
        core::sync::atomic::compiler_fence(core::sync::atomic::Ordering::SeqCst);
    }
}

/// The chip whose partition map the NMI handler checks an ECC error against (`ChipId` as
/// `u32`; 0 until the boot sets it, when no ECC error is read through).
static ECC_CHIP: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

/// Lets the NMI handler read through a double ECC error in `chip`'s state partition.
pub fn set_ecc_chip(chip: vlca_image::ChipId) {
    ECC_CHIP.store(chip as u32, core::sync::atomic::Ordering::Relaxed);
}

/// NMI: a flash double ECC error raises it (RM0440, "Error code correction"). In the state
/// partition, which a power cut can leave with a torn double word that the update storage
/// reads (`mark_booted`, the boot state), the read goes on with the word as the flash returns
/// it, as in the bootloader (`firmware/boards/boot-common.rs`); every other NMI opens the
/// bridge and resets. The ECC error also reaches TIM1's break (the system break sources
/// above), so the bridge is off either way.
#[cortex_m_rt::exception]
unsafe fn NonMaskableInt() {
    let eccr = pac::FLASH.eccr().read();
    let chip = vlca_image::ChipId::from_u32(ECC_CHIP.load(core::sync::atomic::Ordering::Relaxed));
    if chip
        .and_then(|c| c.partitions())
        .is_some_and(|p| p.ecc_error_tolerated(eccr.0))
    {
        // ECCD is write-one-to-clear.
        pac::FLASH.eccr().write(|w| w.set_eccd(true));
        return;
    }
    open_bridge();
    cortex_m::peripheral::SCB::sys_reset()
}
