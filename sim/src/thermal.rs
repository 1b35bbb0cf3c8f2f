//! Lumped thermal network of the motor with the liquid-cooling loop.
//!
//! ```text
//! C_w dT_w/dt = P_cu - (T_w - T_h)/R_wh
//! C_h dT_h/dt = (T_w - T_h)/R_wh - (T_h - T_a)/R_ha - [pump] (T_h - T_c)/R_hc
//! C_c dT_c/dt = [pump] (T_h - T_c)/R_hc - (T_c - T_a)/R_rad          (or T_c held fixed)
//! ```
//!
//! Winding (w), housing with stator and jacket (h), coolant loop (c), ambient (a). With the pump
//! off the coolant does not circulate and the jacket path is open. `P_cu` comes from the motor
//! model with the copper temperature coefficient, so a hot winding heats faster.
//!
//! Calibration (docs/sim.md, "Thermal"; printed by `cargo run -p vlca-sim --example
//! thermal_calibration`): the winding and housing come from the motor's nominal model that the
//! firmware's observer also uses (`vlca_firmware::thermal::nominal`: data-sheet time constants,
//! `docs/paper.md` §1); the cooling path R_hc is calibrated on the paper's 860 N point
//! (`docs/paper.md` §4).

use vlca_firmware::thermal::nominal;
/// The firmware's housing derating band, K, re-exported for hosts that explain a derating
/// (`vlca demo`).
pub use vlca_firmware::thermal::HOUSING_DERATE_BAND_K;

/// Thermal network parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThermalParams {
    /// Winding to housing, K/W (nominal 0.45, `vlca_firmware::thermal::nominal`).
    pub r_wh_k_per_w: f64,
    /// Winding heat capacity, J/K (nominal 8.8 = 3.96 s / R_wh, data-sheet winding time
    /// constant).
    pub c_w_j_per_k: f64,
    /// Housing to ambient, K/W (nominal 12: the motor sits in a POM jacket full of coolant, so
    /// its path to air is poorer than the data sheet's free-air mounting).
    pub r_ha_k_per_w: f64,
    /// Housing heat capacity, J/K (nominal 1240 s / R_ha, data-sheet motor time constant).
    pub c_h_j_per_k: f64,
    /// Housing to coolant with the pump running, K/W (calibrated: 860 N settles at 115 °C with
    /// cooling, `docs/paper.md` §4; plant-only, the firmware's observer has no coolant node).
    pub r_hc_k_per_w: f64,
    /// Coolant heat capacity that follows the housing, J/K (chosen: about 15 g of water in the
    /// jacket; the reservoir and radiator are lumped into `r_rad`).
    pub c_c_j_per_k: f64,
    /// Radiator (with fan) coolant to ambient, K/W (chosen 0.35 for a 120 mm Swiftech-class
    /// radiator at this low heat load).
    pub r_rad_k_per_w: f64,
}

impl Default for ThermalParams {
    /// The nominal model: the firmware observer's own parameters for the winding and housing
    /// (one definition, `vlca_firmware::thermal::nominal`), plus the plant-only cooling loop.
    fn default() -> Self {
        Self {
            r_wh_k_per_w: f64::from(nominal::R_WH_K_PER_W),
            c_w_j_per_k: f64::from(nominal::C_W_J_PER_K),
            r_ha_k_per_w: f64::from(nominal::R_HA_K_PER_W),
            c_h_j_per_k: f64::from(nominal::C_H_J_PER_K),
            r_hc_k_per_w: CALIBRATED_R_HC_K_PER_W,
            c_c_j_per_k: 60.0,
            r_rad_k_per_w: 0.35,
        }
    }
}

/// R_hc from `cargo run -p vlca-sim --example thermal_calibration` (bisection on the steady
/// state of 860 N held with cooling at 25 °C ambient: the winding settles at 115 °C).
pub const CALIBRATED_R_HC_K_PER_W: f64 = 1.536;

/// Operating conditions of the cooling loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cooling {
    /// Pump running (liquid cooling on).
    pub pump_on: bool,
    /// Ambient temperature, °C.
    pub ambient_c: f64,
    /// Hold the coolant at this temperature (a chiller) instead of integrating the loop.
    pub coolant_fixed_c: Option<f64>,
}

impl Default for Cooling {
    fn default() -> Self {
        Self {
            pump_on: true,
            ambient_c: 25.0,
            coolant_fixed_c: None,
        }
    }
}

impl Cooling {
    /// Liquid cooling on, 25 °C ambient.
    pub fn on() -> Self {
        Self::default()
    }
    /// Pump off, 25 °C ambient.
    pub fn off() -> Self {
        Self {
            pump_on: false,
            ..Self::default()
        }
    }
}

/// Node temperatures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThermalState {
    /// Winding, °C.
    pub winding_c: f64,
    /// Housing, °C.
    pub housing_c: f64,
    /// Coolant, °C.
    pub coolant_c: f64,
    /// The stator thermistor's own temperature, °C: a first-order lag on the winding with
    /// [`STATOR_NTC_TIME_CONSTANT_S`] (what `SensorParams::motor_ntc` reads; it feeds nothing
    /// back into the network).
    pub stator_ntc_c: f64,
}

/// Time constant of the stator thermistor against the winding, s: the firmware's nominal
/// `STATOR_NTC_TIME_CONSTANT_S` (chosen, 2 s), the one definition the observer uses too.
pub const STATOR_NTC_TIME_CONSTANT_S: f64 =
    vlca_firmware::thermal::nominal::STATOR_NTC_TIME_CONSTANT_S as f64;

/// The thermal network.
#[derive(Clone, Copy, Debug)]
pub struct Thermal {
    /// Parameters.
    pub params: ThermalParams,
    /// Cooling conditions (may change at run time, e.g. a pump failure).
    pub cooling: Cooling,
    /// Temperatures.
    pub state: ThermalState,
    /// Highest winding temperature seen, °C.
    pub peak_winding_c: f64,
}

impl Thermal {
    /// Everything at ambient (or the coolant at its fixed temperature).
    pub fn new(params: ThermalParams, cooling: Cooling) -> Self {
        let t = cooling.ambient_c;
        Self {
            params,
            cooling,
            state: ThermalState {
                winding_c: t,
                housing_c: t,
                coolant_c: cooling.coolant_fixed_c.unwrap_or(t),
                stator_ntc_c: t,
            },
            peak_winding_c: t,
        }
    }

    /// Advances by `dt_s` with copper loss `loss_w` (explicit Euler, stable for dt < 1 s).
    pub fn step(&mut self, dt_s: f64, loss_w: f64) {
        let p = &self.params;
        let s = self.state;
        let ta = self.cooling.ambient_c;
        let q_wh = (s.winding_c - s.housing_c) / p.r_wh_k_per_w;
        let q_ha = (s.housing_c - ta) / p.r_ha_k_per_w;
        let q_hc = if self.cooling.pump_on {
            (s.housing_c - s.coolant_c) / p.r_hc_k_per_w
        } else {
            0.0
        };
        let q_ca = (s.coolant_c - ta) / p.r_rad_k_per_w;
        self.state.winding_c += dt_s * (loss_w - q_wh) / p.c_w_j_per_k;
        self.state.housing_c += dt_s * (q_wh - q_ha - q_hc) / p.c_h_j_per_k;
        self.state.coolant_c = match self.cooling.coolant_fixed_c {
            Some(t) => t,
            None => s.coolant_c + dt_s * (q_hc - q_ca) / p.c_c_j_per_k,
        };
        // Exact for the lag, so that any step is stable.
        let k = 1.0 - (-dt_s / STATOR_NTC_TIME_CONSTANT_S).exp();
        self.state.stator_ntc_c += k * (s.winding_c - s.stator_ntc_c);
        self.peak_winding_c = self.peak_winding_c.max(self.state.winding_c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn winding_step_matches_first_order_solution() {
        // Housing held at ambient by a huge capacity: the winding is then first order with
        // τ = C_w R_wh = 3.96 s and final rise P R_wh.
        let params = ThermalParams {
            c_h_j_per_k: 1e12,
            ..ThermalParams::default()
        };
        let mut th = Thermal::new(params, Cooling::off());
        let p_w = 10.0;
        let dt = 1e-3;
        let mut worst: f64 = 0.0;
        for k in 1..=20_000 {
            th.step(dt, p_w);
            let t = k as f64 * dt;
            let want = 25.0 + p_w * params.r_wh_k_per_w * (1.0 - (-t / 3.96).exp());
            worst = worst.max((th.state.winding_c - want).abs());
        }
        assert!(worst < 2e-3, "worst {worst} K");
    }

    #[test]
    fn steady_state_matches_resistor_network() {
        let mut th = Thermal::new(ThermalParams::default(), Cooling::on());
        for _ in 0..200_000 {
            th.step(0.05, 20.0);
        }
        let p = th.params;
        // Housing sees R_ha in parallel with (R_hc + R_rad) to ambient.
        let r_par = 1.0 / (1.0 / p.r_ha_k_per_w + 1.0 / (p.r_hc_k_per_w + p.r_rad_k_per_w));
        let want = 25.0 + 20.0 * (p.r_wh_k_per_w + r_par);
        assert!(
            (th.state.winding_c - want).abs() < 0.01,
            "{} vs {want}",
            th.state.winding_c
        );
    }

    /// Runs a constant q current with the motor's copper loss; returns (final, crossed 155).
    fn hold(cooling: Cooling, i_q: f64, t_s: f64) -> (f64, Option<f64>) {
        let m = crate::motor::MotorParams::default();
        let mut th = Thermal::new(ThermalParams::default(), cooling);
        let mut crossed = None;
        let n = (t_s / 1e-3).round() as usize;
        for k in 0..n {
            th.step(1e-3, 1.5 * m.resistance_ohm(th.state.winding_c) * i_q * i_q);
            if crossed.is_none() && th.state.winding_c > 155.0 {
                crossed = Some(k as f64 * 1e-3);
            }
        }
        (th.peak_winding_c, crossed)
    }

    #[test]
    fn calibration_point_and_the_papers_statements_hold() {
        let i_860 = 860.0 / (0.9 * 0.0448 * 3316.0); // docs/paper.md §1, §4
                                                     // Calibration: 860 N with cooling settles at 115 °C.
        let m = crate::motor::MotorParams::default();
        let mut th = Thermal::new(ThermalParams::default(), Cooling::on());
        for _ in 0..72_000 {
            th.step(
                0.05,
                1.5 * m.resistance_ohm(th.state.winding_c) * i_860 * i_860,
            );
        }
        assert!(
            (th.state.winding_c - 115.0).abs() < 0.5,
            "settled {}",
            th.state.winding_c
        );
        // Validation: below 115 °C during the paper's 5 minutes.
        let (t_on, _) = hold(Cooling::on(), i_860, 300.0);
        assert!(t_on < 115.0, "cooled 860 N at 5 min: {t_on}");
        // Uncooled, the winding rises past the firmware's 140 °C soft limit within 10 minutes.
        let (t_off, _) = hold(Cooling::off(), i_860, 600.0);
        assert!(t_off > 140.0, "uncooled 860 N after 10 min: {t_off}");
        // The 31 A / 0.5 s pulse from room temperature stays below 115 °C.
        let (t31, _) = hold(Cooling::on(), 31.0, 0.5);
        assert!(t31 > 50.0 && t31 < 115.0, "31 A for 0.5 s: {t31}");
    }
}
