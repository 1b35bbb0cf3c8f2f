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
//! `VersionReply` and `BusStats` to a `VersionQuery`.
//!
//! [`Node::telemetry`] is a read-only snapshot of everything the node knows, for tests and the
//! simulator.
//!
//! # Layout
//!
//! One module per job, each an `impl Node` block over the fields below:
//! - [`dispatch`]: frames in, decoded into commands, parameter requests and node management;
//! - [`params`]: the protocol's parameters on the [`Config`], and applying a new configuration;
//! - [`supervision`]: the state machine, the command watchdog, the fault checks and the
//!   thermal observer;
//! - [`commission`]: the commissioning run's state, current step and status frames;
//! - [`measure`]: samples to physical quantities (force, positions, velocities);
//! - [`control`]: the protocol-free controller, which steps on those quantities and knows no
//!   frames, and the current step;
//! - [`publish`]: telemetry, heartbeats, faults and acknowledgements out, through [`tx`];
//! - `update` (feature `update`): the update messages, handed to `crate::update::Updater`,
//!   and its flash jobs.
//!
//! Configuration apart from state (as in quartiq's idsp): what derives from the [`Config`]
//! (gains, limits, filter coefficients, the observer's design) is rebuilt from it on every
//! change; the current offsets, the thermal estimate, the selected force controller and the
//! integrators live in a state that no configuration change or fault clear rebuilds.

pub mod commission;
pub mod control;
pub mod dispatch;
pub mod measure;
pub mod params;
pub mod publish;
pub mod supervision;
pub mod tx;
#[cfg(feature = "update")]
pub mod update;

use crate::commission::{CommissionResult, Commissioner};
use crate::config::Config;
use crate::foc::{CurrentController, FocOutput};
use crate::force::ForceState;
use crate::io::{ForceSample, Instant};
use crate::modes::Setpoint;
use crate::safety::state::State;
use crate::safety::watchdog::Watchdog;
use crate::safety::ActiveShort;
use crate::sensing::calibration::{CalibrationError, StiffnessCalibration, StiffnessFit};
use crate::sensing::checks::IndexCheck;
use crate::thermal::ThermalObserver;
#[cfg(feature = "update")]
use crate::update::Updater;
use control::ControlConfig;
use measure::Measurement;
use supervision::Checks;
use tx::TxQueue;
use vlca_protocol::e2e::COUNTER_SLOTS;
use vlca_protocol::{
    CanFrame, ControlMode, FaultCode, ForceController, FwVersion, NodeId, NodeState, ParamId,
    ParamStatus,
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
    pub controller: ForceController,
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
    /// Joint velocity from the motor encoder and the elastomer's deflection rate,
    /// `(ω_m / N_m - ẋ_r) / r(q)`, through the same low-pass as [`Self::joint_vel_rad_s`], rad/s.
    /// What telemetry reports: the motor encoder's counts are about 19 times finer at the joint
    /// than the joint encoder's, so a host's derivative term sees far less quantisation noise.
    /// The encoder-derived velocity stays for the motor-encoder consistency check, which must
    /// compare two independent measurements.
    pub joint_vel_fused_rad_s: f32,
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
    /// The bridge is in the active short (all low sides on; `bridge_enabled` is false): the
    /// over-voltage reaction at speed.
    pub active_short: bool,
    /// This current step's q reference would have regenerated (`i_q ω_m < 0`) and was scaled
    /// down, because the bus is inside the ramp below the braking threshold, or replaced by
    /// zero, because it is above.
    pub regen_limited: bool,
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
    /// Frames refused: by the decoder (including the end-to-end check), or by the sequence
    /// check of a CAN FD setpoint (a repeated or stale counter).
    pub rx_errors: u32,
    /// CAN FD setpoints refused for their counter (repeated or behind the last accepted one);
    /// also counted in [`Self::rx_errors`].
    pub setpoints_refused: u32,
    /// CAN FD setpoint frames missing between accepted ones, by their counters' jumps.
    pub setpoints_lost: u32,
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
            controller: ForceController::PdMDob,
            force_n: 0.0,
            force_ref_n: 0.0,
            disturbance_n: 0.0,
            deflection_m: 0.0,
            load_cell_n: 0.0,
            motor_pos_rad: 0.0,
            motor_vel_rad_s: 0.0,
            joint_pos_rad: 0.0,
            joint_vel_rad_s: 0.0,
            joint_vel_fused_rad_s: 0.0,
            moment_arm_m: 0.0,
            i_q_ref_a: 0.0,
            i_q_a: 0.0,
            i_d_a: 0.0,
            duties: [0.0; 3],
            bridge_enabled: false,
            active_short: false,
            regen_limited: false,
            bus_v: 0.0,
            winding_temp_c: 0.0,
            housing_temp_c: 0.0,
            current_limit_a: 0.0,
            time_to_derate_s: f32::INFINITY,
            command_age_s: f32::INFINITY,
            sequence: 0,
            rx_errors: 0,
            setpoints_refused: 0,
            setpoints_lost: 0,
            tx_dropped: 0,
            uptime_us: 0,
        }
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
        State::Commissioning => NodeState::Commissioning,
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

/// What derives from the configuration: rebuilt whole from it on every change, live or not.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Derived {
    /// The electrical and load-cell checks (their persistence counts restart with new limits).
    /// First: the current loop reads the electrical ones.
    checks: Checks,
    /// The controller's gains, limits, filter coefficients and observer design.
    control: ControlConfig,
}

impl Derived {
    fn new(c: &Config) -> Self {
        Self {
            control: ControlConfig::new(c),
            checks: Checks::new(c),
        }
    }
}

/// What no configuration change or fault clear rebuilds: the current controller's integrators
/// and measured offsets, the force controllers' selection and state, and the thermal estimate.
/// A configuration change re-derives only their parameters (`configure`, `retune`).
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Kept {
    /// First: the current loop's.
    foc: CurrentController,
    force: ForceState,
    thermal: ThermalObserver,
    /// The over-voltage's active short: a physical state (the rotor is still turning), so no
    /// configuration change or fault clear ends it; only the motor slowing down does.
    short: ActiveShort,
}

impl Kept {
    fn new(c: &Config) -> Self {
        Self {
            foc: CurrentController::new(c),
            force: ForceState::new(c.force.controller),
            thermal: ThermalObserver::new(c),
            short: ActiveShort::new(c),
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
///
/// `repr(C)` keeps the declared field order as the layout: the current loop's fields come
/// first, within the Cortex-M4's short load/store offsets (`VLDR` reaches 1020 bytes), so the
/// 20 kHz step needs no address arithmetic to reach them.
#[derive(Clone, Debug)]
#[repr(C)]
pub struct Node {
    // The current loop's fields.
    state: State,
    damping: bool,
    /// The current step has more to do than current control: a commissioning run, or the Hall
    /// start. One flag, so that the normal step pays one test for both.
    slow_current: bool,
    i_q_ref_a: f32,
    i2_sum: f32,
    i2_count: u32,
    last_foc: FocOutput,
    /// Never rebuilt.
    kept: Kept,
    /// Rebuilt from `config` on every change.
    derived: Derived,
    t: NodeTelemetry,
    // The force loop's and the frames' fields.
    current_limit_a: f32,
    fault: FaultCode,
    sensors_seen: bool,
    bus_ok: bool,
    thermal_tick: u32,
    stop_until_us: u64,
    watchdog: Watchdog,
    setpoint: Setpoint,
    last_command_us: Option<u64>,
    /// The counter of the last accepted CAN FD setpoint of each kind
    /// ([`vlca_protocol::e2e::counter_slot`]) in this enabled period; `None`: none yet.
    e2e_counters: [Option<u8>; COUNTER_SLOTS],
    /// The measurement chain: rebuilt by a change that is refused while enabled, and by a clear.
    measure: Measurement,
    /// The motor encoder's index check: not rebuilt by a clear, so that a slip still counts
    /// after one; re-referenced with the commutation offset (a configuration change with the
    /// bridge off, which a commissioning run makes, or a Hall edge).
    index: IndexCheck,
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
    config: Config,
    node_id: NodeId,
    /// Commissioning: the run in progress (after its current offsets), whether the offsets are
    /// still being measured, the last run's results, and when the next status frame is due.
    commissioner: Option<Commissioner>,
    commission_offsets: bool,
    commission_result: Option<CommissionResult>,
    next_commission_status_us: u64,
    /// This power cycle found the rotor's electrical angle (a commissioning run, or a Hall
    /// edge): what an incremental encoder needs before an enable.
    angle_known: bool,
    /// The Hall sector gave the angle to ±30°: enough to enable.
    angle_coarse: bool,
    /// The Hall sector of the last current step, and how many steps in a row were impossible.
    hall_sector: u8,
    hall_invalid: u32,
    /// The Hall sensors still have to give this power cycle's rotor angle (see
    /// [`commission`]): the current step follows them until the first edge.
    hall_tracking: bool,
    /// Firmware update over the bus (`crate::update`): last, away from the loops' fields.
    #[cfg(feature = "update")]
    update: Updater,
}

#[cfg(not(feature = "update"))]
impl Node {
    /// Without the update logic no session is ever open.
    pub(super) fn refused_by_update(&mut self, _enable: bool) -> bool {
        false
    }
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
        let derived = Derived::new(&working);
        let mut n = Self {
            config: working,
            node_id,
            derived,
            kept: Kept::new(&working),
            measure: Measurement::new(&working),
            index: IndexCheck::new(&working),
            state: State::Disabled,
            fault: FaultCode::None,
            damping: false,
            stop_until_us: 0,
            watchdog: Watchdog::new(working.safety.watchdog_timeout_ms),
            setpoint: Setpoint::Idle,
            last_command_us: None,
            e2e_counters: [None; COUNTER_SLOTS],
            i_q_ref_a: 0.0,
            current_limit_a: working.current.i_max_a,
            last_foc: FocOutput::default(),
            i2_sum: 0.0,
            i2_count: 0,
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
            commissioner: None,
            commission_offsets: false,
            commission_result: None,
            next_commission_status_us: 0,
            angle_known: false,
            angle_coarse: false,
            hall_sector: 0,
            hall_invalid: 0,
            hall_tracking: false,
            slow_current: false,
            t: NodeTelemetry {
                controller: working.force.controller,
                current_limit_a: working.current.i_max_a,
                ..NodeTelemetry::default()
            },
            #[cfg(feature = "update")]
            update: Updater::new(),
        };
        n.update_hall_tracking();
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

    /// What the thermal observer does with the motor thermistor (docs/firmware.md, "Thermal").
    pub fn motor_ntc_status(&self) -> crate::thermal::NtcStatus {
        self.kept.thermal.ntc_status()
    }

    /// The read-only telemetry snapshot (every field of the wire telemetry and more).
    pub fn telemetry(&self) -> &NodeTelemetry {
        &self.t
    }

    /// True once a `ParamSave` with the right key was accepted; the board persists
    /// [`Node::config`] and calls this to clear the request.
    pub fn take_save_request(&mut self) -> bool {
        core::mem::replace(&mut self.save_requested, false)
    }

    /// The results of the last successful commissioning run since boot.
    pub fn commission_result(&self) -> Option<&CommissionResult> {
        self.commission_result.as_ref()
    }

    /// The step and progress of the commissioning run in progress.
    pub fn commission_progress(&self) -> Option<(vlca_protocol::CommissionStep, u8)> {
        match (self.state, self.commissioner.as_ref()) {
            (State::Commissioning, _) if self.commission_offsets => {
                Some((vlca_protocol::CommissionStep::Offsets, 0))
            }
            (State::Commissioning, Some(c)) => Some(c.progress()),
            _ => None,
        }
    }

    /// True when the rotor's electrical angle is known: an absolute encoder, or an incremental
    /// one whose offset this power cycle measured.
    pub fn rotor_angle_known(&self) -> bool {
        !self.config.motor.encoder_incremental || self.angle_known || self.angle_coarse
    }

    /// The last motor-encoder index's phase error against this power cycle's first index,
    /// counts (0 before the second index): a `MotorEncoderCounts` fault's slip, which its
    /// `Fault` frame carries as the detail.
    pub fn index_slip_counts(&self) -> i32 {
        self.index.slip_counts()
    }

    /// The rotor angle came from a commissioning run or a Hall edge this power cycle (not only
    /// from a Hall sector's centre).
    pub fn rotor_angle_exact(&self) -> bool {
        !self.config.motor.encoder_incremental || self.angle_known
    }

    /// Switches the force controller (bumpless).
    pub fn select_controller(&mut self, controller: ForceController) {
        self.kept
            .force
            .select(&self.derived.control.force, controller, self.t.force_n);
        self.t.controller = controller;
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

    /// Force/position-loop step: sensors in; updates the q-axis current reference.
    pub fn force_step(&mut self, now: Instant, sample: &ForceSample) {
        self.t.uptime_us = now.micros;
        self.measure(now, sample);
        self.supervise(now, sample);
        self.control();
        self.publish(now);
    }
}

#[cfg(test)]
mod tests;
