//! Experiment 6: joint position step, the VLCA's elastomer against a steel-spring SEA with the
//! same parameters except the spring: 11 % of the elastomer's stiffness and a total damping of
//! 8000 N·s/m, drivetrain friction only (docs/paper.md §3).
//!
//! Both run the firmware's joint-position mode (joint encoder for position, motor velocity for
//! damping, the paper's scheme), commanded by `JointPositionSetpoint` frames, with the same
//! gains tuned for the actuator with its load ([`load_tuned_gains`], written by `ParamWrite`
//! frames as a user tunes a joint: the firmware's defaults are for the bare rotor). The output is
//! a free mass of [`LOAD_KG`] on the screw axis, the reflected mass of the leg with 10 kg (the
//! paper: 1500 to 2500 kg depending on posture); the joint angle is `x_o / r` with the
//! firmware's moment arm `r`.
//!
//! Gates (docs/validation.md): the elastomer's step is well damped, overshoot at most
//! [`MAX_OVERSHOOT_PCT`] (the paper gives no figure: its Fig. 6(d) shows the elastomer's step
//! settling without visible oscillation, and 10 % is the overshoot of a second-order response
//! at ζ ≈ 0.6, below which a step rings visibly); and the elastomer version has both less
//! overshoot and a shorter settling time (to within 5 % of the step) than the steel spring.

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use vlca_protocol::{Message, ParamId};
use vlca_sim::elastomer::ElastomerParams;
use vlca_sim::{ActuatorSimConfig, ElastomerChoice, Output};

/// Seed of the runs.
pub const SEED: u64 = 6;
/// Reflected load on the screw axis, kg (the paper: 1500-2500 kg with 10 kg on the leg).
pub const LOAD_KG: f64 = 2000.0;
/// Joint step, rad.
pub const STEP_RAD: f64 = 0.05;
/// Observation window after the step, s.
pub const WINDOW_S: f64 = 4.0;
/// Settling band, fraction of the step.
pub const BAND: f64 = 0.05;
/// Joint-position stiffness of the test, N·m/rad (the firmware's default).
pub const KP_NM_PER_RAD: f64 = 300.0;
/// Damping ratio the load-tuned damping aims at.
pub const ZETA: f64 = 0.7;
/// Largest overshoot of a well-damped step, % of the step.
pub const MAX_OVERSHOOT_PCT: f64 = 10.0;
/// Moment arm of the test's joint, m (the firmware's default constant arm).
pub const ARM_M: f64 = 0.0458;

/// The joint-position gains (K_p, K_d) for the actuator with its load: K_p the firmware's
/// default, `K_d = 2 ζ √(K_p J)` with `J = (J_m N_m² + m_r + LOAD_KG) r²`, the paper's reflected
/// drivetrain mass (docs/paper.md §1) plus the load, seen at the joint.
pub fn load_tuned_gains() -> (f64, f64) {
    let p = crate::paper_model::ActuatorParams::PAPER;
    let j = (p.reflected_mass_kg() + LOAD_KG) * ARM_M * ARM_M;
    (KP_NM_PER_RAD, 2.0 * ZETA * (KP_NM_PER_RAD * j).sqrt())
}

/// Step response figures: (overshoot % of the step, settling time s, final error % of step).
pub fn step(material: ElastomerChoice) -> Result<(f64, f64, f64), RigError> {
    let k = material.params().k0_n_per_m;
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::FreeMass {
            mass_kg: LOAD_KG,
            damping_ns_per_m: 0.0,
            arm_m: ARM_M,
        },
        material,
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    // The host tells the firmware its spring's stiffness before enabling (parameter frame).
    rig.write_param(ParamId::StiffnessNPerM, k as f32)?;
    let (kp, kd) = load_tuned_gains();
    rig.write_param(ParamId::JointKp, kp as f32)?;
    rig.write_param(ParamId::JointKd, kd as f32)?;
    rig.enable()?;
    let cmd = |q: f64| {
        Some((
            Message::JointPositionSetpoint {
                pos_rad: q as f32,
                vel_rad_s: 0.0,
                ff_torque_nm: 0.0,
            },
            q,
        ))
    };
    for _ in 0..500 {
        rig.step(cmd(0.0))?;
    }
    let q0 = f64::from(rig.telemetry.joint_pos_rad);
    let target = q0 + STEP_RAD;
    let t0 = rig.time_s();
    let mut qs = Vec::new();
    while rig.time_s() < t0 + WINDOW_S - 1e-9 {
        let s = rig.step(cmd(target))?;
        // Truth of the output: joint angle = x_o / r.
        qs.push((s.t_s - t0, s.truth.output_pos_m / ARM_M));
    }
    rig.check_no_fault()?;
    let q_start = qs.first().map_or(0.0, |x| x.1);
    let overshoot = qs
        .iter()
        .map(|&(_, q)| (q - q_start - STEP_RAD) / STEP_RAD)
        .fold(f64::NEG_INFINITY, f64::max)
        .max(0.0);
    let settle = qs
        .iter()
        .rev()
        .find(|&&(_, q)| ((q - q_start - STEP_RAD) / STEP_RAD).abs() > BAND)
        .map_or(0.0, |&(t, _)| t);
    let final_err = qs
        .last()
        .map_or(f64::NAN, |&(_, q)| (q - q_start - STEP_RAD) / STEP_RAD);
    Ok((100.0 * overshoot, settle, 100.0 * final_err))
}

/// The steel-spring SEA: 11 % of k_r, and spring damping chosen so that the total (the
/// simulated drivetrain's `b_m N_m²` + spring) is the paper's 8000 N·s/m.
pub fn steel_spring() -> ElastomerChoice {
    let p = crate::paper_model::ActuatorParams::PAPER;
    let drivetrain = vlca_sim::drivetrain::DrivetrainParams::default().reflected_damping_ns_per_m();
    ElastomerChoice::Custom(ElastomerParams::linear(
        0.11 * p.k_r_n_per_m,
        8000.0 - drivetrain,
    ))
}

/// Runs experiment 6.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(6, "Joint position step: VLCA vs steel-spring SEA");
    let (vlca, sea) = match (step(ElastomerChoice::PaperLinear), step(steel_spring())) {
        (Ok(a), Ok(b)) => (a, b),
        (a, b) => {
            let e = [a.err(), b.err()]
                .into_iter()
                .flatten()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ");
            r.not_reproduced = Some(format!("run failed: {e}"));
            return r;
        }
    };
    let (kp, kd) = load_tuned_gains();
    r.push(Row::reported(
        "load-tuned joint gains K_p / K_d (ζ 0.7 on the loaded joint)",
        "-",
        format!("{} N·m/rad / {} N·m·s/rad", fmt(kp, 0), fmt(kd, 1)),
    ));
    r.push(Row::gated(
        "VLCA: overshoot",
        "well damped (Fig. 6(d))",
        format!("{} %", fmt(vlca.0, 1)),
        "≤ 10 %",
        vlca.0 <= MAX_OVERSHOOT_PCT,
    ));
    r.push(Row::reported(
        "VLCA: overshoot / 5 % settling time / final error",
        "better",
        format!(
            "{} % / {} s / {} %",
            fmt(vlca.0, 1),
            fmt(vlca.1, 3),
            fmt(vlca.2, 2)
        ),
    ));
    r.push(Row::reported(
        "steel-spring SEA: overshoot / 5 % settling time / final error",
        "oscillates",
        format!(
            "{} % / {} s / {} %",
            fmt(sea.0, 1),
            fmt(sea.1, 3),
            fmt(sea.2, 2)
        ),
    ));
    r.push(Row::gated(
        "elastomer: less overshoot and shorter settling",
        "holds",
        format!(
            "{} < {} %, {} < {} s",
            fmt(vlca.0, 1),
            fmt(sea.0, 1),
            fmt(vlca.1, 3),
            fmt(sea.1, 3)
        ),
        "both hold",
        vlca.0 < sea.0 && vlca.1 < sea.1,
    ));
    r
}
