//! PD_m + DOB: PD_m with the reference F_r replaced by the disturbance observer's F_r'
//! ([`super::dob`]). Without a valid observer design it runs as PD_m.

use super::dob::{Dob, DobState};
use super::pd_m::PdM;
use super::{Common, ForceOutput, Sample};
use crate::config::Config;
use crate::fastmath;

/// PD_m + DOB's configuration: PD_m and the observer's design.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PdMDob {
    pd: PdM,
    dob: Option<Dob>,
    inv_kp1: f32,
}

/// PD_m + DOB's state: the observer's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State {
    dob: DobState,
}

impl PdMDob {
    /// From the configured gains and the nominal plant.
    pub fn new(c: &Config) -> Self {
        Self {
            pd: PdM::new(c),
            dob: Dob::new(c),
            inv_kp1: 1.0 / (c.force.kp + 1.0),
        }
    }

    /// The observer's design (`None`: degenerate, the controller runs as PD_m).
    pub fn dob(&self) -> Option<&Dob> {
        self.dob.as_ref()
    }

    /// Bumpless start at a steady force `present_force_n`, with zero disturbance estimate.
    pub fn settle(&self, state: &mut State, present_force_n: f32) {
        if let Some(d) = &self.dob {
            d.settle(&mut state.dob, fastmath::finite_or(present_force_n, 0.0));
        }
    }

    /// One force-loop step.
    #[inline]
    pub fn step(&self, common: &Common, state: &mut State, s: &Sample) -> ForceOutput {
        let Some(d) = &self.dob else {
            return self.pd.step(common, s);
        };
        let damping = self.pd.damping_n(s);
        let f_r = d.reference(&mut state.dob, s.f_d, s.f_k);
        let o = common.saturate(s, common.pd(s, f_r, damping));
        // The reference that the applied command corresponds to under PD_m.
        let f_eff = (o.u_sat - s.ff + common.kp * s.f_k + damping) * self.inv_kp1;
        d.commit(&mut state.dob, f_eff);
        o.output(state.dob.estimate_n())
    }
}
