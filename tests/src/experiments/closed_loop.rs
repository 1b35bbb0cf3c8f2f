//! Closed-loop force frequency responses measured by chirp (shared by experiments 2 and 4).
//!
//! The node runs in force mode with the selected controller; every setpoint is a
//! `ForceSetpoint` frame: `F_r = F_0 + A·chirp(t)`. The response is `F_k / F_r` with `F_r` the
//! setpoint each force step used and `F_k` the elastomer force from telemetry, both at the
//! force-loop rate, so it is the discrete closed loop as it runs.

use crate::freq::log_grid_hz;
use crate::ident::{frf, ExpChirp, FrfPoint};
use crate::rig::{Rig, RigError};
use crate::signal::mean;
use std::sync::OnceLock;
use vlca_protocol::ForceController;
use vlca_sim::{ActuatorSimConfig, Output};

/// Seed of the closed-loop runs.
pub const SEED: u64 = 2;
/// Force preload, N (keeps the elastomer compressed through the sweep).
pub const PRELOAD_N: f64 = 1000.0;
/// Chirp amplitude, N. Small-signal: at 300 N the top of the sweep asks for q-current peaks
/// near the 31 A limit (the `(K_p + 1) F_r` feed-forward plus the motor-velocity damping), the
/// firmware's thermal observer then derates the current limit and the response is no longer
/// linear. 100 N stays inside every limit.
pub const CHIRP_N: f64 = 100.0;
/// The sweep: from 0.1 Hz, on to 250 Hz so that 200 Hz lies inside the band.
pub const CHIRP: ExpChirp = ExpChirp {
    f0_hz: 0.1,
    f1_hz: 250.0,
    duration_s: 25.0,
};

/// Frequencies of the estimate, Hz (0.5 to 200 Hz, 30 per decade).
pub fn grid() -> Vec<f64> {
    log_grid_hz(0.5, 200.0, 30)
}

/// Measures `F_k / F_r` of controller `c` (blocked output) with the firmware's default gains.
pub fn measure(c: ForceController) -> Result<Vec<FrfPoint>, RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    measure_on(&mut rig, c)
}

/// Measures `F_k / F_r` of controller `c` on a rig built by the caller (a blocked output; a
/// board commissioned by the caller, say), from enabling it on.
pub fn measure_on(rig: &mut Rig, c: ForceController) -> Result<Vec<FrfPoint>, RigError> {
    rig.enable()?;
    rig.select_controller(c)?;
    let warm = (1.5 / rig.period_s()).round() as usize;
    for _ in 0..warm {
        rig.step(Rig::force(PRELOAD_N, 0.0))?;
    }
    let mut base = Vec::new();
    for _ in 0..200 {
        base.push(f64::from(
            rig.step(Rig::force(PRELOAD_N, 0.0))?.telemetry.force_n,
        ));
    }
    let f0 = mean(&base);
    let t_start = rig.time_s();
    let steps = ((CHIRP.duration_s + 0.5) / rig.period_s()).round() as usize;
    let mut u = Vec::with_capacity(steps);
    let mut y = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t = rig.time_s() - t_start;
        let f = PRELOAD_N + CHIRP_N * CHIRP.value(t) * CHIRP.envelope(t);
        let s = rig.step(Rig::force(f, 0.0))?;
        u.push(s.setpoint - PRELOAD_N);
        y.push(f64::from(s.telemetry.force_n) - f0);
    }
    rig.check_no_fault()?;
    Ok(frf(&u, &y, rig.period_s(), &grid(), 3, 0.005))
}

static PD_M: OnceLock<Result<Vec<FrfPoint>, String>> = OnceLock::new();
static PID_M: OnceLock<Result<Vec<FrfPoint>, String>> = OnceLock::new();
static DOB: OnceLock<Result<Vec<FrfPoint>, String>> = OnceLock::new();
static PD_F: OnceLock<Result<Vec<FrfPoint>, String>> = OnceLock::new();

/// The measured response of `c`, computed once per process.
pub fn measured(c: ForceController) -> &'static Result<Vec<FrfPoint>, String> {
    let cell = match c {
        ForceController::PdM => &PD_M,
        ForceController::PidM => &PID_M,
        ForceController::PdMDob => &DOB,
        ForceController::PdF => &PD_F,
    };
    cell.get_or_init(|| measure(c).map_err(|e| e.to_string()))
}
