//! # vlca-board-config
//!
//! The hardware configuration of each vlca STM32G4 board as pure data: dead time and the
//! switching figures it must cover, the current-sense front end (op-amp mode and gain, shunt,
//! settling), the bus divider and the voltage limits, the clock source and the CAN bit timing,
//! the ADC sample time and conversion (injected or regular) of every analog input, the hardware
//! over-current cut (comparators and DAC threshold), and the role of every pin, checked against
//! the chip's pin functions.
//!
//! It sits between the board crates and the control core: `vlca-board-stm32g4` (the glue)
//! programs the chip from a [`BoardConfig`] and copies its limits into the core's `Config`, and
//! the host tests of this crate (`cargo test -p vlca-board-config`, part of `cargo test
//! --workspace`) check every board's data against the rules of [`BoardConfig::validate`], so
//! that a board whose dead time, voltage limit, bit timing or sample time cannot work is
//! rejected before it is flashed. The same check runs on the chip at boot; a board that fails
//! it never enables the bridge.
//!
//! Sources: RM0440 (STM32G4 reference manual) for the register encodings and the PLL and FDCAN
//! ranges; UM2516 (B-G431B-ESC1 user manual) and the Apache NuttX `b-g431b-esc1` board port for
//! the ESC1's pins and front end. Every figure that could not be confirmed against a document in
//! reach is marked "unconfirmed" where it is defined, and `docs/flashing.md`'s bring-up checklist
//! measures it on the board.
//!
//! ```
//! use vlca_board_config::{BoardConfig, BOARDS};
//! for board in BOARDS {
//!     assert_eq!(board.validate(), Ok(()));
//! }
//! // 500 ns at 170 MHz is 85 timer clocks, DTG = 85 (RM0440 TIMx_BDTR.DTG, linear range).
//! assert_eq!(BoardConfig::B_G431B_ESC1.bridge.dtg(), Ok(85));
//! ```
#![no_std]
#![forbid(unsafe_code)]

use core::fmt;

/// A GPIO pin: port letter and number (`Pin::new('A', 8)` is PA8).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pin {
    /// Port letter, `'A'..='G'`.
    pub port: char,
    /// Pin number, 0..=15.
    pub number: u8,
}

impl Pin {
    /// The pin `P<port><number>`.
    pub const fn new(port: char, number: u8) -> Self {
        Self { port, number }
    }
}

impl fmt::Display for Pin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "P{}{}", self.port, self.number)
    }
}

/// The oscillator the PLL runs from.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ClockSource {
    /// An external crystal on OSC_IN/OSC_OUT (HSE).
    Hse {
        /// Crystal frequency, Hz.
        hz: u32,
        /// Frequency tolerance over temperature and ageing, ppm.
        tolerance_ppm: u32,
    },
    /// The internal 16 MHz RC oscillator (HSI16).
    Hsi16,
}

impl ClockSource {
    /// HSI16 frequency, Hz (RM0440 §7.2.2).
    pub const HSI16_HZ: u32 = 16_000_000;
    /// HSI16 tolerance taken for the CAN check, ppm: ±1 % over the full temperature range.
    /// The STM32G431 datasheet's exact figure is unconfirmed here; the point is that it is
    /// three orders of magnitude above a crystal's.
    pub const HSI16_TOLERANCE_PPM: u32 = 10_000;

    /// Oscillator frequency, Hz.
    pub const fn hz(&self) -> u32 {
        match *self {
            ClockSource::Hse { hz, .. } => hz,
            ClockSource::Hsi16 => Self::HSI16_HZ,
        }
    }

    /// Frequency tolerance, ppm.
    pub const fn tolerance_ppm(&self) -> u32 {
        match *self {
            ClockSource::Hse { tolerance_ppm, .. } => tolerance_ppm,
            ClockSource::Hsi16 => Self::HSI16_TOLERANCE_PPM,
        }
    }
}

/// The main PLL: `VCO = source / prediv × mul`, `SYSCLK = VCO / divr`, `PLLQ = VCO / divq`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Clock {
    /// Oscillator.
    pub source: ClockSource,
    /// PLLM, 1..=16.
    pub prediv: u32,
    /// PLLN, 8..=127.
    pub mul: u32,
    /// PLLR, one of 2, 4, 6, 8; SYSCLK.
    pub divr: u32,
    /// PLLQ, one of 2, 4, 6, 8; the FDCAN kernel clock.
    pub divq: u32,
}

impl Clock {
    /// VCO frequency, Hz.
    pub const fn vco_hz(&self) -> u32 {
        self.source.hz() / self.prediv * self.mul
    }
    /// SYSCLK (and the APB2 timer clock, prescaler 1), Hz.
    pub const fn sysclk_hz(&self) -> u32 {
        self.vco_hz() / self.divr
    }
    /// PLLQ output, the FDCAN kernel clock, Hz.
    pub const fn pllq_hz(&self) -> u32 {
        self.vco_hz() / self.divq
    }
}

/// FDCAN nominal bit timing (RM0440 §44.3, register FDCAN_NBTP). Every field is the value in
/// time quanta, not the register's "minus one" encoding.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CanBitTiming {
    /// Bit rate the timing is meant for, bit/s.
    pub bitrate: u32,
    /// NBRP: kernel clocks per time quantum, 1..=512.
    pub prescaler: u16,
    /// NTSEG1: propagation plus phase segment 1, quanta, 2..=256.
    pub tseg1: u16,
    /// NTSEG2: phase segment 2, quanta, 1..=128.
    pub tseg2: u8,
    /// NSJW: resynchronisation jump width, quanta, 1..=tseg2.
    pub sjw: u8,
}

impl CanBitTiming {
    /// Quanta per bit (sync segment of one quantum, tseg1, tseg2).
    pub const fn quanta(&self) -> u32 {
        1 + self.tseg1 as u32 + self.tseg2 as u32
    }

    /// The bit rate this timing gives with the kernel clock `kernel_hz`, bit/s (rounded down).
    pub const fn bitrate_at(&self, kernel_hz: u32) -> u32 {
        kernel_hz / (self.prescaler as u32 * self.quanta())
    }

    /// Sample point as a fraction of the bit.
    pub fn sample_point(&self) -> f32 {
        (1 + self.tseg1 as u32) as f32 / self.quanta() as f32
    }

    /// The largest oscillator tolerance every node may have for this timing, ppm: the smaller
    /// of the two conditions of the Bosch CAN specification 2.0 (and ISO 11898-1),
    /// `df ≤ min(PS1, PS2) / (2 (13 NBT − PS2))` (resynchronisation after a stuff error) and
    /// `df ≤ SJW / (20 NBT)` (ten bits between resynchronisations). PS1 is taken as the whole
    /// tseg1, which only matters when tseg1 < tseg2.
    pub fn tolerance_ppm(&self) -> f32 {
        let nbt = self.quanta() as f32;
        let ps2 = self.tseg2 as f32;
        let ps = if (self.tseg1 as f32) < ps2 {
            self.tseg1 as f32
        } else {
            ps2
        };
        let a = ps / (2.0 * (13.0 * nbt - ps2));
        let b = self.sjw as f32 / (20.0 * nbt);
        (if a < b { a } else { b }) * 1e6
    }
}

/// The CAN interface: timing and transceiver pins.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Can {
    /// Nominal bit timing.
    pub timing: CanBitTiming,
    /// FDCAN1 RX.
    pub rx: Pin,
    /// FDCAN1 TX.
    pub tx: Pin,
    /// Pin that switches the board's 120 Ω termination in (driven high), if the board has one.
    pub termination: Option<Pin>,
    /// Whether the image switches the termination in. Only the two nodes at the ends of the bus
    /// terminate it.
    pub terminate: bool,
    /// Transceiver shutdown/standby pin, driven low to keep the transceiver active, if wired.
    pub transceiver_shutdown: Option<Pin>,
}

/// ADC sample time, in ADC clock cycles (RM0440 ADC_SMPRx.SMPy).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SampleTime {
    /// 2.5 cycles.
    Cycles2_5,
    /// 6.5 cycles.
    Cycles6_5,
    /// 12.5 cycles.
    Cycles12_5,
    /// 24.5 cycles.
    Cycles24_5,
    /// 47.5 cycles.
    Cycles47_5,
    /// 92.5 cycles.
    Cycles92_5,
    /// 247.5 cycles.
    Cycles247_5,
    /// 640.5 cycles.
    Cycles640_5,
}

impl SampleTime {
    /// Sample time, ADC clock cycles.
    pub const fn cycles(self) -> f32 {
        match self {
            SampleTime::Cycles2_5 => 2.5,
            SampleTime::Cycles6_5 => 6.5,
            SampleTime::Cycles12_5 => 12.5,
            SampleTime::Cycles24_5 => 24.5,
            SampleTime::Cycles47_5 => 47.5,
            SampleTime::Cycles92_5 => 92.5,
            SampleTime::Cycles247_5 => 247.5,
            SampleTime::Cycles640_5 => 640.5,
        }
    }
}

/// The ADCs' clock and the input model of the sample-and-hold.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Adc {
    /// Reference voltage (VREF+ = VDDA on both boards), V.
    pub vref_v: f32,
    /// ADC kernel clock (SYSCLK), Hz.
    pub kernel_hz: u32,
    /// ADC_CCR.PRESC divider the HAL picks for the 60 MHz maximum (170 MHz / 4).
    pub prescaler: u32,
    /// Resolution, bits.
    pub bits: u32,
    /// Sample-and-hold capacitance, F. 5 pF is the STM32G4 datasheet's typical figure as
    /// recalled (unconfirmed here); the bring-up checklist compares slow inputs against a meter.
    pub c_adc_f: f32,
    /// Sampling switch resistance, Ω (unconfirmed here, as `c_adc_f`).
    pub r_adc_ohm: f32,
    /// Conversion time after sampling, cycles (12.5 at 12 bits).
    pub conversion_cycles: f32,
}

impl Adc {
    /// ADC clock, Hz.
    pub fn clock_hz(&self) -> f32 {
        self.kernel_hz as f32 / self.prescaler as f32
    }

    /// Duration of `st`, s.
    pub fn sample_s(&self, st: SampleTime) -> f32 {
        st.cycles() / self.clock_hz()
    }

    /// The largest source impedance `st` can charge to within 1/4 LSB, Ω: the ST datasheets'
    /// `R_AIN < t_s / (f_ADC · C_ADC · ln(2^(N+2))) − R_ADC`. Negative when even a zero
    /// impedance is too much.
    pub fn max_source_ohm(&self, st: SampleTime) -> f32 {
        let ln_2 = core::f32::consts::LN_2;
        self.sample_s(st) / (self.c_adc_f * (self.bits + 2) as f32 * ln_2) - self.r_adc_ohm
    }

    /// Full-scale code.
    pub const fn full_scale_code(&self) -> u32 {
        (1 << self.bits) - 1
    }
}

/// What an analog input measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum AnalogRole {
    /// Phase U current (op-amp output).
    CurrentU,
    /// Phase V current.
    CurrentV,
    /// Phase W current.
    CurrentW,
    /// Bus-voltage divider.
    BusVoltage,
    /// The board's power-stage NTC (the PCB temperature next to the MOSFETs, not the motor's).
    BoardTemperature,
    /// The absolute elastomer deflection sensor.
    Deflection,
    /// The motor's stator thermistor ([`BoardConfig::motor_ntc`]; the core's
    /// `ForceSample::motor_ntc_c`).
    MotorTemperature,
}

/// How an analog input is converted on its ADC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Conversion {
    /// In the injected sequence TIM1's TRGO2 starts at the top of the count, inside the
    /// low-side window: the phase currents, and nothing else, so that the sequence (and the
    /// current-loop interrupt at its end) finishes within a microsecond of the trigger.
    Injected,
    /// A regular conversion the current-loop interrupt starts by software after the injected
    /// sequence and reads at its next run, one input at a time in [`SLOW_ROUND`]'s order, with
    /// the long sample time a divider or a thermistor network needs.
    Regular,
}

/// The order in which the current-loop interrupt converts the slow inputs on ADC1, one per
/// interrupt: the bus voltage every second period (at most 100 µs old at 20 kHz, since the
/// core's over-voltage trip and braking read it in every current step), the board's NTC and the
/// absolute elastomer sensor every fourth (once or more per force period).
pub const SLOW_ROUND: [AnalogRole; 4] = [
    AnalogRole::BusVoltage,
    AnalogRole::BoardTemperature,
    AnalogRole::BusVoltage,
    AnalogRole::Deflection,
];

/// One ADC input.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AnalogInput {
    /// What it measures.
    pub role: AnalogRole,
    /// The pin (`None`: an op-amp's internal output).
    pub pin: Option<Pin>,
    /// Source impedance seen by the ADC pin, Ω.
    pub source_ohm: f32,
    /// Programmed sample time.
    pub sample: SampleTime,
    /// Injected (with the trigger) or regular (started by software).
    pub conversion: Conversion,
}

/// How the op-amp's gain network is connected (RM0440 OPAMPx_CSR.PGA_GAIN).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PgaMode {
    /// Non-inverting PGA, gain network to ground (PGA_GAIN = 0b000xx): the amplifier
    /// multiplies the pin voltage, no bias.
    Grounded,
    /// Non-inverting PGA, gain network to VINM0 (PGA_GAIN = 0b010xx): the board's bias
    /// network on VINM0 sets the zero-current level. The ESC1's front end needs this mode (both
    /// public ports use it).
    BiasedVinm0,
}

/// One phase's shunt amplifier pins.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PhaseSense {
    /// Op-amp non-inverting input (shunt, through the board's network).
    pub vinp: Pin,
    /// Op-amp VINM0 (the bias network), used in [`PgaMode::BiasedVinm0`].
    pub vinm0: Pin,
}

/// The low-side current-sense front end.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CurrentSense {
    /// Shunt resistance, Ω.
    pub shunt_ohm: f32,
    /// Op-amp mode.
    pub pga_mode: PgaMode,
    /// Internal PGA gain (2, 4, 8, 16, 32 or 64).
    pub pga_gain: u8,
    /// Overall gain from shunt voltage to ADC voltage, V/V (negative: inverting front end).
    pub overall_gain_v_per_v: f32,
    /// ADC voltage at zero current by design, V.
    pub nominal_zero_v: f32,
    /// Largest accepted distance of a measured zero from `nominal_zero_v`, V. The boot
    /// calibration refuses to enable the bridge beyond it.
    pub zero_tolerance_v: f32,
    /// Time from a low-side switch turning on until the amplified shunt signal has settled, ns.
    pub settle_ns: u32,
    /// Phases U, V, W.
    pub phases: [PhaseSense; 3],
}

impl CurrentSense {
    /// Phase current per ADC volt, A/V.
    pub fn a_per_v(&self) -> f32 {
        1.0 / (self.shunt_ohm * self.overall_gain_v_per_v)
    }
}

/// The STM32G4 part a board carries: it decides which pins have which analog functions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Chip {
    /// STM32G431CB (48 pins, the B-G431B-ESC1).
    Stm32g431cb,
    /// STM32G474RE (64 pins, the NUCLEO-G474RE).
    Stm32g474re,
}

/// The op-amp pins both parts share: OPAMP1..3's VINP0 and VINM0, indexed by op-amp (phase
/// U, V, W use OPAMP1, 2, 3). From the chips' pin data in `stm32-metapac` 21 (ST's own pin
/// database, which embassy generates its pin traits from): OPAMP1 VINP0 PA1 / VINM0 PA3, OPAMP2
/// PA7 / PA5, OPAMP3 PB0 / PB2, the same on the STM32G431CB and the STM32G474RE.
pub const OPAMP_VINP0_VINM0: [(Pin, Pin); 3] = [
    (Pin::new('A', 1), Pin::new('A', 3)),
    (Pin::new('A', 7), Pin::new('A', 5)),
    (Pin::new('B', 0), Pin::new('B', 2)),
];

impl Chip {
    /// The ADC1 channel on `pin`, if it has one (single-ended inputs INx; the slow inputs are
    /// converted on ADC1). From the same pin data as [`OPAMP_VINP0_VINM0`]: PA0 IN1, PA1 IN2,
    /// PA3 IN4, PB0 IN15, PB11 IN14, PB12 IN11, PB14 IN5 on both parts, PC0 IN6 on the G474
    /// only (the G431CB has no PC0). Pins without an ADC1 input are `None`.
    pub fn adc1_channel(self, pin: Pin) -> Option<u8> {
        let both: [(Pin, u8); 7] = [
            (Pin::new('A', 0), 1),
            (Pin::new('A', 1), 2),
            (Pin::new('A', 3), 4),
            (Pin::new('B', 0), 15),
            (Pin::new('B', 11), 14),
            (Pin::new('B', 12), 11),
            (Pin::new('B', 14), 5),
        ];
        if let Some(&(_, ch)) = both.iter().find(|(p, _)| *p == pin) {
            return Some(ch);
        }
        match self {
            Chip::Stm32g474re if pin == Pin::new('C', 0) => Some(6),
            _ => None,
        }
    }

    /// The ADC (1 or 2) and channel that convert `pin` directly, ADC1 first: ADC1's inputs of
    /// [`Chip::adc1_channel`], and the ADC2-only inputs among the op-amp pins, PA7 IN4, PA5 IN13
    /// and PB2 IN12 (the same pin data). The boot reads each phase's op-amp input on it.
    pub fn adc12_channel(self, pin: Pin) -> Option<(u8, u8)> {
        if let Some(ch) = self.adc1_channel(pin) {
            return Some((1, ch));
        }
        match (pin.port, pin.number) {
            ('A', 7) => Some((2, 4)),
            ('A', 5) => Some((2, 13)),
            ('B', 2) => Some((2, 12)),
            _ => None,
        }
    }

    /// The pin on comparator `comp`'s non-inverting input INP0 (COMP1 PA1, COMP2 PA7, COMP3 PA0,
    /// COMP4 PB0 on both parts; the pin data of [`OPAMP_VINP0_VINM0`]). Each of the three is
    /// also an op-amp's VINP0, so the comparator watches the shunt signal the op-amp amplifies.
    /// COMP5..7 (G474 only) are not used.
    pub fn comp_inp0(self, comp: u8) -> Option<Pin> {
        match comp {
            1 => Some(Pin::new('A', 1)),
            2 => Some(Pin::new('A', 7)),
            3 => Some(Pin::new('A', 0)),
            4 => Some(Pin::new('B', 0)),
            _ => None,
        }
    }
}

/// The DAC3 channel behind comparator `comp`'s inverting input when COMPx_CSR.INMSEL selects
/// "DACA" (0b100): COMP1 and COMP3 DAC3_CH1, COMP2 and COMP4 DAC3_CH2 (RM0440 §24.3.2, table of
/// the inverting inputs, as recalled: unconfirmed here; stm32-metapac names the value only
/// "DACA"). DAC3 is internal-only (no pin), so driving it touches no board net. A wrong channel
/// leaves the comparator against an unprogrammed DAC at 0 V: its output is high at zero current,
/// the read-back reports it and the break keeps the bridge off (the safe side).
pub const fn comp_dac3_channel(comp: u8) -> Option<u8> {
    match comp {
        1 | 3 => Some(1),
        2 | 4 => Some(2),
        _ => None,
    }
}

/// The hardware over-current cut: one comparator per phase on its op-amp's non-inverting input
/// (the shunt signal before the PGA), against a DAC3 threshold, into TIM1's break input
/// (TIMx_AF1.BKCMPxE), so that a current above [`OverCurrentCut::limit_a`] clears MOE within
/// the comparator's delay instead of waiting for the next current sample.
///
/// It watches the direction a shoot-through or a short drives through a low-side shunt: from
/// the phase down through the low-side switch into ground, which the board's convention counts
/// as a negative phase current and which raises the op-amp's input. The other direction in
/// one phase is seen in the others: the three currents sum to zero, so a phase carrying `+I`
/// leaves at least `I / 2` flowing down another (the cut is then at twice the limit).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OverCurrentCut {
    /// Current at which the bridge opens, A (magnitude, into the low-side switch).
    pub limit_a: f32,
    /// Comparator (COMP1..4) of phases U, V, W, each on its INP0 pin.
    pub comparators: [u8; 3],
    /// Comparator hysteresis, mV: 0, 10, ..., 70 (COMPx_CSR.HYST).
    pub hysteresis_mv: u8,
    /// Comparator input offset plus DAC error taken for the threshold's spread, V (the STM32G4
    /// datasheet's figures as recalled, unconfirmed here; the checklist measures the trip).
    pub threshold_error_v: f32,
    /// The power stage's current rating the limit must stay below, A.
    pub stage_rating_a: f32,
}

/// The switching figures the dead time must cover, from the MOSFET's and gate driver's data.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Switching {
    /// MOSFET turn-off delay, ns.
    pub turn_off_delay_ns: u32,
    /// MOSFET fall time, ns.
    pub fall_ns: u32,
    /// Gate driver's largest difference between its turn-on and turn-off propagation delays, ns
    /// (it shortens the dead time the bridge sees).
    pub driver_delay_mismatch_ns: u32,
    /// Safety factor on the sum (gate resistors, temperature, spread), ≥ 1.
    pub margin: f32,
}

impl Switching {
    /// The shortest dead time that covers the switching, ns.
    pub fn min_dead_time_ns(&self) -> f32 {
        (self.turn_off_delay_ns + self.fall_ns + self.driver_delay_mismatch_ns) as f32 * self.margin
    }
}

/// The three-phase bridge on TIM1.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Bridge {
    /// PWM (and current-loop) frequency, Hz; centre-aligned, one period per loop.
    pub pwm_hz: u32,
    /// TIM1 kernel clock (t_DTS = 1 / this with CKD = 1), Hz.
    pub timer_hz: u32,
    /// Programmed dead time, ns.
    pub dead_time_ns: u32,
    /// What the dead time must cover.
    pub switching: Switching,
    /// Fraction of the inscribed circle the voltage vector may use; with min-max SVM the
    /// largest duty is `0.5 + modulation_limit / 2`.
    pub modulation_limit: f32,
    /// Whether the glue replaces the current of the phase with the largest duty (the shortest
    /// low-side window) by minus the sum of the other two whenever that duty is above
    /// [`BoardConfig::settled_duty_limit`]. Then only the second-largest duty must leave a
    /// settled window: with min-max SVM at most `0.5 + √3/4 · modulation_limit`, reached where
    /// two phases share the largest duty.
    pub reconstruct_shortest_window: bool,
    /// High-side pins U, V, W (CH1..3).
    pub high: [Pin; 3],
    /// Low-side pins U, V, W (CH1N..3N).
    pub low: [Pin; 3],
}

/// Why [`Bridge::dtg`] found no encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DeadTimeTooLong;

impl Bridge {
    /// Dead time in timer clocks, rounded up.
    pub const fn dead_time_ticks(&self) -> u32 {
        let t = self.dead_time_ns as u64 * self.timer_hz as u64;
        t.div_ceil(1_000_000_000) as u32
    }

    /// TIMx_BDTR.DTG for the dead time (CKD = 1), the shortest encoding that is not shorter
    /// (RM0440 §28.6.20): `0xxxxxxx` gives DTG × t_DTS, `10xxxxxx` (64 + DTG[5:0]) × 2 t_DTS,
    /// `110xxxxx` (32 + DTG[4:0]) × 8 t_DTS, `111xxxxx` (32 + DTG[4:0]) × 16 t_DTS.
    pub const fn dtg(&self) -> Result<u8, DeadTimeTooLong> {
        encode_dtg(self.dead_time_ticks())
    }

    /// The dead time the register gives, ns.
    pub fn programmed_dead_time_ns(&self) -> Result<f32, DeadTimeTooLong> {
        Ok(decode_dtg(self.dtg()?) as f32 * 1e9 / self.timer_hz as f32)
    }

    /// PWM period, s.
    pub fn period_s(&self) -> f32 {
        1.0 / self.pwm_hz as f32
    }

    /// Largest duty the core can ask for.
    pub fn max_duty(&self) -> f32 {
        0.5 + 0.5 * self.modulation_limit
    }

    /// The largest duty of a phase whose current is sampled: [`Bridge::max_duty`], or with
    /// [`Bridge::reconstruct_shortest_window`] the second-largest duty's bound.
    pub fn sampled_duty_max(&self) -> f32 {
        if self.reconstruct_shortest_window {
            0.5 + SQRT3_4 * self.modulation_limit
        } else {
            self.max_duty()
        }
    }

    /// Low-side conduction around the ADC trigger at the top of the count, on each side of
    /// it, at the largest sampled duty, s: half of the period's low-side time.
    pub fn low_side_half_window_s(&self) -> f32 {
        (1.0 - self.sampled_duty_max()) * self.period_s() * 0.5
    }
}

/// The phase currents with the one whose duty is the largest, if that duty is above `limit`
/// (its low-side window too short for a settled sample), replaced by minus the sum of the
/// other two (the three sum to zero in a star winding). `duties` are those of the period the
/// samples were taken in. Ties pick the first phase.
pub fn reconstruct_unsettled(currents: [f32; 3], duties: [f32; 3], limit: f32) -> [f32; 3] {
    let mut k = 0;
    for j in 1..3 {
        if duties[j] > duties[k] {
            k = j;
        }
    }
    let mut out = currents;
    if duties[k] > limit {
        out[k] = 0.0;
        out[k] = -(out[0] + out[1] + out[2]);
    }
    out
}

/// √3 / 4: the second-largest min-max SVM duty lies at most this times the modulation above 0.5.
pub const SQRT3_4: f32 = 0.433_012_7;

/// `ticks` timer clocks as the shortest DTG encoding that is not shorter.
pub const fn encode_dtg(ticks: u32) -> Result<u8, DeadTimeTooLong> {
    if ticks <= 127 {
        Ok(ticks as u8)
    } else if ticks <= 127 * 2 {
        Ok(0x80 | (ticks.div_ceil(2) - 64) as u8)
    } else if ticks <= 63 * 8 {
        Ok(0xC0 | (ticks.div_ceil(8) - 32) as u8)
    } else if ticks <= 63 * 16 {
        Ok(0xE0 | (ticks.div_ceil(16) - 32) as u8)
    } else {
        Err(DeadTimeTooLong)
    }
}

/// The dead time a DTG value gives, in timer clocks (RM0440 §28.6.20).
pub const fn decode_dtg(dtg: u8) -> u32 {
    let d = dtg as u32;
    if d & 0x80 == 0 {
        d
    } else if d & 0xC0 == 0x80 {
        (64 + (d & 0x3F)) * 2
    } else if d & 0xE0 == 0xC0 {
        (32 + (d & 0x1F)) * 8
    } else {
        (32 + (d & 0x1F)) * 16
    }
}

/// The bus-voltage divider and the limits the core trips at.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BusSense {
    /// Divider resistor from the bus to the ADC pin, Ω.
    pub top_ohm: f32,
    /// Divider resistor from the ADC pin to ground, Ω.
    pub bottom_ohm: f32,
    /// The board's rated supply maximum, V.
    pub rated_max_v: f32,
    /// Over-voltage trip, V: above the rated supply (a full supply never trips it), inside the
    /// measurable range (or it never fires).
    pub over_v: f32,
    /// Braking threshold, V (the core's `safety.bus_brake_v`): above it the current loop stops
    /// regenerating, over the 1 V below it it regenerates less. Above the rated supply (or a
    /// full supply could never brake) and below the over-voltage trip, inside the measurable
    /// range: a bench supply cannot sink the energy of a braked or back-driven motor, so the
    /// bus must stop rising before it trips.
    pub brake_v: f32,
    /// Under-voltage trip, V.
    pub under_v: f32,
}

impl BusSense {
    /// Bus volts per ADC volt.
    pub fn v_per_v(&self) -> f32 {
        (self.top_ohm + self.bottom_ohm) / self.bottom_ohm
    }

    /// Bus voltage at the ADC's full scale, V.
    pub fn full_scale_v(&self, vref_v: f32) -> f32 {
        vref_v * self.v_per_v()
    }
}

/// Headroom the over-voltage trip keeps below the ADC's full scale: a trip level at 95 % of the
/// range still has codes above it, so a rising bus crosses it before the reading saturates.
pub const BUS_TRIP_HEADROOM: f32 = 0.95;

/// Everything the glue needs to know about one board, and what the host tests check.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BoardConfig {
    /// Board name, as the boot log prints it.
    pub name: &'static str,
    /// The STM32G4 part (its pin functions).
    pub chip: Chip,
    /// System clock.
    pub clock: Clock,
    /// CAN.
    pub can: Can,
    /// Bridge and dead time.
    pub bridge: Bridge,
    /// Current sense.
    pub current: CurrentSense,
    /// ADC clock and input model.
    pub adc: Adc,
    /// Bus divider and limits.
    pub bus: BusSense,
    /// Every analog input, with its source impedance and sample time.
    pub analog: [AnalogInput; 6],
    /// The motor's stator-thermistor input, if the board has one (a regular conversion on
    /// ADC1, checked like the other slow inputs). `None` on the ESC1, whose connectors carry no
    /// motor thermistor. The glue does not convert it yet (it is outside [`SLOW_ROUND`]), so
    /// [`BoardConfig::core_config`] leaves `thermal.motor_ntc_fitted` false until it does.
    pub motor_ntc: Option<AnalogInput>,
    /// The hardware over-current cut (comparators and DAC3 into TIM1's break).
    pub over_current: OverCurrentCut,
    /// Motor quadrature encoder A, B (TIM4 CH1, CH2).
    pub motor_encoder: [Pin; 2],
    /// Motor encoder index, captured on TIM4 CH3 (rising edge) and reported to the core as
    /// `ForceSample::motor_index`.
    pub motor_index: Option<Pin>,
    /// Motor Hall sensors A, B, C, read as inputs in every current step into
    /// `CurrentSample::hall` (bit 0 = A), if fitted; [`BoardConfig::core_config`] sets the
    /// core's `motor.hall_sensors` from it.
    pub motor_hall: Option<[Pin; 3]>,
    /// Elastomer quadrature sensor A, B (TIM2 CH1, CH2).
    pub deflection_encoder: [Pin; 2],
    /// Status LED.
    pub led: Pin,
    /// Independent-watchdog timeout, µs: a current loop that stops (a stalled ADC trigger, a
    /// hung interrupt) resets the chip, and the reset opens the bridge.
    pub iwdg_timeout_us: u32,
    /// The image drives a joint of the leg (its joint encoder, elastomer and moment arm are
    /// the leg's control inputs): the core refuses the bench configuration
    /// (`vlca_firmware::Config::leg_joint`). False on both boards here, which run a single
    /// actuator or a bare motor on the bench (docs/flashing.md "Bring-up checklist").
    pub leg_joint: bool,
}

/// Why a [`BoardConfig`] is refused.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigError {
    /// The dead time is shorter than the switching it must cover.
    DeadTimeTooShort {
        /// Programmed, ns.
        programmed_ns: f32,
        /// Needed, ns.
        needed_ns: f32,
    },
    /// The dead time does not fit the DTG register.
    DeadTimeTooLong,
    /// At the largest duty the low-side window is shorter than dead time plus settling, or
    /// than the current samples.
    DutyWindow {
        /// Half low-side window at the largest duty, ns.
        window_ns: f32,
        /// What it must hold, ns.
        needed_ns: f32,
    },
    /// The modulation limit is outside (0, 1].
    ModulationLimit,
    /// A bus limit is not inside the measurable range, or the limits are out of order.
    BusLimit {
        /// The limit, V.
        limit_v: f32,
        /// The bus voltage at full scale, V.
        full_scale_v: f32,
    },
    /// The over-voltage trip is below the rated supply: a full supply would trip it.
    BusTripBelowRated,
    /// The braking threshold is not above the rated supply and below the over-voltage trip.
    BusBrake,
    /// A PLL value is outside RM0440's ranges, or SYSCLK is not what the timings assume.
    Clock,
    /// A bit-timing field is outside the FDCAN's range, or SJW > tseg2.
    CanField,
    /// The bit timing does not give its bit rate from the kernel clock.
    CanBitrate {
        /// Bit rate reached, bit/s.
        got: u32,
    },
    /// The sample point is outside 75..=90 %.
    CanSamplePoint,
    /// The bit timing tolerates less clock error than the clock source has.
    CanTolerance {
        /// Tolerance of the timing, ppm.
        timing_ppm: f32,
        /// Tolerance of the clock source, ppm.
        source_ppm: u32,
    },
    /// An input's sample time is too short for its source impedance.
    SampleTime(AnalogRole),
    /// The PGA gain is not one of the op-amp's, or the op-amp mode does not match the front end.
    Pga,
    /// The zero-current level or its tolerance leaves no room for the current range.
    CurrentZero,
    /// A pin has two roles.
    PinReused(Pin),
    /// A phase's VINP or VINM0 pin is not its op-amp's (phase index 0..=2).
    OpAmpPin(u8),
    /// An analog input's pin has no ADC1 channel on the board's chip.
    AdcChannel(AnalogRole),
    /// A phase current is not injected, or a slow input is (it would lengthen the injected
    /// sequence and delay the current-loop interrupt), or a slow input of [`SLOW_ROUND`] is
    /// missing.
    Conversion(AnalogRole),
    /// A regular conversion does not end within half a PWM period, so it could still run when
    /// the next injected trigger comes.
    RegularTooLong(AnalogRole),
    /// A phase's comparator does not watch that phase's op-amp input, has no DAC3 channel, or
    /// two phases share one, or no ADC can read that input for the boot check (phase index
    /// 0..=2).
    ComparatorPin(u8),
    /// The over-current cut's threshold is not between the software trip and the stage's
    /// rating, or its DAC code is outside the DAC's range.
    OverCurrentCut {
        /// Lowest current the spread of the threshold may cut at, A.
        low_a: f32,
        /// Highest, A.
        high_a: f32,
    },
    /// The watchdog timeout is not between 2 and 100 current-loop periods.
    Watchdog,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ConfigError::DeadTimeTooShort {
                programmed_ns,
                needed_ns,
            } => write!(
                f,
                "dead time {programmed_ns} ns is below the {needed_ns} ns the switching needs"
            ),
            ConfigError::DeadTimeTooLong => f.write_str("dead time does not fit TIMx_BDTR.DTG"),
            ConfigError::DutyWindow {
                window_ns,
                needed_ns,
            } => write!(
                f,
                "low-side half window {window_ns} ns at the largest duty is below {needed_ns} ns"
            ),
            ConfigError::ModulationLimit => f.write_str("modulation limit outside (0, 1]"),
            ConfigError::BusLimit {
                limit_v,
                full_scale_v,
            } => write!(
                f,
                "bus limit {limit_v} V outside the measurable range (full scale {full_scale_v} V)"
            ),
            ConfigError::BusTripBelowRated => {
                f.write_str("over-voltage trip below the board's rated supply")
            }
            ConfigError::BusBrake => f.write_str(
                "braking threshold not between the rated supply and the over-voltage trip",
            ),
            ConfigError::Clock => f.write_str("PLL outside RM0440's ranges"),
            ConfigError::CanField => f.write_str("CAN bit-timing field out of range"),
            ConfigError::CanBitrate { got } => write!(f, "CAN bit timing gives {got} bit/s"),
            ConfigError::CanSamplePoint => f.write_str("CAN sample point outside 75..=90 %"),
            ConfigError::CanTolerance {
                timing_ppm,
                source_ppm,
            } => write!(
                f,
                "CAN timing tolerates {timing_ppm} ppm, the clock source drifts {source_ppm} ppm"
            ),
            ConfigError::SampleTime(role) => {
                write!(
                    f,
                    "sample time too short for the source impedance of {role:?}"
                )
            }
            ConfigError::Pga => f.write_str("op-amp mode or gain does not match the front end"),
            ConfigError::CurrentZero => f.write_str("zero-current level or tolerance out of range"),
            ConfigError::PinReused(p) => write!(f, "pin {p} has two roles"),
            ConfigError::OpAmpPin(i) => write!(f, "phase {i}'s pins are not its op-amp's"),
            ConfigError::AdcChannel(role) => {
                write!(f, "the pin of {role:?} has no ADC1 channel on this chip")
            }
            ConfigError::Conversion(role) => {
                write!(f, "{role:?} is converted in the wrong sequence, or missing")
            }
            ConfigError::RegularTooLong(role) => {
                write!(f, "the regular conversion of {role:?} is longer than half a period")
            }
            ConfigError::ComparatorPin(i) => {
                write!(f, "phase {i}'s comparator does not watch its op-amp input")
            }
            ConfigError::OverCurrentCut { low_a, high_a } => write!(
                f,
                "over-current cut spans {low_a}..{high_a} A, outside the software trip and the stage rating"
            ),
            ConfigError::Watchdog => f.write_str("watchdog timeout outside 2..=100 loop periods"),
        }
    }
}

impl BoardConfig {
    /// The control core's configuration for this board: the core's defaults with the board's
    /// limits.
    ///
    /// - The bus limits are the board's ([`BusSense`]): the core's 58 V default lies above the
    ///   ESC1 divider's 34.3 V full scale and could never trip. The measurable range goes in
    ///   too, so that no later parameter write can move a limit above it.
    /// - The modulation limit is the board's, which keeps the low-side window around the ADC
    ///   trigger longer than dead time plus the amplifiers' settling.
    /// - The current loop runs at the board's PWM rate (one loop per PWM period).
    /// - The load-cell cross-check is off: the actuator's own board has no load cell (the force
    ///   sample reports 0 N; the check belongs to test stands that wire one).
    /// - A leg-joint image ([`BoardConfig::leg_joint`]) marks the core's configuration, which
    ///   then refuses the bench wiring at boot and as a parameter write.
    pub fn core_config(&self) -> vlca_firmware::Config {
        let mut config = vlca_firmware::Config::default();
        config.load_cell.check_enabled = false;
        config.leg_joint = self.leg_joint;
        config.safety.bus_over_v = self.bus.over_v;
        config.safety.bus_under_v = self.bus.under_v;
        config.safety.bus_brake_v = self.bus.brake_v;
        config.safety.bus_measurable_max_v =
            self.bus.full_scale_v(self.adc.vref_v) * BUS_TRIP_HEADROOM;
        config.current.modulation_limit = self.bridge.modulation_limit;
        config.rates.current_loop_hz = self.bridge.pwm_hz;
        // A real board starts uncommissioned, with its incremental quadrature encoder: it
        // refuses to enable until commissioning has measured R, L, the direction and this
        // power cycle's offset (docs/firmware.md "Commissioning"), and saved parameters
        // restore the first three.
        config.motor.commissioned = false;
        config.motor.encoder_incremental = true;
        config.motor.hall_sensors = self.motor_hall.is_some();
        config
    }

    /// Checks every rule; the first broken one is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_clock()?;
        self.check_dead_time()?;
        self.check_duty_window()?;
        self.check_bus()?;
        self.check_can()?;
        self.check_analog()?;
        self.check_current()?;
        self.check_pins()?;
        self.check_chip_pins()?;
        self.check_over_current()?;
        let period_us = 1e6 / self.bridge.pwm_hz as f32;
        let wd = self.iwdg_timeout_us as f32;
        if !(wd >= 2.0 * period_us && wd <= 100.0 * period_us) {
            return Err(ConfigError::Watchdog);
        }
        Ok(())
    }

    fn check_clock(&self) -> Result<(), ConfigError> {
        let c = &self.clock;
        let input = c.source.hz() / c.prediv.max(1);
        let ok = (1..=16).contains(&c.prediv)
            && (8..=127).contains(&c.mul)
            && matches!(c.divr, 2 | 4 | 6 | 8)
            && matches!(c.divq, 2 | 4 | 6 | 8)
            && (2_660_000..=16_000_000).contains(&input)
            && (96_000_000..=344_000_000).contains(&c.vco_hz())
            && c.sysclk_hz() <= 170_000_000
            && c.pllq_hz() <= 170_000_000
            && self.bridge.timer_hz == c.sysclk_hz()
            && self.adc.kernel_hz == c.sysclk_hz()
            && self.adc.clock_hz() <= 60e6;
        if ok {
            Ok(())
        } else {
            Err(ConfigError::Clock)
        }
    }

    fn check_dead_time(&self) -> Result<(), ConfigError> {
        let programmed_ns = self
            .bridge
            .programmed_dead_time_ns()
            .map_err(|_| ConfigError::DeadTimeTooLong)?;
        let needed_ns = self.bridge.switching.min_dead_time_ns();
        if self.bridge.switching.margin >= 1.0 && programmed_ns >= needed_ns {
            Ok(())
        } else {
            Err(ConfigError::DeadTimeTooShort {
                programmed_ns,
                needed_ns,
            })
        }
    }

    /// The time from the ADC trigger to the end of the last current sample: on ADC2 the V
    /// sample, its conversion, then the W sample (ADC1 samples U alone).
    fn current_sampling_s(&self) -> f32 {
        let st = |role| {
            self.analog
                .iter()
                .find(|a| a.role == role)
                .map_or(0.0, |a| a.sample.cycles())
        };
        let cycles =
            st(AnalogRole::CurrentV) + self.adc.conversion_cycles + st(AnalogRole::CurrentW);
        let u = st(AnalogRole::CurrentU);
        (if u > cycles { u } else { cycles }) / self.adc.clock_hz()
    }

    /// What the low side must conduct on each side of the ADC trigger, s: dead time plus the
    /// amplifier's settling before it, the current samples after it.
    fn needed_half_window_s(&self) -> f32 {
        let settle = (self.bridge.dead_time_ns + self.current.settle_ns) as f32 * 1e-9;
        let sample = self.current_sampling_s();
        if settle > sample {
            settle
        } else {
            sample
        }
    }

    /// The duty above which a phase's current sample is not settled: `1 − 2 t / T` with `t`
    /// the needed half window. The glue reconstructs such a phase from the other two when
    /// [`Bridge::reconstruct_shortest_window`] is set.
    pub fn settled_duty_limit(&self) -> f32 {
        1.0 - 2.0 * self.needed_half_window_s() / self.bridge.period_s()
    }

    fn check_duty_window(&self) -> Result<(), ConfigError> {
        let m = self.bridge.modulation_limit;
        if !(m > 0.0 && m <= 1.0) {
            return Err(ConfigError::ModulationLimit);
        }
        let window_ns = self.bridge.low_side_half_window_s() * 1e9;
        let needed_ns = self.needed_half_window_s() * 1e9;
        if window_ns >= needed_ns {
            Ok(())
        } else {
            Err(ConfigError::DutyWindow {
                window_ns,
                needed_ns,
            })
        }
    }

    fn check_bus(&self) -> Result<(), ConfigError> {
        let b = &self.bus;
        let full_scale_v = b.full_scale_v(self.adc.vref_v);
        for limit_v in [b.under_v, b.brake_v, b.over_v] {
            if !(limit_v > 0.0 && limit_v <= full_scale_v * BUS_TRIP_HEADROOM) {
                return Err(ConfigError::BusLimit {
                    limit_v,
                    full_scale_v,
                });
            }
        }
        if b.under_v >= b.over_v {
            return Err(ConfigError::BusLimit {
                limit_v: b.under_v,
                full_scale_v,
            });
        }
        if b.over_v <= b.rated_max_v {
            return Err(ConfigError::BusTripBelowRated);
        }
        if !(b.brake_v > b.rated_max_v && b.brake_v < b.over_v) {
            return Err(ConfigError::BusBrake);
        }
        Ok(())
    }

    fn check_can(&self) -> Result<(), ConfigError> {
        let t = &self.can.timing;
        let fields = (1..=512).contains(&t.prescaler)
            && (2..=256).contains(&t.tseg1)
            && (1..=128).contains(&t.tseg2)
            && t.sjw >= 1
            && t.sjw <= t.tseg2;
        if !fields {
            return Err(ConfigError::CanField);
        }
        let got = t.bitrate_at(self.clock.pllq_hz());
        if got != t.bitrate || self.clock.pllq_hz() % (t.prescaler as u32 * t.quanta()) != 0 {
            return Err(ConfigError::CanBitrate { got });
        }
        let sp = t.sample_point();
        if !(0.75..=0.90).contains(&sp) {
            return Err(ConfigError::CanSamplePoint);
        }
        let timing_ppm = t.tolerance_ppm();
        let source_ppm = self.clock.source.tolerance_ppm();
        if timing_ppm < source_ppm as f32 {
            return Err(ConfigError::CanTolerance {
                timing_ppm,
                source_ppm,
            });
        }
        Ok(())
    }

    fn check_analog(&self) -> Result<(), ConfigError> {
        for a in self.analog.iter().chain(self.motor_ntc.iter()) {
            if self.adc.max_source_ohm(a.sample) < a.source_ohm {
                return Err(ConfigError::SampleTime(a.role));
            }
            let current = matches!(
                a.role,
                AnalogRole::CurrentU | AnalogRole::CurrentV | AnalogRole::CurrentW
            );
            let wanted = if current {
                Conversion::Injected
            } else {
                Conversion::Regular
            };
            if a.conversion != wanted {
                return Err(ConfigError::Conversion(a.role));
            }
            if !current && self.regular_conversion_s(a.role) > 0.5 * self.bridge.period_s() {
                return Err(ConfigError::RegularTooLong(a.role));
            }
        }
        for role in SLOW_ROUND {
            if !self.analog.iter().any(|a| a.role == role) {
                return Err(ConfigError::Conversion(role));
            }
        }
        Ok(())
    }

    /// One regular conversion of `role`, sampling plus conversion, s (0 for a role the data
    /// does not have).
    pub fn regular_conversion_s(&self, role: AnalogRole) -> f32 {
        self.analog
            .iter()
            .chain(self.motor_ntc.iter())
            .find(|a| a.role == role)
            .map_or(0.0, |a| {
                (a.sample.cycles() + self.adc.conversion_cycles) / self.adc.clock_hz()
            })
    }

    /// From the trigger to the end of the longer injected sequence, s: when the current-loop
    /// interrupt (ADC2's end of sequence, the longer of the two) can start. Each injected input
    /// of an ADC is sampled and converted in turn; ADC1 has I_U, ADC2 I_V and I_W.
    pub fn injected_sequence_s(&self) -> f32 {
        let adc1 = [AnalogRole::CurrentU];
        let adc2 = [AnalogRole::CurrentV, AnalogRole::CurrentW];
        let of = |roles: &[AnalogRole]| -> f32 {
            let cycles: f32 = self
                .analog
                .iter()
                .filter(|a| a.conversion == Conversion::Injected && roles.contains(&a.role))
                .map(|a| a.sample.cycles() + self.adc.conversion_cycles)
                .sum();
            cycles / self.adc.clock_hz()
        };
        let (a, b) = (of(&adc1), of(&adc2));
        if a > b {
            a
        } else {
            b
        }
    }

    fn check_current(&self) -> Result<(), ConfigError> {
        let c = &self.current;
        if !matches!(c.pga_gain, 2 | 4 | 8 | 16 | 32 | 64) || c.pga_mode != PgaMode::BiasedVinm0 {
            return Err(ConfigError::Pga);
        }
        let v = self.adc.vref_v;
        let ok = c.nominal_zero_v > 0.0
            && c.nominal_zero_v < v
            && c.zero_tolerance_v > 0.0
            && c.nominal_zero_v - c.zero_tolerance_v > 0.1 * v
            && c.nominal_zero_v + c.zero_tolerance_v < 0.9 * v
            && c.shunt_ohm > 0.0
            && c.overall_gain_v_per_v.is_finite()
            && c.overall_gain_v_per_v != 0.0;
        if ok {
            Ok(())
        } else {
            Err(ConfigError::CurrentZero)
        }
    }

    /// The op-amp input's rise per ampere flowing down a low-side shunt, V/A: the shunt times
    /// the network's gain to VINP, which is the overall gain over the PGA's non-inverting gain
    /// (biased PGA: `V_out = G V_INP − (G − 1) V_INM0`, so `dV_out / dV_INP = G`). Positive for
    /// the inverting front ends of both boards (negative overall gain).
    pub fn vinp_v_per_a(&self) -> f32 {
        let c = &self.current;
        -c.shunt_ohm * c.overall_gain_v_per_v / c.pga_gain as f32
    }

    /// The comparators' threshold, V: the op-amp input's zero-current level plus the rise at
    /// [`OverCurrentCut::limit_a`]. The zero-current level is taken as the output's,
    /// `CurrentSense::nominal_zero_v`: the board's bias networks are assumed to hold VINP and
    /// VINM0 at one level, so that the biased PGA's output sits at it (unconfirmed here; the
    /// bring-up checklist measures VINP with a meter before the cut is trusted).
    pub fn over_current_threshold_v(&self) -> f32 {
        self.current.nominal_zero_v + self.over_current.limit_a * self.vinp_v_per_a()
    }

    /// DAC3's 12-bit right-aligned code for the threshold (DAC_DHR12Rx; full scale VREF+,
    /// rounded to the nearest code). 0 for a threshold below the range, which
    /// [`BoardConfig::validate`] refuses.
    pub fn over_current_dac_code(&self) -> u16 {
        let code = self.over_current_threshold_v() / self.adc.vref_v * 4095.0 + 0.5;
        if (0.0..=65535.0).contains(&code) {
            code as u16
        } else {
            0
        }
    }

    /// The largest distance of an op-amp input's zero-current level from the level the
    /// threshold assumes (`nominal_zero_v`), V: the output's tolerance seen at VINP,
    /// `zero_tolerance_v / pga_gain` (12.5 mV on both boards). The boot measures each input with
    /// the bridge off and keeps the bridge off beyond it ([`BoardConfig::vinp_zeros_ok`]).
    pub fn vinp_zero_tolerance_v(&self) -> f32 {
        self.current.zero_tolerance_v / self.current.pga_gain as f32
    }

    /// Whether the op-amp inputs' measured zero-current levels, V (phases U, V, W), hold the
    /// threshold's assumption within [`BoardConfig::vinp_zero_tolerance_v`]. NaN fails.
    pub fn vinp_zeros_ok(&self, zeros_v: [f32; 3]) -> bool {
        let tol = self.vinp_zero_tolerance_v();
        zeros_v
            .iter()
            .all(|z| (z - self.current.nominal_zero_v).abs() <= tol)
    }

    /// The currents the cut may open at once every error is counted, A: the limit ± the zero
    /// level's tolerance at VINP ([`BoardConfig::vinp_zero_tolerance_v`], checked at boot) plus
    /// the comparator's and DAC's error, over [`BoardConfig::vinp_v_per_a`].
    pub fn over_current_span_a(&self) -> (f32, f32) {
        let oc = &self.over_current;
        let err_v = self.vinp_zero_tolerance_v() + oc.threshold_error_v;
        let err_a = err_v / self.vinp_v_per_a();
        (oc.limit_a - err_a, oc.limit_a + err_a)
    }

    fn check_over_current(&self) -> Result<(), ConfigError> {
        let oc = &self.over_current;
        for (i, (&comp, phase)) in oc.comparators.iter().zip(&self.current.phases).enumerate() {
            let shared = oc.comparators.iter().filter(|&&c| c == comp).count() > 1;
            if shared
                || self.chip.comp_inp0(comp) != Some(phase.vinp)
                || comp_dac3_channel(comp).is_none()
                || self.chip.adc12_channel(phase.vinp).is_none()
            {
                return Err(ConfigError::ComparatorPin(i as u8));
            }
        }
        let (low_a, high_a) = self.over_current_span_a();
        let code = self.over_current_dac_code();
        let core_trip_a = self.core_config().current.i_trip_a;
        let ok = self.vinp_v_per_a() > 0.0
            && oc.hysteresis_mv % 10 == 0
            && oc.hysteresis_mv <= 70
            && oc.threshold_error_v >= 0.0
            && low_a > core_trip_a
            && high_a < oc.stage_rating_a
            && (1..4095).contains(&code);
        if ok {
            Ok(())
        } else {
            Err(ConfigError::OverCurrentCut { low_a, high_a })
        }
    }

    /// Pins against the chip's functions: each phase's VINP and VINM0 are its op-amp's, and
    /// every analog input with a pin has an ADC1 channel there.
    fn check_chip_pins(&self) -> Result<(), ConfigError> {
        for (i, (phase, &(vinp, vinm0))) in self
            .current
            .phases
            .iter()
            .zip(&OPAMP_VINP0_VINM0)
            .enumerate()
        {
            if phase.vinp != vinp || phase.vinm0 != vinm0 {
                return Err(ConfigError::OpAmpPin(i as u8));
            }
        }
        for a in self.analog.iter().chain(self.motor_ntc.iter()) {
            if let Some(pin) = a.pin {
                if self.chip.adc1_channel(pin).is_none() {
                    return Err(ConfigError::AdcChannel(a.role));
                }
            }
        }
        Ok(())
    }

    /// Every pin with a role, in one list (unused slots `None`).
    pub fn pins(&self) -> [Option<Pin>; 30] {
        let c = &self.current.phases;
        let a = |i: usize| self.analog.get(i).and_then(|x| x.pin);
        [
            Some(self.bridge.high[0]),
            Some(self.bridge.high[1]),
            Some(self.bridge.high[2]),
            Some(self.bridge.low[0]),
            Some(self.bridge.low[1]),
            Some(self.bridge.low[2]),
            Some(c[0].vinp),
            Some(c[1].vinp),
            Some(c[2].vinp),
            Some(c[0].vinm0),
            Some(c[1].vinm0),
            Some(c[2].vinm0),
            a(3),
            a(4),
            a(5),
            self.motor_ntc.and_then(|x| x.pin),
            Some(self.can.rx),
            Some(self.can.tx),
            self.can.termination,
            self.can.transceiver_shutdown,
            Some(self.motor_encoder[0]),
            Some(self.motor_encoder[1]),
            self.motor_index,
            self.motor_hall.map(|h| h[0]),
            self.motor_hall.map(|h| h[1]),
            self.motor_hall.map(|h| h[2]),
            Some(self.deflection_encoder[0]),
            Some(self.deflection_encoder[1]),
            Some(self.led),
            // The SWD pins, which no role may take (a board that reconfigures them locks out
            // the probe).
            Some(Pin::new('A', 13)),
        ]
    }

    fn check_pins(&self) -> Result<(), ConfigError> {
        let pins = self.pins();
        for (i, p) in pins.iter().enumerate() {
            let Some(p) = p else { continue };
            if pins.iter().skip(i + 1).any(|q| q.as_ref() == Some(p)) || *p == Pin::new('A', 14) {
                return Err(ConfigError::PinReused(*p));
            }
        }
        Ok(())
    }
}

/// The 170 MHz clock both boards use.
const fn clock(source: ClockSource, prediv: u32) -> Clock {
    Clock {
        source,
        prediv,
        mul: 85,
        divr: 2,
        divq: 2,
    }
}

/// 1 Mbit/s from the 170 MHz PLLQ kernel clock: 170 MHz / 10 = 17 MHz quanta, 17 quanta per
/// bit (1 + 13 + 3), sample point 14/17 = 82.4 %, SJW 3. Every node on the bus must use a
/// timing with the same bit rate and a sample point within a quantum or two of this one
/// (`docs/flashing.md`, "CAN bit timing"); the tolerance is 6 880 ppm (0.69 %), far above a crystal's.
pub const CAN_1M_170MHZ: CanBitTiming = CanBitTiming {
    bitrate: 1_000_000,
    prescaler: 10,
    tseg1: 13,
    tseg2: 3,
    sjw: 3,
};

/// Standard-id filter slots of the FDCAN (RM0440: 28 standard filter elements).
pub const CAN_STANDARD_FILTERS: usize = 28;

/// Whether a node needs frames of `kind`: everything sent to nodes, plus heartbeats, which
/// carry the other nodes' ids (the core's duplicate-id check). Other nodes' telemetry, fault
/// frames, acknowledgements and version replies are filtered out in hardware, so that they
/// cannot fill the 3-deep RX FIFO ahead of a setpoint.
pub fn node_listens_to(kind: vlca_protocol::MessageKind) -> bool {
    use vlca_protocol::schema::Direction;
    kind.def().direction == Direction::HostToNode || kind == vlca_protocol::MessageKind::Heartbeat
}

/// The acceptance filters as classic (id, mask) pairs, one per kind the node consumes: the
/// kind in the id's high 7 bits, any low nibble (the node id is a runtime parameter, so the
/// filters select kinds and the core checks the address). Everything that matches none is
/// rejected (FDCAN_RXGFC: non-matching standard and extended frames and remote frames).
pub fn can_filters() -> [Option<(u16, u16)>; CAN_STANDARD_FILTERS] {
    let mut out = [None; CAN_STANDARD_FILTERS];
    let kinds = vlca_protocol::MessageKind::ALL
        .into_iter()
        .filter(|k| node_listens_to(*k));
    for (slot, kind) in out.iter_mut().zip(kinds) {
        *slot = Some(((kind as u16) << vlca_protocol::schema::ID_LOW_BITS, 0x7F0));
    }
    out
}

/// Whether `can_filters` accepts the 11-bit id `id`.
pub fn can_filters_accept(id: u16) -> bool {
    can_filters()
        .iter()
        .flatten()
        .any(|&(f, m)| id & m == f & m)
}

/// The STM32G4's ADC input model at 170 MHz / 4.
const ADC_170MHZ: Adc = Adc {
    vref_v: 3.3,
    kernel_hz: 170_000_000,
    prescaler: 4,
    bits: 12,
    c_adc_f: 5e-12,
    r_adc_ohm: 1_000.0,
    conversion_cycles: 12.5,
};

impl BoardConfig {
    /// ST's B-G431B-ESC1 (UM2516): STL180N6F7 MOSFETs behind L6387ED drivers, 3 mΩ shunts into
    /// the internal op-amps, an 8 MHz crystal, a CAN transceiver with switchable termination.
    pub const B_G431B_ESC1: BoardConfig = BoardConfig {
        name: "B-G431B-ESC1",
        chip: Chip::Stm32g431cb,
        // The kit's 8 MHz crystal (X2, UM2516; NuttX's port clocks from it too): 8 / 2 × 85 =
        // 340 MHz VCO, R / 2 = 170 MHz SYSCLK, Q / 2 = 170 MHz FDCAN kernel clock. ±50 ppm is a
        // typical crystal's total tolerance (the part's own figure is unconfirmed here).
        clock: clock(
            ClockSource::Hse {
                hz: 8_000_000,
                tolerance_ppm: 50,
            },
            2,
        ),
        can: Can {
            timing: CAN_1M_170MHZ,
            rx: Pin::new('A', 11),
            tx: Pin::new('B', 9),
            // CAN_TERM on PC14, high switches the on-board 120 Ω in (the NuttX port drives it).
            termination: Some(Pin::new('C', 14)),
            terminate: false,
            // UM2516's transceiver standby pin is unconfirmed here (the NuttX port drives only
            // CAN_TERM): left undriven, which `run` changes to driven low once a pin is named.
            transceiver_shutdown: None,
        },
        bridge: Bridge {
            pwm_hz: 20_000,
            timer_hz: 170_000_000,
            // 500 ns, the figure the NuttX port states for this board, 2.3 × the switching
            // figures below.
            dead_time_ns: 500,
            // STL180N6F7 turn-off delay and fall time and the L6387ED's delay mismatch, as
            // recalled from their datasheets (unconfirmed here), with a factor 1.5 for the
            // board's gate resistors and temperature. The checklist measures the dead time at
            // the gates.
            switching: Switching {
                turn_off_delay_ns: 80,
                fall_ns: 40,
                driver_delay_mismatch_ns: 25,
                margin: 1.5,
            },
            // The core's 0.95, made possible by the reconstruction below: the low side must
            // conduct for dead time plus settling (500 + 1300 ns) before the mid-window
            // trigger, so a sampled duty may be at most 1 − 2 × 1.8 / 50 = 0.928. The largest
            // duty, 0.975, is above it and its phase is reconstructed; the second-largest is at
            // most 0.5 + 0.433 × 0.95 = 0.911. (Without the reconstruction m ≤ 0.856.)
            modulation_limit: 0.95,
            reconstruct_shortest_window: true,
            high: [Pin::new('A', 8), Pin::new('A', 9), Pin::new('A', 10)],
            low: [Pin::new('C', 13), Pin::new('A', 12), Pin::new('B', 15)],
        },
        current: CurrentSense {
            shunt_ohm: 0.003,
            // UM2516's front end: PGA ×16 with the bias network on VINM0, −9.14 V/V overall
            // around 1.65 V (the figures both public ports use).
            pga_mode: PgaMode::BiasedVinm0,
            pga_gain: 16,
            overall_gain_v_per_v: -9.14,
            nominal_zero_v: 1.65,
            // 0.2 V = 2.2 A: a healthy amplifier sits well inside it.
            zero_tolerance_v: 0.2,
            // 1.3 µs: measured on this board after a switch turns off, by the FOC-Stim project's
            // B-G431B-ESC1 support (a public measurement; the checklist repeats it).
            settle_ns: 1_300,
            phases: [
                PhaseSense {
                    vinp: Pin::new('A', 1),
                    vinm0: Pin::new('A', 3),
                },
                PhaseSense {
                    vinp: Pin::new('A', 7),
                    vinm0: Pin::new('A', 5),
                },
                PhaseSense {
                    vinp: Pin::new('B', 0),
                    vinm0: Pin::new('B', 2),
                },
            ],
        },
        adc: ADC_170MHZ,
        // 169 kΩ / 18 kΩ (×10.4, UM2516): 34.3 V at full scale. The board is rated to 25 V
        // (both public ports), so the trip sits at 27 V, above a full 6S pack and 2.8 V below
        // the headroom limit (32.6 V). Under-voltage at 10 V, above the 7 V the NuttX port
        // gives as the board's minimum.
        bus: BusSense {
            top_ohm: 169_000.0,
            bottom_ohm: 18_000.0,
            rated_max_v: 25.0,
            over_v: 27.0,
            // Halfway between the rating and the trip: regeneration is scaled down from 25 V
            // and stops at 26 V, so a braked or back-driven motor leaves the bus below the
            // trip (the simulated ESC1 bench, `sim/tests/regen.rs`).
            brake_v: 26.0,
            under_v: 10.0,
        },
        analog: ESC1_ANALOG,
        // The ESC1 has no motor-thermistor input (UM2516: its connectors carry the phases, the
        // encoder/Hall inputs, the potentiometer, CAN and power; its NTC is the PCB's).
        motor_ntc: None,
        over_current: ESC1_OVER_CURRENT,
        // J8 (UM2516): A, B and Z of the encoder, which are also the connector's Hall
        // inputs H1..H3 (the NuttX port reads its Halls on PB6, PB7, PB8). With the encoder fitted the Halls have no pins left (`motor_hall`
        // on PB6..PB8 is refused as a second role); a Hall motor on this board needs the
        // encoder elsewhere, and the core needs the encoder for the angle.
        motor_encoder: [Pin::new('B', 6), Pin::new('B', 7)],
        motor_index: Some(Pin::new('B', 8)),
        motor_hall: None,
        deflection_encoder: [Pin::new('A', 15), Pin::new('B', 3)],
        led: Pin::new('C', 6),
        // 1 ms = 20 current-loop periods.
        iwdg_timeout_us: 1_000,
        leg_joint: false,
    };

    /// The generic STM32G474RE board (a NUCLEO-G474RE and a power stage that copies the ESC1's
    /// front end and divider).
    pub const STM32G474: BoardConfig = BoardConfig {
        name: "STM32G474",
        chip: Chip::Stm32g474re,
        // The Nucleo's 24 MHz HSE crystal (as recalled from its user manual, UM2505;
        // unconfirmed here: check X3 before the first power-up): 24 / 6 × 85 = 340 MHz VCO.
        // A missing crystal stops the boot in the clock setup, before any output is driven.
        clock: clock(
            ClockSource::Hse {
                hz: 24_000_000,
                tolerance_ppm: 50,
            },
            6,
        ),
        can: Can {
            timing: CAN_1M_170MHZ,
            rx: Pin::new('A', 11),
            tx: Pin::new('A', 12),
            // External transceiver and termination: wired by the stage, not the Nucleo.
            termination: None,
            terminate: false,
            transceiver_shutdown: None,
        },
        bridge: Bridge {
            low: [Pin::new('B', 13), Pin::new('B', 14), Pin::new('B', 15)],
            ..Self::B_G431B_ESC1.bridge
        },
        current: Self::B_G431B_ESC1.current,
        adc: ADC_170MHZ,
        // The ESC1's divider, so the same 34.3 V range: a 48 V stage needs its own divider
        // (and this check will say so).
        bus: Self::B_G431B_ESC1.bus,
        analog: G474_ANALOG,
        motor_ntc: Some(G474_MOTOR_NTC),
        // The ESC1's front end, so the same comparators and threshold.
        over_current: ESC1_OVER_CURRENT,
        motor_encoder: [Pin::new('B', 6), Pin::new('B', 7)],
        motor_index: Some(Pin::new('B', 8)),
        motor_hall: None,
        deflection_encoder: [Pin::new('A', 15), Pin::new('B', 3)],
        // Not the Nucleo's LD2 on PA5: PA5 is OPAMP2_VINM0, which the biased PGA needs for
        // phase V (remove the Nucleo's LD2 link, UM2505). An LED on PC6, as on the ESC1.
        led: Pin::new('C', 6),
        iwdg_timeout_us: 1_000,
        leg_joint: false,
    };
}

/// The ESC1's over-current cut. 55 A: the threshold's spread (the zero tolerance 0.2 V / 16 =
/// 12.5 mV at VINP plus 5 mV of comparator and DAC error, over 1.71 mV/A) is ±10.2 A, so the cut
/// lies in 44.8..65.2 A, above the core's 40 A software trip (`CurrentLoop::i_trip_a`, which it
/// must not pre-empt) and below the stage's rating. The rating taken is the STL180N6F7's
/// continuous drain current, 120 A at 25 °C case (its datasheet as recalled, unconfirmed here);
/// the cut guards against the fast faults (shoot-through, a shorted phase) that rise past it in
/// microseconds, not the thermal limit, which the core's current limit and derating keep. The
/// board's own output rating is 40 A peak (the NuttX port's board parameters): the cut lies
/// above it, because with a spread of ±10.2 A no threshold fits between the 40 A software trip
/// and 40 A; a current between the two is the software trip's, one period (50 µs) later.
/// COMP1, COMP2, COMP4 sit on PA1, PA7, PB0, the op-amps' VINP0 pins. 10 mV hysteresis
/// (5.8 A) keeps a threshold crossing from chattering; the break latches anyway (AOE = 0).
const ESC1_OVER_CURRENT: OverCurrentCut = OverCurrentCut {
    limit_a: 55.0,
    comparators: [1, 2, 4],
    hysteresis_mv: 10,
    threshold_error_v: 0.005,
    stage_rating_a: 120.0,
};

/// The ESC1's analog inputs. The currents come from the op-amps' internal outputs (low
/// impedance, taken as 100 Ω, unconfirmed). The three slow inputs see the board's dividers:
/// the bus divider's Thevenin impedance is 169 k ∥ 18 k = 16.3 kΩ; the NTC and potentiometer
/// networks are taken as the same order (unconfirmed), so all three get 92.5 cycles (2.2 µs).
const ESC1_ANALOG: [AnalogInput; 6] = [
    AnalogInput {
        role: AnalogRole::CurrentU,
        pin: None,
        source_ohm: 100.0,
        sample: SampleTime::Cycles6_5,
        conversion: Conversion::Injected,
    },
    AnalogInput {
        role: AnalogRole::CurrentV,
        pin: None,
        source_ohm: 100.0,
        sample: SampleTime::Cycles6_5,
        conversion: Conversion::Injected,
    },
    AnalogInput {
        role: AnalogRole::CurrentW,
        pin: None,
        source_ohm: 100.0,
        sample: SampleTime::Cycles6_5,
        conversion: Conversion::Injected,
    },
    AnalogInput {
        role: AnalogRole::BusVoltage,
        pin: Some(Pin::new('A', 0)),
        source_ohm: 16_300.0,
        sample: SampleTime::Cycles92_5,
        conversion: Conversion::Regular,
    },
    AnalogInput {
        role: AnalogRole::BoardTemperature,
        pin: Some(Pin::new('B', 14)),
        source_ohm: 16_300.0,
        sample: SampleTime::Cycles92_5,
        conversion: Conversion::Regular,
    },
    AnalogInput {
        role: AnalogRole::Deflection,
        pin: Some(Pin::new('B', 12)),
        source_ohm: 16_300.0,
        sample: SampleTime::Cycles92_5,
        conversion: Conversion::Regular,
    },
];

/// The G474 board's analog inputs: the ESC1's, with the temperature network on PC0.
const G474_ANALOG: [AnalogInput; 6] = [
    ESC1_ANALOG[0],
    ESC1_ANALOG[1],
    ESC1_ANALOG[2],
    ESC1_ANALOG[3],
    AnalogInput {
        role: AnalogRole::BoardTemperature,
        pin: Some(Pin::new('C', 0)),
        source_ohm: 16_300.0,
        sample: SampleTime::Cycles92_5,
        conversion: Conversion::Regular,
    },
    ESC1_ANALOG[5],
];

/// The G474 board's motor-thermistor input: PB11, ADC1 IN14 (free on this board: the chip
/// table's pin data), behind the same kind of divider as the board's NTC, so the same source
/// impedance (taken, unconfirmed) and the same 92.5-cycle sample time.
const G474_MOTOR_NTC: AnalogInput = AnalogInput {
    role: AnalogRole::MotorTemperature,
    pin: Some(Pin::new('B', 11)),
    source_ohm: 16_300.0,
    sample: SampleTime::Cycles92_5,
    conversion: Conversion::Regular,
};

/// Every board the repository builds an image for.
pub const BOARDS: [&BoardConfig; 2] = [&BoardConfig::B_G431B_ESC1, &BoardConfig::STM32G474];

#[cfg(test)]
mod tests;
