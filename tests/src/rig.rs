//! The test rig: one simulated actuator (`vlca_sim::ActuatorSim`, firmware node in the loop),
//! driven like a host would drive it — every command is a real protocol frame on the simulated
//! CAN bus, every firmware measurement comes back in telemetry frames.
//!
//! Timing (see `vlca_sim::scheduler`): the rig works in force-loop periods `t_k = k/f_force`.
//! At each period it reads the true plant state at `t_k` (what the sensors record for the force
//! step at `t_k`), queues the setpoint frame, then runs the simulation to `t_{k+1}`. A frame
//! queued at `t_k` reaches the node after its force step at `t_k`, so the node uses it at
//! `t_{k+1}`; the telemetry of the step at `t_k` has reached the host by `t_{k+1}`. Each
//! [`Sample`] pairs the telemetry of step `k` with the setpoint that step used and the true
//! state at `t_k`.
//!
//! This is the smallest layer the experiments need on top of `ActuatorSim`, and it belongs to
//! the test crate alone.

use vlca_protocol::{
    decode, encode, ControlMode, EncodeError, FaultCode, ForceController, Message, NmtCommand,
    NodeId, NodeState, NodeStatus, ParamId, ParamStatus, TelemetrySnapshot,
};
use vlca_sim::{ActuatorSim, ActuatorSimConfig, ActuatorState, SimError};

/// Errors of the rig.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The simulator refused a configuration or a frame.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A message could not be encoded.
    #[error("encode: {0:?}")]
    Encode(EncodeError),
    /// The node did not reach a state in time.
    #[error("timeout waiting for {0}")]
    Timeout(&'static str),
    /// The node refused a parameter write.
    #[error("parameter {id:?} = {value} refused: {status:?}")]
    ParamRefused {
        /// The parameter.
        id: ParamId,
        /// The value sent.
        value: f32,
        /// The node's answer.
        status: ParamStatus,
    },
    /// The node entered a fault.
    #[error("node faulted: {0:?}")]
    Fault(FaultCode),
    /// Bad node id.
    #[error("node id {0} is not an actuator id")]
    BadNodeId(u8),
}

/// One force-loop period of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time of the force step, s.
    pub t_s: f64,
    /// The setpoint the node used at this step (as sent), in the mode's unit.
    pub setpoint: f64,
    /// Telemetry as the host has it after this step (fast fields from this step, slow fields
    /// from their last rotation slot).
    pub telemetry: TelemetrySnapshot,
    /// True when the fast telemetry of this step arrived.
    pub fresh: bool,
    /// Rotation slot index of this step's telemetry frame (which slow field it refreshed).
    pub slot: Option<u8>,
    /// True plant state at `t_s`.
    pub truth: ActuatorState,
    /// Mean of the true q current over the window `[t_s - T/2, t_s + T/2)` at the current-loop
    /// rate (an integrating current probe synchronous with the force loop; its known response
    /// `sinc(ωT/2)` is removed by the experiments that use it).
    pub i_q_window_mean_a: f64,
}

/// One simulated actuator with a host on its bus.
pub struct Rig {
    /// The simulation (public for fault injection and truth).
    pub sim: ActuatorSim,
    node: NodeId,
    period_s: f64,
    k: u64,
    /// The host's telemetry picture.
    pub telemetry: TelemetrySnapshot,
    fresh: bool,
    slot: Option<u8>,
    /// Last status from a heartbeat or telemetry slot.
    pub status: NodeStatus,
    /// Fault frames received.
    pub faults: Vec<FaultCode>,
    acks: Vec<(u8, ParamStatus, f32)>,
    pending_setpoint: f64,
    used_setpoint: f64,
    half_sum_a: f64,
    half_ticks: u32,
}

impl Rig {
    /// Builds the simulation.
    pub fn new(cfg: ActuatorSimConfig) -> Result<Self, RigError> {
        let node = NodeId::actuator(cfg.node_id).ok_or(RigError::BadNodeId(cfg.node_id))?;
        let period_s = 1.0 / f64::from(cfg.rates.force_hz);
        Ok(Self {
            sim: ActuatorSim::new(cfg)?,
            node,
            period_s,
            k: 0,
            telemetry: TelemetrySnapshot::default(),
            fresh: false,
            slot: None,
            status: NodeStatus::default(),
            faults: Vec::new(),
            acks: Vec::new(),
            pending_setpoint: 0.0,
            used_setpoint: 0.0,
            half_sum_a: 0.0,
            half_ticks: 0,
        })
    }

    /// Force-loop period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Time of the next force step, s.
    pub fn time_s(&self) -> f64 {
        self.k as f64 * self.period_s
    }

    /// Queues one message to the node as a frame.
    pub fn send(&mut self, msg: &Message) -> Result<(), RigError> {
        let frame = encode(self.node, msg, false).map_err(RigError::Encode)?;
        self.sim.send(frame)?;
        Ok(())
    }

    fn drain(&mut self) {
        while let Some(frame) = self.sim.recv() {
            let Ok((from, msg)) = decode(&frame) else {
                continue;
            };
            if from != self.node {
                continue;
            }
            match msg {
                Message::Telemetry(t) => {
                    self.telemetry.merge(&t);
                    self.fresh = true;
                    self.slot = Some(t.slot.index());
                    if let vlca_protocol::TelemetrySlot::Status(s) = t.slot {
                        self.status = s;
                    }
                }
                Message::TelemetryFd(s) => {
                    self.telemetry = s;
                    self.status = s.status;
                    self.fresh = true;
                }
                Message::Heartbeat { status, .. } => self.status = status,
                Message::Fault { code, state, .. } => {
                    self.faults.push(code);
                    self.status.state = state;
                    self.status.fault = code;
                }
                Message::ParamAck { id, status, value } => self.acks.push((id, status, value)),
                _ => {}
            }
        }
    }

    /// Runs one force period with `setpoint` (a message to send at this step, if any; its
    /// primary value is recorded as the sample's setpoint for the next step).
    pub fn step(&mut self, setpoint: Option<(Message, f64)>) -> Result<Sample, RigError> {
        self.step_with(setpoint, |_| {})
    }

    /// As [`Rig::step`], calling `before_tick` before every current-loop tick (external forces
    /// that change faster than the force loop, e.g. a hammer contact).
    pub fn step_with(
        &mut self,
        setpoint: Option<(Message, f64)>,
        mut before_tick: impl FnMut(&mut ActuatorSim),
    ) -> Result<Sample, RigError> {
        let t = self.time_s();
        self.sim.step_until(t);
        let truth = self.sim.state();
        self.used_setpoint = self.pending_setpoint;
        if let Some((msg, value)) = setpoint {
            self.send(&msg)?;
            self.pending_setpoint = value;
        }
        self.fresh = false;
        self.slot = None;
        self.k += 1;
        // Tick by tick, accumulating the current probe's two half windows.
        let ticks = self.sim.rates().force_divider() as u32;
        let (mut first, mut second) = (0.0, 0.0);
        for n in 0..ticks {
            // The plant integrates each tick with the current at its end, so the probe reads
            // after the tick.
            before_tick(&mut self.sim);
            self.sim.tick();
            let i = self.sim.state().i_q_a;
            if n < ticks / 2 {
                first += i;
            } else {
                second += i;
            }
        }
        self.sim.step_until(self.time_s());
        let window = (self.half_sum_a + first) / f64::from(self.half_ticks + ticks / 2).max(1.0);
        self.half_sum_a = second;
        self.half_ticks = ticks - ticks / 2;
        self.drain();
        Ok(Sample {
            t_s: t,
            setpoint: self.used_setpoint,
            telemetry: self.telemetry,
            fresh: self.fresh,
            slot: self.slot,
            truth,
            i_q_window_mean_a: window,
        })
    }

    /// Runs `duration_s` with no new setpoint.
    pub fn idle(&mut self, duration_s: f64) -> Result<(), RigError> {
        let end = self.time_s() + duration_s;
        while self.time_s() < end - 1e-12 {
            self.step(None)?;
        }
        Ok(())
    }

    /// Runs until `pred(status)` holds, at most `timeout_s`.
    pub fn wait_for(
        &mut self,
        what: &'static str,
        timeout_s: f64,
        pred: impl Fn(&NodeStatus) -> bool,
    ) -> Result<(), RigError> {
        let end = self.time_s() + timeout_s;
        while self.time_s() < end {
            self.step(None)?;
            if pred(&self.status) {
                return Ok(());
            }
        }
        Err(RigError::Timeout(what))
    }

    /// Enables the node (NMT enable) and waits until it reports `Enabled`.
    pub fn enable(&mut self) -> Result<(), RigError> {
        self.send(&Message::Nmt(NmtCommand::Enable))?;
        self.wait_for("state enabled", 1.0, |s| s.state == NodeState::Enabled)?;
        Ok(())
    }

    /// Writes a parameter and waits for the acknowledgement.
    pub fn write_param(&mut self, id: ParamId, value: f32) -> Result<(), RigError> {
        self.acks.clear();
        self.send(&Message::ParamWrite {
            id: id.number(),
            value,
        })?;
        let end = self.time_s() + 0.1;
        while self.time_s() < end {
            self.step(None)?;
            if let Some(&(_, status, _)) = self.acks.iter().find(|a| a.0 == id.number()) {
                return match status {
                    ParamStatus::Accepted => Ok(()),
                    s => Err(RigError::ParamRefused {
                        id,
                        value,
                        status: s,
                    }),
                };
            }
        }
        Err(RigError::Timeout("parameter acknowledgement"))
    }

    /// Selects the force controller and waits until the node reports it.
    pub fn select_controller(&mut self, c: ForceController) -> Result<(), RigError> {
        self.send(&Message::SelectController { controller: c })?;
        self.wait_for("controller selected", 0.1, |s| s.controller == c)
    }

    /// A current setpoint step input for [`Rig::step`].
    pub fn current(i_q_a: f64) -> Option<(Message, f64)> {
        Some((
            Message::CurrentSetpoint {
                i_q_a: i_q_a as f32,
            },
            i_q_a,
        ))
    }

    /// A force setpoint step input for [`Rig::step`].
    pub fn force(force_n: f64, ff_n: f64) -> Option<(Message, f64)> {
        Some((
            Message::ForceSetpoint {
                force_n: force_n as f32,
                ff_n: ff_n as f32,
            },
            force_n,
        ))
    }

    /// Returns an error if the node has latched a fault.
    pub fn check_no_fault(&self) -> Result<(), RigError> {
        match self.faults.first() {
            Some(&f) => Err(RigError::Fault(f)),
            None if self.status.state == NodeState::Fault => {
                Err(RigError::Fault(self.status.fault))
            }
            None => Ok(()),
        }
    }

    /// The mode the node reports.
    pub fn mode(&self) -> ControlMode {
        self.status.mode
    }
}
