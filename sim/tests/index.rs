//! The motor encoder's index against lost counts (docs/firmware.md, "Encoder index"), with the
//! real core on the plant: a motor spun hard both ways over many revolutions never trips, and
//! counts lost by the encoder's counter trip `MotorEncoderCounts` at the next index, with the
//! slip in the fault frame.

use vlca_firmware::{Config, Node};
use vlca_protocol::{decode, encode, FaultCode, Message, NmtCommand, NodeId};
use vlca_sim::{ActuatorParams, ActuatorPlant, ActuatorSimConfig, Cooling, Output, WorldSim};

type Sim = WorldSim<vlca_sim::actuator_sim::OneActuator, Node>;

/// A free 10 kg output with no joint angle: the motor turns as far as it is driven.
fn free_output() -> Output {
    Output::FreeMass {
        mass_kg: 10.0,
        damping_ns_per_m: 0.0,
        arm_m: 0.0,
    }
}

fn firmware() -> Config {
    let mut c = Config::default();
    c.load_cell.check_enabled = false;
    // The free output reports no joint motion; the motor turns against a still joint.
    c.joint.encoder_consistency_rad_s = 0.0;
    c
}

fn sim() -> Sim {
    let cfg = ActuatorSimConfig {
        output: free_output(),
        seed: 11,
        ..ActuatorSimConfig::default()
    };
    let plant = ActuatorPlant::new(
        ActuatorParams {
            output: free_output(),
            ..ActuatorParams::default()
        },
        Cooling::on(),
    );
    WorldSim::with_core(&cfg, plant, Node::new(firmware())).unwrap()
}

/// What a run saw: revolutions turned, the fastest speed each way, and the fault frames.
#[derive(Debug, Default)]
struct Run {
    revolutions: f64,
    fastest_forward_rad_s: f64,
    fastest_back_rad_s: f64,
    faults: Vec<(FaultCode, u16)>,
}

/// Drives `i_q_a` for `seconds`, one setpoint per millisecond.
fn drive(sim: &mut Sim, run: &mut Run, seconds: f64, i_q_a: f32) {
    let node = NodeId::actuator(1).unwrap();
    let t0 = sim.time_s();
    let mut last = sim.state().motor_pos_rad;
    while sim.time_s() < t0 + seconds {
        let m = Message::CurrentSetpoint { i_q_a };
        sim.send(encode(node, &m, false).unwrap()).unwrap();
        sim.step_until(sim.time_s() + 1e-3);
        let s = sim.state();
        run.revolutions += (s.motor_pos_rad - last).abs() / std::f64::consts::TAU;
        last = s.motor_pos_rad;
        run.fastest_forward_rad_s = run.fastest_forward_rad_s.max(s.motor_vel_rad_s);
        run.fastest_back_rad_s = run.fastest_back_rad_s.max(-s.motor_vel_rad_s);
        while let Some(f) = sim.recv() {
            if let Ok((_, Message::Fault { code, detail, .. })) = decode(&f) {
                run.faults.push((code, detail));
            }
        }
    }
}

fn enable(sim: &mut Sim) {
    let node = NodeId::actuator(1).unwrap();
    let m = Message::Nmt(NmtCommand::Enable);
    sim.send(encode(node, &m, false).unwrap()).unwrap();
}

/// Full current one way, then the other: the motor reverses through its whole speed range.
fn spin_both_ways(sim: &mut Sim, run: &mut Run) {
    drive(sim, run, 0.3, 10.0);
    drive(sim, run, 0.6, -10.0);
    drive(sim, run, 0.4, 10.0);
}

#[test]
fn a_healthy_encoder_never_trips_over_many_revolutions_both_ways() {
    let mut sim = sim();
    let mut run = Run::default();
    enable(&mut sim);
    drive(&mut sim, &mut run, 0.02, 0.0);
    spin_both_ways(&mut sim, &mut run);
    println!("{run:?}");
    assert!(run.revolutions > 100.0, "{run:?}");
    assert!(run.fastest_forward_rad_s > 500.0, "{run:?}");
    assert!(run.fastest_back_rad_s > 500.0, "{run:?}");
    assert!(run.faults.is_empty(), "{run:?}");
    assert_eq!(sim.node().fault(), FaultCode::None);
    // Every index came within the tolerance of the first one: the simulated index is exact.
    assert_eq!(sim.node().index_slip_counts(), 0);
}

#[test]
fn counts_lost_at_speed_trip_motor_encoder_counts_at_the_next_index() {
    let mut sim = sim();
    let mut run = Run::default();
    enable(&mut sim);
    drive(&mut sim, &mut run, 0.02, 0.0);
    drive(&mut sim, &mut run, 0.2, 10.0);
    assert!(run.faults.is_empty(), "{run:?}");
    // The counter misses 12 counts (2.1° of the rotor): the next index, within a revolution
    // (under 20 ms at this speed), is 12 counts early.
    sim.sensors_mut().motor_count_slip = -12;
    let t_lost = sim.time_s();
    let mut tripped_after_s = None;
    while sim.time_s() < t_lost + 0.05 && tripped_after_s.is_none() {
        drive(&mut sim, &mut run, 1e-3, 10.0);
        if sim.node().fault() != FaultCode::None {
            tripped_after_s = Some(sim.time_s() - t_lost);
        }
    }
    println!("tripped after {tripped_after_s:?} s: {run:?}");
    assert_eq!(sim.node().fault(), FaultCode::MotorEncoderCounts);
    assert!(
        tripped_after_s.is_some_and(|t| t < 0.02),
        "{tripped_after_s:?}"
    );
    assert_eq!(
        run.faults.first(),
        Some(&(FaultCode::MotorEncoderCounts, (-12i16) as u16))
    );
    assert_eq!(sim.node().index_slip_counts(), -12);
    // Bridge off: the motor coasts, no current.
    drive(&mut sim, &mut run, 0.01, 10.0);
    let s = sim.state();
    assert!(s.i_q_a.abs() < 0.5, "{}", s.i_q_a);
}

#[test]
fn a_slip_within_the_tolerance_does_not_trip() {
    let mut sim = sim();
    let mut run = Run::default();
    enable(&mut sim);
    drive(&mut sim, &mut run, 0.02, 0.0);
    drive(&mut sim, &mut run, 0.1, 10.0);
    let tol = vlca_firmware::sensing::checks::INDEX_TOLERANCE_COUNTS;
    sim.sensors_mut().motor_count_slip = tol;
    spin_both_ways(&mut sim, &mut run);
    assert!(run.faults.is_empty(), "{run:?}");
    assert_eq!(sim.node().index_slip_counts(), tol);
}
