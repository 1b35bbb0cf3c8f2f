//! Experiment 14: drivetrain efficiency, 23 kg lifted 0.3 m at five durations under OSC
//! (docs/paper.md §7: joint power / motor power averaged over positive mechanical power, about
//! 0.89).
//!
//! Efficiency of one lift: `∫ τ q̇ dt / ∫ τ_m ω_m dt` over the samples where the joint's
//! mechanical power is positive, summed over both joints. Each lift must be performed (0.27 m of
//! the 0.3 m gained), and the efficiency must agree with the simulator's
//! screw efficiency model within [`TOLERANCE`]: the rest of the drivetrain (viscous `b_m`, the
//! elastomer's damping, the reflected inertia's kinetic energy) takes a few per cent more.

use super::exp13_heavy_lift::lift_trajectory;
use super::leg::{leg_holding, run_osc};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_sim::drivetrain::{DrivetrainParams, Efficiency};

/// Seed of the runs.
pub const SEED: u64 = 14;
/// Payload, kg (the paper).
pub const PAYLOAD_KG: f64 = 23.0;
/// Lift durations, s (the paper: five; values ours).
pub const DURATIONS_S: [f64; 5] = [0.4, 0.6, 0.8, 1.2, 1.6];
/// Agreement with the modelled efficiency.
pub const TOLERANCE: f64 = 0.05;

/// The screw's forward efficiency the simulator models by default.
pub fn modelled_efficiency() -> f64 {
    match DrivetrainParams::default().efficiency {
        Efficiency::Constant(e) => e,
        Efficiency::PowerFlow { forward, .. } => forward,
    }
}

/// Efficiency of one lift of `duration_s`, the height gained (m), and the efficiency with the
/// motor-side viscous loss `b_m ω_m²` taken out of the motor power (the screw's share).
pub fn lift(duration_s: f64) -> Result<(f64, f64, f64), String> {
    let gains = OscGains::tracking();
    let mut sim = leg_holding(PAYLOAD_KG, SEED, gains).map_err(|e| e.to_string())?;
    let start = sim.state().hip_m;
    let traj: Trajectory = lift_trajectory(start, (0.3, duration_s));
    let (s, faults) = run_osc(&mut sim, traj, gains, 3.0 + duration_s + 1.0, |_| {
        Vector2::zeros()
    });
    if !faults.is_empty() {
        return Err(format!("faults {faults:?}"));
    }
    let b_m = crate::paper_model::ActuatorParams::PAPER.b_m_nms;
    let (mut out, mut inp, mut visc) = (0.0, 0.0, 0.0);
    for x in &s {
        for i in 0..2 {
            let p_joint = x.leg.joint_power_w[i];
            if p_joint > 0.0 {
                out += p_joint;
                let w = x.act[i].motor_vel_rad_s;
                inp += x.act[i].motor_torque_nm * w;
                visc += b_m * w * w;
            }
        }
    }
    let gained = s.last().map_or(f64::NAN, |x| {
        x.leg.hip_m[1] - super::exp13_heavy_lift::BOTTOM_M
    });
    Ok((out / inp, gained, out / (inp - visc)))
}

/// Runs experiment 14.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(14, "Drivetrain efficiency, 23 kg at five durations");
    let eta = modelled_efficiency();
    let mut all = Vec::new();
    let mut heights = Vec::new();
    let mut screw = Vec::new();
    for d in DURATIONS_S {
        match lift(d) {
            Ok((e, h, sc)) => {
                all.push(e);
                heights.push(h);
                screw.push(sc);
            }
            Err(e) => {
                r.not_reproduced = Some(format!("lift in {d} s failed: {e}"));
                return r;
            }
        }
    }
    r.push(Row::reported(
        format!(
            "efficiency per lift ({} s)",
            DURATIONS_S
                .iter()
                .map(|d| fmt(*d, 1))
                .collect::<Vec<_>>()
                .join(" / ")
        ),
        "≈ 0.89",
        all.iter()
            .map(|e| fmt(*e, 3))
            .collect::<Vec<_>>()
            .join(" / "),
    ));
    r.push(Row::gated(
        "lift performed: height gained per lift",
        "0.3 m",
        heights
            .iter()
            .map(|h| fmt(*h, 3))
            .collect::<Vec<_>>()
            .join(" / "),
        "≥ 0.27 m each",
        heights.iter().all(|h| *h >= 0.27),
    ));
    r.push(Row::reported(
        "same with the motor-side viscous loss b_m ω_m² removed from the motor power",
        "-",
        screw
            .iter()
            .map(|e| fmt(*e, 3))
            .collect::<Vec<_>>()
            .join(" / "),
    ));
    let mean = crate::signal::mean(&all);
    r.push(Row::gated(
        "mean efficiency vs the modelled screw efficiency",
        "0.89",
        format!("{} (model {})", fmt(mean, 3), fmt(eta, 2)),
        "within ±0.05 of the model, every lift",
        all.iter().all(|e| (e - eta).abs() <= TOLERANCE),
    ));
    r
}
