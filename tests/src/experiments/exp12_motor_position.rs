//! Experiment 12: motor-position mode on the leg, 2 Hz, 0.32 m travel, 10 kg (docs/paper.md §7).
//!
//! The host stops the OSC loop and streams `MotorPositionSetpoint` frames to both nodes every
//! millisecond, from `vlca_leg::motor_traj`: the hip sine, faded in over [`FADE_S`] (no
//! velocity step at the start), mapped by inverse kinematics and the linkages to motor angles
//! (with the elastomer's deflection under the inverse dynamics' force) relative to the motor
//! positions the nodes reported at the start, and the inverse dynamics' q current as the
//! setpoint's feed-forward. The drivetrain model of the feed-forward is the paper's nominal one.
//!
//! Gates: every cycle after the fade-in travels the paper's 0.32 m within 10 %, no node derates
//! (its current limit stays at the rated value) or faults during the run. Reported: the knee's
//! peak mechanical power per cycle (the paper: about 305 W repeatedly, 360 W predicted), the
//! ankle torque, the hip error, and the endurance the motion's rms currents allow on the
//! cooled thermal network: the time from 25 °C to the firmware's soft limit, next to the
//! current of the paper's continuous 860 N point.

use super::leg::{drain_faults, leg_holding, LegSample};
use crate::report::{fmt, ExperimentResult, Row};
use nalgebra::Vector2;
use vlca_leg::motor_traj::{DriveNominal, MotorTrajectory};
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_protocol::{decode, Message, TelemetrySlot};
use vlca_sim::leg_sim::{LegSim, ANKLE_NODE_ID, KNEE_NODE_ID};
use vlca_sim::motor::MotorParams;
use vlca_sim::thermal::{Cooling, Thermal, ThermalParams};

/// Seed of the run.
pub const SEED: u64 = 12;
/// Motion: frequency Hz, travel m (the paper).
pub const MOTION: (f64, f64) = (2.0, 0.32);
/// Fade-in of the motion's amplitude, s (two cycles).
pub const FADE_S: f64 = 1.0;
/// Number of full-amplitude cycles measured after the fade-in.
pub const CYCLES: usize = 5;
/// The firmware's derating soft limit, °C (`Config::default().thermal.soft_limit_c`).
const SOFT_LIMIT_C: f64 = 140.0;
/// Continuous force of the paper's thermal test, N (docs/paper.md §4).
const CONTINUOUS_N: f64 = 860.0;

/// Motor positions from the telemetry slot 3 of each node, after `seconds` of listening.
fn motor_positions(sim: &mut LegSim, seconds: f64) -> [Option<f64>; 2] {
    let mut out = [None, None];
    let end = sim.time_s() + seconds;
    while sim.time_s() < end {
        sim.step_until(sim.time_s() + 1e-3);
        while let Some(f) = sim.recv() {
            if let Ok((node, Message::Telemetry(t))) = decode(&f) {
                if let TelemetrySlot::MotorPosition { pos_rad } = t.slot {
                    let i = match node.raw() {
                        ANKLE_NODE_ID => 0,
                        KNEE_NODE_ID => 1,
                        _ => continue,
                    };
                    out[i] = Some(f64::from(pos_rad));
                }
            }
        }
    }
    out
}

/// Seconds from 25 °C until a constant q current `i_q` brings the cooled winding to the soft
/// limit on the simulator's nominal network (`None`: never, within an hour).
pub fn time_to_soft_limit_s(i_q: f64) -> Option<f64> {
    let m = MotorParams::default();
    let mut th = Thermal::new(ThermalParams::default(), Cooling::on());
    let dt = 1e-2;
    for k in 0..360_000 {
        th.step(dt, 1.5 * m.resistance_ohm(th.state.winding_c) * i_q * i_q);
        if th.state.winding_c > SOFT_LIMIT_C {
            return Some((k + 1) as f64 * dt);
        }
    }
    None
}

/// What one run measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Knee mechanical power: mean of the per-cycle peaks, and the largest, W.
    pub knee_power_w: (f64, f64),
    /// Largest ankle torque, N·m.
    pub ankle_torque_nm: f64,
    /// Largest hip error over the measured cycles, m.
    pub hip_error_m: f64,
    /// The measured cycle whose hip travel is farthest from the commanded one, m.
    pub worst_travel_m: f64,
    /// Fault frames.
    pub faults: usize,
    /// Lowest current limit of each node over the run, A.
    pub lowest_limit_a: [f64; 2],
    /// Rated current limit, A.
    pub rated_a: f64,
    /// RMS q current of each actuator over the measured cycles, A.
    pub rms_a: [f64; 2],
}

/// The hip reference of the run: the sine faded in from the centre.
fn hip_trajectory(center: Vector2<f64>) -> Trajectory {
    Trajectory::FadeIn {
        center,
        hold_s: 0.0,
        fade_in_s: FADE_S,
        motion: Box::new(Trajectory::up_down(center, MOTION.1, MOTION.0)),
    }
}

/// Runs the motion.
pub fn motion() -> Result<Motion, String> {
    let mut sim = leg_holding(10.0, SEED, OscGains::tracking()).map_err(|e| e.to_string())?;
    let rated_a = sim
        .node(0)
        .map_or(f64::NAN, |n| f64::from(n.config().current.i_max_a));
    let center = sim.state().hip_m;
    let traj = hip_trajectory(center);
    let refs = MotorTrajectory::new(
        *sim.model(),
        sim.linkages(),
        DriveNominal::PAPER,
        traj.clone(),
    )
    .ok_or("trajectory start out of reach")?;
    // Switch to motor-position mode: first a setpoint at the present motor positions.
    let theta0 = motor_positions(&mut sim, 0.05);
    let (Some(t0a), Some(t0k)) = (theta0[0], theta0[1]) else {
        return Err("no motor-position telemetry".into());
    };
    sim.set_host_osc(None);
    let theta0 = [t0a, t0k];
    let dt = 1e-3;
    let t_start = sim.time_s();
    let period = 1.0 / MOTION.0;
    let duration = FADE_S + CYCLES as f64 * period;
    let mut samples = Vec::new();
    let mut faults = 0;
    while sim.time_s() < t_start + duration - 1e-9 {
        let t = sim.time_s() - t_start;
        let r = refs.sample(t).ok_or("trajectory outside the workspace")?;
        for (i, id) in [ANKLE_NODE_ID, KNEE_NODE_ID].into_iter().enumerate() {
            sim.send_message(
                id,
                &Message::MotorPositionSetpoint {
                    pos_rad: (theta0[i] + r[i].pos_rad) as f32,
                    vel_rad_s: r[i].vel_rad_s as f32,
                    current_ff_a: r[i].current_ff_a as f32,
                },
            )
            .map_err(|e| e.to_string())?;
        }
        sim.step_until(sim.time_s() + dt);
        let (Some(x), Some(y)) = (sim.actuator(0), sim.actuator(1)) else {
            break;
        };
        let mut leg = sim.state();
        // Reference for the error: the commanded hip.
        leg.hip_ref_m = Some(traj.sample(t).pos);
        samples.push(LegSample {
            t_s: t,
            leg,
            act: [x, y],
            limit_a: super::leg::current_limits(&sim),
        });
        faults += drain_faults(&mut sim).len();
    }
    let cycle = |c: usize| {
        let t0 = FADE_S + c as f64 * period;
        samples
            .iter()
            .filter(move |s| s.t_s >= t0 && s.t_s < t0 + period)
    };
    let peaks: Vec<f64> = (0..CYCLES)
        .map(|c| {
            cycle(c)
                .map(|s| s.leg.joint_power_w[1])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let measured: Vec<&LegSample> = samples.iter().filter(|s| s.t_s >= FADE_S).collect();
    let max_knee = measured
        .iter()
        .map(|s| s.leg.joint_power_w[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let ankle_torque_nm = samples
        .iter()
        .map(|s| s.leg.tau_nm[0].abs())
        .fold(0.0, f64::max);
    let (hip_error_m, _) = super::leg::hip_error(&samples, FADE_S);
    // Hip travel (peak to peak in y) of each measured cycle; keep the farthest from 0.32 m.
    let worst_travel_m = (0..CYCLES)
        .map(|c| {
            let ys: Vec<f64> = cycle(c).map(|s| s.leg.hip_m[1]).collect();
            ys.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - ys.iter().copied().fold(f64::INFINITY, f64::min)
        })
        .fold(f64::NAN, |a: f64, b| {
            if a.is_nan() || (b - MOTION.1).abs() > (a - MOTION.1).abs() {
                b
            } else {
                a
            }
        });
    let rms_a = [0, 1].map(|i| {
        let v: Vec<f64> = measured.iter().map(|s| s.act[i].i_q_a).collect();
        crate::signal::rms(&v)
    });
    Ok(Motion {
        knee_power_w: (crate::signal::mean(&peaks), max_knee),
        ankle_torque_nm,
        hip_error_m,
        worst_travel_m,
        faults,
        lowest_limit_a: super::leg::lowest_limits(&samples),
        rated_a,
        rms_a,
    })
}

/// Runs experiment 12.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(12, "Motor-position mode 2 Hz, 0.32 m, 10 kg");
    let m = match motion() {
        Ok(m) => m,
        Err(e) => {
            r.not_reproduced = Some(format!("run failed: {e}"));
            return r;
        }
    };
    let run_s = FADE_S + CYCLES as f64 / MOTION.0;
    r.push(Row::gated(
        format!(
            "hip travel, worst of {CYCLES} cycles after a {} s fade-in / fault frames",
            fmt(FADE_S, 1)
        ),
        "0.32 m",
        format!("{} m / {}", fmt(m.worst_travel_m, 3), m.faults),
        "0.32 m ± 10 %, no fault",
        (m.worst_travel_m - MOTION.1).abs() <= 0.1 * MOTION.1 && m.faults == 0,
    ));
    r.push(Row::gated(
        format!(
            "no derating during the {} s run: lowest current limit ankle, knee",
            fmt(run_s, 1)
        ),
        "endurance tests",
        format!(
            "{}, {} A",
            fmt(m.lowest_limit_a[0], 1),
            fmt(m.lowest_limit_a[1], 1)
        ),
        format!("= {} A", fmt(m.rated_a, 1)),
        m.lowest_limit_a.iter().all(|l| *l >= m.rated_a - 1e-3),
    ));
    r.push(Row::reported(
        "knee mechanical power, mean per-cycle peak / max",
        "≈ 305 W (360 W predicted), up to 310 W",
        format!(
            "{} / {} W",
            fmt(m.knee_power_w.0, 0),
            fmt(m.knee_power_w.1, 0)
        ),
    ));
    r.push(Row::reported(
        "ankle torque, max",
        "up to 250 N·m",
        format!("{} N·m", fmt(m.ankle_torque_nm, 0)),
    ));
    r.push(Row::reported(
        "hip error, max over the measured cycles",
        "-",
        format!("{} cm", fmt(100.0 * m.hip_error_m, 2)),
    ));
    let i_860 = CONTINUOUS_N / DriveNominal::PAPER.force_per_amp_n_per_a;
    let show = |i: f64| {
        time_to_soft_limit_s(i)
            .map_or_else(|| "never (1 h)".to_string(), |t| format!("{} s", fmt(t, 0)))
    };
    r.push(Row::reported(
        "endurance: rms q current ankle / knee, and the time from 25 °C to the 140 °C soft limit at it (cooled)",
        format!("860 N continuous = {} A: {}", fmt(i_860, 2), show(i_860)),
        format!(
            "{} A: {}; {} A: {}",
            fmt(m.rms_a[0], 1),
            show(m.rms_a[0]),
            fmt(m.rms_a[1], 1),
            show(m.rms_a[1])
        ),
    ));
    r
}
