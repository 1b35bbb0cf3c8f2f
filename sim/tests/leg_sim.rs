//! LegSim smoke and physics checks, and the paper's up-down with the firmware in the loop.

fn center() -> Vector2<f64> {
    Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1])
}

use nalgebra::Vector2;
use vlca_leg::model::{JointSpring, LegModel, LegParams, UP_DOWN_CENTER_M};
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_protocol::{decode, Message};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};

#[test]
fn starts_in_static_equilibrium_and_stays_finite() {
    let mut sim = LegSim::new(LegSimConfig::default()).unwrap();
    let s0 = sim.state();
    // The preloaded elastomers carry gravity: at t = 0 the joint torques equal g(q).
    let g = sim.model().gravity(s0.q_rad);
    sim.step_until(0.0005);
    let s = sim.state();
    assert!(
        (s.tau_nm - g).norm() < 0.05 * g.norm().max(1.0),
        "{:?} vs {g:?}",
        s.tau_nm
    );
    // Whatever the firmware does, two seconds stay finite and inside the end stops (+ margin).
    let traj = Trajectory::up_down(center(), 0.3, 1.7);
    let h = sim.osc_for(traj, OscGains::tracking());
    sim.set_host_osc(Some(h));
    sim.enable_nodes().unwrap();
    sim.step_until(2.0);
    let s = sim.state();
    assert!(s.q_rad.iter().all(|q| q.is_finite()));
    assert!(s.q_rad[0] > 1.2 && s.q_rad[0] < 3.1, "{:?}", s.q_rad);
    // Two seconds of both nodes' 1 kHz telemetry alone are 4000 frames on the bus; the host
    // loop's setpoints come on top.
    let frames = sim.bus_stats().frames;
    assert!(frames >= 4000, "{frames} frames in 2 s");
    for i in 0..2 {
        let a = sim.actuator(i).unwrap();
        assert!(a.winding_c.is_finite() && a.winding_c < 155.0);
    }
}

#[test]
fn rejects_bad_configuration() {
    let bad = LegSimConfig {
        initial_hip: Vector2::new(0.0, 2.0),
        ..LegSimConfig::default()
    };
    assert!(LegSim::new(bad).is_err());
    let bad = LegSimConfig {
        payload_kg: -1.0,
        ..LegSimConfig::default()
    };
    assert!(LegSim::new(bad).is_err());
}

#[test]
fn hip_impulse_changes_momentum_by_its_impulse() {
    // Start at rest with the preload, strike for 1 ms and compare the hip momentum change with
    // the impulse (the actuators and gravity act over 1 ms too, so allow 10 %).
    let mut sim = LegSim::new(LegSimConfig::default()).unwrap();
    let m = sim.model().p;
    let before = sim.state();
    let j0 = sim.model().jacobian(before.q_rad) * before.qd_rad_s;
    sim.apply_hip_force(Vector2::new(3000.0, 0.0), 1e-3);
    sim.step_until(1e-3);
    let after = sim.state();
    let v = sim.model().jacobian(after.q_rad) * after.qd_rad_s - j0;
    // Effective mass seen at the hip in x: Λ_xx from the task-space inertia.
    let lam = vlca_leg::osc::task_inertia(sim.model(), after.q_rad).unwrap();
    let dp = (lam * v)[0];
    assert!(
        (dp - 3.0).abs() < 0.3,
        "momentum change {dp} N.s for a 3 N.s impulse"
    );
    let _ = m;
    sim.step_until(0.01);
    assert_eq!(sim.external_force, Vector2::zeros());
}

#[test]
fn leg_runs_are_bit_identical_for_a_seed() {
    let run = |seed: u64| {
        let mut sim = LegSim::new(LegSimConfig {
            seed,
            ..LegSimConfig::default()
        })
        .unwrap();
        let h = sim.osc_for(Trajectory::Hold(center()), OscGains::tracking());
        sim.set_host_osc(Some(h));
        sim.enable_nodes().unwrap();
        let mut trace = Vec::new();
        for k in 1..=100 {
            sim.step_until(k as f64 * 2e-3);
            let s = sim.state();
            trace.push((
                s.q_rad[0].to_bits(),
                s.q_rad[1].to_bits(),
                s.tau_nm[1].to_bits(),
            ));
        }
        (trace, sim.bus_stats())
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a.0, run(6).0);
}

#[test]
fn pacer_holds_a_run_to_the_wall_clock() {
    use vlca_sim::{Pacer, Simulation};
    let mut sim = LegSim::new(LegSimConfig::default()).unwrap();
    let t0 = std::time::Instant::now();
    // 0.1 s simulated at 2x real time must take at least 50 ms of wall time.
    let mut pacer = Pacer::new(sim.time_s(), 2.0);
    pacer.run(&mut sim, 0.1, 0.005);
    assert!(t0.elapsed().as_secs_f64() >= 0.049);
    assert!((Simulation::time_s(&sim) - 0.1).abs() < 1e-9);
}

/// Runs `seconds` of the 10 kg, 1.7 Hz, 0.3 m up-down after 0.5 s of hold; returns (max hip
/// error after the first 0.5 s, hip travel, fault codes, winding peaks, lowest current limit).
fn up_down_run(
    cfg: LegSimConfig,
    seconds: f64,
) -> (f64, f64, Vec<vlca_protocol::FaultCode>, [f64; 2], f64) {
    let mut sim = LegSim::new(cfg).unwrap();
    sim.hold_and_enable(center(), OscGains::tracking()).unwrap();
    sim.step_until(0.5);
    let h = sim.osc_for(
        Trajectory::up_down(center(), 0.3, 1.7),
        OscGains::tracking(),
    );
    sim.set_host_osc(Some(h));
    let t0 = sim.time_s();
    let (mut worst, mut faults, mut travel) = (0.0f64, Vec::new(), (f64::MAX, f64::MIN));
    let mut lowest_limit = f64::MAX;
    while sim.time_s() < t0 + seconds {
        sim.step_until(sim.time_s() + 1e-3);
        let s = sim.state();
        if let Some(r) = s.hip_ref_m {
            // The first 0.5 s is the start transient (the reference starts moving at 1.6 m/s).
            if sim.time_s() > t0 + 0.5 {
                worst = worst.max((r - s.hip_m).norm());
            }
        }
        travel = (travel.0.min(s.hip_m[1]), travel.1.max(s.hip_m[1]));
        for i in 0..2 {
            let l = f64::from(sim.node(i).unwrap().telemetry().current_limit_a);
            lowest_limit = lowest_limit.min(l);
        }
        while let Some(f) = sim.recv() {
            if let Ok((_, Message::Fault { code, .. })) = decode(&f) {
                faults.push(code);
            }
        }
    }
    let peaks = [0, 1].map(|i| sim.actuator(i).unwrap().peak_winding_c);
    println!(
        "{seconds} s: hip error max {:.2} cm, travel {:.3} m, winding peaks {:.1} / {:.1} C, lowest current limit {lowest_limit:.1} A",
        worst * 100.0,
        travel.1 - travel.0,
        peaks[0],
        peaks[1]
    );
    (worst, travel.1 - travel.0, faults, peaks, lowest_limit)
}

#[test]
fn up_down_10_kg_tracks_within_the_papers_error_without_faults() {
    // docs/paper.md §7: 10 kg, 1.7 Hz, 0.3 m up-down under OSC, hip error under 2.5 cm. Both
    // firmware nodes in the loop; the host reads only telemetry. 10 s of motion.
    let (worst, travel, faults, peaks, _) = up_down_run(LegSimConfig::default(), 10.0);
    assert!(faults.is_empty(), "faults {faults:?}");
    assert!(worst < 0.025, "hip error {worst} m");
    assert!((travel - 0.3).abs() < 0.02, "travel {travel}");
    // Below the firmware's 140 °C derating soft limit (docs/firmware.md) after 10 s.
    assert!(peaks.iter().all(|p| *p < 140.0), "{peaks:?}");
}

#[test]
fn up_down_with_tuned_springs_runs_60_s_without_derating() {
    // Beyond the paper: with the parallel springs of `JointSpring::tuned_for_up_down` the same
    // motion needs little enough current to run a minute (docs/sim.md "Leg").
    let leg = LegParams::default();
    let cfg = LegSimConfig {
        leg: LegParams {
            springs: JointSpring::tuned_for_up_down(&LegModel::new(leg)),
            ..leg
        },
        ..LegSimConfig::default()
    };
    let (worst, travel, faults, peaks, lowest_limit) = up_down_run(cfg, 60.0);
    assert!(faults.is_empty(), "faults {faults:?}");
    assert!(worst < 0.025, "hip error {worst} m");
    assert!((travel - 0.3).abs() < 0.02, "travel {travel}");
    assert!(peaks.iter().all(|p| *p < 140.0), "{peaks:?}");
    // The firmware never derated (31 A is its limit before derating, docs/firmware.md).
    assert!(
        lowest_limit >= 30.9,
        "current limit fell to {lowest_limit} A"
    );
}
