//! PID_m: PD_m `+ K_i ∫(F_r − F_k) dt`, with conditional integration while saturated (the
//! integrator moves only when the command is not saturated, or when moving unwinds it).

use super::pd_m::PdM;
use super::{Common, ForceOutput, Sample};
use crate::config::Config;
use crate::fastmath;

/// PID_m's configuration: PD_m and the integral gain per step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidM {
    pd: PdM,
    ki_dt: f32,
}

/// PID_m's state: the integrator, N.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State {
    integ_n: f32,
}

impl State {
    /// Empties the integrator.
    pub fn reset(&mut self) {
        self.integ_n = 0.0;
    }

    /// Keeps the integrator inside a (new) force limit.
    pub fn limit(&mut self, force_max_n: f32) {
        self.integ_n = fastmath::clamp_sym(self.integ_n, force_max_n);
    }
}

impl PidM {
    /// From the configured `K_d,m` and `K_i` at the force-loop period.
    pub fn new(c: &Config) -> Self {
        Self {
            pd: PdM::new(c),
            ki_dt: c.force.ki * c.force_dt_s(),
        }
    }

    /// One force-loop step.
    #[inline]
    pub fn step(&self, common: &Common, state: &mut State, s: &Sample) -> ForceOutput {
        let pd = common.pd(s, s.f_d, self.pd.damping_n(s));
        let e = s.f_d - s.f_k;
        let integ_try = fastmath::clamp_sym(state.integ_n + self.ki_dt * e, common.force_max_n);
        let o = common.saturate(s, pd + integ_try);
        if !o.saturated || e * state.integ_n < 0.0 {
            state.integ_n = integ_try;
        }
        o.output(0.0)
    }
}
