//! The two-DOF leg testbed (`docs/paper.md` §7): ankle q0 and knee q1 in the sagittal plane, foot
//! fixed, payload at the hip, each joint driven by a VLCA through a posture-dependent linkage.
//!
//! **Kinematics.** q0 is the shank angle from the horizontal (+x forward, +y up), q1 the knee
//! angle relative to the shank (negative = flexed). Hip:
//!
//! ```text
//! p = [l1 c0 + l2 c01, l1 s0 + l2 s01]
//! ```
//!
//! **Dynamics** (two links plus a point payload at the hip):
//! `A(q) q̈ + b(q, q̇) + g(q) = τ + Jᵀ F_ext - d q̇`.
//!
//! **Linkage.** Each actuator spans two pivots at distances `a` (crank) and `b` (along the link)
//! from its joint, with the angle between them `θ = q + φ`:
//!
//! ```text
//! L(q) = sqrt(a² + b² - 2 a b cos θ),   r(q) = dL/dq = a b sin θ / L,   τ = r(q) F
//! ```
//!
//! `r` peaks at `a` (45 mm) where `cos θ = a/b`. Geometry (chosen, docs/sim.md "Leg"): a = 45 mm
//! and b = 300 mm for both joints, so 5900 N gives 265 N·m and 2090 N (the continuous motor
//! torque 0.701 N·m, `docs/paper.md` §4, through η N_m) gives 94 N·m at best advantage; with the
//! 0.319 m/s screw speed at no load (10 100 rpm / N_m) the joint speed is 7.1 rad/s there and
//! above 20 rad/s where r < 16 mm. The knee's φ puts the best advantage at the deepest crouch
//! (q1 = -119.6°) and the arm shrinks as the knee extends; the ankle's (negative branch, r < 0)
//! is best with the shank leaning back (q0 = 176.6°). The φ values and the motion's centre
//! [`UP_DOWN_CENTER_M`] come from a sweep minimising the larger of the joints' rms currents on the 10 kg,
//! 1.7 Hz, 0.3 m up-down, including the reflected motor inertia and friction
//! (`leg_design_sweep`, `leg_inverse_dynamics`).

use nalgebra::{Matrix2, Vector2};

/// Gravitational acceleration, m/s².
pub const GRAVITY: f64 = 9.81;

/// Centre of the up-down motions and the default standing posture: the hip 0.62 m above the
/// ankle and 0.18 m behind it, so that both joints carry the payload (chosen by
/// `cargo run -p vlca-sim --release --example leg_design_sweep`, docs/sim.md "Leg"), m.
pub const UP_DOWN_CENTER_M: [f64; 2] = [-0.18, 0.62];

/// Angle offset φ of the ankle linkage, degrees (chosen with the sweep).
pub const ANKLE_PHI_DEG: f64 = 102.0;

/// Angle offset φ of the knee linkage, degrees (chosen: the sweep's best is -149°, 9.85 A rms
/// against 9.98 A here, but -159° keeps at least 12 mm of arm at the top of the heavy lift).
pub const KNEE_PHI_DEG: f64 = -159.0;

/// Mass properties of the leg (chosen; the paper gives only the actuator mass 1.692 kg and the
/// payloads, `docs/paper.md` §4, §7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegParams {
    /// Shank length, m.
    pub l1_m: f64,
    /// Thigh length, m.
    pub l2_m: f64,
    /// Shank mass (link + ankle actuator), kg.
    pub m1_kg: f64,
    /// Thigh mass (link + knee actuator), kg.
    pub m2_kg: f64,
    /// Shank centre of mass from the ankle, m.
    pub lc1_m: f64,
    /// Thigh centre of mass from the knee, m.
    pub lc2_m: f64,
    /// Shank inertia about its centre of mass, kg·m².
    pub i1_kg_m2: f64,
    /// Thigh inertia about its centre of mass, kg·m².
    pub i2_kg_m2: f64,
    /// Payload at the hip (10, 23 or 32.5 kg in the paper), kg.
    pub payload_kg: f64,
    /// Joint viscous friction, N·m·s/rad (0 for the energy test).
    pub joint_damping_nms: f64,
    /// Optional parallel springs at the joints (ankle, knee), `τ = -k (q - q_rest)`; none in
    /// the paper's leg (the default). See [`JointSpring::tuned_for_up_down`].
    pub springs: [JointSpring; 2],
}

/// A torsion spring in parallel with a joint's actuator: `τ = -k (q - q_rest)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointSpring {
    /// Stiffness, N·m/rad (0 = no spring).
    pub k_nm_per_rad: f64,
    /// Angle where the spring is relaxed, rad.
    pub q_rest_rad: f64,
}

impl JointSpring {
    /// Torque on the joint at `q`, N·m.
    pub fn torque_nm(&self, q: f64) -> f64 {
        -self.k_nm_per_rad * (q - self.q_rest_rad)
    }

    /// Springs for the 10 kg, 1.7 Hz, 0.3 m up-down at [`UP_DOWN_CENTER_M`] (not the paper's
    /// leg, an option beyond it): stiffness chosen by `leg_inverse_dynamics` to minimise each
    /// joint's rms current (ankle 170, knee 70 N·m/rad: the joint springs swing the rotors'
    /// reflected inertia near 1.7 Hz), preloaded to carry the leg's gravity at the centre.
    pub fn tuned_for_up_down(model: &LegModel) -> [JointSpring; 2] {
        let plain = LegModel::new(LegParams {
            springs: [JointSpring::default(); 2],
            ..model.p
        });
        let c = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
        let Some(qc) = plain.ik(c) else {
            return [JointSpring::default(); 2];
        };
        let g = plain.gravity(qc);
        [0, 1].map(|j| {
            let k = TUNED_SPRING_NM_PER_RAD[j];
            JointSpring {
                k_nm_per_rad: k,
                q_rest_rad: qc[j] + g[j] / k,
            }
        })
    }
}

/// Stiffness of [`JointSpring::tuned_for_up_down`] (ankle, knee), N·m/rad.
pub const TUNED_SPRING_NM_PER_RAD: [f64; 2] = [170.0, 70.0];

impl Default for LegParams {
    /// Chosen (docs/sim.md "Leg"): shank 0.40 m, thigh 0.45 m. The ankle actuator sits on the
    /// foot (ground) and does not move; the knee actuator (1.692 kg, `docs/paper.md` §4) is on the
    /// shank low down, so the shank is 2.3 kg (0.6 kg tube + actuator) with its centre of mass
    /// at 0.3 l1; the thigh is a 1.0 kg tube with the hip bracket, centre of mass mid-length.
    fn default() -> Self {
        let (l1, l2, m1, m2) = (0.40, 0.45, 2.3, 1.0);
        Self {
            l1_m: l1,
            l2_m: l2,
            m1_kg: m1,
            m2_kg: m2,
            lc1_m: 0.3 * l1,
            lc2_m: 0.5 * l2,
            i1_kg_m2: m1 * l1 * l1 / 12.0,
            i2_kg_m2: m2 * l2 * l2 / 12.0,
            payload_kg: 10.0,
            joint_damping_nms: 0.5,
            springs: [JointSpring::default(); 2],
        }
    }
}

/// The rigid-body model of the leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegModel {
    /// Parameters.
    pub p: LegParams,
}

impl LegModel {
    /// A model with the given parameters.
    pub fn new(p: LegParams) -> Self {
        Self { p }
    }

    /// Hip position, m.
    pub fn hip(&self, q: Vector2<f64>) -> Vector2<f64> {
        let p = &self.p;
        let (s0, c0) = q[0].sin_cos();
        let (s01, c01) = (q[0] + q[1]).sin_cos();
        Vector2::new(p.l1_m * c0 + p.l2_m * c01, p.l1_m * s0 + p.l2_m * s01)
    }

    /// Hip Jacobian ∂p/∂q.
    pub fn jacobian(&self, q: Vector2<f64>) -> Matrix2<f64> {
        let p = &self.p;
        let (s0, c0) = q[0].sin_cos();
        let (s01, c01) = (q[0] + q[1]).sin_cos();
        Matrix2::new(
            -p.l1_m * s0 - p.l2_m * s01,
            -p.l2_m * s01,
            p.l1_m * c0 + p.l2_m * c01,
            p.l2_m * c01,
        )
    }

    /// Time derivative of the Jacobian.
    pub fn jacobian_dot(&self, q: Vector2<f64>, qd: Vector2<f64>) -> Matrix2<f64> {
        let p = &self.p;
        let (s0, c0) = q[0].sin_cos();
        let (s01, c01) = (q[0] + q[1]).sin_cos();
        let w01 = qd[0] + qd[1];
        Matrix2::new(
            -p.l1_m * c0 * qd[0] - p.l2_m * c01 * w01,
            -p.l2_m * c01 * w01,
            -p.l1_m * s0 * qd[0] - p.l2_m * s01 * w01,
            -p.l2_m * s01 * w01,
        )
    }

    fn terms(&self) -> (f64, f64, f64) {
        let p = &self.p;
        // Thigh COM and payload combined about the knee.
        let m2l = p.m2_kg * p.lc2_m + p.payload_kg * p.l2_m;
        let m2ll = p.m2_kg * p.lc2_m * p.lc2_m + p.i2_kg_m2 + p.payload_kg * p.l2_m * p.l2_m;
        (m2l, m2ll, p.m2_kg + p.payload_kg)
    }

    /// The entries (a11, a12, a22) of A(q), which depends on q only through `cos q1`.
    fn mass_entries(&self, c1: f64) -> (f64, f64, f64) {
        let p = &self.p;
        let (m2l, m2ll, m2tot) = self.terms();
        let a22 = m2ll;
        let a12 = m2ll + p.l1_m * m2l * c1;
        let a11 = p.m1_kg * p.lc1_m * p.lc1_m
            + p.i1_kg_m2
            + m2tot * p.l1_m * p.l1_m
            + m2ll
            + 2.0 * p.l1_m * m2l * c1;
        (a11, a12, a22)
    }

    /// Gravity torques (g0, g1) without the springs, from `cos q0` and `cos(q0 + q1)`.
    fn gravity_entries(&self, c0: f64, c01: f64) -> (f64, f64) {
        let p = &self.p;
        let (m2l, _, m2tot) = self.terms();
        let g1 = m2l * GRAVITY * c01;
        let g0 = (p.m1_kg * p.lc1_m + m2tot * p.l1_m) * GRAVITY * c0 + g1;
        (g0, g1)
    }

    /// Joint-space inertia A(q).
    pub fn mass_matrix(&self, q: Vector2<f64>) -> Matrix2<f64> {
        let (a11, a12, a22) = self.mass_entries(q[1].cos());
        Matrix2::new(a11, a12, a12, a22)
    }

    /// Coriolis and centrifugal terms b(q, q̇).
    pub fn coriolis(&self, q: Vector2<f64>, qd: Vector2<f64>) -> Vector2<f64> {
        let (m2l, _, _) = self.terms();
        let h = self.p.l1_m * m2l * q[1].sin();
        Vector2::new(
            -h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]),
            h * qd[0] * qd[0],
        )
    }

    /// Potential torques g(q): gravity plus the parallel springs' `k (q - q_rest)`.
    pub fn gravity(&self, q: Vector2<f64>) -> Vector2<f64> {
        let p = &self.p;
        let (g0, g1) = self.gravity_entries(q[0].cos(), (q[0] + q[1]).cos());
        Vector2::new(
            g0 - p.springs[0].torque_nm(q[0]),
            g1 - p.springs[1].torque_nm(q[1]),
        )
    }

    /// Joint accelerations for torques `tau` and a force `f_ext` at the hip.
    ///
    /// The same expressions as [`Self::mass_matrix`], [`Self::coriolis`] and [`Self::gravity`]
    /// with the three sines and cosines computed once (this is the inner loop of the leg
    /// plant).
    pub fn forward_dynamics(
        &self,
        q: Vector2<f64>,
        qd: Vector2<f64>,
        tau: Vector2<f64>,
        f_ext: Vector2<f64>,
    ) -> Vector2<f64> {
        let p = &self.p;
        let (m2l, _, _) = self.terms();
        let (s0, c0) = q[0].sin_cos();
        let (s1, c1) = q[1].sin_cos();
        // sin/cos(q0 + q1) from the angle sums.
        let s01 = s0 * c1 + c0 * s1;
        let c01 = c0 * c1 - s0 * s1;
        let (a11, a12, a22) = self.mass_entries(c1);
        let h = p.l1_m * m2l * s1;
        let b0 = -h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]);
        let b1 = h * qd[0] * qd[0];
        let (g0, g1) = self.gravity_entries(c0, c01);
        let mut r0 = tau[0] - b0 - g0 - p.joint_damping_nms * qd[0] + p.springs[0].torque_nm(q[0]);
        let mut r1 = tau[1] - b1 - g1 - p.joint_damping_nms * qd[1] + p.springs[1].torque_nm(q[1]);
        if f_ext[0] != 0.0 || f_ext[1] != 0.0 {
            // Jᵀ f with J = [[-l1 s0 - l2 s01, -l2 s01], [l1 c0 + l2 c01, l2 c01]].
            r0 +=
                (-p.l1_m * s0 - p.l2_m * s01) * f_ext[0] + (p.l1_m * c0 + p.l2_m * c01) * f_ext[1];
            r1 += -p.l2_m * s01 * f_ext[0] + p.l2_m * c01 * f_ext[1];
        }
        // 2x2 symmetric solve (A is positive definite: det > 0).
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-12 {
            return Vector2::zeros();
        }
        Vector2::new((a22 * r0 - a12 * r1) / det, (a11 * r1 - a12 * r0) / det)
    }

    /// One RK4 step of length `dt_s` with `tau` and `f_ext` held over the step.
    pub fn rk4_step(
        &self,
        q: &mut Vector2<f64>,
        qd: &mut Vector2<f64>,
        tau: Vector2<f64>,
        f_ext: Vector2<f64>,
        dt_s: f64,
    ) {
        let f = |q: Vector2<f64>, qd: Vector2<f64>| self.forward_dynamics(q, qd, tau, f_ext);
        let h = dt_s;
        let (q0, v0) = (*q, *qd);
        let a1 = f(q0, v0);
        let (q2, v2) = (q0 + v0 * (h / 2.0), v0 + a1 * (h / 2.0));
        let a2 = f(q2, v2);
        let (q3, v3) = (q0 + v2 * (h / 2.0), v0 + a2 * (h / 2.0));
        let a3 = f(q3, v3);
        let (q4, v4) = (q0 + v3 * h, v0 + a3 * h);
        let a4 = f(q4, v4);
        *q = q0 + (v0 + v2 * 2.0 + v3 * 2.0 + v4) * (h / 6.0);
        *qd = v0 + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0);
    }

    /// Kinetic plus potential energy (gravity, zero at the ankle height, and springs), J.
    pub fn energy(&self, q: Vector2<f64>, qd: Vector2<f64>) -> f64 {
        let p = &self.p;
        let (m2l, _, m2tot) = self.terms();
        let ke = 0.5 * qd.dot(&(self.mass_matrix(q) * qd));
        let pe = GRAVITY
            * ((p.m1_kg * p.lc1_m + m2tot * p.l1_m) * q[0].sin() + m2l * (q[0] + q[1]).sin());
        let springs: f64 = (0..2)
            .map(|j| 0.5 * p.springs[j].k_nm_per_rad * (q[j] - p.springs[j].q_rest_rad).powi(2))
            .sum();
        ke + pe + springs
    }

    /// Joint angles for a hip at height `y` straight above the ankle (knee forward), if
    /// reachable.
    pub fn ik_above_ankle(&self, y_m: f64) -> Option<Vector2<f64>> {
        self.ik(Vector2::new(0.0, y_m))
    }

    /// Inverse kinematics with the knee flexed (q1 < 0).
    pub fn ik(&self, hip: Vector2<f64>) -> Option<Vector2<f64>> {
        let p = &self.p;
        let d2 = hip.norm_squared();
        let c1 = (d2 - p.l1_m * p.l1_m - p.l2_m * p.l2_m) / (2.0 * p.l1_m * p.l2_m);
        if !(-1.0..=1.0).contains(&c1) {
            return None;
        }
        let q1 = -c1.acos();
        let q0 = hip[1].atan2(hip[0]) - (p.l2_m * q1.sin()).atan2(p.l1_m + p.l2_m * q1.cos());
        Some(Vector2::new(q0, q1))
    }
}

/// One actuator linkage: `L(q) = sqrt(a² + b² - 2ab cos(q + φ))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linkage {
    /// Crank length from the joint, m.
    pub a_m: f64,
    /// Pivot distance along the link, m.
    pub b_m: f64,
    /// Angle offset φ, rad.
    pub phi_rad: f64,
}

impl Linkage {
    /// The ankle linkage (chosen, docs/sim.md "Leg"): a = 45 mm, b = 300 mm on the negative
    /// branch, best advantage at q0 = 176.6° (the shank leaning back), 29-45 mm over
    /// the motions' range (`leg_geometry`).
    pub fn ankle() -> Self {
        Self {
            a_m: 0.045,
            b_m: 0.300,
            phi_rad: ANKLE_PHI_DEG.to_radians(),
        }
    }

    /// The knee linkage (chosen, docs/sim.md "Leg"): a = 45 mm, b = 300 mm, best advantage at
    /// the deepest crouch (q1 = -119.6°), shrinking as the knee extends.
    pub fn knee() -> Self {
        Self {
            a_m: 0.045,
            b_m: 0.300,
            phi_rad: KNEE_PHI_DEG.to_radians(),
        }
    }

    /// a = 45 mm, b = 300 mm, φ chosen so that r(q_best) = a (positive branch).
    pub fn best_at(q_best: f64) -> Self {
        let (a, b): (f64, f64) = (0.045, 0.300);
        let theta_best = (a / b).acos();
        Self {
            a_m: a,
            b_m: b,
            phi_rad: theta_best - q_best,
        }
    }

    /// The joint angle where |r| = a (best mechanical advantage) nearest to `near`, rad.
    pub fn best_angle_rad(&self, near: f64) -> f64 {
        let t = (self.a_m / self.b_m).acos();
        let tau = std::f64::consts::TAU;
        let wrap = |x: f64| x - tau * ((x - near) / tau).round();
        let (p, n) = (wrap(t - self.phi_rad), wrap(-t - self.phi_rad));
        if (p - near).abs() < (n - near).abs() {
            p
        } else {
            n
        }
    }

    /// Actuator length, m.
    pub fn length_m(&self, q: f64) -> f64 {
        let (a, b) = (self.a_m, self.b_m);
        (a * a + b * b - 2.0 * a * b * (q + self.phi_rad).cos()).sqrt()
    }

    /// Moment arm r(q) = dL/dq, m (τ = r F).
    pub fn moment_arm_m(&self, q: f64) -> f64 {
        self.length_and_arm(q).1
    }

    /// Length and moment arm together (one sine and cosine).
    pub fn length_and_arm(&self, q: f64) -> (f64, f64) {
        let (a, b) = (self.a_m, self.b_m);
        let (s, c) = (q + self.phi_rad).sin_cos();
        let l = (a * a + b * b - 2.0 * a * b * c).sqrt();
        (l, a * b * s / l)
    }
}

/// Joint range with end stops (stiff spring-dampers), rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower limits.
    pub lower: [f64; 2],
    /// Upper limits.
    pub upper: [f64; 2],
    /// Stop stiffness, N·m/rad.
    pub stiffness: f64,
    /// Stop damping, N·m·s/rad.
    pub damping: f64,
}

impl Default for JointLimits {
    fn default() -> Self {
        Self {
            // Inside the moment-arm tables (`vlca_sim::leg_sim::TABLE_RANGE_RAD`), around the motions'
            // ranges (ankle 124°..171°, knee -109°..-39°; `leg_geometry`).
            lower: [95f64.to_radians(), -150f64.to_radians()],
            upper: [190f64.to_radians(), -32f64.to_radians()],
            stiffness: 2.0e4,
            damping: 200.0,
        }
    }
}

impl JointLimits {
    /// End-stop torques.
    pub fn torque(&self, q: Vector2<f64>, qd: Vector2<f64>) -> Vector2<f64> {
        let mut t = Vector2::zeros();
        for i in 0..2 {
            if q[i] < self.lower[i] {
                t[i] = self.stiffness * (self.lower[i] - q[i]) - self.damping * qd[i].min(0.0);
            } else if q[i] > self.upper[i] {
                t[i] = self.stiffness * (self.upper[i] - q[i]) - self.damping * qd[i].max(0.0);
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energy_is_conserved_without_damping() {
        // Free fall of the undamped leg for 1 s with the integrator LegSim uses (RK4, the
        // 20 kHz tick): the energy must stay constant, without and with the parallel springs.
        let plain = LegModel::new(LegParams {
            joint_damping_nms: 0.0,
            ..LegParams::default()
        });
        let sprung = LegModel::new(LegParams {
            springs: JointSpring::tuned_for_up_down(&plain),
            ..plain.p
        });
        assert!(sprung.p.springs[0].k_nm_per_rad > 0.0);
        // The springs hold the leg up, so that one starts faster to swing widely.
        for (model, v0) in [(plain, 1.0), (sprung, 6.0)] {
            let mut q = model.ik_above_ankle(0.6).unwrap();
            let mut qd = Vector2::new(1.0, -2.0) * v0;
            let e0 = model.energy(q, qd);
            let mut worst: f64 = 0.0;
            let mut max_speed: f64 = 0.0;
            for _ in 0..20_000 {
                model.rk4_step(&mut q, &mut qd, Vector2::zeros(), Vector2::zeros(), 5e-5);
                worst = worst.max((model.energy(q, qd) - e0).abs());
                max_speed = max_speed.max(qd.norm());
            }
            println!("energy error {worst:e} J of {e0} J, speed up to {max_speed:.1} rad/s");
            assert!(max_speed > 5.0, "the test must exercise large speeds");
            assert!(worst < 1e-6 * e0.abs(), "energy error {worst} J of {e0} J");
        }
    }

    #[test]
    fn coriolis_matches_mass_matrix_derivative() {
        // b = Ȧ q̇ - ½ ∂(q̇ᵀ A q̇)/∂q, by finite differences.
        let m = LegModel::new(LegParams::default());
        let q = Vector2::new(2.2, -1.4);
        let qd = Vector2::new(0.7, -1.3);
        let h = 1e-6;
        let adot = (m.mass_matrix(q + qd * h) - m.mass_matrix(q - qd * h)) / (2.0 * h);
        let mut grad = Vector2::zeros();
        for i in 0..2 {
            let mut e = Vector2::zeros();
            e[i] = h;
            let kp = qd.dot(&(m.mass_matrix(q + e) * qd));
            let km = qd.dot(&(m.mass_matrix(q - e) * qd));
            grad[i] = (kp - km) / (2.0 * h);
        }
        let want = adot * qd - grad * 0.5;
        assert!((m.coriolis(q, qd) - want).norm() < 1e-6);
    }

    #[test]
    fn jacobian_and_derivative_match_finite_differences() {
        let plain = LegModel::new(LegParams::default());
        let m = LegModel::new(LegParams {
            springs: JointSpring::tuned_for_up_down(&plain),
            ..plain.p
        });
        let q = Vector2::new(2.1, -1.2);
        let qd = Vector2::new(0.4, 0.9);
        let h = 1e-7;
        let jq = (m.hip(q + qd * h) - m.hip(q - qd * h)) / (2.0 * h);
        assert!((m.jacobian(q) * qd - jq).norm() < 1e-6);
        let jd = (m.jacobian(q + qd * h) - m.jacobian(q - qd * h)) / (2.0 * h);
        assert!((m.jacobian_dot(q, qd) - jd).norm() < 1e-6);
        // The fused forward dynamics equals A⁻¹(τ + Jᵀf - b - g - d q̇) from the parts.
        let (tau, f) = (Vector2::new(12.0, -7.0), Vector2::new(30.0, -50.0));
        let parts = m.mass_matrix(q).try_inverse().unwrap()
            * (tau + m.jacobian(q).transpose() * f
                - m.coriolis(q, qd)
                - m.gravity(q)
                - qd * m.p.joint_damping_nms);
        assert!((m.forward_dynamics(q, qd, tau, f) - parts).norm() < 1e-9);
        let ik = m.ik(m.hip(q)).unwrap();
        assert!((ik - q).norm() < 1e-9);
    }

    #[test]
    fn linkage_gives_the_papers_torque_and_speed_ranges() {
        let n_m = 2.0 * std::f64::consts::PI * 2.111 / 0.004;
        let screw_speed = 10_100.0 * std::f64::consts::TAU / 60.0 / n_m; // docs/paper.md §1
        let cont_force = 0.701 * 0.9 * n_m; // docs/paper.md §4
        for (link, range) in [
            (Linkage::knee(), (-109f64, -39f64)),
            (Linkage::ankle(), (124f64, 171f64)),
        ] {
            let mut r_max: f64 = 0.0;
            let mut r_min = f64::MAX;
            let mut q = range.0;
            while q <= range.1 {
                let r = link.moment_arm_m(q.to_radians()).abs();
                r_max = r_max.max(r);
                r_min = r_min.min(r);
                q += 0.5;
            }
            assert!(
                (r_max * 5900.0 - 270.0).abs() < 10.0,
                "peak {}",
                r_max * 5900.0
            );
            assert!((r_max * cont_force - 91.0).abs() < 5.0);
            assert!((screw_speed / r_max - 7.5).abs() < 0.6);
            println!(
                "arm {r_min:.4}..{r_max:.4} m, speed up to {:.1} rad/s",
                screw_speed / r_min
            );
        }
        // Where the best advantage is (the linkage docs): ankle 176.6°, knee -119.6°.
        let ankle_best = Linkage::ankle()
            .best_angle_rad(150f64.to_radians())
            .to_degrees();
        let knee_best = Linkage::knee()
            .best_angle_rad(-100f64.to_radians())
            .to_degrees();
        println!("best advantage: ankle {ankle_best:.1} deg, knee {knee_best:.1} deg");
        assert!((ankle_best - 176.6).abs() < 0.1 && (knee_best + 119.6).abs() < 0.1);
        for (link, q) in [(Linkage::ankle(), ankle_best), (Linkage::knee(), knee_best)] {
            assert!((link.moment_arm_m(q.to_radians()).abs() - link.a_m).abs() < 1e-9);
        }
        let knee_min = Linkage::knee().moment_arm_m(-35f64.to_radians());
        assert!(screw_speed / knee_min > 20.0);
    }
}
