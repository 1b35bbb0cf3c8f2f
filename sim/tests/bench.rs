//! The bench configuration with the real core on a simulated bare-motor bench (docs/firmware.md
//! "Bench configuration", docs/flashing.md "Bring-up checklist"): a raw board whose joint
//! encoder, deflection sensors and load cell are unwired (`SensorParams::unwired_bench`: the
//! joint encoder reads 0, the absolute deflection input floats to its saturation code). With
//! `sensor_wiring` = 1 it commissions, passes the DC current sign test (a positive q current
//! turns the motor forward, here past the 300 rad/s at which the encoder consistency check of a
//! wired actuator would trip) and holds a motor-position move; a force setpoint is refused.
//!
//! `cargo test -p vlca-sim --test bench -- --nocapture` prints the figures.

use vlca_firmware::config::SensorWiring;
use vlca_firmware::safety::state::State;
use vlca_protocol::{encode, CommissionStep, FaultCode, Message, NmtCommand, NodeId};
use vlca_sim::scheduler::firmware_config;
use vlca_sim::{ActuatorSim, ActuatorSimConfig, BringUp, Output};

/// A raw board on the bench: the rotor turns a light free carriage (the plant always has a
/// drivetrain; 1 kg adds little to the 419 kg the rotor reflects), and only the motor's
/// sensors are connected.
fn bench_board(wiring: SensorWiring) -> ActuatorSimConfig {
    let mut cfg = ActuatorSimConfig {
        output: Output::FreeMass {
            mass_kg: 1.0,
            damping_ns_per_m: 50.0,
            arm_m: 0.0458,
        },
        seed: 7,
        bring_up: BringUp::Raw,
        ..ActuatorSimConfig::default()
    };
    cfg.sensors.unwired_bench = true;
    let fw = firmware_config(1, cfg.rates);
    let mut fw = BringUp::Raw.shipped_firmware(fw, cfg.sensors.hall.present);
    fw.wiring = wiring;
    cfg.firmware = Some(fw);
    cfg
}

fn send(sim: &mut ActuatorSim, msg: &Message) {
    let node = NodeId::actuator(1).unwrap();
    sim.send(encode(node, msg, false).unwrap()).unwrap();
}

/// What the host heard: the commissioning statuses, the fault frames and the heartbeats' bench
/// flags.
#[derive(Default)]
struct Heard {
    commission: Vec<CommissionStep>,
    faults: Vec<FaultCode>,
    bench: Vec<bool>,
}

fn listen(sim: &mut ActuatorSim, heard: &mut Heard) {
    while let Some(f) = sim.recv() {
        match vlca_protocol::decode(&f) {
            Ok((_, Message::CommissionStatus { step, .. })) => heard.commission.push(step),
            Ok((_, Message::Fault { code, .. })) => heard.faults.push(code),
            Ok((_, Message::Heartbeat { bench, .. })) => heard.bench.push(bench),
            _ => {}
        }
    }
}

/// Streams `msg` every force period for `s` seconds; returns the fastest motor speed seen.
fn stream(sim: &mut ActuatorSim, heard: &mut Heard, msg: &Message, s: f64) -> f32 {
    let end = sim.time_s() + s;
    let mut fastest = 0.0f32;
    while sim.time_s() < end {
        send(sim, msg);
        sim.step_until(sim.time_s() + 1e-3);
        listen(sim, heard);
        fastest = fastest.max(sim.node().telemetry().motor_vel_rad_s);
    }
    fastest
}

#[test]
fn a_full_actuator_with_the_same_unwired_sensors_faults_at_once() {
    // What the bench configuration is for: the same board configured as an actuator reads its
    // floating deflection input as a broken sensor.
    let mut sim = ActuatorSim::new(bench_board(SensorWiring::Full)).unwrap();
    let mut heard = Heard::default();
    sim.step_until(0.02);
    listen(&mut sim, &mut heard);
    assert_eq!(sim.node().fault(), FaultCode::DeflectionSensorRange);
    assert_eq!(heard.bench.last(), Some(&false));
}

#[test]
fn a_bare_motor_commissions_and_moves_in_current_and_motor_position_mode_in_bench_mode() {
    let mut sim = ActuatorSim::new(bench_board(SensorWiring::MotorOnly)).unwrap();
    let mut heard = Heard::default();
    sim.step_until(0.05);
    listen(&mut sim, &mut heard);
    assert_eq!(sim.node().state(), State::Ready, "{:?}", sim.node().fault());
    assert_eq!(heard.bench.last(), Some(&true), "the heartbeat says bench");

    // Commissioning: R, L, the encoder's direction and this power cycle's offset.
    send(&mut sim, &Message::Nmt(NmtCommand::Commission));
    sim.step_until(0.06);
    assert_eq!(sim.node().state(), State::Commissioning);
    sim.step_until(6.1);
    listen(&mut sim, &mut heard);
    assert_eq!(
        heard.commission.last(),
        Some(&CommissionStep::Done),
        "{:?} {:?}",
        sim.node().fault(),
        heard.faults
    );
    assert_eq!(sim.node().state(), State::Ready);
    assert!(sim.node().config().motor.commissioned && sim.node().rotor_angle_known());

    // The DC current sign test: +2 A for 0.4 s turns the motor forward, past 300 rad/s.
    send(&mut sim, &Message::Nmt(NmtCommand::Enable));
    sim.step_until(sim.time_s() + 0.01);
    let fastest = stream(
        &mut sim,
        &mut heard,
        &Message::CurrentSetpoint { i_q_a: 2.0 },
        0.4,
    );
    println!("bench: +2 A for 0.4 s reaches {fastest:.0} rad/s");
    assert!(fastest > 300.0, "{fastest} rad/s");
    assert_eq!(sim.node().state(), State::Enabled, "{:?}", heard.faults);

    // Motor position: brake and hold 20 rad beyond where the rotor is now.
    let target = sim.node().telemetry().motor_pos_rad + 20.0;
    let hold = Message::MotorPositionSetpoint {
        pos_rad: target,
        vel_rad_s: 0.0,
        current_ff_a: 0.0,
    };
    stream(&mut sim, &mut heard, &hold, 1.5);
    let t = sim.node().telemetry();
    println!(
        "bench: motor position {:.3} rad for {target:.3} rad, {:.2} rad/s",
        t.motor_pos_rad, t.motor_vel_rad_s
    );
    assert!(
        (t.motor_pos_rad - target).abs() < 0.2,
        "{}",
        t.motor_pos_rad
    );
    assert!(t.motor_vel_rad_s.abs() < 5.0, "{}", t.motor_vel_rad_s);
    assert_eq!(sim.node().state(), State::Enabled);
    assert!(heard.faults.is_empty(), "{:?}", heard.faults);
    assert!(heard.bench.iter().all(|&b| b));

    // A force setpoint is refused with the documented reason.
    send(
        &mut sim,
        &Message::ForceSetpoint {
            force_n: 50.0,
            ff_n: 0.0,
        },
    );
    sim.step_until(sim.time_s() + 0.3);
    listen(&mut sim, &mut heard);
    assert_eq!(heard.faults, [FaultCode::ModeUnavailable]);
    assert!(!sim.node().telemetry().bridge_enabled);
}

#[test]
fn the_legs_nodes_refuse_the_bench_configuration() {
    use vlca_protocol::{ParamId, ParamStatus};
    use vlca_sim::{LegSim, LegSimConfig};
    let mut leg = LegSim::new(LegSimConfig::default()).unwrap();
    leg.step_until(0.02);
    let mut saved = Vec::new();
    for i in 0..2 {
        let slot = leg.slot_mut(i).unwrap();
        assert!(slot.node.config().leg_joint, "node {i}");
        assert_eq!(
            slot.node.write_param(ParamId::SensorWiring, 1.0),
            ParamStatus::NotSupported,
            "node {i}"
        );
        let mut c = *slot.node.config();
        c.wiring = SensorWiring::MotorOnly;
        saved.push(c);
    }
    // Parameters saved with the bench wiring would boot both joints into the fault.
    let mut leg = LegSim::new(LegSimConfig {
        firmware: Some([saved[0], saved[1]]),
        ..LegSimConfig::default()
    })
    .unwrap();
    leg.step_until(0.02);
    for i in 0..2 {
        assert_eq!(
            leg.node(i).unwrap().fault(),
            FaultCode::ConfigInvalid,
            "node {i}"
        );
    }
}
