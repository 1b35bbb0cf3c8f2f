//! Hip trajectories for the nodes' motor-position mode, with an inverse-dynamics current
//! feed-forward (the paper's high-power tests run in motor-position mode, `docs/paper.md` §7).
//!
//! For a hip reference `x(t)` (position, velocity, acceleration), per joint:
//!
//! ```text
//! q = IK(x),  q̇ = J⁻¹ ẋ,  q̈ = J⁻¹ (ẍ − J̇ q̇)
//! τ = A(q) q̈ + b(q, q̇) + g(q)                    the leg's inverse dynamics
//! F = τ / r(q)                                    the screw force through the linkage
//! x_m = L(q) + F / k_r                            screw position: the linkage plus the elastomer's deflection
//! θ = N_m x_m                                     motor angle (relative; the caller adds the node's offset)
//! i_ff = (F + M ẍ_m + B_m ẋ_m) / (η k_τ N_m)       the q current that carries it
//! ```
//!
//! with `M = J_m N_m² + m_r` and `B_m = b_m N_m²` the drivetrain's reflected inertia and motor
//! friction. `θ`, `θ̇` and `ẍ_m` are differentiated numerically (central differences of a smooth
//! reference). The drive's parameters are the host's nominal ones ([`DriveNominal::PAPER`],
//! `docs/paper.md` §1), not the simulator's: the motor-position loop corrects what they miss.

use crate::model::{LegModel, Linkage};
use crate::osc::Trajectory;
use nalgebra::Vector2;

/// The actuator's drivetrain as the host models it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveNominal {
    /// Motor-to-screw reduction N_m, rad/m.
    pub n_m_rad_per_m: f64,
    /// Force per amp η k_τ N_m, N/A.
    pub force_per_amp_n_per_a: f64,
    /// Reflected mass J_m N_m² + m_r, kg.
    pub reflected_mass_kg: f64,
    /// Motor-side viscous friction reflected to the screw, b_m N_m², N·s/m.
    pub motor_damping_ns_per_m: f64,
    /// Elastomer stiffness k_r, N/m.
    pub stiffness_n_per_m: f64,
}

impl DriveNominal {
    /// The paper's identified actuator (`docs/paper.md` §1): N_m 3316 rad/m, η 0.9,
    /// k_τ 0.0448 N·m/A, J_m 3.8e-5 kg·m², m_r 1.3 kg, b_m 2.0e-4 N·m·s, k_r 5.5e6 N/m.
    pub const PAPER: Self = Self {
        n_m_rad_per_m: 3316.0,
        force_per_amp_n_per_a: 0.9 * 0.0448 * 3316.0,
        reflected_mass_kg: 3.8e-5 * 3316.0 * 3316.0 + 1.3,
        motor_damping_ns_per_m: 2.0e-4 * 3316.0 * 3316.0,
        stiffness_n_per_m: 5.5e6,
    };
}

/// One joint's motor-position setpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorRef {
    /// Motor angle relative to the trajectory's start, rad.
    pub pos_rad: f64,
    /// Motor velocity, rad/s.
    pub vel_rad_s: f64,
    /// Feed-forward q current, A.
    pub current_ff_a: f64,
    /// Joint torque of the inverse dynamics, N·m.
    pub torque_nm: f64,
}

/// A hip trajectory mapped to both joints' motor-position setpoints.
#[derive(Clone, Debug)]
pub struct MotorTrajectory {
    model: LegModel,
    links: [Linkage; 2],
    drive: DriveNominal,
    trajectory: Trajectory,
    start: [f64; 2],
}

/// Step of the numerical derivatives, s.
const H_S: f64 = 1e-4;

impl MotorTrajectory {
    /// `None` when the trajectory's start is out of reach.
    pub fn new(
        model: LegModel,
        links: [Linkage; 2],
        drive: DriveNominal,
        trajectory: Trajectory,
    ) -> Option<Self> {
        let mut t = Self {
            model,
            links,
            drive,
            trajectory,
            start: [0.0; 2],
        };
        t.start = t.screw(0.0)?.map(|(x, _)| x * drive.n_m_rad_per_m);
        Some(t)
    }

    /// Screw position x_m (m) and force F (N) of each joint at `t_s`.
    fn screw(&self, t_s: f64) -> Option<[(f64, f64); 2]> {
        let r = self.trajectory.sample(t_s);
        let q = self.model.ik(r.pos)?;
        let j = self.model.jacobian(q);
        let j_inv = j.try_inverse()?;
        let qd = j_inv * r.vel;
        let qdd = j_inv * (r.acc - self.model.jacobian_dot(q, qd) * qd);
        let tau =
            self.model.mass_matrix(q) * qdd + self.model.coriolis(q, qd) + self.model.gravity(q);
        let out = [0, 1].map(|i| {
            let (len, arm) = self.links[i].length_and_arm(q[i]);
            let f = tau[i] / arm;
            (len + f / self.drive.stiffness_n_per_m, f)
        });
        out.iter()
            .all(|(x, f)| x.is_finite() && f.is_finite())
            .then_some(out)
    }

    /// Joint torques of the inverse dynamics at `t_s`, N·m.
    fn torques(&self, t_s: f64) -> Option<Vector2<f64>> {
        let r = self.trajectory.sample(t_s);
        let q = self.model.ik(r.pos)?;
        let sc = self.screw(t_s)?;
        Some(Vector2::new(
            sc[0].1 * self.links[0].moment_arm_m(q[0]),
            sc[1].1 * self.links[1].moment_arm_m(q[1]),
        ))
    }

    /// Both joints' setpoints at `t_s` (ankle, knee); `None` when the hip is out of reach.
    pub fn sample(&self, t_s: f64) -> Option<[MotorRef; 2]> {
        let (a, b, c) = (
            self.screw(t_s - H_S)?,
            self.screw(t_s)?,
            self.screw(t_s + H_S)?,
        );
        let tau = self.torques(t_s)?;
        let d = &self.drive;
        Some([0, 1].map(|i| {
            let v = (c[i].0 - a[i].0) / (2.0 * H_S);
            let acc = (c[i].0 - 2.0 * b[i].0 + a[i].0) / (H_S * H_S);
            let f = b[i].1;
            MotorRef {
                pos_rad: b[i].0 * d.n_m_rad_per_m - self.start[i],
                vel_rad_s: v * d.n_m_rad_per_m,
                current_ff_a: (f + d.reflected_mass_kg * acc + d.motor_damping_ns_per_m * v)
                    / d.force_per_amp_n_per_a,
                torque_nm: tau[i],
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{LegParams, UP_DOWN_CENTER_M};

    fn traj(tr: Trajectory) -> MotorTrajectory {
        MotorTrajectory::new(
            LegModel::new(LegParams::default()),
            [Linkage::ankle(), Linkage::knee()],
            DriveNominal::PAPER,
            tr,
        )
        .expect("reachable")
    }

    #[test]
    fn a_held_point_needs_the_gravity_current_and_no_motion() {
        let c = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
        let t = traj(Trajectory::Hold(c));
        let model = LegModel::new(LegParams::default());
        let q = model.ik(c).expect("reachable");
        let g = model.gravity(q);
        let s = t.sample(0.3).expect("reachable");
        let links = [Linkage::ankle(), Linkage::knee()];
        for i in 0..2 {
            assert!(s[i].pos_rad.abs() < 1e-9 && s[i].vel_rad_s.abs() < 1e-6);
            let want =
                g[i] / links[i].moment_arm_m(q[i]) / DriveNominal::PAPER.force_per_amp_n_per_a;
            assert!(
                (s[i].current_ff_a - want).abs() < 1e-6,
                "{i}: {s:?} vs {want}"
            );
            assert!((s[i].torque_nm - g[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn the_motor_angle_follows_the_linkage_and_the_deflection() {
        let c = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
        let tr = Trajectory::up_down(c, 0.32, 2.0);
        let t = traj(tr.clone());
        let model = LegModel::new(LegParams::default());
        let links = [Linkage::ankle(), Linkage::knee()];
        let q0 = model.ik(c).expect("reachable");
        let q = model.ik(tr.sample(0.125).pos).expect("reachable");
        let s = t.sample(0.125).expect("reachable");
        let d = DriveNominal::PAPER;
        for i in 0..2 {
            let linkage = d.n_m_rad_per_m * (links[i].length_m(q[i]) - links[i].length_m(q0[i]));
            // The deflection term is the force change over k_r, well under a radian of motor angle
            // per 1000 N.
            let s0 = t.sample(0.0).expect("reachable");
            let defl = d.n_m_rad_per_m
                * (s[i].torque_nm / links[i].moment_arm_m(q[i])
                    - s0[i].torque_nm / links[i].moment_arm_m(q0[i]))
                / d.stiffness_n_per_m;
            assert!((s[i].pos_rad - linkage - defl).abs() < 1e-6, "{i}");
        }
        // The velocity is the derivative of the angle.
        let (a, b) = (t.sample(0.2).expect("a"), t.sample(0.2 + 1e-3).expect("b"));
        let s = t.sample(0.2 + 0.5e-3).expect("mid");
        for i in 0..2 {
            let fd = (b[i].pos_rad - a[i].pos_rad) / 1e-3;
            assert!(
                (s[i].vel_rad_s - fd).abs() < 1e-3 * fd.abs().max(1.0),
                "{i}"
            );
        }
    }

    #[test]
    fn out_of_reach_is_none() {
        let far = Vector2::new(5.0, 5.0);
        assert!(MotorTrajectory::new(
            LegModel::new(LegParams::default()),
            [Linkage::ankle(), Linkage::knee()],
            DriveNominal::PAPER,
            Trajectory::Hold(far),
        )
        .is_none());
    }
}
