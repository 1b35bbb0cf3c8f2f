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
//!
//! Configuration apart from state (as in quartiq's idsp): each controller has its own file with
//! its configuration, built from the [`Config`], and a `step(&self, state, sample)`
//! ([`pd_f`], [`pd_m`], [`pid_m`], [`pd_m_dob`]). [`ForceParams`] holds the four
//! configurations and is rebuilt whenever the configuration changes; [`ForceState`] holds the
//! selected controller ([`ForceController`], the protocol's enum) and the integrator, the
//! differentiator and the observer state, and is never rebuilt.

pub mod ceiling;
pub mod dob;
pub mod pd_f;
pub mod pd_m;
pub mod pd_m_dob;
pub mod pid_m;

use crate::config::Config;
use crate::fastmath;
use ceiling::MotorForceBounds;
pub use vlca_protocol::ForceController;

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

/// One step's inputs made finite and limited, as every controller reads them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Reference F_d, clamped to the force limit, N.
    pub f_d: f32,
    /// Measured force F_k (0 when not finite), N.
    pub f_k: f32,
    /// Motor velocity ω_m (0 when not finite), rad/s.
    pub w: f32,
    /// Feed-forward F_ff (0 when not finite), N.
    pub ff: f32,
    /// Current limit, A, in `[0, 1000]`.
    pub i_lim: f32,
    /// The force ceiling's bounds on u.
    pub bounds: MotorForceBounds,
}

/// A motor-force command after the saturation chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Saturated {
    /// The command as applied, N.
    pub u_sat: f32,
    /// The q current reference, A.
    pub i_q_ref_a: f32,
    /// A limit was active.
    pub saturated: bool,
}

impl Saturated {
    /// The step's output, with the observer's disturbance estimate `disturbance_n`.
    #[inline]
    pub fn output(self, disturbance_n: f32) -> ForceOutput {
        ForceOutput {
            motor_force_n: self.u_sat,
            i_q_ref_a: self.i_q_ref_a,
            saturated: self.saturated,
            disturbance_n,
        }
    }
}

/// What the four controllers share: `K_p` and the saturation chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Common {
    /// K_p, dimensionless.
    pub kp: f32,
    /// Motor-force limit, N.
    pub force_max_n: f32,
    n_per_a: f32,
    a_per_n: f32,
}

impl Common {
    /// From the configured gain, limit and force constant.
    pub fn new(c: &Config) -> Self {
        let n = c.force_per_amp();
        Self {
            kp: c.force.kp,
            force_max_n: c.force.force_max_n,
            n_per_a: n,
            a_per_n: 1.0 / n,
        }
    }

    /// The inputs made finite and limited.
    #[inline]
    pub fn sample(&self, x: &ForceInput) -> Sample {
        Sample {
            f_d: fastmath::clamp_sym(x.reference_n, self.force_max_n),
            f_k: fastmath::finite_or(x.measured_n, 0.0),
            w: fastmath::finite_or(x.motor_velocity_rad_s, 0.0),
            ff: fastmath::finite_or(x.feed_forward_n, 0.0),
            i_lim: fastmath::clamp_sym(x.current_limit_a, 1.0e3).abs(),
            bounds: x.bounds,
        }
    }

    /// The PD law `K_p (F_r − F_k) + F_r − damping + F_ff`, N.
    #[inline]
    pub fn pd(&self, s: &Sample, f_r: f32, damping_n: f32) -> f32 {
        self.kp * (f_r - s.f_k) + f_r - damping_n + s.ff
    }

    /// u limited to ±`force_max_n`, then to the ceiling's bounds, then converted to current and
    /// limited to the current limit.
    #[inline]
    pub fn saturate(&self, s: &Sample, u: f32) -> Saturated {
        let u_f = s.bounds.clamp(fastmath::clamp_sym(u, self.force_max_n));
        let i = fastmath::clamp_sym(u_f * self.a_per_n, s.i_lim);
        let u_sat = i * self.n_per_a;
        Saturated {
            u_sat,
            i_q_ref_a: i,
            saturated: (u_sat - u).abs() > 1e-3 * (1.0 + u.abs()),
        }
    }
}

/// The four controllers' configurations, derived from the [`Config`] (rebuilt on every change).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceParams {
    common: Common,
    pd_f: pd_f::PdF,
    pd_m: pd_m::PdM,
    pid_m: pid_m::PidM,
    pd_m_dob: pd_m_dob::PdMDob,
}

impl ForceParams {
    /// Derives the gains and designs the observer.
    pub fn from_config(c: &Config) -> Self {
        Self {
            common: Common::new(c),
            pd_f: pd_f::PdF::new(c),
            pd_m: pd_m::PdM::new(c),
            pid_m: pid_m::PidM::new(c),
            pd_m_dob: pd_m_dob::PdMDob::new(c),
        }
    }

    /// PD_f's normalised derivative gain K_d,f = K_d,m N_m / k_r, s.
    pub fn kd_f(&self) -> f32 {
        self.pd_f.kd_f()
    }

    /// The shared gain and limits.
    pub fn common(&self) -> &Common {
        &self.common
    }

    /// One force-loop step of the controller `state` selects.
    #[inline]
    pub fn step(&self, state: &mut ForceState, x: &ForceInput) -> ForceOutput {
        let c = &self.common;
        let s = c.sample(x);
        match state.controller {
            ForceController::PdF => self.pd_f.step(c, &mut state.pd_f, &s),
            ForceController::PdM => self.pd_m.step(c, &s),
            ForceController::PidM => self.pid_m.step(c, &mut state.pid_m, &s),
            ForceController::PdMDob => self.pd_m_dob.step(c, &mut state.pd_m_dob, &s),
        }
    }
}

/// The selected controller and the state of all four (never rebuilt by a configuration change).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceState {
    controller: ForceController,
    pd_f: pd_f::State,
    pid_m: pid_m::State,
    pd_m_dob: pd_m_dob::State,
}

impl ForceState {
    /// `controller` at rest.
    pub fn new(controller: ForceController) -> Self {
        Self {
            controller,
            pd_f: pd_f::State::default(),
            pid_m: pid_m::State::default(),
            pd_m_dob: pd_m_dob::State::default(),
        }
    }

    /// The running controller.
    pub fn controller(&self) -> ForceController {
        self.controller
    }

    /// Switches controller; the new one starts bumplessly from the present force.
    pub fn select(&mut self, p: &ForceParams, controller: ForceController, present_force_n: f32) {
        if controller != self.controller {
            self.controller = controller;
            self.reset(p, present_force_n);
        }
    }

    /// Clears the integrator and the differentiator, and settles the observer at the present
    /// force.
    pub fn reset(&mut self, p: &ForceParams, present_force_n: f32) {
        self.pid_m.reset();
        self.pd_f.reset();
        p.pd_m_dob.settle(&mut self.pd_m_dob, present_force_n);
    }

    /// Follows new gains while running (from `old` to `new`): the integrator and the
    /// differentiator are kept, the integrator within the new force limit; the observer is
    /// settled at the present force only when its design changed.
    pub fn retune(&mut self, old: &ForceParams, new: &ForceParams, present_force_n: f32) {
        self.pid_m.limit(new.common.force_max_n);
        if old.pd_m_dob.dob() != new.pd_m_dob.dob() {
            new.pd_m_dob.settle(&mut self.pd_m_dob, present_force_n);
        }
    }
}

#[cfg(test)]
mod tests;
