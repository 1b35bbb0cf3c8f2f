//! The closed-loop force-control scenario run twice by the PIL test: once against the core in
//! QEMU, once against the same core compiled for the host.
//!
//! The host owns time and the schedule, in the order of the boards' interrupt and of
//! `vlca-sim`'s scheduler: every current-loop period (default 50 µs, 20 kHz) the plant is sampled
//! and `current_step` runs; on every `force_every`-th period `force_step` follows, with the
//! sample of the same instant, and then the command frames of that millisecond (enable, force
//! setpoints) go to `handle_frame`; the duties are held for one period while the plant
//! integrates.

use crate::core::ControlCore;
use crate::plant::{BlockedActuator, Plant, SimPlant, SmallPlant};
use crate::qemu::QemuError;
use vlca_firmware::{Instant, PhaseDuties};
use vlca_protocol::{encode, CanFrame, Message, NmtCommand, NodeId};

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
    /// Every frame the node sent, in order.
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
/// calibration that `Enable` starts (`firmware/src/node.rs`).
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

/// Runs the scenario against `core`.
pub fn run(core: &mut dyn ControlCore, sc: &Scenario) -> Result<Trace, QemuError> {
    match sc.plant {
        PlantKind::Sim { seed } => run_with(core, sc, &mut SimPlant::new(seed)),
        PlantKind::Small => run_with(
            core,
            sc,
            &mut SmallPlant {
                actuator: BlockedActuator::default(),
                substeps: sc.substeps,
            },
        ),
    }
}

/// Runs the scenario against `core` and a given plant.
pub fn run_with(
    core: &mut dyn ControlCore,
    sc: &Scenario,
    plant: &mut dyn Plant,
) -> Result<Trace, QemuError> {
    let mut trace = Trace::default();
    let dt_s = sc.current_period_us as f64 * 1e-6;
    let n = (sc.duration_s / dt_s).round() as u64;
    let every = sc.force_every.max(1) as u64;
    for tick in 0..n {
        let now = Instant::from_micros(tick * sc.current_period_us);
        let t_s = now.micros as f64 * 1e-6;
        let current_sample = plant.sample_current();
        let duties = core.current(now, &current_sample, &mut trace.frames)?;
        if tick % every == 0 {
            let force_sample = plant.sample_force();
            core.force(now, &force_sample, &mut trace.frames)?;
            let sp = setpoint_n(sc, t_s);
            for f in command_frames(sc, tick / every, sp) {
                core.frame(&f, &mut trace.frames)?;
            }
            trace.records.push(Record {
                t_us: now.micros,
                setpoint_n: sp,
                force_n: plant.force_n(),
                i_q_a: plant.i_q_a(),
                duties,
            });
        }
        plant.advance(&duties, dt_s);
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
