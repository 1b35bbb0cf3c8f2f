//! The motor's nominal thermal model: the one definition that the firmware's observer
//! (`Config::default().thermal`) and the simulator's plant (`vlca_sim::thermal::ThermalParams`)
//! are both built from, so that the two cannot drift apart. The simulator may then perturb its
//! copy (a seeded spread); the firmware keeps these values.
//!
//! Sources and roles (docs/sim.md, "Thermal"; printed by
//! `cargo run -p vlca-sim --example thermal_calibration`):
//! - the data sheet fixes the two time constants, winding `C_w R_wh = 3.96 s` and motor
//!   `C_h R_ha = 1240 s` (`docs/paper.md` §1);
//! - the split of the winding's time constant is the one free choice, [`R_WH_K_PER_W`]: 0.45 K/W,
//!   so `C_w` = 8.8 J/K. With it the paper's 31 A / 0.5 s pulse stays below 115 °C from room
//!   temperature, as the paper's introduction states (`docs/paper.md` §4), where 0.99 K/W (the
//!   earlier choice, fitted to a pulse assumed to start at 25 °C and end at 127 °C) contradicted it;
//! - the housing's path to ambient inside the POM jacket, [`R_HA_K_PER_W`], is a choice (12 K/W,
//!   poorer than free air); with it 860 N without cooling passes the firmware's limits in about
//!   5 minutes ("the temperature rises quickly above safety limits", `docs/paper.md` §4);
//! - the cooling path (`R_hc`) is plant-only and calibrated in the simulator so that 860 N settles
//!   at 115 °C with cooling (`docs/paper.md` §4).
//!
//! Constants are f32, the firmware's precision; the simulator widens them.

/// Winding thermal time constant `C_w R_wh`, s (EC-max 40 data sheet, `docs/paper.md` §1).
pub const WINDING_TIME_CONSTANT_S: f32 = 3.96;
/// Motor thermal time constant `C_h R_ha`, s (EC-max 40 data sheet, `docs/paper.md` §1).
pub const MOTOR_TIME_CONSTANT_S: f32 = 1240.0;
/// Winding to housing, K/W (chosen, see the module documentation; sensitivity in docs/sim.md).
pub const R_WH_K_PER_W: f32 = 0.45;
/// Winding heat capacity, J/K (`WINDING_TIME_CONSTANT_S / R_WH_K_PER_W` = 8.8 J/K, about 23 g of
/// copper at 385 J/(kg·K)).
pub const C_W_J_PER_K: f32 = WINDING_TIME_CONSTANT_S / R_WH_K_PER_W;
/// Housing to ambient without cooling, K/W (chosen 12: the motor sits in a POM jacket of
/// coolant, a poorer path to air than the data sheet's free-air mounting).
pub const R_HA_K_PER_W: f32 = 12.0;
/// Housing heat capacity, J/K (`MOTOR_TIME_CONSTANT_S / R_HA_K_PER_W` = 103 J/K).
pub const C_H_J_PER_K: f32 = MOTOR_TIME_CONSTANT_S / R_HA_K_PER_W;
/// Time constant of the stator thermistor against the winding, s (chosen: a bead thermistor
/// potted into the end winding follows the copper within a few seconds; the simulator's reading
/// and the observer's sensor node both use it, docs/sim.md "Thermal network").
pub const STATOR_NTC_TIME_CONSTANT_S: f32 = 2.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_constants_are_the_data_sheets() {
        assert!((C_W_J_PER_K * R_WH_K_PER_W - 3.96).abs() < 1e-5);
        assert!((C_H_J_PER_K * R_HA_K_PER_W - 1240.0).abs() < 1e-3);
    }

    #[test]
    fn the_firmware_default_is_this_model() {
        let t = crate::config::Config::default().thermal;
        assert_eq!(t.winding_housing_k_per_w, R_WH_K_PER_W);
        assert_eq!(t.winding_capacity_j_per_k, C_W_J_PER_K);
        assert_eq!(t.housing_capacity_j_per_k, C_H_J_PER_K);
    }
}
