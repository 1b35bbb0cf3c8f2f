//! Commissioning with the real core on raw simulated boards (docs/firmware.md
//! "Commissioning", docs/sim.md "Bring-up"): each board powers up at its own electrical angle,
//! with its own encoder direction and its own R and L, and the firmware is never told any of
//! them. The bridge has a dead time, so the resistance step must cancel it.
//!
//! `cargo test -p vlca-sim --test commissioning -- --nocapture` prints the errors per seed.

use vlca_firmware::safety::state::State;
use vlca_protocol::{encode, CommissionStep, FaultCode, Message, NmtCommand, NodeId};
use vlca_sim::inverter::InverterParams;
use vlca_sim::{ActuatorSim, ActuatorSimConfig, BringUp, Output};

/// Boards of the many-seeds test.
const SEEDS: u64 = 32;
/// Longest run: the firmware's plan is 4.8 s at the default 1 electrical turn per second.
const RUN_S: f64 = 6.0;

fn raw(seed: u64) -> ActuatorSimConfig {
    ActuatorSimConfig {
        // Commissioning turns the motor: the output is free (a 5 kg carriage on the default
        // 45.8 mm moment arm, so the joint encoder sees it move).
        output: Output::FreeMass {
            mass_kg: 5.0,
            damping_ns_per_m: 200.0,
            arm_m: 0.0458,
        },
        seed,
        bring_up: BringUp::Raw,
        // 200 ns of dead time: about 0.2 V of error at 48 V and 20 kHz, constant in sign.
        inverter: InverterParams {
            dead_time_s: 200e-9,
            ..InverterParams::default()
        },
        ..ActuatorSimConfig::default()
    }
}

fn nmt(sim: &mut ActuatorSim, cmd: NmtCommand) {
    let node = NodeId::actuator(1).unwrap();
    sim.send(encode(node, &Message::Nmt(cmd), false).unwrap())
        .unwrap();
}

fn statuses(sim: &mut ActuatorSim) -> Vec<(CommissionStep, u8, FaultCode)> {
    let mut out = Vec::new();
    while let Some(f) = sim.recv() {
        if let Ok((
            _,
            Message::CommissionStatus {
                step,
                progress_pct,
                fault,
            },
        )) = vlca_protocol::decode(&f)
        {
            out.push((step, progress_pct, fault));
        }
    }
    out
}

fn wrap_deg(rad: f64) -> f64 {
    let t = rad / std::f64::consts::TAU;
    (t - (t + 0.5).floor()) * 360.0
}

/// The Hall pattern's zero of a board, rad: the mean of its sensors' placements.
fn hall_zero(cfg: &ActuatorSimConfig) -> f64 {
    cfg.drawn().1.hall.placement_rad.iter().sum::<f64>() / 3.0
}

/// Commissions a raw board: (offset error deg, R error, L error, reversed right, Hall error deg).
fn commission(seed: u64) -> (f64, f64, f64, bool, f64) {
    let cfg = raw(seed);
    let board = cfg.board();
    let zero = hall_zero(&cfg);
    let motor = cfg.drawn_motor();
    let mut sim = ActuatorSim::new(cfg).unwrap();
    sim.step_until(0.02);
    // A raw board refuses to enable.
    nmt(&mut sim, NmtCommand::Enable);
    sim.step_until(0.03);
    assert_eq!(
        sim.node().fault(),
        FaultCode::NotCommissioned,
        "seed {seed}"
    );
    nmt(&mut sim, NmtCommand::ClearFaults);
    sim.step_until(0.05);
    nmt(&mut sim, NmtCommand::Commission);
    sim.step_until(0.06);
    assert_eq!(sim.node().state(), State::Commissioning, "seed {seed}");
    sim.step_until(0.06 + RUN_S);
    let st = statuses(&mut sim);
    assert_eq!(
        sim.node().state(),
        State::Ready,
        "seed {seed}: {:?}, statuses {:?}",
        sim.node().fault(),
        st.last()
    );
    assert_eq!(st.last().map(|s| s.0), Some(CommissionStep::Done));
    assert!(st.len() > 40, "status at 10 Hz: {}", st.len());
    let r = *sim.node().commission_result().unwrap();
    let c = sim.node().config();
    assert!(c.motor.commissioned && sim.node().rotor_angle_known());
    // The firmware's offset is the electrical angle at zero counts, the plant's power-up phase.
    let off = wrap_deg(f64::from(r.electrical_offset_rad) - board.electrical_phase_rad);
    let r_err = f64::from(r.resistance_ph_ph_ohm) / (2.0 * motor.r_phase_ohm) - 1.0;
    let l_err = f64::from(r.inductance_ph_ph_h) / (2.0 * motor.l_phase_h) - 1.0;
    let h = r.hall.expect("the raw board reads Halls");
    assert!(
        !h.reversed,
        "seed {seed}: the simulated Halls run with the field"
    );
    let hall = wrap_deg(f64::from(h.offset_turns) * std::f64::consts::TAU - zero);
    (
        off,
        r_err,
        l_err,
        r.encoder_reversed == board.encoder_reversed,
        hall,
    )
}

#[test]
fn commissioning_recovers_offset_direction_r_and_l_over_many_seeds() {
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut worst_hall = 0.0_f64;
    let mut reversed = 0;
    println!("seed  offset_err_deg  R_err_%  L_err_%  hall_err_deg");
    for seed in 0..SEEDS {
        let (off, r, l, dir_ok, hall) = commission(seed);
        println!(
            "{seed:4}  {off:14.3}  {:7.2}  {:7.2}  {hall:12.3}",
            r * 100.0,
            l * 100.0
        );
        worst_hall = worst_hall.max(hall.abs());
        assert!(dir_ok, "seed {seed}: direction");
        reversed += usize::from(raw(seed).board().encoder_reversed);
        worst = (
            worst.0.max(off.abs()),
            worst.1.max(r.abs()),
            worst.2.max(l.abs()),
        );
    }
    println!(
        "worst over {SEEDS} seeds: offset {:.3} deg, R {:.2} %, L {:.2} %; {reversed} reversed encoders",
        worst.0,
        worst.1 * 100.0,
        worst.2 * 100.0
    );
    println!("worst Hall pattern error: {worst_hall:.3} deg");
    assert!(worst_hall < 1.0, "Hall pattern {worst_hall} deg");
    // The requirement: 2 electrical degrees, 5 % on R and L.
    assert!(worst.0 < 2.0, "offset {worst:?}");
    assert!(worst.1 < 0.05 && worst.2 < 0.05, "R, L {worst:?}");
    // The seeds cover both directions, so both paths ran.
    assert!(reversed > 0 && reversed < SEEDS as usize, "{reversed}");
}

#[test]
fn a_phase_left_unconnected_fails_with_its_fault() {
    for phase in 0..3 {
        let mut sim = ActuatorSim::new(raw(3)).unwrap();
        sim.plant_mut().open_phase = Some(phase);
        sim.step_until(0.02);
        nmt(&mut sim, NmtCommand::Commission);
        sim.step_until(RUN_S);
        assert_eq!(
            sim.node().fault(),
            FaultCode::CommissionPhaseOpen,
            "phase {phase}"
        );
        assert!(!sim.node().telemetry().bridge_enabled);
        let st = statuses(&mut sim);
        assert_eq!(
            st.last(),
            Some(&(
                CommissionStep::Failed,
                st.last().unwrap().1,
                FaultCode::CommissionPhaseOpen
            ))
        );
    }
}

#[test]
fn a_wrong_counts_per_revolution_setting_fails_with_its_fault() {
    let mut cfg = raw(4);
    let mut fw = vlca_sim::scheduler::firmware_config(1, cfg.rates);
    fw.motor.encoder_counts_per_rev = 1024; // the encoder counts 2048
    cfg.firmware = Some(fw);
    let mut sim = ActuatorSim::new(cfg).unwrap();
    sim.step_until(0.02);
    nmt(&mut sim, NmtCommand::Commission);
    sim.step_until(RUN_S);
    assert_eq!(sim.node().fault(), FaultCode::CommissionEncoder);
}

#[test]
fn a_blocked_output_stops_at_the_force_limit() {
    let mut sim = ActuatorSim::new(ActuatorSimConfig {
        output: Output::Blocked,
        ..raw(5)
    })
    .unwrap();
    sim.step_until(0.02);
    nmt(&mut sim, NmtCommand::Commission);
    sim.step_until(RUN_S);
    assert_eq!(sim.node().fault(), FaultCode::CommissionMotion);
    // It stopped early, before the elastomer took more than the limit plus one force period.
    let f = sim.state().elastomer_force_n.abs();
    assert!(f < 1000.0, "{f} N");
}

#[test]
fn a_disable_aborts_and_changes_nothing() {
    let mut sim = ActuatorSim::new(raw(6)).unwrap();
    let before = *sim.node().config();
    sim.step_until(0.02);
    nmt(&mut sim, NmtCommand::Commission);
    sim.step_until(1.0);
    nmt(&mut sim, NmtCommand::Disable);
    sim.step_until(1.01);
    assert_eq!(sim.node().state(), State::Ready);
    assert_eq!(sim.node().config(), &before);
    assert_eq!(
        statuses(&mut sim).last().map(|s| (s.0, s.2)),
        Some((CommissionStep::Aborted, FaultCode::None))
    );
    nmt(&mut sim, NmtCommand::Enable);
    sim.step_until(1.02);
    assert_eq!(sim.node().fault(), FaultCode::NotCommissioned);
}

/// The same board after another power-up: its commissioning data saved, its rotor somewhere
/// else. The Halls give the angle at once (no alignment move), to within a sector's half
/// width; the first edge refines it.
#[test]
fn after_a_power_cycle_the_halls_start_without_an_alignment_move() {
    let mut errors = Vec::new();
    for seed in [1_u64, 8, 21] {
        let cfg = raw(seed);
        let mut sim = ActuatorSim::new(cfg.clone()).unwrap();
        sim.step_until(0.02);
        nmt(&mut sim, NmtCommand::Commission);
        sim.step_until(RUN_S);
        assert_eq!(sim.node().state(), State::Ready, "seed {seed}");
        let saved = *sim.node().config();
        // Power-up 1: the saved parameters, the rotor at a new angle.
        let cycle = ActuatorSimConfig {
            power_cycle: 1,
            firmware: Some(saved),
            ..cfg
        };
        let truth = cycle.board().electrical_phase_rad;
        let mut sim = ActuatorSim::new(cycle).unwrap();
        sim.step_until(0.01);
        assert!(sim.node().rotor_angle_known() && !sim.node().rotor_angle_exact());
        let coarse = wrap_deg(f64::from(sim.node().config().motor.electrical_offset_rad) - truth);
        // An enable with no move: the rotor stays where it is until a setpoint asks.
        let before = sim.state().motor_pos_rad;
        nmt(&mut sim, NmtCommand::Enable);
        let node = NodeId::actuator(1).unwrap();
        let sp = Message::CurrentSetpoint { i_q_a: 0.0 };
        for k in 0..30 {
            sim.send(encode(node, &sp, false).unwrap()).unwrap();
            sim.step_until(0.01 + 0.001 * f64::from(k + 1));
        }
        assert_eq!(sim.node().state(), State::Enabled, "seed {seed}");
        let still = (sim.state().motor_pos_rad - before).abs();
        // 1.5 A forward: the rotor turns forward, and crosses an edge.
        let sp = Message::CurrentSetpoint { i_q_a: 1.5 };
        let mut moved_forward = false;
        for k in 0..300 {
            sim.send(encode(node, &sp, false).unwrap()).unwrap();
            sim.step_until(0.04 + 0.001 * f64::from(k + 1));
            moved_forward |= sim.state().motor_vel_rad_s > 1.0;
            if sim.node().rotor_angle_exact() {
                break;
            }
        }
        assert!(sim.node().rotor_angle_exact(), "seed {seed}: no edge");
        assert!(moved_forward, "seed {seed}: the torque had the wrong sign");
        let exact = wrap_deg(f64::from(sim.node().config().motor.electrical_offset_rad) - truth);
        println!(
            "seed {seed}: coarse {coarse:.2} deg, after the first edge {exact:.2} deg, still {still:.4} rad at enable"
        );
        // A sector is 60° wide: its centre is within 30° plus the sensors' placement (±3°).
        assert!(coarse.abs() < 33.0, "seed {seed}: coarse {coarse}");
        assert!(
            still < 0.01,
            "seed {seed}: the enable moved the rotor {still} rad"
        );
        errors.push(exact.abs());
    }
    // An edge is where its own sensor switches: the pattern's mean zero is off by that
    // sensor's placement from the mean (up to 4° with ±3° placements) plus the hysteresis.
    let worst = errors.iter().copied().fold(0.0, f64::max);
    println!("worst offset after the first Hall edge: {worst:.2} deg");
    assert!(worst < 5.0, "{errors:?}");
}

#[test]
fn a_stuck_hall_sensor_fails_commissioning_with_its_fault() {
    let mut sim = ActuatorSim::new(raw(9)).unwrap();
    sim.sensors_mut().hall_stuck[1] = Some(false);
    sim.step_until(0.02);
    nmt(&mut sim, NmtCommand::Commission);
    sim.step_until(RUN_S);
    assert_eq!(sim.node().fault(), FaultCode::HallInvalid);
}
