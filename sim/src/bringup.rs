//! How a simulated board comes out of the box (docs/sim.md "Bring-up").
//!
//! A real board powers up with its rotor wherever it stopped, so its incremental motor encoder
//! starts counting at an unknown electrical angle; its encoder may be wired to count against
//! the field; and its motor's resistance and inductance are not the data sheet's. Its firmware
//! must commission before the first current step ([`vlca_firmware::commission`]).
//!
//! [`BringUp::Commissioned`] (the default) is a board commissioned at the factory with an
//! absolute encoder aligned to the electrical zero: what the paper's experiments assume, so
//! that they measure the controllers, not the bring-up. [`BringUp::Raw`] is the board as the
//! assembly line ships it: the draws below from the actuator's seed, and a firmware
//! configuration with no commissioning data and an incremental encoder. Nothing of the draw
//! reaches the firmware.
//!
//! | quantity | draw | why |
//! |---|---|---|
//! | electrical angle at power-up | uniform in [0, 2π) | the rotor stops anywhere |
//! | encoder direction | reversed with probability ½ | the A and B channels may be swapped in the wiring harness |
//! | phase resistance and inductance | ±20 % uniform, each on its own | production spread and winding temperature (chosen, as the commissioning requirement states) |

use crate::rng::SimRng;

/// Stream of the bring-up's draws (the spread uses its own, the sensors another).
const STREAM: u64 = 0x4252_494E;

/// Relative half-width of the resistance and inductance draws.
pub const RL_SPREAD: f64 = 0.2;

/// How a simulated board comes out of the box.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BringUp {
    /// Commissioned at the factory: the encoder's zero is the electrical zero, the motor is
    /// the data sheet's, and the firmware has its commissioning data.
    #[default]
    Commissioned,
    /// Raw: a random power-up angle, encoder direction, R and L, and a firmware that must
    /// commission before it can enable.
    Raw,
}

/// One board's draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardDraw {
    /// Electrical angle of the rotor at power-up, where the encoder starts counting, rad.
    pub electrical_phase_rad: f64,
    /// The encoder counts against the field.
    pub encoder_reversed: bool,
    /// Factor on the phase resistance.
    pub resistance_factor: f64,
    /// Factor on the phase inductance.
    pub inductance_factor: f64,
}

impl BoardDraw {
    /// The board of the factory: nothing moved.
    pub const NOMINAL: Self = Self {
        electrical_phase_rad: 0.0,
        encoder_reversed: false,
        resistance_factor: 1.0,
        inductance_factor: 1.0,
    };
}

/// Stream of the power-up angle of a power cycle after the first.
const POWER_CYCLE_STREAM: u64 = 0x5057_5243;

impl BringUp {
    /// The firmware configuration a board of this kind ships with: `fw` itself for a
    /// commissioned board; for a raw one, no commissioning data, an incremental encoder, and
    /// the Halls read when the motor has them.
    pub fn shipped_firmware(
        self,
        mut fw: vlca_firmware::Config,
        halls: bool,
    ) -> vlca_firmware::Config {
        if self == BringUp::Raw {
            fw.motor.commissioned = false;
            fw.motor.encoder_incremental = true;
            fw.motor.hall_sensors = halls;
        }
        fw
    }

    /// The draw of `seed` ([`BoardDraw::NOMINAL`] for a commissioned board).
    pub fn draw(self, seed: u64) -> BoardDraw {
        self.draw_cycle(seed, 0)
    }

    /// The draw of `seed` at power cycle `cycle`: the same board (direction, R, L) with the
    /// rotor at another angle for every cycle after the first.
    pub fn draw_cycle(self, seed: u64, cycle: u64) -> BoardDraw {
        match self {
            BringUp::Commissioned => BoardDraw::NOMINAL,
            BringUp::Raw => {
                let mut rng = SimRng::new(seed, STREAM);
                let mut d = BoardDraw {
                    electrical_phase_rad: std::f64::consts::TAU * rng.uniform(),
                    encoder_reversed: rng.uniform() < 0.5,
                    resistance_factor: 1.0 + RL_SPREAD * (2.0 * rng.uniform() - 1.0),
                    inductance_factor: 1.0 + RL_SPREAD * (2.0 * rng.uniform() - 1.0),
                };
                if cycle > 0 {
                    let mut r = SimRng::new(seed ^ cycle.rotate_left(17), POWER_CYCLE_STREAM);
                    d.electrical_phase_rad = std::f64::consts::TAU * r.uniform();
                }
                d
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_draws_cover_their_ranges_and_commissioned_moves_nothing() {
        assert_eq!(BringUp::Commissioned.draw(5), BoardDraw::NOMINAL);
        let draws: Vec<_> = (0..400).map(|s| BringUp::Raw.draw(s)).collect();
        let reversed = draws.iter().filter(|d| d.encoder_reversed).count();
        assert!((150..250).contains(&reversed), "{reversed}");
        for d in &draws {
            assert!((0.0..std::f64::consts::TAU).contains(&d.electrical_phase_rad));
            assert!((d.resistance_factor - 1.0).abs() <= RL_SPREAD);
            assert!((d.inductance_factor - 1.0).abs() <= RL_SPREAD);
        }
        let max_r = draws
            .iter()
            .map(|d| d.resistance_factor)
            .fold(0.0, f64::max);
        let max_phase = draws
            .iter()
            .map(|d| d.electrical_phase_rad)
            .fold(0.0, f64::max);
        assert!(max_r > 1.15 && max_phase > 6.0);
        assert_eq!(BringUp::Raw.draw(9), BringUp::Raw.draw(9));
        assert_ne!(BringUp::Raw.draw(9), BringUp::Raw.draw(10));
    }
}
