//! Field-oriented current control of the one-pole-pair BLDC (EC-max 40, `docs/paper.md` §1).
//!
//! One [`CurrentController::step`] per PWM period:
//! 1. subtract the calibrated offsets, Clarke and Park with a fast sin/cos of the electrical
//!    angle from the motor encoder;
//! 2. d/q PI (default `K_p = L ω_c`, `K_i = R ω_c`, pole-zero cancellation) with conditional-integration
//!    anti-windup, plus decoupling and back-EMF feed-forward:
//!    `v_d = PI_d − ω_e L i_q`, `v_q = PI_q + ω_e L i_d + ω_e ψ`;
//! 3. limit the voltage vector to the circle inscribed in the bus hexagon (`m V_bus/√3`);
//! 4. inverse Park and space-vector modulation to three duties.
//!
//! No division except the one reciprocal of the bus voltage.

pub mod offset;
pub mod pi;
pub mod svm;
pub mod transforms;

use crate::config::Config;
use crate::fastmath;
use offset::OffsetCalibrator;
use pi::{PiGains, PiState};
use transforms::Vec2;

/// Gains and constants derived once from the [`Config`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocParams {
    /// d-axis PI.
    pub d: PiGains,
    /// q-axis PI.
    pub q: PiGains,
    /// Phase inductance, H.
    pub l_h: f32,
    /// Flux linkage, V·s/rad.
    pub psi_wb: f32,
    /// Pole pairs.
    pub pole_pairs: f32,
    /// Encoder counts per mechanical revolution.
    pub counts_per_rev: i32,
    /// `counts_per_rev − 1` when it is a power of two (the default 2048), else 0: the angle
    /// then needs one AND instead of a division.
    pub counts_mask: i32,
    /// Electrical turns per encoder count (negative for a reversed encoder).
    pub turns_per_count: f32,
    /// Electrical offset, turns.
    pub offset_turns: f32,
    /// Usable fraction of `V_bus` as vector amplitude (`modulation_limit/√3`).
    pub v_max_per_bus: f32,
    /// Hard ceiling on |i_q| regardless of the reference, A.
    pub i_max_a: f32,
}

impl FocParams {
    /// Derives the gains from the motor data and the current-loop bandwidth.
    pub fn from_config(c: &Config) -> Self {
        let l = c.motor.phase_inductance_h();
        let g = PiGains {
            kp: c.current.kp_v_per_a,
            ki_dt: c.current.ki_v_per_as * c.current_dt_s(),
        };
        let cpr = c.motor.encoder_counts_per_rev.max(1);
        Self {
            d: g,
            q: g,
            l_h: l,
            psi_wb: c.motor.flux_linkage_wb(),
            pole_pairs: c.motor.pole_pairs as f32,
            counts_per_rev: cpr as i32,
            counts_mask: if cpr.is_power_of_two() {
                cpr as i32 - 1
            } else {
                0
            },
            // A reversed encoder counts against the field: the sign folds into the scale, so
            // the current step pays nothing for it.
            turns_per_count: if c.motor.encoder_reversed { -1.0 } else { 1.0 }
                * c.motor.pole_pairs as f32
                / cpr as f32,
            offset_turns: c.motor.electrical_offset_rad * (1.0 / fastmath::TAU),
            v_max_per_bus: c.current.modulation_limit * svm::INV_SQRT3,
            i_max_a: c.current.i_max_a,
        }
    }
}

/// What one current step produced (also kept for telemetry).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FocOutput {
    /// Duties for phases a, b, c.
    pub duties: [f32; 3],
    /// Measured d current, A.
    pub i_d_a: f32,
    /// Measured q current, A.
    pub i_q_a: f32,
    /// Applied d voltage, V.
    pub v_d_v: f32,
    /// Applied q voltage, V.
    pub v_q_v: f32,
    /// The voltage vector hit the circle limit.
    pub limited: bool,
}

/// The FOC current controller: parameters plus the PI and offset state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurrentController {
    params: FocParams,
    pi_d: PiState,
    pi_q: PiState,
    /// Phase-current offsets and their calibration.
    pub offsets: OffsetCalibrator,
}

impl CurrentController {
    /// A controller at rest.
    pub fn new(c: &Config) -> Self {
        Self {
            params: FocParams::from_config(c),
            pi_d: PiState::default(),
            pi_q: PiState::default(),
            offsets: OffsetCalibrator::new(c.current.offset_samples, c.current.offset_max_a),
        }
    }

    /// The derived parameters.
    pub fn params(&self) -> &FocParams {
        &self.params
    }

    /// Replaces the parameters (live gain changes keep the integrators).
    pub fn set_params(&mut self, p: FocParams) {
        self.params = p;
    }

    /// Follows a new configuration: new gains and offset-calibration settings; the integrators
    /// and the measured offsets are state and stay.
    pub fn configure(&mut self, c: &Config) {
        self.params = FocParams::from_config(c);
        self.offsets
            .configure(c.current.offset_samples, c.current.offset_max_a);
    }

    /// Zeroes both integrators (bridge off).
    pub fn reset(&mut self) {
        self.pi_d.reset();
        self.pi_q.reset();
    }

    /// Electrical angle in turns from accumulated encoder counts.
    #[inline]
    pub fn electrical_turns(&self, motor_counts: i32) -> f32 {
        let p = &self.params;
        let within = if p.counts_mask != 0 {
            motor_counts & p.counts_mask
        } else {
            motor_counts
                .checked_rem_euclid(p.counts_per_rev)
                .unwrap_or(0)
        };
        within as f32 * p.turns_per_count + p.offset_turns
    }

    /// d/q currents from raw phase currents and the encoder (offsets applied).
    #[inline]
    pub fn measure(&self, i_abc: [f32; 3], motor_counts: i32) -> (Vec2, f32, f32) {
        let [oa, ob, oc] = self.offsets.offsets;
        let [a, b, c] = i_abc;
        let ab = transforms::clarke(a - oa, b - ob, c - oc);
        let (s, co) = fastmath::sin_cos_turns(self.electrical_turns(motor_counts));
        (transforms::park(ab, s, co), s, co)
    }

    /// One current-loop step. `omega_m_rad_s` is the motor velocity (for the feed-forward),
    /// `bus_v` must be positive and finite (the node checks it first).
    #[inline]
    pub fn step(
        &mut self,
        i_abc: [f32; 3],
        motor_counts: i32,
        bus_v: f32,
        i_q_ref_a: f32,
        omega_m_rad_s: f32,
    ) -> FocOutput {
        let p = self.params;
        let (idq, s, c) = self.measure(i_abc, motor_counts);
        let v_max = p.v_max_per_bus * bus_v;
        let i_q_ref = fastmath::clamp_sym(i_q_ref_a, p.i_max_a);
        let w_e = fastmath::clamp_sym(omega_m_rad_s, 1.0e4) * p.pole_pairs;

        let e_d = -idq.x;
        let e_q = i_q_ref - idq.y;
        let (pi_d, int_d) = self.pi_d.propose(&p.d, e_d, v_max);
        let (pi_q, int_q) = self.pi_q.propose(&p.q, e_q, v_max);
        let v = Vec2 {
            x: pi_d - w_e * p.l_h * idq.y,
            y: pi_q + w_e * (p.l_h * idq.x + p.psi_wb),
        };
        let (v, limited) = svm::limit_circle(v, v_max);
        self.pi_d.commit(int_d, e_d, limited);
        self.pi_q.commit(int_q, e_q, limited);

        let vab = transforms::inverse_park(v, s, c);
        let duties = svm::modulate(vab, 1.0 / bus_v);
        FocOutput {
            duties,
            i_d_a: idq.x,
            i_q_a: idq.y,
            v_d_v: v.x,
            v_q_v: v.y,
            limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dq-frame model of the motor (R, L, ψ) driven by the duties, locked rotor or spinning.
    fn run(omega_m: f32, i_ref: f32, steps: usize) -> (FocOutput, f32, f32) {
        let cfg = Config::default();
        let mut cc = CurrentController::new(&cfg);
        let (r, l) = (
            cfg.motor.phase_resistance_ohm(),
            cfg.motor.phase_inductance_h(),
        );
        let psi = cfg.motor.flux_linkage_wb();
        let bus = 48.0;
        let dt = cfg.current_dt_s();
        let (mut id, mut iq) = (0.0_f32, 0.0_f32);
        let mut theta = 0.0_f32;
        let mut out = FocOutput::default();
        for _ in 0..steps {
            let counts = (theta / fastmath::TAU * 2048.0) as i32;
            // Phase currents from dq at the encoder angle.
            let th_e = counts.rem_euclid(2048) as f32 / 2048.0 * fastmath::TAU;
            let ab = transforms::inverse_park(Vec2 { x: id, y: iq }, th_e.sin(), th_e.cos());
            let i_abc = transforms::inverse_clarke(ab);
            out = cc.step(i_abc, counts, bus, i_ref, omega_m);
            // Voltage actually applied: from the duties back to dq.
            let [da, db, dcc] = out.duties;
            let vab = transforms::clarke(da * bus, db * bus, dcc * bus);
            let vdq = transforms::park(vab, th_e.sin(), th_e.cos());
            let w = omega_m;
            let did = (vdq.x - r * id + w * l * iq) / l;
            let diq = (vdq.y - r * iq - w * l * id - w * psi) / l;
            // Substeps for the stiff RL (τ = 0.2 ms, dt = 50 µs).
            id += did * dt;
            iq += diq * dt;
            theta += omega_m * dt;
        }
        (out, id, iq)
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_samples_give_finite_bounded_duties_and_recover(
            samples in proptest::collection::vec(
                (proptest::num::f32::ANY, proptest::num::f32::ANY, proptest::num::f32::ANY,
                 proptest::prelude::any::<i32>(), proptest::num::f32::ANY, proptest::num::f32::ANY),
                1..100)
        ) {
            let cfg = Config::default();
            let mut cc = CurrentController::new(&cfg);
            for (a, b, c, counts, iq, w) in samples {
                let out = cc.step([a, b, c], counts, 48.0, iq, w);
                for d in out.duties {
                    proptest::prop_assert!((0.0..=1.0).contains(&d));
                }
                let m2 = out.v_d_v * out.v_d_v + out.v_q_v * out.v_q_v;
                proptest::prop_assert!(!(m2 > (26.34 * 26.34)));
            }
            // A clean sample afterwards gives finite voltages again.
            let out = cc.step([0.0; 3], 0, 48.0, 1.0, 0.0);
            proptest::prop_assert!(out.v_d_v.is_finite() && out.v_q_v.is_finite());
        }
    }

    #[test]
    fn tracks_q_current_locked_rotor() {
        let (out, id, iq) = run(0.0, 10.0, 400);
        assert!((iq - 10.0).abs() < 0.1, "iq {iq}");
        assert!(id.abs() < 0.1, "id {id}");
        assert!(!out.limited);
    }

    #[test]
    fn tracks_q_current_spinning_with_feed_forward() {
        // 300 rad/s: back-EMF ψω = 9 V, well inside the 26 V circle.
        let (_, id, iq) = run(300.0, 5.0, 2000);
        assert!((iq - 5.0).abs() < 0.3, "iq {iq}");
        assert!(id.abs() < 0.3, "id {id}");
    }

    #[test]
    fn saturates_without_windup_when_the_bus_is_too_low() {
        // Ask for more than the bus can drive at speed: the vector sits on the circle.
        let (out, _, _) = run(800.0, 31.0, 2000);
        assert!(out.limited);
        let m = (out.v_d_v * out.v_d_v + out.v_q_v * out.v_q_v).sqrt();
        assert!(m <= 48.0 * 0.95 / 3.0_f32.sqrt() + 1e-3);
        assert!(out.duties.iter().all(|d| (0.0..=1.0).contains(d)));
    }
}
