//! Disturbance observer on the closed PD_m loop (the paper's "PD_m + DOB").
//!
//! The nominal plant of the DOB is the closed PD_m loop with fixed output (paper, Section
//! "Actuator Force Feedback Control"):
//!
//! `P_c = k_r P_x (K_p+1) / (N + P_x (k_r K_p + K_d,m s N_m))
//!      = k_r (K_p+1) / (M s² + (B + K_d,m N_m) s + k_r (K_p+1))`
//!
//! with `P_x = N/(M s² + B s + k_r)`. With a second-order `Q = ω_q²/(s² + 2ζω_q s + ω_q²)`,
//! `Q P_c⁻¹` is proper (relative degree 0), so it is realised as one biquad by the bilinear
//! transform, and Q as another. Each step:
//!
//! `d̂ = Q P_c⁻¹ F_k − Q F_r'`,  `F_r' = F_d − d̂`,
//!
//! i.e. `F_r' = (F_d − Q P_c⁻¹ F_k)/(1 − Q)` as in the paper. The algebraic loop through Q's
//! direct feed-through `b0` is solved exactly: `F_r' = (F_d − y_p + s1_Q)/(1 − b0)`.
//! Anti-windup: after saturation the Q branch is fed the reference that the saturated command
//! actually corresponds to, so d̂ never integrates an unachievable command.

use crate::config::Config;
use crate::fastmath;
use crate::filter::{BiquadCoeffs, BiquadState, ContinuousBiquad};

/// The observer's design: its two filters and limits, derived from the [`Config`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dob {
    q: BiquadCoeffs,
    q_pinv: BiquadCoeffs,
    inv_one_minus_b0: f32,
    limit_n: f32,
}

/// The observer's state: the two filters' delay elements and the last estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DobState {
    q: BiquadState,
    q_pinv: BiquadState,
    estimate_n: f32,
}

impl DobState {
    /// The last disturbance estimate d̂, N (referred to the PD_m reference).
    pub fn estimate_n(&self) -> f32 {
        self.estimate_n
    }
}

impl Dob {
    /// Designs the observer from the nominal plant and the force gains; `None` if a filter is
    /// degenerate (the config validation prevents that for valid configs).
    pub fn new(c: &Config) -> Option<Self> {
        let rate = c.rates.force_loop_hz as f32;
        let f = &c.force;
        let wq = fastmath::TAU * f.q_cutoff_hz;
        let q = BiquadCoeffs::low_pass(f.q_cutoff_hz, f.q_zeta, rate)?;
        let m = c.drivetrain.reflected_mass_kg;
        let b = c.drivetrain.reflected_damping_ns_per_m + f.kd_m * c.drivetrain.reduction_rad_per_m;
        let k = c.elastomer.stiffness_n_per_m * (f.kp + 1.0);
        // Q P_c^-1 = ω_q² (M s² + B' s + K') / (K' (s² + 2ζω_q s + ω_q²)); scaled by 1/K' so
        // the coefficients stay near 1 in f32.
        let s = wq * wq / k;
        let h = ContinuousBiquad {
            num: [s * k, s * b, s * m],
            den: [wq * wq, 2.0 * f.q_zeta * wq, 1.0],
        };
        let q_pinv = BiquadCoeffs::bilinear(&h, rate, f.q_cutoff_hz)?;
        let b0 = q.b[0];
        if !(b0 < 0.99) {
            return None;
        }
        Some(Self {
            q,
            q_pinv,
            inv_one_minus_b0: 1.0 / (1.0 - b0),
            limit_n: f.force_max_n,
        })
    }

    /// Advances `Q P_c⁻¹` with the new measurement and returns the modified reference F_r'.
    #[inline]
    pub fn reference(&self, s: &mut DobState, f_d_n: f32, f_k_n: f32) -> f32 {
        let y = self.q_pinv.step(&mut s.q_pinv, f_k_n);
        let unclamped = (f_d_n - y + s.q.pending()) * self.inv_one_minus_b0;
        // d̂ = y − Q F_r'; limit it to the force range.
        let d_hat = y - self.q.peek(&s.q, unclamped);
        let d_hat = fastmath::clamp_sym(d_hat, self.limit_n);
        s.estimate_n = d_hat;
        f_d_n - d_hat
    }

    /// Feeds Q with the reference the (possibly saturated) command corresponds to.
    #[inline]
    pub fn commit(&self, s: &mut DobState, effective_reference_n: f32) {
        let x = fastmath::clamp_sym(effective_reference_n, 4.0 * self.limit_n);
        self.q.step(&mut s.q, x);
    }

    /// Bumpless start at a steady force `f_n` with zero disturbance estimate.
    pub fn settle(&self, s: &mut DobState, f_n: f32) {
        self.q.settle(&mut s.q, f_n);
        self.q_pinv.settle(&mut s.q_pinv, f_n);
        s.estimate_n = 0.0;
    }

    /// The designed filters `(Q, Q P_c⁻¹)`, for analysis and tests.
    pub fn filters(&self) -> (BiquadCoeffs, BiquadCoeffs) {
        (self.q, self.q_pinv)
    }
}
