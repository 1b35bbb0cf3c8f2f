//! The paper's linear actuator model and force controllers, as transfer functions in `s`.
//!
//! Every equation is the paper's, Section "Actuator Force Feedback Control"
//! (Eqs. 1 to 10 as docs/paper.md numbers them, from `P_x` to `P^open_{PD_m+DOB}`); every parameter is from the
//! paper's Table "Actuator Parameters" (docs/paper.md §1) and the gains from docs/paper.md §2.
//!
//! Notation: `N = η k_τ N_m` (force per amp), `M = J_m N_m² + m_r`, `B = b_m N_m² + b_r`,
//! `P_x = x_r / i_m = N / (M s² + B s + k_r)`, and the sensed-force return path carries the loop
//! delay `e^{-Ts}`.

use crate::complex::{Complex, ComplexExt};

/// The actuator parameters of the paper's Table "Actuator Parameters" (docs/paper.md §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorParams {
    /// Ball-screw efficiency η (docs/paper.md §1).
    pub eta: f64,
    /// Motor torque constant k_τ, N·m/A (docs/paper.md §1, EC-max 40 data sheet).
    pub k_tau_nm_per_a: f64,
    /// Motor-to-screw reduction N_m = 2π·2.111/0.004, rad/m (docs/paper.md §1).
    pub n_m_rad_per_m: f64,
    /// Motor-side inertia J_m, kg·m² (docs/paper.md §1).
    pub j_m_kg_m2: f64,
    /// Motor-side viscous friction b_m, N·m·s (docs/paper.md §1).
    pub b_m_nms: f64,
    /// Screw-side moving mass m_r, kg (docs/paper.md §1).
    pub m_r_kg: f64,
    /// Elastomer damping b_r, N·s/m (docs/paper.md §1).
    pub b_r_ns_per_m: f64,
    /// Elastomer stiffness k_r, N/m (docs/paper.md §1).
    pub k_r_n_per_m: f64,
}

impl ActuatorParams {
    /// The paper's values (docs/paper.md §1).
    pub const PAPER: Self = Self {
        eta: 0.9,
        k_tau_nm_per_a: 0.0448,
        n_m_rad_per_m: 3316.0,
        j_m_kg_m2: 3.8e-5,
        b_m_nms: 2.0e-4,
        m_r_kg: 1.3,
        b_r_ns_per_m: 2.0e4,
        k_r_n_per_m: 5.5e6,
    };

    /// Force per amp `N = η k_τ N_m`, N/A (133.7 N/A with the paper's values).
    pub fn n_force_per_amp(&self) -> f64 {
        self.eta * self.k_tau_nm_per_a * self.n_m_rad_per_m
    }

    /// Reflected mass `M = J_m N_m² + m_r`, kg.
    pub fn reflected_mass_kg(&self) -> f64 {
        self.j_m_kg_m2 * self.n_m_rad_per_m * self.n_m_rad_per_m + self.m_r_kg
    }

    /// Reflected damping `B = b_m N_m² + b_r`, N·s/m.
    pub fn reflected_damping_ns_per_m(&self) -> f64 {
        self.b_m_nms * self.n_m_rad_per_m * self.n_m_rad_per_m + self.b_r_ns_per_m
    }

    /// Natural frequency of the blocked-output plant, Hz.
    pub fn natural_frequency_hz(&self) -> f64 {
        (self.k_r_n_per_m / self.reflected_mass_kg()).sqrt() / (2.0 * core::f64::consts::PI)
    }

    /// Damping ratio of the blocked-output plant.
    pub fn damping_ratio(&self) -> f64 {
        self.reflected_damping_ns_per_m()
            / (2.0 * (self.k_r_n_per_m * self.reflected_mass_kg()).sqrt())
    }

    /// `P_x(s) = x_r / i_m`, m/A.
    pub fn p_x(&self, s: Complex) -> Complex {
        let m = self.reflected_mass_kg();
        let b = self.reflected_damping_ns_per_m();
        self.n_force_per_amp() / (s * s * m + s * b + self.k_r_n_per_m)
    }

    /// The open-loop plant from motor current to elastomer force, `k_r P_x(s)`, N/A.
    pub fn force_per_current(&self, s: Complex) -> Complex {
        self.p_x(s) * self.k_r_n_per_m
    }
}

/// The four force controllers of the paper (docs/paper.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Controller {
    /// P on force error + D on low-pass-differentiated elastomer deflection.
    PdF,
    /// P on force error + D on motor velocity.
    PdM,
    /// PD_m + integral.
    PidM,
    /// PD_m with a disturbance observer.
    PdMDob,
}

impl Controller {
    /// All four, in the paper's order.
    pub const ALL: [Self; 4] = [Self::PdF, Self::PdM, Self::PidM, Self::PdMDob];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::PdF => "PD_f",
            Self::PdM => "PD_m",
            Self::PidM => "PID_m",
            Self::PdMDob => "PD_m+DOB",
        }
    }
}

/// Gains, filters and loop delay of the force loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceLoop {
    /// Actuator parameters.
    pub plant: ActuatorParams,
    /// Proportional gain K_p (dimensionless: N of motor force per N of error), docs/paper.md §2.
    pub kp: f64,
    /// Motor-velocity derivative gain K_d,m, N per rad/s of motor velocity, docs/paper.md §2.
    pub kd_m: f64,
    /// Integral gain K_i, 1/s, docs/paper.md §2.
    pub ki: f64,
    /// Cutoff of the DOB's second-order Q filter, Hz (15 in the analysis, 60 in the
    /// experiment; docs/paper.md §2).
    pub q_cutoff_hz: f64,
    /// Damping ratio of the Q filter. The paper does not give it; 1/√2 (Butterworth) is our
    /// choice, written in docs/validation.md.
    pub q_zeta: f64,
    /// Cutoff of the low-pass derivative filter `Q_d` of PD_f, Hz. The paper does not give it;
    /// the value is our choice, written in docs/validation.md.
    pub d_filter_hz: f64,
    /// Loop delay T of the sensed-force return path, s (one 1 kHz sample, docs/paper.md §2).
    pub delay_s: f64,
}

impl ForceLoop {
    /// The paper's analysis configuration: K_p 4, K_d,m 15, K_i 300, Q at 15 Hz, T = 1 ms
    /// (docs/paper.md §2). PD_f's derivative filter at 100 Hz (our choice; see docs/validation.md).
    pub const PAPER_ANALYSIS: Self = Self {
        plant: ActuatorParams::PAPER,
        kp: 4.0,
        kd_m: 15.0,
        ki: 300.0,
        q_cutoff_hz: 15.0,
        q_zeta: core::f64::consts::FRAC_1_SQRT_2,
        d_filter_hz: 100.0,
        delay_s: 1.0e-3,
    };

    /// The paper's experiment configuration: as [`Self::PAPER_ANALYSIS`] with Q at 60 Hz
    /// (docs/paper.md §2, Section "Single Actuator Tests").
    pub const PAPER_EXPERIMENT: Self = Self {
        q_cutoff_hz: 60.0,
        ..Self::PAPER_ANALYSIS
    };

    /// Normalised PD_f derivative gain `K_d,f = K_d,m N_m / k_r` (paper, after the open-loop
    /// equations).
    pub fn kd_f(&self) -> f64 {
        self.kd_m * self.plant.n_m_rad_per_m / self.plant.k_r_n_per_m
    }

    /// The delay term `e^{-Ts}`.
    pub fn delay(&self, s: Complex) -> Complex {
        (s * -self.delay_s).exp()
    }

    /// The low-pass derivative filter `Q_d(s) = s ω_f / (s + ω_f)`.
    pub fn q_d(&self, s: Complex) -> Complex {
        let w = 2.0 * core::f64::consts::PI * self.d_filter_hz;
        s * w / (s + w)
    }

    /// The DOB filter `Q_τd(s) = ω² / (s² + 2ζω s + ω²)`.
    pub fn q_dob(&self, s: Complex) -> Complex {
        let w = 2.0 * core::f64::consts::PI * self.q_cutoff_hz;
        Complex::real(w * w) / (s * s + s * (2.0 * self.q_zeta * w) + w * w)
    }

    /// `P_x (k_r K_p + K_d,m s N_m)`: the PD_m feedback path through the plant (no delay).
    fn pd_m_path(&self, s: Complex) -> Complex {
        let p = &self.plant;
        self.plant.p_x(s) * (s * (self.kd_m * p.n_m_rad_per_m) + p.k_r_n_per_m * self.kp)
    }

    /// The paper's open-loop transfer function `P^open` of controller `c`, without the delay.
    pub fn open_loop_no_delay(&self, c: Controller, s: Complex) -> Complex {
        let p = &self.plant;
        let n = p.n_force_per_amp();
        match c {
            Controller::PdF => p.p_x(s) * p.k_r_n_per_m * (self.q_d(s) * self.kd_f() + self.kp) / n,
            Controller::PdM => self.pd_m_path(s) / n,
            Controller::PidM => {
                let integral = p.p_x(s) * p.k_r_n_per_m * (self.ki / s);
                (self.pd_m_path(s) + integral) / n
            }
            Controller::PdMDob => {
                let q = self.q_dob(s);
                (q * n + self.pd_m_path(s)) / ((1.0 - q) * n)
            }
        }
    }

    /// The loop gain `e^{-Ts} P^open(s)` whose margins the paper reads.
    pub fn open_loop(&self, c: Controller, s: Complex) -> Complex {
        self.open_loop_no_delay(c, s) * self.delay(s)
    }

    /// The paper's closed-loop transfer function `F_k / F_r` of controller `c`, with the delay.
    pub fn closed_loop(&self, c: Controller, s: Complex) -> Complex {
        let p = &self.plant;
        let n = p.n_force_per_amp();
        let kpx = p.p_x(s) * p.k_r_n_per_m;
        let e = self.delay(s);
        match c {
            Controller::PdF => {
                let num = kpx * (self.kp + 1.0) / n;
                num / (1.0 + e * kpx * (self.q_d(s) * self.kd_f() + self.kp) / n)
            }
            Controller::PdM => {
                let num = kpx * (self.kp + 1.0) / n;
                num / (1.0 + e * self.pd_m_path(s) / n)
            }
            Controller::PidM => {
                let num = kpx * (self.ki / s + self.kp + 1.0) / n;
                let den = 1.0 + e * (self.pd_m_path(s) + kpx * (self.ki / s)) / n;
                num / den
            }
            Controller::PdMDob => {
                let q = self.q_dob(s);
                let num = kpx * (self.kp + 1.0);
                num / ((1.0 - q) * n + e * (q * n + self.pd_m_path(s)))
            }
        }
    }

    /// The nominal closed PD_m loop without delay, `P_c`, which the DOB inverts.
    pub fn p_c(&self, s: Complex) -> Complex {
        let p = &self.plant;
        let n = p.n_force_per_amp();
        p.p_x(s) * p.k_r_n_per_m * (self.kp + 1.0) / (self.pd_m_path(s) + n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_numbers_match_targets() {
        // docs/paper.md §1: N = 133.7 N/A, M = 419.1 kg, B = 22 199 N·s/m, 18.2 Hz, ζ = 0.23.
        let p = ActuatorParams::PAPER;
        assert!((p.n_force_per_amp() - 133.7).abs() < 0.05);
        assert!((p.reflected_mass_kg() - 419.1).abs() < 0.1);
        assert!((p.reflected_damping_ns_per_m() - 22_199.0).abs() < 1.0);
        assert!((p.natural_frequency_hz() - 18.2).abs() < 0.05);
        assert!((p.damping_ratio() - 0.23).abs() < 0.005);
    }

    #[test]
    fn closed_loops_have_unit_dc_gain() {
        let f = ForceLoop::PAPER_EXPERIMENT;
        for c in Controller::ALL {
            let t = f.closed_loop(c, Complex::jw(1e-4));
            assert!((t - 1.0).norm() < 1e-3, "{}: {t:?}", c.name());
        }
    }

    #[test]
    fn closed_loop_is_consistent_with_open_loop_for_pd_m() {
        // T = k_r P_x (K_p + 1)/N / (1 + L): check the algebra at an arbitrary frequency.
        let f = ForceLoop::PAPER_ANALYSIS;
        let s = Complex::jw(2.0 * core::f64::consts::PI * 37.0);
        let l = f.open_loop(Controller::PdM, s);
        let n = f.plant.n_force_per_amp();
        let t = f.plant.force_per_current(s) * (f.kp + 1.0) / n / (1.0 + l);
        assert!((t - f.closed_loop(Controller::PdM, s)).norm() < 1e-12);
    }

    #[test]
    fn dob_closed_loop_matches_its_block_diagram() {
        // Paper: F_k (N + e P_x(..))(1 - Q) = k_r P_x (K_p+1) (F_d - e P_c^{-1} Q F_k).
        let f = ForceLoop::PAPER_ANALYSIS;
        let s = Complex::jw(2.0 * core::f64::consts::PI * 23.0);
        let n = f.plant.n_force_per_amp();
        let e = f.delay(s);
        let q = f.q_dob(s);
        let path =
            f.plant.p_x(s) * (s * (f.kd_m * f.plant.n_m_rad_per_m) + f.plant.k_r_n_per_m * f.kp);
        let a = f.plant.force_per_current(s) * (f.kp + 1.0);
        let t = a / ((n + e * path) * (1.0 - q) + a * e * (Complex::real(1.0) / f.p_c(s)) * q);
        assert!((t - f.closed_loop(Controller::PdMDob, s)).norm() < 1e-9);
    }
}
