//! Experiment 2: closed-loop force frequency response of PD_m, PID_m and PD_m + DOB, measured
//! by chirp with the firmware in the loop, against the paper's analytic closed-loop transfer
//! functions with the loop delay.
//!
//! Gates (docs/validation.md, experiment 2): PD_m -3 dB bandwidth at the paper's 70 Hz ± 10 %
//! (docs/paper.md §2); measured within 2 dB of
//! the analytic closed loop up to 100 Hz for each controller. The analytic loops use the paper's
//! gains, the DOB's Q at 60 Hz (the experiment's value), and the loop delay of this implementation,
//! [`implementation_loop_delay_s`], computed from the configuration (not fitted). The paper's own
//! T = 1 ms is reported beside it.

use super::closed_loop::{measured, CHIRP};
use crate::complex::{Complex, ComplexExt};
use crate::freq::{bandwidth_hz, resonant_peak};
use crate::ident::{max_deviation, FrfPoint};
use crate::paper_model::{Controller, ForceLoop};
use crate::report::{fmt, ExperimentResult, Row};
use vlca_protocol::ForceController;

/// The paper's loop delay, s: one 1 kHz sample (docs/paper.md §2).
pub const PAPER_LOOP_DELAY_S: f64 = 1.0e-3;

/// The loop delay of the firmware-plus-simulator loop, from sensing `F_k` to the current that
/// acts on it, s, from the configuration:
///
/// - the zero-order hold of the force-loop output: half a force period (0.5 ms at 1 kHz);
/// - the PWM update: the current step after the force step computes the duties, which the bridge
///   applies one PWM period later (`vlca_sim::scheduler`): two current periods (0.1 ms);
/// - the current loop, first order at its bandwidth `ω_c = K_p / L_phase` (the firmware's PI
///   cancels the R/L pole): `1/ω_c` (0.16 ms at the default 1 kHz).
///
/// The elastomer deflection comes from the quadrature sensor with no latency, so the sensing side
/// adds nothing.
pub fn implementation_loop_delay_s() -> f64 {
    let c = vlca_firmware::Config::default();
    let force_hz = f64::from(c.rates.force_loop_hz);
    let current_hz = f64::from(c.rates.current_loop_hz);
    // Pole-zero cancelling PI: closed-loop bandwidth ω_c = K_p / L_phase.
    let omega_c = f64::from(c.current.kp_v_per_a) / f64::from(c.motor.phase_inductance_h());
    0.5 / force_hz + 2.0 / current_hz + 1.0 / omega_c
}

/// The paper's analytic closed loops with the implementation's loop delay.
pub fn analytic() -> ForceLoop {
    ForceLoop {
        delay_s: implementation_loop_delay_s(),
        ..ForceLoop::PAPER_EXPERIMENT
    }
}

/// -3 dB bandwidth of a measured response, by linear interpolation in log frequency between
/// grid points (relative to the lowest-frequency magnitude).
pub fn measured_bandwidth_hz(points: &[FrfPoint]) -> Option<f64> {
    let ref_db = points.first()?.h.db();
    points.windows(2).find_map(|w| {
        let (a, b) = (w[0].h.db() - ref_db + 3.0, w[1].h.db() - ref_db + 3.0);
        (a > 0.0 && b <= 0.0).then(|| {
            let t = a / (a - b);
            (w[0].hz.ln() + t * (w[1].hz.ln() - w[0].hz.ln())).exp()
        })
    })
}

/// Largest magnitude of a measured response: (dB, Hz).
pub fn measured_peak(points: &[FrfPoint]) -> (f64, f64) {
    points
        .iter()
        .map(|p| (p.h.db(), p.hz))
        .fold(
            (f64::NEG_INFINITY, 0.0),
            |a, b| if b.0 > a.0 { b } else { a },
        )
}

fn model_of(c: ForceController) -> Controller {
    match c {
        ForceController::PdF => Controller::PdF,
        ForceController::PdM => Controller::PdM,
        ForceController::PidM => Controller::PidM,
        ForceController::PdMDob => Controller::PdMDob,
    }
}

/// The paper's measured PD_m force bandwidth, Hz (docs/paper.md §2).
pub const PAPER_BANDWIDTH_HZ: f64 = 70.0;

/// Runs experiment 2.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(2, "Closed-loop force FR (chirp, firmware in the loop)");
    let f = analytic();
    let f_paper = ForceLoop {
        delay_s: PAPER_LOOP_DELAY_S,
        ..f
    };
    r.push(Row::reported(
        "loop delay T of the analytic comparison (implementation)",
        "1 ms",
        format!("{} ms", fmt(f.delay_s * 1e3, 3)),
    ));
    for c in [
        ForceController::PdM,
        ForceController::PidM,
        ForceController::PdMDob,
    ] {
        let m = model_of(c);
        let pts = match measured(c) {
            Ok(p) => p,
            Err(e) => {
                r.not_reproduced = Some(format!("{} run failed: {e}", m.name()));
                return r;
            }
        };
        let t = |w: f64| f.closed_loop(m, Complex::jw(w));
        let (db, _) = max_deviation(pts, t, 100.0);
        r.push(Row::gated(
            format!("{}: max |measured - analytic| to 100 Hz", m.name()),
            "match",
            format!("{} dB", fmt(db, 2)),
            "≤ 2 dB",
            db <= 2.0,
        ));
        let (db_p, _) = max_deviation(pts, |w| f_paper.closed_loop(m, Complex::jw(w)), 100.0);
        r.push(Row::reported(
            format!("{}: same against the paper's T = 1 ms", m.name()),
            "-",
            format!("{} dB", fmt(db_p, 2)),
        ));
        let bw = measured_bandwidth_hz(pts).unwrap_or(f64::NAN);
        let bw_a = bandwidth_hz(|w| f_paper.closed_loop(m, Complex::jw(w)), 0.5, 1000.0)
            .unwrap_or(f64::NAN);
        let bw_impl = bandwidth_hz(t, 0.5, 1000.0).unwrap_or(f64::NAN);
        let (pk, pk_hz) = measured_peak(pts);
        let (pk_a, pk_a_hz) = resonant_peak(t, 0.5, 1000.0);
        let (pk_p, _) = resonant_peak(|w| f_paper.closed_loop(m, Complex::jw(w)), 0.5, 1000.0);
        if c == ForceController::PdM {
            r.push(Row::gated(
                "PD_m -3 dB bandwidth (measured)",
                "70 Hz",
                format!("{} Hz", fmt(bw, 1)),
                "70 Hz ± 10 %",
                (bw - PAPER_BANDWIDTH_HZ).abs() <= 0.1 * PAPER_BANDWIDTH_HZ,
            ));
        } else {
            r.push(Row::reported(
                format!("{} -3 dB bandwidth (measured)", m.name()),
                "-",
                format!("{} Hz", fmt(bw, 1)),
            ));
        }
        r.push(Row::reported(
            format!(
                "{}: analytic bandwidth, T = 1 ms / at the implementation's delay",
                m.name()
            ),
            if c == ForceController::PdM {
                "64 Hz (docs/paper.md §2)"
            } else {
                "-"
            },
            format!("{} / {} Hz", fmt(bw_a, 1), fmt(bw_impl, 1)),
        ));
        r.push(Row::reported(
            format!(
                "{}: resonant peak measured / analytic / analytic T = 1 ms",
                m.name()
            ),
            if c == ForceController::PdM {
                "6.7 dB near 40 Hz (docs/paper.md §2)"
            } else {
                "-"
            },
            format!(
                "{} dB @ {} Hz / {} dB @ {} Hz / {} dB",
                fmt(pk, 1),
                fmt(pk_hz, 0),
                fmt(pk_a, 1),
                fmt(pk_a_hz, 0),
                fmt(pk_p, 1)
            ),
        ));
    }
    r.push(Row::reported(
        "sweep",
        "-",
        format!(
            "{}-{} Hz in {} s, {} N around {} N",
            CHIRP.f0_hz,
            CHIRP.f1_hz,
            CHIRP.duration_s,
            super::closed_loop::CHIRP_N,
            super::closed_loop::PRELOAD_N
        ),
    ));
    r
}
