//! Belt and ball screw between the motor and the elastomer, lumped on the screw axis.
//!
//! The motor angle θ_m maps to the screw (ball-nut) travel `x_m = θ_m / N_m` with
//! `N_m = 2π·ratio / lead` (3316 rad/m, `docs/paper.md` §1). On the screw axis:
//!
//! ```text
//! M ẍ_m = η(·) N_m τ_m - b_m N_m² ẋ_m - F_c tanh(ẋ_m / v_c) - F_out
//! M = J_m N_m² + m_r
//! ```
//!
//! Efficiency models ([`Efficiency`]):
//! - `Constant(η)`: the paper's identification model, η on the motor torque in every direction
//!   (force per amp `η k_τ N_m` = 133.7 N/A). Used for reproducing the paper's transfer
//!   function; it over-states regeneration (back-driven power is multiplied by 1/η instead of η).
//! - `PowerFlow { forward, backward }`: η_f when the motor drives the load (τ_m ẋ_m > 0) and,
//!   when the load back-drives the screw, the motor feels `η_b` of the screw force, i.e. the
//!   screw force is `N_m τ_m / η_b`. The default η_b = 2 - 1/η_f = 0.889 is the ball-screw
//!   relation between forward and reverse efficiency for the same friction angle
//!   (η_f = tan β / tan(β + ρ), η_b = tan(β - ρ)/tan β, first order in ρ; THK and NSK ball-screw
//!   catalogues, technical section). A smooth blend over `v_blend` avoids a discontinuity at
//!   rest.

/// Screw efficiency model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Efficiency {
    /// One efficiency on the motor torque, whatever the direction of power (the paper's model).
    Constant(f64),
    /// Forward and back-driven efficiencies, chosen by the direction of power flow.
    PowerFlow {
        /// Motor drives the load.
        forward: f64,
        /// Load back-drives the motor.
        backward: f64,
        /// Screw speed over which the two blend, m/s.
        v_blend_m_s: f64,
    },
}

impl Efficiency {
    /// The power-flow model with η_f = 0.9 (`docs/paper.md` §1) and η_b = 2 - 1/η_f.
    pub fn power_flow_default() -> Self {
        Efficiency::PowerFlow {
            forward: 0.9,
            backward: 2.0 - 1.0 / 0.9,
            v_blend_m_s: 1e-3,
        }
    }

    /// Multiplier on `N_m τ_m` giving the force the screw delivers.
    pub fn force_factor(&self, torque_nm: f64, screw_v_m_s: f64) -> f64 {
        match *self {
            Efficiency::Constant(eta) => eta,
            Efficiency::PowerFlow {
                forward,
                backward,
                v_blend_m_s,
            } => {
                // s = +1 when the motor does positive work, -1 when it absorbs it.
                let s = (torque_nm.signum() * screw_v_m_s / v_blend_m_s).tanh();
                let w = 0.5 * (1.0 + s);
                w * forward + (1.0 - w) / backward
            }
        }
    }
}

/// Motor-side viscous friction of the simulated drivetrain, N·m·s.
///
/// The paper identifies `J_m`, `b_m`, `b_r` and `k_r` with the actuator's output held
/// (`docs/paper.md` §1), and a blocked output identifies only the sum
/// `B = b_m N_m² + b_r` = 22 199 N·s/m: the screw and the elastomer then move together, so a
/// loss on the motor shaft and one in the elastomer look the same. They differ once the output
/// moves: `b_m` dissipates `b_m ω_m²` at every motor speed, the elastomer only on its deflection
/// rate. The paper's `b_m` of 2.0e-4 N·m·s costs at the motor speeds of a 0.3 m lift so much that
/// its measured drivetrain efficiency of 0.89 (`docs/paper.md` §7) becomes unreachable; 2.0e-5
/// with the elastomer's damping raised to keep `B` ([`crate::elastomer::ACTUATOR_DAMPING_NS_PER_M`])
/// leaves the blocked-output plant, and with it experiments 1 to 3, unchanged. The sensitivity of
/// the efficiency to this split is experiment 14's row "loss-split sensitivity"
/// (docs/validation.md; `cargo run -p vlca-tests --bin validation-report -- --only 14`).
pub const LOSS_SPLIT_B_M_NMS: f64 = 2.0e-5;

/// Drivetrain parameters (`docs/paper.md` §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrivetrainParams {
    /// Motor-side inertia J_m (rotor + pulley + nut), kg·m² (3.8e-5).
    pub j_m_kg_m2: f64,
    /// Motor-side viscous friction b_m, N·m·s ([`LOSS_SPLIT_B_M_NMS`], 2.0e-5; the paper's
    /// 2.0e-4 is one side of a split its blocked test cannot make).
    pub b_m_nms: f64,
    /// Belt (pulley) ratio (2.111).
    pub belt_ratio: f64,
    /// Screw lead, m (4 mm).
    pub lead_m: f64,
    /// Screw-side moving mass m_r, kg (1.3).
    pub m_r_kg: f64,
    /// Efficiency model (default: the paper's constant 0.9).
    pub efficiency: Efficiency,
    /// Coulomb friction on the screw axis, N (0 = off; the paper identifies viscous only).
    pub coulomb_n: f64,
    /// Speed over which the Coulomb term saturates, m/s.
    pub coulomb_v_m_s: f64,
}

impl Default for DrivetrainParams {
    fn default() -> Self {
        Self {
            j_m_kg_m2: 3.8e-5,
            b_m_nms: LOSS_SPLIT_B_M_NMS,
            belt_ratio: 2.111,
            lead_m: 0.004,
            m_r_kg: 1.3,
            efficiency: Efficiency::Constant(0.9),
            coulomb_n: 0.0,
            coulomb_v_m_s: 1e-3,
        }
    }
}

impl DrivetrainParams {
    /// Reduction N_m = 2π ratio / lead, rad/m.
    pub fn n_m_rad_per_m(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.belt_ratio / self.lead_m
    }

    /// Reflected mass M = J_m N_m² + m_r, kg.
    pub fn reflected_mass_kg(&self) -> f64 {
        let n = self.n_m_rad_per_m();
        self.j_m_kg_m2 * n * n + self.m_r_kg
    }

    /// Reflected viscous damping b_m N_m², N·s/m.
    pub fn reflected_damping_ns_per_m(&self) -> f64 {
        let n = self.n_m_rad_per_m();
        self.b_m_nms * n * n
    }

    /// Screw-axis force from motor torque and friction (everything except inertia and the
    /// output force), N.
    pub fn drive_force_n(&self, torque_nm: f64, v_m_s: f64) -> f64 {
        let n = self.n_m_rad_per_m();
        let eta = self.efficiency.force_factor(torque_nm, v_m_s);
        let mut f = eta * n * torque_nm - self.reflected_damping_ns_per_m() * v_m_s;
        if self.coulomb_n > 0.0 {
            f -= self.coulomb_n * (v_m_s / self.coulomb_v_m_s).tanh();
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_derived_numbers() {
        let d = DrivetrainParams::default();
        assert!((d.n_m_rad_per_m() - 3316.0).abs() < 1.0);
        assert!((d.reflected_mass_kg() - 419.1).abs() < 0.5);
        assert!(
            (d.reflected_damping_ns_per_m() + crate::elastomer::ACTUATOR_DAMPING_NS_PER_M
                - 22_199.0)
                .abs()
                < 10.0
        );
        let force_per_amp = 0.9 * 0.0448 * d.n_m_rad_per_m();
        assert!((force_per_amp - 133.7).abs() < 0.1);
    }

    #[test]
    fn power_flow_switches_efficiency() {
        let e = Efficiency::power_flow_default();
        assert!((e.force_factor(1.0, 1.0) - 0.9).abs() < 1e-6);
        assert!((e.force_factor(1.0, -1.0) - 1.0 / (2.0 - 1.0 / 0.9)).abs() < 1e-6);
    }
}
