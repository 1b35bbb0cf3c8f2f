//! Design sweep of the leg (how the default geometry of docs/sim.md "Leg" was chosen): for link
//! lengths and the motion's centre x, the joint torques along the 10 kg, 1.7 Hz, 0.3 m
//! up-down by inverse dynamics (`docs/paper.md` §7), and per joint the linkage (b, φ; a = 45 mm
//! for the paper's 270 N·m peak) that minimises the rms q current, counting the reflected motor
//! inertia `J_m N_m² + m_r` and viscous friction `b_m N_m²` (`docs/paper.md` §1). Masses are the
//! default [`LegParams`] with the lengths scaled. Prints the 10 best designs.
//!
//! `cargo run -p vlca-sim --release --example leg_design_sweep`

use nalgebra::Vector2;
use vlca_leg::model::{LegModel, LegParams, Linkage, UP_DOWN_CENTER_M};
use vlca_leg::osc::Trajectory;
use vlca_sim::drivetrain::DrivetrainParams;

/// Joint angles, speeds and torques along one period.
struct Path {
    q: Vec<Vector2<f64>>,
    qd: Vec<Vector2<f64>>,
    tau: Vec<Vector2<f64>>,
}

const DT: f64 = 1e-3;

fn inverse_dynamics(model: &LegModel, tr: &Trajectory, period_s: f64) -> Option<Path> {
    let n = (period_s / DT).round() as usize;
    let h = 1e-5;
    let mut out = Path {
        q: vec![],
        qd: vec![],
        tau: vec![],
    };
    for k in 0..n {
        let t = k as f64 * DT;
        let ik = |t: f64| model.ik(tr.sample(t).pos);
        let (q, qp, qm) = (ik(t)?, ik(t + h)?, ik(t - h)?);
        let qd = (qp - qm) / (2.0 * h);
        let qdd = (qp - q * 2.0 + qm) / (h * h);
        out.tau
            .push(model.mass_matrix(q) * qdd + model.coriolis(q, qd) + model.gravity(q));
        out.q.push(q);
        out.qd.push(qd);
    }
    Some(out)
}

/// Best (rms A, peak screw speed m/s, b m, φ deg) for joint `j` on `path`.
fn best_linkage(path: &Path, j: usize) -> Option<(f64, f64, f64, f64)> {
    let d = DrivetrainParams::default();
    let n_m = d.n_m_rad_per_m();
    let fpa = 0.9 * 0.0448 * n_m; // docs/paper.md §1
    let (m_refl, b_refl) = (d.j_m_kg_m2 * n_m * n_m + d.m_r_kg, d.b_m_nms * n_m * n_m);
    let n = path.q.len();
    let mut best: Option<(f64, f64, f64, f64)> = None;
    for b_m in [0.2, 0.25, 0.3] {
        for phi_deg in -180..180 {
            let link = Linkage {
                a_m: 0.045,
                b_m,
                phi_rad: f64::from(phi_deg).to_radians(),
            };
            let v = |k: usize| link.moment_arm_m(path.q[k % n][j]) * path.qd[k % n][j];
            let (mut i2, mut v_pk, mut r_min) = (0.0, 0.0f64, f64::MAX);
            for k in 0..n {
                let r = link.moment_arm_m(path.q[k][j]);
                r_min = r_min.min(r.abs());
                let acc = (v(k + 1) - v(k + n - 1)) / (2.0 * DT);
                let f = path.tau[k][j] / r + m_refl * acc + b_refl * v(k);
                i2 += (f / fpa).powi(2);
                v_pk = v_pk.max(v(k).abs());
            }
            let rms = (i2 / n as f64).sqrt();
            // Arm at least 8 mm, screw below 0.3 m/s (no-load 0.319 m/s).
            if r_min > 0.008 && v_pk < 0.3 && best.is_none_or(|b| rms < b.0) {
                best = Some((rms, v_pk, b_m, f64::from(phi_deg)));
            }
        }
    }
    best
}

fn main() {
    let base = LegParams::default();
    let mut designs = Vec::new();
    for l1 in [0.35, 0.40, 0.45] {
        for l2 in [0.40, 0.45] {
            for xi in 0..=12 {
                let xc = -0.02 * f64::from(xi);
                let yc = UP_DOWN_CENTER_M[1];
                let p = LegParams {
                    l1_m: l1,
                    l2_m: l2,
                    lc1_m: base.lc1_m / base.l1_m * l1,
                    lc2_m: base.lc2_m / base.l2_m * l2,
                    i1_kg_m2: base.m1_kg * l1 * l1 / 12.0,
                    i2_kg_m2: base.m2_kg * l2 * l2 / 12.0,
                    ..base
                };
                let model = LegModel::new(p);
                // The knee stays bent by at least 25° at the top of the heavy lift (0.77 m).
                let reach = (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * 25f64.to_radians().cos()).sqrt();
                if Vector2::new(xc, 0.77).norm() > reach {
                    continue;
                }
                let tr = Trajectory::up_down(Vector2::new(xc, yc), 0.3, 1.7);
                let Some(path) = inverse_dynamics(&model, &tr, 1.0 / 1.7) else {
                    continue;
                };
                let (Some(a), Some(k)) = (best_linkage(&path, 0), best_linkage(&path, 1)) else {
                    continue;
                };
                designs.push((a.0.max(k.0), l1, l2, xc, a, k));
            }
        }
    }
    designs.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (worst, l1, l2, xc, a, k) in designs.iter().take(10) {
        println!(
            "worst {worst:.2} A: l1 {l1} l2 {l2} centre x {xc:.2} | ankle {:.2} A, screw {:.3} m/s, b {} phi {} | knee {:.2} A, screw {:.3} m/s, b {} phi {}",
            a.0, a.1, a.2, a.3, k.0, k.1, k.2, k.3
        );
    }
}
