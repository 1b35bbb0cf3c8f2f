//! Three-phase BLDC (surface magnets, one pole pair) in the rotor dq frame.
//!
//! Amplitude-invariant Clarke/Park transforms (the same convention as the firmware's FOC), so
//! `i_q` is the phase-current amplitude and the torque is `τ = k_τ·i_q`. Power balance then fixes
//! the q-axis back-EMF at `e_q = ψ·ω_e` with `ψ = k_τ / (1.5·p)`:
//!
//! ```text
//! L di_d/dt = v_d - R(T) i_d + ω_e L i_q
//! L di_q/dt = v_q - R(T) i_q - ω_e L i_d - ψ ω_e
//! R(T) = R_25 (1 + α (T - 25 °C))
//! ```
//!
//! Each step integrates the RL part exactly (exponential of `-R dt / L`) with the voltages, the
//! speed and the cross-coupling held over the step, which is exact for a current step at stall.

/// Temperature coefficient of copper resistance, 1/K (annealed copper at 20 °C, IEC 60028).
pub const COPPER_TEMPCO_PER_K: f64 = 0.003_93;

/// Motor data (Maxon EC-max 40 120 W 48 V, part 283870, `docs/paper.md` §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorParams {
    /// Phase resistance at 25 °C, Ω: half of 1.03 Ω phase to phase (star, `docs/paper.md` §1).
    pub r_phase_ohm: f64,
    /// Phase inductance, H: half of 0.204 mH phase to phase (`docs/paper.md` §1).
    pub l_phase_h: f64,
    /// Torque constant k_τ, N·m/A (0.0448, `docs/paper.md` §1).
    pub k_tau_nm_per_a: f64,
    /// Pole pairs (1, `docs/paper.md` §1).
    pub pole_pairs: u32,
    /// Temperature coefficient of the winding resistance, 1/K.
    pub tempco_per_k: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            r_phase_ohm: 1.03 / 2.0,
            l_phase_h: 0.204e-3 / 2.0,
            k_tau_nm_per_a: 0.0448,
            pole_pairs: 1,
            tempco_per_k: COPPER_TEMPCO_PER_K,
        }
    }
}

impl MotorParams {
    /// Flux linkage ψ = k_τ / (1.5 p), V·s/rad (amplitude-invariant transform).
    pub fn flux_linkage_wb(&self) -> f64 {
        self.k_tau_nm_per_a / (1.5 * f64::from(self.pole_pairs))
    }

    /// Phase resistance at winding temperature `temp_c`, Ω.
    pub fn resistance_ohm(&self, temp_c: f64) -> f64 {
        self.r_phase_ohm * (1.0 + self.tempco_per_k * (temp_c - 25.0))
    }
}

/// Electrical state of the motor.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorState {
    /// d-axis current, A.
    pub i_d_a: f64,
    /// q-axis current, A.
    pub i_q_a: f64,
}

/// Amplitude-invariant Clarke + Park: phase quantities to (d, q) at electrical angle `theta_e`.
pub fn abc_to_dq(a: f64, b: f64, c: f64, theta_e: f64) -> (f64, f64) {
    abc_to_dq_sc(a, b, c, theta_e.sin_cos())
}

/// [`abc_to_dq`] with `(sin θ_e, cos θ_e)` already computed.
pub fn abc_to_dq_sc(a: f64, b: f64, c: f64, (s, co): (f64, f64)) -> (f64, f64) {
    let alpha = (2.0 * a - b - c) / 3.0;
    let beta = (b - c) * (1.0 / 3f64.sqrt());
    (alpha * co + beta * s, -alpha * s + beta * co)
}

/// Inverse Park + Clarke: (d, q) at electrical angle `theta_e` to the three phase quantities.
pub fn dq_to_abc(d: f64, q: f64, theta_e: f64) -> (f64, f64, f64) {
    dq_to_abc_sc(d, q, theta_e.sin_cos())
}

/// [`dq_to_abc`] with `(sin θ_e, cos θ_e)` already computed.
pub fn dq_to_abc_sc(d: f64, q: f64, (s, co): (f64, f64)) -> (f64, f64, f64) {
    let alpha = d * co - q * s;
    let beta = d * s + q * co;
    let h = 3f64.sqrt() / 2.0;
    (alpha, -0.5 * alpha + h * beta, -0.5 * alpha - h * beta)
}

/// The dq-frame motor model.
#[derive(Clone, Copy, Debug)]
pub struct Motor {
    /// Parameters.
    pub params: MotorParams,
    /// State.
    pub state: MotorState,
    psi: f64,
    cached_r: f64,
    cached_dt: f64,
    cached_decay: f64,
}

impl Motor {
    /// A motor at rest with zero current.
    pub fn new(params: MotorParams) -> Self {
        Self {
            psi: params.flux_linkage_wb(),
            params,
            state: MotorState::default(),
            cached_r: f64::NAN,
            cached_dt: f64::NAN,
            cached_decay: 0.0,
        }
    }

    /// Electromagnetic torque τ = 1.5 p ψ i_q = k_τ i_q, N·m.
    pub fn torque_nm(&self) -> f64 {
        1.5 * f64::from(self.params.pole_pairs) * self.psi * self.state.i_q_a
    }

    /// Copper loss 1.5 R (i_d² + i_q²), W, at winding temperature `temp_c`.
    pub fn copper_loss_w(&self, temp_c: f64) -> f64 {
        let s = &self.state;
        1.5 * self.params.resistance_ohm(temp_c) * (s.i_d_a * s.i_d_a + s.i_q_a * s.i_q_a)
    }

    /// Advances the currents by `dt_s` under dq voltages `v_d`, `v_q` at mechanical speed
    /// `omega_m` and winding temperature `temp_c` (exact for constant inputs at stall).
    pub fn step(&mut self, dt_s: f64, v_d: f64, v_q: f64, omega_m: f64, temp_c: f64) {
        let r = self.params.resistance_ohm(temp_c);
        let l = self.params.l_phase_h;
        // exp() only when R or dt moved: the winding temperature changes slowly.
        if (r - self.cached_r).abs() > 1e-6 * r || dt_s != self.cached_dt {
            self.cached_r = r;
            self.cached_dt = dt_s;
            self.cached_decay = (-r * dt_s / l).exp();
        }
        let w_e = omega_m * f64::from(self.params.pole_pairs);
        let s = self.state;
        let i_d_ss = (v_d + w_e * l * s.i_q_a) / r;
        let i_q_ss = (v_q - w_e * l * s.i_d_a - self.psi * w_e) / r;
        let k = self.cached_decay;
        self.state.i_d_a = i_d_ss + (s.i_d_a - i_d_ss) * k;
        self.state.i_q_a = i_q_ss + (s.i_q_a - i_q_ss) * k;
    }

    /// Back-EMF amplitude of one phase, V, at mechanical speed `omega_m`.
    pub fn back_emf_v(&self, omega_m: f64) -> f64 {
        self.psi * omega_m * f64::from(self.params.pole_pairs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rl_step_matches_analytic() {
        let p = MotorParams::default();
        let mut m = Motor::new(p);
        let v = 2.0;
        let dt = 5e-6;
        let tau = p.l_phase_h / p.r_phase_ohm;
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        for _ in 0..400 {
            m.step(dt, 0.0, v, 0.0, 25.0);
            t += dt;
            let want = v / p.r_phase_ohm * (1.0 - (-t / tau).exp());
            worst = worst.max((m.state.i_q_a - want).abs());
        }
        assert!(worst < 1e-9, "worst error {worst}");
        assert!((m.torque_nm() - p.k_tau_nm_per_a * m.state.i_q_a).abs() < 1e-12);
    }

    #[test]
    fn resistance_rises_with_temperature() {
        let p = MotorParams::default();
        let r155 = p.resistance_ohm(155.0);
        assert!((r155 / p.r_phase_ohm - (1.0 + 0.00393 * 130.0)).abs() < 1e-12);
    }

    #[test]
    fn transforms_round_trip() {
        let (a, b, c) = dq_to_abc(0.3, -1.2, 0.7);
        assert!((a + b + c).abs() < 1e-12);
        let (d, q) = abc_to_dq(a, b, c, 0.7);
        assert!((d - 0.3).abs() < 1e-12 && (q + 1.2).abs() < 1e-12);
    }
}
