//! Prints the thermal calibration of docs/sim.md ("Thermal"):
//! - the one calibration: the housing-to-coolant resistance R_hc is bisected so that 860 N held
//!   with cooling settles (steady state) at 115 °C (`docs/paper.md` §4, Section VII-A);
//! - the paper's statements that validate the model, computed with the result: 860 N for 5 min
//!   below 115 °C, the 31 A / 0.5 s pulse below 115 °C (and the start temperature at which it
//!   would reach the paper's 107 °C estimate or 115 °C), the uncooled run, and the 3.59× gain;
//! - the sensitivity of those figures to the one free choice, R_wh (the data sheet fixes only
//!   C_w R_wh = 3.96 s).
//!
//! `cargo run -p vlca-sim --example thermal_calibration`

use vlca_sim::motor::MotorParams;
use vlca_sim::thermal::{Cooling, Thermal, ThermalParams, CALIBRATED_R_HC_K_PER_W};

const FORCE_PER_AMP: f64 = 0.9 * 0.0448 * 3316.0; // docs/paper.md §1
/// The paper's theoretical cooling gain of the continuous current (docs/paper.md §4).
const PAPER_GAIN: f64 = 3.59;

/// Outcome of a constant-current run.
struct Run {
    end_c: f64,
    peak_c: f64,
    /// First time (s) the winding passes `mark_c`.
    crossed_s: Option<f64>,
}

/// Runs q current `i_q` for `on_s`, then zero until `t_s` (steps of `dt`), everything starting
/// at `start_c` with 25 °C ambient.
fn run(p: ThermalParams, cooling: Cooling, i_q: f64, on_s: f64, t_s: f64, start_c: f64) -> Run {
    let m = MotorParams::default();
    let mut th = Thermal::new(p, cooling);
    th.state.winding_c = start_c;
    th.state.housing_c = start_c;
    th.state.coolant_c = start_c;
    th.peak_winding_c = start_c;
    let dt = if t_s > 100.0 { 5e-3 } else { 1e-4 };
    let mark_c = 140.0;
    let mut crossed_s = None;
    let n = (t_s / dt).round() as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        let i = if t < on_s { i_q } else { 0.0 };
        th.step(dt, 1.5 * m.resistance_ohm(th.state.winding_c) * i * i);
        if crossed_s.is_none() && th.state.winding_c > mark_c {
            crossed_s = Some(t + dt);
        }
    }
    Run {
        end_c: th.state.winding_c,
        peak_c: th.peak_winding_c,
        crossed_s,
    }
}

/// Steady winding temperature at `i_q` with cooling (an hour is over 20 housing time
/// constants).
fn steady(p: ThermalParams, i_q: f64) -> f64 {
    run(p, Cooling::on(), i_q, f64::INFINITY, 3600.0, 25.0).end_c
}

/// R_hc that makes 860 N settle at 115 °C, for the winding and housing of `p`.
fn calibrate(p: ThermalParams) -> f64 {
    let i_860 = 860.0 / FORCE_PER_AMP;
    let (mut lo, mut hi) = (0.01, 20.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if steady(
            ThermalParams {
                r_hc_k_per_w: mid,
                ..p
            },
            i_860,
        ) > 115.0
        {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Start temperature at which the 31 A / 0.5 s pulse peaks at `peak_c`.
fn pulse_start(p: ThermalParams, peak_c: f64) -> f64 {
    let (mut lo, mut hi) = (-40.0, 150.0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if run(p, Cooling::on(), 31.0, 0.5, 2.5, mid).peak_c > peak_c {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Continuous q current at 155 °C (steady state, 25 °C ambient) for a housing path `r_path`.
fn continuous_a(p: &ThermalParams, r_path: f64) -> f64 {
    let r155 = MotorParams::default().resistance_ohm(155.0);
    (130.0 / ((p.r_wh_k_per_w + r_path) * 1.5 * r155)).sqrt()
}

fn cooled_path(p: &ThermalParams) -> f64 {
    1.0 / (1.0 / p.r_ha_k_per_w + 1.0 / (p.r_hc_k_per_w + p.r_rad_k_per_w))
}

fn main() {
    let i_860 = 860.0 / FORCE_PER_AMP;
    let p = ThermalParams::default();
    println!("860 N -> i_q = {i_860:.3} A (force per amp {FORCE_PER_AMP:.1} N/A)");
    println!(
        "calibration: bisected R_hc = {:.4} K/W (compiled-in default {CALIBRATED_R_HC_K_PER_W})",
        calibrate(p)
    );
    println!(
        "parameters: R_wh {:.3} K/W, C_w {:.3} J/K, R_ha {:.3} K/W, C_h {:.1} J/K, R_hc {:.3} K/W, C_c {:.0} J/K, R_rad {:.3} K/W",
        p.r_wh_k_per_w, p.c_w_j_per_k, p.r_ha_k_per_w, p.c_h_j_per_k, p.r_hc_k_per_w, p.c_c_j_per_k, p.r_rad_k_per_w
    );
    println!(
        "860 N, cooling on : settles at {:.1} C (calibrated to 115); {:.1} C after 300 s (paper: below 115)",
        steady(p, i_860),
        run(p, Cooling::on(), i_860, f64::INFINITY, 300.0, 25.0).end_c
    );
    let off = run(p, Cooling::off(), i_860, f64::INFINITY, 900.0, 25.0);
    println!(
        "860 N, cooling off: {:.1} C after 300 s, passes 140 C (the firmware's soft limit) at {} (paper: rises quickly above safety limits)",
        run(p, Cooling::off(), i_860, f64::INFINITY, 300.0, 25.0).end_c,
        off.crossed_s
            .map_or("never in 900 s".into(), |t| format!("{t:.0} s"))
    );
    println!(
        "31 A for 0.5 s from 25 C: peak winding {:.1} C (paper: below 115); reaches 107 C from {:.0} C, 115 C from {:.0} C",
        run(p, Cooling::on(), 31.0, 0.5, 2.5, 25.0).peak_c,
        pulse_start(p, 107.0),
        pulse_start(p, 115.0)
    );
    let i_off = continuous_a(&p, p.r_ha_k_per_w);
    let k_tau = 0.0448; // docs/paper.md §1
    println!(
        "continuous torque at 155 C with an ideal jacket (housing at ambient): {:.3} N.m (paper's theory: 0.701 N.m); {:.2}x the data sheet's 4.06 A in free air (paper: 3.59x)",
        k_tau * continuous_a(&p, 0.0),
        continuous_a(&p, 0.0) / 4.06
    );
    println!(
        "continuous i_q at 155 C: uncooled {i_off:.2} A; cooled {:.2} A (gain {:.2}); ideal jacket (housing at ambient) {:.2} A (gain {:.2}); paper's theory {PAPER_GAIN}",
        continuous_a(&p, cooled_path(&p)),
        continuous_a(&p, cooled_path(&p)) / i_off,
        continuous_a(&p, 0.0),
        continuous_a(&p, 0.0) / i_off,
    );
    println!();
    println!("sensitivity to R_wh (C_w = 3.96 s / R_wh; R_hc recalibrated each time):");
    println!("| R_wh K/W | C_w J/K | R_hc K/W | 860 N at 300 s | pulse peak from 25 C | pulse start for 107 / 115 C | cooled gain |");
    println!("|---|---|---|---|---|---|---|");
    for r_wh in [0.35, 0.45, 0.55, 0.75, 0.99] {
        let mut q = ThermalParams {
            r_wh_k_per_w: r_wh,
            c_w_j_per_k: 3.96 / r_wh,
            ..p
        };
        q.r_hc_k_per_w = calibrate(q);
        let gain = continuous_a(&q, cooled_path(&q)) / continuous_a(&q, q.r_ha_k_per_w);
        println!(
            "| {r_wh:.2} | {:.1} | {:.3} | {:.1} C | {:.1} C | {:.0} / {:.0} C | {gain:.2} |",
            q.c_w_j_per_k,
            q.r_hc_k_per_w,
            run(q, Cooling::on(), i_860, f64::INFINITY, 300.0, 25.0).end_c,
            run(q, Cooling::on(), 31.0, 0.5, 2.5, 25.0).peak_c,
            pulse_start(q, 107.0),
            pulse_start(q, 115.0),
        );
    }
}
