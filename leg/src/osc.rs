//! Operational-space control of the hip (`docs/paper.md` §7), the paper's law:
//!
//! ```text
//! τ = A J⁻¹ (ẍ_des + K_p e + K_d ė - J̇ q̇) + b + g,   e = x_des - x,  ė = ẋ_des - ẋ
//! ```
//!
//! with hip trajectories that are 2nd-order (quadratic, C¹) uniform B-splines or sinusoids.
//!
//! It is pure math on the leg model of [`crate::model`] (A, b, g, J, J̇). The controller never
//! reads the true plant state: its inputs are the joint positions and velocities decoded from
//! the nodes' telemetry; [`crate::osc_loop`] turns them into screw-force setpoints.

use crate::model::LegModel;
use nalgebra::{Matrix2, Vector2};

/// A hip reference sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HipRef {
    /// Position, m.
    pub pos: Vector2<f64>,
    /// Velocity, m/s.
    pub vel: Vector2<f64>,
    /// Acceleration, m/s².
    pub acc: Vector2<f64>,
}

/// Hip trajectories.
#[derive(Clone, Debug, PartialEq)]
pub enum Trajectory {
    /// Hold a point.
    Hold(Vector2<f64>),
    /// `center + amplitude · sin(2π f t + phase)` per axis (up-down: amplitude in y only).
    Sine {
        /// Centre, m.
        center: Vector2<f64>,
        /// Amplitude per axis, m (half the travel).
        amplitude: Vector2<f64>,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Phase, rad.
        phase_rad: f64,
    },
    /// A uniform quadratic B-spline through control points, `segment_s` per segment; holds the
    /// end point afterwards.
    BSpline {
        /// Control points (at least 3).
        points: Vec<Vector2<f64>>,
        /// Duration of one segment, s.
        segment_s: f64,
    },
    /// Hold `center` for `hold_s`, then `motion` (its time starting at `hold_s`) with its
    /// offset from `center` faded in by a smoothstep over `fade_in_s`, so that the reference's
    /// velocity and acceleration stay continuous at the start: `x = c + s(t) d(t)`,
    /// `v = s' d + s d'`, `a = s'' d + 2 s' d' + s d''` with `d = motion - c`.
    FadeIn {
        /// Held point and centre of the fade, m.
        center: Vector2<f64>,
        /// Hold time before the motion, s.
        hold_s: f64,
        /// Fade-in time of the motion's amplitude, s (> 0).
        fade_in_s: f64,
        /// The motion.
        motion: Box<Trajectory>,
    },
}

impl Trajectory {
    /// The paper's up-down motion: `travel` peak to peak in y around `center`, starting at the
    /// centre moving up.
    pub fn up_down(center: Vector2<f64>, travel_m: f64, freq_hz: f64) -> Self {
        Trajectory::Sine {
            center,
            amplitude: Vector2::new(0.0, 0.5 * travel_m),
            freq_hz,
            phase_rad: 0.0,
        }
    }

    /// Reference at time `t_s`.
    pub fn sample(&self, t_s: f64) -> HipRef {
        match self {
            Trajectory::Hold(p) => HipRef {
                pos: *p,
                ..HipRef::default()
            },
            Trajectory::Sine {
                center,
                amplitude,
                freq_hz,
                phase_rad,
            } => {
                let w = 2.0 * std::f64::consts::PI * freq_hz;
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                HipRef {
                    pos: center + amplitude * s,
                    vel: amplitude * (w * c),
                    acc: amplitude * (-w * w * s),
                }
            }
            Trajectory::BSpline { points, segment_s } => {
                let n_seg = points.len().saturating_sub(2);
                if n_seg == 0 || *segment_s <= 0.0 {
                    return HipRef {
                        pos: points.first().copied().unwrap_or_else(Vector2::zeros),
                        ..HipRef::default()
                    };
                }
                let s = (t_s / segment_s).max(0.0);
                let (i, u) = if s >= n_seg as f64 {
                    (n_seg - 1, 1.0)
                } else {
                    (s.floor() as usize, s - s.floor())
                };
                let (p0, p1, p2) = (points[i], points[i + 1], points[i + 2]);
                let pos =
                    (p0 * (1.0 - u).powi(2) + p1 * (-2.0 * u * u + 2.0 * u + 1.0) + p2 * (u * u))
                        * 0.5;
                let held = s >= n_seg as f64;
                let vel = if held {
                    Vector2::zeros()
                } else {
                    (p0 * (u - 1.0) + p1 * (1.0 - 2.0 * u) + p2 * u) / *segment_s
                };
                let acc = if held {
                    Vector2::zeros()
                } else {
                    (p0 - p1 * 2.0 + p2) / (segment_s * segment_s)
                };
                HipRef { pos, vel, acc }
            }
            Trajectory::FadeIn {
                center,
                hold_s,
                fade_in_s,
                motion,
            } => {
                if t_s < *hold_s {
                    return HipRef {
                        pos: *center,
                        ..HipRef::default()
                    };
                }
                let m = motion.sample(t_s - hold_s);
                let fade = *fade_in_s;
                let x = ((t_s - hold_s) / fade).min(1.0);
                let (s, ds, dds) = if x < 1.0 {
                    (
                        x * x * (3.0 - 2.0 * x),
                        6.0 * x * (1.0 - x) / fade,
                        (6.0 - 12.0 * x) / (fade * fade),
                    )
                } else {
                    (1.0, 0.0, 0.0)
                };
                let d = m.pos - center;
                HipRef {
                    pos: center + d * s,
                    vel: d * ds + m.vel * s,
                    acc: d * dds + m.vel * (2.0 * ds) + m.acc * s,
                }
            }
        }
    }
}

/// Diagonal task-space gains (x, y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscGains {
    /// Stiffness per unit mass, 1/s².
    pub kp: Vector2<f64>,
    /// Damping per unit mass, 1/s.
    pub kd: Vector2<f64>,
}

impl OscGains {
    /// Tracking gains for the up-down motions (chosen: ω = 2π·3 Hz, ζ = 1). With the firmware
    /// in the loop and the velocity lag matched, 4-6 Hz lower the hip error little and heat the
    /// windings more, and 8 Hz oscillates with the 30 Hz velocity filter (docs/sim.md "OSC";
    /// `VLCA_OSC_HZ=<f> cargo run -p vlca-sim --release --example leg_updown`).
    pub fn tracking() -> Self {
        let w = 2.0 * std::f64::consts::PI * 3.0;
        Self {
            kp: Vector2::new(w * w, w * w),
            kd: Vector2::new(2.0 * w, 2.0 * w),
        }
    }

    /// The paper's impedance test: compliant in x (1 Hz), stiff in y (6 Hz), both critically
    /// damped (chosen).
    pub fn compliant_x_stiff_y() -> Self {
        let wx = 2.0 * std::f64::consts::PI * 1.0;
        let wy = 2.0 * std::f64::consts::PI * 6.0;
        Self {
            kp: Vector2::new(wx * wx, wy * wy),
            kd: Vector2::new(2.0 * wx, 2.0 * wy),
        }
    }
}

/// Output of one OSC evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscOutput {
    /// Joint torques, N·m.
    pub tau_nm: Vector2<f64>,
    /// Hip position from the joint sensors, m.
    pub hip: Vector2<f64>,
    /// Tracking error e = x_des - x, m.
    pub error: Vector2<f64>,
}

/// The operational-space controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Osc {
    /// Model used by the controller (may differ from the plant's).
    pub model: LegModel,
    /// Gains.
    pub gains: OscGains,
}

impl Osc {
    /// A controller on `model` with `gains`.
    pub fn new(model: LegModel, gains: OscGains) -> Self {
        Self { model, gains }
    }

    /// Joint torques for sensed `q`, `qd` and reference `r`. A singular Jacobian (knee
    /// straight) gives gravity compensation only.
    pub fn torques(&self, q: Vector2<f64>, qd: Vector2<f64>, r: &HipRef) -> OscOutput {
        self.torques_with_velocity_ref(q, qd, r, r.vel)
    }

    /// [`Self::torques`] with the velocity error taken against `vel_ref` instead of `r.vel`:
    /// when the sensed q̇ comes through low-pass filters, passing the reference velocity
    /// through the same filters compares like with like, so the filters' lag does not turn
    /// into a velocity error of `ẋ·lag` (docs/sim.md "OSC").
    pub fn torques_with_velocity_ref(
        &self,
        q: Vector2<f64>,
        qd: Vector2<f64>,
        r: &HipRef,
        vel_ref: Vector2<f64>,
    ) -> OscOutput {
        let m = &self.model;
        let j = m.jacobian(q);
        let x = m.hip(q);
        let xd = j * qd;
        let e = r.pos - x;
        let ed = vel_ref - xd;
        let xdd = r.acc + self.gains.kp.component_mul(&e) + self.gains.kd.component_mul(&ed)
            - m.jacobian_dot(q, qd) * qd;
        let bg = m.coriolis(q, qd) + m.gravity(q);
        let tau = match j.try_inverse() {
            Some(ji) if j.determinant().abs() > 1e-4 => m.mass_matrix(q) * (ji * xdd) + bg,
            _ => bg,
        };
        OscOutput {
            tau_nm: tau,
            hip: x,
            error: e,
        }
    }
}

/// The task-space inertia Λ = (J A⁻¹ Jᵀ)⁻¹, kg (for reporting the apparent stiffness Λ K_p).
pub fn task_inertia(model: &LegModel, q: Vector2<f64>) -> Option<Matrix2<f64>> {
    let j = model.jacobian(q);
    let ai = model.mass_matrix(q).try_inverse()?;
    (j * ai * j.transpose()).try_inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{LegModel, LegParams};

    #[test]
    fn bspline_is_continuous_and_consistent() {
        let pts = vec![
            Vector2::new(0.0, 0.5),
            Vector2::new(0.0, 0.5),
            Vector2::new(0.0, 0.8),
            Vector2::new(0.0, 0.8),
        ];
        let tr = Trajectory::BSpline {
            points: pts,
            segment_s: 0.2,
        };
        let h = 1e-6;
        for &t in &[0.05, 0.15, 0.25, 0.35] {
            let a = tr.sample(t);
            let fd = (tr.sample(t + h).pos - tr.sample(t - h).pos) / (2.0 * h);
            assert!((fd - a.vel).norm() < 1e-5);
        }
        // C1 at the knot.
        let l = tr.sample(0.2 - 1e-9);
        let r = tr.sample(0.2 + 1e-9);
        assert!((l.pos - r.pos).norm() < 1e-6 && (l.vel - r.vel).norm() < 1e-5);
        assert!((tr.sample(1.0).pos - Vector2::new(0.0, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn osc_on_the_exact_model_tracks_a_sine() {
        let model = LegModel::new(LegParams::default());
        let osc = Osc::new(model, OscGains::tracking());
        let tr = Trajectory::up_down(Vector2::new(0.0, 0.62), 0.3, 1.7);
        let mut q = model.ik(tr.sample(0.0).pos).unwrap();
        let mut qd = Vector2::zeros();
        let dt = 1e-4;
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let out = osc.torques(q, qd, &tr.sample(t));
            if t > 0.5 {
                worst = worst.max(out.error.norm());
            }
            let qdd = model.forward_dynamics(q, qd, out.tau_nm, Vector2::zeros());
            qd += qdd * dt;
            q += qd * dt;
        }
        assert!(worst < 0.01, "{worst}");
    }
}
