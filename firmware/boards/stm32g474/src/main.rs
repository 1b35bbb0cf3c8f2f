//! vlca firmware for the generic STM32G474RE board (a NUCLEO-G474RE with a three-phase power
//! stage): the pins of `docs/flashing.md` wired to the shared STM32G4 glue (the same glue as
//! the B-G431B-ESC1).
//!
//! This file holds only what differs between the boards: the chip, the pin map and the analog
//! front end's gains. The drivers' settings, the loops and the boot sequence live once in
//! `vlca-board-stm32g4`, so that the two images cannot drift apart.
//!
//! `cargo run --release` flashes the board through the Nucleo's ST-LINK/V3E with probe-rs and
//! shows the defmt log.
#![no_std]
#![no_main]

use embassy_executor::Spawner;
use vlca_board_stm32g4::{self as glue, AnalogPins, AnalogScaling, Board, BoardParts, BridgePins};
use vlca_image::{ChipId, HEADER_LEN};

const CHIP: ChipId = ChipId::Stm32g474re;

/// Placed by `memory.x` at `vlca_image::HEADER_OFFSET`; `vlca flash` seals it.
#[link_section = ".image_header"]
#[used]
static IMAGE_HEADER: [u8; HEADER_LEN] = glue::image_header(CHIP);

#[embassy_executor::main]
async fn main(spawner: Spawner) {
    let p = glue::init("STM32G474");
    let config = glue::board_config();
    // Bridge: TIM1 CH1..3 high side PA8 PA9 PA10, low side CH1N..3N PB13 PB14 PB15 (AF6).
    let bridge = BridgePins {
        u: p.PA8,
        u_n: p.PB13,
        v: p.PA9,
        v_n: p.PB14,
        w: p.PA10,
        w_n: p.PB15,
    };
    // Phase currents through OPAMP1..3 (VINP PA1, PA7, PB0); VBUS on PA0 (ADC1_IN1),
    // temperature on PC0 (ADC1_IN6), absolute elastomer sensor on PB12 (ADC1_IN11).
    let (adc1, adc2) = glue::analog(AnalogPins {
        adc1: p.ADC1,
        adc2: p.ADC2,
        opamp_u: p.OPAMP1,
        opamp_v: p.OPAMP2,
        opamp_w: p.OPAMP3,
        i_u: p.PA1,
        i_v: p.PA7,
        i_w: p.PB0,
        bus: p.PA0,
        temp: p.PC0,
        deflection: p.PB12,
    });
    let board = Board {
        chip: CHIP,
        led: glue::led(p.PA5),
        parts: BoardParts {
            pwm: glue::bridge(p.TIM1, bridge, &config),
            // Encoders: motor on TIM4 (PB6, PB7), elastomer quadrature on TIM2 (PA15, PB3).
            motor_encoder: glue::encoder(p.TIM4, p.PB6, p.PB7),
            deflection_encoder: glue::encoder(p.TIM2, p.PA15, p.PB3),
            adc1,
            adc2,
            // The reference power stage copies the B-G431B-ESC1's front end (UM2516), temperature
            // network on PC0 instead of PB14.
            scaling: AnalogScaling::B_G431B_ESC1,
        },
        // FDCAN1: RX PA11, TX PA12 to an external transceiver.
        can: glue::can(p.FDCAN1, p.PA11, p.PA12),
    };
    glue::run(spawner, board, config);
}
