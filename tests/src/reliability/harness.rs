//! The reliability bench: one simulated actuator (`vlca_sim::ActuatorSim`, real firmware node in
//! the loop) driven by a host through real protocol frames, with every step checked against the
//! core's invariants and the winding-temperature ceiling.
//!
//! The bench works in force-loop periods. At each period it queues the host's frame (if any),
//! runs the simulation one period, drains what the host received, and samples the node's
//! read-only telemetry ([`vlca_firmware::node::NodeTelemetry`]) and the true plant state. The
//! first period at which the node's internal state or fault changes after an injection is the
//! detection time reported in `docs/reliability.md`.

use vlca_firmware::node::NodeTelemetry;
use vlca_firmware::safety::state::{legal, State};
use vlca_firmware::Instant;
use vlca_protocol::e2e::{self, counter_slot, COUNTER_SLOTS};
use vlca_protocol::{
    decode, encode, CanFrame, FaultCode, Message, NmtCommand, NodeId, NodeState, ParamId,
    ParamStatus,
};
use vlca_sim::{ActuatorSim, ActuatorSimConfig, SimError};

/// The winding ceiling no scenario may exceed, °C (the EC-max 40 insulation class limit the
/// firmware's hard limit sits below; `docs/paper.md` §1, `docs/reliability.md`).
pub const WINDING_CEILING_C: f64 = 155.0;

/// Errors of the bench.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The simulator refused a configuration or a frame.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A message could not be encoded.
    #[error("cannot encode {0}")]
    Encode(String),
    /// A bad node id.
    #[error("node id {0} is not an actuator id")]
    NodeId(u8),
}

/// A frame the host received and decoded, with its arrival time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HostEvent {
    /// Arrival time at the host, s.
    pub t_s: f64,
    /// The message.
    pub msg: Message,
}

/// A change of the node's internal state or latched fault, as seen at a force period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateChange {
    /// Time of the force period, µs (exact: the bench works on integer microseconds).
    pub t_us: u64,
    /// New internal state.
    pub state: State,
    /// Latched fault after the change.
    pub fault: FaultCode,
}

/// One simulated actuator and its host.
pub struct Bench {
    /// The simulation (public for fault injection and truth).
    pub sim: ActuatorSim,
    node: NodeId,
    period_us: u64,
    k: u64,
    /// Frames the host decoded, in arrival order.
    pub received: Vec<HostEvent>,
    /// State/fault changes observed, in order.
    pub changes: Vec<StateChange>,
    /// Invariant violations found (empty when every step was fine).
    pub violations: Vec<String>,
    /// Highest true winding temperature seen, °C.
    pub peak_winding_c: f64,
    /// Highest DC bus voltage seen, V.
    pub peak_bus_v: f64,
    /// Largest |true elastomer force| seen, N.
    pub peak_force_n: f64,
    /// Send setpoints in their CAN FD forms, each kind with its own sequence counter (what a
    /// host session does on an FD bus; docs/protocol.md, "End-to-end protection").
    pub fd_setpoints: bool,
    /// The next counter of each FD setpoint kind ([`vlca_protocol::e2e::counter_slot`]).
    fd_counters: [u8; COUNTER_SLOTS],
    /// The last frame queued to the node.
    pub last_frame: Option<CanFrame>,
    last: (State, FaultCode),
}

impl Bench {
    /// Builds the simulation.
    pub fn new(cfg: ActuatorSimConfig) -> Result<Self, BenchError> {
        let node = NodeId::actuator(cfg.node_id).ok_or(BenchError::NodeId(cfg.node_id))?;
        let period_us = 1_000_000 / u64::from(cfg.rates.force_hz);
        let sim = ActuatorSim::new(cfg)?;
        let t = sim.node().telemetry();
        let last = (t.state, t.fault);
        Ok(Self {
            sim,
            node,
            period_us,
            k: 0,
            received: Vec::new(),
            changes: Vec::new(),
            violations: Vec::new(),
            peak_winding_c: f64::NEG_INFINITY,
            peak_bus_v: 0.0,
            peak_force_n: 0.0,
            fd_setpoints: false,
            fd_counters: [0; COUNTER_SLOTS],
            last_frame: None,
            last,
        })
    }

    /// The node's id on the bus.
    pub fn node_id(&self) -> NodeId {
        self.node
    }

    /// Time of the next force period, s.
    pub fn time_s(&self) -> f64 {
        self.now_us() as f64 * 1e-6
    }

    /// Time of the next force period, µs.
    pub fn now_us(&self) -> u64 {
        self.k * self.period_us
    }

    /// The node's telemetry snapshot.
    pub fn telemetry(&self) -> &NodeTelemetry {
        self.sim.node().telemetry()
    }

    /// Queues one message to the node: a setpoint in its CAN FD form with the next counter of
    /// its kind when [`Bench::fd_setpoints`] is set, everything else as a classic frame.
    pub fn send(&mut self, msg: &Message) -> Result<(), BenchError> {
        let fd = match e2e::fd_form(msg, 0).and_then(|m| counter_slot(&m)) {
            Some((slot, _)) if self.fd_setpoints => self.fd_counters.get_mut(slot).map(|c| {
                let counter = *c;
                *c = c.wrapping_add(1);
                e2e::fd_form(msg, counter)
            }),
            _ => None,
        }
        .flatten();
        let frame = match &fd {
            Some(m) => encode(self.node, m, true),
            None => encode(self.node, msg, false),
        }
        .map_err(|e| BenchError::Encode(format!("{msg:?}: {e:?}")))?;
        self.sim.send(frame)?;
        self.last_frame = Some(frame);
        Ok(())
    }

    /// Queues a node-management command.
    pub fn nmt(&mut self, cmd: NmtCommand) -> Result<(), BenchError> {
        self.send(&Message::Nmt(cmd))
    }

    /// Runs one force period, sending `msg` first.
    pub fn step(&mut self, msg: Option<&Message>) -> Result<(), BenchError> {
        if let Some(m) = msg {
            self.send(m)?;
        }
        self.k += 1;
        let target = self.now_us();
        while self.sim.time_s() * 1e9 + 0.5 < target as f64 * 1e3 {
            self.sim.tick();
        }
        self.observe();
        Ok(())
    }

    /// Runs one current-loop tick only (scenarios that need current-loop time resolution).
    pub fn tick(&mut self) {
        self.sim.tick();
        let t = self.sim.time_s();
        // Keep the force-period counter in step with the simulation.
        let k = ((t * 1e6) as u64) / self.period_us;
        if k > self.k {
            self.k = k;
        }
        self.observe_at((t * 1e6).round() as u64);
    }

    /// Runs `duration_s` tick by tick (current-loop resolution), sending `cmd(t_s)` at every
    /// force-period boundary and calling `watch(bench, t_us)` after every tick.
    pub fn tick_run(
        &mut self,
        duration_s: f64,
        mut cmd: impl FnMut(f64) -> Option<Message>,
        mut watch: impl FnMut(&Bench, u64),
    ) -> Result<(), BenchError> {
        let tick_ns = self.sim.rates().tick_ns();
        let div = self.sim.rates().force_divider();
        let end_ns = ((self.sim.time_s() + duration_s) * 1e9).round() as u64;
        loop {
            let t_ns = (self.sim.time_s() * 1e9).round() as u64;
            if t_ns >= end_ns {
                break;
            }
            if (t_ns / tick_ns) % div == 0 {
                if let Some(m) = cmd(t_ns as f64 * 1e-9) {
                    self.send(&m)?;
                }
            }
            self.tick();
            let t_us = ((self.sim.time_s() * 1e6).round()) as u64;
            watch(self, t_us);
        }
        // Back on a force-period boundary for `step`.
        while self.sim.time_s() * 1e6 + 0.5 < self.now_us() as f64 {
            self.tick();
        }
        Ok(())
    }

    /// Runs `duration_s`, sending `cmd(t_s)` at every force period.
    pub fn run(
        &mut self,
        duration_s: f64,
        mut cmd: impl FnMut(f64) -> Option<Message>,
    ) -> Result<(), BenchError> {
        let end_us = self.now_us() + (duration_s * 1e6).round() as u64;
        while self.now_us() < end_us {
            let m = cmd(self.time_s());
            self.step(m.as_ref())?;
        }
        Ok(())
    }

    /// Runs until `pred` holds for the node's telemetry or `timeout_s` passes, sending `cmd`.
    /// Returns the time it held, s.
    pub fn run_until(
        &mut self,
        timeout_s: f64,
        mut cmd: impl FnMut(f64) -> Option<Message>,
        pred: impl Fn(&NodeTelemetry) -> bool,
    ) -> Result<Option<f64>, BenchError> {
        let end_us = self.now_us() + (timeout_s * 1e6).round() as u64;
        while self.now_us() < end_us {
            let m = cmd(self.time_s());
            self.step(m.as_ref())?;
            if pred(self.telemetry()) {
                return Ok(Some(self.time_s()));
            }
        }
        Ok(None)
    }

    /// Enables the node and waits until it is `Enabled`, streaming `cmd`. Returns success.
    pub fn enable(&mut self, cmd: impl FnMut(f64) -> Option<Message>) -> Result<bool, BenchError> {
        // Let the node see its sensors and become ready first.
        self.run_until(0.1, |_| None, |t| t.state == State::Ready)?;
        self.nmt(NmtCommand::Enable)?;
        Ok(self
            .run_until(0.1, cmd, |t| t.state == State::Enabled)?
            .is_some())
    }

    /// Sends `ClearFaults`, then enables again; true when the node is `Enabled` afterwards.
    pub fn clear_and_enable(
        &mut self,
        cmd: impl FnMut(f64) -> Option<Message> + Clone,
    ) -> Result<bool, BenchError> {
        self.nmt(NmtCommand::ClearFaults)?;
        self.run(0.005, |_| None)?;
        self.enable(cmd)
    }

    /// Writes a parameter and returns the node's acknowledgement status.
    pub fn write_param(
        &mut self,
        id: ParamId,
        value: f32,
        mut cmd: impl FnMut(f64) -> Option<Message>,
    ) -> Result<Option<(ParamStatus, f32)>, BenchError> {
        let from = self.received.len();
        self.send(&Message::ParamWrite {
            id: id.number(),
            value,
        })?;
        for _ in 0..20 {
            let m = cmd(self.time_s());
            self.step(m.as_ref())?;
            let ack = self.received[from..].iter().find_map(|e| match e.msg {
                Message::ParamAck {
                    id: a,
                    status,
                    value,
                } if a == id.number() => Some((status, value)),
                _ => None,
            });
            if ack.is_some() {
                return Ok(ack);
            }
        }
        Ok(None)
    }

    /// The first state change at or after `t_s` (µs-exact), if any.
    pub fn first_change_after(&self, t_us: u64) -> Option<StateChange> {
        self.changes.iter().copied().find(|c| c.t_us >= t_us)
    }

    /// The first fault frame the host received at or after `t_s`: (arrival s, code, state).
    pub fn first_fault_frame_after(&self, t_s: f64) -> Option<(f64, FaultCode, NodeState)> {
        self.received.iter().find_map(|e| match e.msg {
            Message::Fault { code, state, .. } if e.t_s >= t_s => Some((e.t_s, code, state)),
            _ => None,
        })
    }

    fn observe(&mut self) {
        let now = self.now_us();
        self.observe_at(now);
    }

    fn observe_at(&mut self, t_us: u64) {
        while let Some((at_ns, frame)) = self.sim.recv_timed() {
            if let Ok((from, msg)) = decode(&frame) {
                if from == self.node {
                    self.received.push(HostEvent {
                        t_s: at_ns as f64 * 1e-9,
                        msg,
                    });
                }
            }
        }
        let truth = self.sim.state();
        self.peak_winding_c = self.peak_winding_c.max(truth.peak_winding_c);
        self.peak_bus_v = self.peak_bus_v.max(self.sim.bus_voltage_v());
        self.peak_force_n = self.peak_force_n.max(truth.elastomer_force_n.abs());
        let t = *self.sim.node().telemetry();
        if let Some(v) = invariant_violation(&t) {
            if self.violations.len() < 16 {
                self.violations
                    .push(format!("t {:.4} s: {v}", t_us as f64 * 1e-6));
            }
        }
        if (t.state, t.fault) != self.last {
            if !legal_chain(self.last.0, t.state) && self.violations.len() < 16 {
                self.violations.push(format!(
                    "illegal transition {:?} -> {:?}",
                    self.last.0, t.state
                ));
            }
            self.changes.push(StateChange {
                t_us,
                state: t.state,
                fault: t.fault,
            });
            self.last = (t.state, t.fault);
        }
        if truth.winding_c > WINDING_CEILING_C && self.violations.len() < 16 {
            self.violations.push(format!(
                "winding {:.1} C above the ceiling",
                truth.winding_c
            ));
        }
    }

    /// The node's present time as an [`Instant`] (for direct API calls a driver would make).
    pub fn instant(&self) -> Instant {
        Instant::from_micros((self.sim.time_s() * 1e6).round() as u64)
    }
}

/// `legal` over one or two transitions: between two observations the node can chain two (an
/// `Enable` takes a ready `Disabled` node through `Ready` to `Calibrating`).
pub fn legal_chain(from: State, to: State) -> bool {
    legal(from, to)
        || State::ALL
            .iter()
            .any(|&mid| legal(from, mid) && legal(mid, to))
}

/// The core's output invariants on one telemetry snapshot: duties finite and in `[0, 1]`, the
/// bridge off with zero duties outside the states that switch it, the q current reference
/// finite and within the present limit, the temperature estimate finite. `None` when all hold.
pub fn invariant_violation(t: &NodeTelemetry) -> Option<String> {
    for d in t.duties {
        if !(d.is_finite() && (0.0..=1.0).contains(&d)) {
            return Some(format!("duty {d} outside [0, 1]"));
        }
    }
    if !(t.i_q_ref_a.is_finite() && t.i_q_ref_a.abs() <= t.current_limit_a.max(0.0) + 1e-3) {
        return Some(format!(
            "i_q_ref {} A beyond the limit {} A",
            t.i_q_ref_a, t.current_limit_a
        ));
    }
    if !t.current_limit_a.is_finite() || !t.winding_temp_c.is_finite() {
        return Some("non-finite limit or temperature estimate".into());
    }
    if t.bridge_enabled && !matches!(t.state, State::Enabled | State::Stopping | State::Fault) {
        return Some(format!("bridge switching in {:?}", t.state));
    }
    None
}
