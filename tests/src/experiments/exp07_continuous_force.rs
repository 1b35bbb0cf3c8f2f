//! Experiment 7: continuous force, 860 N, blocked output, force mode (default controller), with
//! and without liquid cooling (docs/paper.md §4).
//!
//! Gates (docs/validation.md):
//! - validating: with cooling the winding stays below 115 °C during the paper's 5 minutes (the
//!   introduction's statement), and never exceeds 155 °C;
//! - consistency with calibration: held on to [`SETTLE_S`], the winding settles at 115 ± 5 °C
//!   (the mean of the last 30 s; the cooling path was calibrated on this point, Section VII-A);
//! - without cooling the firmware derates (its current limit drops below the rated 31 A) or
//!   faults within [`UNCOOLED_S`] and before the winding reaches 155 °C ("the temperature rises
//!   quickly above safety limits"), and the simulated winding never exceeds 155 °C.
//!
//! The winding temperature is the simulator's truth; the firmware's estimate is reported beside
//! it.

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use vlca_protocol::NodeState;
use vlca_sim::{ActuatorSimConfig, Cooling, Output};

/// Seed of the runs.
pub const SEED: u64 = 7;
/// Held force, N (the paper).
pub const FORCE_N: f64 = 860.0;
/// Hold duration, s (the paper: 5 min).
pub const HOLD_S: f64 = 300.0;
/// Cooled hold long enough to settle, s (over 7 time constants of the cooled housing,
/// C_h (R_ha ∥ (R_hc + R_rad)) ≈ 160 s; docs/sim.md).
pub const SETTLE_S: f64 = 1200.0;
/// Uncooled hold, s: the firmware must have derated or faulted by then.
pub const UNCOOLED_S: f64 = 600.0;
/// Winding limit, °C (EC-max 40 data sheet, docs/paper.md §1).
pub const WINDING_MAX_C: f64 = 155.0;

/// Outcome of one hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hold {
    /// True winding temperature at [`HOLD_S`], °C.
    pub at_hold_c: f64,
    /// Firmware's winding estimate at [`HOLD_S`], °C.
    pub estimate_at_hold_c: f64,
    /// Mean true winding temperature over the last 30 s, °C.
    pub settled_c: f64,
    /// Highest true winding temperature, °C.
    pub peak_c: f64,
    /// Firmware's winding estimate at the end, °C.
    pub estimate_c: f64,
    /// True winding temperature and time (s after the start) when the firmware first derated
    /// (current limit below its rated value), if it did.
    pub derate_at: Option<(f64, f64)>,
    /// True winding temperature and time when the node first reported a fault, if it did.
    pub fault_at: Option<(f64, f64)>,
    /// The node faulted.
    pub faulted: bool,
    /// Force at the end, N.
    pub final_force_n: f64,
}

/// Holds [`FORCE_N`] for `duration_s` with `cooling`.
pub fn hold(cooling: Cooling, duration_s: f64) -> Result<Hold, RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        cooling,
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    let rated = f64::from(rig.sim.node().config().current.i_max_a);
    rig.enable()?;
    let t0 = rig.time_s();
    let steps = (duration_s / rig.period_s()).round() as usize;
    let mut out = Hold {
        at_hold_c: f64::NAN,
        estimate_at_hold_c: f64::NAN,
        settled_c: 0.0,
        peak_c: f64::NEG_INFINITY,
        estimate_c: 0.0,
        derate_at: None,
        fault_at: None,
        faulted: false,
        final_force_n: 0.0,
    };
    let (mut sum, mut n) = (0.0, 0usize);
    for _ in 0..steps {
        let s = rig.step(Rig::force(FORCE_N, 0.0))?;
        let w = s.truth.winding_c;
        out.peak_c = out.peak_c.max(s.truth.peak_winding_c).max(w);
        let limit = f64::from(rig.sim.node().telemetry().current_limit_a);
        let faulted = rig.status.state == NodeState::Fault || !rig.faults.is_empty();
        if out.derate_at.is_none() && limit < rated - 1e-3 {
            out.derate_at = Some((w, s.t_s - t0));
        }
        if out.fault_at.is_none() && faulted {
            out.fault_at = Some((w, s.t_s - t0));
        }
        out.faulted |= faulted;
        if s.t_s - t0 >= duration_s - 30.0 {
            sum += w;
            n += 1;
        }
        out.estimate_c = f64::from(s.telemetry.winding_temp_c);
        if out.at_hold_c.is_nan() && s.t_s - t0 >= HOLD_S - 1e-9 {
            out.at_hold_c = w;
            out.estimate_at_hold_c = out.estimate_c;
        }
        out.final_force_n = f64::from(s.telemetry.force_n);
    }
    out.settled_c = sum / n.max(1) as f64;
    Ok(out)
}

/// Runs experiment 7.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(7, "Continuous force 860 N for 5 min");
    match hold(Cooling::on(), SETTLE_S) {
        Ok(h) => {
            r.push(Row::gated(
                "cooled: winding at 5 min",
                "below 115 °C",
                format!("{} °C", fmt(h.at_hold_c, 1)),
                "< 115 °C",
                h.at_hold_c < 115.0,
            ));
            r.push(
                Row::gated(
                    "cooled: winding settles (mean of the last 30 s of 20 min)",
                    "115 °C",
                    format!("{} °C", fmt(h.settled_c, 1)),
                    "115 ± 5 °C",
                    (h.settled_c - 115.0).abs() <= 5.0,
                )
                .calibration(),
            );
            r.push(Row::reported(
                "cooled: firmware winding estimate at 5 min / at 20 min / force held",
                "-",
                format!(
                    "{} °C / {} °C / {} N",
                    fmt(h.estimate_at_hold_c, 1),
                    fmt(h.estimate_c, 1),
                    fmt(h.final_force_n, 0)
                ),
            ));
            r.push(Row::gated(
                "cooled: peak simulated winding",
                "< 155 °C",
                format!("{} °C", fmt(h.peak_c, 1)),
                "< 155 °C",
                h.peak_c < WINDING_MAX_C,
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("cooled run failed: {e}")),
    }
    match hold(Cooling::off(), UNCOOLED_S) {
        Ok(h) => {
            let first = match (h.derate_at, h.fault_at) {
                (Some(d), Some(f)) => Some(if d.1 <= f.1 { d } else { f }),
                (d, f) => d.or(f),
            };
            let protected = first.is_some_and(|(c, _)| c < WINDING_MAX_C);
            let show = |x: Option<(f64, f64)>| match x {
                Some((c, t)) => format!("{} °C at {} s", fmt(c, 1), fmt(t, 1)),
                None => "never".into(),
            };
            r.push(Row::gated(
                "uncooled: winding when the firmware first derates / faults (10 min run)",
                "rises quickly above safety limits",
                format!("derate {}; fault {}", show(h.derate_at), show(h.fault_at)),
                "within 10 min, before 155 °C",
                protected,
            ));
            r.push(Row::gated(
                "uncooled: peak simulated winding",
                "-",
                format!("{} °C", fmt(h.peak_c, 1)),
                "< 155 °C",
                h.peak_c < WINDING_MAX_C,
            ));
            r.push(Row::reported(
                "uncooled: force at 10 min (derated)",
                "-",
                format!("{} N", fmt(h.final_force_n, 0)),
            ));
        }
        Err(e) => r.not_reproduced = Some(format!("uncooled run failed: {e}")),
    }
    r
}
