//! Experiment 1: open-loop frequency response, blocked output, motor current to elastomer force,
//! identified with an exponential chirp from 0.1 to 200 Hz and a second-order fit, as the paper
//! does (Section "Actuator Force Feedback Control").
//!
//! Three runs, all with the firmware node in current mode, every setpoint a `CurrentSetpoint`
//! frame:
//!
//! 1. **Static holds** (blocked): two current levels; `k_r` = Δ(load-cell force)/Δ(deflection),
//!    the paper's method. The deflection is the firmware's elastomer force over its configured
//!    stiffness (`x_r = F_k / k_fw`), both from telemetry.
//! 2. **Chirp** (blocked): `i = i_0 + A·chirp(t)`; the response `F_k / i_q` (telemetry force, the
//!    motor's q current as a current probe reads it) is fitted with
//!    `g e^{-sτ} / (a s² + b s + 1)`. With the known `N = η k_τ N_m` and `k_r` from run 1:
//!    `M = a k_r`, `B = b k_r`, `J_m = (M - m_r)/N_m²` (`m_r` known).
//! 3. **Motor-side step** (free 10 kg output mass, no output damping): a current step makes the
//!    drivetrain a first-order system `(M + m_o) v̇ + b_m N_m² v = N i` below the elastomer mode
//!    (119 Hz), so the motor-velocity telemetry gives `b_m = N / (N_m · ω_∞/i)` directly.
//!    `b_r = B - b_m N_m²` then separates the elastomer's damping from the drivetrain's: in the
//!    blocked test alone only their sum `B` is identifiable.

use crate::complex::{Complex, ComplexExt};
use crate::freq::log_grid_hz;
use crate::ident::{fit_second_order, frf, max_deviation, ExpChirp, FrfPoint, SecondOrder};
use crate::paper_model::ActuatorParams;
use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError, Sample};
use crate::signal::{fit_first_order_step, mean};
use vlca_sim::{ActuatorSimConfig, Output};

/// Seed of every run of this experiment.
pub const SEED: u64 = 1;
/// Preload current of the chirp, A (≈ 535 N, keeps the elastomer compressed).
pub const PRELOAD_A: f64 = 4.0;
/// Chirp amplitude, A (≈ ±900 N at the 18 Hz resonance); above [`CHIRP_RISE_HZ`] it grows in
/// proportion to frequency, up to [`CHIRP_MAX_A`], to keep the force response well above the
/// telemetry resolution (0.5 N) where the plant rolls off at -40 dB/decade.
pub const CHIRP_A: f64 = 3.0;
/// Frequency above which the chirp amplitude rises, Hz.
pub const CHIRP_RISE_HZ: f64 = 30.0;
/// Largest chirp amplitude, A (4 A preload + 12 A stays below the 31 A limit).
pub const CHIRP_MAX_A: f64 = 12.0;
/// The sweep (docs/validation.md, experiment 1: 0.1 to 200 Hz). It runs on to 250 Hz so that 200 Hz
/// lies inside the band, not in the fade-out of its last cycles; the response is evaluated from 0.5
/// to 200 Hz.
pub const CHIRP: ExpChirp = ExpChirp {
    f0_hz: 0.1,
    f1_hz: 250.0,
    duration_s: 25.0,
};
/// Output mass of the motor-side run, kg.
pub const FREE_MASS_KG: f64 = 10.0;
/// Current of the motor-side step, A, and its length, s: with the loss split's small `b_m`
/// (docs/sim.md, "Loss split") the free drivetrain's time constant `(M + m_o) / (b_m N_m²)` is
/// about 2 s, so the step runs four of them, small enough that the mass stays inside the joint
/// encoder's range.
pub const STEP_A: f64 = 0.1;
/// See [`STEP_A`].
pub const STEP_S: f64 = 8.0;
/// Moment arm of the free-mass output, m (only maps the screw travel to a joint angle).
const FREE_ARM_M: f64 = 0.5;

/// What the identification found.
#[derive(Clone, Debug, PartialEq)]
pub struct Identified {
    /// Stiffness from the static holds, N/m.
    pub k_r: f64,
    /// Elastomer damping, N·s/m.
    pub b_r: f64,
    /// Motor-side inertia, kg·m².
    pub j_m: f64,
    /// Motor-side viscous friction, N·m·s.
    pub b_m: f64,
    /// The second-order fit of the chirp response.
    pub fit: SecondOrder,
    /// Reflected mass from the motor-side run (M + m_o - m_o), kg.
    pub m_motor_side: f64,
    /// Measured frequency response.
    pub points: Vec<FrfPoint>,
    /// Response with the commanded (not measured) current as input.
    pub points_commanded: Vec<FrfPoint>,
}

fn hold(rig: &mut Rig, i_a: f64, duration_s: f64) -> Result<Vec<Sample>, RigError> {
    let n = (duration_s / rig.period_s()).round() as usize;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push(rig.step(Rig::current(i_a))?);
    }
    rig.check_no_fault()?;
    Ok(out)
}

/// Mean load-cell force and deflection over the samples whose telemetry slot carried a fresh
/// load-cell value (every 11th frame).
fn static_point(s: &[Sample], k_fw: f64) -> (f64, f64) {
    let lc: Vec<f64> = s
        .iter()
        .map(|x| f64::from(x.telemetry.load_cell_n))
        .collect();
    let x: Vec<f64> = s
        .iter()
        .map(|x| f64::from(x.telemetry.force_n) / k_fw)
        .collect();
    (mean(&lc), mean(&x))
}

fn blocked_rig() -> Result<Rig, RigError> {
    let mut rig = Rig::new(ActuatorSimConfig {
        output: Output::Blocked,
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    rig.enable()?;
    Ok(rig)
}

/// Runs the three identification runs.
pub fn identify() -> Result<Identified, RigError> {
    let p = ActuatorParams::PAPER;
    let n = p.n_force_per_amp();
    let mut rig = blocked_rig()?;
    let k_fw = f64::from(rig.sim.node().config().elastomer.stiffness_n_per_m);

    // 1. Static holds.
    hold(&mut rig, 2.0, 0.5)?;
    let lo = hold(&mut rig, 2.0, 0.3)?;
    hold(&mut rig, 6.0, 0.5)?;
    let hi = hold(&mut rig, 6.0, 0.3)?;
    let (f_lo, x_lo) = static_point(&lo, k_fw);
    let (f_hi, x_hi) = static_point(&hi, k_fw);
    let k_r = (f_hi - f_lo) / (x_hi - x_lo);

    // 2. Chirp around the preload.
    hold(&mut rig, PRELOAD_A, 0.5)?;
    let base = hold(&mut rig, PRELOAD_A, 0.2)?;
    let i0 = mean(&base.iter().map(|s| s.truth.i_q_a).collect::<Vec<_>>());
    let f0 = mean(
        &base
            .iter()
            .map(|s| f64::from(s.telemetry.force_n))
            .collect::<Vec<_>>(),
    );
    let t_start = rig.time_s();
    let total = CHIRP.duration_s + 0.5;
    let steps = (total / rig.period_s()).round() as usize;
    let mut u = Vec::with_capacity(steps);
    let mut u_cmd = Vec::with_capacity(steps);
    let mut y = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t = rig.time_s() - t_start;
        let amp = (CHIRP_A * CHIRP.frequency_hz(t) / CHIRP_RISE_HZ).clamp(CHIRP_A, CHIRP_MAX_A);
        let i = PRELOAD_A + amp * CHIRP.value(t) * CHIRP.envelope(t);
        let s = rig.step(Rig::current(i))?;
        u.push(s.i_q_window_mean_a - i0);
        u_cmd.push(s.setpoint - PRELOAD_A);
        y.push(f64::from(s.telemetry.force_n) - f0);
    }
    rig.check_no_fault()?;
    let grid = log_grid_hz(0.5, 200.0, 10);
    let dt = rig.period_s();
    let mut points = frf(&u, &y, dt, &grid, 3, 0.005);
    // Remove the probe's window response sinc(ωT/2).
    for p in &mut points {
        let x = core::f64::consts::PI * p.hz * dt;
        p.h *= x.sin() / x;
    }
    let points_commanded = frf(&u_cmd, &y, dt, &grid, 3, 0.005);
    let fit = fit_second_order(&points, 1e-3).ok_or(RigError::Timeout("second-order fit"))?;

    // 3. Motor-side step on a free mass.
    let mut free = Rig::new(ActuatorSimConfig {
        output: Output::FreeMass {
            mass_kg: FREE_MASS_KG,
            damping_ns_per_m: 0.0,
            arm_m: FREE_ARM_M,
        },
        seed: SEED,
        ..ActuatorSimConfig::default()
    })?;
    free.enable()?;
    hold(&mut free, 0.0, 0.2)?;
    let t_step = free.time_s();
    let step = hold(&mut free, STEP_A, STEP_S)?;
    // Only frames whose slot carried the motor velocity (every 11th).
    let mut ts = Vec::new();
    let mut vs = Vec::new();
    for s in &step {
        if s.slot == Some(4) {
            ts.push(s.t_s);
            vs.push(f64::from(s.telemetry.motor_vel_rad_s));
        }
    }
    // Hold the mass back before it runs away.
    hold(&mut free, -STEP_A, STEP_S)?;
    let (w_inf, tau, _) = fit_first_order_step(&ts, &vs, t_step, 0.01, 20.0)
        .ok_or(RigError::Timeout("first-order fit"))?;
    let b_m = n * STEP_A / (p.n_m_rad_per_m * w_inf);
    let m_total = tau * b_m * p.n_m_rad_per_m * p.n_m_rad_per_m;
    let big_m = fit.a * k_r;
    let big_b = fit.b * k_r;
    Ok(Identified {
        k_r,
        b_r: big_b - b_m * p.n_m_rad_per_m * p.n_m_rad_per_m,
        j_m: (big_m - p.m_r_kg) / (p.n_m_rad_per_m * p.n_m_rad_per_m),
        b_m,
        fit,
        m_motor_side: m_total - FREE_MASS_KG,
        points,
        points_commanded,
    })
}

fn within(x: f64, truth: f64, tol: f64) -> bool {
    ((x - truth) / truth).abs() <= tol
}

/// Runs experiment 1.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(1, "Open-loop FR, blocked output (chirp 0.1-200 Hz)");
    let id = match identify() {
        Ok(id) => id,
        Err(e) => {
            r.not_reproduced = Some(format!("run failed: {e}"));
            return r;
        }
    };
    let p = ActuatorParams::PAPER;
    let model = |w: f64| p.force_per_current(Complex::jw(w));
    let (db, deg) = max_deviation(&id.points, model, 200.0);
    r.push(Row::gated(
        "measured F_k/i_q vs paper model, max |Δ| to 200 Hz",
        "match",
        format!("{} dB, {}°", fmt(db, 2), fmt(deg, 2)),
        "≤ 1 dB and ≤ 5°",
        db <= 1.0 && deg <= 5.0,
    ));
    let (db_c, deg_c) = max_deviation(&id.points_commanded, model, 200.0);
    r.push(Row::reported(
        "same with the commanded current as input (current-loop lag)",
        "-",
        format!("{} dB, {}°", fmt(db_c, 2), fmt(deg_c, 2)),
    ));
    r.push(Row::reported(
        "fit: natural frequency, damping ratio, delay",
        "18.2 Hz, 0.23",
        format!(
            "{} Hz, {}, {} ms",
            fmt(id.fit.natural_frequency_hz(), 2),
            fmt(id.fit.damping_ratio(), 3),
            fmt(id.fit.delay_s * 1e3, 3)
        ),
    ));
    r.push(Row::reported(
        "fit: DC gain (N = η k_τ N_m)",
        "133.7 N/A",
        format!("{} N/A", fmt(id.fit.gain, 1)),
    ));
    let n2 = p.n_m_rad_per_m * p.n_m_rad_per_m;
    let rows = [
        (
            "k_r (load cell / deflection)",
            p.k_r_n_per_m,
            id.k_r,
            "N/m",
            0,
        ),
        (
            "B = b_m N_m² + b_r (the blocked output's damping)",
            p.reflected_damping_ns_per_m(),
            id.b_r + id.b_m * n2,
            "N·s/m",
            0,
        ),
        ("J_m", p.j_m_kg_m2, id.j_m, "kg·m²", 7),
    ];
    for (name, truth, got, unit, dec) in rows {
        let paper = if dec == 0 {
            format!("{truth:.3e} {unit}")
        } else {
            format!("{truth:.2e} {unit}")
        };
        r.push(Row::gated(
            format!("identified {name}"),
            paper,
            format!("{got:.3e} {unit} ({:+.1} %)", 100.0 * (got / truth - 1.0)),
            "±10 %",
            within(got, truth, 0.10),
        ));
    }
    // The split of B is the simulator's choice (docs/sim.md, "Loss split"), not the paper's: the
    // motor-side step recovers what the simulator was given.
    let split = [
        (
            "b_r",
            p.b_r_ns_per_m,
            vlca_sim::elastomer::ACTUATOR_DAMPING_NS_PER_M,
            id.b_r,
            "N·s/m",
        ),
        (
            "b_m (motor-side step)",
            p.b_m_nms,
            vlca_sim::drivetrain::LOSS_SPLIT_B_M_NMS,
            id.b_m,
            "N·m·s",
        ),
    ];
    for (name, paper, sim, got, unit) in split {
        r.push(
            Row::gated(
                format!("identified {name} against the simulator's loss split"),
                format!("{sim:.3e} {unit} (paper's split {paper:.2e})"),
                format!("{got:.3e} {unit} ({:+.1} %)", 100.0 * (got / sim - 1.0)),
                "±10 %",
                within(got, sim, 0.10),
            )
            .calibration(),
        );
    }
    r.push(Row::reported(
        "J_m N_m² + m_r cross-check from the motor-side run",
        format!("{} kg", fmt(p.reflected_mass_kg(), 1)),
        format!("{} kg", fmt(id.m_motor_side, 1)),
    ));
    r
}
