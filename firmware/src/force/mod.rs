//! The paper's four force controllers on the elastomer force F_k = k_r x_r (Section "Actuator
//! Force Feedback Control", `docs/paper.md` §2), selectable at run time.
//!
//! Each computes a motor-force command u (N); the q current is `i_q = u / N`,
//! `N = η k_τ N_m` (133.7 N/A). With reference F_r, feed-forward F_ff, motor velocity ω_m:
//!
//! - PD_f:  `u = K_p (F_r − F_k) + F_r − K_d,f Q_d F_k + F_ff`, `K_d,f = K_d,m N_m / k_r`,
//!   Q_d the low-pass differentiator;
//! - PD_m:  `u = K_p (F_r − F_k) + F_r − K_d,m ω_m + F_ff`;
//! - PID_m: PD_m `+ K_i ∫(F_r − F_k) dt` (conditional integration while saturated);
//! - PD_m + DOB: PD_m with F_r replaced by the DOB's F_r' ([`dob`]).
//!
//! u saturates at ±`force_max_n`, then at the [`ceiling`]'s bounds (which keep the measured
//! force within ±`force_max_n`), then i_q at ± the (thermally derated) current limit.

pub mod ceiling;
pub mod dob;

use crate::config::{Config, ControllerKind};
use crate::fastmath;
use crate::filter::LowPassDerivative;
use ceiling::MotorForceBounds;
use dob::Dob;

/// Inputs of one force step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceInput {
    /// Reference elastomer force F_r, N.
    pub reference_n: f32,
    /// Additional motor-force feed-forward F_ff, N.
    pub feed_forward_n: f32,
    /// Measured elastomer force F_k, N.
    pub measured_n: f32,
    /// Motor velocity ω_m, rad/s.
    pub motor_velocity_rad_s: f32,
    /// Present current limit (after derating), A.
    pub current_limit_a: f32,
    /// The force ceiling's bounds on u for this period ([`ceiling::ForceCeiling::bounds`]);
    /// the default is unbounded.
    pub bounds: MotorForceBounds,
}

/// Output of one force step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceOutput {
    /// Motor-force command after saturation, N.
    pub motor_force_n: f32,
    /// q-axis current reference, A.
    pub i_q_ref_a: f32,
    /// Either limit was active.
    pub saturated: bool,
    /// DOB disturbance estimate, N (0 for the other controllers).
    pub disturbance_n: f32,
}

/// Gains derived from the [`Config`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceParams {
    kp: f32,
    kd_m: f32,
    kd_f: f32,
    ki_dt: f32,
    force_max_n: f32,
    n_per_a: f32,
    a_per_n: f32,
    inv_kp1: f32,
}

impl ForceParams {
    /// Derives the gains.
    pub fn from_config(c: &Config) -> Self {
        let n = c.force_per_amp();
        Self {
            kp: c.force.kp,
            kd_m: c.force.kd_m,
            kd_f: c.force.kd_f,
            ki_dt: c.force.ki * c.force_dt_s(),
            force_max_n: c.force.force_max_n,
            n_per_a: n,
            a_per_n: 1.0 / n,
            inv_kp1: 1.0 / (c.force.kp + 1.0),
        }
    }

    /// PD_f's normalised derivative gain K_d,f = K_d,m N_m / k_r, s.
    pub fn kd_f(&self) -> f32 {
        self.kd_f
    }
}

/// The force controller with the state of all four variants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceController {
    kind: ControllerKind,
    p: ForceParams,
    integ_n: f32,
    deriv: LowPassDerivative,
    dob: Option<Dob>,
    dob_key: [f32; 6],
}

/// The configuration values the DOB design depends on.
fn dob_key(c: &Config) -> [f32; 6] {
    [
        c.force.kp,
        c.force.kd_m,
        c.force.q_cutoff_hz,
        c.force.q_zeta,
        c.force.force_max_n,
        c.elastomer.stiffness_n_per_m,
    ]
}

impl ForceController {
    /// A controller of the configured kind at rest.
    pub fn new(c: &Config) -> Self {
        Self {
            kind: c.force.controller,
            p: ForceParams::from_config(c),
            integ_n: 0.0,
            deriv: LowPassDerivative::new(
                c.force.pd_f_derivative_cutoff_hz,
                c.rates.force_loop_hz as f32,
            ),
            dob: Dob::new(c),
            dob_key: dob_key(c),
        }
    }

    /// New gains while running: the integrator and derivative state are kept (the integrator
    /// clamped to the new force limit); the DOB is redesigned, settled at the present force,
    /// only when a value it depends on changed.
    pub fn retune(&mut self, c: &Config, present_force_n: f32) {
        self.p = ForceParams::from_config(c);
        self.integ_n = fastmath::clamp_sym(self.integ_n, self.p.force_max_n);
        let key = dob_key(c);
        if key != self.dob_key {
            self.dob = Dob::new(c);
            self.dob_key = key;
            if let Some(d) = self.dob.as_mut() {
                d.settle(fastmath::finite_or(present_force_n, 0.0));
            }
        }
    }

    /// The running variant.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    /// The derived gains.
    pub fn params(&self) -> &ForceParams {
        &self.p
    }

    /// Switches variant; the new one starts bumplessly from the present force.
    pub fn select(&mut self, kind: ControllerKind, present_force_n: f32) {
        if kind != self.kind {
            self.kind = kind;
            self.reset(present_force_n);
        }
    }

    /// Re-derives gains and filters after a configuration change, keeping the variant.
    pub fn reconfigure(&mut self, c: &Config, present_force_n: f32) {
        let kind = self.kind;
        *self = Self::new(c);
        self.kind = kind;
        self.reset(present_force_n);
    }

    /// Clears the integrator, derivative and DOB state.
    pub fn reset(&mut self, present_force_n: f32) {
        self.integ_n = 0.0;
        self.deriv.reset();
        if let Some(d) = self.dob.as_mut() {
            d.settle(fastmath::finite_or(present_force_n, 0.0));
        }
    }

    /// One force-loop step.
    pub fn step(&mut self, x: &ForceInput) -> ForceOutput {
        let p = self.p;
        let f_k = fastmath::finite_or(x.measured_n, 0.0);
        let w = fastmath::finite_or(x.motor_velocity_rad_s, 0.0);
        let ff = fastmath::finite_or(x.feed_forward_n, 0.0);
        let f_d = fastmath::clamp_sym(x.reference_n, p.force_max_n);
        let i_lim = fastmath::clamp_sym(x.current_limit_a, 1.0e3).abs();
        let dfk = self.deriv.step(f_k);

        let (f_r, damping) = match self.kind {
            ControllerKind::PdF => (f_d, p.kd_f * dfk),
            ControllerKind::PdMDob => match self.dob.as_mut() {
                Some(d) => (d.reference(f_d, f_k), p.kd_m * w),
                None => (f_d, p.kd_m * w),
            },
            ControllerKind::PdM | ControllerKind::PidM => (f_d, p.kd_m * w),
        };
        let e = f_r - f_k;
        let pd = p.kp * e + f_r - damping + ff;
        let integ_try = if self.kind == ControllerKind::PidM {
            fastmath::clamp_sym(self.integ_n + p.ki_dt * (f_d - f_k), p.force_max_n)
        } else {
            0.0
        };
        let u = pd + integ_try;
        let u_f = x.bounds.clamp(fastmath::clamp_sym(u, p.force_max_n));
        let i = fastmath::clamp_sym(u_f * p.a_per_n, i_lim);
        let u_sat = i * p.n_per_a;
        let saturated = (u_sat - u).abs() > 1e-3 * (1.0 + u.abs());

        if self.kind == ControllerKind::PidM && (!saturated || (f_d - f_k) * self.integ_n < 0.0) {
            self.integ_n = integ_try;
        }
        let mut disturbance_n = 0.0;
        if self.kind == ControllerKind::PdMDob {
            if let Some(d) = self.dob.as_mut() {
                // The reference that the applied command corresponds to under PD_m.
                let f_eff = (u_sat - ff + p.kp * f_k + damping) * p.inv_kp1;
                d.commit(f_eff);
                disturbance_n = d.estimate_n();
            }
        }
        ForceOutput {
            motor_force_n: u_sat,
            i_q_ref_a: i,
            saturated,
            disturbance_n,
        }
    }
}

#[cfg(test)]
mod tests;
