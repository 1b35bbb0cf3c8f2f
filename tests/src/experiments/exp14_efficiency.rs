//! Experiment 14: drivetrain efficiency, 23 kg lifted 0.3 m at five durations under OSC
//! (docs/paper.md §7, Section VII-C, Fig. 9), measured the paper's way.
//!
//! Efficiency of one lift, the ankle only: the joint power, the load cell's force times the
//! linkage's moment arm times the joint velocity, over the motor shaft power, `k_τ i_q` times the
//! motor velocity, each integrated over the samples of the lift (from its start to its end,
//! the 23 kg lifted 0.3 m in the given duration: the descent and holds before and after it are
//! this experiment's set-up, not the paper's lift) where the joint power is positive (the paper
//! divides both by that time, which cancels). Gates: each lift is performed (0.27 m of the
//! 0.3 m gained, as in experiment 13) and each efficiency is the paper's 0.89 ± [`TOLERANCE`]
//! (docs/sim.md, "Loss split", says what makes it reachable). Reported: the same over both
//! joints with the true joint torque (the earlier whole-leg figure), and the ankle's figure with
//! the motor-side viscous loss `b_m ω_m²` taken out.

use super::exp13_heavy_lift::lift_trajectory;
use super::leg::{leg_holding_with, run_osc, LegSample};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_sim::drivetrain::DrivetrainParams;
use vlca_sim::elastomer::ElastomerParams;
use vlca_sim::leg_sim::LegSimConfig;
use vlca_sim::ElastomerChoice;

/// Seed of the runs.
pub const SEED: u64 = 14;
/// Payload, kg (the paper).
pub const PAYLOAD_KG: f64 = 23.0;
/// Lift durations, s (the paper: five; values ours).
pub const DURATIONS_S: [f64; 5] = [0.4, 0.6, 0.8, 1.2, 1.6];
/// The paper's measured drivetrain efficiency (docs/paper.md §7).
pub const PAPER_EFFICIENCY: f64 = 0.89;
/// Tolerance on the paper's figure (its Fig. 9 scatters by a few per cent across durations).
pub const TOLERANCE: f64 = 0.05;

/// Efficiencies of one lift.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lift {
    /// The paper's measure: the ankle, load cell × moment arm × joint velocity over k_τ i ω_m.
    pub ankle: f64,
    /// Both joints, true joint torque × joint velocity over the motor shaft power.
    pub whole_leg: f64,
    /// The ankle's measure with `b_m ω_m²` taken out of the motor power.
    pub ankle_without_b_m: f64,
    /// Height gained, m.
    pub gained_m: f64,
}

/// The ankle's joint power the paper's way (load cell × moment arm × joint velocity), W.
pub fn ankle_joint_power_w(x: &LegSample) -> f64 {
    x.act[0].load_cell_n * x.leg.arm_m[0] * x.leg.qd_rad_s[0]
}

/// Motor-side frictions of the loss-split sensitivity, N·m·s (the paper's 2.0e-4 down to
/// 1.0e-5; each with the elastomer's damping set to keep B = b_m N_m² + b_r).
pub const SENSITIVITY_B_M_NMS: [f64; 5] = [2.0e-4, 1.0e-4, 5.0e-5, 2.0e-5, 1.0e-5];
/// The lift duration of the sensitivity, s.
pub const SENSITIVITY_LIFT_S: f64 = 0.8;

/// The leg with the motor-side friction `b_m` and the elastomer damping that keeps the paper's
/// `B` (docs/sim.md, "Loss split").
pub fn leg_config_with_b_m(b_m: f64) -> LegSimConfig {
    let d = DrivetrainParams {
        b_m_nms: b_m,
        ..DrivetrainParams::default()
    };
    let n = d.n_m_rad_per_m();
    let b_total = 2.0e-4 * n * n + 2.0e4; // docs/paper.md §1
    LegSimConfig {
        payload_kg: PAYLOAD_KG,
        seed: SEED,
        drivetrain: d,
        material: ElastomerChoice::Custom(ElastomerParams::linear(5.5e6, b_total - b_m * n * n)),
        ..LegSimConfig::default()
    }
}

/// One lift of `duration_s` on the default leg.
pub fn lift(duration_s: f64) -> Result<Lift, String> {
    lift_with(
        LegSimConfig {
            payload_kg: PAYLOAD_KG,
            seed: SEED,
            ..LegSimConfig::default()
        },
        duration_s,
    )
}

/// One lift of `duration_s` on the leg of `config`.
pub fn lift_with(config: LegSimConfig, duration_s: f64) -> Result<Lift, String> {
    let gains = OscGains::tracking();
    let b_m = config.drivetrain.b_m_nms;
    let mut sim = leg_holding_with(config, gains).map_err(|e| e.to_string())?;
    let start = sim.state().hip_m;
    let traj: Trajectory = lift_trajectory(start, (0.3, duration_s));
    let (s, faults) = run_osc(&mut sim, traj, gains, 3.0 + duration_s + 1.0, |_| {
        Vector2::zeros()
    });
    if !faults.is_empty() {
        return Err(format!("faults {faults:?}"));
    }
    if s.is_empty() {
        return Err("no samples".into());
    }
    let (mut out, mut inp, mut visc) = (0.0, 0.0, 0.0);
    let (mut out_all, mut inp_all) = (0.0, 0.0);
    let t0 = super::exp13_heavy_lift::lift_start_s((0.3, duration_s));
    for x in s.iter().filter(|x| x.t_s >= t0 && x.t_s <= t0 + duration_s) {
        let p = ankle_joint_power_w(x);
        if p > 0.0 {
            let w = x.act[0].motor_vel_rad_s;
            out += p;
            inp += x.act[0].motor_torque_nm * w;
            visc += b_m * w * w;
        }
        for i in 0..2 {
            let p_joint = x.leg.joint_power_w[i];
            if p_joint > 0.0 {
                out_all += p_joint;
                inp_all += x.act[i].motor_torque_nm * x.act[i].motor_vel_rad_s;
            }
        }
    }
    let gained_m = s.last().map_or(f64::NAN, |x| {
        x.leg.hip_m[1] - super::exp13_heavy_lift::BOTTOM_M
    });
    Ok(Lift {
        ankle: out / inp,
        whole_leg: out_all / inp_all,
        ankle_without_b_m: out / (inp - visc),
        gained_m,
    })
}

fn joined(v: &[f64], dec: usize) -> String {
    v.iter()
        .map(|e| fmt(*e, dec))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// Runs experiment 14.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(14, "Drivetrain efficiency, 23 kg at five durations");
    let mut lifts = Vec::new();
    for d in DURATIONS_S {
        match lift(d) {
            Ok(l) => lifts.push(l),
            Err(e) => {
                r.not_reproduced = Some(format!("lift in {d} s failed: {e}"));
                return r;
            }
        }
    }
    let ankle: Vec<f64> = lifts.iter().map(|l| l.ankle).collect();
    let heights: Vec<f64> = lifts.iter().map(|l| l.gained_m).collect();
    r.push(Row::gated(
        format!(
            "ankle efficiency per lift ({} s), load cell × arm × q̇ over k_τ i ω_m",
            joined(&DURATIONS_S, 1)
        ),
        "≈ 0.89",
        joined(&ankle, 3),
        "0.89 ± 0.05, every lift",
        ankle
            .iter()
            .all(|e| (e - PAPER_EFFICIENCY).abs() <= TOLERANCE),
    ));
    r.push(Row::gated(
        "lift performed: height gained per lift",
        "0.3 m",
        joined(&heights, 3),
        "≥ 0.27 m each",
        heights.iter().all(|h| *h >= 0.27),
    ));
    r.push(Row::reported(
        "both joints, true joint torque × q̇ over motor shaft power, per lift",
        "-",
        joined(&lifts.iter().map(|l| l.whole_leg).collect::<Vec<_>>(), 3),
    ));
    let mut sens = Vec::new();
    for b_m in SENSITIVITY_B_M_NMS {
        match lift_with(leg_config_with_b_m(b_m), SENSITIVITY_LIFT_S) {
            Ok(l) => sens.push(format!("{b_m:.0e}: {}", fmt(l.ankle, 3))),
            Err(e) => {
                r.not_reproduced = Some(format!("sensitivity lift with b_m {b_m:e} failed: {e}"));
                return r;
            }
        }
    }
    r.push(Row::reported(
        format!(
            "loss-split sensitivity: ankle efficiency of the {} s lift per b_m N·m·s (B kept)",
            fmt(SENSITIVITY_LIFT_S, 1)
        ),
        "b_m 2e-4 (paper's split)",
        sens.join(", "),
    ));
    r.push(Row::reported(
        "ankle, with the motor-side viscous loss b_m ω_m² removed from the motor power",
        "-",
        joined(
            &lifts
                .iter()
                .map(|l| l.ankle_without_b_m)
                .collect::<Vec<_>>(),
            3,
        ),
    ));
    r
}
