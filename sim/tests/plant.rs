//! Plant models against analytic solutions, and determinism.

use vlca_sim::actuator::{ActuatorParams, ActuatorPlant, Output};
use vlca_sim::elastomer::{ElastomerParams, Material};
use vlca_sim::thermal::Cooling;
use vlca_sim::{ActuatorSim, ActuatorSimConfig, BusConfig, ElastomerChoice};

const K_R: f64 = 5.5e6; // docs/paper.md §1
const N_FORCE_PER_A: f64 = 0.9 * 0.0448 * 3316.0; // η k_τ N_m, docs/paper.md §1

/// Analytic k_r N / (M s² + B s + k_r) with the exact N_m, M and B of the drivetrain defaults.
fn analytic(f_hz: f64) -> (f64, f64) {
    let d = vlca_sim::drivetrain::DrivetrainParams::default();
    let n = 0.9 * 0.0448 * d.n_m_rad_per_m();
    let m = d.reflected_mass_kg();
    let b = d.reflected_damping_ns_per_m() + 2.0e4;
    let w = 2.0 * std::f64::consts::PI * f_hz;
    let re = K_R - m * w * w;
    let im = b * w;
    let mag = K_R * n / (re * re + im * im).sqrt();
    let ph = -im.atan2(re);
    (mag, ph)
}

/// Gain and phase of elastomer force over q current at `f_hz`, by correlation over whole
/// periods after the transient, with the current imposed (current-driven identification).
fn measure(elastomer: ElastomerParams, f_hz: f64) -> (f64, f64) {
    let params = ActuatorParams {
        elastomer,
        output: Output::Blocked,
        ..ActuatorParams::default()
    };
    let mut plant = ActuatorPlant::new(params, Cooling::on());
    let dt = 5e-5;
    let amp = 1.0;
    let w = 2.0 * std::f64::consts::PI * f_hz;
    // Settle 1.5 s (transient decays with ζ ω_n = 26 s^-1), then integrate 10 whole periods
    // (at least 0.5 s).
    let periods = (10.0_f64).max((0.5 * f_hz).ceil());
    let n_settle = (1.5 / dt) as usize;
    let n_meas = (periods / f_hz / dt).round() as usize;
    let (mut si, mut sq) = (0.0, 0.0);
    for k in 0..(n_settle + n_meas) {
        let t = k as f64 * dt;
        // Hold the mid-step value (zero-order hold centred on the step).
        let i = amp * (w * (t + 0.5 * dt)).sin();
        plant.step_current_driven(dt, i);
        if k >= n_settle {
            // The force after the step belongs to t + dt.
            let tf = t + dt;
            let f = plant.state().deflection_m * K_R;
            si += f * (w * tf).sin();
            sq += f * (w * tf).cos();
        }
    }
    let scale = 2.0 / n_meas as f64;
    let (a, b) = (si * scale, sq * scale);
    ((a * a + b * b).sqrt() / amp, b.atan2(a))
}

fn check_bode(elastomer: ElastomerParams, label: &str) {
    let mut worst_db: f64 = 0.0;
    let mut worst_deg: f64 = 0.0;
    for &f in &[
        1.0, 2.0, 5.0, 10.0, 15.0, 18.2, 20.0, 30.0, 50.0, 80.0, 120.0, 200.0,
    ] {
        let (m, p) = measure(elastomer, f);
        let (ma, pa) = analytic(f);
        let db = 20.0 * (m / ma).log10();
        let mut dp = (p - pa).to_degrees();
        while dp > 180.0 {
            dp -= 360.0;
        }
        while dp < -180.0 {
            dp += 360.0;
        }
        println!("{label} {f:6.1} Hz: {db:+.3} dB {dp:+.3} deg");
        worst_db = worst_db.max(db.abs());
        worst_deg = worst_deg.max(dp.abs());
    }
    println!("{label}: worst {worst_db:.3} dB, {worst_deg:.3} deg");
    assert!(worst_db < 1.0, "{label}: {worst_db} dB");
    assert!(worst_deg < 5.0, "{label}: {worst_deg} deg");
}

#[test]
fn blocked_current_to_force_matches_second_order_model() {
    check_bode(ElastomerParams::paper_linear(), "paper-linear");
}

#[test]
fn blocked_response_with_full_pu90a_model_stays_within_tolerance() {
    check_bode(
        ElastomerParams::installed(Material::Polyurethane90A),
        "pu90a-full",
    );
}

#[test]
fn free_vibration_is_18_2_hz_with_damping_ratio_0_23() {
    let params = ActuatorParams::default();
    let mut plant = ActuatorPlant::new(params, Cooling::on());
    plant.set_deflection(1e-4);
    let dt = 1e-5;
    let mut prev = plant.state().deflection_m;
    let mut peaks: Vec<(f64, f64)> = Vec::new();
    let mut rising = false;
    for k in 0..40_000 {
        plant.step_current_driven(dt, 0.0);
        let x = plant.state().deflection_m;
        if x < prev && rising {
            peaks.push((k as f64 * dt, prev));
        }
        rising = x > prev;
        prev = x;
    }
    // Positive peaks: period and logarithmic decrement.
    let pos: Vec<_> = peaks.iter().filter(|p| p.1 > 0.0).take(3).collect();
    assert!(pos.len() >= 3, "{peaks:?}");
    let td = pos[1].0 - pos[0].0;
    let delta = (pos[0].1 / pos[1].1).ln();
    let zeta = delta / (4.0 * std::f64::consts::PI * std::f64::consts::PI + delta * delta).sqrt();
    let wd = 2.0 * std::f64::consts::PI / td;
    let fn_hz = wd / (1.0 - zeta * zeta).sqrt() / (2.0 * std::f64::consts::PI);
    println!("f_n {fn_hz:.3} Hz, zeta {zeta:.4}");
    assert!((fn_hz - 18.2).abs() < 0.1, "{fn_hz}");
    assert!((zeta - 0.23).abs() < 0.005, "{zeta}");
    let _ = N_FORCE_PER_A;
}

fn run_sim(seed: u64) -> (Vec<u64>, vlca_sim::bus::BusStats) {
    let mut sim = ActuatorSim::new(ActuatorSimConfig {
        seed,
        material: ElastomerChoice::Installed(Material::Polyurethane90A),
        bus: BusConfig {
            drop_prob: 0.05,
            seed,
            ..BusConfig::default()
        },
        ..ActuatorSimConfig::default()
    })
    .unwrap();
    sim.plant_mut().set_deflection(2e-4);
    let mut trace = Vec::new();
    for k in 1..=200 {
        sim.step_until(k as f64 * 1e-3);
        let s = sim.state();
        let fs = sim.slot().last_force_sample;
        let cs = sim.slot().last_current_sample;
        trace.extend([
            s.deflection_m.to_bits(),
            s.motor_pos_rad.to_bits(),
            s.winding_c.to_bits(),
            u64::from(fs.load_cell_n.to_bits()),
            fs.deflection_abs_counts as u64,
            u64::from(cs.i_a_a.to_bits()),
            u64::from(cs.bus_v.to_bits()),
        ]);
    }
    (trace, sim.bus_stats())
}

#[test]
fn same_seed_gives_bit_identical_runs() {
    let (a, sa) = run_sim(42);
    let (b, sb) = run_sim(42);
    assert_eq!(a, b);
    assert_eq!(sa, sb);
    let (c, _) = run_sim(43);
    assert_ne!(a, c, "a different seed must change the sensor noise");
}

/// The paper's impact test (`docs/paper.md` §5) in miniature: the same hammer on the screw end,
/// elastic mounting (PU 90A) against rigid mounting (elastomer replaced by a stiff link). The
/// load-cell peak is set by the hammer contact and stays similar; the ground link sees a lower
/// peak with the elastomer.
#[test]
fn hammer_impact_elastic_against_rigid_mounting() {
    use vlca_sim::actuator::Hammer;
    let run = |e: ElastomerParams| {
        let params = ActuatorParams {
            elastomer: e,
            ..ActuatorParams::default()
        };
        let mut plant = ActuatorPlant::new(params, Cooling::on());
        plant.hammer = Some(Hammer::strike(0.5, 3.0, 2.0e7, 0.0));
        let (mut lc, mut ground) = (0.0_f64, 0.0_f64);
        for _ in 0..2000 {
            plant.step_current_driven(5e-5, 0.0);
            let s = plant.state();
            lc = lc.max(s.load_cell_n.abs());
            ground = ground.max(s.ground_force_n.abs());
        }
        (lc, ground)
    };
    let (lc_e, g_e) = run(ElastomerParams::installed(Material::Polyurethane90A));
    let (lc_r, g_r) = run(ElastomerParams::linear(5.0e8, 2.0e4));
    println!("elastic: load cell {lc_e:.0} N, ground {g_e:.0} N; rigid: load cell {lc_r:.0} N, ground {g_r:.0} N");
    assert!((lc_e - lc_r).abs() < 0.1 * lc_r, "load-cell peaks differ");
    assert!(g_e < 0.5 * g_r, "the elastomer must lower the ground peak");
}
