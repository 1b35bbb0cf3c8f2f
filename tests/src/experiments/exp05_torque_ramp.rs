//! Experiment 5: torque ramp from 1 to 25 N·m in 0.1 s (the paper's Fig. "actuator test" (c)),
//! blocked output, firmware force loop with its default controller (PD_m + DOB) and, reported
//! beside it, PD_m.
//!
//! The host converts joint torque to screw force with the moment arm the firmware is configured
//! with (`τ = r F`, a constant 0.0458 m by default: 270 N·m / 5900 N, docs/paper.md §7 and §4) and
//! sends `ForceSetpoint` frames every force period; the sensed torque is `r F_k` from telemetry.
//! Error metrics run over the ramp and the 0.5 s hold after it; the gate (docs/validation.md):
//! after the ramp the error stays under 5 % of the final value.

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use crate::signal::{max_abs, rms};
use vlca_protocol::ForceController;
use vlca_sim::{ActuatorSimConfig, Output};

/// Seed of the runs.
pub const SEED: u64 = 5;
/// Start and end torque, N·m (the paper).
pub const TORQUE_NM: (f64, f64) = (1.0, 25.0);
/// Ramp duration, s (the paper).
pub const RAMP_S: f64 = 0.1;
/// Hold after the ramp over which the post-ramp error is checked, s.
pub const HOLD_S: f64 = 0.5;

/// Errors of one ramp run: (RMS over ramp and hold, max over ramp and hold, max after the ramp),
/// N·m.
pub fn ramp(c: ForceController) -> Result<(f64, f64, f64), RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    let arm_m = f64::from(rig.sim.node().config().joint.moment_arm.arm_m[0]);
    rig.enable()?;
    rig.select_controller(c)?;
    let f = |tau: f64| Rig::force(tau / arm_m, 0.0);
    for _ in 0..1000 {
        rig.step(f(TORQUE_NM.0))?;
    }
    let t0 = rig.time_s();
    let (mut all, mut after) = (Vec::new(), Vec::new());
    while rig.time_s() < t0 + RAMP_S + HOLD_S - 1e-9 {
        let t = rig.time_s() - t0;
        let tau = TORQUE_NM.0 + (TORQUE_NM.1 - TORQUE_NM.0) * (t / RAMP_S).min(1.0);
        let s = rig.step(f(tau))?;
        // The sample's setpoint is the one the node used at this step.
        let e = arm_m * (f64::from(s.telemetry.force_n) - s.setpoint);
        all.push(e);
        if s.t_s - t0 >= RAMP_S + rig.period_s() {
            after.push(e);
        }
    }
    rig.check_no_fault()?;
    Ok((rms(&all), max_abs(&all), max_abs(&after)))
}

/// Runs experiment 5.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(5, "Torque ramp 1 -> 25 N·m in 0.1 s");
    let limit = 0.05 * TORQUE_NM.1;
    for c in [ForceController::PdMDob, ForceController::PdM] {
        let name = if c == ForceController::PdM {
            "PD_m"
        } else {
            "PD_m+DOB"
        };
        match ramp(c) {
            Ok((e_rms, e_max, e_after)) => {
                r.push(Row::reported(
                    format!("{name}: RMS / max error over ramp and hold"),
                    "almost overlaps",
                    format!("{} / {} N·m", fmt(e_rms, 3), fmt(e_max, 3)),
                ));
                r.push(Row::gated(
                    format!("{name}: max error after the ramp"),
                    "-",
                    format!(
                        "{} N·m ({} %)",
                        fmt(e_after, 3),
                        fmt(100.0 * e_after / TORQUE_NM.1, 2)
                    ),
                    "< 5 % of 25 N·m",
                    e_after < limit,
                ));
            }
            Err(e) => {
                r.not_reproduced = Some(format!("{name} run failed: {e}"));
            }
        }
    }
    r
}
