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
use vlca_board_stm32g4::vlca_board_config::BoardConfig;
use vlca_board_stm32g4::{
    self as glue, AnalogPins, AnalogScaling, Board, BoardParts, BridgePins, CanPins,
};
use vlca_image::{ChipId, HEADER_LEN};

/// The board's hardware data, validated by the host tests and again at boot.
static BOARD: BoardConfig = BoardConfig::STM32G474;

const CHIP: ChipId = ChipId::Stm32g474re;

/// Placed by `memory.x` at `vlca_image::HEADER_OFFSET`; `vlca flash` seals it.
#[link_section = ".image_header"]
#[used]
static IMAGE_HEADER: [u8; HEADER_LEN] = glue::image_header(CHIP);

#[embassy_executor::main]
async fn main(spawner: Spawner) {
    let p = glue::init(&BOARD);
    let config = glue::board_config(&BOARD);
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
    // temperature on PC0 (ADC1_IN6), absolute elastomer sensor on PB12 (ADC1_IN11), the last
    // three as regular conversions.
    let (adc1, adc2, slow) = glue::analog(
        AnalogPins {
            adc1: p.ADC1,
            adc2: p.ADC2,
            opamp_u: p.OPAMP1,
            opamp_v: p.OPAMP2,
            opamp_w: p.OPAMP3,
            i_u: p.PA1,
            i_v: p.PA7,
            i_w: p.PB0,
            // The bias networks on VINM0 (PA3, PA5, PB2) set the zero-current level.
            bias_u: p.PA3,
            bias_v: p.PA5,
            bias_w: p.PB2,
            bus: p.PA0,
            temp: p.PC0,
            deflection: p.PB12,
        },
        &BOARD,
    );
    let board = Board {
        config: &BOARD,
        chip: CHIP,
        // PC6, not the Nucleo's LD2 on PA5: PA5 is phase V's bias input (OPAMP2_VINM0).
        led: glue::led(p.PC6),
        parts: BoardParts {
            pwm: glue::bridge(p.TIM1, bridge, &BOARD),
            // Encoders: motor on TIM4 (PB6, PB7), elastomer quadrature on TIM2 (PA15, PB3).
            motor_encoder: glue::encoder(p.TIM4, p.PB6, p.PB7),
            deflection_encoder: glue::encoder(p.TIM2, p.PA15, p.PB3),
            adc1,
            adc2,
            slow,
            // The reference power stage copies the B-G431B-ESC1's front end (UM2516), temperature
            // network on PC0 instead of PB14.
            scaling: AnalogScaling::B_G431B_ESC1.with_board(&BOARD),
            // The encoder's index (Z) on PB8, TIM4 CH3; no Halls (`BOARD.motor_hall`).
            motor_index: Some(glue::index_capture(p.PB8)),
            hall: None,
        },
        // FDCAN1: RX PA11, TX PA12 to an external transceiver.
        can: glue::can(p.FDCAN1, p.PA11, p.PA12),
        // The external transceiver's pins are the power stage's (none driven by this image).
        can_pins: CanPins {
            termination: None,
            transceiver_shutdown: None,
        },
        iwdg: p.IWDG,
    };
    glue::run(spawner, board, config);
}
