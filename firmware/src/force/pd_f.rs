//! PD_f: `u = K_p (F_r − F_k) + F_r − K_d,f Q_d F_k + F_ff`, the derivative on the low-pass
//! differentiated elastomer force, `K_d,f = K_d,m N_m / k_r` (the paper's Section "Actuator
//! Force Feedback Control").

use super::{Common, ForceOutput, Sample};
use crate::config::Config;
use crate::filter::{DerivativeCoeffs, DerivativeState};

/// PD_f's configuration: its derivative gain and the differentiator Q_d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PdF {
    kd_f: f32,
    deriv: DerivativeCoeffs,
}

/// PD_f's state: the differentiator's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State {
    deriv: DerivativeState,
}

impl State {
    /// Forgets the differentiator's history.
    pub fn reset(&mut self) {
        self.deriv.reset();
    }
}

impl PdF {
    /// From the configured `K_d,f` and the differentiator's cutoff at the force-loop rate.
    pub fn new(c: &Config) -> Self {
        Self {
            kd_f: c.force.kd_f,
            deriv: DerivativeCoeffs::new(
                c.force.pd_f_derivative_cutoff_hz,
                c.rates.force_loop_hz as f32,
            ),
        }
    }

    /// The normalised derivative gain K_d,f = K_d,m N_m / k_r, s.
    pub fn kd_f(&self) -> f32 {
        self.kd_f
    }

    /// One force-loop step.
    #[inline]
    pub fn step(&self, common: &Common, state: &mut State, s: &Sample) -> ForceOutput {
        let damping = self.kd_f * self.deriv.step(&mut state.deriv, s.f_k);
        let u = common.pd(s, s.f_d, damping);
        common.saturate(s, u).output(0.0)
    }
}
