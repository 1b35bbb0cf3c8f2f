//! Round trips of every message and property tests of the codec (docs/protocol.md, "Encoding
//! rules": encoding then decoding is the identity within resolution; decoding arbitrary frames
//! never panics).

use proptest::prelude::*;
use vlca_protocol::e2e::{classic_form, counter_slot, fd_form};
use vlca_protocol::frame::FD_LENGTHS;
use vlca_protocol::schema::{fields as f, Field, MessageKind, MESSAGES};
use vlca_protocol::{
    decode, encode, CanFrame, ControlMode, DecodeError, FaultCode, ForceController, FwVersion,
    Message, NmtCommand, NodeId, NodeState, NodeStatus, ParamStatus, Telemetry, TelemetrySlot,
    TelemetrySnapshot,
};

/// The physical (scaled) values a message carries, with their fields.
fn physical(msg: &Message) -> Vec<(&'static Field, f32)> {
    // A CAN FD setpoint form carries its classic form's fields at the same bits.
    match classic_form(msg) {
        Message::CurrentSetpoint { i_q_a } => vec![(&f::CUR_I_Q, i_q_a)],
        Message::ForceSetpoint { force_n, ff_n } => {
            vec![(&f::FORCE_SP, force_n), (&f::FORCE_FF, ff_n)]
        }
        Message::JointPositionSetpoint {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
        } => vec![
            (&f::JPOS_POS, pos_rad),
            (&f::JPOS_VEL, vel_rad_s),
            (&f::JPOS_FF, ff_torque_nm),
        ],
        Message::MotorPositionSetpoint {
            pos_rad,
            vel_rad_s,
            current_ff_a,
        } => vec![
            (&f::MPOS_POS, pos_rad),
            (&f::MPOS_VEL, vel_rad_s),
            (&f::MPOS_FF, current_ff_a),
        ],
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        } => vec![
            (&f::IMP_K, stiffness_nm_per_rad),
            (&f::IMP_B, damping_nms_per_rad),
            (&f::IMP_POS, setpoint_rad),
            (&f::IMP_FF, ff_torque_nm),
        ],
        Message::Telemetry(t) => {
            let mut v = vec![
                (&f::TM_FORCE, t.force_n),
                (&f::TM_JPOS, t.joint_pos_rad),
                (&f::TM_JVEL, t.joint_vel_rad_s),
            ];
            match t.slot {
                TelemetrySlot::LoadCellForce { force_n } => v.push((&f::TM_LOAD, force_n)),
                TelemetrySlot::MotorPosition { pos_rad } => v.push((&f::TM_MPOS, pos_rad)),
                TelemetrySlot::MotorVelocity { vel_rad_s } => v.push((&f::TM_MVEL, vel_rad_s)),
                TelemetrySlot::CurrentQ { i_q_a } => v.push((&f::TM_IQ, i_q_a)),
                TelemetrySlot::BusVoltage { bus_v } => v.push((&f::TM_BUS, bus_v)),
                TelemetrySlot::WindingTemp { temp_c } => v.push((&f::TM_TW, temp_c)),
                TelemetrySlot::HousingTemp { temp_c } => v.push((&f::TM_TH, temp_c)),
                TelemetrySlot::TimeToDerate { time_s } => v.push((&f::TM_TTD, time_s)),
                TelemetrySlot::CommandAge { age_s } => v.push((&f::TM_AGE, age_s)),
                TelemetrySlot::Status(_) | TelemetrySlot::Sequence(_) => {}
            }
            v
        }
        Message::TelemetryFd(t) => vec![
            (&f::FD_FORCE, t.force_n),
            (&f::FD_LOAD, t.load_cell_n),
            (&f::FD_MPOS, t.motor_pos_rad),
            (&f::FD_MVEL, t.motor_vel_rad_s),
            (&f::FD_JPOS, t.joint_pos_rad),
            (&f::FD_JVEL, t.joint_vel_rad_s),
            (&f::FD_IQ, t.i_q_a),
            (&f::FD_BUS, t.bus_v),
            (&f::FD_TW, t.winding_temp_c),
            (&f::FD_TH, t.housing_temp_c),
            (&f::FD_TTD, t.time_to_derate_s),
            (&f::FD_AGE, t.command_age_s),
        ],
        _ => vec![],
    }
}

/// Replaces every physical value by 0 so that the remaining (exact) fields compare with `==`.
fn without_physical(msg: &Message) -> Message {
    if let Some((_, counter)) = counter_slot(msg) {
        let classic = without_physical(&classic_form(msg));
        return fd_form(&classic, counter).unwrap_or(classic);
    }
    let mut m = *msg;
    match &mut m {
        Message::CurrentSetpoint { i_q_a } => *i_q_a = 0.0,
        Message::ForceSetpoint { force_n, ff_n } => {
            *force_n = 0.0;
            *ff_n = 0.0;
        }
        Message::JointPositionSetpoint {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
        } => {
            *pos_rad = 0.0;
            *vel_rad_s = 0.0;
            *ff_torque_nm = 0.0;
        }
        Message::MotorPositionSetpoint {
            pos_rad,
            vel_rad_s,
            current_ff_a,
        } => {
            *pos_rad = 0.0;
            *vel_rad_s = 0.0;
            *current_ff_a = 0.0;
        }
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        } => {
            *stiffness_nm_per_rad = 0.0;
            *damping_nms_per_rad = 0.0;
            *setpoint_rad = 0.0;
            *ff_torque_nm = 0.0;
        }
        Message::Telemetry(t) => {
            t.force_n = 0.0;
            t.joint_pos_rad = 0.0;
            t.joint_vel_rad_s = 0.0;
            t.slot = match t.slot {
                s @ (TelemetrySlot::Status(_) | TelemetrySlot::Sequence(_)) => s,
                other => TelemetrySlot::Sequence(u16::from(other.index())),
            };
        }
        Message::TelemetryFd(t) => {
            *t = TelemetrySnapshot {
                sequence: t.sequence,
                status: t.status,
                ..TelemetrySnapshot::default()
            }
        }
        _ => {}
    }
    m
}

/// What decoding must return for a physical value: rounded and saturated, or +inf.
fn expected(field: &Field, v: f32) -> f32 {
    field.value(field.quantize(v).expect("finite input"))
}

fn check_round_trip(node: NodeId, msg: &Message, fd: bool) -> Result<(), TestCaseError> {
    let frame = encode(node, msg, fd).map_err(|e| TestCaseError::fail(format!("{e}")))?;
    prop_assert_eq!(frame.len(), usize::from(msg.kind().def().len));
    let (n2, back) = decode(&frame).map_err(|e| TestCaseError::fail(format!("{e}")))?;
    prop_assert_eq!(n2, node);
    prop_assert_eq!(back.kind(), msg.kind());
    prop_assert_eq!(without_physical(&back), without_physical(msg));
    for ((field, v), (_, d)) in physical(msg).iter().zip(physical(&back).iter()) {
        let e = expected(field, *v);
        let (lo, hi) = field.value_range();
        let clamped = v.clamp(lo, hi);
        if e.is_infinite() {
            prop_assert!(d.is_infinite(), "{}: {} -> {}", field.name, v, d);
            continue;
        }
        // Within half a count of the (saturated) input, plus f32 rounding of large values.
        let tol = field.scale * 0.5 + clamped.abs() * 4.0 * f32::EPSILON;
        prop_assert!(
            (d - clamped).abs() <= tol,
            "{}: {} -> {} (expected {}, tol {})",
            field.name,
            v,
            d,
            e,
            tol
        );
        prop_assert!((d - e).abs() <= clamped.abs() * 4.0 * f32::EPSILON + 1e-9);
    }
    Ok(())
}

fn status() -> NodeStatus {
    NodeStatus {
        state: NodeState::Fault,
        mode: ControlMode::JointImpedance,
        controller: ForceController::PidM,
        fault: FaultCode::LoadCellDisagree,
    }
}

/// One instance of every message (and every telemetry slot).
fn every_message() -> Vec<(NodeId, Message, bool)> {
    let n1 = NodeId::actuator(1).unwrap();
    let n15 = NodeId::actuator(15).unwrap();
    let b = NodeId::BROADCAST;
    let snap = TelemetrySnapshot {
        force_n: -1234.5,
        load_cell_n: 4500.0,
        motor_pos_rad: -321.5,
        motor_vel_rad_s: 1000.0,
        joint_pos_rad: -1.5,
        joint_vel_rad_s: 20.0,
        i_q_a: -31.0,
        bus_v: 47.5,
        winding_temp_c: 154.99,
        housing_temp_c: -10.0,
        time_to_derate_s: f32::INFINITY,
        command_age_s: f32::INFINITY,
        sequence: 65535,
        status: status(),
    };
    let mut v = vec![
        (b, Message::EmergencyStop, false),
        (
            n15,
            Message::Fault {
                code: FaultCode::ImageHeaderInvalid,
                state: NodeState::Fault,
                detail: 65535,
                uptime_ms: u32::MAX,
            },
            false,
        ),
        (b, Message::Nmt(NmtCommand::ClearFaults), false),
        (
            b,
            Message::GroupSetpoint {
                group: 15,
                values: [i16::MIN, i16::MAX, -1, 1],
            },
            false,
        ),
        (n1, Message::CurrentSetpoint { i_q_a: -31.0 }, false),
        (
            n1,
            Message::ForceSetpoint {
                force_n: 5900.0,
                ff_n: -860.0,
            },
            true,
        ),
        (
            n1,
            Message::JointPositionSetpoint {
                pos_rad: -3.0,
                vel_rad_s: 7.5,
                ff_torque_nm: -270.0,
            },
            false,
        ),
        (
            n1,
            Message::MotorPositionSetpoint {
                pos_rad: -500.0,
                vel_rad_s: -1000.0,
                current_ff_a: -30.0,
            },
            false,
        ),
        (
            n1,
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 6000.0,
                damping_nms_per_rad: 600.0,
                setpoint_rad: 3.0,
                ff_torque_nm: 300.0,
            },
            false,
        ),
        (
            b,
            Message::SelectController {
                controller: ForceController::PdF,
            },
            false,
        ),
        (n1, Message::TelemetryFd(snap), true),
        (n1, Message::ParamRead { id: 200 }, false),
        (n1, Message::ParamWrite { id: 1, value: -0.0 }, false),
        (n1, Message::ParamSave { key: 0 }, false),
        (
            n1,
            Message::ParamAck {
                id: 18,
                status: ParamStatus::StorageFailed,
                value: 1.0e-30,
            },
            false,
        ),
        (
            n15,
            Message::Heartbeat {
                status: status(),
                bench: true,
                uptime_ms: 7,
                instance: 0xffff,
            },
            true,
        ),
        (b, Message::VersionQuery, false),
        (
            n1,
            Message::VersionReply {
                firmware: FwVersion {
                    major: 255,
                    minor: 254,
                    patch: 253,
                },
                protocol_hash: vlca_protocol::PROTOCOL_HASH,
            },
            false,
        ),
    ];
    for i in 0..u32::from(vlca_protocol::TELEMETRY_SLOT_COUNT) {
        v.push((
            n15,
            Message::Telemetry(Telemetry::from_snapshot(&snap, i)),
            false,
        ));
    }
    // Every message's golden cases too, so a new table entry is round-tripped without a
    // hand-written sample here.
    v.extend(
        vlca_protocol::gen::golden_cases()
            .into_iter()
            .map(|c| (c.node, c.msg, c.fd)),
    );
    v
}

#[test]
fn round_trip_every_message() {
    let all = every_message();
    for k in MessageKind::ALL {
        assert!(
            all.iter().any(|(_, m, _)| m.kind() == k),
            "no round trip for {k:?}"
        );
    }
    for (node, msg, fd) in &all {
        check_round_trip(*node, msg, *fd).unwrap_or_else(|e| panic!("{}: {e}", msg.name()));
        if !msg.kind().def().fd_only {
            // The same message in the other framing.
            check_round_trip(*node, msg, !fd).unwrap_or_else(|e| panic!("{}: {e}", msg.name()));
        }
    }
}

#[test]
fn param_nan_survives_the_wire() {
    let n1 = NodeId::actuator(1).unwrap();
    let frame = encode(
        n1,
        &Message::ParamWrite {
            id: 1,
            value: f32::NAN,
        },
        false,
    )
    .unwrap();
    match decode(&frame) {
        Ok((_, Message::ParamWrite { value, .. })) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }
}

fn wide(field: &'static Field) -> impl Strategy<Value = f32> {
    // Up to twice the range, so saturation is exercised too.
    let (lo, hi) = field.value_range();
    (2.0 * lo.min(-1.0))..(2.0 * hi.max(1.0))
}

fn arb_status() -> impl Strategy<Value = NodeStatus> {
    (
        prop::sample::select(NodeState::ALL.to_vec()),
        prop::sample::select(ControlMode::ALL.to_vec()),
        prop::sample::select(ForceController::ALL.to_vec()),
        prop::sample::select(FaultCode::ALL.to_vec()),
    )
        .prop_map(|(state, mode, controller, fault)| NodeStatus {
            state,
            mode,
            controller,
            fault,
        })
}

fn arb_snapshot() -> impl Strategy<Value = TelemetrySnapshot> {
    (
        (
            wide(&f::FD_FORCE),
            wide(&f::FD_LOAD),
            wide(&f::FD_MPOS),
            wide(&f::FD_MVEL),
            wide(&f::FD_JPOS),
            wide(&f::FD_JVEL),
        ),
        (
            wide(&f::FD_IQ),
            wide(&f::FD_BUS),
            wide(&f::FD_TW),
            wide(&f::FD_TH),
            prop_oneof![wide(&f::FD_TTD), Just(f32::INFINITY)],
            prop_oneof![wide(&f::FD_AGE), Just(f32::INFINITY)],
        ),
        any::<u16>(),
        arb_status(),
    )
        .prop_map(
            |((a, b, c, d, e, g), (h, i, j, k, l, m), sequence, status)| TelemetrySnapshot {
                force_n: a,
                load_cell_n: b,
                motor_pos_rad: c,
                motor_vel_rad_s: d,
                joint_pos_rad: e,
                joint_vel_rad_s: g,
                i_q_a: h,
                bus_v: i,
                winding_temp_c: j,
                housing_temp_c: k,
                time_to_derate_s: l,
                command_age_s: m,
                sequence,
                status,
            },
        )
}

fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        Just(Message::EmergencyStop),
        Just(Message::VersionQuery),
        (
            prop::sample::select(FaultCode::ALL.to_vec()),
            prop::sample::select(NodeState::ALL.to_vec()),
            any::<u16>(),
            any::<u32>()
        )
            .prop_map(|(code, state, detail, uptime_ms)| Message::Fault {
                code,
                state,
                detail,
                uptime_ms
            }),
        prop::sample::select(NmtCommand::ALL.to_vec()).prop_map(Message::Nmt),
        (0u8..=15, any::<[i16; 4]>())
            .prop_map(|(group, values)| Message::GroupSetpoint { group, values }),
        wide(&f::CUR_I_Q).prop_map(|i_q_a| Message::CurrentSetpoint { i_q_a }),
        (wide(&f::FORCE_SP), wide(&f::FORCE_FF))
            .prop_map(|(force_n, ff_n)| Message::ForceSetpoint { force_n, ff_n }),
        (wide(&f::JPOS_POS), wide(&f::JPOS_VEL), wide(&f::JPOS_FF)).prop_map(
            |(pos_rad, vel_rad_s, ff_torque_nm)| Message::JointPositionSetpoint {
                pos_rad,
                vel_rad_s,
                ff_torque_nm
            }
        ),
        (wide(&f::MPOS_POS), wide(&f::MPOS_VEL), wide(&f::MPOS_FF)).prop_map(
            |(pos_rad, vel_rad_s, current_ff_a)| Message::MotorPositionSetpoint {
                pos_rad,
                vel_rad_s,
                current_ff_a,
            }
        ),
        (
            wide(&f::IMP_K),
            wide(&f::IMP_B),
            wide(&f::IMP_POS),
            wide(&f::IMP_FF)
        )
            .prop_map(|(k, b, s, ff)| Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: k,
                damping_nms_per_rad: b,
                setpoint_rad: s,
                ff_torque_nm: ff
            }),
        prop::sample::select(ForceController::ALL.to_vec())
            .prop_map(|controller| Message::SelectController { controller }),
        (
            arb_snapshot(),
            any::<u32>(),
            wide(&f::TM_FORCE),
            wide(&f::TM_JPOS),
            wide(&f::TM_JVEL)
        )
            .prop_map(|(s, i, force, pos, vel)| {
                let mut t = Telemetry::from_snapshot(&s, i);
                t.force_n = force;
                t.joint_pos_rad = pos;
                t.joint_vel_rad_s = vel;
                Message::Telemetry(t)
            }),
        arb_snapshot().prop_map(Message::TelemetryFd),
        any::<u8>().prop_map(|id| Message::ParamRead { id }),
        (any::<u8>(), -1.0e9f32..1.0e9).prop_map(|(id, value)| Message::ParamWrite { id, value }),
        any::<u32>().prop_map(|key| Message::ParamSave { key }),
        (
            any::<u8>(),
            prop::sample::select(ParamStatus::ALL.to_vec()),
            -1.0e9f32..1.0e9
        )
            .prop_map(|(id, status, value)| Message::ParamAck { id, status, value }),
        (arb_status(), any::<bool>(), any::<u32>(), any::<u16>()).prop_map(
            |(status, bench, uptime_ms, instance)| Message::Heartbeat {
                status,
                bench,
                uptime_ms,
                instance,
            }
        ),
        (any::<[u8; 3]>(), any::<u32>()).prop_map(|(v, protocol_hash)| Message::VersionReply {
            firmware: FwVersion {
                major: v[0],
                minor: v[1],
                patch: v[2]
            },
            protocol_hash
        }),
    ]
}

/// A node the message may legally be sent to or from.
fn legal_node(msg: &Message, pick: u8) -> NodeId {
    use vlca_protocol::schema::Addressing;
    match msg.kind().def().addressing {
        Addressing::Broadcast | Addressing::Group => NodeId::BROADCAST,
        Addressing::NodeOrAll => NodeId::new(pick % 16).unwrap(),
        Addressing::Node => NodeId::actuator(1 + pick % 15).unwrap(),
    }
}

fn arb_frame_any() -> impl Strategy<Value = (u16, Vec<u8>, bool)> {
    prop_oneof![
        (
            0u16..=0x7FF,
            prop::collection::vec(any::<u8>(), 0..=8),
            any::<bool>()
        ),
        (
            0u16..=0x7FF,
            prop::sample::select(FD_LENGTHS.to_vec()),
            any::<[u8; 64]>()
        )
            .prop_map(|(id, len, buf)| (id, buf[..len].to_vec(), true)),
    ]
}

/// Frames with a valid kind and its exact length, so decoding gets past the first checks.
fn arb_frame_plausible() -> impl Strategy<Value = (u16, Vec<u8>, bool)> {
    (0..MESSAGES.len(), 0u8..16, any::<[u8; 64]>(), any::<bool>()).prop_map(|(i, low, buf, fd)| {
        let def = &MESSAGES[i];
        let fd = fd || def.fd_only;
        (
            def.kind.can_id(low),
            buf[..usize::from(def.len)].to_vec(),
            fd,
        )
    })
}

fn decode_never_panics(id: u16, data: &[u8], fd: bool) -> Result<(), TestCaseError> {
    let Ok(frame) = CanFrame::from_parts(id, data, fd) else {
        return Ok(());
    };
    match decode(&frame) {
        Ok((node, msg)) => {
            // Whatever decodes re-encodes, to the same id and length.
            let again = encode(node, &msg, frame.is_fd())
                .map_err(|e| TestCaseError::fail(format!("{msg:?}: {e}")))?;
            prop_assert_eq!(again.id(), frame.id());
            prop_assert_eq!(again.len(), frame.len());
        }
        Err(
            DecodeError::WrongLength
            | DecodeError::UnknownId
            | DecodeError::OutOfRangeEnum
            | DecodeError::ReservedBits
            | DecodeError::Checksum,
        ) => {}
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn encode_decode_is_identity_within_resolution(msg in arb_message(), pick in any::<u8>(), fd in any::<bool>()) {
        let fd = fd || msg.kind().def().fd_only;
        check_round_trip(legal_node(&msg, pick), &msg, fd)?;
    }

    #[test]
    fn decoding_arbitrary_frames_never_panics((id, data, fd) in arb_frame_any()) {
        decode_never_panics(id, &data, fd)?;
    }

    #[test]
    fn decoding_plausible_frames_never_panics((id, data, fd) in arb_frame_plausible()) {
        decode_never_panics(id, &data, fd)?;
    }

    #[test]
    fn non_finite_setpoints_are_refused(pick in 0usize..3, node in 1u8..=15) {
        let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][pick];
        let n = NodeId::actuator(node).unwrap();
        let msgs = [
            Message::CurrentSetpoint { i_q_a: bad },
            Message::ForceSetpoint { force_n: 1.0, ff_n: bad },
            Message::JointPositionSetpoint { pos_rad: bad, vel_rad_s: 0.0, ff_torque_nm: 0.0 },
            Message::MotorPositionSetpoint { pos_rad: 0.0, vel_rad_s: bad, current_ff_a: 0.0 },
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 1.0, damping_nms_per_rad: bad, setpoint_rad: 0.0, ff_torque_nm: 0.0,
            },
        ];
        for m in msgs {
            prop_assert!(matches!(encode(n, &m, false), Err(vlca_protocol::EncodeError::NonFinite(_))));
        }
    }
}

/// Every single-bit error in a protected setpoint's payload is refused by the end-to-end check
/// (docs/protocol.md, "Encoding rules"), so a frame corrupted past the bus's CRC-15 is dropped
/// instead of followed; so is a frame whose id was corrupted to another node of the same kind.
#[test]
fn the_end_to_end_check_refuses_every_single_bit_error_of_a_setpoint() {
    let node = NodeId::actuator(2).unwrap();
    for msg in [
        Message::ForceSetpoint {
            force_n: 1234.5,
            ff_n: -20.0,
        },
        Message::CurrentSetpoint { i_q_a: -7.25 },
        Message::JointPositionSetpoint {
            pos_rad: 0.3,
            vel_rad_s: -2.0,
            ff_torque_nm: 12.0,
        },
    ] {
        for fd in [false, true] {
            let frame = encode(node, &msg, fd).unwrap();
            let (n, m) = decode(&frame).unwrap();
            assert_eq!((n, encode(n, &m, fd).unwrap()), (node, frame));
            let data = frame.data().to_vec();
            for byte in 0..data.len() {
                for bit in 0..8 {
                    let mut d = data.clone();
                    d[byte] ^= 1 << bit;
                    let bad = CanFrame::from_parts(frame.id().raw(), &d, fd).unwrap();
                    assert!(
                        decode(&bad).is_err(),
                        "{msg:?}: flip of byte {byte} bit {bit} decoded"
                    );
                }
            }
            // The same payload under another node's id: the id is covered too.
            let other = CanFrame::from_parts(frame.id().raw() ^ 0x1, &data, fd).unwrap();
            assert_eq!(decode(&other), Err(DecodeError::Checksum));
        }
    }
}

#[test]
fn the_end_to_end_check_refuses_every_single_bit_error_of_an_fd_setpoint() {
    // The CAN FD forms (docs/protocol.md, "End-to-end protection"): a flip of any bit of the
    // payload, the counter, the reserved bytes or the check itself is refused, so neither a
    // wrong value nor a wrong counter (a repetition passed off as new) is taken.
    let node = NodeId::actuator(2).unwrap();
    let classic = [
        Message::GroupSetpoint {
            group: 5,
            values: [1200, -3, i16::MIN, 77],
        },
        Message::CurrentSetpoint { i_q_a: -7.25 },
        Message::ForceSetpoint {
            force_n: 1234.5,
            ff_n: -20.0,
        },
        Message::JointPositionSetpoint {
            pos_rad: 0.3,
            vel_rad_s: -2.0,
            ff_torque_nm: 12.0,
        },
        Message::MotorPositionSetpoint {
            pos_rad: -123.4,
            vel_rad_s: 55.0,
            current_ff_a: 2.5,
        },
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: 250.0,
            damping_nms_per_rad: 4.5,
            setpoint_rad: -0.4,
            ff_torque_nm: 3.0,
        },
    ];
    for c in classic {
        for counter in [0u8, 1, 128, 255] {
            let msg = fd_form(&c, counter).unwrap();
            let to = match msg {
                Message::GroupSetpointFd { .. } => NodeId::BROADCAST,
                _ => node,
            };
            assert_eq!(
                encode(to, &msg, false),
                Err(vlca_protocol::EncodeError::NeedsFd)
            );
            let frame = encode(to, &msg, true).unwrap();
            let (n, m) = decode(&frame).unwrap();
            assert_eq!(counter_slot(&m).map(|s| s.1), Some(counter));
            assert_eq!((n, encode(n, &m, true).unwrap()), (to, frame));
            let data = frame.data().to_vec();
            for byte in 0..data.len() {
                for bit in 0..8 {
                    let mut d = data.clone();
                    d[byte] ^= 1 << bit;
                    let bad = CanFrame::from_parts(frame.id().raw(), &d, true).unwrap();
                    assert!(
                        decode(&bad).is_err(),
                        "{msg:?}: flip of byte {byte} bit {bit} decoded"
                    );
                }
            }
            // The same payload under another node's (or group's) id: the id is covered too.
            let other = CanFrame::from_parts(frame.id().raw() ^ 0x1, &data, true).unwrap();
            assert_eq!(decode(&other), Err(DecodeError::Checksum));
            // And the FD form never passes as classic framing.
            let classic_framed = CanFrame::from_parts(frame.id().raw(), &data, false);
            if let Ok(f) = classic_framed {
                assert_eq!(decode(&f), Err(DecodeError::WrongLength));
            }
        }
    }
}
