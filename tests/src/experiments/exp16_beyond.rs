//! Beyond the paper (a goal the paper does not set, gated on the measured loop): the force loop at 4 kHz with gains tuned on the
//! paper's model, aiming at a force bandwidth of at least 90 Hz with at least 45° of phase
//! margin.
//!
//! Tuning ([`tune`]): on the paper's PD_m loop with this implementation's loop delay at 4 kHz
//! (the experiment-2 accounting: half a 4 kHz period, two current-loop periods, the current
//! loop), the smallest gains (by `K_p + K_d,m/5`) on a grid (K_p from 2 to 20 in steps of 0.5,
//! K_d,m from 5 to 80 in steps of one) whose analytic bandwidth is at least 95 Hz with at least
//! 50° of phase margin, 5 Hz and 5° of headroom over the goal for what the model leaves out (the
//! motor-velocity filter). Then the node runs at 4 kHz with those gains written by `ParamWrite`
//! frames and telemetry at 4 kHz, and the closed loop is measured by the experiment-2 chirp.

use super::closed_loop::{CHIRP, CHIRP_N, PRELOAD_N};
use super::exp02_closed_loop_fr::measured_bandwidth_hz;
use crate::complex::{Complex, ComplexExt};
use crate::freq::{bandwidth_hz, log_grid_hz, margins, resonant_peak};
use crate::ident::{frf, max_deviation, FrfPoint};
use crate::paper_model::{Controller, ForceLoop};
use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use crate::signal::mean;
use vlca_protocol::{ForceController, ParamId};
use vlca_sim::scheduler::firmware_config;
use vlca_sim::{ActuatorSimConfig, Output, Rates};

/// Force-loop rate, Hz.
pub const FORCE_HZ: u32 = 4000;
/// Current-loop rate, Hz (the default).
pub const CURRENT_HZ: u32 = 20_000;
/// Seed.
pub const SEED: u64 = 16;
/// The goal's force bandwidth, Hz: gated on the measured closed loop.
pub const GOAL_BANDWIDTH_HZ: f64 = 90.0;
/// The goal's phase margin, degrees: gated on the loop reconstructed from the measurement.
pub const GOAL_PHASE_MARGIN_DEG: f64 = 45.0;
/// Motor-velocity filter cutoff at 4 kHz, Hz (the default 400 Hz is chosen for 1 kHz; at 4 kHz
/// with the larger K_d,m its lag costs phase margin; the encoder's quantisation noise per step
/// is 4x larger at 4 kHz, which this cutoff trades against).
pub const VELOCITY_CUTOFF_HZ: f64 = 1000.0;

/// Loop delay at [`FORCE_HZ`], s (same accounting as experiment 2).
pub fn loop_delay_s() -> f64 {
    let c = vlca_firmware::Config::default();
    let omega_c = f64::from(c.current.kp_v_per_a) / f64::from(c.motor.phase_inductance_h());
    0.5 / f64::from(FORCE_HZ) + 2.0 / f64::from(CURRENT_HZ) + 1.0 / omega_c
}

/// The tuned analytic loop: (model, bandwidth Hz, phase margin °).
pub fn tune() -> Option<(ForceLoop, f64, f64)> {
    let t = loop_delay_s();
    let mut best: Option<(ForceLoop, f64, f64)> = None;
    for kp2 in 4..=40 {
        for kd in 5..=80 {
            let f = ForceLoop {
                kp: f64::from(kp2) / 2.0,
                kd_m: f64::from(kd),
                delay_s: t,
                ..ForceLoop::PAPER_EXPERIMENT
            };
            let pm = margins(
                |w| f.open_loop(Controller::PdM, Complex::jw(w)),
                0.01,
                5000.0,
            )
            .phase_margin_deg
            .unwrap_or(0.0);
            if pm < 50.0 {
                continue;
            }
            let bw = bandwidth_hz(
                |w| f.closed_loop(Controller::PdM, Complex::jw(w)),
                0.1,
                2000.0,
            )
            .unwrap_or(0.0);
            let cost = f.kp + f.kd_m / 5.0;
            if bw >= 95.0 && best.as_ref().is_none_or(|b| cost < b.0.kp + b.0.kd_m / 5.0) {
                best = Some((f, bw, pm));
            }
        }
    }
    best
}

/// Measures `F_k/F_r` of PD_m at 4 kHz with gains `kp`, `kd_m`.
pub fn measure(kp: f64, kd_m: f64) -> Result<Vec<FrfPoint>, RigError> {
    let rates = Rates {
        current_hz: CURRENT_HZ,
        force_hz: FORCE_HZ,
    };
    let mut fw = firmware_config(1, rates);
    fw.rates.telemetry_hz = FORCE_HZ;
    fw.force.motor_velocity_cutoff_hz = VELOCITY_CUTOFF_HZ as f32;
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        rates,
        firmware: Some(fw),
        ..ActuatorSimConfig::default()
    })?;
    rig.write_param(ParamId::ForceKp, kp as f32)?;
    rig.write_param(ParamId::ForceKdM, kd_m as f32)?;
    rig.enable()?;
    rig.select_controller(ForceController::PdM)?;
    let warm = (1.5 / rig.period_s()).round() as usize;
    for _ in 0..warm {
        rig.step(Rig::force(PRELOAD_N, 0.0))?;
    }
    let mut base = Vec::new();
    for _ in 0..800 {
        base.push(f64::from(
            rig.step(Rig::force(PRELOAD_N, 0.0))?.telemetry.force_n,
        ));
    }
    let f0 = mean(&base);
    let t_start = rig.time_s();
    let steps = ((CHIRP.duration_s + 0.5) / rig.period_s()).round() as usize;
    let (mut u, mut y) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for _ in 0..steps {
        let t = rig.time_s() - t_start;
        let f = PRELOAD_N + CHIRP_N * CHIRP.value(t) * CHIRP.envelope(t);
        let s = rig.step(Rig::force(f, 0.0))?;
        u.push(s.setpoint - PRELOAD_N);
        y.push(f64::from(s.telemetry.force_n) - f0);
    }
    rig.check_no_fault()?;
    Ok(frf(
        &u,
        &y,
        rig.period_s(),
        &log_grid_hz(0.5, 240.0, 30),
        3,
        0.005,
    ))
}

/// Phase margin of the loop gain recovered from a measured PD_m closed loop: with the forward
/// path `A = e^{-sT} k_r P_x (K_p + 1)/N` (the plant is the paper's, experiment 1; the delay `T`
/// acts on the feed-forward as on the feedback), `T_cl = A / (1 + L)` gives `L = A/T_cl - 1`.
/// The crossover is interpolated between measured points.
pub fn measured_phase_margin(f: &ForceLoop, pts: &[FrfPoint]) -> Option<f64> {
    let n = f.plant.n_force_per_amp();
    let l: Vec<(f64, Complex)> = pts
        .iter()
        .map(|p| {
            let s = Complex::jw(2.0 * core::f64::consts::PI * p.hz);
            let a = f.delay(s) * f.plant.force_per_current(s) * (f.kp + 1.0) / n;
            (p.hz, a / p.h - 1.0)
        })
        .collect();
    let w = l
        .windows(2)
        .find(|w| w[0].1.norm() >= 1.0 && w[1].1.norm() < 1.0)?;
    let (a, b) = (w[0].1.db(), w[1].1.db());
    let t = a / (a - b);
    let ph = w[0].1.arg()
        + t * crate::freq::unwrap_near(w[1].1.arg().to_degrees(), w[0].1.arg().to_degrees())
            .to_radians()
        - t * w[0].1.arg();
    Some(180.0 + crate::freq::unwrap_near(ph.to_degrees(), -90.0))
}

/// Runs the beyond-the-paper experiment (registered as number 16).
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(16, "Beyond the paper: 4 kHz force loop, tuned PD_m");
    let Some((f, bw_a, pm)) = tune() else {
        r.not_reproduced = Some("no gains on the grid meet the analytic target".into());
        return r;
    };
    r.push(Row::reported(
        "tuned gains K_p / K_d,m (4 kHz, loop delay)",
        "4 / 15 at 1 kHz",
        format!(
            "{} / {} ({} ms)",
            fmt(f.kp, 1),
            fmt(f.kd_m, 0),
            fmt(f.delay_s * 1e3, 3)
        ),
    ));
    let (pk_a, _) = resonant_peak(
        |w| f.closed_loop(Controller::PdM, Complex::jw(w)),
        0.5,
        2000.0,
    );
    r.push(Row::reported(
        "analytic: bandwidth / phase margin / resonant peak",
        "goal ≥ 90 Hz, ≥ 45°",
        format!(
            "{} Hz / {}° / {} dB",
            fmt(bw_a, 1),
            fmt(pm, 1),
            fmt(pk_a, 1)
        ),
    ));
    match measure(f.kp, f.kd_m) {
        Ok(pts) => {
            let bw = measured_bandwidth_hz(&pts).unwrap_or(f64::NAN);
            let (db, _) = max_deviation(
                &pts,
                |w| f.closed_loop(Controller::PdM, Complex::jw(w)),
                150.0,
            );
            r.push(Row::gated(
                "measured bandwidth (chirp, firmware at 4 kHz)",
                "goal ≥ 90 Hz",
                format!("{} Hz", fmt(bw, 1)),
                "≥ 90 Hz",
                bw >= GOAL_BANDWIDTH_HZ,
            ));
            r.push(Row::reported(
                "measured vs analytic to 150 Hz, max |Δ|",
                "-",
                format!("{} dB", fmt(db, 2)),
            ));
            let (pk, pk_hz) = super::exp02_closed_loop_fr::measured_peak(&pts);
            let pm_m = measured_phase_margin(&f, &pts);
            r.push(Row::reported(
                "measured resonant peak @ frequency",
                "-",
                format!("{} dB @ {} Hz", fmt(pk, 1), fmt(pk_hz, 0)),
            ));
            r.push(Row::gated(
                "phase margin from the measured loop",
                "goal ≥ 45°",
                pm_m.map_or("no crossover".into(), |p| format!("{}°", fmt(p, 1))),
                "≥ 45°",
                pm_m.is_some_and(|p| p >= GOAL_PHASE_MARGIN_DEG),
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("4 kHz run failed: {e}")),
    }
    r
}
