//! Experiment 11: OSC up-down on the leg, 1.7 Hz, 0.3 m travel, 10 kg at the hip (docs/paper.md §7).
//!
//! The simulator's host OSC loop (docs/paper.md §7's equation) sends force setpoints to both
//! firmware nodes every millisecond. Gate (the paper): hip error under 2.5 cm, measured after
//! the first second of motion (the sine starts at mid-travel with full velocity), over a run of
//! [`DURATION_S`], which the row states, and with no derating in that run (a tracking result
//! bought with a derated leg would not be the paper's). The beyond-the-paper goal (1.0 cm) is
//! reported.

use super::leg::{hip_error, leg_holding, run_osc};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};

/// Seed of the run.
pub const SEED: u64 = 11;
/// Payload, kg (the paper).
pub const PAYLOAD_KG: f64 = 10.0;
/// Motion: frequency Hz, travel m (the paper).
pub const MOTION: (f64, f64) = (1.7, 0.3);
/// Motion duration, s (the demo's 30 s runs as well); the error is taken over the last
/// `DURATION_S - 1` s.
pub const DURATION_S: f64 = 30.0;

/// (max hip error m, RMS hip error m, peak winding °C, faults, lowest current limits A) with
/// `gains`.
pub fn up_down(gains: OscGains) -> Result<(f64, f64, f64, usize, [f64; 2]), String> {
    let mut sim = leg_holding(PAYLOAD_KG, SEED, gains).map_err(|e| e.to_string())?;
    // The simulator's up-down centre for its leg geometry (docs/sim.md).
    let c = vlca_leg::model::UP_DOWN_CENTER_M;
    let center = Vector2::new(c[0], c[1]);
    let (s, faults) = run_osc(
        &mut sim,
        Trajectory::up_down(center, MOTION.1, MOTION.0),
        gains,
        DURATION_S,
        |_| Vector2::zeros(),
    );
    let (max, rms) = hip_error(&s, 1.0);
    let peak = s
        .iter()
        .map(|x| x.act[0].winding_c.max(x.act[1].winding_c))
        .fold(0.0, f64::max);
    Ok((max, rms, peak, faults.len(), super::leg::lowest_limits(&s)))
}

/// Runs experiment 11.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(11, "OSC up-down 1.7 Hz, 0.3 m, 10 kg");
    match up_down(OscGains::tracking()) {
        Ok((max, rms, peak, faults, lim)) => {
            r.push(Row::gated(
                format!(
                    "hip error, max from 1 s to {} s (sim's tracking gains, 3 Hz ζ 1)",
                    fmt(DURATION_S, 0)
                ),
                "< 2.5 cm",
                format!(
                    "{} cm (RMS {} cm)",
                    fmt(100.0 * max, 2),
                    fmt(100.0 * rms, 2)
                ),
                "< 2.5 cm",
                max < 0.025 && faults == 0,
            ));
            let i_max = f64::from(vlca_firmware::Config::default().current.i_max_a);
            r.push(Row::gated(
                format!(
                    "no derating over the {} s run: lowest current limit ankle, knee",
                    fmt(DURATION_S, 0)
                ),
                "-",
                format!("{}, {} A", fmt(lim[0], 1), fmt(lim[1], 1)),
                format!("= {} A", fmt(i_max, 1)),
                lim.iter().all(|l| *l >= i_max - 0.01),
            ));
            r.push(Row::reported(
                "peak winding / fault frames",
                "-",
                format!("{} °C / {faults}", fmt(peak, 1)),
            ));
            r.push(Row::reported(
                "beyond the paper: hip error ≤ 1.0 cm",
                "-",
                if max <= 0.01 {
                    "reached"
                } else {
                    "not reached"
                },
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("run failed: {e}")),
    }
    r
}
