//! The closed-loop force-control scenario run twice by the PIL test: once against the core in
//! QEMU, once against the same core compiled for the host.
//!
//! The scenario is `vlca-sim`'s own simulation ([`WorldSim`], the schedule of
//! `sim/src/scheduler.rs`) of one blocked actuator with the given core on the simulated CAN bus:
//! every current-loop period (default 50 µs, 20 kHz) the sensors latch the plant and
//! `current_step` runs (its duties reach the bridge one period later, as on the boards); on
//! every `force_every`-th period `force_step` follows, with the sample of the same instant; the
//! host's command frames of that millisecond (enable, force setpoints) and the node's telemetry
//! cross the bus; the plant integrates. Only the commands and the records are written here.

use vlca_firmware::PhaseDuties;
use vlca_protocol::{encode, CanFrame, Message, NmtCommand, NodeId};
use vlca_sim::{
    ActuatorParams, ActuatorPlant, ActuatorSimConfig, ControlCore, Cooling, OneActuator, Plant,
    Rates, WorldSim,
};

use crate::plant::{BlockedActuator, SmallPlant};

/// What to run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scenario {
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Current-loop period, µs (50 = 20 kHz, the firmware default).
    pub current_period_us: u64,
    /// Force-loop decimation (20 → 1 kHz at 20 kHz).
    pub force_every: u32,
    /// Integration substeps per current period of the small plant ([`PlantKind::Small`]).
    pub substeps: u32,
    /// Which plant.
    pub plant: PlantKind,
    /// Force setpoint amplitude, N (a step and a ramp are built from it, see [`setpoint_n`]).
    pub force_amplitude_n: f32,
    /// The node's CAN id (`Config::default().node_id`).
    pub node_id: u8,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            duration_s: 3.0,
            current_period_us: 50,
            force_every: 20,
            substeps: 10,
            plant: PlantKind::Sim { seed: 0 },
            // 200 N: about 1.5 A of q-axis current (133.7 N/A, docs/paper.md §1), well inside the
            // limits, so that the comparison exercises the linear loop, not saturation.
            force_amplitude_n: 200.0,
            node_id: vlca_firmware::Config::default().node_id,
        }
    }
}

/// Which plant a scenario runs against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantKind {
    /// `vlca-sim`'s actuator plant and seeded sensors (the reference).
    Sim {
        /// Sensor-noise seed.
        seed: u64,
    },
    /// The small blocked-output model of [`crate::plant`].
    Small,
}

/// The force setpoint profile: zero for 0.2 s, a step to the amplitude, then from 1.5 s a ramp
/// down to minus half the amplitude over 1 s, then held.
pub fn setpoint_n(sc: &Scenario, t_s: f64) -> f32 {
    let a = sc.force_amplitude_n;
    if t_s < 0.2 {
        0.0
    } else if t_s < 1.5 {
        a
    } else if t_s < 2.5 {
        a - 1.5 * a * ((t_s - 1.5) as f32)
    } else {
        -0.5 * a
    }
}

/// One recorded force-loop instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record {
    /// Time, µs.
    pub t_us: u64,
    /// Commanded force, N.
    pub setpoint_n: f32,
    /// Plant elastomer force, N.
    pub force_n: f64,
    /// Plant q-axis current, A.
    pub i_q_a: f64,
    /// Duties of the current step at this instant.
    pub duties: PhaseDuties,
}

/// The result of one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// One record per force step.
    pub records: Vec<Record>,
    /// Every frame the host received from the node, in order.
    pub frames: Vec<CanFrame>,
}

impl Trace {
    /// Largest plant elastomer force magnitude over the run, N (0 for an empty trace): the
    /// scale the PIL reports put the emulated-versus-native differences against.
    pub fn peak_force_n(&self) -> f64 {
        self.records
            .iter()
            .map(|r| r.force_n.abs())
            .fold(0.0, f64::max)
    }
}

/// Force step at which the host sends `Nmt(Enable)` (the node is `Ready` after its first
/// force step with plausible sensors).
pub const ENABLE_AT_STEP: u64 = 2;
/// First force step with a setpoint: after the 64-sample (3.2 ms at 20 kHz) current-offset
/// calibration that `Enable` starts (`firmware/src/node/control.rs`).
pub const FIRST_SETPOINT_STEP: u64 = ENABLE_AT_STEP + 5;

/// The frames the host sends at force step `k` (millisecond `k` at 1 kHz): `Enable` once, then
/// a `ForceSetpoint` every millisecond, which also feeds the node's command watchdog.
pub fn command_frames(sc: &Scenario, k: u64, setpoint_n: f32) -> Vec<CanFrame> {
    let node = NodeId::actuator(sc.node_id).unwrap_or(NodeId::BROADCAST);
    let msg = if k == ENABLE_AT_STEP {
        Message::Nmt(NmtCommand::Enable)
    } else if k >= FIRST_SETPOINT_STEP {
        Message::ForceSetpoint {
            force_n: setpoint_n,
            ff_n: 0.0,
        }
    } else {
        return Vec::new();
    };
    encode(node, &msg, false).into_iter().collect()
}

/// The loop rates of a scenario.
pub fn rates(sc: &Scenario) -> Rates {
    let current_hz = (1_000_000 / sc.current_period_us.max(1)) as u32;
    Rates {
        current_hz,
        force_hz: current_hz / sc.force_every.max(1),
    }
}

/// Runs the scenario against `core` (lent: the caller keeps it, to quit an emulator).
pub fn run<C: ControlCore>(core: &mut C, sc: &Scenario) -> anyhow::Result<Trace> {
    // The nominal plant (`Spread::IDEAL`): this harness compares the core on the emulated chip
    // with the same core on the host, step for step, and its tracking check only shows that the
    // loop really ran. In the default world the calibration spread's static error alone puts the
    // true force 12.0 N (6 %) off a 200 N step, beyond that check's 5 %; the plant-in-the-loop
    // suites measure that world (docs/sim.md, "Spread").
    let cfg = ActuatorSimConfig {
        rates: rates(sc),
        spread: vlca_sim::spread::Spread::IDEAL,
        ..ActuatorSimConfig::default()
    };
    match sc.plant {
        PlantKind::Sim { seed } => {
            let plant = ActuatorPlant::new(ActuatorParams::default(), Cooling::on());
            let cfg = ActuatorSimConfig { seed, ..cfg };
            run_with(&mut WorldSim::with_core(&cfg, plant, core)?, sc)
        }
        PlantKind::Small => {
            let plant = SmallPlant {
                actuator: BlockedActuator::default(),
                substeps: sc.substeps,
                duties: PhaseDuties::default(),
            };
            run_with(&mut WorldSim::with_core(&cfg, plant, core)?, sc)
        }
    }
}

/// Runs the scenario on a built simulation: queues the host's commands on force steps and
/// records the plant and the duties.
pub fn run_with<P: Plant, C: ControlCore>(
    sim: &mut WorldSim<OneActuator<P>, C>,
    sc: &Scenario,
) -> anyhow::Result<Trace> {
    let mut trace = Trace::default();
    let clock = sim.clock();
    let n = (sc.duration_s / clock.dt_s()).round() as u64;
    for _ in 0..n {
        let clock = sim.clock();
        let force_tick = clock.is_force_tick();
        let now = clock.now();
        let sp = setpoint_n(sc, clock.time_s());
        // The true state at the start of the tick, as the sensors latch it.
        let (force_n, i_q_a) = (sim.world().plant.force_n(), sim.world().plant.i_q_a());
        if force_tick {
            for f in command_frames(sc, clock.tick / clock.force_div, sp) {
                sim.send(f)?;
            }
        }
        sim.tick();
        if let Some(e) = &sim.slot().core_error {
            anyhow::bail!("the core failed at {} µs: {e}", now.micros);
        }
        while let Some(f) = sim.recv() {
            trace.frames.push(f);
        }
        if force_tick {
            trace.records.push(Record {
                t_us: now.micros,
                setpoint_n: sp,
                force_n,
                i_q_a,
                duties: sim.slot().commanded_duties(),
            });
        }
    }
    Ok(trace)
}

/// How far two traces are apart.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Difference {
    /// Largest |ΔF| of the plant force, N.
    pub max_force_n: f64,
    /// Largest |Δd| over the three duties.
    pub max_duty: f32,
    /// Records whose duties differ in any bit.
    pub differing_records: usize,
    /// Whether both sent the same frames, byte for byte.
    pub frames_equal: bool,
    /// Whether the record counts match.
    pub same_length: bool,
}

/// Compares two traces record by record.
pub fn compare(a: &Trace, b: &Trace) -> Difference {
    let mut d = Difference {
        frames_equal: a.frames == b.frames,
        same_length: a.records.len() == b.records.len(),
        ..Default::default()
    };
    for (x, y) in a.records.iter().zip(&b.records) {
        d.max_force_n = d.max_force_n.max((x.force_n - y.force_n).abs());
        let dd = (x.duties.a - y.duties.a)
            .abs()
            .max((x.duties.b - y.duties.b).abs())
            .max((x.duties.c - y.duties.c).abs());
        // NaN duties count as a full-scale difference.
        d.max_duty = d.max_duty.max(if dd.is_nan() { 1.0 } else { dd });
        if x.duties != y.duties {
            d.differing_records += 1;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_force_is_the_largest_magnitude() {
        let record = |force_n| Record {
            t_us: 0,
            setpoint_n: 0.0,
            force_n,
            i_q_a: 0.0,
            duties: PhaseDuties::default(),
        };
        let trace = Trace {
            records: vec![record(1.5), record(-3.25), record(2.0)],
            frames: Vec::new(),
        };
        assert_eq!(trace.peak_force_n(), 3.25);
        assert_eq!(Trace::default().peak_force_n(), 0.0);
    }
}
