//! The paper's impedance test on the leg (`docs/paper.md` §7): 10 kg, OSC compliant in x and stiff
//! in y (`OscGains::compliant_x_stiff_y`), both firmware nodes in the loop. Measures the
//! apparent hip stiffness from 1 s pushes in x and in y (hip displacement after it settles),
//! compares it with Λ K_p, then strikes the hip with a hammer (2000 N for 2 ms, 4 N·s, down)
//! and reports the peak excursion, the settling and the faults.
//!
//! `cargo run -p vlca-sim --release --example leg_impedance`

use nalgebra::{Matrix2, Vector2};
use vlca_leg::model::UP_DOWN_CENTER_M;
use vlca_leg::osc::{task_inertia, OscGains};
use vlca_protocol::{decode, Message};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};

fn faults(sim: &mut LegSim) -> usize {
    let mut n = 0;
    while let Some(f) = sim.recv() {
        if let Ok((node, m @ Message::Fault { .. })) = decode(&f) {
            println!("t {:.3} node {} {m:?}", sim.time_s(), node.raw());
            n += 1;
        }
    }
    n
}

/// Mean hip position over `dt_s` from now, with the force `f` applied.
fn mean_hip(sim: &mut LegSim, f: Vector2<f64>, dt_s: f64) -> Vector2<f64> {
    let t_end = sim.time_s() + dt_s;
    let (mut sum, mut n) = (Vector2::zeros(), 0.0);
    while sim.time_s() < t_end {
        sim.external_force = f;
        sim.step_until(sim.time_s() + 1e-3);
        sum += sim.state().hip_m;
        n += 1.0;
    }
    sum / n
}

fn main() {
    let center = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
    let mut sim = LegSim::new(LegSimConfig::default()).expect("leg");
    let gains = OscGains::compliant_x_stiff_y();
    sim.hold_and_enable(center, gains).expect("enable");
    sim.step_until(1.0);
    let mut n_faults = faults(&mut sim);
    let lam = task_inertia(sim.model(), sim.state().q_rad).expect("regular");
    let k_model = lam * Matrix2::from_diagonal(&gains.kp);
    let rest = mean_hip(&mut sim, Vector2::zeros(), 0.5);
    let (fx, fy) = (20.0, 100.0);
    let _ = mean_hip(&mut sim, Vector2::new(fx, 0.0), 1.5);
    let px = mean_hip(&mut sim, Vector2::new(fx, 0.0), 0.5);
    let _ = mean_hip(&mut sim, Vector2::zeros(), 1.5);
    let _ = mean_hip(&mut sim, Vector2::new(0.0, -fy), 1.5);
    let py = mean_hip(&mut sim, Vector2::new(0.0, -fy), 0.5);
    let _ = mean_hip(&mut sim, Vector2::zeros(), 1.5);
    n_faults += faults(&mut sim);
    let kx = fx / (px[0] - rest[0]);
    let ky = fy / (rest[1] - py[1]);
    println!(
        "push {fx} N in x: {:.2} mm, k_x {:.0} N/m; push {fy} N down: {:.2} mm, k_y {:.0} N/m; ratio k_y/k_x {:.1}",
        (px[0] - rest[0]) * 1e3,
        kx,
        (rest[1] - py[1]) * 1e3,
        ky,
        ky / kx
    );
    println!(
        "model Λ K_p: k_xx {:.0} N/m, k_yy {:.0} N/m, k_xy {:.0} N/m",
        k_model[(0, 0)],
        k_model[(1, 1)],
        k_model[(0, 1)]
    );
    // Hammer: 2000 N for 2 ms downwards.
    let before = sim.state().hip_m;
    sim.apply_hip_force(Vector2::new(0.0, -2000.0), 2e-3);
    let t0 = sim.time_s();
    let mut peak: f64 = 0.0;
    let mut settled = None;
    while sim.time_s() < t0 + 2.0 {
        sim.step_until(sim.time_s() + 1e-3);
        let e = (sim.state().hip_m - before).norm();
        peak = peak.max(e);
        if e > 1e-3 {
            settled = None;
        } else if settled.is_none() {
            settled = Some(sim.time_s() - t0);
        }
    }
    n_faults += faults(&mut sim);
    let a = sim.actuator(0).expect("ankle");
    let k = sim.actuator(1).expect("knee");
    println!(
        "hammer 4 N.s down: peak excursion {:.2} mm, within 1 mm after {}; final error {:.2} mm; faults {n_faults}; winding {:.1} / {:.1} C",
        peak * 1e3,
        settled.map_or("never".into(), |t| format!("{:.3} s", t)),
        (sim.state().hip_m - before).norm() * 1e3,
        a.peak_winding_c,
        k.peak_winding_c
    );
}
