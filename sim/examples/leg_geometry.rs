//! Prints the leg's linkage geometry and what it gives over the joint ranges of the paper's
//! motions (`docs/paper.md` §7): moment arm, peak torque at 5900 N, continuous torque at the
//! 0.701 N·m continuous motor torque, and joint speed at the no-load screw speed.
//!
//! `cargo run -p vlca-sim --example leg_geometry`

use nalgebra::Vector2;
use vlca_leg::model::{LegModel, LegParams, Linkage, UP_DOWN_CENTER_M};
use vlca_sim::drivetrain::DrivetrainParams;

fn main() {
    let d = DrivetrainParams::default();
    let n_m = d.n_m_rad_per_m();
    let screw_v = 10_100.0 * std::f64::consts::TAU / 60.0 / n_m; // no-load speed, docs/paper.md §1
    let f_peak = 5900.0; // docs/paper.md §4
    let f_cont = 0.701 * 0.9 * n_m; // continuous motor torque through η N_m, docs/paper.md §4
    println!(
        "N_m {n_m:.1} rad/m, no-load screw speed {screw_v:.3} m/s, continuous force {f_cont:.0} N"
    );
    let model = LegModel::new(LegParams::default());
    let p = model.p;
    println!(
        "links l1 {} m, l2 {} m; masses shank {} kg, thigh {} kg",
        p.l1_m, p.l2_m, p.m1_kg, p.m2_kg
    );
    // Joint ranges of the motions: hip at the centre's x from 0.46 to 0.78 m above the ankle.
    let x = UP_DOWN_CENTER_M[0];
    let lo = model.ik(Vector2::new(x, 0.46)).expect("reachable");
    let hi = model.ik(Vector2::new(x, 0.78)).expect("reachable");
    for (i, (name, link)) in [("ankle", Linkage::ankle()), ("knee", Linkage::knee())]
        .into_iter()
        .enumerate()
    {
        let (a, b) = (lo[i].min(hi[i]), lo[i].max(hi[i]));
        let (mut r_min, mut r_max) = (f64::MAX, 0.0_f64);
        let steps = 200;
        for k in 0..=steps {
            let q = a + (b - a) * k as f64 / steps as f64;
            let r = link.moment_arm_m(q).abs();
            r_min = r_min.min(r);
            r_max = r_max.max(r);
        }
        println!(
            "{name}: a {:.3} m, b {:.3} m, phi {:.1} deg; motion range {:.1}..{:.1} deg; arm {:.1}..{:.1} mm",
            link.a_m,
            link.b_m,
            link.phi_rad.to_degrees(),
            a.to_degrees(),
            b.to_degrees(),
            r_min * 1e3,
            r_max * 1e3
        );
        println!(
            "  peak torque {:.0}..{:.0} N.m, continuous {:.0}..{:.0} N.m, max joint speed {:.1}..{:.1} rad/s",
            f_peak * r_min,
            f_peak * r_max,
            f_cont * r_min,
            f_cont * r_max,
            screw_v / r_max,
            screw_v / r_min
        );
    }
    let knee = Linkage::knee();
    let q_ext = -35f64.to_radians();
    println!(
        "knee at -35 deg (extended): arm {:.1} mm, max speed {:.1} rad/s",
        knee.moment_arm_m(q_ext) * 1e3,
        screw_v / knee.moment_arm_m(q_ext)
    );
}
