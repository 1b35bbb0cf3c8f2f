//! Node-level tests: state machine through frames, every fault with its frame, watchdog timing,
//! parameters, telemetry, and a closed force loop on a dq motor + drivetrain + elastomer model.

use super::*;
use crate::fastmath;
use crate::io::{CurrentSample, PhaseDuties};
use crate::sensing::checks::INDEX_TOLERANCE_COUNTS;
use proptest::prelude::*;
use std::vec::Vec;
use vlca_protocol::{
    decode, encode, ForceController as WireController, Message, NmtCommand, NodeStatus,
    TelemetrySnapshot, PARAM_ACK_SAVE_ID, PARAM_SAVE_KEY, PROTOCOL_HASH,
};

const ME: u8 = 1;

fn me() -> NodeId {
    NodeId::actuator(ME).unwrap()
}

fn host_frame(msg: &Message) -> CanFrame {
    let node = match msg {
        Message::EmergencyStop
        | Message::GroupSetpoint { .. }
        | Message::GroupSetpointFd { .. } => NodeId::BROADCAST,
        _ => me(),
    };
    // The CAN FD setpoint forms go in FD frames, everything else classic.
    encode(node, msg, msg.kind().def().fd_only).unwrap()
}

fn good_force() -> ForceSample {
    ForceSample {
        bus_v: 48.0,
        housing_temp_c: 25.0,
        ..ForceSample::default()
    }
}

fn good_current() -> CurrentSample {
    CurrentSample {
        bus_v: 48.0,
        ..CurrentSample::default()
    }
}

/// Drives a node with fixed samples: 20 current steps then one force step per millisecond.
struct Rig {
    node: Node,
    t_us: u64,
    current: CurrentSample,
    force: ForceSample,
    out: Vec<Message>,
    last_duties: PhaseDuties,
}

impl Rig {
    fn new(c: Config) -> Self {
        Self {
            node: Node::new(c),
            t_us: 0,
            current: good_current(),
            force: good_force(),
            out: Vec::new(),
            last_duties: PhaseDuties::default(),
        }
    }

    fn now(&self) -> Instant {
        Instant::from_micros(self.t_us)
    }

    fn ms(&mut self, n: u32) {
        for _ in 0..n {
            for _ in 0..20 {
                self.t_us += 50;
                let (now, s) = (self.now(), self.current);
                self.last_duties = self.node.current_step(now, &s);
            }
            let (now, s) = (self.now(), self.force);
            self.node.force_step(now, &s);
            self.drain();
        }
    }

    fn send(&mut self, msg: &Message) {
        let f = host_frame(msg);
        let now = self.now();
        self.node.handle_frame(now, &f);
        self.drain();
    }

    fn drain(&mut self) {
        while let Some(f) = self.node.poll_tx() {
            let (node, msg) = decode(&f).unwrap();
            assert_eq!(node, me());
            self.out.push(msg);
        }
    }

    fn faults(&self) -> Vec<FaultCode> {
        self.out
            .iter()
            .filter_map(|m| match m {
                Message::Fault { code, .. } => Some(*code),
                _ => None,
            })
            .collect()
    }

    fn last_heartbeat(&self) -> Option<NodeStatus> {
        self.out.iter().rev().find_map(|m| match m {
            Message::Heartbeat { status, .. } => Some(*status),
            _ => None,
        })
    }

    fn acks(&self) -> Vec<(u8, ParamStatus, f32)> {
        self.out
            .iter()
            .filter_map(|m| match m {
                Message::ParamAck { id, status, value } => Some((*id, *status, *value)),
                _ => None,
            })
            .collect()
    }

    /// Boot, enable, stream a zero-current setpoint every ms for `ms`.
    fn enabled(c: Config) -> Self {
        let mut r = Self::new(c);
        r.ms(2);
        assert_eq!(r.node.state(), State::Ready);
        r.send(&Message::Nmt(NmtCommand::Enable));
        assert_eq!(r.node.state(), State::Calibrating);
        // 64 offset samples = 3.2 ms; a command right after keeps a short watchdog happy.
        r.ms(4);
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        assert_eq!(r.node.state(), State::Enabled);
        r
    }

    fn stream_ms(&mut self, n: u32, msg: &Message) {
        for _ in 0..n {
            self.send(msg);
            self.ms(1);
        }
    }
}

#[test]
fn boot_ready_enable_disable() {
    let mut r = Rig::new(Config::default());
    assert_eq!(r.node.state(), State::Disabled);
    let d = r
        .node
        .current_step(Instant::from_micros(1), &good_current());
    assert!(!d.enabled);
    r.ms(1);
    assert_eq!(r.node.state(), State::Ready);
    assert_eq!(r.last_heartbeat().map(|s| s.state), Some(NodeState::Ready));
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(5);
    assert_eq!(r.node.state(), State::Enabled);
    assert!(r.last_duties.enabled);
    assert_eq!(
        r.last_heartbeat().map(|s| s.state),
        Some(NodeState::Enabled)
    );
    r.send(&Message::Nmt(NmtCommand::Disable));
    assert_eq!(r.node.state(), State::Stopping);
    r.ms(199);
    assert_eq!(r.node.state(), State::Stopping);
    r.ms(2);
    assert_eq!(
        r.node.state(),
        State::Ready,
        "stop done -> disabled -> ready"
    );
    assert!(!r.last_duties.enabled);
    assert!(r.faults().is_empty());
}

#[test]
fn under_voltage_keeps_a_disabled_node_disabled_without_faulting() {
    let mut r = Rig::new(Config::default());
    r.current.bus_v = 5.0;
    r.force.bus_v = 5.0;
    r.ms(20);
    assert_eq!(r.node.state(), State::Disabled);
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.state(), State::Disabled);
    assert!(r.faults().is_empty());
    r.current.bus_v = 48.0;
    r.force.bus_v = 48.0;
    r.ms(1);
    assert_eq!(r.node.state(), State::Ready);
}

#[test]
fn watchdog_stops_with_damping_then_disables_on_time() {
    let mut c = Config::default();
    c.safety.watchdog_timeout_ms = 20;
    let mut r = Rig::enabled(c);
    let cmd = Message::CurrentSetpoint { i_q_a: 1.0 };
    r.stream_ms(30, &cmd);
    assert_eq!(r.node.state(), State::Enabled);
    let t_last = r.t_us;
    // Silence: expiry at the first force step more than 20 ms after the last command.
    let mut expired_at = None;
    for _ in 0..40 {
        r.ms(1);
        if r.node.state() == State::Stopping && expired_at.is_none() {
            expired_at = Some(r.t_us - t_last);
        }
    }
    let dt = expired_at.unwrap();
    assert!((20_000..=22_000).contains(&dt), "expired after {dt} us");
    assert_eq!(r.faults(), std::vec![FaultCode::CommandTimeout]);
    assert_eq!(r.node.telemetry().fault, FaultCode::CommandTimeout);
    // Motor damping while stopping: a spinning motor gets an opposing current.
    r.force.motor_counts = r.force.motor_counts.wrapping_add(0);
    assert!(r.last_duties.enabled);
    r.ms(200);
    assert!(matches!(r.node.state(), State::Disabled | State::Ready));
    assert!(!r.last_duties.enabled);
    // Commands after the stop do not re-enable.
    r.stream_ms(5, &cmd);
    assert!(!r.last_duties.enabled);
    // A new enable clears the stop reason.
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(5);
    assert_eq!(r.node.state(), State::Enabled);
    assert_eq!(r.node.fault(), FaultCode::None);
}

#[test]
fn stopping_damps_motor_velocity() {
    let mut r = Rig::enabled(Config::default());
    r.send(&Message::Nmt(NmtCommand::Disable));
    // Motor turning at +100 counts/ms = 306.8 rad/s.
    for _ in 0..20 {
        r.force.motor_counts += 50;
        r.ms(1);
    }
    let t = r.node.telemetry();
    assert!(t.motor_vel_rad_s > 145.0, "{}", t.motor_vel_rad_s);
    let want = -15.0 * t.motor_vel_rad_s / r.node.config().force_per_amp();
    assert!(
        (t.i_q_ref_a - want).abs() < 0.05,
        "{} vs {want}",
        t.i_q_ref_a
    );
}

/// Raises one fault in a running node and checks frame, heartbeat, bridge, and the clear.
fn check_fault(
    code: FaultCode,
    cfg: Config,
    inject: impl Fn(&mut Rig),
    restore: impl Fn(&mut Rig),
) {
    let mut r = Rig::enabled(cfg);
    r.stream_ms(3, &Message::CurrentSetpoint { i_q_a: 0.0 });
    inject(&mut r);
    r.drain();
    let mut n = 0;
    while r.node.state() != State::Fault && n < 3000 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        r.ms(1);
        n += 1;
    }
    assert_eq!(r.node.state(), State::Fault, "{code:?} not raised");
    assert_eq!(
        r.faults().first(),
        Some(&code),
        "{code:?} {:?} {:?}",
        r.node.fault(),
        r.out.iter().rev().take(3).collect::<Vec<_>>()
    );
    assert_eq!(r.node.fault(), code);
    assert_eq!(r.last_heartbeat().map(|s| s.fault), Some(code));
    assert_eq!(r.last_heartbeat().map(|s| s.state), Some(NodeState::Fault));
    r.ms(250);
    assert!(!r.last_duties.enabled, "{code:?}: bridge must be off");
    // Enable is refused in fault.
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(2);
    assert_eq!(r.node.state(), State::Fault);
    restore(&mut r);
    r.send(&Message::Nmt(NmtCommand::ClearFaults));
    r.ms(3);
    assert_eq!(r.node.state(), State::Ready, "{code:?}: clear");
    assert_eq!(r.node.fault(), FaultCode::None);
}

#[test]
fn every_fault_is_detected_reported_and_clearable() {
    let d = Config::default;
    check_fault(
        FaultCode::OverCurrent,
        d(),
        |r| r.current.i_a_a = 45.0,
        |r| r.current.i_a_a = 0.0,
    );
    check_fault(
        FaultCode::BusOverVoltage,
        d(),
        |r| r.current.bus_v = 60.0,
        |r| r.current.bus_v = 48.0,
    );
    check_fault(
        FaultCode::BusUnderVoltage,
        d(),
        |r| r.current.bus_v = 15.0,
        |r| r.current.bus_v = 48.0,
    );
    check_fault(
        FaultCode::NonFiniteMeasurement,
        d(),
        |r| r.current.i_b_a = f32::NAN,
        |r| r.current.i_b_a = 0.0,
    );
    check_fault(
        FaultCode::NonFiniteMeasurement,
        d(),
        |r| r.force.load_cell_n = f32::INFINITY,
        |r| r.force.load_cell_n = 0.0,
    );
    check_fault(
        FaultCode::DeflectionSensorRange,
        d(),
        |r| r.force.deflection_abs_counts = 2500,
        |r| r.force.deflection_abs_counts = 0,
    );
    check_fault(
        FaultCode::DeflectionSensorDisagree,
        d(),
        |r| r.force.deflection_quad_counts = 5000,
        |r| r.force.deflection_quad_counts = 0,
    );
    check_fault(
        FaultCode::LoadCellDisagree,
        d(),
        |r| r.force.load_cell_n = 2000.0,
        |r| r.force.load_cell_n = 0.0,
    );
    check_fault(
        FaultCode::JointEncoderRange,
        d(),
        |r| r.force.joint_abs_counts = 8192 + 600,
        |r| r.force.joint_abs_counts = 0,
    );
    check_fault(
        FaultCode::MotorEncoderLost,
        d(),
        |r| r.force.motor_counts = r.force.motor_counts.wrapping_add(1_000),
        |_| {},
    );
    check_fault(
        FaultCode::MotorEncoderCounts,
        d(),
        |r| {
            // The reference index, then one a revolution on with 20 counts gained (every
            // later force step repeats it: still 20 off).
            r.force.motor_index_counts = Some(100);
            r.ms(1);
            r.force.motor_index_counts = Some(100 + 2048 + 20);
        },
        |r| r.force.motor_index_counts = None,
    );
    check_fault(
        FaultCode::HousingOverTemp,
        d(),
        |r| r.force.housing_temp_c = 120.0,
        |r| r.force.housing_temp_c = 25.0,
    );
    let mut hot = Config::default();
    hot.thermal.soft_limit_c = 30.0;
    hot.thermal.hard_limit_c = 35.0;
    check_fault(
        FaultCode::WindingOverTemp,
        hot,
        |r| {
            // 20 A in phase a: |i_dq| = 20 A, about 300 W of copper loss.
            r.current.i_a_a = 20.0;
            r.current.i_b_a = -10.0;
            r.current.i_c_a = -10.0;
        },
        |r| {
            r.current = good_current();
        },
    );
    check_fault(
        FaultCode::BusOff,
        d(),
        |r| {
            let now = r.now();
            r.node.report_fault(now, FaultCode::BusOff);
        },
        |_| {},
    );
    check_fault(
        FaultCode::EmergencyStop,
        d(),
        |r| r.send(&Message::EmergencyStop),
        |_| {},
    );
    check_fault(
        FaultCode::DuplicateNodeId,
        d(),
        |r| {
            let imposter = encode(
                me(),
                &Message::Heartbeat {
                    status: NodeStatus::default(),
                    bench: false,
                    uptime_ms: 123_456,
                    instance: 0,
                },
                false,
            )
            .unwrap();
            let now = r.now();
            r.node.handle_frame(now, &imposter);
        },
        |_| {},
    );
    check_fault(
        FaultCode::NonFiniteSetpoint,
        d(),
        |r| {
            let now = r.now();
            r.node.command(
                now,
                Setpoint::Force {
                    force_n: f32::NAN,
                    feed_forward_n: 0.0,
                },
            );
        },
        |_| {},
    );
}

#[test]
fn offset_calibration_failure_faults_at_enable() {
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.current.i_c_a = 3.0;
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(5);
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.faults(), std::vec![FaultCode::CurrentOffsetCalibration]);
}

#[test]
fn offsets_are_measured_and_removed() {
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.current.i_a_a = 0.4;
    r.current.i_b_a = -0.3;
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(5);
    assert_eq!(r.node.state(), State::Enabled);
    assert!((r.node.read_param(ParamId::CurrentOffsetA) - 0.4).abs() < 1e-5);
    assert!((r.node.read_param(ParamId::CurrentOffsetB) + 0.3).abs() < 1e-5);
    r.stream_ms(2, &Message::CurrentSetpoint { i_q_a: 0.0 });
    let t = r.node.telemetry();
    assert!(t.i_d_a.abs() < 1e-4 && t.i_q_a.abs() < 1e-4);
}

#[test]
fn invalid_config_boots_into_fault() {
    let mut c = Config::default();
    c.force.kp = f32::NAN;
    let mut r = Rig::new(c);
    r.drain();
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.faults(), std::vec![FaultCode::ConfigInvalid]);
    r.ms(3);
    assert!(!r.last_duties.enabled);
}

#[test]
fn parameters_are_acknowledged_with_the_rules() {
    let mut r = Rig::enabled(Config::default());
    r.send(&Message::ParamWrite {
        id: ParamId::ForceKp.number(),
        value: 3.0,
    });
    r.send(&Message::ParamWrite {
        id: ParamId::StiffnessNPerM.number(),
        value: 5.0e6,
    });
    r.send(&Message::ParamWrite {
        id: ParamId::CurrentLimitA.number(),
        value: 35.0,
    });
    r.send(&Message::ParamWrite {
        id: ParamId::CurrentLimitA.number(),
        value: 20.0,
    });
    r.send(&Message::ParamWrite {
        id: ParamId::ForceKp.number(),
        value: f32::NAN,
    });
    r.send(&Message::ParamRead { id: 200 });
    r.send(&Message::ParamRead {
        id: ParamId::ForceKp.number(),
    });
    r.send(&Message::ParamSave { key: 1 });
    r.send(&Message::ParamSave {
        key: PARAM_SAVE_KEY,
    });
    let acks = r.acks();
    use ParamStatus::*;
    let want = [
        (1, Accepted, 3.0),
        (16, NotWhileEnabled, 5.0e6),
        (12, NotWhileEnabled, 35.0),
        (12, Accepted, 20.0),
        (1, OutOfRange, 0.0),
        (200, UnknownId, 0.0),
        (1, Accepted, 3.0),
        (PARAM_ACK_SAVE_ID, NotWhileEnabled, 0.0),
        (PARAM_ACK_SAVE_ID, NotWhileEnabled, 0.0),
    ];
    assert_eq!(acks.len(), want.len());
    for (got, want) in acks.iter().zip(want.iter()) {
        assert_eq!((got.0, got.1), (want.0, want.1));
        assert!(
            (got.2 - want.2).abs() <= 1e-3 * want.2.abs().max(1.0),
            "{got:?} vs {want:?}"
        );
    }
    assert!(!r.node.take_save_request(), "no save while enabled");
    assert_eq!(r.node.config().force.kp, 3.0);
    assert_eq!(r.node.config().current.i_max_a, 20.0);
    // Disabled, the save (with the key only) and the stiffness are accepted; a cross-check
    // failure is refused.
    r.send(&Message::Nmt(NmtCommand::Disable));
    r.ms(250);
    let before = r.acks().len();
    r.send(&Message::ParamSave { key: 1 });
    r.send(&Message::ParamSave {
        key: PARAM_SAVE_KEY,
    });
    let acks = r.acks();
    assert_eq!(
        acks.get(before).map(|a| (a.0, a.1)),
        Some((PARAM_ACK_SAVE_ID, Locked))
    );
    assert_eq!(
        acks.get(before + 1).map(|a| (a.0, a.1)),
        Some((PARAM_ACK_SAVE_ID, Accepted))
    );
    assert!(r.node.take_save_request());
    assert!(!r.node.take_save_request());
    let before = r.acks().len();
    r.send(&Message::ParamWrite {
        id: ParamId::StiffnessNPerM.number(),
        value: 5.0e6,
    });
    r.send(&Message::ParamWrite {
        id: ParamId::ThermalSoftLimitC.number(),
        value: 152.0,
    });
    let acks = r.acks();
    assert_eq!(acks.get(before).map(|a| a.1), Some(Accepted));
    assert_eq!(
        acks.get(before + 1).map(|a| a.1),
        Some(OutOfRange),
        "soft above hard"
    );
    assert_eq!(r.node.config().elastomer.stiffness_n_per_m, 5.0e6);
}

#[test]
fn telemetry_every_force_step_and_heartbeat_at_10_hz() {
    let mut r = Rig::new(Config::default());
    r.ms(1000);
    let tel = r
        .out
        .iter()
        .filter(|m| matches!(m, Message::Telemetry(_)))
        .count();
    let hb = r
        .out
        .iter()
        .filter(|m| matches!(m, Message::Heartbeat { .. }))
        .count();
    assert_eq!(tel, 1000);
    // 10 periodic heartbeats plus the one on the disabled -> ready transition.
    assert!((10..=12).contains(&hb), "{hb}");
    assert_eq!(r.node.telemetry().sequence, 1000);
    // FD framing: one TelemetryFd per step.
    let mut c = Config::default();
    c.rates.telemetry_fd = true;
    c.rates.telemetry_hz = 500;
    let mut r = Rig::new(c);
    r.ms(100);
    let fd = r
        .out
        .iter()
        .filter(|m| matches!(m, Message::TelemetryFd(_)))
        .count();
    assert_eq!(fd, 50);
}

#[test]
fn own_echoed_frames_are_not_a_duplicate_id_but_foreign_telemetry_is() {
    let mut r = Rig::new(Config::default());
    let mut echoed = 0;
    for _ in 0..20 {
        // Echo everything back, as a bus in loopback would (`Rig::ms` would drain the frames).
        for f in step_ms_raw(&mut r.node, &mut r.t_us) {
            let now = r.now();
            r.node.handle_frame(now, &f);
            echoed += 1;
        }
    }
    assert!(echoed >= 20, "{echoed}");
    assert_eq!(r.node.state(), State::Ready);
    let foreign = encode(
        me(),
        &Message::Telemetry(vlca_protocol::Telemetry::from_snapshot(
            &TelemetrySnapshot {
                force_n: 1234.0,
                ..TelemetrySnapshot::default()
            },
            1,
        )),
        false,
    )
    .unwrap();
    let now = r.now();
    r.node.handle_frame(now, &foreign);
    assert_eq!(r.node.fault(), FaultCode::DuplicateNodeId);
}

/// Steps one node like `Rig::ms` (20 current steps, then a force step, per ms) and returns
/// the raw frames it sent.
fn step_ms_raw(node: &mut Node, t_us: &mut u64) -> Vec<CanFrame> {
    for _ in 0..20 {
        *t_us += 50;
        node.current_step(Instant::from_micros(*t_us), &good_current());
    }
    node.force_step(Instant::from_micros(*t_us), &good_force());
    let mut out = Vec::new();
    while let Some(f) = node.poll_tx() {
        out.push(f);
    }
    out
}

/// Two nodes with the same node id on one loopback bus, stepped in the same microsecond with
/// the same samples: every frame reaches both (the sender's own echo included).
struct SameIdPair {
    nodes: [Node; 2],
    t_us: u64,
    /// Heartbeat frames seen, as (sender, frame).
    heartbeats: Vec<(usize, CanFrame)>,
}

impl SameIdPair {
    fn new(instances: [u16; 2]) -> Self {
        let mut nodes = [Node::new(Config::default()), Node::new(Config::default())];
        for (n, i) in nodes.iter_mut().zip(instances) {
            n.set_instance_id(i);
        }
        Self {
            nodes,
            t_us: 0,
            heartbeats: Vec::new(),
        }
    }

    fn now(&self) -> Instant {
        Instant::from_micros(self.t_us)
    }

    fn deliver(&mut self, frames: &[(usize, CanFrame)]) {
        let now = self.now();
        for (from, f) in frames {
            if matches!(decode(f), Ok((_, Message::Heartbeat { .. }))) {
                self.heartbeats.push((*from, *f));
            }
            for n in self.nodes.iter_mut() {
                n.handle_frame(now, f);
            }
        }
    }

    fn ms(&mut self) {
        let mut frames = Vec::new();
        for (i, n) in self.nodes.iter_mut().enumerate() {
            let mut t = self.t_us;
            frames.extend(step_ms_raw(n, &mut t).into_iter().map(|f| (i, f)));
        }
        self.t_us += 1000;
        self.deliver(&frames);
    }

    /// A host frame to both nodes in the same microsecond; their answers go on the bus.
    /// Returns the faults right after the frame, before the answers are delivered.
    fn host(&mut self, msg: &Message) -> [FaultCode; 2] {
        let f = host_frame(msg);
        let now = self.now();
        let mut frames = Vec::new();
        for (i, n) in self.nodes.iter_mut().enumerate() {
            n.handle_frame(now, &f);
            while let Some(out) = n.poll_tx() {
                frames.push((i, out));
            }
        }
        let after = self.faults();
        self.deliver(&frames);
        after
    }

    fn faults(&self) -> [FaultCode; 2] {
        [self.nodes[0].fault(), self.nodes[1].fault()]
    }
}

#[test]
fn instance_nonce_from_uid_is_never_zero_and_spreads() {
    let uid = [
        0x30u8, 0x00, 0x2f, 0x00, 0x12, 0x51, 0x33, 0x30, 0x37, 0x39, 0x33, 0x32,
    ];
    let a = instance_id_from_uid(&uid);
    let mut other = uid;
    other[11] ^= 1;
    assert_ne!(a, 0);
    assert_ne!(a, instance_id_from_uid(&other));
    // FNV-1a 32 of "" is 0x811c9dc5: folded 0x811c ^ 0x9dc5.
    assert_eq!(instance_id_from_uid(&[]), 0x811c ^ 0x9dc5);
    // 4096 consecutive ids: none 0, and the 16-bit values barely collide (birthday bound for
    // 4096 draws of 65535 values: about 128 expected pairs).
    let mut seen: Vec<u16> = (0u32..4096)
        .map(|i| instance_id_from_uid(&i.to_le_bytes()))
        .collect();
    assert!(seen.iter().all(|&v| v != 0));
    seen.sort_unstable();
    seen.dedup();
    assert!(seen.len() > 4096 - 256, "{}", seen.len());
}

#[test]
fn same_id_different_instance_is_a_duplicate_even_when_bit_identical_otherwise() {
    let mut p = SameIdPair::new([0x1111, 0x2222]);
    // Both boot in the same microsecond with the same samples: their heartbeats differ only in
    // the instance bytes (6..8).
    p.ms();
    let hb: Vec<_> = p.heartbeats.iter().map(|(_, f)| *f).collect();
    assert_eq!(hb.len(), 2, "one boot heartbeat each");
    assert_eq!(hb[0].data()[..6], hb[1].data()[..6]);
    assert_ne!(hb[0].data()[6..], hb[1].data()[6..]);
    assert_eq!(p.faults(), [FaultCode::DuplicateNodeId; 2]);
    // The control: without nonces (both unset) the same run cannot tell the two apart; that is
    // why the nonce exists.
    let mut q = SameIdPair::new([0, 0]);
    for _ in 0..1500 {
        q.ms();
    }
    assert!(q.heartbeats.len() >= 20);
    assert_eq!(q.faults(), [FaultCode::None; 2]);
}

#[test]
fn own_echoed_heartbeat_with_a_nonce_is_not_a_duplicate() {
    let mut node = Node::new(Config::default());
    node.set_instance_id(0xbeef);
    assert_eq!(node.instance_id(), 0xbeef);
    let mut t_us = 0;
    let mut heartbeats = 0;
    for _ in 0..2000 {
        // Echo everything back, as a bus in loopback would.
        for f in step_ms_raw(&mut node, &mut t_us) {
            if let Ok((_, Message::Heartbeat { instance, .. })) = decode(&f) {
                assert_eq!(instance, 0xbeef);
                heartbeats += 1;
            }
            node.handle_frame(Instant::from_micros(t_us), &f);
        }
    }
    assert!(heartbeats >= 20, "{heartbeats}");
    assert_eq!(node.fault(), FaultCode::None);
    assert_eq!(node.state(), State::Ready);
}

#[test]
fn after_a_clear_the_duplicate_is_detected_again_within_one_heartbeat_period() {
    let mut p = SameIdPair::new([0x1111, 0x2222]);
    p.ms();
    assert_eq!(p.faults(), [FaultCode::DuplicateNodeId; 2]);
    for _ in 0..300 {
        p.ms();
    }
    let period_ms = u64::from(1000 / Config::default().rates.heartbeat_hz.max(1));
    for round in 0..3 {
        // Both receive the clear in the same microsecond and act identically.
        let after_clear = p.host(&Message::Nmt(NmtCommand::ClearFaults));
        let t_clear = p.t_us;
        assert_eq!(
            after_clear,
            [FaultCode::None; 2],
            "round {round}: clear works"
        );
        let mut refault = [None; 2];
        for _ in 0..=period_ms {
            for (i, n) in p.nodes.iter().enumerate() {
                if refault[i].is_none()
                    && n.state() == State::Fault
                    && n.fault() == FaultCode::DuplicateNodeId
                {
                    refault[i] = Some(p.t_us - t_clear);
                }
            }
            if refault.iter().all(Option::is_some) {
                break;
            }
            p.ms();
        }
        assert!(
            refault
                .iter()
                .all(|r| r.is_some_and(|us| us <= period_ms * 1000)),
            "round {round}: {refault:?} (period {period_ms} ms)"
        );
        for _ in 0..500 {
            p.ms();
        }
    }
}

#[test]
fn stiffness_calibration_against_the_load_cell() {
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.node.start_stiffness_calibration();
    // A slow ±0.5 mm deflection sweep; the real elastomer is 5.0e6 N/m with a 30 N cell offset.
    for k in 0..2000 {
        let x = 0.5e-3 * (k as f32 * 0.005).sin();
        r.force.deflection_abs_counts = (x / 1e-6).round() as i32;
        r.force.deflection_quad_counts = (x / 1e-7).round() as i32;
        r.force.load_cell_n = 5.0e6 * x + 30.0;
        r.ms(1);
    }
    assert_eq!(r.node.state(), State::Ready, "{:?}", r.node.fault());
    let (fit, status) = r.node.finish_stiffness_calibration().unwrap();
    assert!(
        (fit.stiffness_n_per_m / 5.0e6 - 1.0).abs() < 0.01,
        "{fit:?}"
    );
    assert!((fit.offset_n - 30.0).abs() < 5.0, "{fit:?}");
    assert_eq!(status, ParamStatus::Accepted);
    assert_eq!(
        r.node.config().elastomer.stiffness_n_per_m,
        fit.stiffness_n_per_m
    );
    assert!(
        r.node.finish_stiffness_calibration().is_err(),
        "no run in progress"
    );
}

#[test]
fn version_query_and_controller_selection() {
    let mut r = Rig::new(Config::default());
    r.send(&Message::VersionQuery);
    assert!(r.out.iter().any(|m| matches!(
        m,
        Message::VersionReply { protocol_hash, firmware } if *protocol_hash == PROTOCOL_HASH && *firmware == FIRMWARE_VERSION
    )));
    assert_eq!(FIRMWARE_VERSION.to_string(), env!("CARGO_PKG_VERSION"));
    r.send(&Message::SelectController {
        controller: WireController::PidM,
    });
    assert_eq!(r.node.status().controller, WireController::PidM);
}

#[test]
fn group_setpoints_replace_the_primary_field() {
    let c = Config {
        group_id: 2,
        group_slot: 1,
        ..Config::default()
    };
    let mut r = Rig::enabled(c);
    r.send(&Message::ForceSetpoint {
        force_n: 100.0,
        ff_n: 5.0,
    });
    r.send(&Message::GroupSetpoint {
        group: 2,
        values: [0, 1200, 0, 0],
    });
    // Force scale 0.25 N/count.
    assert_eq!(
        r.node.setpoint,
        Setpoint::Force {
            force_n: 300.0,
            feed_forward_n: 5.0
        }
    );
    r.send(&Message::GroupSetpoint {
        group: 3,
        values: [0, 4000, 0, 0],
    });
    assert!(matches!(r.node.setpoint, Setpoint::Force { force_n, .. } if force_n == 300.0));
}

fn current_fd(i_q_a: f32, counter: u8) -> Message {
    Message::CurrentSetpointFd { i_q_a, counter }
}

/// The node's current setpoint in wire counts (2 mA), which compare exactly.
fn i_q_setpoint(r: &Rig) -> Option<i32> {
    match r.node.setpoint {
        Setpoint::Current { i_q_a } => Some(counts(i_q_a)),
        _ => None,
    }
}

fn counts(i_q_a: f32) -> i32 {
    (i_q_a / 0.002).round() as i32
}

#[test]
fn a_repeated_fd_setpoint_is_refused_and_does_not_feed_the_watchdog() {
    let mut c = Config::default();
    c.safety.watchdog_timeout_ms = 20;
    let mut r = Rig::enabled(c);
    for k in 0..10u8 {
        r.stream_ms(1, &current_fd(1.0, k));
    }
    assert_eq!(r.node.state(), State::Enabled);
    assert_eq!(r.node.telemetry().setpoints_refused, 0);
    let t_last = r.t_us;
    // A stuck host (or a looping gateway) repeats the last frame, once with another value
    // under the same counter: neither is followed, and the watchdog runs out on time.
    r.send(&current_fd(5.0, 9));
    assert_eq!(i_q_setpoint(&r), Some(counts(1.0)));
    let mut expired_at = None;
    for _ in 0..40 {
        r.stream_ms(1, &current_fd(1.0, 9));
        if r.node.state() == State::Stopping && expired_at.is_none() {
            expired_at = Some(r.t_us - t_last);
        }
    }
    let dt = expired_at.expect("the watchdog never expired on repeated frames");
    assert!((20_000..=22_000).contains(&dt), "expired after {dt} us");
    assert_eq!(r.faults(), std::vec![FaultCode::CommandTimeout]);
    assert_eq!(r.node.telemetry().fault, FaultCode::CommandTimeout);
    let t = r.node.telemetry();
    assert!(t.setpoints_refused >= 20, "{}", t.setpoints_refused);
    assert_eq!(t.rx_errors, t.setpoints_refused);
}

#[test]
fn a_skipped_fd_counter_is_accepted_and_counted_and_a_stale_one_refused() {
    let mut r = Rig::enabled(Config::default());
    for k in 0..3u8 {
        r.stream_ms(1, &current_fd(1.0, k));
    }
    // Counters 3, 4 and 5 lost on the bus.
    r.send(&current_fd(2.0, 6));
    assert_eq!(i_q_setpoint(&r), Some(counts(2.0)));
    assert_eq!(r.node.telemetry().setpoints_lost, 3);
    // A late frame (counter 4, behind 6) is refused.
    r.send(&current_fd(3.0, 4));
    assert_eq!(i_q_setpoint(&r), Some(counts(2.0)));
    assert_eq!(r.node.telemetry().setpoints_refused, 1);
    // The wrap is a plain step: 6 .. 255, 0, 1 all accepted.
    for k in 7..=257u32 {
        r.send(&current_fd(k as f32 * 0.01, k as u8));
        assert_eq!(
            i_q_setpoint(&r),
            Some(counts(k as f32 * 0.01)),
            "counter {k}"
        );
    }
    let t = r.node.telemetry();
    assert_eq!((t.setpoints_lost, t.setpoints_refused), (3, 1));
    // Each kind has its own sequence: a force setpoint with counter 1 is its kind's first.
    r.send(&Message::ForceSetpointFd {
        force_n: 50.0,
        ff_n: 0.0,
        counter: 1,
    });
    assert!(matches!(r.node.setpoint, Setpoint::Force { force_n, .. } if force_n == 50.0));
    // The bus statistics carry both counters.
    r.out.clear();
    r.send(&Message::VersionQuery);
    assert!(r.out.iter().any(|m| matches!(
        m,
        Message::BusStats {
            rx_errors: 1,
            setpoints_lost: 3,
            ..
        }
    )));
}

#[test]
fn the_first_fd_setpoint_after_an_enable_takes_any_counter() {
    let mut r = Rig::enabled(Config::default());
    for k in 100..110u8 {
        r.stream_ms(1, &current_fd(1.0, k));
    }
    r.send(&Message::Nmt(NmtCommand::Disable));
    r.ms(210);
    assert_eq!(r.node.state(), State::Ready);
    // Not enabled: taken whatever the counter (a new host session starts from 0).
    r.send(&current_fd(0.5, 0));
    assert_eq!(i_q_setpoint(&r), Some(counts(0.5)));
    r.send(&Message::Nmt(NmtCommand::Enable));
    r.ms(4);
    // Counter 50 is behind 109, but the first frame after the enable takes any counter ...
    r.send(&current_fd(1.5, 50));
    assert_eq!(r.node.state(), State::Enabled);
    assert_eq!(i_q_setpoint(&r), Some(counts(1.5)));
    // ... and starts the sequence: 50 again is a repetition, 51 the next.
    r.send(&current_fd(2.5, 50));
    assert_eq!(i_q_setpoint(&r), Some(counts(1.5)));
    r.send(&current_fd(2.5, 51));
    assert_eq!(i_q_setpoint(&r), Some(counts(2.5)));
    let t = r.node.telemetry();
    assert_eq!((t.setpoints_lost, t.setpoints_refused), (0, 1));
}

#[test]
fn group_fd_setpoints_are_judged_for_our_group_only() {
    let c = Config {
        group_id: 2,
        group_slot: 1,
        ..Config::default()
    };
    let mut r = Rig::enabled(c);
    r.send(&Message::ForceSetpointFd {
        force_n: 100.0,
        ff_n: 5.0,
        counter: 0,
    });
    let group = |g: u8, v: i16, counter: u8| Message::GroupSetpointFd {
        group: g,
        values: [0, v, 0, 0],
        counter,
    };
    r.send(&group(2, 1200, 7));
    assert!(matches!(r.node.setpoint, Setpoint::Force { force_n, .. } if force_n == 300.0));
    // Another group's frames neither move us nor touch our sequence.
    r.send(&group(3, 4000, 8));
    r.send(&group(2, 1600, 7));
    assert!(matches!(r.node.setpoint, Setpoint::Force { force_n, .. } if force_n == 300.0));
    r.send(&group(2, 1600, 8));
    assert!(matches!(r.node.setpoint, Setpoint::Force { force_n, .. } if force_n == 400.0));
    assert_eq!(r.node.telemetry().setpoints_refused, 1);
}

/// A fixed-output actuator: dq motor (R, L, ψ), reflected mass M, damping B, elastomer k_r
/// (`docs/paper.md` §1), integrated at 20 kHz, sensors quantised like the real ones.
struct Plant {
    id: f32,
    iq: f32,
    x: f32,
    v: f32,
}

fn closed_loop_force(kind: WireController, target_n: f32, ms: u32) -> Vec<f32> {
    let cfg = Config::default();
    let mut node = Node::new(cfg);
    let (r_ph, l_ph) = (
        cfg.motor.phase_resistance_ohm(),
        cfg.motor.phase_inductance_h(),
    );
    let psi = cfg.motor.flux_linkage_wb();
    let (m, b, k) = (
        cfg.drivetrain.reflected_mass_kg,
        cfg.drivetrain.reflected_damping_ns_per_m,
        cfg.elastomer.stiffness_n_per_m,
    );
    let nm = cfg.drivetrain.reduction_rad_per_m;
    let eta = cfg.drivetrain.screw_efficiency;
    let kt = cfg.motor.torque_constant_nm_per_a;
    let mut p = Plant {
        id: 0.0,
        iq: 0.0,
        x: 0.0,
        v: 0.0,
    };
    let dt = 50e-6_f32;
    let mut t_us = 0u64;
    let mut forces = Vec::new();
    let frame = |msg: &Message| encode(me(), msg, false).unwrap();
    let sense = |p: &Plant| {
        let theta = nm * p.x;
        let counts = (theta / fastmath::TAU * 2048.0).round() as i32;
        (theta, counts)
    };
    for step in 0..(ms * 20 + 200) {
        t_us += 50;
        let now = Instant::from_micros(t_us);
        let (theta, counts) = sense(&p);
        let th_e = counts.rem_euclid(2048) as f32 / 2048.0 * fastmath::TAU;
        let _ = theta;
        let ab = crate::foc::transforms::inverse_park(
            crate::foc::transforms::Vec2 { x: p.id, y: p.iq },
            th_e.sin(),
            th_e.cos(),
        );
        let [ia, ib, ic] = crate::foc::transforms::inverse_clarke(ab);
        let d = node.current_step(
            now,
            &CurrentSample {
                i_a_a: ia,
                i_b_a: ib,
                i_c_a: ic,
                bus_v: 48.0,
                motor_counts: counts,
                hall: 0,
            },
        );
        // Electrical dynamics from the applied duties.
        let w = nm * p.v;
        let (vd, vq) = if d.enabled {
            let vab = crate::foc::transforms::clarke(d.a * 48.0, d.b * 48.0, d.c * 48.0);
            let vdq = crate::foc::transforms::park(vab, th_e.sin(), th_e.cos());
            (vdq.x, vdq.y)
        } else {
            (0.0, 0.0)
        };
        if d.enabled {
            p.id += dt * (vd - r_ph * p.id + w * l_ph * p.iq) / l_ph;
            p.iq += dt * (vq - r_ph * p.iq - w * l_ph * p.id - w * psi) / l_ph;
        } else {
            p.id = 0.0;
            p.iq = 0.0;
        }
        let f_motor = eta * kt * nm * p.iq;
        let a = (f_motor - b * p.v - k * p.x) / m;
        p.v += a * dt;
        p.x += p.v * dt;
        if step % 20 == 19 {
            let (_, counts) = sense(&p);
            let fs = ForceSample {
                motor_counts: counts,
                deflection_abs_counts: (p.x / 1e-6).round() as i32,
                deflection_quad_counts: (p.x / 1e-7).round() as i32,
                load_cell_n: k * p.x,
                housing_temp_c: 25.0,
                bus_v: 48.0,
                ..ForceSample::default()
            };
            node.force_step(now, &fs);
            let ms_now = step / 20;
            if ms_now == 2 {
                node.handle_frame(now, &frame(&Message::SelectController { controller: kind }));
                node.handle_frame(now, &frame(&Message::Nmt(NmtCommand::Enable)));
            }
            if ms_now >= 10 {
                node.handle_frame(
                    now,
                    &frame(&Message::ForceSetpoint {
                        force_n: target_n,
                        ff_n: 0.0,
                    }),
                );
                forces.push(node.telemetry().force_n);
            }
            while node.poll_tx().is_some() {}
        }
    }
    assert_eq!(node.state(), State::Enabled, "{:?}", node.fault());
    forces
}

#[test]
fn closed_loop_force_step_settles_for_every_controller() {
    for kind in [
        WireController::PdM,
        WireController::PidM,
        WireController::PdMDob,
        WireController::PdF,
    ] {
        let f = closed_loop_force(kind, 1000.0, 600);
        let tail: Vec<f32> = f.iter().rev().take(100).copied().collect();
        let mean = tail.iter().sum::<f32>() / tail.len() as f32;
        assert!((mean - 1000.0).abs() < 15.0, "{kind:?}: settles at {mean}");
        let peak = f.iter().copied().fold(0.0_f32, f32::max);
        assert!(peak < 1600.0, "{kind:?}: overshoot to {peak}");
    }
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -60.0_f32..60.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => proptest::num::f32::ANY,
    ]
}

#[derive(Clone, Debug)]
enum Action {
    Current(f32, f32, f32, f32, i32),
    Force(i32, i32, i32, i32, f32, f32, f32),
    Frame(u16, [u8; 8], u8),
    Cmd(u8, f32, f32),
    Wait(u32),
}

fn any_action() -> impl Strategy<Value = Action> {
    prop_oneof![
        4 => (any_f32(), any_f32(), any_f32(), prop_oneof![4 => 40.0_f32..56.0, 1 => any_f32()], any::<i32>())
            .prop_map(|(a, b, c, v, m)| Action::Current(a, b, c, v, m)),
        3 => (any::<i32>(), -2500_i32..2500, any::<i32>(), -9000_i32..9000, any_f32(), 0.0_f32..130.0, prop_oneof![4 => 40.0_f32..56.0, 1 => any_f32()])
            .prop_map(|(m, a, q, j, l, t, v)| Action::Force(m, a, q, j, l, t, v)),
        3 => (0u16..0x800, any::<[u8; 8]>(), 0u8..9).prop_map(|(id, d, n)| Action::Frame(id, d, n)),
        2 => (0u8..8, any_f32(), any_f32()).prop_map(|(k, a, b)| Action::Cmd(k, a, b)),
        1 => (0u32..300_000).prop_map(Action::Wait),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
    #[test]
    fn arbitrary_inputs_keep_outputs_finite_bounded_and_transitions_legal(
        actions in proptest::collection::vec(any_action(), 1..300)
    ) {
        let mut node = Node::new(Config::default());
        let mut t = 0u64;
        let mut prev = node.state();
        for a in actions {
            t += 50;
            let now = Instant::from_micros(t);
            match a {
                Action::Current(ia, ib, ic, v, m) => {
                    let d = node.current_step(now, &CurrentSample { i_a_a: ia, i_b_a: ib, i_c_a: ic, bus_v: v, motor_counts: m, hall: 0 });
                    for x in [d.a, d.b, d.c] {
                        prop_assert!(x.is_finite() && (0.0..=1.0).contains(&x));
                    }
                    if d.enabled {
                        prop_assert!(node.state().bridge_active() || node.state() == State::Fault);
                    }
                }
                Action::Force(m, abs, q, j, l, temp, v) => {
                    node.force_step(now, &ForceSample { motor_counts: m, motor_index_counts: None, deflection_abs_counts: abs, deflection_quad_counts: q, joint_abs_counts: j, load_cell_n: l, housing_temp_c: temp, bus_v: v, motor_ntc_c: f32::NAN });
                }
                Action::Frame(id, data, len) => {
                    if let Ok(f) = CanFrame::from_parts(id, data.get(..len as usize).unwrap_or(&[]), false) {
                        node.handle_frame(now, &f);
                    }
                }
                Action::Cmd(k, x, y) => {
                    let sp = match k {
                        0 => Setpoint::Current { i_q_a: x },
                        1 => Setpoint::Force { force_n: x * 100.0, feed_forward_n: y },
                        2 => Setpoint::JointPosition { pos_rad: x, vel_rad_s: y, torque_ff_nm: 0.0 },
                        3 => Setpoint::MotorPosition { pos_rad: x, vel_rad_s: y, current_ff_a: 0.0 },
                        4 => Setpoint::JointImpedance { stiffness_nm_per_rad: x.abs(), damping_nms_per_rad: y.abs(), pos_rad: x, vel_rad_s: 0.0, torque_ff_nm: y },
                        5 => { node.nmt(now, NmtCommand::Enable); Setpoint::Idle }
                        6 => { node.nmt(now, NmtCommand::ClearFaults); Setpoint::Idle }
                        _ => { node.nmt(now, NmtCommand::Disable); Setpoint::Idle }
                    };
                    if k <= 4 {
                        node.command(now, sp);
                    }
                }
                Action::Wait(us) => t += us as u64,
            }
            let s = node.state();
            prop_assert!(crate::safety::state::legal(prev, s), "{:?} -> {:?}", prev, s);
            prev = s;
            let tel = node.telemetry();
            prop_assert!(tel.i_q_ref_a.is_finite());
            prop_assert!(tel.i_q_ref_a.abs() <= node.config().current.i_max_a + 1e-4);
            prop_assert!(tel.force_n.is_finite() && tel.motor_vel_rad_s.is_finite() && tel.winding_temp_c.is_finite());
            while let Some(f) = node.poll_tx() {
                prop_assert!(decode(&f).is_ok());
            }
        }
    }

    #[test]
    fn the_watchdog_always_fires_on_silence(timeout_ms in 4u32..200, streamed in 0u32..50) {
        let mut c = Config::default();
        c.safety.watchdog_timeout_ms = timeout_ms;
        let mut r = Rig::enabled(c);
        r.stream_ms(streamed, &Message::CurrentSetpoint { i_q_a: 0.5 });
        prop_assert_eq!(r.node.state(), State::Enabled);
        r.ms(timeout_ms + 2);
        prop_assert_eq!(r.node.state(), State::Stopping);
    }
}

/// An actuator driving a free joint through the elastomer: motor side `M_s ẍ_s = N i − B_s ẋ_s − F`,
/// `F = k_r (x_s − r q) + b_r (ẋ_s − r q̇)`, joint `I q̈ = r F` (`docs/paper.md` §1 split into its
/// motor-side and elastomer parts; I = 0.5 kg·m², no gravity). Returns the joint angle each ms.
fn closed_loop_joint(setpoint: Message, ms: u32) -> Vec<f32> {
    let cfg = Config::default();
    let mut node = Node::new(cfg);
    let nm = cfg.drivetrain.reduction_rad_per_m;
    let m_s = 3.8e-5 * nm * nm;
    let b_s = 2.0e-4 * nm * nm;
    let (k_r, b_r) = (cfg.elastomer.stiffness_n_per_m, 2.0e4);
    let r = cfg.joint.moment_arm.arm_m[0];
    let inertia = 0.5;
    let n = cfg.force_per_amp();
    let (mut xs, mut vs, mut q, mut qd) = (0.0_f32, 0.0_f32, 0.0_f32, 0.0_f32);
    let dt = 50e-6_f32;
    let mut t_us = 0u64;
    let mut trace = Vec::new();
    let frame = |msg: &Message| encode(me(), msg, false).unwrap();
    let mut i_ref = 0.0_f32;
    for step in 0..(ms * 20) {
        t_us += 50;
        let now = Instant::from_micros(t_us);
        let counts = (nm * xs / fastmath::TAU * 2048.0).round() as i32;
        // Ideal current loop: the duties are checked, the current follows the reference.
        let d = node.current_step(
            now,
            &CurrentSample {
                bus_v: 48.0,
                motor_counts: counts,
                ..CurrentSample::default()
            },
        );
        let i = if d.enabled { i_ref } else { 0.0 };
        let f = k_r * (xs - r * q) + b_r * (vs - r * qd);
        vs += dt * (n * i - b_s * vs - f) / m_s;
        xs += dt * vs;
        qd += dt * r * f / inertia;
        q += dt * qd;
        if step % 20 == 19 {
            let x_r = xs - r * q;
            node.force_step(
                now,
                &ForceSample {
                    motor_counts: counts,
                    deflection_abs_counts: (x_r / 1e-6).round() as i32,
                    deflection_quad_counts: (x_r / 1e-7).round() as i32,
                    joint_abs_counts: (q / fastmath::TAU * 16384.0).round() as i32,
                    load_cell_n: f,
                    housing_temp_c: 25.0,
                    bus_v: 48.0,
                    ..ForceSample::default()
                },
            );
            i_ref = node.telemetry().i_q_ref_a;
            let ms_now = step / 20;
            if ms_now == 2 {
                node.handle_frame(now, &frame(&Message::Nmt(NmtCommand::Enable)));
            }
            if ms_now >= 10 {
                node.handle_frame(now, &frame(&setpoint));
                trace.push(q);
            }
            while node.poll_tx().is_some() {}
        }
    }
    assert_eq!(node.state(), State::Enabled, "{:?}", node.fault());
    trace
}

#[test]
fn joint_position_and_impedance_modes_settle_on_a_free_joint() {
    let cases = [
        Message::JointPositionSetpoint {
            pos_rad: 0.2,
            vel_rad_s: 0.0,
            ff_torque_nm: 0.0,
        },
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: 100.0,
            damping_nms_per_rad: 8.0,
            setpoint_rad: 0.2,
            ff_torque_nm: 0.0,
        },
    ];
    for sp in cases {
        let q = closed_loop_joint(sp, 2000);
        let tail = q
            .iter()
            .rev()
            .take(200)
            .fold(0.0_f32, |m, x| m.max((x - 0.2).abs()));
        assert!(tail < 0.004, "{sp:?}: tail error {tail}");
        let peak = q.iter().copied().fold(0.0_f32, f32::max);
        assert!(peak < 0.3, "{sp:?}: overshoot to {peak}");
    }
}

/// The reported joint velocity is the fused one, `(ω_m / N_m - ẋ_r) / r`: on a joint turning at
/// a constant 0.5 rad/s it has the right mean and far less quantisation noise than the joint
/// encoder's derivative (which the encoder check still uses).
#[test]
fn telemetry_joint_velocity_is_fused_from_the_motor_encoder() {
    let c = Config::default();
    let mut rig = Rig::new(c);
    let qd = 0.5_f32;
    let arm = c.joint.moment_arm_poly[0];
    let nm = c.drivetrain.reduction_rad_per_m;
    let motor_cpr = c.motor.encoder_counts_per_rev as f32;
    let joint_cpr = c.joint.encoder_counts_per_rev as f32;
    let (mut fused, mut encoder) = (Vec::new(), Vec::new());
    for k in 0..600u16 {
        let q = qd * f32::from(k) * 1e-3;
        let theta_m = nm * arm * q;
        rig.force.motor_counts = (theta_m / fastmath::TAU * motor_cpr).round() as i32;
        rig.force.joint_abs_counts = (q / fastmath::TAU * joint_cpr).round() as i32;
        rig.ms(1);
        if k >= 100 {
            let t = rig.node.telemetry();
            fused.push(t.joint_vel_fused_rad_s);
            encoder.push(t.joint_vel_rad_s);
        }
    }
    assert_eq!(
        rig.node.wire_snapshot().joint_vel_rad_s,
        rig.node.telemetry().joint_vel_fused_rad_s
    );
    let stats = |v: &[f32]| {
        let n = v.len() as f32;
        let mean = v.iter().sum::<f32>() / n;
        let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / n).sqrt();
        (mean, sd)
    };
    let (m_f, sd_f) = stats(&fused);
    let (m_e, sd_e) = stats(&encoder);
    assert!((m_f - qd).abs() < 0.01 * qd, "fused mean {m_f}");
    assert!((m_e - qd).abs() < 0.02 * qd, "encoder mean {m_e}");
    assert!(
        sd_f < 0.2 * sd_e,
        "fused noise {sd_f} rad/s is not well below the encoder's {sd_e} rad/s"
    );
}

/// One millisecond with the motor turning `counts` encoder counts (2048 per revolution).
fn spin_ms(r: &mut Rig, counts: i32) {
    r.force.motor_counts = r.force.motor_counts.wrapping_add(counts);
    r.current.motor_counts = r.force.motor_counts;
    r.ms(1);
}

/// A configuration for a motor that turns while its joint and elastomer stand still (the
/// consistency check would call that a lost encoder).
fn spinning_config() -> Config {
    let mut c = Config::default();
    c.joint.encoder_consistency_rad_s = 0.0;
    c
}

#[test]
fn above_the_braking_threshold_a_regenerating_q_reference_is_replaced_by_zero() {
    // 65 counts per ms = 199 rad/s. The same run commanded −5 A (braking a positive rotation,
    // i_q ω < 0) and 0 A: on a bus above the 56 V threshold both must drive the same duties.
    let run = |i_q_a: f32, bus_v: f32| {
        let mut r = Rig::enabled(spinning_config());
        r.current.bus_v = bus_v;
        r.force.bus_v = bus_v;
        let mut duties = Vec::new();
        let mut limited = false;
        for _ in 0..20 {
            r.send(&Message::CurrentSetpoint { i_q_a });
            spin_ms(&mut r, 65);
            duties.push(r.last_duties);
            limited |= r.node.telemetry().regen_limited;
        }
        assert_eq!(r.node.state(), State::Enabled, "no trip below 58 V");
        (duties, limited, r.node.telemetry().i_q_ref_a)
    };
    let (braking, limited, i_ref) = run(-5.0, 57.0);
    let (coasting, _, _) = run(0.0, 57.0);
    assert!(limited, "the braking reference was limited");
    assert_eq!(
        i_ref, -5.0,
        "the force loop's reference itself is unchanged"
    );
    assert_eq!(braking, coasting);
    // Below the threshold the brake acts, and a motoring reference is never limited.
    let (below, limited, _) = run(-5.0, 55.0);
    assert!(!limited);
    assert_ne!(below, coasting);
    let (_, limited, _) = run(5.0, 57.0);
    assert!(!limited, "i_q ω > 0 draws from the bus");
}

#[test]
fn an_over_voltage_at_speed_shorts_the_motor_until_it_has_slowed() {
    // Back-driven with the bridge off (disabled): 358 counts per ms = 1098 rad/s, above
    // 0.8 × the 1160 rad/s at which the open bridge rectifies into a 60 V bus.
    let mut r = Rig::new(spinning_config());
    for _ in 0..5 {
        spin_ms(&mut r, 358);
    }
    assert!(!r.last_duties.enabled);
    r.current.bus_v = 60.0;
    r.force.bus_v = 60.0;
    spin_ms(&mut r, 358);
    assert_eq!(r.node.fault(), FaultCode::BusOverVoltage);
    assert_eq!(r.last_duties, PhaseDuties::ACTIVE_SHORT);
    assert!(r.node.telemetry().active_short && !r.node.telemetry().bridge_enabled);
    // Held while the bus stays high and through a fault clear: the rotor still turns.
    r.send(&Message::Nmt(NmtCommand::ClearFaults));
    for _ in 0..50 {
        spin_ms(&mut r, 358);
        assert_eq!(r.last_duties, PhaseDuties::ACTIVE_SHORT);
    }
    // Even with the bus back: held until the speed is below 0.6 × the rectifier speed
    // (696 rad/s at 60 V, 557 at 48 V).
    r.current.bus_v = 48.0;
    r.force.bus_v = 48.0;
    spin_ms(&mut r, 200);
    assert_eq!(r.last_duties, PhaseDuties::ACTIVE_SHORT, "614 rad/s: held");
    // 460 rad/s: open after three force periods below the release speed.
    for _ in 0..3 {
        spin_ms(&mut r, 150);
        assert_eq!(r.last_duties, PhaseDuties::ACTIVE_SHORT);
    }
    spin_ms(&mut r, 150);
    assert!(!r.last_duties.enabled, "460 rad/s: open");
    assert!(!r.last_duties.active_short && !r.node.telemetry().active_short);
}

#[test]
fn an_over_voltage_below_the_rectifier_speed_opens_the_bridge() {
    // 0.79 × 1160 rad/s: the open bridge cannot pump the bus, so the reaction is to open it.
    let mut r = Rig::enabled(spinning_config());
    r.current.bus_v = 60.0;
    r.force.bus_v = 60.0;
    for _ in 0..3 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_ms(&mut r, 298);
    }
    assert_eq!(r.node.fault(), FaultCode::BusOverVoltage);
    assert!(!r.last_duties.enabled && !r.last_duties.active_short);
}

// Commissioning on the node: the enable's gates, entry and abort, and the results written into
// the configuration (the run itself: `crate::commission` tests and `sim/tests/commissioning.rs`).

fn statuses(r: &Rig) -> Vec<(vlca_protocol::CommissionStep, FaultCode)> {
    r.out
        .iter()
        .filter_map(|m| match m {
            Message::CommissionStatus { step, fault, .. } => Some((*step, *fault)),
            _ => None,
        })
        .collect()
}

#[test]
fn an_uncommissioned_node_refuses_to_enable_with_its_fault() {
    let mut c = Config::default();
    c.motor.commissioned = false;
    let mut r = Rig::new(c);
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.faults(), [FaultCode::NotCommissioned]);
    r.ms(5);
    assert!(!r.last_duties.enabled);
    // The fault clears; the refusal stays.
    r.send(&Message::Nmt(NmtCommand::ClearFaults));
    r.ms(2);
    assert_eq!(r.node.state(), State::Ready);
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.fault(), FaultCode::NotCommissioned);
}

#[test]
fn an_incremental_encoder_needs_this_power_cycles_angle() {
    let mut c = Config::default();
    c.motor.encoder_incremental = true;
    let mut r = Rig::new(c);
    assert!(!r.node.rotor_angle_known());
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.faults(), [FaultCode::RotorAngleUnknown]);
    // A hand-written offset is not this power cycle's measurement.
    let mut r = Rig::new(c);
    r.ms(2);
    assert_eq!(
        r.node.write_param(ParamId::ElectricalOffsetRad, 1.0),
        ParamStatus::Accepted
    );
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.fault(), FaultCode::RotorAngleUnknown);
}

#[test]
fn commissioning_starts_only_from_ready_and_a_disable_aborts_it() {
    let mut r = Rig::new(Config::default());
    // Before the first force step the node is not ready: the command is ignored.
    r.send(&Message::Nmt(NmtCommand::Commission));
    assert_eq!(r.node.state(), State::Disabled);
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Commission));
    assert_eq!(r.node.state(), State::Commissioning);
    assert_eq!(r.last_heartbeat().unwrap().state, NodeState::Commissioning);
    // Offsets first, bridge open; then the run drives the bridge.
    r.ms(1);
    assert!(!r.last_duties.enabled || r.node.commission_progress().is_some());
    r.ms(20);
    assert!(r.last_duties.enabled, "test currents flow");
    // Setpoints and enables do nothing meanwhile; parameters are refused.
    r.send(&Message::CurrentSetpoint { i_q_a: 5.0 });
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.state(), State::Commissioning);
    assert_eq!(
        r.node.write_param(ParamId::CurrentKp, 1.0),
        ParamStatus::NotWhileEnabled
    );
    r.ms(200);
    let (_, pct) = r.node.commission_progress().unwrap();
    assert!(pct > 0, "{pct}");
    r.send(&Message::Nmt(NmtCommand::Disable));
    assert_eq!(r.node.state(), State::Ready);
    r.ms(1);
    assert!(!r.last_duties.enabled);
    let s = statuses(&r);
    assert!(s.len() >= 2, "status frames at 10 Hz: {s:?}");
    assert_eq!(
        s.last(),
        Some(&(vlca_protocol::CommissionStep::Aborted, FaultCode::None))
    );
    assert!(r.node.commission_result().is_none());
    // Nothing was written.
    assert_eq!(r.node.config(), &Config::default());
}

#[test]
fn a_rotor_that_never_turns_fails_commissioning_and_opens_the_bridge() {
    // The fixed samples of the rig: the encoder never moves and no current flows, so the
    // first level finds an open phase.
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Commission));
    r.ms(1000);
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.faults(), [FaultCode::CommissionPhaseOpen]);
    assert_eq!(
        statuses(&r).last(),
        Some(&(
            vlca_protocol::CommissionStep::Failed,
            FaultCode::CommissionPhaseOpen
        ))
    );
    r.ms(1);
    assert!(!r.last_duties.enabled);
}

#[test]
fn a_loaded_output_stops_commissioning_at_the_force_limit() {
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Commission));
    r.ms(10);
    // 400 N on the elastomer: the absolute sensor at 1 µm per count, k = 5.5e6 N/m.
    r.force.deflection_abs_counts = 73;
    r.force.deflection_quad_counts = 730;
    r.ms(50);
    assert_eq!(r.faults(), [FaultCode::CommissionMotion]);
}

#[test]
fn a_reversed_encoder_flips_the_motor_angle_and_velocity() {
    let mut c = Config::default();
    c.motor.encoder_reversed = true;
    let mut r = Rig::new(c);
    r.force.motor_counts = 512;
    r.ms(3);
    let t = *r.node.telemetry();
    assert!(
        (t.motor_pos_rad + fastmath::PI / 2.0).abs() < 1e-4,
        "{}",
        t.motor_pos_rad
    );
}

#[test]
fn hall_start_gives_a_coarse_angle_then_an_impossible_state_faults() {
    let mut c = Config::default();
    c.motor.encoder_incremental = true;
    c.motor.hall_sensors = true;
    c.motor.hall_offset_rad = 0.0;
    let mut r = Rig::new(c);
    // State 1 is sector 1: its centre is 90°, with the encoder at zero counts.
    r.current.hall = 1;
    r.ms(2);
    assert!(r.node.rotor_angle_known() && !r.node.rotor_angle_exact());
    let off = r.node.config().motor.electrical_offset_rad;
    assert!((off - fastmath::PI / 2.0).abs() < 1e-4, "{off}");
    // The edge into sector 2 (state 3) at 120°, seen at 100 counts (17.6°): offset 102.4°.
    r.current.hall = 3;
    r.current.motor_counts = 100;
    r.ms(1);
    assert!(r.node.rotor_angle_exact());
    let want = (120.0 - 100.0 * 360.0 / 2048.0_f32).to_radians();
    let off = r.node.config().motor.electrical_offset_rad;
    assert!((off - want).abs() < 1e-4, "{off} against {want}");
    // A fresh boot whose Halls read 7 (all high: a lost supply or ground).
    let mut r = Rig::new(c);
    r.current.hall = 7;
    r.ms(2);
    assert_eq!(r.faults(), [FaultCode::HallInvalid]);
    assert!(!r.node.rotor_angle_known());
}

// The bench configuration (docs/firmware.md "Bench configuration"): a bare motor, with the
// joint encoder, the deflection sensors and the load cell unwired.

fn bench_config() -> Config {
    Config {
        wiring: crate::config::SensorWiring::MotorOnly,
        ..Config::default()
    }
}

/// What an unwired actuator's inputs read on a bench: the joint encoder 0, the absolute
/// deflection input floating beyond its ±2000-count range, the quadrature counter jumping, and
/// a load-cell input that drifts to 1500 N.
fn float_unwired_inputs(r: &mut Rig, k: i32) {
    r.force.joint_abs_counts = 0;
    r.force.deflection_abs_counts = if k % 2 == 0 { 4095 } else { -3100 };
    r.force.deflection_quad_counts = k.wrapping_mul(7919);
    r.force.load_cell_n = 1500.0;
}

/// Enables `c` in current mode at 2 A and spins the motor at 130 counts per ms
/// (130 · 2π/2048 · 1000 = 398.8 rad/s) for 300 ms with the inputs above.
fn spin_bench(c: Config) -> (Rig, f32) {
    let mut r = Rig::enabled(c);
    let mut fastest = 0.0f32;
    for k in 0..300 {
        float_unwired_inputs(&mut r, k);
        r.send(&Message::CurrentSetpoint { i_q_a: 2.0 });
        spin_ms(&mut r, 130);
        fastest = fastest.max(r.node.telemetry().motor_vel_rad_s);
        if r.node.state() != State::Enabled {
            break;
        }
    }
    (r, fastest)
}

#[test]
fn a_bench_node_spins_its_motor_above_300_rad_s_with_its_unwired_inputs_and_no_fault() {
    let (r, fastest) = spin_bench(bench_config());
    assert!(fastest > 300.0, "{fastest} rad/s");
    assert_eq!(r.node.state(), State::Enabled, "{:?}", r.faults());
    assert!(r.faults().is_empty(), "{:?}", r.faults());
    assert!(r.last_duties.enabled, "the bridge drives the motor");
    let t = r.node.telemetry();
    assert_eq!(t.i_q_ref_a, 2.0, "current mode follows its setpoint");
    // The unwired inputs are not measurements: no force, deflection, joint angle or load.
    assert_eq!(
        (t.force_n, t.deflection_m, t.joint_pos_rad, t.load_cell_n),
        (0.0, 0.0, 0.0, 0.0)
    );
    assert_eq!((t.joint_vel_rad_s, t.joint_vel_fused_rad_s), (0.0, 0.0));
    // The same inputs on a fully wired actuator are faults: the floating deflection input
    // at once, and the spinning motor against a still joint once that check is alone.
    let (full, _) = spin_bench(Config::default());
    assert_eq!(
        full.faults().first(),
        Some(&FaultCode::DeflectionSensorRange)
    );
    let mut c = Config::default();
    c.elastomer.abs_range_counts = i32::MAX;
    c.elastomer.disagree_m = 1.0;
    c.load_cell.check_enabled = false;
    let (full, _) = spin_bench(c);
    assert_eq!(full.faults().first(), Some(&FaultCode::MotorEncoderLost));
    // The overspeed check still runs on the bench: 520 counts per ms = 1595 rad/s > 1587.
    let mut r = Rig::enabled(bench_config());
    for _ in 0..3 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_ms(&mut r, 520);
    }
    assert_eq!(r.faults().first(), Some(&FaultCode::MotorEncoderLost));
}

/// Spins the rig's motor by `counts` in one force step, and reports an index if the count
/// crossed one: the index is one count wide at 300 (mod 2048) counts, latched at that count in
/// both directions, plus the counter's `slip`.
fn spin_with_index(r: &mut Rig, counts: i32, slip: i32) {
    let before = r.force.motor_counts.wrapping_sub(slip);
    let after = before.wrapping_add(counts);
    let rev = |c: i32| (c - 300).div_euclid(2048);
    r.force.motor_index_counts =
        (rev(before) != rev(after)).then(|| rev(before).max(rev(after)) * 2048 + 300 + slip);
    spin_ms(r, counts);
}

#[test]
fn lost_counts_trip_at_the_next_index_and_report_the_slip() {
    let mut r = Rig::enabled(spinning_config());
    // Many revolutions both ways at up to 500 counts per ms (1534 rad/s), with a slip within
    // the tolerance: no trip.
    let mut slip = 0;
    for k in 0..4000 {
        let speed = [500, -500, 137, -311][k / 1000];
        if k == 2500 {
            slip = INDEX_TOLERANCE_COUNTS;
            r.force.motor_counts += slip;
        }
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_with_index(&mut r, speed, slip);
    }
    assert_eq!(r.node.state(), State::Enabled, "{:?}", r.faults());
    assert_eq!(r.node.index_slip_counts(), INDEX_TOLERANCE_COUNTS);
    // Eleven counts lost: the next index is 5 - 11 = -6 counts off, which trips; the bridge
    // opens and the frame carries the slip.
    r.force.motor_counts -= 11;
    slip -= 11;
    for _ in 0..20 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_with_index(&mut r, 300, slip);
    }
    assert_eq!(r.node.fault(), FaultCode::MotorEncoderCounts);
    assert_eq!(
        fault_frames(&r),
        std::vec![(FaultCode::MotorEncoderCounts, (-6i16) as u16)]
    );
    assert_eq!(r.node.index_slip_counts(), -6);
    r.ms(2);
    assert!(!r.last_duties.enabled);
    // A clear keeps the reference: the slip trips again at the next index.
    r.force.motor_index_counts = None;
    r.send(&Message::Nmt(NmtCommand::ClearFaults));
    r.ms(2);
    assert_eq!(r.node.state(), State::Ready);
    for _ in 0..10 {
        spin_with_index(&mut r, 300, slip);
    }
    assert_eq!(r.node.fault(), FaultCode::MotorEncoderCounts);
}

#[test]
fn one_count_over_the_tolerance_trips_turning_backwards() {
    let mut r = Rig::enabled(spinning_config());
    for _ in 0..30 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_with_index(&mut r, -450, 0);
    }
    assert_eq!(r.node.state(), State::Enabled);
    r.force.motor_counts += INDEX_TOLERANCE_COUNTS + 1;
    for _ in 0..10 {
        r.send(&Message::CurrentSetpoint { i_q_a: 0.0 });
        spin_with_index(&mut r, -450, INDEX_TOLERANCE_COUNTS + 1);
    }
    assert_eq!(r.node.fault(), FaultCode::MotorEncoderCounts);
    assert_eq!(r.node.index_slip_counts(), INDEX_TOLERANCE_COUNTS + 1);
}

fn fault_frames(r: &Rig) -> Vec<(FaultCode, u16)> {
    r.out
        .iter()
        .filter_map(|m| match m {
            Message::Fault { code, detail, .. } => Some((*code, *detail)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_bench_node_refuses_the_force_and_joint_modes_with_mode_unavailable() {
    let refused = [
        (
            Message::ForceSetpoint {
                force_n: 100.0,
                ff_n: 0.0,
            },
            ControlMode::Force,
        ),
        (
            Message::JointPositionSetpoint {
                pos_rad: 0.1,
                vel_rad_s: 0.0,
                ff_torque_nm: 0.0,
            },
            ControlMode::JointPosition,
        ),
        (
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 100.0,
                damping_nms_per_rad: 1.0,
                setpoint_rad: 0.1,
                ff_torque_nm: 0.0,
            },
            ControlMode::JointImpedance,
        ),
    ];
    for (sp, mode) in &refused {
        // Selected before an enable: refused at once, and the enable after it with it.
        let mut r = Rig::new(bench_config());
        r.ms(2);
        r.send(sp);
        r.send(&Message::Nmt(NmtCommand::Enable));
        r.ms(10);
        assert_eq!(r.node.state(), State::Fault, "{mode:?}");
        assert_eq!(
            fault_frames(&r),
            [(FaultCode::ModeUnavailable, u16::from(mode.number()))],
            "{mode:?}: one fault frame naming the mode"
        );
        assert_eq!(r.node.status().mode, ControlMode::Idle, "not selected");
        assert!(!r.last_duties.enabled);
        r.send(&Message::Nmt(NmtCommand::ClearFaults));
        r.ms(2);
        assert_eq!(r.node.state(), State::Ready, "{mode:?}: clearable");
    }
    // A force setpoint accepted on a full actuator, then the bench wiring written with the
    // bridge off: the enable itself is refused, before any offset calibration.
    let mut r = Rig::new(Config::default());
    r.ms(2);
    r.send(&refused[0].0);
    assert_eq!(r.node.status().mode, ControlMode::Force);
    assert_eq!(
        r.node.write_param(ParamId::SensorWiring, 1.0),
        ParamStatus::Accepted
    );
    r.send(&Message::Nmt(NmtCommand::Enable));
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.faults(), [FaultCode::ModeUnavailable]);
    // Enabled and spinning in current mode: a force setpoint is refused with the damped stop
    // (current control and the motor encoder are sound), then the bridge opens.
    let mut r = Rig::enabled(bench_config());
    for _ in 0..10 {
        r.send(&Message::CurrentSetpoint { i_q_a: 1.0 });
        spin_ms(&mut r, 65);
    }
    r.send(&refused[0].0);
    assert_eq!(r.faults(), [FaultCode::ModeUnavailable]);
    spin_ms(&mut r, 65);
    assert!(r.last_duties.enabled, "damping");
    assert!(
        r.node.telemetry().i_q_ref_a < 0.0,
        "it opposes the rotation"
    );
    r.ms(250);
    assert!(!r.last_duties.enabled, "then off");
    // Current and motor-position modes run.
    let mut r = Rig::enabled(bench_config());
    r.stream_ms(
        50,
        &Message::MotorPositionSetpoint {
            pos_rad: 1.0,
            vel_rad_s: 0.0,
            current_ff_a: 0.0,
        },
    );
    assert_eq!(r.node.state(), State::Enabled);
    assert_eq!(r.node.status().mode, ControlMode::MotorPosition);
    assert!(
        r.node.telemetry().i_q_ref_a > 0.0,
        "it drives towards 1 rad"
    );
    assert!(r.faults().is_empty());
}

fn last_bench_flag(r: &Rig) -> Option<bool> {
    r.out.iter().rev().find_map(|m| match m {
        Message::Heartbeat { bench, .. } => Some(*bench),
        _ => None,
    })
}

#[test]
fn the_heartbeat_carries_the_bench_flag() {
    let mut r = Rig::new(bench_config());
    r.ms(2);
    assert_eq!(last_bench_flag(&r), Some(true));
    assert_eq!(r.node.read_param(ParamId::SensorWiring), 1.0);
    let mut r = Rig::new(Config::default());
    r.ms(2);
    assert_eq!(last_bench_flag(&r), Some(false));
    // Written over the bus with the bridge off: the next heartbeat says so; refused while
    // enabled, like every structural parameter.
    r.send(&Message::ParamWrite {
        id: ParamId::SensorWiring.number(),
        value: 1.0,
    });
    assert_eq!(
        r.acks(),
        [(ParamId::SensorWiring.number(), ParamStatus::Accepted, 1.0)]
    );
    r.ms(120);
    assert_eq!(last_bench_flag(&r), Some(true));
    let mut r = Rig::enabled(Config::default());
    assert_eq!(
        r.node.write_param(ParamId::SensorWiring, 1.0),
        ParamStatus::NotWhileEnabled
    );
}

#[test]
fn a_leg_joint_refuses_the_bench_parameter_and_boots_a_bench_config_into_fault() {
    let leg = Config {
        leg_joint: true,
        ..Config::default()
    };
    let mut r = Rig::new(leg);
    r.ms(2);
    r.send(&Message::ParamWrite {
        id: ParamId::SensorWiring.number(),
        value: 1.0,
    });
    assert_eq!(
        r.acks(),
        [(
            ParamId::SensorWiring.number(),
            ParamStatus::NotSupported,
            1.0
        )]
    );
    assert_eq!(r.node.read_param(ParamId::SensorWiring), 0.0, "unchanged");
    r.ms(120);
    assert_eq!(last_bench_flag(&r), Some(false));
    // The whole configuration, restored at boot or set by the board, is refused too.
    let bench_leg = Config {
        wiring: crate::config::SensorWiring::MotorOnly,
        ..leg
    };
    assert_eq!(
        r.node.set_config(bench_leg),
        Err(crate::config::ConfigError::BenchOnLeg)
    );
    let mut r = Rig::new(bench_leg);
    r.ms(2);
    assert_eq!(r.node.state(), State::Fault);
    assert_eq!(r.node.fault(), FaultCode::ConfigInvalid);
    assert_eq!(last_bench_flag(&r), Some(false), "it runs the defaults");
}

#[test]
fn bench_commissioning_ignores_a_floating_deflection_input() {
    // The force stop of a_loaded_output_stops_commissioning_at_the_force_limit reads the
    // elastomer; with no deflection sensors wired it must not act on what the inputs float to.
    let mut r = Rig::new(bench_config());
    r.ms(2);
    r.send(&Message::Nmt(NmtCommand::Commission));
    r.ms(10);
    r.force.deflection_abs_counts = 73;
    r.force.deflection_quad_counts = 730;
    r.ms(50);
    assert!(r.faults().is_empty(), "{:?}", r.faults());
    assert_eq!(r.node.state(), State::Commissioning);
}

#[test]
fn the_force_samples_thermistor_reaches_the_observer() {
    use crate::thermal::NtcStatus;
    let mut c = Config::default();
    c.thermal.motor_ntc_fitted = true;
    // A reading 30 K above the housing, held: the winding estimate follows it up.
    let mut r = Rig::new(c);
    r.force.motor_ntc_c = 55.0;
    r.ms(20);
    let start = r.node.telemetry().winding_temp_c;
    r.ms(3000);
    assert_eq!(r.node.motor_ntc_status(), NtcStatus::InUse);
    let w = r.node.telemetry().winding_temp_c;
    assert!(w > start + 5.0, "{start} -> {w}");
    // A wire break: the thermistor is dropped, no fault is raised.
    r.force.motor_ntc_c = f32::NAN;
    r.ms(20);
    assert_eq!(r.node.motor_ntc_status(), NtcStatus::Failed);
    assert_eq!(r.node.fault(), FaultCode::None);
    // Not fitted: the same reading is ignored.
    let mut r = Rig::new(Config::default());
    r.force.motor_ntc_c = 55.0;
    r.ms(3000);
    assert_eq!(r.node.motor_ntc_status(), NtcStatus::NotFitted);
    assert!((r.node.telemetry().winding_temp_c - 25.0).abs() < 0.5);
}
