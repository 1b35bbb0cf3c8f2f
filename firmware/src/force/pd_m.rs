//! PD_m: `u = K_p (F_r − F_k) + F_r − K_d,m ω_m + F_ff`, the derivative on the motor velocity
//! (the paper's Section "Actuator Force Feedback Control"). Stateless: its step needs no state.

use super::{Common, ForceOutput, Sample};
use crate::config::Config;

/// PD_m's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PdM {
    kd_m: f32,
}

impl PdM {
    /// From the configured `K_d,m`.
    pub fn new(c: &Config) -> Self {
        Self { kd_m: c.force.kd_m }
    }

    /// The damping term `K_d,m ω_m`, N (also PID_m's and PD_m + DOB's).
    #[inline]
    pub fn damping_n(&self, s: &Sample) -> f32 {
        self.kd_m * s.w
    }

    /// One force-loop step.
    #[inline]
    pub fn step(&self, common: &Common, s: &Sample) -> ForceOutput {
        let u = common.pd(s, s.f_d, self.damping_n(s));
        common.saturate(s, u).output(0.0)
    }
}
