//! Experiment 4: low-frequency force-tracking error of PD_m, PID_m (K_i 300) and PD_m + DOB
//! (Q at 60 Hz), below 5 Hz.
//!
//! The paper's point is disturbance rejection: its hardware has friction and a screw whose real
//! efficiency differs from the model's. The ideal linear plant of experiments 1-2 has neither,
//! so PD_m's feed-forward `(K_p + 1) F_r / N` is exact there and leaves only the loop's phase lag.
//! This experiment therefore runs the plant with the two disturbances the paper itself points
//! at, both documented in docs/validation.md:
//!
//! - screw efficiency 0.85 forward (the design section's figure) against the firmware's nominal
//!   0.9 (the model's, docs/paper.md §1), back-driven `2 - 1/0.85` (the sim's power-flow model);
//! - Coulomb friction [`COULOMB_N`] on the screw axis (our assumption; the paper identifies
//!   only viscous friction).
//!
//! Sine dwells at [`FREQS_HZ`]: the error amplitude `|E|/|R|` at the dwell frequency, by a least-
//! squares sine fit of `F_k - F_r` and of `F_r` over the settled part of each dwell.

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use crate::signal::sine_fit;
use vlca_protocol::ForceController;
use vlca_sim::drivetrain::{DrivetrainParams, Efficiency};
use vlca_sim::{ActuatorSimConfig, Output};

/// Seed of the runs.
pub const SEED: u64 = 4;
/// Dwell frequencies, Hz (docs/validation.md, experiment 4: below 5 Hz).
pub const FREQS_HZ: [f64; 4] = [0.5, 1.0, 2.0, 4.0];
/// Coulomb friction on the screw axis, N (assumed: a ball-nut drag torque of about 0.03 N·m
/// reflected through N_m = 3316 rad/m gives 100 N; we take half).
pub const COULOMB_N: f64 = 50.0;
/// Real forward screw efficiency (the paper's design section: 85 %).
pub const ETA_TRUE: f64 = 0.85;
/// Force preload and amplitude, N.
pub const PRELOAD_N: f64 = 1000.0;
/// Dwell amplitude, N.
pub const AMPLITUDE_N: f64 = 300.0;

fn drivetrain() -> DrivetrainParams {
    DrivetrainParams {
        efficiency: Efficiency::PowerFlow {
            forward: ETA_TRUE,
            backward: 2.0 - 1.0 / ETA_TRUE,
            v_blend_m_s: 1e-3,
        },
        coulomb_n: COULOMB_N,
        coulomb_v_m_s: 1e-3,
        ..DrivetrainParams::default()
    }
}

/// Relative error amplitude `|E|/|R|` of controller `c` at each of [`FREQS_HZ`].
pub fn errors(c: ForceController, disturbed: bool) -> Result<Vec<f64>, RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        drivetrain: if disturbed {
            drivetrain()
        } else {
            DrivetrainParams::default()
        },
        ..ActuatorSimConfig::default()
    })?;
    rig.enable()?;
    rig.select_controller(c)?;
    for _ in 0..1000 {
        rig.step(Rig::force(PRELOAD_N, 0.0))?;
    }
    let mut out = Vec::new();
    for hz in FREQS_HZ {
        let periods = (2.0 * hz).max(3.0).ceil();
        let settle = 1.0 / hz;
        let dwell = periods / hz + settle;
        let t0 = rig.time_s();
        let (mut t, mut e, mut r) = (Vec::new(), Vec::new(), Vec::new());
        while rig.time_s() < t0 + dwell - 1e-9 {
            let tt = rig.time_s() - t0;
            let f = PRELOAD_N + AMPLITUDE_N * (2.0 * core::f64::consts::PI * hz * tt).sin();
            let s = rig.step(Rig::force(f, 0.0))?;
            if s.t_s >= t0 + settle {
                t.push(s.t_s);
                e.push(f64::from(s.telemetry.force_n) - s.setpoint);
                r.push(s.setpoint);
            }
        }
        let (ea, _) = sine_fit(&t, &e, hz).ok_or(RigError::Timeout("sine fit"))?;
        let (ra, _) = sine_fit(&t, &r, hz).ok_or(RigError::Timeout("sine fit"))?;
        out.push(ea.norm() / ra.norm());
    }
    rig.check_no_fault()?;
    Ok(out)
}

fn pct_list(v: &[f64]) -> String {
    v.iter()
        .map(|x| fmt(100.0 * x, 2))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// Runs experiment 4.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(4, "Low-frequency force error below 5 Hz");
    let get = |c, d| errors(c, d);
    let (pd, pid, dob) = match (
        get(ForceController::PdM, true),
        get(ForceController::PidM, true),
        get(ForceController::PdMDob, true),
    ) {
        (Ok(a), Ok(b), Ok(c)) => (a, b, c),
        (a, b, c) => {
            let e = [a.err(), b.err(), c.err()]
                .into_iter()
                .flatten()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ");
            r.not_reproduced = Some(format!("run failed: {e}"));
            return r;
        }
    };
    let freqs = FREQS_HZ
        .iter()
        .map(|f| fmt(*f, 1))
        .collect::<Vec<_>>()
        .join(" / ");
    for (name, v) in [("PD_m", &pd), ("PID_m", &pid), ("PD_m+DOB", &dob)] {
        r.push(Row::reported(
            format!("{name} |E|/|R| % at {freqs} Hz (friction, η 0.85)"),
            "-",
            pct_list(v),
        ));
    }
    let pd_worse = pd
        .iter()
        .zip(&pid)
        .zip(&dob)
        .all(|((a, b), c)| a > b && a > c);
    r.push(Row::gated(
        "PD_m error above PID_m and PD_m+DOB at every dwell < 5 Hz",
        "PD_m larger",
        if pd_worse { "holds" } else { "does not hold" },
        "holds at every frequency",
        pd_worse,
    ));
    // "Close" (the paper: "similar error"): at every dwell the DOB's error is nearer PID_m's
    // than PD_m's on a log scale, |ln(e_DOB/e_PID)| < |ln(e_PD/e_PID)| / 2. A fixed factor is
    // not meaningful here: the DOB makes the loop follow the nominal closed PD_m loop P_c, so its
    // floor is P_c's own phase lag (the ideal-plant row), which PID_m's integral does not have.
    let closer = pd
        .iter()
        .zip(&pid)
        .zip(&dob)
        .all(|((a, b), c)| (c / b).ln().abs() < 0.5 * (a / b).ln().abs());
    let ratio_max = pid
        .iter()
        .zip(&dob)
        .map(|(a, b)| (a / b).max(b / a))
        .fold(0.0, f64::max);
    r.push(Row::gated(
        "PD_m+DOB (Q 60 Hz) nearer PID_m (K_i 300) than PD_m, every dwell (log scale)",
        "similar error",
        if closer { "holds" } else { "does not hold" },
        "holds at every frequency",
        closer,
    ));
    r.push(Row::reported(
        "PD_m+DOB vs PID_m: largest error ratio over the dwells",
        "-",
        fmt(ratio_max, 2),
    ));
    match (
        get(ForceController::PdM, false),
        get(ForceController::PdMDob, false),
    ) {
        (Ok(a), Ok(b)) => {
            r.push(Row::reported(
                "ideal plant (no friction, η exact): PD_m / PD_m+DOB |E|/|R| %",
                "-",
                format!("{} | {}", pct_list(&a), pct_list(&b)),
            ));
        }
        _ => r.not_reproduced = Some("ideal-plant run failed".into()),
    }
    r
}
