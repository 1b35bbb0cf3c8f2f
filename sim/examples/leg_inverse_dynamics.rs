//! Inverse dynamics of the paper's leg motions on the leg model (`docs/paper.md` §7): the joint
//! torques, screw forces and q currents an ideal controller needs (no feedback, no noise),
//! including the drivetrain's own load — the reflected motor inertia `J_m N_m² + m_r` and the
//! motor viscous friction `b_m N_m²` on the screw speed (`docs/paper.md` §1) — and what the rms
//! currents give on the calibrated thermal network: the time from 25 °C to the firmware's
//! 140 °C derating soft limit (docs/firmware.md) at that rms current.
//!
//! `cargo run -p vlca-sim --release --example leg_inverse_dynamics`

use nalgebra::Vector2;
use vlca_leg::model::{
    JointSpring, LegModel, LegParams, Linkage, TUNED_SPRING_NM_PER_RAD, UP_DOWN_CENTER_M,
};
use vlca_leg::osc::Trajectory;
use vlca_sim::drivetrain::DrivetrainParams;
use vlca_sim::motor::MotorParams;
use vlca_sim::thermal::{Cooling, Thermal, ThermalParams};

/// Seconds from 25 °C until a constant `i_q` brings the cooled winding to 140 °C (capped at 1 h).
fn time_to_soft_limit(i_q: f64) -> Option<f64> {
    let m = MotorParams::default();
    let mut th = Thermal::new(ThermalParams::default(), Cooling::on());
    let dt = 1e-2;
    for k in 0..360_000 {
        th.step(dt, 1.5 * m.resistance_ohm(th.state.winding_c) * i_q * i_q);
        if th.state.winding_c > 140.0 {
            return Some((k + 1) as f64 * dt);
        }
    }
    None
}

fn main() {
    let d = DrivetrainParams::default();
    let n_m = d.n_m_rad_per_m();
    let force_per_amp = 0.9 * 0.0448 * n_m; // docs/paper.md §1
    let m_refl = d.j_m_kg_m2 * n_m * n_m + d.m_r_kg;
    let b_refl = d.b_m_nms * n_m * n_m;
    let links = [Linkage::ankle(), Linkage::knee()];
    let c = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
    println!("reflected drivetrain mass {m_refl:.1} kg, viscous {b_refl:.0} N.s/m; centre {c:?}");
    for i_q in [6.5, 6.6, 7.0, 8.0, 8.7, 9.0, 10.0] {
        let t = time_to_soft_limit(i_q)
            .map_or_else(|| "never (1 h)".to_string(), |t| format!("{t:.0} s"));
        println!("constant {i_q} A: 140 C after {t}");
    }
    // The heavy lift of experiment 13: 32.5 kg from 0.47 m up 0.3 m along a quadratic B-spline
    // of two 0.2 s segments (docs/paper.md §7), rms over the 0.4 s.
    let bottom = Vector2::new(c[0], 0.47);
    let top = Vector2::new(c[0], 0.77);
    let lift = Trajectory::BSpline {
        points: vec![bottom, bottom, top, top],
        segment_s: 0.2,
    };
    let springs = JointSpring::tuned_for_up_down(&LegModel::new(LegParams::default()));
    let none = [JointSpring::default(); 2];
    // (name, payload kg, trajectory, duration s, parallel springs).
    let cases = [
        (
            "up-down 0.3 m 1.7 Hz",
            10.0,
            Trajectory::up_down(c, 0.3, 1.7),
            1.0 / 1.7,
            none,
        ),
        (
            "up-down 0.32 m 2 Hz",
            10.0,
            Trajectory::up_down(c, 0.32, 2.0),
            0.5,
            none,
        ),
        ("hold", 10.0, Trajectory::Hold(c), 1.0, none),
        ("heavy lift", 32.5, lift.clone(), 0.4, none),
        (
            "up-down 0.3 m 1.7 Hz, tuned springs",
            10.0,
            Trajectory::up_down(c, 0.3, 1.7),
            1.0 / 1.7,
            springs,
        ),
        (
            "up-down 0.32 m 2 Hz, tuned springs",
            10.0,
            Trajectory::up_down(c, 0.32, 2.0),
            0.5,
            springs,
        ),
        ("heavy lift, tuned springs", 32.5, lift, 0.4, springs),
        (
            "up-down 0.3 m 1.7 Hz, hip above the ankle",
            10.0,
            Trajectory::up_down(Vector2::new(0.0, c[1]), 0.3, 1.7),
            1.0 / 1.7,
            none,
        ),
    ];
    for (name, payload, tr, duration, springs) in cases {
        let model = LegModel::new(LegParams {
            payload_kg: payload,
            springs,
            ..LegParams::default()
        });
        let center = tr.sample(0.0).pos;
        let dt: f64 = 1e-4;
        let n = (duration / dt).round() as usize;
        let (mut i2, mut peak_f, mut peak_tau) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
        let (mut peak_w, mut peak_v, mut peak_p) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
        let mut peak_acc = [0.0f64; 2];
        let h = 1e-5;
        let Some(_) = model.ik(tr.sample(0.0).pos) else {
            println!("{center:?} out of reach");
            continue;
        };
        let ik = |t: f64| model.ik(tr.sample(t).pos).unwrap_or_else(Vector2::zeros);
        let screw_v = |t: f64, j: usize| {
            let qd = (ik(t + h) - ik(t - h)) / (2.0 * h);
            links[j].moment_arm_m(ik(t)[j]) * qd[j]
        };
        for k in 0..n {
            let t = k as f64 * dt;
            let q = ik(t);
            let qd = (ik(t + h) - ik(t - h)) / (2.0 * h);
            let qdd = (ik(t + h) - q * 2.0 + ik(t - h)) / (h * h);
            let tau = model.mass_matrix(q) * qdd + model.coriolis(q, qd) + model.gravity(q);
            for j in 0..2 {
                let v = screw_v(t, j);
                let a = (screw_v(t + 1e-4, j) - screw_v(t - 1e-4, j)) / 2e-4;
                let f_out = tau[j] / links[j].moment_arm_m(q[j]);
                let f = f_out + m_refl * a + b_refl * v;
                let i = f / force_per_amp;
                i2[j] += i * i;
                peak_f[j] = peak_f[j].max(f.abs());
                peak_tau[j] = peak_tau[j].max(tau[j].abs());
                peak_w[j] = peak_w[j].max(qd[j].abs());
                peak_v[j] = peak_v[j].max(v.abs());
                peak_acc[j] = peak_acc[j].max(a.abs());
                peak_p[j] = peak_p[j].max(tau[j] * qd[j]);
            }
        }
        let rms = [0, 1].map(|j| (i2[j] / n as f64).sqrt());
        println!(
            "{name}, {payload} kg, from ({:.2}, {:.2}) m:",
            center[0], center[1]
        );
        for (j, name) in ["ankle", "knee"].into_iter().enumerate() {
            let t_soft = time_to_soft_limit(rms[j])
                .map_or_else(|| "never (1 h)".to_string(), |t| format!("{t:.0} s"));
            println!(
                "  {name}: rms {:.2} A (140 C after {t_soft}), peak {:.0} N.m, {:.0} N, {:.1} rad/s, screw {:.3} m/s, joint power {:.0} W",
                rms[j], peak_tau[j], peak_f[j], peak_w[j], peak_v[j], peak_p[j]
            );
            println!(
                "    screw acceleration up to {:.2} m/s2 ({:.0} N of rotor inertia), friction up to {:.0} N",
                peak_acc[j],
                m_refl * peak_acc[j],
                b_refl * peak_v[j]
            );
        }
    }
    // Stiffness of `JointSpring::tuned_for_up_down`: per joint, the spring (preloaded to carry
    // gravity at the centre) that minimises the rms current of the 1.7 Hz up-down.
    let model = LegModel::new(LegParams::default());
    let tr = Trajectory::up_down(c, 0.3, 1.7);
    let (Some(qc), h) = (model.ik(c), 1e-5) else {
        return;
    };
    let g0 = model.gravity(qc);
    let ik = |t: f64| model.ik(tr.sample(t).pos).unwrap_or_else(Vector2::zeros);
    for (j, name) in ["ankle", "knee"].into_iter().enumerate() {
        let mut best = (f64::MAX, 0.0);
        for step in 1..=60 {
            let k = 10.0 * f64::from(step);
            let spring = JointSpring {
                k_nm_per_rad: k,
                q_rest_rad: qc[j] + g0[j] / k,
            };
            let n = 588;
            let mut i2 = 0.0;
            for s in 0..n {
                let t = f64::from(s) * 1e-3;
                let sv = |t: f64| {
                    let qd = (ik(t + h) - ik(t - h)) / (2.0 * h);
                    links[j].moment_arm_m(ik(t)[j]) * qd[j]
                };
                let q = ik(t);
                let qd = (ik(t + h) - ik(t - h)) / (2.0 * h);
                let qdd = (ik(t + h) - q * 2.0 + ik(t - h)) / (h * h);
                let tau = model.mass_matrix(q) * qdd + model.coriolis(q, qd) + model.gravity(q);
                let a = (sv(t + 1e-4) - sv(t - 1e-4)) / 2e-4;
                let f = (tau[j] - spring.torque_nm(q[j])) / links[j].moment_arm_m(q[j])
                    + m_refl * a
                    + b_refl * sv(t);
                i2 += (f / force_per_amp).powi(2);
            }
            let rms = (i2 / f64::from(n)).sqrt();
            if rms < best.0 {
                best = (rms, k);
            }
        }
        println!(
            "{name}: best parallel spring {} N.m/rad (rms {:.2} A; TUNED_SPRING_NM_PER_RAD {})",
            best.1, best.0, TUNED_SPRING_NM_PER_RAD[j]
        );
    }
}
