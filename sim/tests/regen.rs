//! Regeneration into a supply that cannot sink (docs/firmware.md, "Safety"): the braking
//! threshold and the over-voltage's active short, with the real core on the plant, against the
//! old reaction of opening the bridge.
//!
//! The bus is the B-G431B-ESC1's on a bench supply: 24 V behind a diode (no sinking), the
//! simulated 1 mF and no brake chopper; the node's limits are that board's (10 V under-voltage,
//! 26 V braking threshold, 27 V over-voltage, 32.6 V measurable).

use std::convert::Infallible;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node, PhaseDuties};
use vlca_protocol::{encode, CanFrame, FaultCode, Message, NmtCommand, NodeId};
use vlca_sim::inverter::BusParams;
use vlca_sim::{
    ActuatorParams, ActuatorPlant, ActuatorSimConfig, ControlCore, Cooling, Output, WorldSim,
};

type Sim = WorldSim<vlca_sim::actuator_sim::OneActuator, Node>;

const OVER_V: f32 = 27.0;
const BRAKE_V: f32 = 26.0;

fn firmware() -> Config {
    let mut c = Config::default();
    c.safety.bus_under_v = 10.0;
    c.safety.bus_brake_v = BRAKE_V;
    c.safety.bus_over_v = OVER_V;
    c.safety.bus_measurable_max_v = 32.6;
    c.load_cell.check_enabled = false;
    // The free output reports no joint motion; the motor turns against a still joint.
    c.joint.encoder_consistency_rad_s = 0.0;
    c
}

fn sim_config() -> ActuatorSimConfig {
    ActuatorSimConfig {
        output: free_output(),
        seed: 5,
        power: BusParams {
            supply_v: 24.0,
            brake_on_v: None,
            ..BusParams::default()
        },
        ..ActuatorSimConfig::default()
    }
}

/// A 10 kg free output; no joint angle (arm 0).
fn free_output() -> Output {
    Output::FreeMass {
        mass_kg: 10.0,
        damping_ns_per_m: 0.0,
        arm_m: 0.0,
    }
}

/// The old over-voltage reaction: the core's active short replaced by an open bridge.
struct OpenInstead(Node);

impl ControlCore for OpenInstead {
    type Error = Infallible;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Infallible> {
        let d = self.0.current(now, sample, tx)?;
        Ok(if d.active_short {
            PhaseDuties::default()
        } else {
            d
        })
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Infallible> {
        self.0.force(now, sample, tx)
    }

    fn frame(
        &mut self,
        now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Infallible> {
        self.0.frame(now, frame, tx)
    }

    fn driver_fault(
        &mut self,
        now: Instant,
        code: FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Infallible> {
        self.0.driver_fault(now, code, tx)
    }
}

fn plant() -> ActuatorPlant {
    ActuatorPlant::new(
        ActuatorParams {
            output: free_output(),
            ..ActuatorParams::default()
        },
        Cooling::on(),
    )
}

/// What a run saw.
#[derive(Debug, Default)]
struct Peak {
    bus_v: f64,
    motor_rad_s: f64,
    phase_a: f64,
    shorted: bool,
}

/// Back-drives the output at up to 3 kN towards 0.2 m/s (663 rad/s at the motor, where the
/// open bridge's diodes rectify 34 V into the bus) for `seconds`, with the node disabled.
fn back_drive<C: ControlCore>(
    sim: &mut WorldSim<vlca_sim::actuator_sim::OneActuator, C>,
    seconds: f64,
    shorted: impl Fn(&C) -> bool,
) -> Peak {
    let mut peak = Peak::default();
    let t0 = sim.time_s();
    while sim.time_s() < t0 + seconds {
        let v = sim.state().output_vel_m_s;
        sim.set_external_force_n((2.0e5 * (0.2 - v)).clamp(-3000.0, 3000.0));
        sim.step_until(sim.time_s() + 1e-4);
        let s = sim.state();
        peak.bus_v = peak.bus_v.max(sim.bus_voltage_v());
        peak.motor_rad_s = peak.motor_rad_s.max(s.motor_vel_rad_s.abs());
        peak.phase_a = peak.phase_a.max(s.i_q_a.hypot(s.i_d_a));
        peak.shorted |= shorted(sim.node());
        while sim.recv().is_some() {}
    }
    peak
}

#[test]
fn a_back_driven_actuator_pumps_the_bus_through_the_open_bridge_and_not_through_the_short() {
    let cfg = sim_config();
    let mut open = WorldSim::with_core(&cfg, plant(), OpenInstead(Node::new(firmware()))).unwrap();
    let opened = back_drive(&mut open, 0.4, |_| false);
    let mut short = WorldSim::with_core(&cfg, plant(), Node::new(firmware())).unwrap();
    let shorted = back_drive(&mut short, 0.4, |n: &Node| n.telemetry().active_short);
    println!("bridge opened: {opened:?}\nactive short: {shorted:?}");
    assert_eq!(open.node().0.fault(), FaultCode::BusOverVoltage);
    assert_eq!(short.node().fault(), FaultCode::BusOverVoltage);
    // Opened: the diodes rectify the back-EMF, the bus follows it far above the 25 V rating.
    assert!(opened.bus_v > 32.0, "{opened:?}");
    assert!(opened.motor_rad_s > 600.0, "reached the back-driven speed");
    // Shorted: the bus stops within the trip's 10 samples of pumping, and the short's current
    // (ψω/|Z|, bounded by the motor's own impedance) brakes the back-driving.
    assert!(shorted.shorted);
    assert!(shorted.bus_v < f64::from(OVER_V) + 1.0, "{shorted:?}");
    assert!(shorted.phase_a < 45.0, "{shorted:?}");
}

#[test]
fn braking_a_spinning_motor_stops_regenerating_at_the_threshold_and_never_trips() {
    let cfg = sim_config();
    let mut sim = WorldSim::with_core(&cfg, plant(), Node::new(firmware())).unwrap();
    let node = NodeId::actuator(1).unwrap();
    let send = |sim: &mut Sim, m: &Message| {
        sim.send(encode(node, m, false).unwrap()).unwrap();
    };
    send(&mut sim, &Message::Nmt(NmtCommand::Enable));
    let mut peak_bus = 0.0f64;
    let mut limited = false;
    let mut run = |sim: &mut Sim, seconds: f64, i_q_a: f32| {
        let t0 = sim.time_s();
        while sim.time_s() < t0 + seconds {
            send(sim, &Message::CurrentSetpoint { i_q_a });
            sim.step_until(sim.time_s() + 1e-3);
            peak_bus = peak_bus.max(sim.bus_voltage_v());
            limited |= sim.node().telemetry().regen_limited;
            while sim.recv().is_some() {}
        }
    };
    // Spin up at 4 A, then brake at −10 A.
    run(&mut sim, 0.05, 0.0);
    run(&mut sim, 0.15, 4.0);
    let spun = sim.state().motor_vel_rad_s;
    // The kinetic energy on the screw axis (419 kg reflected plus the 10 kg output) against what
    // the capacitance takes between 24 V and the trip: braking to rest by regeneration would
    // trip many times over.
    let v = spun / 3316.0;
    let kinetic_j = 0.5 * (419.1 + 10.0) * v * v;
    let capacitor_j = 0.5 * 1e-3 * (27.0f64.powi(2) - 24.0f64.powi(2));
    run(&mut sim, 0.2, -10.0);
    let after = sim.state().motor_vel_rad_s;
    println!(
        "spun {spun:.0} rad/s ({kinetic_j:.1} J; the capacitance takes {capacitor_j:.3} J), \
         after braking {after:.0} rad/s, bus peak {peak_bus:.2} V"
    );
    assert!(spun > 250.0, "{spun}");
    assert!(kinetic_j > 10.0 * capacitor_j);
    assert!(limited, "the braking threshold acted");
    assert_eq!(sim.node().fault(), FaultCode::None);
    assert!(peak_bus < f64::from(OVER_V), "{peak_bus}");
    assert!(
        peak_bus > f64::from(BRAKE_V) - 1.0,
        "it did brake into the ramp"
    );
}
