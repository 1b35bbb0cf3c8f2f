//! Shared driver of the two-DOF leg experiments (10 to 14): `vlca_sim::leg_sim::LegSim` with
//! both firmware nodes in the loop and the host-side OSC sending `ForceSetpoint` frames at the
//! force-loop rate (the simulator's host loop; it reads joint positions and velocities only from
//! the nodes' telemetry frames).

use nalgebra::Vector2;
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_protocol::{decode, FaultCode, Message};
use vlca_sim::leg_sim::{LegSim, LegSimConfig, LegState};
use vlca_sim::{ActuatorState, SimError};

/// One sample per force period.
#[derive(Clone, Copy, Debug)]
pub struct LegSample {
    /// Time since the start of the motion, s.
    pub t_s: f64,
    /// True leg state.
    pub leg: LegState,
    /// True actuator states (ankle, knee).
    pub act: [ActuatorState; 2],
    /// The nodes' present q-current limits after thermal derating (ankle, knee), A.
    pub limit_a: [f64; 2],
}

/// The nodes' present current limits, A.
pub fn current_limits(sim: &LegSim) -> [f64; 2] {
    [0, 1].map(|i| {
        sim.node(i)
            .map_or(f64::NAN, |n| f64::from(n.telemetry().current_limit_a))
    })
}

/// Lowest current limit of each node over the samples, A.
pub fn lowest_limits(samples: &[LegSample]) -> [f64; 2] {
    [0, 1].map(|i| {
        samples
            .iter()
            .map(|s| s.limit_a[i])
            .fold(f64::INFINITY, f64::min)
    })
}

/// A leg holding its initial hip position under OSC, nodes enabled.
pub fn leg_holding(payload_kg: f64, seed: u64, gains: OscGains) -> Result<LegSim, SimError> {
    leg_holding_with(
        LegSimConfig {
            payload_kg,
            seed,
            ..LegSimConfig::default()
        },
        gains,
    )
}

/// [`leg_holding`] for any leg configuration.
pub fn leg_holding_with(config: LegSimConfig, gains: OscGains) -> Result<LegSim, SimError> {
    let mut sim = LegSim::new(config)?;
    sim.hold_and_enable(sim.state().hip_m, gains)?;
    sim.step_until(1.0);
    Ok(sim)
}

/// Runs `duration_s` of `trajectory` under OSC with `gains`; returns the samples and the faults
/// reported in fault frames.
pub fn run_osc(
    sim: &mut LegSim,
    trajectory: Trajectory,
    gains: OscGains,
    duration_s: f64,
    mut external: impl FnMut(f64) -> Vector2<f64>,
) -> (Vec<LegSample>, Vec<FaultCode>) {
    let h = sim.osc_for(trajectory, gains);
    sim.set_host_osc(Some(h));
    run_plain(sim, duration_s, &mut external)
}

/// Runs `duration_s` with whatever the host loop does, sampling every millisecond.
pub fn run_plain(
    sim: &mut LegSim,
    duration_s: f64,
    external: &mut impl FnMut(f64) -> Vector2<f64>,
) -> (Vec<LegSample>, Vec<FaultCode>) {
    let t0 = sim.time_s();
    let mut out = Vec::new();
    let mut faults = Vec::new();
    while sim.time_s() < t0 + duration_s - 1e-9 {
        sim.external_force = external(sim.time_s() - t0);
        sim.step_until(sim.time_s() + 1e-3);
        let (Some(a), Some(b)) = (sim.actuator(0), sim.actuator(1)) else {
            break;
        };
        out.push(LegSample {
            t_s: sim.time_s() - t0,
            leg: sim.state(),
            act: [a, b],
            limit_a: current_limits(sim),
        });
        faults.extend(drain_faults(sim));
    }
    sim.external_force = Vector2::zeros();
    (out, faults)
}

/// Fault codes in the frames the host received since the last call.
pub fn drain_faults(sim: &mut LegSim) -> Vec<FaultCode> {
    let mut out = Vec::new();
    while let Some(f) = sim.recv() {
        if let Ok((_, Message::Fault { code, .. })) = decode(&f) {
            out.push(code);
        }
    }
    out
}

/// Largest and RMS hip error |x_ref - x| over samples with `t ≥ from_s`, m.
pub fn hip_error(samples: &[LegSample], from_s: f64) -> (f64, f64) {
    let e: Vec<f64> = samples
        .iter()
        .filter(|s| s.t_s >= from_s)
        .filter_map(|s| s.leg.hip_ref_m.map(|r| (r - s.leg.hip_m).norm()))
        .collect();
    (
        e.iter().copied().fold(0.0, f64::max),
        crate::signal::rms(&e),
    )
}
