//! Experiment 8: peak force, 31 A for 0.5 s with the output fixed (docs/paper.md §4), current mode.
//!
//! Reported: the load-cell force (telemetry) next to the paper's 4500 N measured and 5900 N
//! expected. Gate (validating, the paper's introduction): from room temperature (25 °C) the
//! simulated winding stays at or below 115 °C. Reported: the start temperature from which the
//! same pulse would reach the paper's "surpassed 107 °C" estimate, and 115 °C (the paper does not
//! say where its pulse started).

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use vlca_sim::{ActuatorSimConfig, Cooling, Output};

/// Seed of the run.
pub const SEED: u64 = 8;
/// Current, A (the paper).
pub const CURRENT_A: f64 = 31.0;
/// Duration, s (the paper).
pub const DURATION_S: f64 = 0.5;

/// The paper's bound on the core temperature during the pulse, °C (docs/paper.md §4).
pub const PEAK_LIMIT_C: f64 = 115.0;

/// (peak load-cell force N, mean load-cell force over the last 0.2 s N, peak winding °C,
/// firmware's winding estimate at the end °C, true q current at the end A), with the whole
/// actuator starting at `start_c`.
pub fn pulse(start_c: f64) -> Result<(f64, f64, f64, f64, f64), RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        cooling: Cooling {
            ambient_c: start_c,
            ..Cooling::on()
        },
        ..ActuatorSimConfig::default()
    })?;
    rig.enable()?;
    for _ in 0..100 {
        rig.step(Rig::current(0.0))?;
    }
    let t0 = rig.time_s();
    let (mut peak_lc, mut peak_w, mut sum, mut n) = (0.0f64, 0.0f64, 0.0, 0usize);
    let mut last = None;
    while rig.time_s() < t0 + DURATION_S - 1e-9 {
        let s = rig.step(Rig::current(CURRENT_A))?;
        let lc = f64::from(s.telemetry.load_cell_n);
        peak_lc = peak_lc.max(lc);
        peak_w = peak_w.max(s.truth.winding_c);
        if s.t_s - t0 >= DURATION_S - 0.2 {
            sum += lc;
            n += 1;
        }
        last = Some(s);
    }
    // Back to zero and let the winding peak pass (it lags the current).
    for _ in 0..2000 {
        let s = rig.step(Rig::current(0.0))?;
        peak_w = peak_w.max(s.truth.winding_c);
    }
    rig.check_no_fault()?;
    let last = last.ok_or(RigError::Timeout("pulse samples"))?;
    Ok((
        peak_lc,
        sum / n.max(1) as f64,
        peak_w,
        f64::from(last.telemetry.winding_temp_c),
        last.truth.i_q_a,
    ))
}

/// Start temperature (°C, to 0.2 K) from which the pulse's peak winding reaches `peak_c`.
pub fn start_for_peak(peak_c: f64) -> Result<f64, RigError> {
    let (mut lo, mut hi) = (-20.0, 110.0);
    while hi - lo > 0.2 {
        let mid = 0.5 * (lo + hi);
        if pulse(mid)?.2 > peak_c {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Runs experiment 8.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(8, "Peak force, 31 A for 0.5 s, output fixed");
    match pulse(25.0) {
        Ok((peak, mean, w, est, i)) => {
            r.push(Row::reported(
                "load-cell force, peak / mean of the last 0.2 s",
                "4500 N measured, 5900 N expected",
                format!("{} / {} N", fmt(peak, 0), fmt(mean, 0)),
            ));
            r.push(Row::reported(
                "q current at the end of the pulse",
                "31 A",
                format!("{} A", fmt(i, 1)),
            ));
            r.push(Row::gated(
                "peak simulated winding from 25 °C (pulse and 2 s after)",
                "below 115 °C",
                format!("{} °C", fmt(w, 1)),
                "≤ 115 °C",
                w <= PEAK_LIMIT_C,
            ));
            match (start_for_peak(107.0), start_for_peak(PEAK_LIMIT_C)) {
                (Ok(a), Ok(b)) => r.push(Row::reported(
                    "start temperature for a peak of 107 °C (the paper's estimate) / 115 °C",
                    "not stated",
                    format!("{} / {} °C", fmt(a, 0), fmt(b, 0)),
                )),
                (Err(e), _) | (_, Err(e)) => {
                    r.not_reproduced = Some(format!("start-temperature search failed: {e}"))
                }
            }
            r.push(Row::reported(
                "firmware winding estimate at the end of the pulse",
                "> 107 °C",
                format!("{} °C", fmt(est, 1)),
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("run failed: {e}")),
    }
    r
}
