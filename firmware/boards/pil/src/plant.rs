//! The plants the PIL scenario closes the loop around, behind one [`Plant`] trait:
//!
//! - [`SimPlant`]: `vlca-sim`'s actuator plant (blocked output, the paper's linear elastomer,
//!   cooling on) with its seeded sensor models: the reference plant, used by the PIL test;
//! - [`BlockedActuator`]: a deliberately small model below, kept so that the runner has a plant
//!   whose every equation is on one page (and that does not move with `vlca-sim`).
//!
//! The comparison is emulated core against native core on the *same* plant, so the plant's
//! fidelity does not enter the result; both plants are deterministic (the sensor noise of
//! `vlca-sim` comes from a seeded stream).
//!
//! The small model:
//! - Motor: dq model with one pole pair, `L di/dt = v - R i ∓ ω L i_other - k_e ω` on q.
//!   R = 0.515 Ω and L = 0.102 mH per phase (half the EC-max 40 phase-to-phase values 1.03 Ω and
//!   0.204 mH, docs/paper.md §1); torque `k_tau i_q` with k_tau = 0.0448 N·m/A and k_e = k_tau.
//! - Inverter: average model, phase-to-neutral voltage `V_bus (d_x - mean(d))`; all phases open
//!   (zero current) while the bridge is disabled.
//! - Drivetrain: `J_m θ̈ = η k_tau i_q - b_m θ̇ - F_k / N_m`, x = θ / N_m, screw mass m_r reflected
//!   into J (J_m 3.8e-5 kg·m², b_m 2.0e-4 N·m·s, N_m 3316 rad/m, m_r 1.3 kg, η 0.9; docs/paper.md §1).
//! - Elastomer to ground: `F_k = k_r x + b_r ẋ`, k_r 5.5e6 N/m, b_r 2.0e4 N·s/m (docs/paper.md §1).
//! - Sensors at the shared resolutions (briefs: 2048 motor counts per revolution, 1 µm absolute
//!   and 0.1 µm quadrature deflection counts, 14-bit joint counts); no noise, no latency.

use std::f64::consts::PI;
use vlca_firmware::{CurrentSample, ForceSample, PhaseDuties};

/// What the scenario needs from a plant. Per current-loop tick the scenario calls
/// [`Plant::sample_current`], then [`Plant::sample_force`] on force ticks, then
/// [`Plant::advance`] with the duties to hold for the period.
pub trait Plant {
    /// Latches this tick's true state into the sensors and returns the current-loop sample.
    fn sample_current(&mut self) -> CurrentSample;
    /// The force-loop sample of the same tick.
    fn sample_force(&mut self) -> ForceSample;
    /// Holds `duties` for `dt_s`.
    fn advance(&mut self, duties: &PhaseDuties, dt_s: f64);
    /// True elastomer force, N.
    fn force_n(&self) -> f64;
    /// True q-axis current, A.
    fn i_q_a(&self) -> f64;
}

/// `vlca-sim`'s actuator plant and sensors at a fixed 48 V bus.
pub struct SimPlant {
    plant: vlca_sim::ActuatorPlant,
    sensors: vlca_sim::sensors::Sensors,
}

impl SimPlant {
    /// Blocked output, the paper's linear elastomer, cooling on, default sensors from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            plant: vlca_sim::ActuatorPlant::new(
                vlca_sim::ActuatorParams::default(),
                vlca_sim::Cooling::on(),
            ),
            sensors: vlca_sim::sensors::Sensors::new(
                vlca_sim::sensors::SensorParams::default(),
                seed,
                0,
            ),
        }
    }
}

impl Plant for SimPlant {
    fn sample_current(&mut self) -> CurrentSample {
        self.sensors.record(self.plant.snapshot(BUS_V, None));
        self.sensors.current_sample()
    }

    fn sample_force(&mut self) -> ForceSample {
        self.sensors.force_sample()
    }

    fn advance(&mut self, duties: &PhaseDuties, dt_s: f64) {
        self.plant.set_duties(*duties);
        self.plant.step(dt_s, BUS_V);
    }

    fn force_n(&self) -> f64 {
        self.plant.elastomer_force_n()
    }

    fn i_q_a(&self) -> f64 {
        self.plant.state().i_q_a
    }
}

/// [`BlockedActuator`] with its integration substeps.
pub struct SmallPlant {
    /// The state.
    pub actuator: BlockedActuator,
    /// Semi-implicit Euler substeps per current-loop period.
    pub substeps: u32,
}

impl Plant for SmallPlant {
    fn sample_current(&mut self) -> CurrentSample {
        self.actuator.current_sample()
    }

    fn sample_force(&mut self) -> ForceSample {
        self.actuator.force_sample()
    }

    fn advance(&mut self, duties: &PhaseDuties, dt_s: f64) {
        self.actuator.step(duties, dt_s, self.substeps);
    }

    fn force_n(&self) -> f64 {
        self.actuator.force_n()
    }

    fn i_q_a(&self) -> f64 {
        self.actuator.i_q_a
    }
}

/// Phase resistance, Ω (docs/paper.md §1: 1.03 Ω phase to phase).
pub const R_PHASE_OHM: f64 = 1.03 / 2.0;
/// Phase inductance, H (docs/paper.md §1: 0.204 mH phase to phase).
pub const L_PHASE_H: f64 = 0.204e-3 / 2.0;
/// Torque constant, N·m/A (docs/paper.md §1).
pub const K_TAU_NM_PER_A: f64 = 0.0448;
/// Motor-side inertia, kg·m² (docs/paper.md §1).
pub const J_M_KGM2: f64 = 3.8e-5;
/// Motor-side viscous friction, N·m·s (docs/paper.md §1).
pub const B_M_NMS: f64 = 2.0e-4;
/// Motor-to-screw reduction, rad/m (docs/paper.md §1).
pub const N_M_RAD_PER_M: f64 = 3316.0;
/// Screw-side moving mass, kg (docs/paper.md §1).
pub const M_R_KG: f64 = 1.3;
/// Ball-screw efficiency (docs/paper.md §1).
pub const ETA: f64 = 0.9;
/// Elastomer stiffness, N/m (docs/paper.md §1).
pub const K_R_N_PER_M: f64 = 5.5e6;
/// Elastomer damping, N·s/m (docs/paper.md §1).
pub const B_R_NS_PER_M: f64 = 2.0e4;
/// Bus voltage, V (the EC-max 40 winding is the 48 V one, docs/paper.md §1).
pub const BUS_V: f64 = 48.0;
/// Motor encoder counts per mechanical revolution (shared conventions).
pub const MOTOR_COUNTS_PER_REV: f64 = 2048.0;

/// State of the blocked-output actuator.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BlockedActuator {
    /// d-axis current, A.
    pub i_d_a: f64,
    /// q-axis current, A.
    pub i_q_a: f64,
    /// Motor angle, rad.
    pub theta_rad: f64,
    /// Motor velocity, rad/s.
    pub omega_rad_s: f64,
}

impl BlockedActuator {
    /// Screw displacement = elastomer deflection, m.
    pub fn deflection_m(&self) -> f64 {
        self.theta_rad / N_M_RAD_PER_M
    }

    /// Elastomer force, N.
    pub fn force_n(&self) -> f64 {
        K_R_N_PER_M * self.deflection_m() + B_R_NS_PER_M * self.omega_rad_s / N_M_RAD_PER_M
    }

    /// Phase currents a, b, c (amplitude-invariant inverse Clarke/Park).
    pub fn phase_currents_a(&self) -> [f64; 3] {
        let (s, c) = self.theta_rad.sin_cos();
        let i_alpha = self.i_d_a * c - self.i_q_a * s;
        let i_beta = self.i_d_a * s + self.i_q_a * c;
        let k = 3f64.sqrt() / 2.0;
        [
            i_alpha,
            -0.5 * i_alpha + k * i_beta,
            -0.5 * i_alpha - k * i_beta,
        ]
    }

    /// Advances by `dt_s` with the duties held, in `substeps` semi-implicit Euler steps.
    pub fn step(&mut self, duties: &PhaseDuties, dt_s: f64, substeps: u32) {
        let h = dt_s / substeps.max(1) as f64;
        let clamp = |d: f32| {
            if d.is_finite() {
                (d as f64).clamp(0.0, 1.0)
            } else {
                0.5
            }
        };
        let d = [clamp(duties.a), clamp(duties.b), clamp(duties.c)];
        let mean = (d[0] + d[1] + d[2]) / 3.0;
        let j_eff = J_M_KGM2 + M_R_KG / (N_M_RAD_PER_M * N_M_RAD_PER_M);
        for _ in 0..substeps.max(1) {
            if duties.enabled {
                let v = d.map(|x| BUS_V * (x - mean));
                let v_alpha = (2.0 * v[0] - v[1] - v[2]) / 3.0;
                let v_beta = (v[1] - v[2]) / 3f64.sqrt();
                let (s, c) = self.theta_rad.sin_cos();
                let v_d = v_alpha * c + v_beta * s;
                let v_q = -v_alpha * s + v_beta * c;
                let w = self.omega_rad_s;
                let did = (v_d - R_PHASE_OHM * self.i_d_a + w * L_PHASE_H * self.i_q_a) / L_PHASE_H;
                let diq = (v_q
                    - R_PHASE_OHM * self.i_q_a
                    - w * L_PHASE_H * self.i_d_a
                    - K_TAU_NM_PER_A * w)
                    / L_PHASE_H;
                self.i_d_a += h * did;
                self.i_q_a += h * diq;
            } else {
                // Open bridge: the currents decay through the freewheeling diodes; modelled
                // as instantaneous.
                self.i_d_a = 0.0;
                self.i_q_a = 0.0;
            }
            self.advance_mechanics(h, j_eff);
        }
    }

    fn advance_mechanics(&mut self, h: f64, j_eff: f64) {
        let torque = ETA * K_TAU_NM_PER_A * self.i_q_a
            - B_M_NMS * self.omega_rad_s
            - self.force_n() / N_M_RAD_PER_M;
        self.omega_rad_s += h * torque / j_eff;
        self.theta_rad += h * self.omega_rad_s;
    }

    fn motor_counts(&self) -> i32 {
        (self.theta_rad / (2.0 * PI) * MOTOR_COUNTS_PER_REV).floor() as i32
    }

    /// The current-loop sample.
    pub fn current_sample(&self) -> CurrentSample {
        let [a, b, c] = self.phase_currents_a();
        CurrentSample {
            i_a_a: a as f32,
            i_b_a: b as f32,
            i_c_a: c as f32,
            bus_v: BUS_V as f32,
            motor_counts: self.motor_counts(),
        }
    }

    /// The force-loop sample (housing at 25 °C, no load cell offset).
    pub fn force_sample(&self) -> ForceSample {
        let x = self.deflection_m();
        ForceSample {
            motor_counts: self.motor_counts(),
            motor_index: false,
            deflection_abs_counts: (x * 1e6).round() as i32,
            deflection_quad_counts: (x * 1e7).round() as i32,
            joint_abs_counts: 0,
            load_cell_n: self.force_n() as f32,
            housing_temp_c: 25.0,
            bus_v: BUS_V as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_current_settles_to_static_force() {
        // A held current gives the static force F = eta k_tau N_m i (docs/paper.md §1: 133.7 N/A).
        let mut p = BlockedActuator {
            i_q_a: 1.0,
            ..Default::default()
        };
        let j_eff = J_M_KGM2 + M_R_KG / (N_M_RAD_PER_M * N_M_RAD_PER_M);
        for _ in 0..200_000 {
            p.advance_mechanics(5e-6, j_eff);
        }
        let expected = ETA * K_TAU_NM_PER_A * N_M_RAD_PER_M;
        assert!(
            (p.force_n() - expected).abs() / expected < 0.01,
            "{}",
            p.force_n()
        );
    }
}

#[cfg(test)]
mod bridge_tests {
    use super::*;

    #[test]
    fn open_bridge_stays_at_rest_and_q_voltage_makes_force() {
        let mut p = BlockedActuator::default();
        p.step(&PhaseDuties::default(), 50e-6, 10);
        assert_eq!(p, BlockedActuator::default());
        // At theta = 0 the q axis is beta: duty b above c gives positive v_q, positive force.
        let d = PhaseDuties {
            a: 0.5,
            b: 0.52,
            c: 0.48,
            enabled: true,
        };
        for _ in 0..200 {
            p.step(&d, 50e-6, 10);
        }
        assert!(p.i_q_a > 0.0 && p.force_n() > 0.0, "{p:?}");
    }
}
