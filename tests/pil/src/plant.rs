//! The small plant the PIL scenario can close the loop around instead of `vlca-sim`'s full
//! actuator: [`SmallPlant`], a deliberately small blocked-output model behind `vlca-sim`'s
//! [`Plant`] trait, kept so that the harness has a plant whose every equation is on one page
//! (and that does not move with `vlca-sim`). The scenario's reference plant is `vlca-sim`'s own
//! [`vlca_sim::ActuatorPlant`] (blocked output, the paper's linear elastomer, cooling on).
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
//! - Sensors: `vlca-sim`'s sensor models of the node slot read the [`Snapshot`] this plant gives.

use vlca_firmware::PhaseDuties;
use vlca_sim::sensors::Snapshot;
use vlca_sim::Plant;

/// [`BlockedActuator`] with its integration substeps and the duties its bridge holds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SmallPlant {
    /// The state.
    pub actuator: BlockedActuator,
    /// Semi-implicit Euler substeps per current-loop period.
    pub substeps: u32,
    /// The duties held.
    pub duties: PhaseDuties,
}

impl Plant for SmallPlant {
    fn snapshot(&self, bus_v: f64, joint_rad: Option<f64>) -> Snapshot {
        let a = &self.actuator;
        Snapshot {
            motor_pos_rad: a.theta_rad,
            i_abc_a: a.phase_currents_a(),
            bus_v,
            deflection_m: a.deflection_m(),
            joint_pos_rad: joint_rad.unwrap_or(0.0),
            load_cell_n: a.force_n(),
            housing_c: 25.0,
            // No thermistor on this plant's motor (its sensors read none).
            stator_ntc_c: 25.0,
            // One pole pair, encoder zero at the electrical zero (the factory's board).
            electrical_rad: a.theta_rad,
        }
    }

    fn set_duties(&mut self, duties: PhaseDuties) {
        self.duties = duties;
    }

    fn step(&mut self, dt_s: f64, bus_v: f64) {
        self.actuator.step(&self.duties, dt_s, self.substeps, bus_v);
    }

    fn bus_current_a(&self) -> f64 {
        // Average model: the bus delivers sum(d_x i_x) while the bridge switches.
        if !self.duties.enabled {
            return 0.0;
        }
        let d = [self.duties.a, self.duties.b, self.duties.c].map(clamp_duty);
        let i = self.actuator.phase_currents_a();
        d.iter().zip(i).map(|(d, i)| d * i).sum()
    }

    fn force_n(&self) -> f64 {
        self.actuator.force_n()
    }

    fn i_q_a(&self) -> f64 {
        self.actuator.i_q_a
    }
}

/// A duty as the bridge applies it: clamped to 0..1, a non-finite one at mid-scale.
fn clamp_duty(d: f32) -> f64 {
    if d.is_finite() {
        (d as f64).clamp(0.0, 1.0)
    } else {
        0.5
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

    /// Advances by `dt_s` with the duties held at the bus voltage `bus_v`, in `substeps`
    /// semi-implicit Euler steps.
    pub fn step(&mut self, duties: &PhaseDuties, dt_s: f64, substeps: u32, bus_v: f64) {
        let h = dt_s / substeps.max(1) as f64;
        let d = [duties.a, duties.b, duties.c].map(clamp_duty);
        let mean = (d[0] + d[1] + d[2]) / 3.0;
        let j_eff = J_M_KGM2 + M_R_KG / (N_M_RAD_PER_M * N_M_RAD_PER_M);
        for _ in 0..substeps.max(1) {
            if duties.enabled {
                let v = d.map(|x| bus_v * (x - mean));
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
        p.step(&PhaseDuties::default(), 50e-6, 10, 48.0);
        assert_eq!(p, BlockedActuator::default());
        // At theta = 0 the q axis is beta: duty b above c gives positive v_q, positive force.
        let d = PhaseDuties {
            a: 0.5,
            b: 0.52,
            c: 0.48,
            enabled: true,
            active_short: false,
        };
        for _ in 0..200 {
            p.step(&d, 50e-6, 10, 48.0);
        }
        assert!(p.i_q_a > 0.0 && p.force_n() > 0.0, "{p:?}");
    }
}
