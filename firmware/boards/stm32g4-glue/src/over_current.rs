//! The hardware over-current cut ([`vlca_board_config::OverCurrentCut`]): DAC3 holds the
//! threshold, one comparator per phase compares its op-amp's non-inverting input (the shunt
//! signal before the PGA) against it, and the comparators' outputs reach TIM1's break input
//! (TIMx_AF1.BKCMPxE, set with the rest of the break by
//! [`crate::safe_state::configure_bridge_off_state`]). A current above the limit clears MOE in
//! hardware within the comparator's delay; with AOE = 0 only software sets it again, and the
//! current-loop interrupt reports the trip to the core as `OverCurrent`.
//!
//! Registers (stm32-metapac 21, `comp_v2` and `dac_v7`, checked against the chip's pin data
//! for the inputs): DAC3 is internal only, so its channels run in MODE = 0b011 ("normal,
//! internal peripherals only, buffer disabled"); at a 170 MHz AHB clock MCR.HFSEL = 0b10 (the
//! value embassy's own DAC driver writes above 160 MHz). COMPx_CSR: INPSEL = 0 (INP0, the
//! op-amp's VINP0 pin), INMSEL = 0b100 ("DACA": DAC3_CH1 for COMP1/3, DAC3_CH2 for COMP2/4, as
//! recalled from RM0440, unconfirmed here), output not inverted (high while INP > INM), no
//! blanking. The comparators are clocked with SYSCFG (APB2ENR.SYSCFGEN, the enable the chip
//! metadata gives them).

use core::sync::atomic::{AtomicU32, Ordering};
use embassy_stm32::adc::SampleTime;
use embassy_stm32::pac;
use embassy_stm32::pac::comp::vals::{Blanking, Hysteresis, Inm, Polarity};
use embassy_stm32::pac::dac::vals::Mode;
use vlca_board_config::{comp_dac3_channel, BoardConfig};

/// The PAC's handle for COMP`n` (1..=4), `None` otherwise.
pub fn comp(n: u8) -> Option<pac::comp::Comp> {
    match n {
        1 => Some(pac::COMP1),
        2 => Some(pac::COMP2),
        3 => Some(pac::COMP3),
        4 => Some(pac::COMP4),
        _ => None,
    }
}

/// COMPx_CSR.HYST for the board data's millivolts (10 mV steps, 0..=70).
pub fn hysteresis(mv: u8) -> Hysteresis {
    Hysteresis::from_bits((mv / 10).min(7))
}

/// Polls of DAC_SR.DACRDYx before giving up, each a few cycles: far above the DAC's wake-up
/// time (a few µs at 170 MHz), and a bound, so a DAC that never gets ready cannot hang the boot.
const DAC_READY_POLLS: u32 = 100_000;

/// Programs DAC3 with the board's threshold and enables the three comparators on it. Returns
/// whether both DAC channels reported ready. The comparators are enabled only after the DAC
/// holds its code: against a DAC at 0 V every comparator would see its input (about 1.65 V at
/// zero current) above the threshold and break. A break flag raised while they settled is
/// cleared; MOE has never been set at this point.
pub fn configure(board: &BoardConfig) -> bool {
    let code = board.over_current_dac_code();
    pac::RCC.apb2enr().modify(|w| w.set_syscfgen(true));
    pac::RCC.ahb2enr().modify(|w| w.set_dac3en(true));
    let dac = pac::DAC3;
    dac.mcr().modify(|w| {
        w.set_hfsel(0b10);
        for ch in 0..2 {
            w.set_mode(ch, Mode::NORMAL_INT_BUFDIS);
        }
    });
    dac.cr().modify(|w| {
        for ch in 0..2 {
            w.set_ten(ch, false);
            w.set_en(ch, true);
        }
    });
    let mut ready = false;
    for _ in 0..DAC_READY_POLLS {
        let sr = dac.sr().read();
        if sr.dacrdy(0) && sr.dacrdy(1) {
            ready = true;
            break;
        }
    }
    for ch in 0..2 {
        dac.dhr12r(ch).write(|w| w.set_dhr(code));
    }
    // DOR follows DHR one bus clock after the write (no trigger); then the output settles
    // within the DAC's settling time, a few µs (unconfirmed): wait 10 µs.
    cortex_m::asm::delay(board.clock.sysclk_hz() / 100_000);
    let oc = &board.over_current;
    for &n in &oc.comparators {
        let (Some(c), Some(_)) = (comp(n), comp_dac3_channel(n)) else {
            continue;
        };
        c.csr().write(|w| {
            w.set_inpsel(false);
            w.set_inmsel(Inm::DACA);
            w.set_polarity(Polarity::NOT_INVERTED);
            w.set_hyst(hysteresis(oc.hysteresis_mv));
            w.set_blanksel(Blanking::NO_BLANKING);
            w.set_en(true);
        });
        // COMPx_CSR.LOCK, write-once until reset (a separate write, once everything it
        // protects is set): no later write can disable the cut or move its inputs.
        c.csr().modify(|w| w.set_lock(true));
    }
    // The comparators' start-up time (a few µs, unconfirmed), then the flag their enabling may
    // have raised.
    cortex_m::asm::delay(board.clock.sysclk_hz() / 100_000);
    pac::TIM1.sr().modify(|w| w.set_bif(0, false));
    ready
}

/// Whether TIM1's break fired since the last call (TIMx_SR.BIF), clearing the flag. The system
/// sources break too: a lockup leaves no CPU to call this, and an SRAM parity or flash ECC
/// error raises an NMI (RM0440, as recalled) whose default handler never returns
/// (cortex-m-rt), so seen from the current loop a break is the over-current cut.
pub fn take_break() -> bool {
    let tim = pac::TIM1;
    if tim.sr().read().bif(0) {
        tim.sr().modify(|w| w.set_bif(0, false));
        true
    } else {
        false
    }
}

/// Each phase's op-amp input code at zero current, measured at boot by [`measure_vinp_zeros`];
/// `u32::MAX` until then, or when a conversion did not finish.
static VINP_ZERO_CODES: [AtomicU32; 3] = [const { AtomicU32::new(u32::MAX) }; 3];

/// Conversions averaged per input (16 × 15.4 µs).
const VINP_SAMPLES: u32 = 16;

/// Polls of ADC_ISR.EOC per conversion: a 640.5-cycle conversion takes about 2 600 CPU cycles,
/// so this bound is never reached by a working ADC and keeps a stuck one from hanging the boot.
const ADC_POLLS: u32 = 100_000;

/// One software-started regular conversion of channel `ch`, `None` if it does not finish.
fn convert_once(adc: pac::adc::Adc, ch: u8) -> Option<u16> {
    adc.sqr1().modify(|w| {
        w.set_l(0);
        w.set_sq(0, ch);
    });
    adc.cr().modify(|w| w.set_adstart(true));
    for _ in 0..ADC_POLLS {
        if adc.isr().read().eoc() {
            // Reading DR clears EOC.
            return Some(adc.dr().read().rdata());
        }
    }
    None
}

/// Measures each phase's op-amp input (the comparator's INP) with no current flowing: the
/// threshold assumes it sits at `CurrentSense::nominal_zero_v`, and the read-back keeps the
/// bridge off when it does not ([`BoardConfig::vinp_zeros_ok`]). 16 regular conversions of
/// 640.5 cycles (15 µs, for the board network's unknown impedance) on the ADC and channel of
/// `Chip::adc12_channel` (PA1 ADC1_IN2, PA7 ADC2_IN4, PB0 ADC1_IN15). Runs in [`crate::analog`]
/// after both ADCs are enabled and before their injected sequences start: the sample-time
/// registers are writable only then, and the bridge has never been driven.
pub fn measure_vinp_zeros(board: &BoardConfig) {
    for (phase, slot) in board.current.phases.iter().zip(&VINP_ZERO_CODES) {
        let code = board.chip.adc12_channel(phase.vinp).and_then(|(n, ch)| {
            let adc = match n {
                1 => pac::ADC1,
                2 => pac::ADC2,
                _ => return None,
            };
            crate::set_sample_time(adc, ch, SampleTime::CYCLES640_5);
            let mut sum = 0u32;
            for _ in 0..VINP_SAMPLES {
                sum += u32::from(convert_once(adc, ch)?);
            }
            Some(sum / VINP_SAMPLES)
        });
        slot.store(code.unwrap_or(u32::MAX), Ordering::Relaxed);
    }
}

/// The op-amp inputs' measured zero-current levels, V (phases U, V, W); NaN where none was
/// measured, which [`BoardConfig::vinp_zeros_ok`] refuses.
pub fn vinp_zeros_v(board: &BoardConfig) -> [f32; 3] {
    let volts = |slot: &AtomicU32| match slot.load(Ordering::Relaxed) {
        u32::MAX => f32::NAN,
        code => code as f32 * board.adc.vref_v / 4095.0,
    };
    VINP_ZERO_CODES.each_ref().map(volts)
}
