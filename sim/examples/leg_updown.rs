//! The leg with 10 kg doing the paper's 1.7 Hz, 0.3 m up-down motion under the host OSC, both
//! firmware nodes in the loop (`docs/paper.md` §7). Prints the hip error and temperatures.
//!
//! `cargo run -p vlca-sim --release --example leg_updown [-- <velocity filter Hz> | none | --springs | --ideal]`
//! (environment: `VLCA_SECONDS` duration, default 6; `VLCA_OSC_HZ` gains ω = 2π f, ζ = 1;
//! `VLCA_HOST_LATENCY` host transport latency in force periods, default the simulator's 1)

use nalgebra::Vector2;
use vlca_leg::model::{JointSpring, LegModel, LegParams, UP_DOWN_CENTER_M};
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};

/// The q currents and elastomer forces of both actuators, for the progress lines.
fn actuators(sim: &LegSim) -> String {
    let (a, b) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("b"));
    format!(
        "iq {:.2} {:.2} F {:.0} {:.0}",
        a.i_q_a, b.i_q_a, a.elastomer_force_n, b.elastomer_force_n
    )
}

fn main() {
    // `--springs`: the leg with the parallel springs tuned for this motion (beyond the paper).
    let springs = if std::env::args().any(|a| a == "--springs") {
        JointSpring::tuned_for_up_down(&LegModel::new(LegParams::default()))
    } else {
        [JointSpring::default(); 2]
    };
    let mut sim = LegSim::new(LegSimConfig {
        leg: LegParams {
            springs,
            ..LegParams::default()
        },
        sensors: if std::env::args().any(|a| a == "--ideal") {
            vlca_sim::sensors::SensorParams::noiseless()
        } else {
            vlca_sim::sensors::SensorParams::default()
        },
        host_latency_periods: std::env::var("VLCA_HOST_LATENCY")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(LegSimConfig::default().host_latency_periods),
        ..LegSimConfig::default()
    })
    .expect("leg");
    let center = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
    // Hold first, then move.
    sim.hold_and_enable(sim.state().hip_m, OscGains::tracking())
        .expect("enable");
    for k in 1..=10 {
        sim.step_until(0.02 + 0.1 * k as f64);
        let s = sim.state();
        println!(
            "hold {} tau {:.1} {:.1} cmd {:.1} {:.1} hip {:.4} {:.4}",
            actuators(&sim),
            s.tau_nm[0],
            s.tau_nm[1],
            s.tau_cmd_nm[0],
            s.tau_cmd_nm[1],
            s.hip_m[0],
            s.hip_m[1]
        );
    }
    let s = sim.state();
    println!(
        "after hold: hip {:?} tau {:?} cmd {:?}",
        s.hip_m, s.tau_nm, s.tau_cmd_nm
    );
    // VLCA_OSC_HZ=<f> replaces the tracking gains by ω = 2π f, ζ = 1 in both axes.
    let gains = std::env::var("VLCA_OSC_HZ")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .map_or_else(OscGains::tracking, |f| {
            let w = std::f64::consts::TAU * f;
            OscGains {
                kp: Vector2::new(w * w, w * w),
                kd: Vector2::new(2.0 * w, 2.0 * w),
            }
        });
    let mut h = sim.osc_for(Trajectory::up_down(center, 0.3, 1.7), gains);
    // `-- <hz>` sets the OSC's velocity low-pass, `-- none` removes it.
    if let Some(a) = std::env::args()
        .nth(1)
        .filter(|a| a != "--ideal" && a != "--springs")
    {
        h.velocity_filter_hz = a.parse().ok();
    }
    sim.set_host_osc(Some(h));
    let t0 = sim.time_s();
    let mut worst: f64 = 0.0;
    let mut sum2 = 0.0;
    let mut n: f64 = 0.0;
    let mut peak_power: f64 = 0.0;
    let (mut iq2, mut icmd2) = ([0.0f64; 2], [0.0f64; 2]);
    let mut k = 0;
    // VLCA_SECONDS=<s> sets the duration of the motion (default 6 s).
    let duration = std::env::var("VLCA_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(6.0);
    let mut derate_at: Option<f64> = None;
    let mut worst_after_derate: f64 = 0.0;
    while sim.time_s() < t0 + duration {
        sim.step_until(sim.time_s() + 1e-3);
        let limit = [0, 1].map(|i| {
            sim.node(i)
                .map_or(f64::NAN, |n| f64::from(n.telemetry().current_limit_a))
        });
        if derate_at.is_none() && limit.iter().any(|l| *l < 30.9) {
            derate_at = Some(sim.time_s() - t0);
        }
        let s = sim.state();
        if let Some(r) = s.hip_ref_m {
            if sim.time_s() > t0 + 1.0 {
                let e = (r - s.hip_m).norm();
                if derate_at.is_some() {
                    worst_after_derate = worst_after_derate.max(e);
                } else {
                    worst = worst.max(e);
                    sum2 += e * e;
                    n += 1.0;
                    peak_power = peak_power.max(s.joint_power_w[1]);
                    for i in 0..2 {
                        let a = sim.actuator(i).expect("actuator");
                        iq2[i] += a.i_q_a * a.i_q_a;
                        let ic = s.tau_cmd_nm[i] / s.arm_m[i] / 133.7;
                        icmd2[i] += ic * ic;
                    }
                }
            }
        }
        while let Some(f) = sim.recv() {
            if let Ok((node, m)) = vlca_protocol::decode(&f) {
                if matches!(m, vlca_protocol::Message::Fault { .. }) {
                    println!("t {:.3} node {} {m:?}", sim.time_s(), node.raw());
                }
            }
        }
        k += 1;
        if k % 100 == 0 && sim.time_s() < t0 + 1.0 {
            let (a, b) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("b"));
            println!(
                "   {} defl {:.2} {:.2} mm bus {:.1} V q {:.3} {:.3}",
                actuators(&sim),
                a.deflection_m * 1e3,
                b.deflection_m * 1e3,
                sim.bus_voltage_v(),
                s.q_rad[0],
                s.q_rad[1]
            );
        }
        if k % 500 == 0 && sim.time_s() < t0 + 7.0 {
            let kn = sim.actuator(1).expect("knee");
            let est = sim.node(1).expect("knee node").telemetry();
            println!(
                "   knee winding plant {:.1} C (peak {:.1}), firmware estimate {:.1} C, limit {:.1} A, i_q {:.1} A",
                kn.winding_c, kn.peak_winding_c, est.winding_temp_c, est.current_limit_a, kn.i_q_a
            );
            println!(
                "t {:.2} hip ({:+.3}, {:.3}) ref {:?} tau ({:.1}, {:.1}) cmd ({:.1}, {:.1})",
                sim.time_s(),
                s.hip_m[0],
                s.hip_m[1],
                s.hip_ref_m.map(|r| (r[0], r[1])),
                s.tau_nm[0],
                s.tau_nm[1],
                s.tau_cmd_nm[0],
                s.tau_cmd_nm[1]
            );
        }
    }
    let a = sim.actuator(0).expect("ankle");
    let b = sim.actuator(1).expect("knee");
    println!(
        "hip error before any derating: max {:.2} cm, rms {:.2} cm; knee peak power {:.0} W; peak winding ankle {:.1} C knee {:.1} C",
        worst * 100.0,
        (sum2 / n.max(1.0)).sqrt() * 100.0,
        peak_power,
        a.peak_winding_c,
        b.peak_winding_c
    );
    match derate_at {
        Some(t) => println!(
            "firmware derating from {t:.1} s of motion; hip error after that up to {:.2} cm",
            worst_after_derate * 100.0
        ),
        None => println!("no derating in {duration} s"),
    }
    let nn = n.max(1.0);
    println!(
        "before any derating: rms i_q ankle {:.1} A knee {:.1} A; rms of the commanded force as current ankle {:.1} A knee {:.1} A",
        (iq2[0] / nn).sqrt(),
        (iq2[1] / nn).sqrt(),
        (icmd2[0] / nn).sqrt(),
        (icmd2[1] / nn).sqrt()
    );
    println!("bus {:?}", sim.bus_stats());
}
