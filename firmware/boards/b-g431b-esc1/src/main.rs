//! vlca firmware for the ST B-G431B-ESC1 (STM32G431CBU6): the pins of the board (UM2516; see
//! `docs/flashing.md` for the table) wired to the shared STM32G4 glue.
//!
//! `cargo run --release` flashes the board through its on-board ST-LINK/V2-1 with probe-rs and
//! shows the defmt log.
#![no_std]
#![no_main]

use embassy_executor::Spawner;
use embassy_stm32::adc::{Adc, AdcChannel, Exten, SampleTime};
use embassy_stm32::can::{self, CanConfigurator};
use embassy_stm32::gpio::{Level, Output, OutputType, Pull, Speed};
use embassy_stm32::opamp::{OpAmp, OpAmpGain, OpAmpSpeed};
use embassy_stm32::peripherals::{OPAMP1, OPAMP2, OPAMP3};
use embassy_stm32::time::Hertz;
use embassy_stm32::timer::complementary_pwm::{ComplementaryPwm, ComplementaryPwmPin};
use embassy_stm32::timer::low_level::CountingMode;
use embassy_stm32::timer::qei::{self, Qei};
use embassy_stm32::timer::simple_pwm::PwmPin;
use embassy_stm32::{bind_interrupts, peripherals, triggers};
use static_cell::StaticCell;
use vlca_board_stm32g4::{self as glue, embassy_stm32, static_cell, AnalogScaling, BoardParts};
use vlca_image::{ChipId, HEADER_LEN};

const CHIP: ChipId = ChipId::Stm32g431cb;

/// Placed by `memory.x` at `vlca_image::HEADER_OFFSET`; `vlca flash` seals it.
#[link_section = ".image_header"]
#[used]
static IMAGE_HEADER: [u8; HEADER_LEN] = glue::image_header(CHIP);

bind_interrupts!(struct Irqs {
    // The glue's bus-off monitor first: it reads IR.BO, which embassy's handler clears.
    FDCAN1_IT0 => glue::BusOffMonitor, can::IT0InterruptHandler<peripherals::FDCAN1>;
    FDCAN1_IT1 => can::IT1InterruptHandler<peripherals::FDCAN1>;
});

/// The analog front end of the B-G431B-ESC1 (UM2516 schematic): 3 mΩ low-side shunts into the
/// internal OPAMPs (PGA ×16 behind the board's bias network, −9.14 V/V overall, inverted), so
/// 1 / (0.003 Ω × −9.14) = −36.47 A/V around a mid-rail bias; bus divider 18 kΩ / (18 + 169) kΩ
/// (×10.4); the NTC network on PB14 read as linear, −49 °C at 0 V to 125 °C at 3.3 V.
const SCALING: AnalogScaling = AnalogScaling {
    vref_v: 3.3,
    phase_a_per_v: -36.47,
    phase_zero_v: 1.65,
    bus_v_per_v: 10.4,
    temp_c_at_0v: -49.0,
    temp_c_per_v: 174.0 / 3.3,
    // The absolute elastomer sensor on the POT input (PB12): a ratiometric analog displacement
    // sensor spanning the shared ±2000-count (±2 mm, 1 µm per count) range over 0..3.3 V.
    deflection_counts_per_v: 4000.0 / 3.3,
    deflection_zero_v: 1.65,
};

static OPAMP1_CELL: StaticCell<OpAmp<'static, OPAMP1>> = StaticCell::new();
static OPAMP2_CELL: StaticCell<OpAmp<'static, OPAMP2>> = StaticCell::new();
static OPAMP3_CELL: StaticCell<OpAmp<'static, OPAMP3>> = StaticCell::new();

#[embassy_executor::main]
async fn main(spawner: Spawner) {
    let p = embassy_stm32::init(glue::clock_config());
    defmt::info!("vlca: B-G431B-ESC1 booting");
    let image_ok = glue::boot_check(CHIP);
    let mut led = Output::new(p.PC6, Level::Low, Speed::Low);

    let config = glue::board_config();

    // Bridge: TIM1 CH1..3 high side PA8 PA9 PA10, low side CH1N..3N PC13 PA12 PB15.
    let pwm = ComplementaryPwm::new(
        p.TIM1,
        Some(PwmPin::new(p.PA8, OutputType::PushPull)),
        Some(ComplementaryPwmPin::new(p.PC13, OutputType::PushPull)),
        Some(PwmPin::new(p.PA9, OutputType::PushPull)),
        Some(ComplementaryPwmPin::new(p.PA12, OutputType::PushPull)),
        Some(PwmPin::new(p.PA10, OutputType::PushPull)),
        Some(ComplementaryPwmPin::new(p.PB15, OutputType::PushPull)),
        None,
        None,
        // Centre-aligned: the counter goes up and down once per current-loop period.
        Hertz(config.rates.current_loop_hz),
        CountingMode::CenterAlignedUpInterrupts,
    );

    // Encoders: motor on TIM4 (PB6, PB7), elastomer quadrature on TIM2 (PA15, PB3).
    let qei_config = || qei::Config {
        ch1_pull: Pull::Up,
        ch2_pull: Pull::Up,
        ..Default::default()
    };
    let motor_encoder = Qei::new(p.TIM4, p.PB6, p.PB7, qei_config());
    let deflection_encoder = Qei::new(p.TIM2, p.PA15, p.PB3, qei_config());

    // Phase currents through OPAMP1..3 (VINP PA1, PA7, PB0), internal outputs to the ADCs.
    let op1 = OPAMP1_CELL.init(OpAmp::new(p.OPAMP1, OpAmpSpeed::HighSpeed));
    let op2 = OPAMP2_CELL.init(OpAmp::new(p.OPAMP2, OpAmpSpeed::HighSpeed));
    let op3 = OPAMP3_CELL.init(OpAmp::new(p.OPAMP3, OpAmpSpeed::HighSpeed));
    let i_u = op1.pga_int(p.PA1, OpAmpGain::Mul16);
    let i_v = op2.pga_int(p.PA7, OpAmpGain::Mul16);
    let i_w = op3.pga_int(p.PB0, OpAmpGain::Mul16);

    let adc1 = Adc::new(p.ADC1, Default::default());
    let adc2 = Adc::new(p.ADC2, Default::default());
    let st = SampleTime::CYCLES6_5;
    let adc1 = adc1.setup_injected_conversions(
        [
            (i_u.degrade_adc(), st),
            (p.PA0.degrade_adc(), st),  // VBUS, ADC1_IN1
            (p.PB14.degrade_adc(), st), // temperature, ADC1_IN5
            (p.PB12.degrade_adc(), st), // absolute elastomer sensor, ADC1_IN11
        ],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        true,
    );
    let adc2 = adc2.setup_injected_conversions(
        [(i_v.degrade_adc(), st), (i_w.degrade_adc(), st)],
        triggers::TIM1_TRGO2,
        Exten::RISING_EDGE,
        false,
    );

    // FDCAN1: RX PA11, TX PB9, through the board's transceiver; classic CAN at 1 Mbit/s.
    let can = CanConfigurator::new(p.FDCAN1, p.PA11, p.PB9, Irqs);
    let can = glue::start_can(can);

    if !image_ok {
        // Never start the loops from a bad image: blink the LED and log.
        loop {
            led.toggle();
            embassy_time::Timer::after_millis(100).await;
        }
    }
    glue::start(
        BoardParts {
            pwm,
            motor_encoder,
            deflection_encoder,
            adc1,
            adc2,
            scaling: SCALING,
        },
        config,
    );
    led.set_high();
    match can_task(can) {
        Ok(token) => spawner.spawn(token),
        Err(_) => defmt::error!("vlca: cannot spawn the CAN task"),
    }
}

#[embassy_executor::task]
async fn can_task(can: embassy_stm32::can::Can<'static>) {
    glue::can_loop(can).await
}
