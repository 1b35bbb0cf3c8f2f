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
//!   the injected sequences of ADC1 and ADC2 when all low-side switches conduct, i.e. when the
//!   low-side shunts carry the phase currents. ADC1's end-of-injected-sequence interrupt
//!   (`ADC1_2`, the highest priority) converts the samples to SI units and calls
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
//! - **Analog.** Phase currents through the internal OPAMPs in PGA mode, bus voltage, housing
//!   temperature and the absolute elastomer sensor, with the board's gains in [`AnalogScaling`].
//! - **Image check.** At boot the image verifies its own header (chip, protocol hash, length,
//!   CRC) and the chip's `DBGMCU_IDCODE`; a bad image never enables the bridge and never joins
//!   the bus.
//! - **Unique id.** [`unique_id`] reads the chip's 96-bit id; the boot log prints it.
//! - **Logging.** defmt over RTT (`probe-rs run` shows it).
//! - **Timers.** TIM1 PWM, TIM2 and TIM4 encoders; embassy's time driver is pinned to TIM15
//!   (feature `time-driver-tim15`) so that it can never take one of them.
#![no_std]

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};
use critical_section::Mutex;
use defmt_rtt as _;
use embassy_executor::{SpawnError, SpawnToken, Spawner};
use embassy_futures::select::{select, Either};
use embassy_stm32::adc::{Adc, AdcChannel, Exten, InjectedAdc, SampleTime};
use embassy_stm32::can::{self as fdcan, Can, CanConfigurator, Frame};
use embassy_stm32::gpio::{self, Level, Output, OutputType, Pull, Speed};
use embassy_stm32::opamp::{NonInvertingPin, OpAmp, OpAmpGain, OpAmpSpeed};
use embassy_stm32::peripherals::{ADC1, ADC2, FDCAN1, OPAMP1, OPAMP2, OPAMP3, TIM1, TIM2, TIM4};
use embassy_stm32::time::Hertz;
use embassy_stm32::timer::complementary_pwm::{ComplementaryPwm, ComplementaryPwmPin};
use embassy_stm32::timer::low_level::CountingMode;
use embassy_stm32::timer::qei::{self, Qei};
use embassy_stm32::timer::simple_pwm::PwmPin;
use embassy_stm32::timer::{
    Ch1, Ch2, Ch3, Channel, GeneralInstance4Channel, TimerComplementaryPin, TimerPin,
};
use embassy_stm32::{bind_interrupts, interrupt, pac, triggers, Peri, Peripherals};
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::channel::Channel as Queue;
use panic_probe as _;
use static_cell::StaticCell;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_image::{ChipId, Header, ImageError, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{CanFrame, FaultCode};

pub use embassy_stm32;

/// The protocol hash this image speaks, as the header stores it (u64, zero-extended).
pub const PROTOCOL_HASH: u64 = vlca_protocol::PROTOCOL_HASH as u64;

/// Flash origin of every STM32G4 (RM0440 §2.2).
pub const FLASH_ORIGIN: usize = 0x0800_0000;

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
    Image(#[defmt(Debug2Format)] ImageError),
    /// `DBGMCU_IDCODE` names another device than the header's chip.
    WrongDevice {
        /// DEV_ID the header's chip has.
        expected: u16,
        /// DEV_ID read from the chip.
        found: u16,
    },
}

/// The node configuration of the STM32 boards: the core's defaults, with the load-cell
/// cross-check off because the actuator's own board has no load cell (the force sample reports
/// 0 N; the check belongs to test stands that wire one).
pub fn board_config() -> Config {
    let mut config = Config::default();
    config.load_cell.check_enabled = false;
    config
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
    let mut hdr = [0u8; HEADER_LEN];
    for (i, b) in hdr.iter_mut().enumerate() {
        // SAFETY: inside the flash of every STM32G4; flash is always readable.
        *b = unsafe { ((FLASH_ORIGIN + HEADER_OFFSET + i) as *const u8).read_volatile() };
    }
    let header = Header::parse(&hdr).map_err(BootError::Image)?;
    if !header.is_sealed() {
        return Err(BootError::Image(ImageError::Unsealed));
    }
    let len = (header.image_len as usize).min(chip.flash_bytes() as usize);
    // SAFETY: `len` is clamped to the chip's flash, which is mapped and never written while
    // the image runs.
    let image = unsafe { core::slice::from_raw_parts(FLASH_ORIGIN as *const u8, len) };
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
    /// Housing temperature at 0 V, °C, and its slope, °C/V (linear thermistor network).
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
    /// ADC1 injected: phase U current, bus voltage, housing temperature, absolute deflection.
    pub adc1: InjectedAdc<'static, ADC1, 4>,
    /// ADC2 injected: phase V current, phase W current.
    pub adc2: InjectedAdc<'static, ADC2, 2>,
    /// Front-end gains.
    pub scaling: AnalogScaling,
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
}

/// What the current-loop interrupt owns.
struct Control {
    node: Node,
    parts: BoardParts,
    motor: Unwrap16,
    deflection: Unwrap16,
    tick: u64,
    current_hz: u64,
    force_every: u64,
    max_duty: f32,
    bridge_on: bool,
    /// The value of [`BUS_OFF_EVENTS`] already reported to the node.
    bus_off_seen: u32,
    /// When to restart the FDCAN after a bus-off, µs since boot (`None`: nothing pending).
    can_restart_at_us: Option<u64>,
}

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

static CONTROL: Mutex<RefCell<Option<Control>>> = Mutex::new(RefCell::new(None));
/// Frames from the bus to the node (drained at every force step).
static RX: Queue<CriticalSectionRawMutex, CanFrame, 16> = Queue::new();
/// Frames from the node to the bus.
static TX: Queue<CriticalSectionRawMutex, CanFrame, 32> = Queue::new();

impl Control {
    fn step(&mut self) {
        let [i_u, bus, temp, defl] = self.parts.adc1.read_injected_samples();
        let [i_v, i_w] = self.parts.adc2.read_injected_samples();
        let s = self.parts.scaling;
        let phase = |code: u16| (s.volts(code) - s.phase_zero_v) * s.phase_a_per_v;
        let bus_v = s.volts(bus) * s.bus_v_per_v;
        let motor_counts = self.motor.update(self.parts.motor_encoder.count());
        let now = Instant::from_micros(self.tick.saturating_mul(1_000_000) / self.current_hz);

        let duties = self.node.current_step(
            now,
            &CurrentSample {
                i_a_a: phase(i_u),
                i_b_a: phase(i_v),
                i_c_a: phase(i_w),
                bus_v,
                motor_counts,
            },
        );
        let ccr = |d: f32| (d.clamp(0.0, 1.0) * self.max_duty) as u32;
        let pwm = &mut self.parts.pwm;
        pwm.set_duty(Channel::Ch1, ccr(duties.a));
        pwm.set_duty(Channel::Ch2, ccr(duties.b));
        pwm.set_duty(Channel::Ch3, ccr(duties.c));
        if duties.enabled != self.bridge_on {
            pwm.set_master_output_enable(duties.enabled);
            self.bridge_on = duties.enabled;
        }
        if self.tick.is_multiple_of(self.force_every) {
            let sample = ForceSample {
                motor_counts,
                // The index pulse (ENCO_Z) is not wired to a capture channel in this glue.
                motor_index: false,
                deflection_abs_counts: ((s.volts(defl) - s.deflection_zero_v)
                    * s.deflection_counts_per_v) as i32,
                deflection_quad_counts: self
                    .deflection
                    .update(self.parts.deflection_encoder.count()),
                // No joint encoder on these boards yet: joint angle 0 (see docs/flashing.md).
                joint_abs_counts: 0,
                // No load cell on the actuator's own board.
                load_cell_n: 0.0,
                housing_temp_c: s.temp_c_at_0v + s.volts(temp) * s.temp_c_per_v,
                bus_v,
            };
            self.bus_off(now);
            self.node.force_step(now, &sample);
            // Bounded by the queue depth.
            while let Ok(frame) = RX.try_receive() {
                self.node.handle_frame(now, &frame);
            }
            while let Some(frame) = self.node.poll_tx() {
                if TX.try_send(frame).is_err() {
                    break; // the bus is behind; telemetry is dropped, never blocks the loop
                }
            }
        }

        self.tick = self.tick.wrapping_add(1);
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

/// The current-loop interrupt: ADC1/ADC2 end of injected sequence.
#[interrupt]
fn ADC1_2() {
    critical_section::with(|cs| {
        if let Some(control) = CONTROL.borrow_ref_mut(cs).as_mut() {
            control.step();
        }
    });
}

/// Starts the loops: configures the trigger chain and enables the current-loop interrupt,
/// which owns `node` from then on.
fn start(mut parts: BoardParts, node: Node) {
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
    let control = Control {
        node,
        parts,
        motor: Unwrap16::default(),
        deflection: Unwrap16::default(),
        tick: 0,
        current_hz,
        force_every,
        max_duty: max as f32,
        bridge_on: false,
        bus_off_seen: 0,
        can_restart_at_us: None,
    };
    critical_section::with(|cs| CONTROL.borrow_ref_mut(cs).replace(control));
    use embassy_stm32::interrupt::{InterruptExt, Priority};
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

/// Starts FDCAN in normal mode: classic CAN at 1 Mbit/s, with embassy's automatic bus-off
/// recovery off, because the glue restarts the controller itself after a hold-off (see
/// [`BusOffMonitor`] and the module doc).
fn start_can(mut can: CanConfigurator<'static>) -> Can<'static> {
    can.set_bitrate(1_000_000);
    can.set_config(can.config().set_automatic_bus_off_recovery(false));
    can.into_normal_mode()
}

/// Moves frames between the bus and the node's queues, forever.
async fn can_loop(mut can: Can<'static>) -> ! {
    loop {
        match select(can.read(), TX.receive()).await {
            Either::First(Ok(envelope)) => {
                if let Some(frame) = from_embassy(&envelope.frame) {
                    if RX.try_send(frame).is_err() {
                        defmt::warn!("vlca: rx queue full, frame dropped");
                    }
                }
            }
            Either::First(Err(e)) => {
                let e: BusError = e;
                defmt::warn!(
                    "vlca: CAN bus error {} (tec {})",
                    e,
                    can.properties().tx_error_count()
                );
            }
            Either::Second(frame) => {
                if let Some(f) = to_embassy(&frame) {
                    can.write(&f).await;
                }
            }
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

/// The 170 MHz clock tree both boards use: HSI 16 MHz / 4 × 85 = 340 MHz VCO, R / 2 = 170 MHz
/// SYSCLK (boost mode), Q / 2 = 170 MHz for FDCAN, the ADCs on SYSCLK (RM0440 §7).
pub fn clock_config() -> embassy_stm32::Config {
    use embassy_stm32::rcc::*;
    let mut config = embassy_stm32::Config::default();
    config.rcc.hsi = true;
    config.rcc.pll = Some(Pll {
        source: PllSource::HSI,
        prediv: PllPreDiv::DIV4,
        mul: PllMul::MUL85,
        divp: None,
        divq: Some(PllQDiv::DIV2),
        divr: Some(PllRDiv::DIV2),
    });
    config.rcc.sys = Sysclk::PLL1_R;
    config.rcc.boost = true;
    config.rcc.mux.fdcansel = mux::Fdcansel::PLL1_Q;
    config.rcc.mux.adc12sel = mux::Adcsel::SYS;
    config
}

/// Takes the chip up on the shared clock tree and logs which board boots.
pub fn init(board_name: &str) -> Peripherals {
    let p = embassy_stm32::init(clock_config());
    defmt::info!("vlca: {} booting", board_name);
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
    config: &Config,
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
        Hertz(config.rates.current_loop_hz),
        CountingMode::CenterAlignedUpInterrupts,
    );
    // The driver sets MOE when it starts the timer; a bad image never gets to `start`.
    pwm.set_master_output_enable(false);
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

/// The analog inputs: the phase shunts on the non-inverting inputs of OPAMP1..3, the bus
/// voltage, housing temperature and absolute elastomer sensor on ADC1 channels.
pub struct AnalogPins<IU, IV, IW, BUS, TEMP, DEFL>
where
    IU: NonInvertingPin<OPAMP1> + gpio::Pin,
    IV: NonInvertingPin<OPAMP2> + gpio::Pin,
    IW: NonInvertingPin<OPAMP3> + gpio::Pin,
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
    /// Bus-voltage divider (an ADC1 channel).
    pub bus: BUS,
    /// Housing temperature network (an ADC1 channel).
    pub temp: TEMP,
    /// Absolute elastomer sensor (an ADC1 channel).
    pub deflection: DEFL,
}

static OPAMP_U: StaticCell<OpAmp<'static, OPAMP1>> = StaticCell::new();
static OPAMP_V: StaticCell<OpAmp<'static, OPAMP2>> = StaticCell::new();
static OPAMP_W: StaticCell<OpAmp<'static, OPAMP3>> = StaticCell::new();

/// The OPAMPs in PGA mode (×16, outputs internal to the ADCs) and the two injected sequences,
/// both started by TIM1's TRGO2: ADC1 `[I_U, V_bus, temperature, deflection]` with the
/// end-of-sequence interrupt that runs the loops, ADC2 `[I_V, I_W]`. Call it once: the
/// OPAMP drivers live in statics.
pub fn analog<IU, IV, IW, BUS, TEMP, DEFL>(
    pins: AnalogPins<IU, IV, IW, BUS, TEMP, DEFL>,
) -> (InjectedAdc<'static, ADC1, 4>, InjectedAdc<'static, ADC2, 2>)
where
    IU: NonInvertingPin<OPAMP1> + gpio::Pin,
    IV: NonInvertingPin<OPAMP2> + gpio::Pin,
    IW: NonInvertingPin<OPAMP3> + gpio::Pin,
    BUS: AdcChannel<ADC1> + 'static,
    TEMP: AdcChannel<ADC1> + 'static,
    DEFL: AdcChannel<ADC1> + 'static,
{
    let op_u = OPAMP_U.init(OpAmp::new(pins.opamp_u, OpAmpSpeed::HighSpeed));
    let op_v = OPAMP_V.init(OpAmp::new(pins.opamp_v, OpAmpSpeed::HighSpeed));
    let op_w = OPAMP_W.init(OpAmp::new(pins.opamp_w, OpAmpSpeed::HighSpeed));
    let i_u = op_u.pga_int(pins.i_u, OpAmpGain::Mul16);
    let i_v = op_v.pga_int(pins.i_v, OpAmpGain::Mul16);
    let i_w = op_w.pga_int(pins.i_w, OpAmpGain::Mul16);

    let st = SampleTime::CYCLES6_5;
    let adc1 = Adc::new(pins.adc1, Default::default()).setup_injected_conversions(
        [
            (i_u.degrade_adc(), st),
            (pins.bus.degrade_adc(), st),
            (pins.temp.degrade_adc(), st),
            (pins.deflection.degrade_adc(), st),
        ],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        true,
    );
    let adc2 = Adc::new(pins.adc2, Default::default()).setup_injected_conversions(
        [(i_v.degrade_adc(), st), (i_w.degrade_adc(), st)],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        false,
    );
    (adc1, adc2)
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

/// Everything one board hands to [`run`].
pub struct Board {
    /// The chip the image is built for, checked against the header and `DBGMCU_IDCODE`.
    pub chip: ChipId,
    /// Status LED ([`led`]).
    pub led: Output<'static>,
    /// The control drivers.
    pub parts: BoardParts,
    /// FDCAN1, not started yet ([`can`]).
    pub can: CanConfigurator<'static>,
}

/// Checks the image, then starts the loops and the CAN task; a bad image only blinks the LED,
/// with the bridge off and the controller off the bus.
///
/// Not `async`: the drivers and the configuration are moved into the loops here and never
/// live across an await point, so no task future has to hold them (the main task's future
/// would otherwise keep a copy of each in static RAM).
pub fn run(spawner: Spawner, board: Board, config: Config) {
    let Board {
        chip,
        mut led,
        parts,
        can,
    } = board;
    if !boot_check(chip) {
        // Left as built, bridge off, never dropped (as long as the image runs): their teardown
        // would only add flash.
        core::mem::forget(parts);
        core::mem::forget(can);
        spawn(spawner, blink_task(led), "blink");
        return;
    }
    let can = start_can(can);
    let mut node = Node::new(config);
    // The heartbeat's instance nonce: a second board with the same node id is told apart by
    // its different unique id, even when both act in the same microsecond.
    node.set_instance_id(vlca_firmware::instance_id_from_uid(&unique_id()));
    start(parts, node);
    led.set_high();
    spawn(spawner, can_task(can), "CAN");
}

fn spawn<S>(spawner: Spawner, token: Result<SpawnToken<S>, SpawnError>, name: &str) {
    match token {
        Ok(token) => spawner.spawn(token),
        Err(_) => defmt::error!("vlca: cannot spawn the {} task", name),
    }
}

#[embassy_executor::task]
async fn can_task(can: Can<'static>) {
    can_loop(can).await
}

/// A bad image's only activity: the LED toggled every 100 ms.
#[embassy_executor::task]
async fn blink_task(mut led: Output<'static>) {
    loop {
        led.toggle();
        embassy_time::Timer::after_millis(100).await;
    }
}
