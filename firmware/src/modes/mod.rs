//! Control modes above the current loop: current, force, joint position, motor position and
//! joint impedance, and the moment-arm map.
//!
//! - Joint position (the paper's "joint encoder for position, motor quadrature encoder for
//!   velocity"): `τ = K_q (q_d − q) + D_q (q̇_d − q̇_m) + τ_ff`, with `q̇_m = ω_m / (N_m r(q))`,
//!   then `i_q = τ / (r(q) N)`.
//! - Motor position: `i_q = K_p (θ_d − θ_m) + K_d (ω_d − ω_m) + i_ff` (gains in A/rad and
//!   A·s/rad, the protocol's units).
//! - Joint impedance, on the force loop: `τ = K (q_d − q) + D (q̇_d − q̇) + τ_ff` with `q̇` the
//!   low-pass differentiated joint encoder (`docs/paper.md` §7), force reference `F_r = τ / r(q)`.

pub mod moment_arm;

use crate::config::Config;
use crate::fastmath;
use moment_arm::MomentArmMap;

/// A setpoint, as decoded from a command frame (SI units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Setpoint {
    /// No setpoint: zero current.
    #[default]
    Idle,
    /// q-axis current.
    Current {
        /// i_q, A.
        i_q_a: f32,
    },
    /// Elastomer force through the selected force controller.
    Force {
        /// F_r, N.
        force_n: f32,
        /// Motor-force feed-forward, N.
        feed_forward_n: f32,
    },
    /// Joint position with motor-velocity damping.
    JointPosition {
        /// q_d, rad.
        pos_rad: f32,
        /// q̇_d, rad/s.
        vel_rad_s: f32,
        /// τ_ff, N·m.
        torque_ff_nm: f32,
    },
    /// Motor position.
    MotorPosition {
        /// θ_d, rad.
        pos_rad: f32,
        /// ω_d, rad/s.
        vel_rad_s: f32,
        /// Current feed-forward, A.
        current_ff_a: f32,
    },
    /// Joint impedance on the force loop.
    JointImpedance {
        /// K, N·m/rad.
        stiffness_nm_per_rad: f32,
        /// D, N·m·s/rad.
        damping_nms_per_rad: f32,
        /// q_d, rad.
        pos_rad: f32,
        /// q̇_d, rad/s.
        vel_rad_s: f32,
        /// τ_ff, N·m.
        torque_ff_nm: f32,
    },
}

impl Setpoint {
    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        match *self {
            Setpoint::Idle => true,
            Setpoint::Current { i_q_a } => i_q_a.is_finite(),
            Setpoint::Force {
                force_n,
                feed_forward_n,
            } => force_n.is_finite() && feed_forward_n.is_finite(),
            Setpoint::JointPosition {
                pos_rad,
                vel_rad_s,
                torque_ff_nm,
            } => pos_rad.is_finite() && vel_rad_s.is_finite() && torque_ff_nm.is_finite(),
            Setpoint::MotorPosition {
                pos_rad,
                vel_rad_s,
                current_ff_a,
            } => pos_rad.is_finite() && vel_rad_s.is_finite() && current_ff_a.is_finite(),
            Setpoint::JointImpedance {
                stiffness_nm_per_rad,
                damping_nms_per_rad,
                pos_rad,
                vel_rad_s,
                torque_ff_nm,
            } => {
                stiffness_nm_per_rad.is_finite()
                    && damping_nms_per_rad.is_finite()
                    && pos_rad.is_finite()
                    && vel_rad_s.is_finite()
                    && torque_ff_nm.is_finite()
            }
        }
    }
}

/// What the mode asks of the layer below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Demand {
    /// A q-axis current directly, A.
    Current(f32),
    /// An elastomer force reference and motor-force feed-forward for the force loop, N.
    Force {
        /// F_r, N.
        reference_n: f32,
        /// Feed-forward, N.
        feed_forward_n: f32,
    },
}

/// Measured joint-side state for one force step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointState {
    /// Joint angle q, rad.
    pub q_rad: f32,
    /// Joint velocity from the joint encoder, rad/s.
    pub qd_joint_rad_s: f32,
    /// Motor angle θ_m, rad.
    pub motor_rad: f32,
    /// Motor velocity ω_m, rad/s.
    pub motor_rad_s: f32,
    /// Moment arm r(q) at `q_rad`, m (looked up once per step by the caller, see
    /// [`Modes::moment_arm`]).
    pub arm_m: f32,
}

/// Gains and constants of the modes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Modes {
    arm: MomentArmMap,
    joint_kp: f32,
    joint_kd: f32,
    motor_kp: f32,
    motor_kd: f32,
    inv_n: f32,
    inv_nm: f32,
    force_max: f32,
}

impl Modes {
    /// From the configuration.
    pub fn new(c: &Config) -> Self {
        Self {
            arm: MomentArmMap::new(&c.joint.moment_arm),
            joint_kp: c.joint.position_kp_nm_per_rad,
            joint_kd: c.joint.position_kd_nms_per_rad,
            motor_kp: c.motor_position.kp_a_per_rad,
            motor_kd: c.motor_position.kd_as_per_rad,
            inv_n: 1.0 / c.force_per_amp(),
            inv_nm: 1.0 / c.drivetrain.reduction_rad_per_m,
            force_max: c.force.force_max_n,
        }
    }

    /// The moment-arm map.
    pub fn moment_arm(&self) -> &MomentArmMap {
        &self.arm
    }

    /// Joint velocity implied by the motor velocity, `ω_m / (N_m r(q))` (elastomer rate
    /// neglected), rad/s.
    #[inline]
    pub fn joint_velocity_from_motor(&self, j: &JointState) -> f32 {
        j.motor_rad_s * self.inv_nm / j.arm_m
    }

    /// The demand of a setpoint in the present state (`j.arm_m` must be r(q); a zero or
    /// non-finite arm is replaced by the table value).
    pub fn demand(&self, sp: &Setpoint, j: &JointState) -> Demand {
        let mut j = *j;
        if !(j.arm_m.abs() >= 0.005) {
            j.arm_m = self.arm.arm_m(j.q_rad);
        }
        let j = &j;
        let r = j.arm_m;
        let inv_r = 1.0 / r;
        match *sp {
            Setpoint::Idle => Demand::Current(0.0),
            Setpoint::Current { i_q_a } => Demand::Current(i_q_a),
            Setpoint::Force {
                force_n,
                feed_forward_n,
            } => Demand::Force {
                reference_n: fastmath::clamp_sym(force_n, self.force_max),
                feed_forward_n: fastmath::clamp_sym(feed_forward_n, self.force_max),
            },
            Setpoint::JointPosition {
                pos_rad,
                vel_rad_s,
                torque_ff_nm,
            } => {
                let qd_m = self.joint_velocity_from_motor(j);
                let tau = self.joint_kp * (pos_rad - j.q_rad)
                    + self.joint_kd * (vel_rad_s - qd_m)
                    + torque_ff_nm;
                let f = fastmath::clamp_sym(tau * inv_r, self.force_max);
                Demand::Current(f * self.inv_n)
            }
            Setpoint::MotorPosition {
                pos_rad,
                vel_rad_s,
                current_ff_a,
            } => Demand::Current(
                self.motor_kp * (pos_rad - j.motor_rad)
                    + self.motor_kd * (vel_rad_s - j.motor_rad_s)
                    + current_ff_a,
            ),
            Setpoint::JointImpedance {
                stiffness_nm_per_rad,
                damping_nms_per_rad,
                pos_rad,
                vel_rad_s,
                torque_ff_nm,
            } => {
                let tau = stiffness_nm_per_rad * (pos_rad - j.q_rad)
                    + damping_nms_per_rad * (vel_rad_s - j.qd_joint_rad_s)
                    + torque_ff_nm;
                Demand::Force {
                    reference_n: fastmath::clamp_sym(tau * inv_r, self.force_max),
                    feed_forward_n: 0.0,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn modes() -> (Config, Modes) {
        let c = Config::default();
        let m = Modes::new(&c);
        (c, m)
    }

    #[test]
    fn joint_position_is_pd_through_the_moment_arm() {
        let (c, m) = modes();
        let j = JointState {
            q_rad: 0.1,
            arm_m: 0.0458,
            ..JointState::default()
        };
        let d = m.demand(
            &Setpoint::JointPosition {
                pos_rad: 0.2,
                vel_rad_s: 0.0,
                torque_ff_nm: 5.0,
            },
            &j,
        );
        let tau = 300.0 * 0.1 + 5.0;
        let want = tau / 0.0458 / c.force_per_amp();
        match d {
            Demand::Current(i) => assert!((i - want).abs() < 1e-3, "{i} vs {want}"),
            other => panic!("{other:?}"),
        }
        // Motor moving at 1 rad/s of joint speed is damped.
        let j = JointState {
            q_rad: 0.2,
            motor_rad_s: 3316.0 * 0.0458,
            arm_m: 0.0458,
            ..JointState::default()
        };
        let d = m.demand(
            &Setpoint::JointPosition {
                pos_rad: 0.2,
                vel_rad_s: 0.0,
                torque_ff_nm: 0.0,
            },
            &j,
        );
        let want = -20.0 / 0.0458 / c.force_per_amp();
        assert!(matches!(d, Demand::Current(i) if (i - want).abs() < 1e-3));
    }

    #[test]
    fn impedance_feeds_the_force_loop_and_motor_position_the_current() {
        let (c, m) = modes();
        let j = JointState {
            q_rad: 0.0,
            qd_joint_rad_s: 1.0,
            motor_rad: 10.0,
            motor_rad_s: 0.0,
            arm_m: 0.0,
        };
        let d = m.demand(
            &Setpoint::JointImpedance {
                stiffness_nm_per_rad: 100.0,
                damping_nms_per_rad: 2.0,
                pos_rad: 0.5,
                vel_rad_s: 0.0,
                torque_ff_nm: 1.0,
            },
            &j,
        );
        let want = (50.0 - 2.0 + 1.0) / 0.0458;
        assert!(
            matches!(d, Demand::Force { reference_n, .. } if (reference_n - want).abs() < 0.01)
        );
        let d = m.demand(
            &Setpoint::MotorPosition {
                pos_rad: 11.0,
                vel_rad_s: 0.0,
                current_ff_a: 0.5,
            },
            &j,
        );
        let want = 45.0 + 0.5;
        let _ = c;
        assert!(matches!(d, Demand::Current(i) if (i - want).abs() < 1e-3));
    }

    #[test]
    fn non_finite_setpoints_are_detected() {
        assert!(!Setpoint::Force {
            force_n: f32::NAN,
            feed_forward_n: 0.0
        }
        .is_finite());
        assert!(Setpoint::Idle.is_finite());
    }
}
