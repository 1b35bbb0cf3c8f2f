//! The node: the one object a board's interrupts or the simulator's scheduler drive.
//!
//! Contract (documented in `docs/architecture.md`, relied on by `vlca-sim` and the boards):
//! - [`Node::current_step`] at the current-loop rate (default 20 kHz), highest priority;
//! - [`Node::force_step`] at the force-loop rate (default 1 kHz);
//! - [`Node::handle_frame`] for every received CAN frame, and [`Node::poll_tx`] until it
//!   returns `None` to drain the frames the node wants to send.
//!
//! None of them blocks, allocates or panics.
//!
//! What goes out: a telemetry frame every `force_loop_hz / telemetry_hz` force steps (classic
//! multiplexed [`vlca_protocol::Telemetry`] or one [`Message::TelemetryFd`]), a heartbeat at
//! `heartbeat_hz` and on every state change, a `Fault` frame on every transition into a fault
//! (and on a watchdog expiry), a `ParamAck` for every parameter read, write and save, and a
//! `VersionReply` to a `VersionQuery`.
//!
//! [`Node::telemetry`] is a read-only snapshot of everything the node knows, for tests and the
//! simulator.

pub mod params;
pub mod tx;

use crate::config::{Config, ControllerKind};
use crate::fastmath;
use crate::filter::{LowPass, LowPassDerivative};
use crate::foc::offset::OffsetStatus;
use crate::foc::{CurrentController, FocOutput};
use crate::force::ceiling::ForceCeiling;
use crate::force::{ForceController, ForceInput};
use crate::io::{CurrentSample, ForceSample, Instant, PhaseDuties};
use crate::modes::{Demand, JointState, Modes, Setpoint};
use crate::safety::state::{Event, State};
use crate::safety::watchdog::Watchdog;
use crate::safety::{reaction, ElectricalChecks, FaultReaction};
use crate::sensing::calibration::{CalibrationError, StiffnessCalibration, StiffnessFit};
use crate::sensing::checks::{LoadCellCheck, MotorEncoderCheck};
use crate::sensing::ElastomerSensor;
use crate::thermal::ThermalObserver;
use tx::TxQueue;
use vlca_protocol::{
    decode, encode, group_slot_to_si, CanFrame, ControlMode, FaultCode,
    ForceController as WireController, FwVersion, Message, NmtCommand, NodeId, NodeState,
    NodeStatus, ParamId, ParamStatus, Telemetry as WireTelemetry, TelemetrySnapshot,
    PARAM_ACK_SAVE_ID, PARAM_SAVE_KEY, PROTOCOL_HASH,
};

/// This firmware's version (from the crate version).
pub const FIRMWARE_VERSION: FwVersion = FwVersion::from_cargo(
    env!("CARGO_PKG_VERSION_MAJOR"),
    env!("CARGO_PKG_VERSION_MINOR"),
    env!("CARGO_PKG_VERSION_PATCH"),
);

/// How many transmitted frames are remembered for the duplicate-id check (8 ms of telemetry at
/// 1 kHz: far longer than any bus echo takes).
const RECENT_TX: usize = 8;

/// Whether a parameter may change while the bridge is enabled (the protocol's rule:
/// `Any`, `LowerOnly` or `Never`; see `docs/firmware.md`).
pub fn param_live_ok(id: ParamId) -> vlca_protocol::WhileEnabled {
    id.info().while_enabled
}

/// Everything the node knows, refreshed by every step (read-only, for tests and the simulator).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeTelemetry {
    /// Internal state (`Calibrating` is `Ready` on the wire).
    pub state: State,
    /// Latched fault, or the reason of the last watchdog stop; `None` when healthy.
    pub fault: FaultCode,
    /// Active control mode.
    pub mode: ControlMode,
    /// Selected force controller.
    pub controller: ControllerKind,
    /// Elastomer force F_k, N.
    pub force_n: f32,
    /// Force reference handed to the force loop, N (0 outside force-based modes).
    pub force_ref_n: f32,
    /// DOB disturbance estimate, N.
    pub disturbance_n: f32,
    /// Fused elastomer deflection, m.
    pub deflection_m: f32,
    /// Load-cell force, N.
    pub load_cell_n: f32,
    /// Motor angle, rad.
    pub motor_pos_rad: f32,
    /// Motor velocity, rad/s.
    pub motor_vel_rad_s: f32,
    /// Joint angle, rad.
    pub joint_pos_rad: f32,
    /// Joint velocity (low-pass differentiated joint encoder), rad/s.
    pub joint_vel_rad_s: f32,
    /// Moment arm at the present joint angle, m.
    pub moment_arm_m: f32,
    /// q current reference, A.
    pub i_q_ref_a: f32,
    /// Measured q current, A.
    pub i_q_a: f32,
    /// Measured d current, A.
    pub i_d_a: f32,
    /// Last duties.
    pub duties: [f32; 3],
    /// Bridge switching.
    pub bridge_enabled: bool,
    /// Bus voltage, V.
    pub bus_v: f32,
    /// Estimated winding temperature, °C.
    pub winding_temp_c: f32,
    /// Measured housing temperature, °C.
    pub housing_temp_c: f32,
    /// Present current limit after derating, A.
    pub current_limit_a: f32,
    /// Time before derating at the present current, s (+∞: never).
    pub time_to_derate_s: f32,
    /// Age of the last accepted command, s (+∞: none yet).
    pub command_age_s: f32,
    /// Telemetry frames sent (wraps).
    pub sequence: u16,
    /// Frames refused by the decoder.
    pub rx_errors: u32,
    /// Messages lost to a full transmit queue or refused by the encoder.
    pub tx_dropped: u32,
    /// Uptime, µs.
    pub uptime_us: u64,
}

impl Default for NodeTelemetry {
    fn default() -> Self {
        Self {
            state: State::Disabled,
            fault: FaultCode::None,
            mode: ControlMode::Idle,
            controller: ControllerKind::default(),
            force_n: 0.0,
            force_ref_n: 0.0,
            disturbance_n: 0.0,
            deflection_m: 0.0,
            load_cell_n: 0.0,
            motor_pos_rad: 0.0,
            motor_vel_rad_s: 0.0,
            joint_pos_rad: 0.0,
            joint_vel_rad_s: 0.0,
            moment_arm_m: 0.0,
            i_q_ref_a: 0.0,
            i_q_a: 0.0,
            i_d_a: 0.0,
            duties: [0.0; 3],
            bridge_enabled: false,
            bus_v: 0.0,
            winding_temp_c: 0.0,
            housing_temp_c: 0.0,
            current_limit_a: 0.0,
            time_to_derate_s: f32::INFINITY,
            command_age_s: f32::INFINITY,
            sequence: 0,
            rx_errors: 0,
            tx_dropped: 0,
            uptime_us: 0,
        }
    }
}

/// Maps the firmware's controller choice to the protocol's.
pub const fn wire_controller(k: ControllerKind) -> WireController {
    match k {
        ControllerKind::PdF => WireController::PdF,
        ControllerKind::PdM => WireController::PdM,
        ControllerKind::PidM => WireController::PidM,
        ControllerKind::PdMDob => WireController::PdMDob,
    }
}

/// Maps the protocol's controller choice to the firmware's.
pub const fn controller_kind(w: WireController) -> ControllerKind {
    match w {
        WireController::PdF => ControllerKind::PdF,
        WireController::PdM => ControllerKind::PdM,
        WireController::PidM => ControllerKind::PidM,
        WireController::PdMDob => ControllerKind::PdMDob,
    }
}

/// The wire state of an internal state.
pub const fn wire_state(s: State) -> NodeState {
    match s {
        State::Disabled => NodeState::Disabled,
        State::Ready | State::Calibrating => NodeState::Ready,
        State::Enabled => NodeState::Enabled,
        State::Stopping => NodeState::Stopping,
        State::Fault => NodeState::Fault,
    }
}

const fn mode_of(sp: &Setpoint) -> ControlMode {
    match sp {
        Setpoint::Idle => ControlMode::Idle,
        Setpoint::Current { .. } => ControlMode::Current,
        Setpoint::Force { .. } => ControlMode::Force,
        Setpoint::JointPosition { .. } => ControlMode::JointPosition,
        Setpoint::MotorPosition { .. } => ControlMode::MotorPosition,
        Setpoint::JointImpedance { .. } => ControlMode::JointImpedance,
    }
}

/// The control blocks, rebuilt from the configuration.
#[derive(Clone, Copy, Debug)]
struct Blocks {
    foc: CurrentController,
    force: ForceController,
    sensor: ElastomerSensor,
    thermal: ThermalObserver,
    modes: Modes,
    elec: ElectricalChecks,
    load_check: LoadCellCheck,
    enc_check: MotorEncoderCheck,
    motor_vel: LowPass,
    joint_vel: LowPassDerivative,
    ceiling: ForceCeiling,
}

impl Blocks {
    fn new(c: &Config) -> Self {
        let rate = c.rates.force_loop_hz as f32;
        Self {
            foc: CurrentController::new(c),
            force: ForceController::new(c),
            sensor: ElastomerSensor::new(c),
            thermal: ThermalObserver::new(c),
            modes: Modes::new(c),
            elec: ElectricalChecks::new(c),
            load_check: LoadCellCheck::new(c),
            enc_check: MotorEncoderCheck::new(c),
            motor_vel: LowPass::new(c.force.motor_velocity_cutoff_hz, rate),
            joint_vel: LowPassDerivative::new(c.joint.velocity_cutoff_hz, rate),
            ceiling: ForceCeiling::new(c),
        }
    }
}

/// The heartbeat instance nonce for an MCU unique id (the STM32's 96-bit UID, any length):
/// FNV-1a 32 folded to 16 bits by xor of the halves. Never 0, which means "unset"; a fold of
/// 0 maps to 1. Two different boards collide with probability about 1/65535.
pub fn instance_id_from_uid(uid: &[u8]) -> u16 {
    let h = vlca_protocol::fnv::fnv_bytes(vlca_protocol::fnv::FNV_OFFSET, uid);
    let folded = ((h >> 16) ^ (h & 0xffff)) as u16;
    if folded == 0 {
        1
    } else {
        folded
    }
}

/// One actuator's control core.
#[derive(Clone, Debug)]
pub struct Node {
    config: Config,
    node_id: NodeId,
    b: Blocks,
    state: State,
    fault: FaultCode,
    damping: bool,
    stop_until_us: u64,
    watchdog: Watchdog,
    setpoint: Setpoint,
    last_command_us: Option<u64>,
    // Shared between the loops.
    i_q_ref_a: f32,
    current_limit_a: f32,
    last_foc: FocOutput,
    i2_sum: f32,
    i2_count: u32,
    // Force-loop bookkeeping.
    last_motor_counts: Option<i32>,
    sensors_seen: bool,
    bus_ok: bool,
    thermal_tick: u32,
    telemetry_tick: u32,
    telemetry_index: u32,
    next_heartbeat_us: u64,
    /// Instance nonce carried by the heartbeat (0 = unset), see [`Node::set_instance_id`].
    instance: u16,
    /// The last frames handed out by `poll_tx`, to tell our own frames echoed by a bus from a
    /// second node with our id.
    recent_tx: [Option<CanFrame>; RECENT_TX],
    recent_tx_next: usize,
    calibration: Option<StiffnessCalibration>,
    save_requested: bool,
    tx: TxQueue,
    encode_failures: u32,
    t: NodeTelemetry,
}

impl Node {
    /// A node in the disabled state. An invalid configuration leaves it in the fault state with
    /// `FaultCode::ConfigInvalid` (the blocks then run on the defaults, bridge off).
    pub fn new(config: Config) -> Self {
        let valid = config.validate().is_ok();
        let working = if valid { config } else { Config::default() };
        let node_id = NodeId::actuator(config.node_id)
            .or(NodeId::actuator(1))
            .unwrap_or(NodeId::BROADCAST);
        let b = Blocks::new(&working);
        let mut n = Self {
            config: working,
            node_id,
            b,
            state: State::Disabled,
            fault: FaultCode::None,
            damping: false,
            stop_until_us: 0,
            watchdog: Watchdog::new(working.safety.watchdog_timeout_ms),
            setpoint: Setpoint::Idle,
            last_command_us: None,
            i_q_ref_a: 0.0,
            current_limit_a: working.current.i_max_a,
            last_foc: FocOutput::default(),
            i2_sum: 0.0,
            i2_count: 0,
            last_motor_counts: None,
            sensors_seen: false,
            bus_ok: false,
            // Run the thermal observer at the first force step.
            thermal_tick: u32::MAX - 1,
            telemetry_tick: 0,
            telemetry_index: 0,
            next_heartbeat_us: 0,
            instance: 0,
            recent_tx: [None; RECENT_TX],
            recent_tx_next: 0,
            calibration: None,
            save_requested: false,
            tx: TxQueue::default(),
            encode_failures: 0,
            t: NodeTelemetry {
                controller: working.force.controller,
                current_limit_a: working.current.i_max_a,
                ..NodeTelemetry::default()
            },
        };
        if !valid {
            n.raise_fault(Instant::default(), FaultCode::ConfigInvalid, 0);
        }
        n
    }

    /// Sets the instance nonce the heartbeat carries (a board passes
    /// [`instance_id_from_uid`] of its MCU unique id; 0 means unset). Two nodes configured with
    /// the same node id but different instances see each other's first heartbeat as a duplicate,
    /// even when state and uptime are equal. Call it at boot, before the first `poll_tx`: an
    /// echo of a heartbeat sent with the old value would read as a duplicate.
    pub fn set_instance_id(&mut self, id: u16) {
        self.instance = id;
    }

    /// The instance nonce the heartbeat carries (0 = unset).
    pub fn instance_id(&self) -> u16 {
        self.instance
    }

    /// The configuration in force.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The node id in use (a written `node_id` parameter takes effect at the next boot).
    pub fn node_id(&self) -> NodeId {
        self.node_id
    }

    /// The internal state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The latched fault (`None` when healthy).
    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    /// The read-only telemetry snapshot (every field of the wire telemetry and more).
    pub fn telemetry(&self) -> &NodeTelemetry {
        &self.t
    }

    /// The protocol's telemetry snapshot, as sent in a `TelemetryFd` frame.
    pub fn wire_snapshot(&self) -> TelemetrySnapshot {
        let t = &self.t;
        TelemetrySnapshot {
            force_n: t.force_n,
            load_cell_n: t.load_cell_n,
            motor_pos_rad: t.motor_pos_rad,
            motor_vel_rad_s: t.motor_vel_rad_s,
            joint_pos_rad: t.joint_pos_rad,
            joint_vel_rad_s: t.joint_vel_rad_s,
            i_q_a: t.i_q_a,
            bus_v: t.bus_v,
            winding_temp_c: t.winding_temp_c,
            housing_temp_c: t.housing_temp_c,
            time_to_derate_s: t.time_to_derate_s,
            command_age_s: t.command_age_s,
            sequence: t.sequence,
            status: self.status(),
        }
    }

    /// State, mode, controller and fault as the wire carries them.
    pub fn status(&self) -> NodeStatus {
        NodeStatus {
            state: wire_state(self.state),
            mode: mode_of(&self.setpoint),
            controller: wire_controller(self.b.force.kind()),
            fault: self.fault,
        }
    }

    /// True once a `ParamSave` with the right key was accepted; the board persists
    /// [`Node::config`] and calls this to clear the request.
    pub fn take_save_request(&mut self) -> bool {
        core::mem::replace(&mut self.save_requested, false)
    }

    /// Applies a setpoint directly (what a setpoint frame does), for the simulator and tests.
    /// A non-finite setpoint raises `NonFiniteSetpoint`.
    pub fn command(&mut self, now: Instant, sp: Setpoint) {
        if !sp.is_finite() {
            self.raise_fault(now, FaultCode::NonFiniteSetpoint, 0);
            return;
        }
        let old_mode = mode_of(&self.setpoint);
        let new_mode = mode_of(&sp);
        if old_mode != new_mode {
            // Bumpless entry into a force-based mode.
            self.b.force.reset(self.t.force_n);
        }
        self.setpoint = sp;
        self.t.mode = new_mode;
        self.last_command_us = Some(now.micros);
        self.watchdog.kick(now);
    }

    /// Applies a node-management command directly (what an `Nmt` frame does).
    pub fn nmt(&mut self, now: Instant, cmd: NmtCommand) {
        match cmd {
            NmtCommand::Enable => {
                if self.state == State::Disabled && self.ready_conditions() {
                    self.transition(now, Event::ChecksOk);
                }
                if self.state == State::Ready {
                    self.b.foc.offsets.start();
                    self.transition(now, Event::Enable);
                }
            }
            NmtCommand::Disable => {
                if self.state == State::Enabled {
                    self.stop_until_us =
                        now.micros + self.config.safety.damping_time_ms as u64 * 1000;
                }
                self.transition(now, Event::Disable);
            }
            NmtCommand::ClearFaults => {
                if self.state == State::Fault {
                    self.clear(now);
                } else if self.state == State::Disabled || self.state == State::Ready {
                    // Forget the reason of a past watchdog stop.
                    self.fault = FaultCode::None;
                    self.t.fault = FaultCode::None;
                }
            }
        }
    }

    /// Reports a fault detected outside the core (the board: CAN bus-off, image header).
    pub fn report_fault(&mut self, now: Instant, code: FaultCode) {
        self.raise_fault(now, code, 0);
    }

    /// Switches the force controller (bumpless).
    pub fn select_controller(&mut self, kind: ControllerKind) {
        self.b.force.select(kind, self.t.force_n);
        self.t.controller = kind;
    }

    /// Starts collecting (deflection, load-cell force) pairs for a stiffness calibration.
    pub fn start_stiffness_calibration(&mut self) {
        self.calibration = Some(StiffnessCalibration::default());
    }

    /// Ends the calibration run: the least-squares fit, and the outcome of writing its stiffness
    /// as the `stiffness_n_per_m` parameter (refused while enabled: disable, then write it).
    pub fn finish_stiffness_calibration(
        &mut self,
    ) -> Result<(StiffnessFit, ParamStatus), CalibrationError> {
        let cal = self.calibration.take().unwrap_or_default();
        let fit = cal.fit()?;
        let status = self.write_param(ParamId::StiffnessNPerM, fit.stiffness_n_per_m);
        Ok((fit, status))
    }

    /// Current-loop step: phase currents and rotor position in, three duties out.
    pub fn current_step(&mut self, now: Instant, sample: &CurrentSample) -> PhaseDuties {
        let i = [sample.i_a_a, sample.i_b_a, sample.i_c_a];
        if let Some(code) = self
            .b
            .elec
            .check(i, sample.bus_v, self.state.bridge_active())
        {
            self.raise_fault(now, code, 0);
        }
        let active = self.state.bridge_active() || (self.state == State::Fault && self.damping);
        if self.state == State::Calibrating {
            match self.b.foc.offsets.add(i) {
                OffsetStatus::Running => {}
                OffsetStatus::Done => {
                    self.b.foc.reset();
                    self.watchdog.arm(now);
                    self.transition(now, Event::CalibrationDone);
                }
                OffsetStatus::Failed => {
                    self.raise_fault(now, FaultCode::CurrentOffsetCalibration, 0);
                }
            }
        }
        if !active || !(sample.bus_v > 1.0) {
            self.b.foc.reset();
            self.last_foc = FocOutput::default();
            self.t.bridge_enabled = false;
            return PhaseDuties::default();
        }
        let out = self.b.foc.step(
            i,
            sample.motor_counts,
            sample.bus_v,
            self.i_q_ref_a,
            self.t.motor_vel_rad_s,
        );
        self.i2_sum += out.i_d_a * out.i_d_a + out.i_q_a * out.i_q_a;
        self.i2_count = self.i2_count.saturating_add(1);
        self.last_foc = out;
        self.t.bridge_enabled = true;
        let [a, b, c] = out.duties;
        PhaseDuties {
            a,
            b,
            c,
            enabled: true,
        }
    }

    /// Force/position-loop step: sensors in; updates the q-axis current reference.
    pub fn force_step(&mut self, now: Instant, sample: &ForceSample) {
        self.t.uptime_us = now.micros;
        self.measure(now, sample);
        self.supervise(now, sample);
        self.control(now);
        self.publish(now);
    }

    /// Handles one received frame (commands, parameters, node management).
    pub fn handle_frame(&mut self, now: Instant, frame: &CanFrame) {
        let (node, msg) = match decode(frame) {
            Ok(x) => x,
            Err(_) => {
                self.t.rx_errors = self.t.rx_errors.saturating_add(1);
                return;
            }
        };
        let mine = node == self.node_id;
        match msg {
            Message::EmergencyStop => self.raise_fault(now, FaultCode::EmergencyStop, 0),
            Message::GroupSetpoint { group, values } => self.group_setpoint(now, group, values),
            Message::Nmt(cmd) if mine || node.is_broadcast() => self.nmt(now, cmd),
            Message::CurrentSetpoint { i_q_a } if mine => {
                self.command(now, Setpoint::Current { i_q_a })
            }
            Message::ForceSetpoint { force_n, ff_n } if mine => self.command(
                now,
                Setpoint::Force {
                    force_n,
                    feed_forward_n: ff_n,
                },
            ),
            Message::JointPositionSetpoint {
                pos_rad,
                vel_rad_s,
                ff_torque_nm,
            } if mine => self.command(
                now,
                Setpoint::JointPosition {
                    pos_rad,
                    vel_rad_s,
                    torque_ff_nm: ff_torque_nm,
                },
            ),
            Message::MotorPositionSetpoint { pos_rad, vel_rad_s } if mine => self.command(
                now,
                Setpoint::MotorPosition {
                    pos_rad,
                    vel_rad_s,
                    current_ff_a: 0.0,
                },
            ),
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad,
                damping_nms_per_rad,
                setpoint_rad,
                ff_torque_nm,
            } if mine => self.command(
                now,
                Setpoint::JointImpedance {
                    stiffness_nm_per_rad,
                    damping_nms_per_rad,
                    pos_rad: setpoint_rad,
                    vel_rad_s: 0.0,
                    torque_ff_nm: ff_torque_nm,
                },
            ),
            Message::SelectController { controller } if mine => {
                self.select_controller(controller_kind(controller))
            }
            Message::ParamRead { id } if mine => {
                let (status, value) = match ParamId::from_u8(id) {
                    Some(p) => (ParamStatus::Accepted, self.read_param(p)),
                    None => (ParamStatus::UnknownId, 0.0),
                };
                self.send_ack(id, status, value);
            }
            Message::ParamWrite { id, value } if mine => match ParamId::from_u8(id) {
                Some(p) => {
                    let status = self.write_param(p, value);
                    let now_value = if status == ParamStatus::Accepted {
                        self.read_param(p)
                    } else {
                        value
                    };
                    self.send_ack(id, status, now_value);
                }
                None => self.send_ack(id, ParamStatus::UnknownId, value),
            },
            Message::ParamSave { key } if mine => {
                let status = if key == PARAM_SAVE_KEY {
                    self.save_requested = true;
                    ParamStatus::Accepted
                } else {
                    ParamStatus::Locked
                };
                self.send_ack(PARAM_ACK_SAVE_ID, status, 0.0);
            }
            Message::VersionQuery if mine => self.send(
                &Message::VersionReply {
                    firmware: FIRMWARE_VERSION,
                    protocol_hash: PROTOCOL_HASH,
                },
                false,
            ),
            // A heartbeat with our id and another instance nonce comes from a second node with
            // our id, whatever its timing or state: bit-identical heartbeats cannot hide it.
            Message::Heartbeat { instance, .. } if mine && instance != self.instance => {
                self.raise_fault(now, FaultCode::DuplicateNodeId, 0);
            }
            // Our own heartbeat or telemetry echoed by the bus is fine; any other with our id
            // comes from a second node with the same id (the only check when both nonces are
            // equal: unset, or a 1-in-65535 collision).
            Message::Heartbeat { .. } | Message::Telemetry(_) | Message::TelemetryFd(_)
                if mine && !self.recent_tx.contains(&Some(*frame)) =>
            {
                self.raise_fault(now, FaultCode::DuplicateNodeId, 0);
            }
            _ => {}
        }
    }

    /// Next frame to transmit (telemetry, acknowledgements, faults), if any. Messages are
    /// encoded here, not in the loops; one that cannot be encoded is skipped.
    pub fn poll_tx(&mut self) -> Option<CanFrame> {
        while let Some(msg) = self.tx.pop() {
            let fd = matches!(msg, Message::TelemetryFd(_));
            if let Ok(f) = encode(self.node_id, &msg, fd) {
                if let Some(slot) = self.recent_tx.get_mut(self.recent_tx_next) {
                    *slot = Some(f);
                }
                self.recent_tx_next = (self.recent_tx_next + 1) % RECENT_TX;
                return Some(f);
            }
            self.encode_failures = self.encode_failures.saturating_add(1);
        }
        None
    }

    /// The value of a parameter now in force.
    pub fn read_param(&self, id: ParamId) -> f32 {
        params::read(&self.config, id, self.b.foc.offsets.offsets)
    }

    /// Writes a parameter under the protocol's range and enable-state rules and the
    /// configuration's cross-checks. Live-changeable parameters are applied bumplessly.
    pub fn write_param(&mut self, id: ParamId, value: f32) -> ParamStatus {
        let enabled = self.state.bridge_active()
            || self.state == State::Calibrating
            || (self.state == State::Fault && self.damping);
        let status = id.check_write(value, self.read_param(id), enabled);
        if status != ParamStatus::Accepted {
            return status;
        }
        let mut c = self.config;
        if !params::write(&mut c, id, value) {
            return ParamStatus::ReadOnly;
        }
        if c.validate().is_err() {
            return ParamStatus::OutOfRange;
        }
        self.apply_config(c, enabled);
        ParamStatus::Accepted
    }

    /// Replaces the whole configuration (the board restoring saved parameters, or the
    /// simulator). Refused while the bridge is enabled; an invalid one is refused with its error.
    pub fn set_config(&mut self, c: Config) -> Result<(), crate::config::ConfigError> {
        c.validate()?;
        if self.state.bridge_active() || self.state == State::Calibrating {
            return Err(crate::config::ConfigError::Safety);
        }
        self.apply_config(c, false);
        Ok(())
    }

    fn apply_config(&mut self, c: Config, live: bool) {
        let f = self.t.force_n;
        if live {
            // Only gains and limits can change here (the protocol's `Any`/`LowerOnly` set):
            // keep every state, re-derive what depends on them.
            let offsets = self.b.foc.offsets.offsets;
            let mut foc = CurrentController::new(&c);
            foc.offsets.offsets = offsets;
            self.b.foc.set_params(*foc.params());
            self.b.force.retune(&c, f);
            self.b.modes = Modes::new(&c);
            self.b.thermal.set_limits(&c);
            self.b.load_check = LoadCellCheck::new(&c);
            self.b.elec = ElectricalChecks::new(&c);
            // A lowered current limit applies at once, not at the next thermal update.
            self.current_limit_a = self.current_limit_a.min(c.current.i_max_a);
            self.t.current_limit_a = self.current_limit_a;
        } else {
            let offsets = self.b.foc.offsets.offsets;
            let kind = self.b.force.kind();
            let thermal = self.b.thermal.temperatures();
            self.b = Blocks::new(&c);
            self.b.foc.offsets.offsets = offsets;
            self.b.force.select(kind, f);
            self.b.thermal.restore(thermal);
            self.last_motor_counts = None;
        }
        self.watchdog.set_timeout_ms(c.safety.watchdog_timeout_ms);
        self.config = c;
    }

    fn ready_conditions(&self) -> bool {
        self.sensors_seen && self.bus_ok && self.state != State::Fault
    }

    fn transition(&mut self, now: Instant, e: Event) {
        let next = self.state.next(e);
        if next != self.state {
            if next == State::Enabled {
                // A new enable forgets the reason of a past watchdog stop and starts the force
                // controller afresh (no stale integrator or disturbance estimate).
                self.fault = FaultCode::None;
                self.t.fault = FaultCode::None;
                self.b.force.reset(self.t.force_n);
            }
            self.state = next;
            self.t.state = next;
            self.send_heartbeat(now);
        }
    }

    fn raise_fault(&mut self, now: Instant, code: FaultCode, detail: u16) {
        if code == FaultCode::None {
            return;
        }
        if self.state == State::Fault {
            // Latched: the first fault stays; an electrical fault still opens the bridge.
            if reaction(code) == FaultReaction::BridgeOff {
                self.damping = false;
            }
            return;
        }
        let was_active = self.state.bridge_active();
        self.state = State::Fault;
        self.t.state = State::Fault;
        self.fault = code;
        self.t.fault = code;
        self.damping = was_active && reaction(code) == FaultReaction::DampThenOff;
        self.stop_until_us = now.micros + self.config.safety.damping_time_ms as u64 * 1000;
        self.watchdog.disarm();
        self.send(
            &Message::Fault {
                code,
                state: NodeState::Fault,
                detail,
                uptime_ms: (now.micros / 1000) as u32,
            },
            false,
        );
        self.send_heartbeat(now);
    }

    fn clear(&mut self, now: Instant) {
        self.fault = FaultCode::None;
        self.t.fault = FaultCode::None;
        self.damping = false;
        self.setpoint = Setpoint::Idle;
        self.t.mode = ControlMode::Idle;
        let thermal = self.b.thermal.temperatures();
        let offsets = self.b.foc.offsets.offsets;
        let kind = self.b.force.kind();
        self.b = Blocks::new(&self.config);
        self.b.foc.offsets.offsets = offsets;
        self.b.force.select(kind, 0.0);
        self.b.thermal.restore(thermal);
        self.last_motor_counts = None;
        self.sensors_seen = false;
        self.transition(now, Event::ClearFaults);
    }

    fn group_setpoint(&mut self, now: Instant, group: u8, values: [i16; 4]) {
        let slot = self.config.group_slot;
        if slot < 0 || group != self.config.group_id {
            return;
        }
        let raw = match values.get(slot as usize) {
            Some(&r) => r,
            None => return,
        };
        let mode = mode_of(&self.setpoint);
        let v = match group_slot_to_si(mode, raw) {
            Some(v) => v,
            None => return,
        };
        let mut sp = self.setpoint;
        match &mut sp {
            Setpoint::Idle => return,
            Setpoint::Current { i_q_a } => *i_q_a = v,
            Setpoint::Force { force_n, .. } => *force_n = v,
            Setpoint::JointPosition { pos_rad, .. }
            | Setpoint::MotorPosition { pos_rad, .. }
            | Setpoint::JointImpedance { pos_rad, .. } => *pos_rad = v,
        }
        self.command(now, sp);
    }

    fn measure(&mut self, now: Instant, s: &ForceSample) {
        let c = &self.config;
        let rate = c.rates.force_loop_hz as f32;
        let rad_per_count = fastmath::TAU / c.motor.encoder_counts_per_rev as f32;
        let dc = match self.last_motor_counts {
            Some(last) => s.motor_counts.wrapping_sub(last),
            None => 0,
        };
        self.last_motor_counts = Some(s.motor_counts);
        let w = self.b.motor_vel.step(dc as f32 * rad_per_count * rate);
        self.t.motor_vel_rad_s = w;
        self.t.motor_pos_rad = s.motor_counts as f32 * rad_per_count;
        let q = s.joint_abs_counts as f32 * (fastmath::TAU / c.joint.encoder_counts_per_rev as f32);
        self.t.joint_pos_rad = q;
        self.t.joint_vel_rad_s = self.b.joint_vel.step(q);
        self.t.moment_arm_m = self.b.modes.moment_arm().arm_m(q);
        self.t.load_cell_n = fastmath::finite_or(s.load_cell_n, 0.0);
        self.t.housing_temp_c = fastmath::finite_or(s.housing_temp_c, self.t.housing_temp_c);
        self.t.bus_v = fastmath::finite_or(s.bus_v, 0.0);
        self.t.i_q_a = self.last_foc.i_q_a;
        self.t.i_d_a = self.last_foc.i_d_a;
        self.t.duties = self.last_foc.duties;
        self.t.command_age_s = match self.last_command_us {
            Some(t) => now.micros.saturating_sub(t) as f32 * 1.0e-6,
            None => f32::INFINITY,
        };
        match self
            .b
            .sensor
            .step(s.deflection_abs_counts, s.deflection_quad_counts)
        {
            Ok(r) => {
                self.t.force_n = r.force_n;
                self.t.deflection_m = r.deflection_m;
            }
            Err(code) => self.raise_fault(now, code, s.deflection_abs_counts as u16),
        }
    }

    fn supervise(&mut self, now: Instant, s: &ForceSample) {
        if !(s.load_cell_n.is_finite() && s.housing_temp_c.is_finite() && s.bus_v.is_finite()) {
            self.raise_fault(now, FaultCode::NonFiniteMeasurement, 0);
        }
        let q = self.t.joint_pos_rad;
        let j = &self.config.joint;
        if q < j.min_rad - j.range_margin_rad || q > j.max_rad + j.range_margin_rad {
            self.raise_fault(now, FaultCode::JointEncoderRange, s.joint_abs_counts as u16);
        }
        // Motor encoder against the kinematics: ω_m = N_m (r(q) q̇ + ẋ_r).
        let implied = self.config.drivetrain.reduction_rad_per_m
            * (self.t.moment_arm_m * self.t.joint_vel_rad_s
                + self.b.sensor.last().deflection_rate_m_s);
        if let Some(code) = self.b.enc_check.update(self.t.motor_vel_rad_s, implied) {
            self.raise_fault(now, code, 0);
        }
        if let Some(code) = self.b.load_check.update(self.t.force_n, self.t.load_cell_n) {
            self.raise_fault(now, code, 0);
        }
        if self.t.housing_temp_c > self.config.thermal.housing_limit_c {
            self.raise_fault(now, FaultCode::HousingOverTemp, 0);
        }
        // Thermal observer at about 100 Hz on the mean i² of the current steps since.
        self.thermal_tick = self.thermal_tick.saturating_add(1);
        if self.thermal_tick >= self.b.thermal.divider() {
            self.thermal_tick = 0;
            let i2 = if self.i2_count > 0 {
                self.i2_sum / self.i2_count as f32
            } else {
                0.0
            };
            self.i2_sum = 0.0;
            self.i2_count = 0;
            if self.b.thermal.step(i2, self.t.housing_temp_c) {
                self.raise_fault(now, FaultCode::WindingOverTemp, 0);
            }
            let e = *self.b.thermal.estimate();
            self.t.winding_temp_c = e.winding_c;
            self.t.time_to_derate_s = e.time_to_derate_s;
            self.current_limit_a = e.current_limit_a.min(self.config.current.i_max_a);
            self.t.current_limit_a = self.current_limit_a;
        }
        // Readiness.
        self.sensors_seen = true;
        self.bus_ok = self.b.elec.bus_ok(s.bus_v);
        match self.state {
            State::Disabled if self.bus_ok => self.transition(now, Event::ChecksOk),
            State::Ready if !self.bus_ok => self.transition(now, Event::ChecksBad),
            State::Calibrating if !self.bus_ok => self.transition(now, Event::ChecksBad),
            _ => {}
        }
        // Watchdog and the ends of damped stops.
        if self.state == State::Enabled && self.watchdog.expired(now) {
            self.watchdog.disarm();
            self.fault = FaultCode::CommandTimeout;
            self.t.fault = FaultCode::CommandTimeout;
            self.stop_until_us = now.micros + self.config.safety.damping_time_ms as u64 * 1000;
            self.transition(now, Event::WatchdogExpired);
            self.send(
                &Message::Fault {
                    code: FaultCode::CommandTimeout,
                    state: NodeState::Stopping,
                    detail: 0,
                    uptime_ms: (now.micros / 1000) as u32,
                },
                false,
            );
        }
        if self.state == State::Stopping && now.micros >= self.stop_until_us {
            self.transition(now, Event::StopDone);
        }
        if self.state == State::Fault && self.damping && now.micros >= self.stop_until_us {
            self.damping = false;
        }
        if let Some(cal) = self.calibration.as_mut() {
            cal.add(self.t.deflection_m, self.t.load_cell_n);
        }
    }

    fn control(&mut self, _now: Instant) {
        let n = self.config.force_per_amp();
        let kd = self.config.force.kd_m;
        let w = self.t.motor_vel_rad_s;
        let f_k = self.t.force_n;
        let lim = self.current_limit_a;
        // The force ceiling bounds what the motor adds in every state that trusts the force
        // measurement (not in a fault's pure damping: the measurement may be the fault).
        let bounds = self
            .b
            .ceiling
            .bounds(f_k, self.b.sensor.last().deflection_rate_m_s);
        let mut force_ref = 0.0;
        let mut disturbance = 0.0;
        let i = match self.state {
            State::Enabled => {
                let j = JointState {
                    q_rad: self.t.joint_pos_rad,
                    qd_joint_rad_s: self.t.joint_vel_rad_s,
                    motor_rad: self.t.motor_pos_rad,
                    motor_rad_s: w,
                    arm_m: self.t.moment_arm_m,
                };
                match self.b.modes.demand(&self.setpoint, &j) {
                    Demand::Current(i) => bounds.clamp(i * n) / n,
                    Demand::Force {
                        reference_n,
                        feed_forward_n,
                    } => {
                        force_ref = reference_n;
                        let o = self.b.force.step(&ForceInput {
                            reference_n,
                            feed_forward_n,
                            measured_n: f_k,
                            motor_velocity_rad_s: w,
                            current_limit_a: lim,
                            bounds,
                        });
                        disturbance = o.disturbance_n;
                        o.i_q_ref_a
                    }
                }
            }
            // Zero force with motor damping: PD_m at F_r = 0.
            State::Stopping => bounds.clamp(-self.config.force.kp * f_k - kd * w) / n,
            // Pure motor damping (the force measurement may be the fault).
            State::Fault if self.damping => -kd * w / n,
            _ => 0.0,
        };
        self.i_q_ref_a = fastmath::clamp_sym(i, lim);
        self.t.i_q_ref_a = self.i_q_ref_a;
        self.t.force_ref_n = force_ref;
        self.t.disturbance_n = disturbance;
    }

    fn publish(&mut self, now: Instant) {
        let r = self.config.rates;
        if let Some(divider) = r.force_loop_hz.checked_div(r.telemetry_hz) {
            let divider = divider.max(1);
            self.telemetry_tick += 1;
            if self.telemetry_tick >= divider {
                self.telemetry_tick = 0;
                self.send_telemetry();
            }
        }
        if r.heartbeat_hz > 0 && now.micros >= self.next_heartbeat_us {
            self.send_heartbeat(now);
        }
        self.t.tx_dropped = self.tx.dropped().saturating_add(self.encode_failures);
    }

    fn send_telemetry(&mut self) {
        self.t.sequence = self.t.sequence.wrapping_add(1);
        let snap = self.wire_snapshot();
        if self.config.rates.telemetry_fd {
            self.send(&Message::TelemetryFd(snap), true);
        } else {
            let msg = Message::Telemetry(WireTelemetry::from_snapshot(&snap, self.telemetry_index));
            self.telemetry_index = self.telemetry_index.wrapping_add(1);
            self.send(&msg, true);
        }
    }

    fn send_heartbeat(&mut self, now: Instant) {
        let hz = self.config.rates.heartbeat_hz.max(1) as u64;
        self.next_heartbeat_us = now.micros + 1_000_000 / hz;
        let msg = Message::Heartbeat {
            status: self.status(),
            uptime_ms: (now.micros / 1000) as u32,
            instance: self.instance,
        };
        self.tx.push(msg, false);
    }

    fn send_ack(&mut self, id: u8, status: ParamStatus, value: f32) {
        // NaN cannot be encoded as a physical field; a refused NaN is echoed as 0.
        let value = fastmath::finite_or(value, 0.0);
        self.send(&Message::ParamAck { id, status, value }, false);
    }

    fn send(&mut self, msg: &Message, droppable: bool) {
        self.tx.push(*msg, droppable);
    }
}

#[cfg(test)]
mod tests;
