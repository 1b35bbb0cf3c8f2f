//! Experiment 9: impact. A hammer strikes the actuator's output, 83 seeded trials for each of two
//! mountings (docs/paper.md §5): elastic (the paper's elastomer) and rigid (elastomer bypassed:
//! [`RIGID_FACTOR`] times stiffer, light damping).
//!
//! The simulator's output is a free mass of [`OUTPUT_KG`] (output link and load cell). The
//! hammer is modelled here, in the test: a [`HAMMER_KG`] mass arriving at [`HAMMER_M_S`] (±5 %,
//! seeded) that touches the output through a linear contact of [`CONTACT_N_PER_M`]; each
//! current-loop tick the contact force is applied to the output as an external force. The load
//! cell at the impact point reads the contact force; the force reaching the actuator's ground
//! link is the one the elastomer (or the bypass) transmits, `F_k - F_k(0)`. The firmware holds a
//! [`PRELOAD_N`] force setpoint (force mode, default controller) with its stiffness parameter
//! set to the mounting's.
//!
//! Gates (docs/validation.md): the load-cell peak is similar (mean of the two within 25 %; the
//! contact is dominated by the hammer and the output mass, not by what is behind them), and the
//! impulse reaching the ground link over the contact window ([`WINDOW_S`]) is lower with the
//! elastomer.

use crate::report::{fmt, ExperimentResult, Row};
use crate::rig::{Rig, RigError};
use crate::signal::mean;
use vlca_protocol::ParamId;
use vlca_sim::elastomer::ElastomerParams;
use vlca_sim::scheduler::scenario_rng;
use vlca_sim::{ActuatorSimConfig, ElastomerChoice, Output};

/// Trials per mounting (the paper).
pub const TRIALS: usize = 83;
/// Output mass, kg (chosen: output link with load cell).
pub const OUTPUT_KG: f64 = 5.0;
/// Hammer mass, kg (chosen).
pub const HAMMER_KG: f64 = 0.5;
/// Hammer speed at contact, m/s (chosen: a 0.2 m drop).
pub const HAMMER_M_S: f64 = 2.0;
/// Contact stiffness, N/m (chosen: a hard-rubber hammer tip).
pub const CONTACT_N_PER_M: f64 = 2.0e6;
/// Rigid mounting: stiffness multiple of k_r (15: 8.25e7 N/m, inside the firmware's stiffness
/// parameter range of at most 1e8 N/m).
pub const RIGID_FACTOR: f64 = 15.0;
/// Force setpoint held during the trials, N.
pub const PRELOAD_N: f64 = 200.0;
/// Window over which the transmitted impulse is integrated, s (a few contact durations).
pub const WINDOW_S: f64 = 0.01;
/// Seed.
pub const SEED: u64 = 9;

/// Per-trial figures: (load-cell peak N, transmitted peak N, transmitted impulse N·s).
pub fn trials(rigid: bool) -> Result<Vec<(f64, f64, f64)>, RigError> {
    let p = crate::paper_model::ActuatorParams::PAPER;
    let mounting = if rigid {
        ElastomerParams::linear(RIGID_FACTOR * p.k_r_n_per_m, 2000.0)
    } else {
        ElastomerParams::paper_linear()
    };
    let mut rng = scenario_rng(SEED);
    let mut out = Vec::with_capacity(TRIALS);
    for trial in 0..TRIALS {
        let mut rig = Rig::new(ActuatorSimConfig {
            output: Output::FreeMass {
                mass_kg: OUTPUT_KG,
                damping_ns_per_m: 0.0,
                arm_m: 0.0458,
            },
            material: ElastomerChoice::Custom(mounting),
            seed: SEED + trial as u64,
            ..ActuatorSimConfig::default()
        })?;
        rig.write_param(ParamId::StiffnessNPerM, mounting.k0_n_per_m as f32)?;
        rig.enable()?;
        for _ in 0..300 {
            rig.step(Rig::force(PRELOAD_N, 0.0))?;
        }
        let v0 = HAMMER_M_S * (1.0 + 0.05 * (2.0 * rng.uniform() - 1.0));
        let f0 = rig.sim.state().elastomer_force_n;
        // The hammer starts just off the output surface, moving towards -x.
        let x_out = rig.sim.state().output_pos_m;
        let (mut xh, mut vh) = (x_out + 1e-4, -v0);
        let dt = 1.0 / f64::from(rig.sim.rates().current_hz);
        let (mut lc_peak, mut tr_peak, mut impulse) = (0.0f64, 0.0f64, 0.0);
        let mut t = 0.0;
        let steps = (0.05 / rig.period_s()).round() as usize;
        for _ in 0..steps {
            rig.step_with(Rig::force(PRELOAD_N, 0.0), |sim| {
                let s = sim.state();
                let pen = s.output_pos_m - xh;
                let fc = if pen > 0.0 {
                    CONTACT_N_PER_M * pen
                } else {
                    0.0
                };
                sim.set_external_force_n(-fc);
                vh += fc / HAMMER_KG * dt;
                xh += vh * dt;
                lc_peak = lc_peak.max(fc);
                let tr = s.elastomer_force_n - f0;
                tr_peak = tr_peak.max(tr.abs());
                if t < WINDOW_S {
                    impulse += tr.abs() * dt;
                }
                t += dt;
            })?;
        }
        rig.check_no_fault()?;
        out.push((lc_peak, tr_peak, impulse));
    }
    Ok(out)
}

/// Runs experiment 9.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(9, "Impact: hammer on the output, 83 trials per mounting");
    let (el, rg) = match (trials(false), trials(true)) {
        (Ok(a), Ok(b)) => (a, b),
        (a, b) => {
            let e = [a.err(), b.err()]
                .into_iter()
                .flatten()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ");
            r.not_reproduced = Some(format!("run failed: {e}"));
            return r;
        }
    };
    let m = |v: &[(f64, f64, f64)], k: usize| {
        mean(&v.iter().map(|x| [x.0, x.1, x.2][k]).collect::<Vec<_>>())
    };
    let (lc_e, lc_r) = (m(&el, 0), m(&rg, 0));
    let (tp_e, tp_r) = (m(&el, 1), m(&rg, 1));
    let (im_e, im_r) = (m(&el, 2), m(&rg, 2));
    r.push(Row::gated(
        "load-cell peak, mean: elastic / rigid",
        "about the same",
        format!("{} / {} N", fmt(lc_e, 0), fmt(lc_r, 0)),
        "within 25 %",
        ((lc_e - lc_r) / lc_r).abs() <= 0.25,
    ));
    r.push(Row::gated(
        "impulse reaching the ground link in 10 ms, mean: elastic / rigid",
        "less with the elastomer",
        format!("{} / {} N·s", fmt(im_e, 3), fmt(im_r, 3)),
        "elastic < rigid",
        im_e < im_r,
    ));
    r.push(Row::reported(
        "peak force at the ground link, mean: elastic / rigid",
        "-",
        format!("{} / {} N", fmt(tp_e, 0), fmt(tp_r, 0)),
    ));
    r
}
