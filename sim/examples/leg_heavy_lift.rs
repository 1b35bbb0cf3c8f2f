//! The paper's heavy lift on the leg (`docs/paper.md` §7): 32.5 kg, hold at the centre, down to
//! 0.47 m in 2 s, hold 0.5 s, then 0.3 m up in 0.4 s along a quadratic B-spline, under the host
//! OSC with both firmware nodes. Prints the peak screw force, the windings and the height.
//!
//! `cargo run -p vlca-sim --release --example leg_heavy_lift [-- <payload kg> [<hip x m>]]`
//! (`VLCA_SPRINGS=1`: with `JointSpring::tuned_for_up_down`)

use nalgebra::Vector2;
use vlca_leg::model::{JointSpring, LegModel, LegParams, UP_DOWN_CENTER_M};
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};

fn main() {
    let payload_kg = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(32.5);
    let x_m = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(UP_DOWN_CENTER_M[0]);
    let center = Vector2::new(x_m, UP_DOWN_CENTER_M[1]);
    // VLCA_SPRINGS=1: the parallel springs tuned for the up-down (beyond the paper).
    let springs = if std::env::var("VLCA_SPRINGS").is_ok_and(|v| v == "1") {
        JointSpring::tuned_for_up_down(&LegModel::new(LegParams::default()))
    } else {
        [JointSpring::default(); 2]
    };
    let mut sim = LegSim::new(LegSimConfig {
        payload_kg,
        initial_hip: center,
        leg: LegParams {
            springs,
            ..LegParams::default()
        },
        ..LegSimConfig::default()
    })
    .expect("leg");
    let gains = OscGains::tracking();
    sim.hold_and_enable(center, gains).expect("enable");
    sim.step_until(1.0);
    let bottom = Vector2::new(center[0], 0.47);
    let top = Vector2::new(center[0], 0.77);
    let seg = 0.2;
    let mut pts = Vec::new();
    for k in 0..=10 {
        let u = f64::from(k) / 10.0;
        pts.push(center + (bottom - center) * (u * u * (3.0 - 2.0 * u)));
    }
    pts.extend(std::iter::repeat_n(bottom, 3));
    pts.extend([top, top, top]);
    let n_seg = pts.len() - 2;
    let lift_start = (n_seg - 3) as f64 * seg;
    let h = sim.osc_for(
        Trajectory::BSpline {
            points: pts,
            segment_s: seg,
        },
        gains,
    );
    sim.set_host_osc(Some(h));
    let t0 = sim.time_s();
    let (mut f_peak, mut y_before, mut y_max) = (0.0f64, f64::NAN, f64::MIN);
    while sim.time_s() < t0 + lift_start + 1.5 {
        sim.step_until(sim.time_s() + 1e-3);
        let t = sim.time_s() - t0;
        let s = sim.state();
        for i in 0..2 {
            let a = sim.actuator(i).expect("actuator");
            f_peak = f_peak.max(a.elastomer_force_n.abs());
        }
        if t < lift_start {
            y_before = s.hip_m[1];
        } else {
            y_max = y_max.max(s.hip_m[1]);
        }
        if (t * 1000.0).round() as u64 % 500 == 0 {
            let (a, k) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("k"));
            let lim = [0, 1].map(|i| {
                sim.node(i)
                    .map_or(f64::NAN, |n| f64::from(n.telemetry().current_limit_a))
            });
            println!(
                "t {t:.2} hip ({:+.3}, {:.3}) i_q {:.1} / {:.1} A, winding {:.1} / {:.1} C, limit {:.1} / {:.1} A",
                s.hip_m[0], s.hip_m[1], a.i_q_a, k.i_q_a, a.winding_c, k.winding_c, lim[0], lim[1]
            );
        }
    }
    let (a, k) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("k"));
    println!(
        "{payload_kg} kg: height gained {:.3} m, peak screw force {f_peak:.0} N, peak winding {:.1} / {:.1} C",
        y_max - y_before,
        a.peak_winding_c,
        k.peak_winding_c
    );
}
