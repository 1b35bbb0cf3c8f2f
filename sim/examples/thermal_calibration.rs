//! Prints the thermal calibration of docs/sim.md: bisects the housing-to-coolant resistance so
//! that 860 N held for 5 minutes with cooling ends at 115 °C (`docs/paper.md` §4), then checks the
//! uncooled run and the 31 A / 0.5 s peak with the result.
//!
//! `cargo run -p vlca-sim --example thermal_calibration`

use vlca_sim::motor::MotorParams;
use vlca_sim::thermal::{Cooling, Thermal, ThermalParams, CALIBRATED_R_HC_K_PER_W};

const FORCE_PER_AMP: f64 = 0.9 * 0.0448 * 3316.0; // docs/paper.md §1

/// Runs a constant q current for `t_s` (1 ms steps); returns (final, peak, time above 155 °C).
fn run(params: ThermalParams, cooling: Cooling, i_q: f64, t_s: f64) -> (f64, f64, Option<f64>) {
    let m = MotorParams::default();
    let mut th = Thermal::new(params, cooling);
    let dt = 1e-3;
    let mut crossed = None;
    let n = (t_s / dt).round() as usize;
    for k in 0..n {
        let p = 1.5 * m.resistance_ohm(th.state.winding_c) * i_q * i_q;
        th.step(dt, p);
        if crossed.is_none() && th.state.winding_c > 155.0 {
            crossed = Some((k + 1) as f64 * dt);
        }
    }
    (th.state.winding_c, th.peak_winding_c, crossed)
}

fn main() {
    let i_860 = 860.0 / FORCE_PER_AMP;
    let (mut lo, mut hi) = (0.01, 5.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        let p = ThermalParams {
            r_hc_k_per_w: mid,
            ..ThermalParams::default()
        };
        let (t, _, _) = run(p, Cooling::on(), i_860, 300.0);
        if t > 115.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    println!("860 N -> i_q = {i_860:.3} A (force per amp {FORCE_PER_AMP:.1} N/A)");
    println!(
        "bisected R_hc = {:.4} K/W (compiled-in default {CALIBRATED_R_HC_K_PER_W})",
        0.5 * (lo + hi)
    );
    let p = ThermalParams::default();
    println!(
        "parameters: R_wh {:.3} K/W, C_w {:.3} J/K, R_ha {:.3} K/W, C_h {:.1} J/K, R_hc {:.3} K/W, C_c {:.0} J/K, R_rad {:.3} K/W",
        p.r_wh_k_per_w, p.c_w_j_per_k, p.r_ha_k_per_w, p.c_h_j_per_k, p.r_hc_k_per_w, p.c_c_j_per_k, p.r_rad_k_per_w
    );
    let (t_on, _, _) = run(p, Cooling::on(), i_860, 300.0);
    let (t_on_ss, _, _) = run(p, Cooling::on(), i_860, 3600.0);
    println!("860 N, cooling on : winding {t_on:.1} C after 300 s, {t_on_ss:.1} C after 3600 s");
    let (t_off, _, cross) = run(p, Cooling::off(), i_860, 300.0);
    match cross {
        Some(tc) => println!(
            "860 N, cooling off: winding {t_off:.1} C after 300 s, passes 155 C at {tc:.1} s"
        ),
        None => {
            println!("860 N, cooling off: winding {t_off:.1} C after 300 s, never passes 155 C")
        }
    }
    let (_, peak31, _) = run(p, Cooling::on(), 31.0, 0.5);
    println!("31 A for 0.5 s from 25 C: peak winding {peak31:.1} C");
    // Continuous current at 155 C (25 C ambient), steady state, with and without cooling.
    let m = MotorParams::default();
    let r155 = m.resistance_ohm(155.0);
    let r_par = 1.0 / (1.0 / p.r_ha_k_per_w + 1.0 / (p.r_hc_k_per_w + p.r_rad_k_per_w));
    let i_on = (130.0 / ((p.r_wh_k_per_w + r_par) * 1.5 * r155)).sqrt();
    let i_off = (130.0 / ((p.r_wh_k_per_w + p.r_ha_k_per_w) * 1.5 * r155)).sqrt();
    println!(
        "steady continuous i_q at 155 C: cooled {i_on:.2} A, uncooled {i_off:.2} A, ratio {:.2} (paper's theory 3.59)",
        i_on / i_off
    );
}
