//! The host's OSC loop, once for every caller: each force-loop cycle it takes the joint
//! positions and velocities the nodes reported, filters the velocity, samples the hip
//! trajectory, evaluates the [`Osc`] law and turns the joint torques into screw-force setpoints
//! through the moment arms at the sensed angles.
//!
//! The simulator's `LegSim` runs it on the telemetry frames it taps from its bus, `vlca demo`
//! on the telemetry it receives over a transport; both send the [`OscCommand::force_n`] as
//! `ForceSetpoint` frames. Configuration ([`OscLoop`]) is apart from state ([`OscLoopState`]),
//! as in docs/style.md §3: a new trajectory replaces the configuration and restarts the
//! reference, while the velocity filter keeps its state because the joints keep moving.
//!
//! **Why the filters** (docs/sim.md "OSC"). The nodes' joint velocity is a low-pass derivative
//! of a 14-bit encoder; fed straight into the D term it makes the force commands jump by
//! hundreds of newtons from one cycle to the next and heats the windings. The loop low-passes
//! it once more ([`OscLoop::velocity_filter_hz`]) and passes the reference velocity through the
//! same filters (the nodes' and its own) so that their lag does not become a velocity error of
//! `ẋ·lag` ([`OscLoop::match_velocity_lag`]).
//!
//! ```
//! use nalgebra::Vector2;
//! use vlca_leg::model::{LegModel, LegParams, Linkage};
//! use vlca_leg::osc::{OscGains, Trajectory};
//! use vlca_leg::osc_loop::{OscLoop, OscLoopState};
//!
//! let model = LegModel::new(LegParams::default());
//! let hip = Vector2::new(-0.18, 0.62);
//! let osc = OscLoop::new(
//!     model,
//!     [Linkage::ankle(), Linkage::knee()],
//!     Trajectory::Hold(hip),
//!     OscGains::tracking(),
//!     1000.0,
//!     [50.0, 50.0],
//! );
//! let mut state = OscLoopState::default();
//! let q = model.ik(hip).unwrap();
//! let cmd = osc.step(&mut state, 0.0, q, Vector2::zeros());
//! // At rest on the reference the command holds gravity: both screws push.
//! assert!(cmd.error.norm() < 1e-9 && cmd.force_n.iter().all(|f| f.abs() > 10.0));
//! ```

use crate::model::{LegModel, Linkage};
use crate::osc::{HipRef, Osc, OscGains, Trajectory};
use nalgebra::Vector2;

/// Largest screw force the host commands by default, N (the actuator's peak force 5900 N,
/// `docs/paper.md` §4).
pub const FORCE_LIMIT_N: f64 = 5900.0;

/// Default cutoff of the host's low-pass on the reported joint velocity, Hz. Chosen: without it
/// the loop oscillates, with 50 Hz the encoder noise heats the windings; 5 ms of lag on the
/// 1.7 Hz motion, matched by [`OscLoop::match_velocity_lag`] (`leg_updown`, docs/sim.md "OSC").
pub const VELOCITY_FILTER_HZ: f64 = 30.0;

/// Below this moment arm, m, a joint gets no force command (the linkage is at a dead point
/// and `τ / r` means nothing). The moment-arm tables keep |r| ≥ 5 mm, far above it.
const MIN_ARM_M: f64 = 1e-4;

/// Configuration of the OSC loop.
#[derive(Clone, Debug, PartialEq)]
pub struct OscLoop {
    /// Controller (its model may differ from the plant).
    pub osc: Osc,
    /// Hip trajectory, time measured from the first cycle after [`OscLoopState::restart`].
    pub trajectory: Trajectory,
    /// Linkages (ankle, knee) that turn joint torques into screw forces.
    pub linkages: [Linkage; 2],
    /// Rate at which [`OscLoop::step`] is called, Hz (the nodes' force-loop rate).
    pub rate_hz: f64,
    /// Cutoffs of the nodes' own joint-velocity low-pass filters (ankle, knee), Hz.
    pub node_velocity_cutoff_hz: [f64; 2],
    /// Largest screw force the host commands, N.
    pub force_limit_n: f64,
    /// Cutoff of a first-order low-pass on the reported joint velocity used by the OSC, Hz
    /// (`None` = the telemetry velocity as is).
    pub velocity_filter_hz: Option<f64>,
    /// Pass the reference velocity through the same low-pass filters as the sensed velocity
    /// (the nodes' joint-velocity filter and `velocity_filter_hz`) before the velocity error.
    pub match_velocity_lag: bool,
}

/// State of the OSC loop: the trajectory's start time and the filters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OscLoopState {
    t0_s: Option<f64>,
    qd_filtered: Vector2<f64>,
    /// Reference velocity through the nodes' filter, then through the host's.
    ref_vel_filtered: [Option<Vector2<f64>>; 2],
}

impl OscLoopState {
    /// Starts a new trajectory: its time restarts at the next cycle and the reference filters
    /// start from the reference. The joint-velocity filter keeps its state.
    pub fn restart(&mut self) {
        self.t0_s = None;
        self.ref_vel_filtered = [None; 2];
    }
}

/// One cycle's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscCommand {
    /// Screw-force setpoints (ankle, knee), N, within the force limit.
    pub force_n: [f64; 2],
    /// Joint torques the OSC asked for, N·m.
    pub tau_nm: Vector2<f64>,
    /// The hip reference of this cycle.
    pub reference: HipRef,
    /// Hip position from the reported joint angles, m.
    pub hip: Vector2<f64>,
    /// Tracking error `x_ref - x`, m.
    pub error: Vector2<f64>,
}

impl OscLoop {
    /// A loop on `model` and `linkages` with `trajectory` and `gains`, called at `rate_hz` on
    /// nodes whose joint-velocity filters have the cutoffs `node_velocity_cutoff_hz`; with the
    /// [`FORCE_LIMIT_N`] force limit, the [`VELOCITY_FILTER_HZ`] low-pass and the reference
    /// velocity lag matched (chosen: `leg_updown`, docs/sim.md "OSC").
    pub fn new(
        model: LegModel,
        linkages: [Linkage; 2],
        trajectory: Trajectory,
        gains: OscGains,
        rate_hz: f64,
        node_velocity_cutoff_hz: [f64; 2],
    ) -> Self {
        Self {
            osc: Osc::new(model, gains),
            trajectory,
            linkages,
            rate_hz,
            node_velocity_cutoff_hz,
            force_limit_n: FORCE_LIMIT_N,
            velocity_filter_hz: Some(VELOCITY_FILTER_HZ),
            match_velocity_lag: true,
        }
    }

    /// One cycle at time `t_s` with the reported joint angles `q` and velocities `qd`.
    pub fn step(
        &self,
        state: &mut OscLoopState,
        t_s: f64,
        q: Vector2<f64>,
        qd: Vector2<f64>,
    ) -> OscCommand {
        let t0 = *state.t0_s.get_or_insert(t_s);
        let r = self.trajectory.sample(t_s - t0);
        let mut qd = qd;
        let dt = 1.0 / self.rate_hz;
        let alpha = |fc: f64| 1.0 - (-2.0 * std::f64::consts::PI * fc * dt).exp();
        if let Some(fc) = self.velocity_filter_hz {
            state.qd_filtered += (qd - state.qd_filtered) * alpha(fc);
            qd = state.qd_filtered;
        }
        let vel_ref = if self.match_velocity_lag {
            // The nodes filter each joint; at the hip the same first-order filter applies to
            // J q̇ up to the slow change of J over the filter's few milliseconds.
            let cut = self.node_velocity_cutoff_hz;
            let a_node = alpha(0.5 * (cut[0] + cut[1]));
            let v1 = match state.ref_vel_filtered[0] {
                Some(v) => v + (r.vel - v) * a_node,
                None => r.vel,
            };
            let v2 = match (state.ref_vel_filtered[1], self.velocity_filter_hz) {
                (Some(v), Some(fc)) => v + (v1 - v) * alpha(fc),
                _ => v1,
            };
            state.ref_vel_filtered = [Some(v1), Some(v2)];
            v2
        } else {
            r.vel
        };
        let out = self.osc.torques_with_velocity_ref(q, qd, &r, vel_ref);
        let limit = self.force_limit_n;
        let force_n = [0, 1].map(|i| {
            let arm = self.linkages[i].moment_arm_m(q[i]);
            if arm.abs() > MIN_ARM_M {
                (out.tau_nm[i] / arm).clamp(-limit, limit)
            } else {
                0.0
            }
        });
        OscCommand {
            force_n,
            tau_nm: out.tau_nm,
            reference: r,
            hip: out.hip,
            error: out.error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::LegParams;

    fn loop_on(trajectory: Trajectory) -> (LegModel, OscLoop) {
        let model = LegModel::new(LegParams::default());
        let l = OscLoop::new(
            model,
            [Linkage::ankle(), Linkage::knee()],
            trajectory,
            OscGains::tracking(),
            1000.0,
            [50.0, 50.0],
        );
        (model, l)
    }

    #[test]
    fn velocity_noise_is_filtered_out_of_the_force_command() {
        // Alternating ±0.5 rad/s on the reported velocity (encoder quantisation through the
        // nodes' derivative): with the 30 Hz low-pass the command moves far less than without.
        let hip = Vector2::new(-0.18, 0.62);
        let (model, filtered) = loop_on(Trajectory::Hold(hip));
        let raw = OscLoop {
            velocity_filter_hz: None,
            ..filtered.clone()
        };
        let q = model.ik(hip).unwrap_or_default();
        let spread = |l: &OscLoop| {
            let mut s = OscLoopState::default();
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for k in 0..200 {
                let v = if k % 2 == 0 { 0.5 } else { -0.5 };
                let c = l.step(&mut s, k as f64 * 1e-3, q, Vector2::new(v, -v));
                if k > 100 {
                    lo = lo.min(c.force_n[1]);
                    hi = hi.max(c.force_n[1]);
                }
            }
            hi - lo
        };
        let (f, r) = (spread(&filtered), spread(&raw));
        assert!(r > 100.0 && f < 0.2 * r, "filtered {f} N, raw {r} N");
    }

    #[test]
    fn trajectory_time_restarts_and_forces_stay_within_the_limit() {
        let c = Vector2::new(-0.18, 0.62);
        let (model, mut l) = loop_on(Trajectory::up_down(c, 0.3, 1.7));
        l.force_limit_n = 100.0;
        let mut s = OscLoopState::default();
        let q = model.ik(c).unwrap_or_default();
        let a = l.step(&mut s, 5.0, q, Vector2::zeros());
        assert_eq!(a.reference.pos, c, "time starts at the first cycle");
        let b = l.step(&mut s, 5.1, q, Vector2::zeros());
        assert!(b.reference.pos[1] > c[1] + 0.1);
        assert!(b.force_n.iter().all(|f| f.abs() <= 100.0));
        s.restart();
        assert_eq!(l.step(&mut s, 9.0, q, Vector2::zeros()).reference.pos, c);
    }

    #[test]
    fn fade_in_is_smooth_and_consistent() {
        let c = Vector2::new(-0.18, 0.62);
        let tr = Trajectory::FadeIn {
            center: c,
            hold_s: 0.5,
            fade_in_s: 0.6,
            motion: Box::new(Trajectory::up_down(c, 0.3, 1.7)),
        };
        assert_eq!(tr.sample(0.2).pos, c);
        let h = 1e-6;
        for &t in &[0.6, 0.8, 1.05, 1.3, 2.0] {
            let r = tr.sample(t);
            let v = (tr.sample(t + h).pos - tr.sample(t - h).pos) / (2.0 * h);
            let a = (tr.sample(t + h).vel - tr.sample(t - h).vel) / (2.0 * h);
            assert!((v - r.vel).norm() < 1e-5, "t {t}: {v} vs {}", r.vel);
            assert!((a - r.acc).norm() < 1e-3, "t {t}: {a} vs {}", r.acc);
        }
        // After the fade the motion is the plain one, shifted by the hold.
        let plain = Trajectory::up_down(c, 0.3, 1.7).sample(1.5);
        assert!((tr.sample(2.0).pos - plain.pos).norm() < 1e-12);
    }
}
