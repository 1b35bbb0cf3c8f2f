//! Experiment 12: motor-position mode on the leg, 2 Hz, 0.32 m travel, 10 kg (docs/paper.md §7).
//!
//! The host stops the OSC loop and streams `MotorPositionSetpoint` frames to both nodes every
//! millisecond: the hip trajectory is mapped to joint angles (inverse kinematics), to linkage
//! lengths, and to motor angles `θ = θ_0 + N_m (L(q) - L(q_0))` from the motor positions the
//! nodes reported in telemetry at the start. Reported (the paper: about 305 W repeatedly, 360 W
//! predicted): the knee's peak mechanical power per cycle, mean over the cycles after the first.
//! Gate: the motion is performed (every cycle after the first travels the commanded 0.32 m
//! within 10 % and the hip stays within 5 cm of the commanded sine, twice the paper's OSC bound
//! since this mode has no gravity or dynamics model) without a fault, so that the power figure
//! is that of the motion.

use super::leg::{drain_faults, leg_holding, LegSample};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::OscGains;
use vlca_protocol::{decode, Message, TelemetrySlot};
use vlca_sim::leg_sim::{LegSim, ANKLE_NODE_ID, KNEE_NODE_ID};

/// Seed of the run.
pub const SEED: u64 = 12;
/// Motion: frequency Hz, travel m (the paper).
pub const MOTION: (f64, f64) = (2.0, 0.32);
/// Number of cycles.
pub const CYCLES: usize = 5;

/// Motor positions from the telemetry slot 3 of each node, after `seconds` of listening.
fn motor_positions(sim: &mut LegSim, seconds: f64) -> [Option<f64>; 2] {
    let mut out = [None, None];
    let end = sim.time_s() + seconds;
    while sim.time_s() < end {
        sim.step_until(sim.time_s() + 1e-3);
        while let Some(f) = sim.recv() {
            if let Ok((node, Message::Telemetry(t))) = decode(&f) {
                if let TelemetrySlot::MotorPosition { pos_rad } = t.slot {
                    let i = match node.raw() {
                        ANKLE_NODE_ID => 0,
                        KNEE_NODE_ID => 1,
                        _ => continue,
                    };
                    out[i] = Some(f64::from(pos_rad));
                }
            }
        }
    }
    out
}

/// (mean per-cycle peak knee power W, max knee power W, max ankle torque N·m, max hip error m,
/// the cycle hip travel farthest from the commanded m, fault frames, lowest current limits A).
#[allow(clippy::type_complexity)]
pub fn motion() -> Result<(f64, f64, f64, f64, f64, usize, [f64; 2]), String> {
    let mut sim = leg_holding(10.0, SEED, OscGains::tracking()).map_err(|e| e.to_string())?;
    let n_m = crate::paper_model::ActuatorParams::PAPER.n_m_rad_per_m;
    let model = *sim.model();
    let links = sim.linkages();
    let q0 = sim.state().q_rad;
    let center = sim.state().hip_m;
    // Switch to motor-position mode: first a setpoint at the present motor positions.
    let theta0 = motor_positions(&mut sim, 0.05);
    let (Some(t0a), Some(t0k)) = (theta0[0], theta0[1]) else {
        return Err("no motor-position telemetry".into());
    };
    sim.set_host_osc(None);
    let theta0 = [t0a, t0k];
    let target = |t: f64| -> Option<[f64; 2]> {
        let hip = center
            + Vector2::new(
                0.0,
                0.5 * MOTION.1 * (2.0 * core::f64::consts::PI * MOTION.0 * t).sin(),
            );
        let q = model.ik(hip)?;
        Some([0, 1].map(|i| theta0[i] + n_m * (links[i].length_m(q[i]) - links[i].length_m(q0[i]))))
    };
    let dt = 1e-3;
    let t_start = sim.time_s();
    let duration = CYCLES as f64 / MOTION.0;
    let mut samples = Vec::new();
    let mut faults = 0;
    while sim.time_s() < t_start + duration - 1e-9 {
        let t = sim.time_s() - t_start;
        let (Some(a), Some(b)) = (target(t), target(t + dt)) else {
            return Err("trajectory outside the workspace".into());
        };
        for (i, id) in [ANKLE_NODE_ID, KNEE_NODE_ID].into_iter().enumerate() {
            sim.send_message(
                id,
                &Message::MotorPositionSetpoint {
                    pos_rad: a[i] as f32,
                    vel_rad_s: ((b[i] - a[i]) / dt) as f32,
                },
            )
            .map_err(|e| e.to_string())?;
        }
        sim.step_until(sim.time_s() + dt);
        let (Some(x), Some(y)) = (sim.actuator(0), sim.actuator(1)) else {
            break;
        };
        let mut leg = sim.state();
        // Reference for the error: the commanded hip.
        leg.hip_ref_m = Some(
            center
                + Vector2::new(
                    0.0,
                    0.5 * MOTION.1 * (2.0 * core::f64::consts::PI * MOTION.0 * t).sin(),
                ),
        );
        samples.push(LegSample {
            t_s: t,
            leg,
            act: [x, y],
            limit_a: super::leg::current_limits(&sim),
        });
        faults += drain_faults(&mut sim).len();
    }
    let period = 1.0 / MOTION.0;
    let peaks: Vec<f64> = (1..CYCLES)
        .map(|c| {
            samples
                .iter()
                .filter(|s| s.t_s >= c as f64 * period && s.t_s < (c + 1) as f64 * period)
                .map(|s| s.leg.joint_power_w[1])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let mean_peak = crate::signal::mean(&peaks);
    let max_knee = samples
        .iter()
        .map(|s| s.leg.joint_power_w[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let ankle_tau = samples
        .iter()
        .map(|s| s.leg.tau_nm[0].abs())
        .fold(0.0, f64::max);
    let (err, _) = super::leg::hip_error(&samples, period);
    // Hip travel (peak to peak in y) of each cycle after the first.
    let travel = (1..CYCLES)
        .map(|c| {
            let ys: Vec<f64> = samples
                .iter()
                .filter(|s| s.t_s >= c as f64 * period && s.t_s < (c + 1) as f64 * period)
                .map(|s| s.leg.hip_m[1])
                .collect();
            ys.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - ys.iter().copied().fold(f64::INFINITY, f64::min)
        })
        .fold(f64::INFINITY, |a: f64, b| {
            // Keep the cycle farthest from the commanded travel.
            if (b - MOTION.1).abs() > (a - MOTION.1).abs() || a.is_infinite() {
                b
            } else {
                a
            }
        });
    let lim = super::leg::lowest_limits(&samples);
    Ok((mean_peak, max_knee, ankle_tau, err, travel, faults, lim))
}

/// Runs experiment 12.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(12, "Motor-position mode 2 Hz, 0.32 m, 10 kg");
    match motion() {
        Ok((mean_peak, max_knee, ankle, err, travel, faults, lim)) => {
            r.push(Row::reported(
                "lowest current limit (thermal derating) ankle, knee",
                "-",
                format!("{}, {} A", fmt(lim[0], 1), fmt(lim[1], 1)),
            ));
            r.push(Row::reported(
                "knee mechanical power, mean per-cycle peak / max",
                "≈ 305 W (360 W predicted), up to 310 W",
                format!("{} / {} W", fmt(mean_peak, 0), fmt(max_knee, 0)),
            ));
            r.push(Row::reported(
                "ankle torque, max",
                "up to 250 N·m",
                format!("{} N·m", fmt(ankle, 0)),
            ));
            // The power figure is the motion's only if the leg did the motion: every cycle after
            // the first travels the commanded 0.32 m within 10 %, the hip stays within 5 cm of
            // the commanded sine (twice the paper's OSC bound: this mode has no gravity or
            // dynamics model), and no node faults.
            r.push(Row::gated(
                "motion performed: worst cycle's hip travel / hip error after cycle 1 / faults",
                "0.32 m",
                format!(
                    "{} m / {} cm / {faults}",
                    fmt(travel, 3),
                    fmt(100.0 * err, 2)
                ),
                "0.32 m ± 10 %, < 5 cm, no fault",
                (travel - MOTION.1).abs() <= 0.1 * MOTION.1 && err < 0.05 && faults == 0,
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("run failed: {e}")),
    }
    r
}
