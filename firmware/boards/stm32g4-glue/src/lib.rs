//! # vlca-board-stm32g4
//!
//! The board glue shared by the vlca STM32G4 images (`b-g431b-esc1`, `stm32g474`): the thin
//! imperative shell around the unchanged `vlca-firmware` core (docs/style.md §1). The board crate
//! picks the chip (an `embassy-stm32` feature), the pins and the analog gains, and hands them
//! to the driver builders here ([`bridge`], [`encoder`], [`analog`], [`can`], [`led`]) and then
//! to [`run`]; everything else, from the drivers' settings to the boot sequence, is here, once,
//! so that the two images cannot drift apart.
//!
//! - **Current loop.** TIM1 runs centre-aligned complementary PWM at the configured current-loop
//!   rate. Channel 4 (PWM mode 2, compare at the top of the count) drives TRGO2, which starts
//!   the injected sequences of ADC1 (I_U) and ADC2 (I_V, I_W) when all low-side switches
//!   conduct, i.e. when the low-side shunts carry the phase currents. ADC2's
//!   end-of-injected-sequence interrupt (`ADC1_2`, the highest priority, 0.9 µs after the
//!   trigger) reads the slow input the previous interrupt converted and starts the next
//!   ([`SlowAdc`], regular conversions), converts the samples to SI units and calls
//!   `Node::current_step`; the duties go straight into TIM1's compare registers, and a disabled
//!   bridge clears MOE (all six switches off).
//! - **Force loop.** Every `current_loop_hz / force_loop_hz`-th current interrupt calls
//!   `Node::force_step` right after the current step, in the same interrupt, exactly as `vlca-sim`'s scheduler orders
//!   the two steps. Frames received since the last force step are handed to
//!   `Node::handle_frame` there too, and `Node::poll_tx` is drained into the transmit queue:
//!   the node is owned by the interrupt alone, so it needs no lock on the hot path.
//! - **FDCAN.** An embassy task moves frames between the FDCAN peripheral (classic CAN at
//!   1 Mbit/s) and two bounded channels.
//! - **Bus-off.** [`BusOffMonitor`], bound to `FDCAN1_IT0` ahead of embassy's handler, counts
//!   every entry into bus-off (IR.BO with PSR.BO set, RM0440 §44.4) in an atomic and logs the
//!   error counters. At its next force step the current-loop interrupt, which owns the node,
//!   sees the count move and calls `Node::report_fault(now, FaultCode::BusOff)` once per event:
//!   the core latches the fault and damps, then opens the bridge (`safety::reaction`). Embassy's
//!   automatic recovery is off; the same interrupt restarts the controller
//!   [`BUS_OFF_RESTART_DELAY_MS`] after the event by clearing CCCR.INIT, and the FDCAN rejoins
//!   the bus after 129 × 11 recessive bits. The node stays in `Fault` until a `ClearFaults`
//!   arrives: it cannot wait for one before the restart, since a bus-off node hears nothing.
//! - **Encoders.** The motor quadrature encoder on TIM4 and the elastomer quadrature sensor on
//!   TIM2, both in encoder mode; the 16-bit counts are extended to `i32` by their deltas.
//! - **Analog.** Phase currents through the internal OPAMPs in the biased PGA mode, each
//!   phase's zero measured at boot with the bridge off (injected conversions), bus voltage, the
//!   board's NTC (fed to the core's housing-temperature input) and the absolute elastomer sensor
//!   (regular conversions, [`SlowAdc`]), with the board's gains in [`AnalogScaling`].
//! - **Image check.** At boot the image verifies its own header (chip, protocol hash, length,
//!   CRC) and the chip's `DBGMCU_IDCODE`; a bad image never enables the bridge and never joins
//!   the bus.
//! - **Unique id.** [`unique_id`] reads the chip's 96-bit id; the boot log prints it.
//! - **Logging.** defmt over RTT (`probe-rs run` shows it).
//! - **Timers.** TIM1 PWM, TIM2 and TIM4 encoders; embassy's time driver is pinned to TIM15
//!   (feature `time-driver-tim15`) so that it can never take one of them.
//! - **Board data.** Every hardware figure (dead time, op-amp mode, divider and voltage limits,
//!   clock, CAN bit timing, ADC sample times, pins) comes from the board's
//!   [`vlca_board_config::BoardConfig`], which host tests validate; the image validates it again
//!   at boot and refuses to drive the bridge when it fails.
//! - **Safe state** ([`safe_state`]): dead time, OSSI = 1 with low idle levels, TIM1 frozen
//!   (outputs off) while the probe halts the core, lockup/parity/ECC into TIM1's break, MOE
//!   cleared first on panic and HardFault, and an IWDG petted by the current-loop interrupt.
//! - **Over-current cut** ([`over_current`]): DAC3 and one comparator per phase on the op-amp
//!   inputs into TIM1's break, so a current above the board data's limit opens the bridge in
//!   hardware; the interrupt reports the break to the core as `OverCurrent`.
//! - **Index and Halls.** The motor encoder's index is captured on TIM4 CH3
//!   ([`index_capture`]) and reported as `ForceSample::motor_index_counts`; Hall inputs
//!   ([`hall_inputs`]) fill `CurrentSample::hall` when the board data has them.
//! - **Register read-back** ([`readback`]): after init the boot log prints the registers that
//!   carry the board data, each compared with what the data asks for; `docs/flashing.md`'s
//!   bring-up checklist starts from it.
#![no_std]

pub mod over_current;
pub mod readback;
pub mod safe_state;
#[cfg(feature = "update")]
pub mod update_flash;

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};
use critical_section::Mutex;
use defmt_rtt as _;
use embassy_executor::{SpawnError, SpawnToken, Spawner};
use embassy_stm32::adc::{Adc, AdcChannel, AnyAdcChannel, Exten, InjectedAdc, SampleTime};
use embassy_stm32::can::filter::{Action, FilterType, StandardFilter, StandardFilterSlot};
use embassy_stm32::can::{self as fdcan, CanConfigurator, CanRx, CanTx, Frame};
use embassy_stm32::gpio::{self, AnyPin, Input, Level, Output, OutputType, Pull, Speed};
use embassy_stm32::opamp::{BiasPin, NonInvertingPin, OpAmp, OpAmpGain, OpAmpSpeed};
use embassy_stm32::peripherals::{
    ADC1, ADC2, FDCAN1, IWDG, OPAMP1, OPAMP2, OPAMP3, TIM1, TIM2, TIM4,
};
use embassy_stm32::time::Hertz;
use embassy_stm32::timer::complementary_pwm::{ComplementaryPwm, ComplementaryPwmPin};
use embassy_stm32::timer::input_capture::CapturePin;
use embassy_stm32::timer::low_level::CountingMode;
use embassy_stm32::timer::qei::{self, Qei};
use embassy_stm32::timer::simple_pwm::PwmPin;
use embassy_stm32::timer::{
    Ch1, Ch2, Ch3, Channel, GeneralInstance4Channel, TimerComplementaryPin, TimerPin,
};
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_stm32::{bind_interrupts, interrupt, pac, triggers, Peri, Peripherals};
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::channel::Channel as Queue;
use static_cell::StaticCell;
use vlca_board_config::{AnalogRole, BoardConfig, ClockSource};
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_image::{ChipId, Header, ImageError, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{CanFrame, FaultCode};

pub use embassy_stm32;
pub use vlca_board_config;

/// The protocol hash this image speaks, as the header stores it (u64, zero-extended).
pub const PROTOCOL_HASH: u64 = vlca_protocol::PROTOCOL_HASH as u64;

/// The header every image links in at `HEADER_OFFSET` (see the board's `memory.x`).
pub const fn image_header(chip: ChipId) -> [u8; HEADER_LEN] {
    Header::unsealed(chip, PROTOCOL_HASH, [0, 1, 0]).to_bytes()
}

/// Base address of the 96-bit unique device id, the same on every STM32G4 (RM0440 §48.1,
/// "Unique device ID register (96 bits)").
pub const UID_BASE: usize = 0x1FFF_7590;

/// The chip's 96-bit unique device id: the 12 bytes at [`UID_BASE`] in address order (the
/// little-endian words UID[31:0], UID[63:32], UID[95:64]). Factory-programmed and read-only, so
/// a hash of it tells two boards apart on the bus even when they were flashed with the same
/// node id.
pub fn unique_id() -> [u8; 12] {
    let mut uid = [0u8; 12];
    for (i, b) in uid.iter_mut().enumerate() {
        // SAFETY: the 12 id bytes are read-only system memory, mapped on every STM32G4, and
        // may be read byte by byte (RM0440 §48.1).
        *b = unsafe { ((UID_BASE + i) as *const u8).read_volatile() };
    }
    uid
}

/// Why the image refused to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum BootError {
    /// The header or the image failed its check.
    Image(ImageError),
    /// `DBGMCU_IDCODE` names another device than the header's chip.
    WrongDevice {
        /// DEV_ID the header's chip has.
        expected: u16,
        /// DEV_ID read from the chip.
        found: u16,
    },
}

/// The node configuration of an STM32 board: [`BoardConfig::core_config`], the core's defaults
/// with the board's bus limits, modulation limit and loop rate (host-tested in
/// `vlca-board-config`).
pub fn board_config(board: &BoardConfig) -> Config {
    board.core_config()
}

/// Checks the running image: header, length and CRC over flash, protocol hash, chip.
///
/// An unsealed image (a plain `cargo run`, never sealed by `vlca flash`) is reported as
/// `Err(BootError::Image(ImageError::Unsealed))`; the board lets it run with a warning, as a
/// development build. Every other error stops the image before the bridge can be enabled.
pub fn check_image(chip: ChipId) -> Result<Header, BootError> {
    let found = pac::DBGMCU.idcode().read().dev_id();
    if let Some(expected) = chip.stm32_dev_id() {
        if found != expected {
            return Err(BootError::WrongDevice { expected, found });
        }
    }
    // Volatile reads: the header is an immutable static the compiler would otherwise fold.
    // The application's start: the flash origin, or the ACTIVE partition behind the
    // bootloader (`ChipId::memory_map`); the header offset is relative to it.
    let origin = chip.memory_map().flash_origin as usize;
    let mut hdr = [0u8; HEADER_LEN];
    for (i, b) in hdr.iter_mut().enumerate() {
        // SAFETY: inside the flash of every STM32G4; flash is always readable.
        *b = unsafe { ((origin + HEADER_OFFSET + i) as *const u8).read_volatile() };
    }
    let header = Header::parse(&hdr).map_err(BootError::Image)?;
    if !header.is_sealed() {
        return Err(BootError::Image(ImageError::Unsealed));
    }
    let len = (header.image_len as usize).min(chip.flash_bytes() as usize);
    // SAFETY: `len` is clamped to the chip's flash, which is mapped and never written while
    // the image runs.
    let image = unsafe { core::slice::from_raw_parts(origin as *const u8, len) };
    vlca_image::verify(image, Some(chip), PROTOCOL_HASH).map_err(BootError::Image)
}

/// Converts raw 12-bit ADC codes to SI units (the board's analog front end).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnalogScaling {
    /// ADC reference voltage, V.
    pub vref_v: f32,
    /// Phase current per volt at the ADC, A/V (negative for an inverting front end).
    pub phase_a_per_v: f32,
    /// ADC voltage at zero phase current, V (the core calibrates the residual offset at enable).
    pub phase_zero_v: f32,
    /// Bus voltage per volt at the ADC (the divider's inverse).
    pub bus_v_per_v: f32,
    /// Board temperature (the power stage's NTC on the PCB, not the motor's) at 0 V, °C
    /// (linear thermistor network).
    pub temp_c_at_0v: f32,
    /// Slope of the temperature sensor, °C/V.
    pub temp_c_per_v: f32,
    /// Absolute elastomer sensor: counts (1 µm each) per volt, and the voltage at zero deflection.
    pub deflection_counts_per_v: f32,
    /// Absolute elastomer sensor voltage at zero deflection, V.
    pub deflection_zero_v: f32,
}

impl AnalogScaling {
    /// The analog front end of the B-G431B-ESC1 (UM2516 schematic), which the generic G474
    /// board's reference power stage copies, so that one set of gains serves both images:
    /// 3 mΩ low-side shunts into the internal OPAMPs (PGA ×16 behind the board's bias network,
    /// −9.14 V/V overall, inverted), so 1 / (0.003 Ω × −9.14) = −36.47 A/V around a mid-rail
    /// bias; bus divider 18 kΩ / (18 + 169) kΩ (×10.4); the NTC network read as linear, −49 °C
    /// at 0 V to 125 °C at 3.3 V. The absolute elastomer sensor on the POT input is a
    /// ratiometric analog displacement sensor spanning the shared ±2000-count (±2 mm, 1 µm per
    /// count) range over 0..3.3 V.
    pub const B_G431B_ESC1: Self = Self {
        vref_v: 3.3,
        phase_a_per_v: -36.47,
        phase_zero_v: 1.65,
        bus_v_per_v: 10.4,
        temp_c_at_0v: -49.0,
        temp_c_per_v: 174.0 / 3.3,
        deflection_counts_per_v: 4000.0 / 3.3,
        deflection_zero_v: 1.65,
    };

    /// These gains with the figures the board's data defines (reference, current scale, zero
    /// level, divider), so that the scaling and the validated data cannot disagree.
    pub fn with_board(self, board: &BoardConfig) -> Self {
        Self {
            vref_v: board.adc.vref_v,
            phase_a_per_v: board.current.a_per_v(),
            phase_zero_v: board.current.nominal_zero_v,
            bus_v_per_v: board.bus.v_per_v(),
            ..self
        }
    }

    fn volts(&self, code: u16) -> f32 {
        code as f32 * (self.vref_v / 4095.0)
    }
}

/// The drivers a board crate builds from its pins and hands to [`run`].
pub struct BoardParts {
    /// TIM1 complementary PWM, centre-aligned, channels 1-3 on the bridge, 4 as ADC trigger.
    pub pwm: ComplementaryPwm<'static, TIM1>,
    /// Motor quadrature encoder (TIM4).
    pub motor_encoder: Qei<'static, TIM4>,
    /// Elastomer quadrature deflection sensor (TIM2).
    pub deflection_encoder: Qei<'static, TIM2>,
    /// ADC1 injected: phase U current.
    pub adc1: InjectedAdc<'static, ADC1, 1>,
    /// ADC2 injected: phase V current, phase W current.
    pub adc2: InjectedAdc<'static, ADC2, 2>,
    /// ADC1 regular: bus voltage, board temperature, absolute deflection ([`SlowAdc`]).
    pub slow: SlowAdc,
    /// Front-end gains.
    pub scaling: AnalogScaling,
    /// The motor encoder's index on TIM4 CH3 ([`index_capture`]), if the board data has one.
    pub motor_index: Option<CapturePin<'static, TIM4, Ch3>>,
    /// The motor's Hall sensors A, B, C ([`hall_inputs`]), if the board data has them.
    pub hall: Option<[Input<'static>; 3]>,
}

/// The motor encoder's index pulse as TIM4 channel 3's input (PB8 on both boards, TIM4_CH3 in
/// the chips' pin data), pulled up like the encoder's A and B. [`run`] sets the channel to
/// capture the counter on the rising edge; every force step reports a capture since the last one
/// as `ForceSample::motor_index_counts`, extended to the accumulated count.
pub fn index_capture(
    pin: Peri<'static, impl TimerPin<TIM4, Ch3>>,
) -> CapturePin<'static, TIM4, Ch3> {
    CapturePin::new(pin, Pull::Up)
}

/// The motor's Hall sensors A, B, C as inputs with pull-ups (open-collector sensors), read in
/// every current step into `CurrentSample::hall` (bit 0 = A).
pub fn hall_inputs(
    a: Peri<'static, impl gpio::Pin>,
    b: Peri<'static, impl gpio::Pin>,
    c: Peri<'static, impl gpio::Pin>,
) -> [Input<'static>; 3] {
    [
        Input::new(a, Pull::Up),
        Input::new(b, Pull::Up),
        Input::new(c, Pull::Up),
    ]
}

/// The slow inputs (bus voltage, board temperature, absolute deflection) as ADC1 regular
/// conversions, one per current-loop interrupt in [`vlca_board_config::SLOW_ROUND`]'s order:
/// each interrupt reads the conversion the previous one started (DR, which clears EOC) and
/// starts the next by software (SQR1 with one rank, ADSTART). The injected sequence keeps the
/// currents alone, so the interrupt starts within a microsecond of the trigger; a regular
/// conversion takes 2.5 µs after the interrupt's start, long before the next trigger, and an
/// injected trigger that came during one would pre-empt it (RM0440, ADC "injected channel
/// management", as recalled) without touching the current samples.
pub struct SlowAdc {
    /// ADC1 channel of the bus, temperature and deflection inputs, from the board's pins.
    channels: [u8; 3],
    /// Their latest codes (0 until converted; the 1024 calibration periods convert each many
    /// times before the node sees one).
    codes: [u16; 3],
    /// The slot of `SLOW_ROUND` being converted.
    slot: usize,
    /// Held so the pins stay analog inputs of ADC1.
    _pins: [AnyAdcChannel<'static, ADC1>; 3],
}

impl SlowAdc {
    /// Index of a slow role in `channels` and `codes`.
    fn index(role: AnalogRole) -> Option<usize> {
        match role {
            AnalogRole::BusVoltage => Some(0),
            AnalogRole::BoardTemperature => Some(1),
            AnalogRole::Deflection => Some(2),
            _ => None,
        }
    }

    /// Reads the finished conversion and starts the next; a few register accesses, no wait.
    fn service(&mut self) {
        use vlca_board_config::SLOW_ROUND;
        let adc = pac::ADC1;
        let role_at = |slot: usize| SLOW_ROUND.get(slot).copied().and_then(Self::index);
        if adc.isr().read().eoc() {
            let code = adc.dr().read().rdata();
            if let Some(c) = role_at(self.slot).and_then(|i| self.codes.get_mut(i)) {
                *c = code;
            }
            self.slot = (self.slot + 1) % SLOW_ROUND.len();
        }
        if !adc.cr().read().adstart() {
            if let Some(&ch) = role_at(self.slot).and_then(|i| self.channels.get(i)) {
                adc.sqr1().modify(|w| {
                    w.set_l(0);
                    w.set_sq(0, ch);
                });
                adc.cr().modify(|w| w.set_adstart(true));
            }
        }
    }
}

/// Extends a 16-bit hardware counter to an `i32` by accumulating signed deltas.
#[derive(Clone, Copy, Debug, Default)]
struct Unwrap16 {
    last: u16,
    total: i32,
}

impl Unwrap16 {
    fn update(&mut self, raw: u16) -> i32 {
        let delta = raw.wrapping_sub(self.last) as i16;
        self.last = raw;
        self.total = self.total.wrapping_add(delta as i32);
        self.total
    }

    /// A 16-bit capture of the same counter (the index's CCR3) on the accumulated scale: its
    /// signed distance from the last [`Unwrap16::update`]'s reading, which takes the high bits
    /// from the accumulated count and corrects a wrap between capture and read. Exact while
    /// the capture is within 2^15 counts of that reading: it is at most one force period old,
    /// 517 counts at the core's 1587 rad/s limit with 2048 counts per revolution.
    fn extend(&self, raw: u16) -> i32 {
        let delta = raw.wrapping_sub(self.last) as i16;
        self.total.wrapping_add(i32::from(delta))
    }
}

/// Current-loop periods averaged for each phase's zero-current level at boot, with the bridge
/// off (51 ms at 20 kHz): long enough to average the ADC noise well below one code.
pub const ZERO_CAL_TICKS: u32 = 1024;

/// The boot-time zero-current calibration: the mean code of each phase with the bridge off.
#[derive(Clone, Copy, Debug, Default)]
struct ZeroCal {
    sum: [u32; 3],
    n: u32,
    /// Measured zero, V, once done.
    zero_v: Option<[f32; 3]>,
    /// Whether every zero was within the board's tolerance of the nominal level.
    ok: bool,
}

/// What the current-loop interrupt owns.
struct Control {
    node: Node,
    parts: BoardParts,
    board: &'static BoardConfig,
    wdg: IndependentWatchdog<'static, IWDG>,
    zero: ZeroCal,
    /// Longest current-loop interrupt so far, CPU cycles (DWT CYCCNT).
    max_cycles: u32,
    /// The duties of the period whose samples the next interrupt reads (written now, loaded
    /// at the next update event, before the next trigger); zero while the bridge is off.
    last_duty: [f32; 3],
    /// [`BoardConfig::settled_duty_limit`], computed once.
    settled_duty_limit: f32,
    motor: Unwrap16,
    deflection: Unwrap16,
    tick: u64,
    current_hz: u64,
    force_every: u64,
    max_duty: f32,
    bridge_on: bool,
    /// TIM1's break was active at the last interrupt (the over-current cut), so that one trip
    /// is reported once, not at every interrupt while the comparator stays high.
    break_active: bool,
    /// The value of [`BUS_OFF_EVENTS`] already reported to the node.
    bus_off_seen: u32,
    /// When to restart the FDCAN after a bus-off, µs since boot (`None`: nothing pending).
    can_restart_at_us: Option<u64>,
    /// The update partitions and the pending reset (feature `update`).
    #[cfg(feature = "update")]
    update: UpdateGlue,
}

/// The update storage over bank 2 of a dual-bank chip ([`update_flash`]).
#[cfg(feature = "update")]
type UpdateStorage = vlca_firmware::update::embassy::EmbassyBootStorage<
    update_flash::Bank2Partition,
    vlca_firmware::update::embassy::StateGuard<update_flash::Bank2Partition>,
>;

/// What the current-loop interrupt keeps for the update over the bus.
#[cfg(feature = "update")]
struct UpdateGlue {
    /// `None` when the chip cannot take updates (single-bank mode, or no partition map): every
    /// `UpdateBegin` is then refused with `not_supported`.
    storage: Option<UpdateStorage>,
    /// When to reset for the swap or the rollback, µs since boot.
    reset_at_us: Option<u64>,
}

/// Time between the node's reset request and the reset, µs: its report (one frame) leaves the
/// transmit queue and the bus well within it.
#[cfg(feature = "update")]
pub const UPDATE_RESET_DRAIN_US: u64 = 20_000;

/// Hold-off between a bus-off and the glue's restart of the controller, ms. A design choice,
/// not a protocol constant: a node whose transmitter keeps failing then costs the bus at most
/// one burst of error frames (32 failed transmissions take the transmit error counter from 0
/// past 255) per 100 ms, instead of one per 1.42 ms recovery, while a single glitch still
/// rejoins well within the core's 200 ms damped stop.
pub const BUS_OFF_RESTART_DELAY_MS: u64 = 100;

/// Entries into bus-off counted by [`BusOffMonitor`], read by the current-loop interrupt. An
/// atomic, so that neither side ever waits for the other.
static BUS_OFF_EVENTS: AtomicU32 = AtomicU32::new(0);

/// `FDCAN1_IT0` handler that notes every entry into bus-off for the current-loop interrupt.
///
/// It comes *before* `can::IT0InterruptHandler` in the glue's `bind_interrupts!` (used by
/// [`can`]): it reads the "bus-off status changed" flag IR.BO, which embassy's handler clears. IR.BO is set on both
/// edges of PSR.BO (RM0440 §44.4), so PSR.BO tells an entry from the end of a recovery. With
/// automatic recovery off (`start_can`) the controller stays bus-off until the glue restarts
/// it, so no entry can be missed between two interrupts.
pub struct BusOffMonitor;

impl interrupt::typelevel::Handler<interrupt::typelevel::FDCAN1_IT0> for BusOffMonitor {
    unsafe fn on_interrupt() {
        let regs = pac::FDCAN1;
        if !regs.ir().read().bo() {
            return;
        }
        // Reading PSR also resets its last-error codes; embassy reads PSR here too.
        let bus_off = regs.psr().read().bo();
        let ecr = regs.ecr().read();
        if bus_off {
            BUS_OFF_EVENTS.fetch_add(1, Ordering::Release);
            defmt::warn!(
                "vlca: CAN bus-off (tec {}, rec {}); restart in {} ms",
                ecr.tec(),
                ecr.rec(),
                BUS_OFF_RESTART_DELAY_MS
            );
        } else {
            defmt::info!("vlca: CAN bus-off recovery done, back on the bus");
        }
    }
}

/// Restarts FDCAN1 after a bus-off: the controller set CCCR.INIT itself when it went bus-off;
/// clearing it starts the recovery, which the hardware ends after 129 occurrences of 11
/// consecutive recessive bits (RM0440 §44.3.2, "Software initialization"; 1.42 ms at
/// 1 Mbit/s on an idle bus). One register write, never a wait.
fn restart_can() {
    let regs = pac::FDCAN1;
    if regs.cccr().read().init() {
        regs.cccr().modify(|w| w.set_init(false));
    }
}

/// The current-loop interrupt's state. It lives in a `StaticCell` and `CONTROL` holds only a
/// reference: `None` of a reference is all zeros, so both land in `.bss`, while an
/// `Option<Control>` has a non-zero `None` and would put its 3 KiB initial value in flash.
static CONTROL_CELL: StaticCell<Control> = StaticCell::new();
static CONTROL: Mutex<RefCell<Option<&'static mut Control>>> = Mutex::new(RefCell::new(None));
/// Frames from the bus to the node (drained at every force step).
static RX: Queue<CriticalSectionRawMutex, CanFrame, 16> = Queue::new();
/// Frames from the node to the bus.
static TX: Queue<CriticalSectionRawMutex, CanFrame, 32> = Queue::new();

impl Control {
    fn step(&mut self) {
        let start = cortex_m::peripheral::DWT::cycle_count();
        // Every interrupt pets the watchdog: when the ADC trigger or this interrupt stops, the
        // IWDG resets the chip within the board's timeout, and the reset opens the bridge.
        self.wdg.pet();
        let [i_u] = self.parts.adc1.read_injected_samples();
        let [i_v, i_w] = self.parts.adc2.read_injected_samples();
        self.parts.slow.service();
        let [bus, temp, defl] = self.parts.slow.codes;
        let Some(zero_v) = self.zero.zero_v else {
            self.calibrate_zero([i_u, i_v, i_w]);
            return;
        };
        let s = self.parts.scaling;
        let phase = |code: u16, zero: f32| (s.volts(code) - zero) * s.phase_a_per_v;
        let [z_u, z_v, z_w] = zero_v;
        let mut i_abc = [phase(i_u, z_u), phase(i_v, z_v), phase(i_w, z_w)];
        if self.board.bridge.reconstruct_shortest_window {
            // The phase with the shortest low-side window was sampled before its amplifier
            // settled: rebuild it from the other two.
            i_abc = vlca_board_config::reconstruct_unsettled(
                i_abc,
                self.last_duty,
                self.settled_duty_limit,
            );
        }
        let bus_v = s.volts(bus) * s.bus_v_per_v;
        let motor_counts = self.motor.update(self.parts.motor_encoder.count());
        let now = Instant::from_micros(self.tick.saturating_mul(1_000_000) / self.current_hz);
        // The over-current cut cleared MOE in hardware: the bridge is open, and the core hears
        // of it as its own trip, so that it latches `OverCurrent` and MOE is set again only
        // after a `ClearFaults` and a new enable (and only while no comparator is high).
        let tripped = over_current::take_break();
        if tripped {
            self.bridge_on = false;
            if !self.break_active {
                self.node.report_fault(now, FaultCode::OverCurrent);
                defmt::error!("vlca: hardware over-current cut, bridge open");
            }
        }
        self.break_active = tripped;
        let hall = self.parts.hall.as_ref().map_or(0, |h| {
            h.iter()
                .enumerate()
                .fold(0u8, |bits, (i, pin)| bits | (u8::from(pin.is_high()) << i))
        });

        let duties = self.node.current_step(
            now,
            &CurrentSample {
                i_a_a: i_abc[0],
                i_b_a: i_abc[1],
                i_c_a: i_abc[2],
                bus_v,
                motor_counts,
                // 0 unless the board data has Halls (`BoardConfig::motor_hall`).
                hall,
            },
        );
        // A failed zero calibration never lets the bridge switch (and keeps the node in its
        // fault); the active short needs no current measurement and is always applied.
        let short = duties.active_short;
        let enabled = (duties.enabled && self.zero.ok) || short;
        let ccr = |d: f32| (d.clamp(0.0, 1.0) * self.max_duty) as u32;
        let pwm = &mut self.parts.pwm;
        if short {
            // The active short (the over-voltage reaction at speed): every compare at 0, so in
            // PWM mode 1 each OCxREF stays low, CHx (high side) off and CHxN (low side) on for
            // the whole period. Entered from switching, the low side turns on through the
            // dead-time generator after its high side turned off, as at any edge; entered from
            // MOE = 0, both outputs leave the idle (off) state (RM0440, "Complementary outputs
            // and dead-time insertion").
            for ch in [Channel::Ch1, Channel::Ch2, Channel::Ch3] {
                pwm.set_duty(ch, 0);
            }
        } else {
            pwm.set_duty(Channel::Ch1, ccr(duties.a));
            pwm.set_duty(Channel::Ch2, ccr(duties.b));
            pwm.set_duty(Channel::Ch3, ccr(duties.c));
        }
        if enabled != self.bridge_on {
            pwm.set_master_output_enable(enabled);
            self.bridge_on = enabled;
        }
        // In the short every low-side window is the whole period: [0; 3] as for an open bridge.
        self.last_duty = if enabled && !short {
            [duties.a, duties.b, duties.c].map(|d| d.clamp(0.0, 1.0))
        } else {
            [0.0; 3]
        };
        if self.tick.is_multiple_of(self.force_every) {
            let sample = ForceSample {
                motor_counts,
                motor_index_counts: if self.parts.motor_index.is_some() {
                    take_index_capture().map(|c| self.motor.extend(c))
                } else {
                    None
                },
                deflection_abs_counts: ((s.volts(defl) - s.deflection_zero_v)
                    * s.deflection_counts_per_v) as i32,
                deflection_quad_counts: self
                    .deflection
                    .update(self.parts.deflection_encoder.count()),
                // No joint encoder on these boards yet: joint angle 0 (see docs/flashing.md).
                joint_abs_counts: 0,
                // No load cell on the actuator's own board.
                load_cell_n: 0.0,
                // The board's NTC stands in for the housing sensor the core expects: it
                // protects the power stage, not the winding (docs/flashing.md).
                housing_temp_c: s.temp_c_at_0v + s.volts(temp) * s.temp_c_per_v,
                bus_v,
                // No motor thermistor read on these boards yet (docs/flashing.md).
                motor_ntc_c: f32::NAN,
            };
            self.bus_off(now);
            if !self.zero.ok {
                self.node
                    .report_fault(now, FaultCode::CurrentOffsetCalibration);
            }
            self.node.force_step(now, &sample);
            // Bounded by the queue depth.
            while let Ok(frame) = RX.try_receive() {
                self.node.handle_frame(now, &frame);
            }
            #[cfg(feature = "update")]
            self.update_jobs(now);
            while let Some(frame) = self.node.poll_tx() {
                if TX.try_send(frame).is_err() {
                    break; // the bus is behind; telemetry is dropped, never blocks the loop
                }
            }
        }

        self.tick = self.tick.wrapping_add(1);
        let cycles = cortex_m::peripheral::DWT::cycle_count().wrapping_sub(start);
        if cycles > self.max_cycles {
            self.max_cycles = cycles;
        }
        // Once every 10 s: the longest interrupt, against the period's cycle budget.
        if self.tick.is_multiple_of(self.current_hz * 10) {
            defmt::info!(
                "vlca: current-loop interrupt max {} cycles of {} per period",
                self.max_cycles,
                self.board.clock.sysclk_hz() / self.board.bridge.pwm_hz
            );
        }
    }

    /// The update's flash jobs and its reset. A job (a page erase and program, about 44 ms)
    /// runs here, in the current-loop interrupt: the core runs none while the bridge may
    /// drive, the partitions are in the bank the code does not run from, and the driver pets
    /// the watchdog while it waits ([`update_flash`]). The node's clock counts interrupts, so
    /// it stands still for a job's length.
    #[cfg(feature = "update")]
    fn update_jobs(&mut self, now: Instant) {
        if let Some(storage) = self.update.storage.as_mut() {
            self.node.update_service(now, storage);
        }
        if self.node.take_reset_request() && self.update.reset_at_us.is_none() {
            self.update.reset_at_us = Some(now.micros.saturating_add(UPDATE_RESET_DRAIN_US));
        }
        if self.update.reset_at_us.is_some_and(|at| now.micros >= at) {
            defmt::info!("vlca: update: reset for the bootloader");
            safe_state::open_bridge();
            cortex_m::peripheral::SCB::sys_reset();
        }
    }

    /// One boot-calibration sample; after [`ZERO_CAL_TICKS`] the mean zero of each phase,
    /// checked against the board's nominal level and tolerance. The bridge is off throughout
    /// (MOE has not been set since reset) and the node is not stepped.
    fn calibrate_zero(&mut self, codes: [u16; 3]) {
        for (sum, code) in self.zero.sum.iter_mut().zip(codes) {
            *sum = sum.saturating_add(code as u32);
        }
        self.zero.n += 1;
        if self.zero.n < ZERO_CAL_TICKS {
            return;
        }
        let s = self.parts.scaling;
        let c = &self.board.current;
        let zero_v = self
            .zero
            .sum
            .map(|sum| sum as f32 / self.zero.n as f32 * (s.vref_v / 4095.0));
        self.zero.ok = zero_v
            .iter()
            .all(|z| (z - c.nominal_zero_v).abs() <= c.zero_tolerance_v);
        self.zero.zero_v = Some(zero_v);
        let codes = self.zero.sum.map(|sum| sum / self.zero.n);
        if self.zero.ok {
            defmt::info!(
                "vlca: zero-current codes U {} V {} W {} ({} V, {} V, {} V)",
                codes[0],
                codes[1],
                codes[2],
                zero_v[0],
                zero_v[1],
                zero_v[2]
            );
        } else {
            defmt::error!(
                "vlca: zero-current codes U {} V {} W {} outside {} ± {} V; the bridge stays off",
                codes[0],
                codes[1],
                codes[2],
                c.nominal_zero_v,
                c.zero_tolerance_v
            );
        }
    }

    /// Reports each new bus-off to the node once, and restarts the controller after the hold-off.
    fn bus_off(&mut self, now: Instant) {
        let events = BUS_OFF_EVENTS.load(Ordering::Acquire);
        if events != self.bus_off_seen {
            self.bus_off_seen = events;
            self.node.report_fault(now, FaultCode::BusOff);
            self.can_restart_at_us =
                Some(now.micros.saturating_add(BUS_OFF_RESTART_DELAY_MS * 1000));
        }
        if self.can_restart_at_us.is_some_and(|t| now.micros >= t) {
            self.can_restart_at_us = None;
            restart_can();
        }
    }
}

/// Input filters on both encoder timers' channels 1 and 2 (TIMx_CCMR1.IC1F/IC2F = f_DTS/4,
/// N = 8: an edge must hold for 8 samples at 42.5 MHz, 188 ns). The motor encoder's fastest
/// edges, 2048 counts per revolution at the core's 1587 rad/s limit, come every 1.9 µs, ten
/// times longer; glitches shorter than 188 ns on the cable no longer count.
fn set_encoder_filters() {
    use pac::timer::vals::FilterValue;
    let f = FilterValue::FDTS_DIV4_N8;
    pac::TIM4.ccmr_input(0).modify(|w| {
        w.set_icf(0, f);
        w.set_icf(1, f);
    });
    pac::TIM2.ccmr_input(0).modify(|w| {
        w.set_icf(0, f);
        w.set_icf(1, f);
    });
}

/// TIM4 channel 3 as an input capture of the motor encoder's count on the index pulse's rising
/// edge (CCMR2.CC3S = 0b01, IC3 on TI3; stm32-metapac calls that value `TI4`, its name from
/// channel 2's and 4's view), with the encoder inputs' filter. The encoder mode (SMCR.SMS) is
/// untouched: it uses channels 1 and 2 only.
fn set_index_capture() {
    use pac::timer::vals::{CcmrInputCcs, FilterValue};
    let tim = pac::TIM4;
    tim.ccer().modify(|w| w.set_cce(2, false));
    tim.ccmr_input(1).modify(|w| {
        w.set_ccs(0, CcmrInputCcs::TI4);
        w.set_icf(0, FilterValue::FDTS_DIV4_N8);
    });
    tim.ccer().modify(|w| {
        w.set_ccp(2, false);
        w.set_ccnp(2, false);
        w.set_cce(2, true);
    });
}

/// The counter captured at the index since the last call (CCR3, 16 bits), if any: CC3IF says
/// one came, and reading CCR3 clears it. Two indexes within one force period (a rotor rocking
/// across it) leave the later capture, which is as good (RM0440, "Input capture mode": a
/// second capture before the read sets CC3OF and overwrites CCR3).
fn take_index_capture() -> Option<u16> {
    let tim = pac::TIM4;
    if tim.sr().read().ccif(2) {
        Some(tim.ccr(2).read().ccr())
    } else {
        None
    }
}

/// Starts the DWT cycle counter, which the current-loop interrupt reads to measure itself.
fn enable_cycle_counter() {
    // SAFETY: DCB and DWT are used by nothing else in the image (defmt-rtt does not touch
    // them); setting TRCENA and CYCCNTENA only starts a free-running counter.
    let mut core = unsafe { cortex_m::Peripherals::steal() };
    core.DCB.enable_trace();
    core.DWT.enable_cycle_counter();
}

/// The current-loop interrupt: ADC2's end of injected sequence (the vector ADC1 and ADC2 share).
#[interrupt]
fn ADC1_2() {
    critical_section::with(|cs| {
        if let Some(control) = CONTROL.borrow_ref_mut(cs).as_mut() {
            control.step();
        }
    });
}

/// Starts the loops: configures the trigger chain, starts the IWDG and enables the current-loop
/// interrupt, which owns `node` from then on (after the zero-current calibration).
fn start(
    board: &'static BoardConfig,
    mut parts: BoardParts,
    node: Node,
    iwdg: Peri<'static, IWDG>,
    #[cfg(feature = "update")] update: Option<UpdateStorage>,
) {
    let rates = node.config().rates;
    let current_hz = rates.current_loop_hz.max(1) as u64;
    let force_every = (current_hz / rates.force_loop_hz.max(1) as u64).max(1);
    // Bridge off until the core enables it.
    parts.pwm.set_master_output_enable(false);
    let max = parts.pwm.get_max_duty();
    // Channel 4 compares one count below the top: with PWM mode 2 its OC4REF rises at the top
    // of the centre-aligned count, where the low-side switches conduct; TRGO2 = OC4REF.
    parts.pwm.set_duty(Channel::Ch4, max.saturating_sub(1));
    pac::TIM1.ccmr_output(1).modify(|w| {
        w.set_ocm(1, pac::timer::vals::Ocm::PWM_MODE2);
    });
    parts.pwm.set_mms2(pac::timer::vals::Mms2::COMPARE_OC4);
    for ch in [Channel::Ch1, Channel::Ch2, Channel::Ch3, Channel::Ch4] {
        parts.pwm.enable(ch);
    }
    set_encoder_filters();
    if parts.motor_index.is_some() {
        set_index_capture();
    }
    let mut wdg = IndependentWatchdog::new(iwdg, board.iwdg_timeout_us);
    enable_cycle_counter();
    let control = Control {
        node,
        parts,
        board,
        wdg: {
            wdg.unleash();
            wdg
        },
        zero: ZeroCal::default(),
        max_cycles: 0,
        last_duty: [0.0; 3],
        settled_duty_limit: board.settled_duty_limit(),
        motor: Unwrap16::default(),
        deflection: Unwrap16::default(),
        tick: 0,
        current_hz,
        force_every,
        max_duty: max as f32,
        bridge_on: false,
        break_active: false,
        bus_off_seen: 0,
        can_restart_at_us: None,
        #[cfg(feature = "update")]
        update: UpdateGlue {
            storage: update,
            reset_at_us: None,
        },
    };
    // `start` runs once (`run` calls it once, before the executor starts), so the cell is
    // empty; a second call would find it full and leave the running loop as it is.
    if let Some(control) = CONTROL_CELL.try_init(control) {
        critical_section::with(|cs| CONTROL.borrow_ref_mut(cs).replace(control));
    }
    use embassy_stm32::interrupt::{InterruptExt, Priority};
    // Ordered: the current loop pre-empts everything; FDCAN's interrupts only move frames and
    // count bus-offs; the time driver (TIM15, sharing its vector with TIM1's break) wakes tasks.
    embassy_stm32::interrupt::FDCAN1_IT0.set_priority(Priority::P2);
    embassy_stm32::interrupt::FDCAN1_IT1.set_priority(Priority::P2);
    embassy_stm32::interrupt::TIM1_BRK_TIM15.set_priority(Priority::P3);
    let irq = embassy_stm32::interrupt::ADC1_2;
    irq.set_priority(Priority::P0);
    // SAFETY: the handler above only touches `CONTROL`, initialised just before.
    unsafe { irq.enable() };
    defmt::info!("vlca: unique id {=[u8]:x}", unique_id());
    defmt::info!(
        "vlca: current loop {} Hz, force loop every {} ticks",
        current_hz,
        force_every
    );
}

fn to_embassy(frame: &CanFrame) -> Option<Frame> {
    Frame::new_standard(frame.id().raw(), frame.data()).ok()
}

fn from_embassy(frame: &Frame) -> Option<CanFrame> {
    match frame.id() {
        embedded_can_id::Id::Standard(id) => {
            CanFrame::classic(vlca_protocol::CanId::new(id.as_raw())?, frame.data()).ok()
        }
        embedded_can_id::Id::Extended(_) => None,
    }
}

use embassy_stm32::can::enums::BusError;
use embedded_can as embedded_can_id;

/// FDCAN1 in normal mode: classic CAN with the board's nominal bit timing
/// ([`vlca_board_config::CanBitTiming`]: 1 Mbit/s, sample point 82 %, SJW 3 quanta), one
/// acceptance filter per message kind the node consumes ([`vlca_board_config::can_filters`],
/// host-tested against every standard id; the node id is a runtime parameter, so the filters
/// select kinds, and the core still checks the address),
/// everything else (other kinds, extended ids, remote frames) rejected in hardware, and
/// embassy's automatic bus-off recovery off, because the glue restarts the controller itself
/// after a hold-off (see [`BusOffMonitor`] and the module doc).
fn start_can(mut can: CanConfigurator<'static>, board: &BoardConfig) -> fdcan::Can<'static> {
    use core::num::{NonZeroU16, NonZeroU8};
    use embassy_stm32::can::config::{GlobalFilter, NominalBitTiming};
    let t = board.can.timing;
    let mut config = can.config();
    // `BoardConfig::validate` has checked every field (≥ 1, tseg1 ≤ 256 of which the HAL
    // takes ≤ 255). A field that does not fit keeps the HAL's default timing, never a panic;
    // the register read-back then reports the mismatch.
    if let (Some(prescaler), Some(seg1), Some(seg2), Some(sjw)) = (
        NonZeroU16::new(t.prescaler),
        u8::try_from(t.tseg1).ok().and_then(NonZeroU8::new),
        NonZeroU8::new(t.tseg2),
        NonZeroU8::new(t.sjw),
    ) {
        config = config.set_nominal_bit_timing(NominalBitTiming {
            prescaler,
            seg1,
            seg2,
            sync_jump_width: sjw,
        });
    }
    config = config
        .set_automatic_bus_off_recovery(false)
        .set_global_filter(GlobalFilter::reject_all());
    can.set_config(config);
    for (slot, filter) in (0u8..).zip(vlca_board_config::can_filters()) {
        if let Some((filter, mask)) = filter {
            can.properties().set_standard_filter(
                StandardFilterSlot::from(slot),
                StandardFilter {
                    filter: FilterType::BitMask { filter, mask },
                    action: Action::StoreInFifo0,
                },
            );
        }
    }
    can.into_normal_mode()
}

/// Moves frames from the bus to the node's RX queue, forever. Alone in its task, so that a
/// transmission waiting for a free TX buffer never stops the reading.
async fn can_rx_loop(mut rx: CanRx<'static>) -> ! {
    loop {
        match rx.read().await {
            Ok(envelope) => {
                if let Some(frame) = from_embassy(&envelope.frame) {
                    if RX.try_send(frame).is_err() {
                        defmt::warn!("vlca: rx queue full, frame dropped");
                    }
                }
            }
            Err(e) => {
                let e: BusError = e;
                defmt::warn!("vlca: CAN bus error {}", e);
            }
        }
    }
}

/// Moves frames from the node's TX queue to the bus, forever.
async fn can_tx_loop(mut tx: CanTx<'static>) -> ! {
    loop {
        let frame = TX.receive().await;
        if let Some(f) = to_embassy(&frame) {
            tx.write(&f).await;
        }
    }
}

/// Logs the outcome of [`check_image`] and says whether the image may drive the bridge.
pub fn boot_check(chip: ChipId) -> bool {
    match check_image(chip) {
        Ok(h) => {
            defmt::info!(
                "vlca: image ok, {} bytes, crc {=u32:#010x}",
                h.image_len,
                h.crc32
            );
            true
        }
        Err(BootError::Image(ImageError::Unsealed)) => {
            defmt::warn!("vlca: unsealed development image; seal it with `vlca flash`");
            true
        }
        Err(e) => {
            defmt::error!("vlca: image check failed: {}; the bridge stays off", e);
            false
        }
    }
}

/// The board's 170 MHz clock tree ([`vlca_board_config::Clock`]): the crystal (HSE,
/// oscillator mode) / PLLM × PLLN = 340 MHz VCO, R / 2 = 170 MHz SYSCLK (boost mode), Q / 2 =
/// 170 MHz for FDCAN, the ADCs on SYSCLK. A missing crystal stops the boot here (embassy waits
/// for HSERDY) before any output is driven.
pub fn clock_config(board: &BoardConfig) -> embassy_stm32::Config {
    use embassy_stm32::rcc::*;
    let c = &board.clock;
    let mut config = embassy_stm32::Config::default();
    let source = match c.source {
        ClockSource::Hse { hz, .. } => {
            config.rcc.hse = Some(Hse {
                freq: Hertz(hz),
                mode: HseMode::Oscillator,
            });
            PllSource::HSE
        }
        ClockSource::Hsi16 => {
            config.rcc.hsi = true;
            PllSource::HSI
        }
    };
    // The register encodings: PLLM = M − 1, PLLN = N, PLLR/PLLQ = D / 2 − 1 (RM0440 RCC_PLLCFGR),
    // within the ranges `BoardConfig::validate` checks.
    let div = |d: u32| (d / 2).saturating_sub(1) as u8;
    config.rcc.pll = Some(Pll {
        source,
        prediv: PllPreDiv::from_bits(c.prediv.saturating_sub(1) as u8),
        mul: PllMul::from_bits(c.mul as u8),
        divp: None,
        divq: Some(PllQDiv::from_bits(div(c.divq))),
        divr: Some(PllRDiv::from_bits(div(c.divr))),
    });
    config.rcc.sys = Sysclk::PLL1_R;
    config.rcc.boost = true;
    config.rcc.mux.fdcansel = mux::Fdcansel::PLL1_Q;
    config.rcc.mux.adc12sel = mux::Adcsel::SYS;
    config
}

/// Takes the chip up on the board's clock tree, freezes TIM1 and the IWDG in debug halts, links
/// the system faults to TIM1's break, and logs which board boots.
pub fn init(board: &BoardConfig) -> Peripherals {
    let p = embassy_stm32::init(clock_config(board));
    safe_state::freeze_in_debug();
    safe_state::link_system_faults_to_break();
    defmt::info!("vlca: {} booting", board.name);
    p
}

/// The status LED: off while booting, blinking for a bad image, on once the loops run.
pub fn led(pin: Peri<'static, impl gpio::Pin>) -> Output<'static> {
    Output::new(pin, Level::Low, Speed::Low)
}

/// The six bridge pins on TIM1: high sides on CH1..3, low sides on CH1N..3N.
pub struct BridgePins<U, UN, V, VN, W, WN>
where
    U: TimerPin<TIM1, Ch1>,
    UN: TimerComplementaryPin<TIM1, Ch1>,
    V: TimerPin<TIM1, Ch2>,
    VN: TimerComplementaryPin<TIM1, Ch2>,
    W: TimerPin<TIM1, Ch3>,
    WN: TimerComplementaryPin<TIM1, Ch3>,
{
    /// Phase U high side (TIM1_CH1).
    pub u: Peri<'static, U>,
    /// Phase U low side (TIM1_CH1N).
    pub u_n: Peri<'static, UN>,
    /// Phase V high side (TIM1_CH2).
    pub v: Peri<'static, V>,
    /// Phase V low side (TIM1_CH2N).
    pub v_n: Peri<'static, VN>,
    /// Phase W high side (TIM1_CH3).
    pub w: Peri<'static, W>,
    /// Phase W low side (TIM1_CH3N).
    pub w_n: Peri<'static, WN>,
}

/// TIM1 as centre-aligned complementary PWM at the current-loop rate (the counter goes up and
/// down once per period), with the bridge off (MOE clear) until the core enables it.
pub fn bridge<U, UN, V, VN, W, WN>(
    tim: Peri<'static, TIM1>,
    pins: BridgePins<U, UN, V, VN, W, WN>,
    board: &BoardConfig,
) -> ComplementaryPwm<'static, TIM1>
where
    U: TimerPin<TIM1, Ch1>,
    UN: TimerComplementaryPin<TIM1, Ch1>,
    V: TimerPin<TIM1, Ch2>,
    VN: TimerComplementaryPin<TIM1, Ch2>,
    W: TimerPin<TIM1, Ch3>,
    WN: TimerComplementaryPin<TIM1, Ch3>,
{
    let pp = OutputType::PushPull;
    let mut pwm = ComplementaryPwm::new(
        tim,
        Some(PwmPin::new(pins.u, pp)),
        Some(ComplementaryPwmPin::new(pins.u_n, pp)),
        Some(PwmPin::new(pins.v, pp)),
        Some(ComplementaryPwmPin::new(pins.v_n, pp)),
        Some(PwmPin::new(pins.w, pp)),
        Some(ComplementaryPwmPin::new(pins.w_n, pp)),
        None,
        None,
        Hertz(board.bridge.pwm_hz),
        CountingMode::CenterAlignedUpInterrupts,
    );
    // The driver sets MOE when it starts the timer (no channel is enabled yet, so nothing was
    // driven); clear it, then program the dead time and the off state before any channel is
    // enabled. A dead time without encoding is refused by `BoardConfig::validate` in `run`.
    pwm.set_master_output_enable(false);
    let _ = safe_state::configure_bridge_off_state(board);
    pwm
}

/// A quadrature encoder on channels 1 and 2 of `tim`, with pull-ups on both inputs.
pub fn encoder<T: GeneralInstance4Channel>(
    tim: Peri<'static, T>,
    a: Peri<'static, impl TimerPin<T, Ch1>>,
    b: Peri<'static, impl TimerPin<T, Ch2>>,
) -> Qei<'static, T> {
    let config = qei::Config {
        ch1_pull: Pull::Up,
        ch2_pull: Pull::Up,
        ..Default::default()
    };
    Qei::new(tim, a, b, config)
}

/// The analog inputs: the phase shunts on the non-inverting inputs of OPAMP1..3 with the
/// board's bias networks on their VINM0 pins, and the bus voltage, board temperature and
/// absolute elastomer sensor on ADC1 channels.
pub struct AnalogPins<IU, IV, IW, BU, BV, BW, BUS, TEMP, DEFL>
where
    IU: NonInvertingPin<OPAMP1> + gpio::Pin,
    IV: NonInvertingPin<OPAMP2> + gpio::Pin,
    IW: NonInvertingPin<OPAMP3> + gpio::Pin,
    BU: BiasPin<OPAMP1> + gpio::Pin,
    BV: BiasPin<OPAMP2> + gpio::Pin,
    BW: BiasPin<OPAMP3> + gpio::Pin,
    BUS: AdcChannel<ADC1> + 'static,
    TEMP: AdcChannel<ADC1> + 'static,
    DEFL: AdcChannel<ADC1> + 'static,
{
    /// ADC1: phase U, bus voltage, temperature, deflection.
    pub adc1: Peri<'static, ADC1>,
    /// ADC2: phases V and W.
    pub adc2: Peri<'static, ADC2>,
    /// OPAMP1, phase U.
    pub opamp_u: Peri<'static, OPAMP1>,
    /// OPAMP2, phase V.
    pub opamp_v: Peri<'static, OPAMP2>,
    /// OPAMP3, phase W.
    pub opamp_w: Peri<'static, OPAMP3>,
    /// Phase U shunt (OPAMP1 VINP).
    pub i_u: Peri<'static, IU>,
    /// Phase V shunt (OPAMP2 VINP).
    pub i_v: Peri<'static, IV>,
    /// Phase W shunt (OPAMP3 VINP).
    pub i_w: Peri<'static, IW>,
    /// Phase U bias network (OPAMP1 VINM0).
    pub bias_u: Peri<'static, BU>,
    /// Phase V bias network (OPAMP2 VINM0).
    pub bias_v: Peri<'static, BV>,
    /// Phase W bias network (OPAMP3 VINM0).
    pub bias_w: Peri<'static, BW>,
    /// Bus-voltage divider (an ADC1 channel).
    pub bus: BUS,
    /// The board's power-stage NTC (an ADC1 channel): the PCB next to the MOSFETs, not the
    /// motor. The core's "housing" input receives it until a motor NTC is wired.
    pub temp: TEMP,
    /// Absolute elastomer sensor (an ADC1 channel).
    pub deflection: DEFL,
}

static OPAMP_U: StaticCell<OpAmp<'static, OPAMP1>> = StaticCell::new();
static OPAMP_V: StaticCell<OpAmp<'static, OPAMP2>> = StaticCell::new();
static OPAMP_W: StaticCell<OpAmp<'static, OPAMP3>> = StaticCell::new();

/// The HAL's sample time for the board data's.
pub(crate) fn sample_time(st: vlca_board_config::SampleTime) -> SampleTime {
    use vlca_board_config::SampleTime as S;
    match st {
        S::Cycles2_5 => SampleTime::CYCLES2_5,
        S::Cycles6_5 => SampleTime::CYCLES6_5,
        S::Cycles12_5 => SampleTime::CYCLES12_5,
        S::Cycles24_5 => SampleTime::CYCLES24_5,
        S::Cycles47_5 => SampleTime::CYCLES47_5,
        S::Cycles92_5 => SampleTime::CYCLES92_5,
        S::Cycles247_5 => SampleTime::CYCLES247_5,
        S::Cycles640_5 => SampleTime::CYCLES640_5,
    }
}

/// The HAL's PGA gain for the board data's (`BoardConfig::validate` accepts only 2..=64 in
/// powers of two; anything else falls back to ×16, which the register read-back then reports
/// as a mismatch against the data).
fn pga_gain(gain: u8) -> OpAmpGain {
    match gain {
        2 => OpAmpGain::Mul2,
        4 => OpAmpGain::Mul4,
        8 => OpAmpGain::Mul8,
        32 => OpAmpGain::Mul32,
        64 => OpAmpGain::Mul64,
        _ => OpAmpGain::Mul16,
    }
}

/// ADCx_SMPR1/2.SMPy for channel `ch` (0..=9 in SMPR1, 10..=18 in SMPR2; others ignored).
pub(crate) fn set_sample_time(adc: pac::adc::Adc, ch: u8, st: SampleTime) {
    let ch = usize::from(ch);
    if ch <= 9 {
        adc.smpr().modify(|w| w.set_smp(ch, st));
    } else if ch <= 18 {
        adc.smpr2().modify(|w| w.set_smp(ch - 10, st));
    }
}

/// The board's sample time for `role` (6.5 cycles if the data has no such input, which
/// `BoardConfig::validate` would not pass for a slow input).
fn sample_time_of(board: &BoardConfig, role: AnalogRole) -> SampleTime {
    board
        .analog
        .iter()
        .find(|a| a.role == role)
        .map_or(SampleTime::CYCLES6_5, |a| sample_time(a.sample))
}

/// The OPAMPs in biased PGA mode (×16 with the gain network's ground node on VINM0, outputs
/// internal to the ADCs), the two injected sequences, both started by TIM1's TRGO2, ADC1
/// `[I_U]` and ADC2 `[I_V, I_W]` with the end-of-sequence interrupt that runs the loops (ADC2's
/// is the longer sequence, 0.9 µs), and the slow inputs as ADC1 regular conversions
/// ([`SlowAdc`]). The sample times are the board's: short for the op-amp outputs, long
/// (92.5 cycles, 2.2 µs) for the three slow inputs behind 16 kΩ, written to ADC1_SMPRx before
/// the injected sequence starts (the register is writable only with ADSTART = JADSTART = 0).
/// Call it once: the OPAMP drivers live in statics.
///
/// The HAL's channel conversion (`degrade_adc`) drops the op-amp's output handle, whose `Drop`
/// disables the op-amp; the op-amps are enabled again here, after the sequences are set up, and
/// [`readback`] checks OPAMPEN.
pub fn analog<IU, IV, IW, BU, BV, BW, BUS, TEMP, DEFL>(
    pins: AnalogPins<IU, IV, IW, BU, BV, BW, BUS, TEMP, DEFL>,
    board: &BoardConfig,
) -> (
    InjectedAdc<'static, ADC1, 1>,
    InjectedAdc<'static, ADC2, 2>,
    SlowAdc,
)
where
    IU: NonInvertingPin<OPAMP1> + gpio::Pin,
    IV: NonInvertingPin<OPAMP2> + gpio::Pin,
    IW: NonInvertingPin<OPAMP3> + gpio::Pin,
    BU: BiasPin<OPAMP1> + gpio::Pin,
    BV: BiasPin<OPAMP2> + gpio::Pin,
    BW: BiasPin<OPAMP3> + gpio::Pin,
    BUS: AdcChannel<ADC1> + 'static,
    TEMP: AdcChannel<ADC1> + 'static,
    DEFL: AdcChannel<ADC1> + 'static,
{
    let op_u = OPAMP_U.init(OpAmp::new(pins.opamp_u, OpAmpSpeed::HighSpeed));
    let op_v = OPAMP_V.init(OpAmp::new(pins.opamp_v, OpAmpSpeed::HighSpeed));
    let op_w = OPAMP_W.init(OpAmp::new(pins.opamp_w, OpAmpSpeed::HighSpeed));
    let gain = pga_gain(board.current.pga_gain);
    let i_u = op_u.pga_biased_int(pins.i_u, pins.bias_u, gain);
    let i_v = op_v.pga_biased_int(pins.i_v, pins.bias_v, gain);
    let i_w = op_w.pga_biased_int(pins.i_w, pins.bias_w, gain);

    let st = |role| sample_time_of(board, role);
    let adc1 = Adc::new(pins.adc1, Default::default());
    let adc2 = Adc::new(pins.adc2, Default::default());
    // The comparators' inputs at zero current, before any trigger runs.
    over_current::measure_vinp_zeros(board);
    let slow_pins = [
        pins.bus.degrade_adc(),
        pins.temp.degrade_adc(),
        pins.deflection.degrade_adc(),
    ];
    let slow_roles = [
        AnalogRole::BusVoltage,
        AnalogRole::BoardTemperature,
        AnalogRole::Deflection,
    ];
    let channels = slow_pins.each_ref().map(|p| p.get_hw_channel());
    for (&ch, role) in channels.iter().zip(slow_roles) {
        set_sample_time(pac::ADC1, ch, st(role));
    }
    // Regular conversions are read by the current-loop interrupt, never interrupt it.
    pac::ADC1.ier().modify(|w| {
        w.set_eocie(false);
        w.set_eosie(false);
    });
    let adc1 = adc1.setup_injected_conversions(
        [(i_u.degrade_adc(), st(AnalogRole::CurrentU))],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        false,
    );
    let adc2 = adc2.setup_injected_conversions(
        [
            (i_v.degrade_adc(), st(AnalogRole::CurrentV)),
            (i_w.degrade_adc(), st(AnalogRole::CurrentW)),
        ],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        true,
    );
    let slow = SlowAdc {
        channels,
        codes: [0; 3],
        slot: 0,
        _pins: slow_pins,
    };
    for opamp in [pac::OPAMP1, pac::OPAMP2, pac::OPAMP3] {
        opamp.csr().modify(|w| w.set_opampen(true));
    }
    // The comparators watch the op-amps' input pins, set to analog above.
    if !over_current::configure(board) {
        defmt::error!("vlca: DAC3 not ready; the read-back will say whether the cut holds");
    }
    (adc1, adc2, slow)
}

bind_interrupts!(struct Irqs {
    // [`BusOffMonitor`] first: it reads IR.BO, which embassy's handler clears.
    FDCAN1_IT0 => BusOffMonitor, fdcan::IT0InterruptHandler<FDCAN1>;
    FDCAN1_IT1 => fdcan::IT1InterruptHandler<FDCAN1>;
});

/// FDCAN1 on the board's RX and TX pins, configured but not started ([`run`] starts it).
pub fn can(
    fdcan1: Peri<'static, FDCAN1>,
    rx: Peri<'static, impl fdcan::RxPin<FDCAN1>>,
    tx: Peri<'static, impl fdcan::TxPin<FDCAN1>>,
) -> CanConfigurator<'static> {
    CanConfigurator::new(fdcan1, rx, tx, Irqs)
}

/// The transceiver's control pins, driven from the board data at [`run`] and for as long as
/// the image runs.
pub struct CanPins {
    /// Termination switch (high: 120 Ω in), if the board has one
    /// ([`vlca_board_config::Can::termination`]).
    pub termination: Option<Peri<'static, AnyPin>>,
    /// Transceiver shutdown/standby (low: active), if wired.
    pub transceiver_shutdown: Option<Peri<'static, AnyPin>>,
}

/// Everything one board hands to [`run`].
pub struct Board {
    /// The board's hardware data, validated again at boot.
    pub config: &'static BoardConfig,
    /// The chip the image is built for, checked against the header and `DBGMCU_IDCODE`.
    pub chip: ChipId,
    /// Status LED ([`led`]).
    pub led: Output<'static>,
    /// The control drivers.
    pub parts: BoardParts,
    /// FDCAN1, not started yet ([`can`]).
    pub can: CanConfigurator<'static>,
    /// The transceiver's control pins.
    pub can_pins: CanPins,
    /// The independent watchdog, started by [`run`] and petted by every current-loop interrupt.
    pub iwdg: Peri<'static, IWDG>,
}

/// Checks the image and the board data, then starts the loops and the CAN tasks; a bad image
/// or board data that fails [`BoardConfig::validate`] only blinks the LED, with the bridge off
/// and the controller off the bus.
///
/// Not `async`: the drivers and the configuration are moved into the loops here and never
/// live across an await point, so no task future has to hold them (the main task's future
/// would otherwise keep a copy of each in static RAM).
pub fn run(spawner: Spawner, board: Board, config: Config) {
    let Board {
        config: hw,
        chip,
        mut led,
        parts,
        can,
        can_pins,
        iwdg,
    } = board;
    let hw_ok = match hw.validate() {
        Ok(()) => true,
        Err(e) => {
            defmt::error!("vlca: board data refused: {}; the bridge stays off", e);
            false
        }
    };
    // The board crate wires what the data names: Halls the data has but the crate left out
    // would read 0 while the core expects them (and the other way round).
    let wired = hw.motor_hall.is_some() == parts.hall.is_some()
        && hw.motor_index.is_some() == parts.motor_index.is_some();
    if !wired {
        defmt::error!("vlca: Hall or index pins differ from the board data; the bridge stays off");
    }
    if !boot_check(chip) || !hw_ok || !wired {
        // Left as built, bridge off, never dropped (as long as the image runs): their teardown
        // would only add flash.
        core::mem::forget(parts);
        core::mem::forget(can);
        spawn(spawner, blink_task(led), "blink");
        return;
    }
    // Held for as long as the image runs: dropping an `Output` would float the pin again.
    if let Some(pin) = can_pins.termination {
        let level = if hw.can.terminate {
            Level::High
        } else {
            Level::Low
        };
        core::mem::forget(Output::new(pin, level, Speed::Low));
    }
    if let Some(pin) = can_pins.transceiver_shutdown {
        core::mem::forget(Output::new(pin, Level::Low, Speed::Low));
    }
    let can = start_can(can, hw);
    let mut node = Node::new(config);
    // The heartbeat's instance nonce: a second board with the same node id is told apart by
    // its different unique id, even when both act in the same microsecond.
    node.set_instance_id(vlca_firmware::instance_id_from_uid(&unique_id()));
    #[cfg(feature = "update")]
    let update = update_storage(chip, hw, &mut node);
    safe_state::set_ecc_chip(chip);
    start(
        hw,
        parts,
        node,
        iwdg,
        #[cfg(feature = "update")]
        update,
    );
    if !readback::report(hw) {
        // A register differs from the board data the host tests validated: the bridge must not
        // switch on it. As for a bad image, the node never joins the bus, so no Enable reaches it
        // and MOE stays clear; the LED blinks and the report says which register.
        safe_state::open_bridge();
        core::mem::forget(can);
        spawn(spawner, blink_task(led), "blink");
        return;
    }
    led.set_high();
    let (tx, rx, _props) = can.split();
    spawn(spawner, can_rx_task(rx), "CAN RX");
    spawn(spawner, can_tx_task(tx), "CAN TX");
}

fn spawn<S>(spawner: Spawner, token: Result<SpawnToken<S>, SpawnError>, name: &str) {
    match token {
        Ok(token) => spawner.spawn(token),
        Err(_) => defmt::error!("vlca: cannot spawn the {} task", name),
    }
}

/// The update storage and the node's update configuration, when the chip can take updates:
/// a partition map whose state and DFU lie beside ACTIVE's bank, an image linked for ACTIVE, and
/// the flash in dual-bank mode. Otherwise `None`, with the reason in the log.
#[cfg(feature = "update")]
fn update_storage(chip: ChipId, hw: &BoardConfig, node: &mut Node) -> Option<UpdateStorage> {
    use vlca_firmware::update::embassy::{EmbassyBootStorage, StateGuard};
    use vlca_firmware::update::UpdateConfig;
    let Some(p) = chip.partitions() else {
        defmt::error!("vlca: update: no partition map for this chip; updates refused");
        return None;
    };
    if !chip.boots_from_active() || !p.writes_beside_active() {
        defmt::error!("vlca: update: the image is not linked for ACTIVE beside its update partitions; updates refused");
        return None;
    }
    if !pac::FLASH.optr().read().dbank() {
        defmt::error!("vlca: update: the flash is in single-bank mode (option bit DBANK = 0); updates refused");
        return None;
    }
    let sysclk = hw.clock.sysclk_hz();
    let (Some(dfu), Some(state)) = (
        update_flash::Bank2Partition::new(p.dfu, sysclk),
        update_flash::Bank2Partition::new(p.state, sysclk),
    ) else {
        defmt::error!("vlca: update: state or DFU outside bank 2; updates refused");
        return None;
    };
    extern "C" {
        /// The bootloader's copy of the update public key (`memory.x`: `ORIGIN(BOOTLOADER) +
        /// 0x400`, firmware/boards/boot-common.rs).
        static __vlca_update_key: [u8; 32];
    }
    // SAFETY: the linker script places the symbol on 32 bytes of the bootloader's flash.
    let public_key = unsafe { core::ptr::read_volatile(core::ptr::addr_of!(__vlca_update_key)) };
    node.set_update_config(UpdateConfig {
        chip,
        public_key,
        max_image_len: p.active.len,
    });
    defmt::info!(
        "vlca: update: DFU {=u32:#x}+{=u32}, state {=u32:#x}+{=u32}",
        p.dfu.origin,
        p.dfu.len,
        p.state.origin,
        p.state.len
    );
    Some(EmbassyBootStorage::new(dfu, StateGuard::new(state)))
}

#[embassy_executor::task]
async fn can_rx_task(rx: CanRx<'static>) {
    can_rx_loop(rx).await
}

#[embassy_executor::task]
async fn can_tx_task(tx: CanTx<'static>) {
    can_tx_loop(tx).await
}

/// A bad image's only activity: the LED toggled every 100 ms.
#[embassy_executor::task]
async fn blink_task(mut led: Output<'static>) {
    loop {
        led.toggle();
        embassy_time::Timer::after_millis(100).await;
    }
}
