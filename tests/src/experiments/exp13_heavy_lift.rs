//! Experiment 13: heavy lift, 32.5 kg raised 0.3 m in 0.4 s under OSC (docs/paper.md §7).
//!
//! The hip first moves down to [`BOTTOM_M`] in 2 s, holds 0.5 s, then rises 0.3 m along a
//! quadratic B-spline of two 0.2 s segments (the paper's trajectory type). Gates (the paper):
//! the hip gains at least 0.27 m of the 0.3 m by 0.3 s after the lift's end, screw force under
//! 5900 N and winding under 155 °C over the whole run (Section VII-D), the winding under 80 °C
//! from the start of the run to 0.3 s after the lift (the introduction's "motor temperatures
//! under 80 °C" during the heavy lift tests), from the simulator's truth, and no fault. Holding
//! 32.5 kg at the top afterwards is not part of the paper's claim; the end height and the
//! winding at the end are reported.

use super::leg::{leg_holding, run_osc};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};

/// Seed of the run.
pub const SEED: u64 = 13;
/// Payload, kg (the paper).
pub const PAYLOAD_KG: f64 = 32.5;
/// Start height of the lift, m above the ankle.
pub const BOTTOM_M: f64 = 0.47;
/// Length of the run, s.
pub const RUN_S: f64 = 5.0;
/// The paper's bound on the motor temperatures during the heavy lift, °C (docs/paper.md §4,
/// the introduction).
pub const LIFT_WINDING_MAX_C: f64 = 80.0;
/// Lift, m, in s (the paper).
pub const LIFT: (f64, f64) = (0.3, 0.4);

/// When the lift of [`lift_trajectory`] starts, s after the trajectory's start.
pub fn lift_start_s(rise: (f64, f64)) -> f64 {
    let seg = rise.1 / 2.0;
    let hold_pts = (0.5 / seg).ceil() as usize;
    let down_pts = (2.0 / seg).ceil() as usize;
    // Points: down_pts + 1 on the way down, hold_pts at the bottom, then three at the top; the
    // spline leaves the bottom once the window of three points reaches the first top point.
    (down_pts + hold_pts - 1) as f64 * seg
}

/// Height the hip gained in a lift: the highest hip from the lift start to 0.3 s after its end,
/// minus the hip at the lift start, m.
pub fn height_gained(s: &[super::leg::LegSample], rise: (f64, f64)) -> f64 {
    let t0 = lift_start_s(rise);
    let y0 = s
        .iter()
        .find(|x| x.t_s >= t0)
        .map_or(f64::NAN, |x| x.leg.hip_m[1]);
    let top = s
        .iter()
        .filter(|x| x.t_s >= t0 && x.t_s <= t0 + rise.1 + 0.3)
        .map(|x| x.leg.hip_m[1])
        .fold(f64::NEG_INFINITY, f64::max);
    top - y0
}

/// A hip trajectory: down to `BOTTOM_M`, hold, lift `LIFT.0` in `LIFT.1`, hold.
pub fn lift_trajectory(start: Vector2<f64>, rise: (f64, f64)) -> Trajectory {
    let bottom = Vector2::new(start[0], BOTTOM_M);
    let top = Vector2::new(start[0], BOTTOM_M + rise.0);
    // Quadratic B-spline: 1 s segments down, then 0.5 s of hold, then the lift in two
    // segments of rise.1 / 2.
    let seg = rise.1 / 2.0;
    let hold_pts = (0.5 / seg).ceil() as usize;
    let down_pts = (2.0 / seg).ceil() as usize;
    let mut pts = Vec::new();
    for k in 0..=down_pts {
        let u = k as f64 / down_pts as f64;
        let s = u * u * (3.0 - 2.0 * u);
        pts.push(start + (bottom - start) * s);
    }
    pts.extend(std::iter::repeat_n(bottom, hold_pts));
    pts.push(top);
    pts.push(top);
    pts.push(top);
    Trajectory::BSpline {
        points: pts,
        segment_s: seg,
    }
}

/// Runs experiment 13.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(13, "Heavy lift 32.5 kg, 0.3 m in 0.4 s");
    let gains = OscGains::tracking();
    let mut sim = match leg_holding(PAYLOAD_KG, SEED, gains) {
        Ok(s) => s,
        Err(e) => {
            r.not_reproduced = Some(format!("leg setup failed: {e}"));
            return r;
        }
    };
    let start = sim.state().hip_m;
    let (s, faults) = run_osc(&mut sim, lift_trajectory(start, LIFT), gains, RUN_S, |_| {
        Vector2::zeros()
    });
    let f_max = s
        .iter()
        .map(|x| {
            x.act[0]
                .elastomer_force_n
                .abs()
                .max(x.act[1].elastomer_force_n.abs())
        })
        .fold(0.0, f64::max);
    let winding = |x: &super::leg::LegSample| x.act[0].winding_c.max(x.act[1].winding_c);
    let w_max = s.iter().map(winding).fold(0.0, f64::max);
    let lift_end_s = lift_start_s(LIFT) + LIFT.1 + 0.3;
    let w_lift = s
        .iter()
        .filter(|x| x.t_s <= lift_end_s)
        .map(winding)
        .fold(0.0, f64::max);
    let lim = super::leg::lowest_limits(&s);
    r.push(Row::reported(
        "lowest current limit (thermal derating) ankle, knee",
        "-",
        format!("{}, {} A", fmt(lim[0], 1), fmt(lim[1], 1)),
    ));
    let top = height_gained(&s, LIFT);
    let end = s.last().map_or(f64::NAN, |x| x.leg.hip_m[1]);
    r.push(Row::reported(
        format!(
            "hip height at the end of the run ({} s after the lift)",
            fmt(RUN_S - lift_start_s(LIFT) - LIFT.1, 1)
        ),
        "-",
        format!("{} m", fmt(end, 3)),
    ));
    r.push(Row::gated(
        "peak screw force (either actuator)",
        "< 5900 N",
        format!("{} N", fmt(f_max, 0)),
        "< 5900 N",
        f_max < 5900.0,
    ));
    r.push(Row::gated(
        "peak winding (either actuator), descent and lift, to 0.3 s after it",
        "under 80 °C",
        format!("{} °C", fmt(w_lift, 1)),
        "< 80 °C",
        w_lift < LIFT_WINDING_MAX_C,
    ));
    r.push(Row::gated(
        format!(
            "peak winding (either actuator), the whole run with {} s held at the top",
            fmt(RUN_S - lift_end_s, 1)
        ),
        "< 155 °C",
        format!("{} °C", fmt(w_max, 1)),
        "< 155 °C",
        w_max < 155.0,
    ));
    r.push(Row::gated(
        "height gained in the lift (to 0.3 s after it) / fault frames",
        "0.3 m",
        format!("{} m / {}", fmt(top, 3), faults.len()),
        "≥ 0.27 m, no fault",
        top >= 0.27 && faults.is_empty(),
    ));
    r
}
