//! # vlca-board-stm32g4
//!
//! The board glue shared by the vlca STM32G4 images (`b-g431b-esc1`, `stm32g474`): the thin
//! imperative shell around the unchanged `vlca-firmware` core (STYLE.md §1). The board crate
//! picks the chip (an `embassy-stm32` feature) and the pins, builds the drivers and hands them
//! to [`run`]; everything else is here, once.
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
//!   automatic recovery is off ([`start_can`]); the same interrupt restarts the controller
//!   [`BUS_OFF_RESTART_DELAY_MS`] after the event by clearing CCCR.INIT, and the FDCAN rejoins
//!   the bus after 129 × 11 recessive bits. The node stays in `Fault` until a `ClearFaults`
//!   arrives: it cannot wait for one before the restart, since a bus-off node hears nothing.
//! - **Encoders.** The motor quadrature encoder on TIM4 and the elastomer quadrature sensor on
//!   TIM2, both in encoder mode; the 16-bit counts are extended to `i32` by their deltas.
//! - **Analog.** Phase currents through the internal OPAMPs in PGA mode, bus voltage, housing
//!   temperature and the absolute elastomer sensor, with the board's gains in [`AnalogScaling`].
//! - **Image check.** At boot the image verifies its own header (chip, protocol hash, length,
//!   CRC) and the chip's `DBGMCU_IDCODE`; a bad image never enables the bridge.
//! - **Logging.** defmt over RTT (`probe-rs run` shows it).
//! - **Timers.** TIM1 PWM, TIM2 and TIM4 encoders; embassy's time driver is pinned to TIM15
//!   (feature `time-driver-tim15`) so that it can never take one of them.
#![no_std]

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};
use critical_section::Mutex;
use defmt_rtt as _;
use embassy_futures::select::{select, Either};
use embassy_stm32::adc::InjectedAdc;
use embassy_stm32::can::{Can, CanConfigurator, Frame};
use embassy_stm32::interrupt;
use embassy_stm32::pac;
use embassy_stm32::peripherals::{ADC1, ADC2, TIM1, TIM2, TIM4};
use embassy_stm32::timer::complementary_pwm::ComplementaryPwm;
use embassy_stm32::timer::qei::Qei;
use embassy_stm32::timer::Channel;
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::channel::Channel as Queue;
use panic_probe as _;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_image::{ChipId, Header, ImageError, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{CanFrame, FaultCode};

pub use embassy_stm32;
pub use static_cell;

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
/// It must come *before* `can::IT0InterruptHandler` in `bind_interrupts!`: it reads the
/// "bus-off status changed" flag IR.BO, which embassy's handler clears. IR.BO is set on both
/// edges of PSR.BO (RM0440 §44.4), so PSR.BO tells an entry from the end of a recovery. With
/// automatic recovery off ([`start_can`]) the controller stays bus-off until the glue restarts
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

/// Starts the loops: configures the trigger chain and enables the current-loop interrupt.
pub fn start(mut parts: BoardParts, config: Config) {
    let current_hz = config.rates.current_loop_hz.max(1) as u64;
    let force_every = (current_hz / config.rates.force_loop_hz.max(1) as u64).max(1);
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
    let node = Node::new(config);
    // TODO(integrator): `let mut node`, then node.set_instance_id(vlca_firmware::instance_id_from_uid(&unique_id()));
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
pub fn start_can(mut can: CanConfigurator<'static>) -> Can<'static> {
    can.set_bitrate(1_000_000);
    can.set_config(can.config().set_automatic_bus_off_recovery(false));
    can.into_normal_mode()
}

/// Moves frames between the bus and the node's queues, forever.
pub async fn can_loop(mut can: Can<'static>) -> ! {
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
