//! Experiment 10: OSC impedance on the leg with 10 kg: compliant in x, stiff in y (the
//! simulator's `OscGains::compliant_x_stiff_y`: 1 Hz in x, 6 Hz in y per unit task mass).
//!
//! A push of [`PUSH_N`] along x, then along y, each held [`PUSH_S`]; the stiffness along each
//! axis is the push over the mean hip displacement of its last half. Then a hammer impulse along
//! y ([`HAMMER_N`] for [`HAMMER_S`]): stable means the hip returns within 1 cm of its hold point
//! within 1 s and no node faults. Torque tracking: RMS and max of `τ - τ_cmd` over the hammer
//! second, both joints.

use super::leg::{leg_holding, run_osc, LegSample};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};

/// Seed of the run.
pub const SEED: u64 = 10;
/// Push force, N.
pub const PUSH_N: f64 = 40.0;
/// Push duration, s.
pub const PUSH_S: f64 = 2.0;
/// Hammer force, N, and duration, s (an impulse of 5 N·s).
pub const HAMMER_N: f64 = 1000.0;
/// Hammer duration, s.
pub const HAMMER_S: f64 = 0.005;
/// Relative band of the measured stiffness ratio around the one the gains ask for (chosen:
/// the ideal plant gives +5 %, docs/validation.md experiment 10).
pub const RATIO_TOLERANCE: f64 = 0.25;

fn mean_disp(s: &[LegSample], from: f64, to: f64, hold: Vector2<f64>) -> Vector2<f64> {
    let v: Vec<Vector2<f64>> = s
        .iter()
        .filter(|x| x.t_s >= from && x.t_s < to)
        .map(|x| x.leg.hip_m - hold)
        .collect();
    v.iter().fold(Vector2::zeros(), |a, b| a + b) / (v.len().max(1) as f64)
}

/// Runs experiment 10.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(10, "OSC impedance, 10 kg: compliant x, stiff y");
    let gains = OscGains::compliant_x_stiff_y();
    let mut sim = match leg_holding(10.0, SEED, gains) {
        Ok(s) => s,
        Err(e) => {
            r.not_reproduced = Some(format!("leg setup failed: {e}"));
            return r;
        }
    };
    let hold = sim.state().hip_m;
    let p = PUSH_S;
    let (s, faults) = run_osc(
        &mut sim,
        Trajectory::Hold(hold),
        gains,
        3.0 * p + 2.0,
        |t| {
            if t < p {
                Vector2::new(PUSH_N, 0.0)
            } else if t >= p + 0.5 && t < 2.0 * p + 0.5 {
                Vector2::new(0.0, -PUSH_N)
            } else if t >= 3.0 * p && t < 3.0 * p + HAMMER_S {
                Vector2::new(0.0, -HAMMER_N)
            } else {
                Vector2::zeros()
            }
        },
    );
    let dx = mean_disp(&s, 0.5 * p, p, hold)[0].abs();
    let dy = mean_disp(&s, 1.5 * p + 0.5, 2.0 * p + 0.5, hold)[1].abs();
    let (kx, ky) = (PUSH_N / dx, PUSH_N / dy);
    r.push(Row::reported(
        "stiffness x / y from the pushes",
        "compliant x, stiff y",
        format!("{} / {} N/m", fmt(kx, 0), fmt(ky, 0)),
    ));
    // The gains ask for (6 Hz / 1 Hz)² = 36 per unit task mass; the leg's task-space inertia
    // is not isotropic and the force loops are not infinitely stiff, hence the band. A ratio
    // outside it means the OSC or the force loop under it no longer does what it was told.
    let designed = gains.kp[1] / gains.kp[0];
    let ratio = ky / kx;
    r.push(Row::gated(
        format!(
            "stiffness ratio k_y / k_x (gains ask for {})",
            fmt(designed, 0)
        ),
        "stiff y (ratio > 1)",
        fmt(ratio, 1),
        format!(
            "{} ± {} %",
            fmt(designed, 0),
            fmt(100.0 * RATIO_TOLERANCE, 0)
        ),
        (ratio / designed - 1.0).abs() <= RATIO_TOLERANCE,
    ));
    let after: Vec<&LegSample> = s.iter().filter(|x| x.t_s >= 3.0 * p + 1.0).collect();
    let back = after
        .iter()
        .map(|x| (x.leg.hip_m - hold).norm())
        .fold(0.0, f64::max);
    let peak_dev = s
        .iter()
        .filter(|x| x.t_s >= 3.0 * p)
        .map(|x| (x.leg.hip_m - hold).norm())
        .fold(0.0, f64::max);
    r.push(Row::gated(
        "hammer 5 N·s along y: peak excursion / largest offset after 1 s / fault frames",
        "stable",
        format!(
            "{} cm / {} cm / {}",
            fmt(100.0 * peak_dev, 2),
            fmt(100.0 * back, 2),
            faults.len()
        ),
        "back within 1 cm, no fault",
        back < 0.01 && faults.is_empty(),
    ));
    let e: Vec<f64> = s
        .iter()
        .filter(|x| x.t_s >= 3.0 * p && x.t_s < 3.0 * p + 1.0)
        .flat_map(|x| {
            let d = x.leg.tau_nm - x.leg.tau_cmd_nm;
            [d[0], d[1]]
        })
        .collect();
    r.push(Row::reported(
        "torque tracking τ - τ_cmd over the hammer second, RMS / max",
        "maintained",
        format!(
            "{} / {} N·m",
            fmt(crate::signal::rms(&e), 2),
            fmt(crate::signal::max_abs(&e), 2)
        ),
    ));
    r
}
