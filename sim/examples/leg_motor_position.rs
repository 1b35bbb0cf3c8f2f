//! The paper's motor-position mode on the leg (`docs/paper.md` §7): 10 kg, 2 Hz, 0.32 m. The host
//! holds the leg under OSC, then stops it and streams `MotorPositionSetpoint` frames every
//! millisecond: hip sine -> inverse kinematics -> linkage lengths -> motor angles
//! `θ = θ_0 + N_m (L(q) - L(q_0))`, from the motor positions the nodes reported. Prints the
//! knee's peak mechanical power per cycle, the ankle torque and the hip error.
//!
//! `cargo run -p vlca-sim --release --example leg_motor_position [-- <cycles>]`

use nalgebra::Vector2;
use vlca_leg::model::UP_DOWN_CENTER_M;
use vlca_leg::osc::OscGains;
use vlca_protocol::{decode, Message, TelemetrySlot};
use vlca_sim::drivetrain::DrivetrainParams;
use vlca_sim::leg_sim::{LegSim, LegSimConfig, ANKLE_NODE_ID, KNEE_NODE_ID};

fn main() {
    let cycles: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    let (freq, travel) = (2.0, 0.32);
    let center = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
    let mut sim = LegSim::new(LegSimConfig::default()).expect("leg");
    sim.hold_and_enable(center, OscGains::tracking())
        .expect("enable");
    sim.step_until(1.0);
    // Motor positions from telemetry.
    let mut theta0 = [None, None];
    while sim.time_s() < 1.1 {
        sim.step_until(sim.time_s() + 1e-3);
        while let Some(f) = sim.recv() {
            if let Ok((node, Message::Telemetry(t))) = decode(&f) {
                if let TelemetrySlot::MotorPosition { pos_rad } = t.slot {
                    match node.raw() {
                        ANKLE_NODE_ID => theta0[0] = Some(f64::from(pos_rad)),
                        KNEE_NODE_ID => theta0[1] = Some(f64::from(pos_rad)),
                        _ => {}
                    }
                }
            }
        }
    }
    let (Some(ta), Some(tk)) = (theta0[0], theta0[1]) else {
        println!("no motor-position telemetry");
        return;
    };
    let theta0 = [ta, tk];
    sim.set_host_osc(None);
    let model = *sim.model();
    let links = sim.linkages();
    let n_m = DrivetrainParams::default().n_m_rad_per_m();
    let q0 = sim.state().q_rad;
    let hip_at = |t: f64| {
        center + Vector2::new(0.0, 0.5 * travel * (std::f64::consts::TAU * freq * t).sin())
    };
    let target = |t: f64| -> Option<[f64; 2]> {
        let q = model.ik(hip_at(t))?;
        Some([0, 1].map(|i| theta0[i] + n_m * (links[i].length_m(q[i]) - links[i].length_m(q0[i]))))
    };
    let dt = 1e-3;
    let t_start = sim.time_s();
    let period = 1.0 / freq;
    let mut peaks = vec![f64::MIN; cycles];
    let (mut ankle_tau, mut err_max, mut faults) = (0.0f64, 0.0f64, 0);
    while sim.time_s() < t_start + cycles as f64 * period - 1e-9 {
        let t = sim.time_s() - t_start;
        let (Some(a), Some(b)) = (target(t), target(t + dt)) else {
            println!("outside the workspace");
            return;
        };
        for (i, id) in [ANKLE_NODE_ID, KNEE_NODE_ID].into_iter().enumerate() {
            let msg = Message::MotorPositionSetpoint {
                pos_rad: a[i] as f32,
                vel_rad_s: ((b[i] - a[i]) / dt) as f32,
                current_ff_a: 0.0,
            };
            sim.send_message(id, &msg).expect("send");
        }
        sim.step_until(sim.time_s() + dt);
        let s = sim.state();
        let c = ((t / period) as usize).min(cycles - 1);
        peaks[c] = peaks[c].max(s.joint_power_w[1]);
        ankle_tau = ankle_tau.max(s.tau_nm[0].abs());
        if std::env::var("VLCA_TRACE").is_ok() && (t * 1000.0).round() as u64 % 50 == 0 {
            let (a, k) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("k"));
            println!(
                "t {t:.3} hip ({:+.3}, {:.3}) ref {:.3} i_q {:.1} / {:.1} A F {:.0} / {:.0} N",
                s.hip_m[0],
                s.hip_m[1],
                hip_at(t + dt)[1],
                a.i_q_a,
                k.i_q_a,
                a.elastomer_force_n,
                k.elastomer_force_n
            );
        }
        if t > period {
            err_max = err_max.max((hip_at(t + dt) - s.hip_m).norm());
        }
        while let Some(f) = sim.recv() {
            if let Ok((node, m @ Message::Fault { .. })) = decode(&f) {
                println!("t {:.3} node {} {m:?}", sim.time_s(), node.raw());
                faults += 1;
            }
        }
    }
    let later: Vec<f64> = peaks.iter().skip(1).copied().collect();
    let mean = later.iter().sum::<f64>() / later.len().max(1) as f64;
    let (a, k) = (sim.actuator(0).expect("a"), sim.actuator(1).expect("k"));
    println!(
        "knee peak power per cycle after the first: mean {mean:.0} W, max {:.0} W; ankle torque up to {ankle_tau:.0} N.m; hip error after the first cycle up to {:.2} cm; faults {faults}; winding {:.1} / {:.1} C",
        later.iter().copied().fold(f64::MIN, f64::max),
        err_max * 100.0,
        a.peak_winding_c,
        k.peak_winding_c
    );
}
