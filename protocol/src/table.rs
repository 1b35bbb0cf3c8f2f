//! The message table: one entry per message, and everything else follows from it.
//!
//! Each entry of the `messages!` table below gives, in one place:
//! - the kind number and its documentation (the [`MessageKind`] variant),
//! - the schema row ([`MessageDef`] in [`MESSAGES`]: length, framing, addressing, direction,
//!   description) and its field constants (in [`fields`]),
//! - the [`Message`] variant,
//! - how the variant writes its fields (`write`) and reads them back (`read`), through the
//!   [`FieldSink`] / [`FieldSource`] pair that the encoder, the decoder and the Python codec all
//!   implement,
//! - its golden bytes (the cases that `docs/protocol.md` lists and the generator test checks).
//!
//! A new message is one entry here plus the code that handles it. `docs/architecture.md`
//! ("Adding a message") shows a real addition.
//!
//! The table is `no_std` and heap-free; `read` and `write` call the sink or source once per
//! field and never index, so no input panics.

use crate::fault::FaultCode;
use crate::message::{Telemetry, TelemetrySlot, TelemetrySnapshot};
use crate::scale as s;
use crate::schema::{Addressing, Direction, Field, MessageDef, FAULT_NAMES, TELEMETRY_SLOT_NAMES};
use crate::types::{
    CommissionStep, ControlMode, ForceController, FwVersion, NmtCommand, NodeState, NodeStatus,
    ParamStatus,
};
use crate::update::{UpdateCommand, UpdatePhase, UpdateStatus};
#[cfg(any(test, feature = "std"))]
use crate::{
    gen::{tm, GoldenCase, FD_BLOCK, SNAPSHOT, STATUS},
    param::{ParamId, PARAM_ACK_SAVE_ID, PARAM_SAVE_KEY},
    types::NodeId,
};

/// Where [`Message::read`] takes its field values from: the payload bytes (the decoder), or
/// named values (the Python codec).
pub trait FieldSource {
    /// Why a value is not available.
    type Error;
    /// The physical value of a scaled or `f32` field.
    fn phys(&mut self, field: &'static Field) -> Result<f32, Self::Error>;
    /// The raw value of an integer or enumeration field.
    fn int(&mut self, field: &'static Field) -> Result<i64, Self::Error>;
    /// The error for an enumeration number that names no member.
    fn invalid(&mut self, field: &'static Field) -> Self::Error;
}

/// Where [`Message::write`] puts its field values: the payload bytes (the encoder), or named
/// values (the Python codec).
pub trait FieldSink {
    /// Why a value cannot be taken.
    type Error;
    /// A physical value for a scaled or `f32` field.
    fn phys(&mut self, field: &'static Field, value: f32) -> Result<(), Self::Error>;
    /// A raw value for an integer or enumeration field.
    fn int(&mut self, field: &'static Field, raw: i64) -> Result<(), Self::Error>;
}

/// Reads an enumeration field and converts it with `from`; a number that names no member is
/// the source's `invalid` error.
fn en<S: FieldSource + ?Sized, T>(
    s: &mut S,
    field: &'static Field,
    from: fn(u8) -> Option<T>,
) -> Result<T, S::Error> {
    let raw = s.int(field)?;
    match u8::try_from(raw).ok().and_then(from) {
        Some(v) => Ok(v),
        None => Err(s.invalid(field)),
    }
}

/// Reads the four status fields (state, mode, controller, fault).
fn read_status<S: FieldSource + ?Sized>(
    s: &mut S,
    [state, mode, controller, fault]: [&'static Field; 4],
) -> Result<NodeStatus, S::Error> {
    Ok(NodeStatus {
        state: en(s, state, NodeState::from_u8)?,
        mode: en(s, mode, ControlMode::from_u8)?,
        controller: en(s, controller, ForceController::from_u8)?,
        fault: en(s, fault, FaultCode::from_code)?,
    })
}

/// Writes the four status fields (state, mode, controller, fault).
fn write_status<S: FieldSink + ?Sized>(
    s: &mut S,
    [state, mode, controller, fault]: [&'static Field; 4],
    st: &NodeStatus,
) -> Result<(), S::Error> {
    s.int(state, i64::from(st.state.number()))?;
    s.int(mode, i64::from(st.mode.number()))?;
    s.int(controller, i64::from(st.controller.number()))?;
    s.int(fault, i64::from(st.fault.code()))
}

/// Writes a block's bytes into `fields`, each a little-endian run of `bits / 8` bytes (a short
/// `data` leaves the remaining fields zero).
fn write_block<S: FieldSink + ?Sized>(
    s: &mut S,
    fields: &'static [Field],
    data: &[u8],
) -> Result<(), S::Error> {
    let mut rest = data;
    for f in fields {
        let (chunk, tail) = rest.split_at(usize::from(f.bits / 8).min(rest.len()));
        let raw = chunk
            .iter()
            .rev()
            .fold(0i64, |acc, b| (acc << 8) | i64::from(*b));
        s.int(f, raw)?;
        rest = tail;
    }
    Ok(())
}

/// Reads `fields` back into a block's bytes (the inverse of [`write_block`]).
fn read_block<S: FieldSource + ?Sized>(
    s: &mut S,
    fields: &'static [Field],
    data: &mut [u8],
) -> Result<(), S::Error> {
    let mut rest = data;
    for f in fields {
        let raw = s.int(f)?;
        let n = usize::from(f.bits / 8).min(rest.len());
        let (chunk, tail) = core::mem::take(&mut rest).split_at_mut(n);
        for (i, b) in chunk.iter_mut().enumerate() {
            *b = (raw >> (8 * i)) as u8;
        }
        rest = tail;
    }
    Ok(())
}

/// Defines every message from one entry each (see the module docs for what an entry yields).
///
/// An entry reads:
///
/// ```text
/// /// Doc of the kind and the variant.
/// Name { variant fields } = 0xKIND {
///     len: 8, classic | fd_only, Node | NodeOrAll | Group | Broadcast, HostToNode | NodeToHost,
///     doc: "schema description (DBC comment, docs table)",
///     fields: [NEW_FIELD = Field::integer(..), SHARED_FIELD, ..],
///     write(sink) Message::Name { .. } => { sink.int(&NEW_FIELD, ..)?; },
///     read(source, low) Message::Name { .. },
///     golden: ["label", node 1, classic, 0x0b1, "payload hex" => Message::Name { .. };],
/// }
/// ```
///
/// A field written `NAME = expr` is defined here (a constant in [`fields`]); a bare `NAME`
/// reuses one defined by another entry. `low` is the 4-bit low part of the CAN id (the group
/// of a group message).
macro_rules! messages {
    (@fd classic) => { false };
    (@fd fd_only) => { true };
    (@field $(#[$m:meta])* $name:ident = $e:expr) => { $(#[$m])* pub const $name: Field = $e; };
    (@field $(#[$m:meta])* $name:ident) => {};
    (
        fields_preamble { $($preamble:item)* }
        $(
            $(#[$doc:meta])*
            $name:ident $( ( $($tuple:tt)* ) )? $( { $($body:tt)* } )? = $kind:literal {
                len: $len:literal, $framing:ident, $addr:ident, $dir:ident,
                doc: $mdoc:expr,
                fields: [ $( $(#[$fdoc:meta])* $fname:ident $(= $fexpr:expr)? ),* $(,)? ],
                write($w:ident) $wpat:pat => $wbody:block,
                read($r:ident, $low:ident) $rbody:expr,
                golden: [ $(
                    $glabel:literal, node $gnode:literal, $gframing:ident, $gid:literal,
                    $ghex:expr => $gmsg:expr;
                )* ],
            }
        )*
    ) => {
        /// Field constants, one per wire field: the schema rows of [`MESSAGES`], and what
        /// [`Message::write`] and [`Message::read`] address.
        pub mod fields {
            #[allow(unused_imports)]
            use super::*;
            $($preamble)*
            $( $( messages!(@field $(#[$fdoc])* $fname $(= $fexpr)?); )* )*
        }
        use fields::*;

        /// The 7-bit message kind: the high bits of the CAN id. Lower kinds win arbitration.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum MessageKind {
            $( $(#[$doc])* $name = $kind, )*
        }

        /// Position of each kind in [`MESSAGES`] (declaration order).
        #[allow(dead_code)]
        #[repr(usize)]
        enum Position {
            $( $name, )*
        }

        /// Number of messages.
        const COUNT: usize = [$( Position::$name ),*].len();

        impl MessageKind {
            /// Every kind, in id order.
            pub const ALL: [MessageKind; COUNT] = [$( MessageKind::$name ),*];

            /// The definition of this kind.
            pub const fn def(self) -> &'static MessageDef {
                match self {
                    $( MessageKind::$name => &MESSAGES[Position::$name as usize], )*
                }
            }
        }

        /// Every message definition, in id order (index = position in [`MessageKind::ALL`]).
        pub static MESSAGES: [MessageDef; COUNT] = [$(
            MessageDef {
                kind: MessageKind::$name,
                name: stringify!($name),
                len: $len,
                fd_only: messages!(@fd $framing),
                addressing: Addressing::$addr,
                direction: Direction::$dir,
                fields: &[$( $fname ),*],
                doc: crate::schema::host_only($mdoc),
            },
        )*];

        /// Every protocol message (the representation; [`crate::encode`] and
        /// [`crate::decode`] convert to frames).
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub enum Message {
            $( $(#[$doc])* $name $( ( $($tuple)* ) )? $( { $($body)* } )?, )*
        }

        impl Message {
            /// The message kind (high 7 bits of the CAN id).
            pub const fn kind(&self) -> MessageKind {
                match self {
                    $( Message::$name { .. } => MessageKind::$name, )*
                }
            }

            /// Hands every field present in this message to `sink`, in schema order (only the
            /// carried slot of a multiplexed message).
            pub fn write<S: FieldSink>(&self, sink: &mut S) -> Result<(), S::Error> {
                match self {
                    $( $wpat => {
                        #[allow(unused_variables)]
                        let $w = &mut *sink;
                        $wbody
                    } )*
                }
                Ok(())
            }

            /// Builds a message of `kind` from the values `source` gives; `low` is the low
            /// part of the CAN id (the group of a group message).
            pub fn read<S: FieldSource>(
                kind: MessageKind,
                low: u8,
                source: &mut S,
            ) -> Result<Message, S::Error> {
                Ok(match kind {
                    $( MessageKind::$name => {
                        #[allow(unused_variables)]
                        let $r = &mut *source;
                        #[allow(unused_variables)]
                        let $low = low;
                        $rbody
                    } )*
                })
            }
        }

        /// Every golden case, message by message in id order: at least one per kind.
        #[cfg(any(test, feature = "std"))]
        pub fn golden_cases() -> std::vec::Vec<GoldenCase> {
            std::vec![$( $(
                GoldenCase {
                    label: $glabel,
                    node: NodeId::new($gnode).unwrap_or(NodeId::BROADCAST),
                    msg: $gmsg,
                    fd: messages!(@fd $gframing),
                    id: $gid,
                    hex: $ghex,
                },
            )* )*]
        }
    };
}

messages! {
    fields_preamble {
        /// A node-state field (3 bits) at bit `at`.
        const fn state_at(at: u16) -> Field {
            Field::enumerated("state", at, 3, &NodeState::NAMES, "node state")
        }
        /// A control-mode field (3 bits) at bit `at`.
        const fn mode_at(at: u16) -> Field {
            Field::enumerated("mode", at, 3, &ControlMode::NAMES, "active control mode")
        }
        /// A force-controller field (2 bits) at bit `at`.
        const fn controller_at(at: u16) -> Field {
            Field::enumerated(
                "controller",
                at,
                2,
                &ForceController::NAMES,
                "selected force controller",
            )
        }
        /// A latched-fault field (8 bits) at bit `at`.
        const fn fault_at(at: u16) -> Field {
            Field::enumerated("fault", at, 8, &FAULT_NAMES, "latched fault code")
        }
        /// Group setpoint slots 0..3.
        pub const GROUP_SLOTS: [Field; 4] = [GROUP_SLOT0, GROUP_SLOT1, GROUP_SLOT2, GROUP_SLOT3];
        /// The block fields of `UpdateData`, in byte order.
        pub const UPDATE_DATA_FIELDS: [Field; 2] = [UPD_D0, UPD_D1];
        /// The block fields of `UpdateDataFd`, in byte order.
        pub const UPDATE_DATA_FD_FIELDS: [Field; 16] = [
            UPD_FD_W0, UPD_FD_W1, UPD_FD_W2, UPD_FD_W3, UPD_FD_W4, UPD_FD_W5, UPD_FD_W6, UPD_FD_W7,
            UPD_FD_W8, UPD_FD_W9, UPD_FD_W10, UPD_FD_W11, UPD_FD_W12, UPD_FD_W13, UPD_FD_W14,
            UPD_FD_W15,
        ];
    }

    /// Emergency stop (id 0x000, the highest priority).
    EmergencyStop = 0x00 {
        len: 0, classic, Broadcast, HostToNode,
        doc: "every node faults with emergency_stop and switches its bridge off",
        fields: [],
        write(w) Message::EmergencyStop => {},
        read(r, low) Message::EmergencyStop,
        golden: [
            "EmergencyStop", node 0, classic, 0x000, "" => Message::EmergencyStop;
        ],
    }

    /// Fault frame, sent on the transition into a fault.
    Fault {
        /// The fault raised.
        code: FaultCode,
        /// State after the transition.
        state: NodeState,
        /// Fault-specific detail (e.g. the offending raw value), 0 when unused.
        detail: u16,
        /// Uptime at the transition, ms.
        uptime_ms: u32,
    } = 0x01 {
        len: 8, classic, Node, NodeToHost,
        doc: "sent once on every transition into a fault",
        fields: [
            /// Fault: the code.
            FAULT_CODE = Field::enumerated("code", 0, 8, &FAULT_NAMES, "the fault that was raised"),
            /// Fault: state after the transition.
            FAULT_STATE = Field::enumerated(
                "state",
                8,
                8,
                &NodeState::NAMES,
                "node state after the transition",
            ),
            /// Fault: fault-specific detail.
            FAULT_DETAIL = Field::integer(
                "detail",
                16,
                16,
                false,
                "fault-specific detail (e.g. the offending raw value)",
            ),
            /// Fault: uptime at the transition.
            FAULT_UPTIME = Field::integer("uptime_ms", 32, 32, false, "uptime at the transition, ms"),
        ],
        write(w) Message::Fault { code, state, detail, uptime_ms } => {
            w.int(&FAULT_CODE, i64::from(code.code()))?;
            w.int(&FAULT_STATE, i64::from(state.number()))?;
            w.int(&FAULT_DETAIL, i64::from(*detail))?;
            w.int(&FAULT_UPTIME, i64::from(*uptime_ms))?;
        },
        read(r, low) Message::Fault {
            code: en(r, &FAULT_CODE, FaultCode::from_code)?,
            state: en(r, &FAULT_STATE, NodeState::from_u8)?,
            detail: r.int(&FAULT_DETAIL)? as u16,
            uptime_ms: r.int(&FAULT_UPTIME)? as u32,
        },
        golden: [
            "Fault over_current, state fault, detail 0x1234, 123456 ms", node 1, classic, 0x011,
            "01 04 34 12 40 e2 01 00" => Message::Fault {
                code: FaultCode::OverCurrent,
                state: NodeState::Fault,
                detail: 0x1234,
                uptime_ms: 123_456,
            };
        ],
    }

    /// Node management: enable, disable, clear faults.
    Nmt(NmtCommand) = 0x02 {
        len: 1, classic, NodeOrAll, HostToNode,
        doc: "enable, disable or clear faults; node 0 addresses every node",
        fields: [
            /// Nmt: the command.
            NMT_COMMAND = Field::enumerated(
                "command",
                0,
                8,
                &NmtCommand::NAMES,
                "node-management command",
            ),
        ],
        write(w) Message::Nmt(cmd) => { w.int(&NMT_COMMAND, i64::from(cmd.number()))?; },
        read(r, low) Message::Nmt(en(r, &NMT_COMMAND, NmtCommand::from_u8)?),
        golden: [
            "Nmt enable", node 1, classic, 0x021, "01" => Message::Nmt(NmtCommand::Enable);
            "Nmt disable, all nodes", node 0, classic, 0x020, "02"
                => Message::Nmt(NmtCommand::Disable);
            "Nmt clear_faults", node 2, classic, 0x022, "03"
                => Message::Nmt(NmtCommand::ClearFaults);
        ],
    }

    /// Up to four nodes' primary setpoints, raw counts; the scale follows each receiving node's
    /// mode ([`ControlMode::group_scale`]); [`crate::scale::GROUP_SLOT_EMPTY`] = no setpoint.
    GroupSetpoint {
        /// Group number 0..=15 (the low 4 id bits).
        group: u8,
        /// Slot values, counts.
        values: [i16; 4],
    } = 0x03 {
        len: 8, classic, Group, HostToNode,
        doc: "primary setpoints of up to four nodes (ParamId::GroupId/GroupSlot); \
              scale follows each node's mode; -32768 = no setpoint",
        fields: [
            /// Group setpoint slot 0.
            GROUP_SLOT0 = Field::integer("slot0", 0, 16, true, "slot 0 setpoint, counts"),
            /// Group setpoint slot 1.
            GROUP_SLOT1 = Field::integer("slot1", 16, 16, true, "slot 1 setpoint, counts"),
            /// Group setpoint slot 2.
            GROUP_SLOT2 = Field::integer("slot2", 32, 16, true, "slot 2 setpoint, counts"),
            /// Group setpoint slot 3.
            GROUP_SLOT3 = Field::integer("slot3", 48, 16, true, "slot 3 setpoint, counts"),
        ],
        write(w) Message::GroupSetpoint { values: [a, b, c, d], .. } => {
            w.int(&GROUP_SLOT0, i64::from(*a))?;
            w.int(&GROUP_SLOT1, i64::from(*b))?;
            w.int(&GROUP_SLOT2, i64::from(*c))?;
            w.int(&GROUP_SLOT3, i64::from(*d))?;
        },
        read(r, low) Message::GroupSetpoint {
            group: low,
            values: [
                r.int(&GROUP_SLOT0)? as i16,
                r.int(&GROUP_SLOT1)? as i16,
                r.int(&GROUP_SLOT2)? as i16,
                r.int(&GROUP_SLOT3)? as i16,
            ],
        },
        golden: [
            "GroupSetpoint g0 [400, -400, empty, 0]", node 0, classic, 0x030,
            "90 01 70 fe 00 80 00 00" => Message::GroupSetpoint {
                group: 0,
                values: [400, -400, crate::scale::GROUP_SLOT_EMPTY, 0],
            };
        ],
    }

    /// Current mode: q-axis current, A.
    CurrentSetpoint {
        /// q-axis current, A.
        i_q_a: f32,
    } = 0x04 {
        len: 3, classic, Node, HostToNode,
        doc: "current mode: q-axis current",
        fields: [
            /// Current setpoint.
            CUR_I_Q = Field::scaled("i_q_a", 0, 16, true, s::CURRENT_A, "A", "q-axis current"),
            /// End-to-end check.
            CUR_E2E = Field::crc8("e2e_crc", 16, "CRC-8/AUTOSAR of the id and bytes 0..1"),
        ],
        write(w) Message::CurrentSetpoint { i_q_a } => { w.phys(&CUR_I_Q, *i_q_a)?; },
        read(r, low) Message::CurrentSetpoint { i_q_a: r.phys(&CUR_I_Q)? },
        golden: [
            "CurrentSetpoint 2.5 A", node 2, classic, 0x042, "e2 04 38"
                => Message::CurrentSetpoint { i_q_a: 2.5 };
        ],
    }

    /// Force mode: elastomer force, N, with feed-forward, N.
    ForceSetpoint {
        /// Elastomer force setpoint, N.
        force_n: f32,
        /// Feed-forward force, N.
        ff_n: f32,
    } = 0x05 {
        len: 5, classic, Node, HostToNode,
        doc: "force mode: elastomer force with feed-forward",
        fields: [
            /// Force setpoint.
            FORCE_SP = Field::scaled("force_n", 0, 16, true, s::FORCE_N, "N", "elastomer force"),
            /// Force feed-forward.
            FORCE_FF = Field::scaled("ff_n", 16, 16, true, s::FORCE_N, "N", "force feed-forward"),
            /// End-to-end check.
            FORCE_E2E = Field::crc8("e2e_crc", 32, "CRC-8/AUTOSAR of the id and bytes 0..3"),
        ],
        write(w) Message::ForceSetpoint { force_n, ff_n } => {
            w.phys(&FORCE_SP, *force_n)?;
            w.phys(&FORCE_FF, *ff_n)?;
        },
        read(r, low) Message::ForceSetpoint {
            force_n: r.phys(&FORCE_SP)?,
            ff_n: r.phys(&FORCE_FF)?,
        },
        golden: [
            "ForceSetpoint 120 N, ff 5 N", node 2, classic, 0x052, "e0 01 14 00 fd"
                => Message::ForceSetpoint { force_n: 120.0, ff_n: 5.0 };
            "ForceSetpoint 120 N, ff 5 N (FD framing)", node 2, fd_only, 0x052, "e0 01 14 00 fd"
                => Message::ForceSetpoint { force_n: 120.0, ff_n: 5.0 };
        ],
    }

    /// Joint-position mode.
    JointPositionSetpoint {
        /// Joint position, rad.
        pos_rad: f32,
        /// Joint velocity, rad/s.
        vel_rad_s: f32,
        /// Feed-forward joint torque, N·m.
        ff_torque_nm: f32,
    } = 0x06 {
        len: 7, classic, Node, HostToNode,
        doc: "joint-position mode",
        fields: [
            /// Joint position setpoint.
            JPOS_POS = Field::scaled(
                "pos_rad", 0, 16, true, s::JOINT_POS_RAD, "rad", "joint position",
            ),
            /// Joint velocity setpoint.
            JPOS_VEL = Field::scaled(
                "vel_rad_s", 16, 16, true, s::JOINT_VEL_RAD_S, "rad/s", "joint velocity",
            ),
            /// Joint feed-forward torque.
            JPOS_FF = Field::scaled(
                "ff_torque_nm", 32, 16, true, s::TORQUE_NM, "N.m", "feed-forward joint torque",
            ),
            /// End-to-end check.
            JPOS_E2E = Field::crc8("e2e_crc", 48, "CRC-8/AUTOSAR of the id and bytes 0..5"),
        ],
        write(w) Message::JointPositionSetpoint { pos_rad, vel_rad_s, ff_torque_nm } => {
            w.phys(&JPOS_POS, *pos_rad)?;
            w.phys(&JPOS_VEL, *vel_rad_s)?;
            w.phys(&JPOS_FF, *ff_torque_nm)?;
        },
        read(r, low) Message::JointPositionSetpoint {
            pos_rad: r.phys(&JPOS_POS)?,
            vel_rad_s: r.phys(&JPOS_VEL)?,
            ff_torque_nm: r.phys(&JPOS_FF)?,
        },
        golden: [
            "JointPositionSetpoint 0.5 rad, -1 rad/s, 10 N.m", node 1, classic, 0x061,
            "88 13 18 fc e8 03 66" => Message::JointPositionSetpoint {
                pos_rad: 0.5,
                vel_rad_s: -1.0,
                ff_torque_nm: 10.0,
            };
        ],
    }

    /// Motor-position mode.
    MotorPositionSetpoint {
        /// Motor position, rad.
        pos_rad: f32,
        /// Motor velocity, rad/s.
        vel_rad_s: f32,
        /// Feed-forward q current, A (the host's inverse dynamics: gravity and acceleration of
        /// what the actuator drives; 0 for none).
        current_ff_a: f32,
    } = 0x07 {
        len: 8, classic, Node, HostToNode,
        doc: "motor-position mode",
        fields: [
            /// Motor position setpoint.
            MPOS_POS = Field::scaled(
                "pos_rad", 0, 32, true, s::MOTOR_POS_RAD, "rad", "motor position",
            ),
            /// Motor velocity setpoint.
            MPOS_VEL = Field::scaled(
                "vel_rad_s", 32, 16, true, s::MOTOR_VEL_RAD_S, "rad/s", "motor velocity",
            ),
            /// Feed-forward q current.
            MPOS_FF = Field::scaled(
                "current_ff_a", 48, 16, true, s::CURRENT_A, "A", "feed-forward q current",
            ),
        ],
        write(w) Message::MotorPositionSetpoint { pos_rad, vel_rad_s, current_ff_a } => {
            w.phys(&MPOS_POS, *pos_rad)?;
            w.phys(&MPOS_VEL, *vel_rad_s)?;
            w.phys(&MPOS_FF, *current_ff_a)?;
        },
        read(r, low) Message::MotorPositionSetpoint {
            pos_rad: r.phys(&MPOS_POS)?,
            vel_rad_s: r.phys(&MPOS_VEL)?,
            current_ff_a: r.phys(&MPOS_FF)?,
        },
        golden: [
            "MotorPositionSetpoint 100 rad, 50 rad/s, 3 A", node 1, classic, 0x071,
            "40 42 0f 00 e8 03 dc 05" => Message::MotorPositionSetpoint {
                pos_rad: 100.0,
                vel_rad_s: 50.0,
                current_ff_a: 3.0,
            };
        ],
    }

    /// Joint-impedance mode.
    JointImpedanceSetpoint {
        /// Joint stiffness, N·m/rad.
        stiffness_nm_per_rad: f32,
        /// Joint damping, N·m·s/rad.
        damping_nms_per_rad: f32,
        /// Joint position setpoint, rad.
        setpoint_rad: f32,
        /// Feed-forward joint torque, N·m.
        ff_torque_nm: f32,
    } = 0x08 {
        len: 8, classic, Node, HostToNode,
        doc: "joint-impedance mode",
        fields: [
            /// Impedance stiffness.
            IMP_K = Field::scaled(
                "stiffness_nm_per_rad", 0, 16, false, s::STIFFNESS_NM_PER_RAD, "N.m/rad",
                "joint stiffness",
            ),
            /// Impedance damping.
            IMP_B = Field::scaled(
                "damping_nms_per_rad", 16, 16, false, s::DAMPING_NMS_PER_RAD, "N.m.s/rad",
                "joint damping",
            ),
            /// Impedance setpoint.
            IMP_POS = Field::scaled(
                "setpoint_rad", 32, 16, true, s::JOINT_POS_RAD, "rad", "joint position setpoint",
            ),
            /// Impedance feed-forward torque.
            IMP_FF = Field::scaled(
                "ff_torque_nm", 48, 16, true, s::TORQUE_NM, "N.m", "feed-forward joint torque",
            ),
        ],
        write(w) Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        } => {
            w.phys(&IMP_K, *stiffness_nm_per_rad)?;
            w.phys(&IMP_B, *damping_nms_per_rad)?;
            w.phys(&IMP_POS, *setpoint_rad)?;
            w.phys(&IMP_FF, *ff_torque_nm)?;
        },
        read(r, low) Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: r.phys(&IMP_K)?,
            damping_nms_per_rad: r.phys(&IMP_B)?,
            setpoint_rad: r.phys(&IMP_POS)?,
            ff_torque_nm: r.phys(&IMP_FF)?,
        },
        golden: [
            "JointImpedanceSetpoint 200 N.m/rad, 2.5 N.m.s/rad, -0.25 rad, 1.5 N.m", node 2,
            classic, 0x082, "d0 07 fa 00 3c f6 96 00" => Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 200.0,
                damping_nms_per_rad: 2.5,
                setpoint_rad: -0.25,
                ff_torque_nm: 1.5,
            };
        ],
    }

    /// Selects the force-loop controller.
    SelectController {
        /// The controller.
        controller: ForceController,
    } = 0x09 {
        len: 1, classic, NodeOrAll, HostToNode,
        doc: "selects the force-loop controller",
        fields: [
            /// Controller selection.
            SEL_CONTROLLER = Field::enumerated(
                "controller", 0, 8, &ForceController::NAMES, "force-loop controller",
            ),
        ],
        write(w) Message::SelectController { controller } => {
            w.int(&SEL_CONTROLLER, i64::from(controller.number()))?;
        },
        read(r, low) Message::SelectController {
            controller: en(r, &SEL_CONTROLLER, ForceController::from_u8)?,
        },
        golden: [
            "SelectController pd_m_dob", node 1, classic, 0x091, "03"
                => Message::SelectController { controller: ForceController::PdMDob };
        ],
    }

    /// [`Message::GroupSetpoint`] with a sequence counter and an end-to-end check (CAN FD
    /// only): the classic payload, then the counter, then CRC-8/AUTOSAR of the id and every
    /// byte before it (docs/protocol.md, "End-to-end protection").
    GroupSetpointFd {
        /// Group number 0..=15 (the low 4 id bits).
        group: u8,
        /// Slot values, counts.
        values: [i16; 4],
        /// Sequence counter, one per group and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0A {
        len: 12, fd_only, Group, HostToNode,
        doc: "GroupSetpoint with a sequence counter and an end-to-end check",
        fields: [
            GROUP_SLOT0, GROUP_SLOT1, GROUP_SLOT2, GROUP_SLOT3,
            /// Group setpoint (FD): sequence counter.
            GROUPFD_COUNTER = Field::counter(64),
            /// Group setpoint (FD): end-to-end check.
            GROUPFD_E2E = Field::crc8("e2e_crc", 88, "CRC-8/AUTOSAR of the id and bytes 0..10"),
        ],
        write(w) Message::GroupSetpointFd { values: [a, b, c, d], counter, .. } => {
            w.int(&GROUP_SLOT0, i64::from(*a))?;
            w.int(&GROUP_SLOT1, i64::from(*b))?;
            w.int(&GROUP_SLOT2, i64::from(*c))?;
            w.int(&GROUP_SLOT3, i64::from(*d))?;
            w.int(&GROUPFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::GroupSetpointFd {
            group: low,
            values: [
                r.int(&GROUP_SLOT0)? as i16,
                r.int(&GROUP_SLOT1)? as i16,
                r.int(&GROUP_SLOT2)? as i16,
                r.int(&GROUP_SLOT3)? as i16,
            ],
            counter: r.int(&GROUPFD_COUNTER)? as u8,
        },
        golden: [
            "GroupSetpointFd g0 [400, -400, empty, 0], counter 7", node 0, fd_only, 0x0a0,
            "90 01 70 fe 00 80 00 00 07 00 00 10" => Message::GroupSetpointFd {
                group: 0,
                values: [400, -400, crate::scale::GROUP_SLOT_EMPTY, 0],
                counter: 7,
            };
        ],
    }

    /// [`Message::CurrentSetpoint`] with a sequence counter (CAN FD only).
    CurrentSetpointFd {
        /// q-axis current, A.
        i_q_a: f32,
        /// Sequence counter, one per node and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0B {
        len: 4, fd_only, Node, HostToNode,
        doc: "CurrentSetpoint with a sequence counter and an end-to-end check",
        fields: [
            CUR_I_Q,
            /// Current setpoint (FD): sequence counter.
            CURFD_COUNTER = Field::counter(16),
            /// Current setpoint (FD): end-to-end check.
            CURFD_E2E = Field::crc8("e2e_crc", 24, "CRC-8/AUTOSAR of the id and bytes 0..2"),
        ],
        write(w) Message::CurrentSetpointFd { i_q_a, counter } => {
            w.phys(&CUR_I_Q, *i_q_a)?;
            w.int(&CURFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::CurrentSetpointFd {
            i_q_a: r.phys(&CUR_I_Q)?,
            counter: r.int(&CURFD_COUNTER)? as u8,
        },
        golden: [
            "CurrentSetpointFd 2.5 A, counter 1", node 2, fd_only, 0x0b2, "e2 04 01 63"
                => Message::CurrentSetpointFd { i_q_a: 2.5, counter: 1 };
        ],
    }

    /// [`Message::ForceSetpoint`] with a sequence counter (CAN FD only).
    ForceSetpointFd {
        /// Elastomer force setpoint, N.
        force_n: f32,
        /// Feed-forward force, N.
        ff_n: f32,
        /// Sequence counter, one per node and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0C {
        len: 6, fd_only, Node, HostToNode,
        doc: "ForceSetpoint with a sequence counter and an end-to-end check",
        fields: [
            FORCE_SP, FORCE_FF,
            /// Force setpoint (FD): sequence counter.
            FORCEFD_COUNTER = Field::counter(32),
            /// Force setpoint (FD): end-to-end check.
            FORCEFD_E2E = Field::crc8("e2e_crc", 40, "CRC-8/AUTOSAR of the id and bytes 0..4"),
        ],
        write(w) Message::ForceSetpointFd { force_n, ff_n, counter } => {
            w.phys(&FORCE_SP, *force_n)?;
            w.phys(&FORCE_FF, *ff_n)?;
            w.int(&FORCEFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::ForceSetpointFd {
            force_n: r.phys(&FORCE_SP)?,
            ff_n: r.phys(&FORCE_FF)?,
            counter: r.int(&FORCEFD_COUNTER)? as u8,
        },
        golden: [
            "ForceSetpointFd 120 N, ff 5 N, counter 255", node 2, fd_only, 0x0c2,
            "e0 01 14 00 ff 0b" => Message::ForceSetpointFd { force_n: 120.0, ff_n: 5.0, counter: 255 };
        ],
    }

    /// [`Message::JointPositionSetpoint`] with a sequence counter (CAN FD only).
    JointPositionSetpointFd {
        /// Joint position, rad.
        pos_rad: f32,
        /// Joint velocity, rad/s.
        vel_rad_s: f32,
        /// Feed-forward joint torque, N·m.
        ff_torque_nm: f32,
        /// Sequence counter, one per node and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0D {
        len: 8, fd_only, Node, HostToNode,
        doc: "JointPositionSetpoint with a sequence counter and an end-to-end check",
        fields: [
            JPOS_POS, JPOS_VEL, JPOS_FF,
            /// Joint-position setpoint (FD): sequence counter.
            JPOSFD_COUNTER = Field::counter(48),
            /// Joint-position setpoint (FD): end-to-end check.
            JPOSFD_E2E = Field::crc8("e2e_crc", 56, "CRC-8/AUTOSAR of the id and bytes 0..6"),
        ],
        write(w) Message::JointPositionSetpointFd { pos_rad, vel_rad_s, ff_torque_nm, counter } => {
            w.phys(&JPOS_POS, *pos_rad)?;
            w.phys(&JPOS_VEL, *vel_rad_s)?;
            w.phys(&JPOS_FF, *ff_torque_nm)?;
            w.int(&JPOSFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::JointPositionSetpointFd {
            pos_rad: r.phys(&JPOS_POS)?,
            vel_rad_s: r.phys(&JPOS_VEL)?,
            ff_torque_nm: r.phys(&JPOS_FF)?,
            counter: r.int(&JPOSFD_COUNTER)? as u8,
        },
        golden: [
            "JointPositionSetpointFd 0.5 rad, -1 rad/s, 10 N.m, counter 0", node 1, fd_only,
            0x0d1, "88 13 18 fc e8 03 00 25" => Message::JointPositionSetpointFd {
                pos_rad: 0.5,
                vel_rad_s: -1.0,
                ff_torque_nm: 10.0,
                counter: 0,
            };
        ],
    }

    /// [`Message::MotorPositionSetpoint`] with a sequence counter and the end-to-end check its
    /// classic form has no room for (CAN FD only).
    MotorPositionSetpointFd {
        /// Motor position, rad.
        pos_rad: f32,
        /// Motor velocity, rad/s.
        vel_rad_s: f32,
        /// Feed-forward q current, A.
        current_ff_a: f32,
        /// Sequence counter, one per node and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0E {
        len: 12, fd_only, Node, HostToNode,
        doc: "MotorPositionSetpoint with a sequence counter and an end-to-end check",
        fields: [
            MPOS_POS, MPOS_VEL, MPOS_FF,
            /// Motor-position setpoint (FD): sequence counter.
            MPOSFD_COUNTER = Field::counter(64),
            /// Motor-position setpoint (FD): end-to-end check.
            MPOSFD_E2E = Field::crc8("e2e_crc", 88, "CRC-8/AUTOSAR of the id and bytes 0..10"),
        ],
        write(w) Message::MotorPositionSetpointFd { pos_rad, vel_rad_s, current_ff_a, counter } => {
            w.phys(&MPOS_POS, *pos_rad)?;
            w.phys(&MPOS_VEL, *vel_rad_s)?;
            w.phys(&MPOS_FF, *current_ff_a)?;
            w.int(&MPOSFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::MotorPositionSetpointFd {
            pos_rad: r.phys(&MPOS_POS)?,
            vel_rad_s: r.phys(&MPOS_VEL)?,
            current_ff_a: r.phys(&MPOS_FF)?,
            counter: r.int(&MPOSFD_COUNTER)? as u8,
        },
        golden: [
            "MotorPositionSetpointFd 100 rad, 50 rad/s, 3 A, counter 42", node 1, fd_only, 0x0e1,
            "40 42 0f 00 e8 03 dc 05 2a 00 00 9d" => Message::MotorPositionSetpointFd {
                pos_rad: 100.0,
                vel_rad_s: 50.0,
                current_ff_a: 3.0,
                counter: 42,
            };
        ],
    }

    /// [`Message::JointImpedanceSetpoint`] with a sequence counter and the end-to-end check its
    /// classic form has no room for (CAN FD only).
    JointImpedanceSetpointFd {
        /// Joint stiffness, N·m/rad.
        stiffness_nm_per_rad: f32,
        /// Joint damping, N·m·s/rad.
        damping_nms_per_rad: f32,
        /// Joint position setpoint, rad.
        setpoint_rad: f32,
        /// Feed-forward joint torque, N·m.
        ff_torque_nm: f32,
        /// Sequence counter, one per node and kind, +1 per frame (wraps).
        counter: u8,
    } = 0x0F {
        len: 12, fd_only, Node, HostToNode,
        doc: "JointImpedanceSetpoint with a sequence counter and an end-to-end check",
        fields: [
            IMP_K, IMP_B, IMP_POS, IMP_FF,
            /// Joint-impedance setpoint (FD): sequence counter.
            IMPFD_COUNTER = Field::counter(64),
            /// Joint-impedance setpoint (FD): end-to-end check.
            IMPFD_E2E = Field::crc8("e2e_crc", 88, "CRC-8/AUTOSAR of the id and bytes 0..10"),
        ],
        write(w) Message::JointImpedanceSetpointFd {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
            counter,
        } => {
            w.phys(&IMP_K, *stiffness_nm_per_rad)?;
            w.phys(&IMP_B, *damping_nms_per_rad)?;
            w.phys(&IMP_POS, *setpoint_rad)?;
            w.phys(&IMP_FF, *ff_torque_nm)?;
            w.int(&IMPFD_COUNTER, i64::from(*counter))?;
        },
        read(r, low) Message::JointImpedanceSetpointFd {
            stiffness_nm_per_rad: r.phys(&IMP_K)?,
            damping_nms_per_rad: r.phys(&IMP_B)?,
            setpoint_rad: r.phys(&IMP_POS)?,
            ff_torque_nm: r.phys(&IMP_FF)?,
            counter: r.int(&IMPFD_COUNTER)? as u8,
        },
        golden: [
            "JointImpedanceSetpointFd 200 N.m/rad, 2.5 N.m.s/rad, -0.25 rad, 1.5 N.m, counter 3",
            node 2, fd_only, 0x0f2, "d0 07 fa 00 3c f6 96 00 03 00 00 d9"
                => Message::JointImpedanceSetpointFd {
                stiffness_nm_per_rad: 200.0,
                damping_nms_per_rad: 2.5,
                setpoint_rad: -0.25,
                ff_torque_nm: 1.5,
                counter: 3,
            };
        ],
    }

    /// Progress and outcome of a commissioning run (`NmtCommand::Commission`).
    CommissionStatus {
        /// The step running, or how the run ended.
        step: CommissionStep,
        /// Progress through the whole run, percent (0..=100).
        progress_pct: u8,
        /// The fault that stopped the run (`FaultCode::None` unless `step` is `Failed`).
        fault: FaultCode,
    } = 0x24 {
        len: 3, classic, Node, NodeToHost,
        doc: "commissioning progress at 10 Hz and once at the end",
        fields: [
            /// CommissionStatus: the step.
            COMM_STEP = Field::enumerated(
                "step", 0, 8, &CommissionStep::NAMES, "step running, or how the run ended",
            ),
            /// CommissionStatus: progress.
            COMM_PROGRESS = Field::integer(
                "progress_pct", 8, 8, false, "progress through the whole run, percent",
            ),
            /// CommissionStatus: the fault that stopped the run.
            COMM_FAULT = Field::enumerated(
                "fault", 16, 8, &FAULT_NAMES, "fault that stopped the run (none otherwise)",
            ),
        ],
        write(w) Message::CommissionStatus { step, progress_pct, fault } => {
            w.int(&COMM_STEP, i64::from(step.number()))?;
            w.int(&COMM_PROGRESS, i64::from(*progress_pct))?;
            w.int(&COMM_FAULT, i64::from(fault.code()))?;
        },
        read(r, low) Message::CommissionStatus {
            step: en(r, &COMM_STEP, CommissionStep::from_u8)?,
            progress_pct: r.int(&COMM_PROGRESS)? as u8,
            fault: en(r, &COMM_FAULT, FaultCode::from_code)?,
        },
        golden: [
            "CommissionStatus rotation 60 %", node 1, classic, 0x241, "03 3c 00"
                => Message::CommissionStatus {
                    step: CommissionStep::Rotation,
                    progress_pct: 60,
                    fault: FaultCode::None,
                };
            "CommissionStatus failed, phase open", node 2, classic, 0x242, "05 0a 18"
                => Message::CommissionStatus {
                    step: CommissionStep::Failed,
                    progress_pct: 10,
                    fault: FaultCode::CommissionPhaseOpen,
                };
        ],
    }

    /// Classic fast telemetry (8 bytes, multiplexed slow slot).
    Telemetry(Telemetry) = 0x10 {
        len: 8, classic, Node, NodeToHost,
        doc: "one per control cycle: fast fields + one rotating slow slot",
        fields: [
            /// Fast elastomer force.
            TM_FORCE = Field::scaled(
                "force_n", 0, 15, true, s::FORCE_FAST_N, "N", "elastomer force F_k = k_r x_r",
            ),
            /// Fast joint position.
            TM_JPOS = Field::scaled(
                "joint_pos_rad", 15, 15, true, s::JOINT_POS_FAST_RAD, "rad", "joint position",
            ),
            /// Fast joint velocity.
            TM_JVEL = Field::scaled(
                "joint_vel_rad_s", 30, 14, true, s::JOINT_VEL_FAST_RAD_S, "rad/s",
                "joint velocity",
            ),
            /// Slot selector.
            TM_SLOT = Field::enumerated(
                "slot", 44, 4, &TELEMETRY_SLOT_NAMES,
                "which slow field bits 48..63 carry; rotates 0..10 every frame",
            )
            .as_selector(),
            /// Slot 0: node state.
            TM_STATE = state_at(48).in_slot(0),
            /// Slot 0: control mode.
            TM_MODE = mode_at(51).in_slot(0),
            /// Slot 0: force controller.
            TM_CONTROLLER = controller_at(54).in_slot(0),
            /// Slot 0: latched fault.
            TM_FAULT = fault_at(56).in_slot(0),
            /// Slot 1: sequence counter.
            TM_SEQ = Field::integer("sequence", 48, 16, false, "telemetry frames sent, wraps")
                .in_slot(1),
            /// Slot 2: load cell.
            TM_LOAD = Field::scaled(
                "load_cell_n", 48, 16, true, s::FORCE_N, "N", "load-cell force",
            )
            .in_slot(2),
            /// Slot 3: motor position (coarse).
            TM_MPOS = Field::scaled(
                "motor_pos_rad", 48, 16, true, s::MOTOR_POS_COARSE_RAD, "rad",
                "motor position (coarse, saturating)",
            )
            .in_slot(3),
            /// Slot 4: motor velocity.
            TM_MVEL = Field::scaled(
                "motor_vel_rad_s", 48, 16, true, s::MOTOR_VEL_RAD_S, "rad/s", "motor velocity",
            )
            .in_slot(4),
            /// Slot 5: q-axis current.
            TM_IQ = Field::scaled("i_q_a", 48, 16, true, s::CURRENT_A, "A", "q-axis current")
                .in_slot(5),
            /// Slot 6: bus voltage.
            TM_BUS = Field::scaled("bus_v", 48, 16, false, s::BUS_V, "V", "bus voltage")
                .in_slot(6),
            /// Slot 7: winding temperature.
            TM_TW = Field::scaled(
                "winding_temp_c", 48, 16, true, s::TEMP_C, "degC",
                "estimated winding temperature",
            )
            .in_slot(7),
            /// Slot 8: housing temperature.
            TM_TH = Field::scaled(
                "housing_temp_c", 48, 16, true, s::TEMP_C, "degC", "measured housing temperature",
            )
            .in_slot(8),
            /// Slot 9: time to derate.
            TM_TTD = Field::inf_max(
                "time_to_derate_s", 48, 16, s::TIME_TO_DERATE_S, "s",
                "time left before derating at the present current; max = never",
            )
            .in_slot(9),
            /// Slot 10: command age.
            TM_AGE = Field::inf_max(
                "command_age_s", 48, 16, s::COMMAND_AGE_S, "s",
                "age of the last accepted command; max = none yet",
            )
            .in_slot(10),
        ],
        write(w) Message::Telemetry(t) => {
            w.phys(&TM_FORCE, t.force_n)?;
            w.phys(&TM_JPOS, t.joint_pos_rad)?;
            w.phys(&TM_JVEL, t.joint_vel_rad_s)?;
            w.int(&TM_SLOT, i64::from(t.slot.index()))?;
            match t.slot {
                TelemetrySlot::Status(st) => {
                    write_status(w, [&TM_STATE, &TM_MODE, &TM_CONTROLLER, &TM_FAULT], &st)?
                }
                TelemetrySlot::Sequence(n) => w.int(&TM_SEQ, i64::from(n))?,
                TelemetrySlot::LoadCellForce { force_n } => w.phys(&TM_LOAD, force_n)?,
                TelemetrySlot::MotorPosition { pos_rad } => w.phys(&TM_MPOS, pos_rad)?,
                TelemetrySlot::MotorVelocity { vel_rad_s } => w.phys(&TM_MVEL, vel_rad_s)?,
                TelemetrySlot::CurrentQ { i_q_a } => w.phys(&TM_IQ, i_q_a)?,
                TelemetrySlot::BusVoltage { bus_v } => w.phys(&TM_BUS, bus_v)?,
                TelemetrySlot::WindingTemp { temp_c } => w.phys(&TM_TW, temp_c)?,
                TelemetrySlot::HousingTemp { temp_c } => w.phys(&TM_TH, temp_c)?,
                TelemetrySlot::TimeToDerate { time_s } => w.phys(&TM_TTD, time_s)?,
                TelemetrySlot::CommandAge { age_s } => w.phys(&TM_AGE, age_s)?,
            }
        },
        read(r, low) {
            let force_n = r.phys(&TM_FORCE)?;
            let joint_pos_rad = r.phys(&TM_JPOS)?;
            let joint_vel_rad_s = r.phys(&TM_JVEL)?;
            let slot = match r.int(&TM_SLOT)? {
                0 => TelemetrySlot::Status(read_status(
                    r,
                    [&TM_STATE, &TM_MODE, &TM_CONTROLLER, &TM_FAULT],
                )?),
                1 => TelemetrySlot::Sequence(r.int(&TM_SEQ)? as u16),
                2 => TelemetrySlot::LoadCellForce { force_n: r.phys(&TM_LOAD)? },
                3 => TelemetrySlot::MotorPosition { pos_rad: r.phys(&TM_MPOS)? },
                4 => TelemetrySlot::MotorVelocity { vel_rad_s: r.phys(&TM_MVEL)? },
                5 => TelemetrySlot::CurrentQ { i_q_a: r.phys(&TM_IQ)? },
                6 => TelemetrySlot::BusVoltage { bus_v: r.phys(&TM_BUS)? },
                7 => TelemetrySlot::WindingTemp { temp_c: r.phys(&TM_TW)? },
                8 => TelemetrySlot::HousingTemp { temp_c: r.phys(&TM_TH)? },
                9 => TelemetrySlot::TimeToDerate { time_s: r.phys(&TM_TTD)? },
                10 => TelemetrySlot::CommandAge { age_s: r.phys(&TM_AGE)? },
                _ => return Err(r.invalid(&TM_SLOT)),
            };
            Message::Telemetry(Telemetry { force_n, joint_pos_rad, joint_vel_rad_s, slot })
        },
        golden: [
            "Telemetry slot 0 status", node 1, classic, 0x101, "b8 06 53 c7 63 0f d2 00" => tm(0);
            "Telemetry slot 1 sequence", node 1, classic, 0x101, "b8 06 53 c7 63 1f 34 12" => tm(1);
            "Telemetry slot 2 load cell", node 1, classic, 0x101, "b8 06 53 c7 63 2f 5e 0d" => tm(2);
            "Telemetry slot 3 motor pos", node 1, classic, 0x101, "b8 06 53 c7 63 3f 1d 18" => tm(3);
            "Telemetry slot 4 motor vel", node 1, classic, 0x101, "b8 06 53 c7 63 4f 78 ec" => tm(4);
            "Telemetry slot 5 i_q", node 1, classic, 0x101, "b8 06 53 c7 63 5f b2 0c" => tm(5);
            "Telemetry slot 6 bus V", node 1, classic, 0x101, "b8 06 53 c7 63 6f d4 12" => tm(6);
            "Telemetry slot 7 winding", node 1, classic, 0x101, "b8 06 53 c7 63 7f ec 2c" => tm(7);
            "Telemetry slot 8 housing", node 1, classic, 0x101, "b8 06 53 c7 63 8f 1d 10" => tm(8);
            "Telemetry slot 9 time to derate", node 1, classic, 0x101, "b8 06 53 c7 63 9f a4 01"
                => tm(9);
            "Telemetry slot 10 command age", node 1, classic, 0x101, "b8 06 53 c7 63 af 0c 00"
                => tm(10);
        ],
    }

    /// All telemetry in one CAN FD frame.
    TelemetryFd(TelemetrySnapshot) = 0x11 {
        len: 32, fd_only, Node, NodeToHost,
        doc: "CAN FD only: every telemetry field in one frame",
        fields: [
            /// FD: elastomer force.
            FD_FORCE = Field::scaled("force_n", 0, 16, true, s::FORCE_N, "N", "elastomer force"),
            /// FD: load-cell force.
            FD_LOAD = Field::scaled(
                "load_cell_n", 16, 16, true, s::FORCE_N, "N", "load-cell force",
            ),
            /// FD: motor position.
            FD_MPOS = Field::scaled(
                "motor_pos_rad", 32, 32, true, s::MOTOR_POS_RAD, "rad", "motor position",
            ),
            /// FD: motor velocity.
            FD_MVEL = Field::scaled(
                "motor_vel_rad_s", 64, 16, true, s::MOTOR_VEL_RAD_S, "rad/s", "motor velocity",
            ),
            /// FD: joint position.
            FD_JPOS = Field::scaled(
                "joint_pos_rad", 80, 16, true, s::JOINT_POS_RAD, "rad", "joint position",
            ),
            /// FD: joint velocity.
            FD_JVEL = Field::scaled(
                "joint_vel_rad_s", 96, 16, true, s::JOINT_VEL_RAD_S, "rad/s", "joint velocity",
            ),
            /// FD: q-axis current.
            FD_IQ = Field::scaled("i_q_a", 112, 16, true, s::CURRENT_A, "A", "q-axis current"),
            /// FD: bus voltage.
            FD_BUS = Field::scaled("bus_v", 128, 16, false, s::BUS_V, "V", "bus voltage"),
            /// FD: winding temperature.
            FD_TW = Field::scaled(
                "winding_temp_c", 144, 16, true, s::TEMP_C, "degC",
                "estimated winding temperature",
            ),
            /// FD: housing temperature.
            FD_TH = Field::scaled(
                "housing_temp_c", 160, 16, true, s::TEMP_C, "degC", "measured housing temperature",
            ),
            /// FD: time to derate.
            FD_TTD = Field::inf_max(
                "time_to_derate_s", 176, 16, s::TIME_TO_DERATE_S, "s",
                "time left before derating; max = never",
            ),
            /// FD: command age.
            FD_AGE = Field::inf_max(
                "command_age_s", 192, 16, s::COMMAND_AGE_S, "s",
                "age of the last accepted command; max = none yet",
            ),
            /// FD: sequence counter.
            FD_SEQ = Field::integer("sequence", 208, 16, false, "telemetry frames sent, wraps"),
            /// FD: node state.
            FD_STATE = state_at(224),
            /// FD: control mode.
            FD_MODE = mode_at(227),
            /// FD: force controller.
            FD_CONTROLLER = controller_at(230),
            /// FD: latched fault.
            FD_FAULT = fault_at(232),
        ],
        write(w) Message::TelemetryFd(t) => {
            w.phys(&FD_FORCE, t.force_n)?;
            w.phys(&FD_LOAD, t.load_cell_n)?;
            w.phys(&FD_MPOS, t.motor_pos_rad)?;
            w.phys(&FD_MVEL, t.motor_vel_rad_s)?;
            w.phys(&FD_JPOS, t.joint_pos_rad)?;
            w.phys(&FD_JVEL, t.joint_vel_rad_s)?;
            w.phys(&FD_IQ, t.i_q_a)?;
            w.phys(&FD_BUS, t.bus_v)?;
            w.phys(&FD_TW, t.winding_temp_c)?;
            w.phys(&FD_TH, t.housing_temp_c)?;
            w.phys(&FD_TTD, t.time_to_derate_s)?;
            w.phys(&FD_AGE, t.command_age_s)?;
            w.int(&FD_SEQ, i64::from(t.sequence))?;
            write_status(w, [&FD_STATE, &FD_MODE, &FD_CONTROLLER, &FD_FAULT], &t.status)?;
        },
        read(r, low) Message::TelemetryFd(TelemetrySnapshot {
            force_n: r.phys(&FD_FORCE)?,
            load_cell_n: r.phys(&FD_LOAD)?,
            motor_pos_rad: r.phys(&FD_MPOS)?,
            motor_vel_rad_s: r.phys(&FD_MVEL)?,
            joint_pos_rad: r.phys(&FD_JPOS)?,
            joint_vel_rad_s: r.phys(&FD_JVEL)?,
            i_q_a: r.phys(&FD_IQ)?,
            bus_v: r.phys(&FD_BUS)?,
            winding_temp_c: r.phys(&FD_TW)?,
            housing_temp_c: r.phys(&FD_TH)?,
            time_to_derate_s: r.phys(&FD_TTD)?,
            command_age_s: r.phys(&FD_AGE)?,
            sequence: r.int(&FD_SEQ)? as u16,
            status: read_status(r, [&FD_STATE, &FD_MODE, &FD_CONTROLLER, &FD_FAULT])?,
        }),
        golden: [
            "TelemetryFd (FD, 32 bytes)", node 1, fd_only, 0x111,
            "70 0d 5e 0d 87 d6 12 00 78 ec 4c 1d 3c f6 b2 0c \
             d4 12 ec 2c 1d 10 a4 01 0c 00 34 12 d2 00 00 00" => Message::TelemetryFd(SNAPSHOT);
        ],
    }

    /// Parameter read request.
    ParamRead {
        /// Parameter id ([`crate::ParamId`] number; unknown ids are answered `UnknownId`).
        id: u8,
    } = 0x20 {
        len: 1, classic, Node, HostToNode,
        doc: "read a parameter; answered by ParamAck",
        fields: [
            /// Parameter id.
            PARAM_ID = Field::integer("id", 0, 8, false, "parameter id (ParamId)"),
        ],
        write(w) Message::ParamRead { id } => { w.int(&PARAM_ID, i64::from(*id))?; },
        read(r, low) Message::ParamRead { id: r.int(&PARAM_ID)? as u8 },
        golden: [
            "ParamRead force_kp", node 1, classic, 0x201, "01"
                => Message::ParamRead { id: ParamId::ForceKp.number() };
        ],
    }

    /// Parameter write request.
    ParamWrite {
        /// Parameter id.
        id: u8,
        /// Value in the parameter's SI unit (NaN is carried so the node can reject it).
        value: f32,
    } = 0x21 {
        len: 5, classic, Node, HostToNode,
        doc: "write a parameter (RAM); answered by ParamAck",
        fields: [
            PARAM_ID,
            /// Parameter value (write).
            PARAM_VALUE = Field::float32("value", 8, "", "value in the parameter's SI unit"),
        ],
        write(w) Message::ParamWrite { id, value } => {
            w.int(&PARAM_ID, i64::from(*id))?;
            w.phys(&PARAM_VALUE, *value)?;
        },
        read(r, low) Message::ParamWrite {
            id: r.int(&PARAM_ID)? as u8,
            value: r.phys(&PARAM_VALUE)?,
        },
        golden: [
            "ParamWrite dob_q_cutoff_hz 60", node 1, classic, 0x211, "05 00 00 70 42"
                => Message::ParamWrite { id: ParamId::DobQCutoffHz.number(), value: 60.0 };
        ],
    }

    /// Save the parameters to persistent storage (needs the unlock key).
    ParamSave {
        /// Must equal [`crate::param::PARAM_SAVE_KEY`].
        key: u32,
    } = 0x22 {
        len: 4, classic, Node, HostToNode,
        doc: "save parameters to flash; answered by ParamAck with id 255",
        fields: [
            /// Save unlock key.
            PARAM_KEY = Field::integer("key", 0, 32, false, "unlock key, must equal PARAM_SAVE_KEY"),
        ],
        write(w) Message::ParamSave { key } => { w.int(&PARAM_KEY, i64::from(*key))?; },
        read(r, low) Message::ParamSave { key: r.int(&PARAM_KEY)? as u32 },
        golden: [
            "ParamSave with the unlock key", node 1, classic, 0x221, "53 41 56 45"
                => Message::ParamSave { key: PARAM_SAVE_KEY };
        ],
    }

    /// Answer to a parameter read, write or save.
    ParamAck {
        /// Parameter id ([`crate::param::PARAM_ACK_SAVE_ID`] for a save).
        id: u8,
        /// Accepted, or why not.
        status: ParamStatus,
        /// The value now in force (the rejected value when refused).
        value: f32,
    } = 0x23 {
        len: 6, classic, Node, NodeToHost,
        doc: "answer to ParamRead, ParamWrite and ParamSave",
        fields: [
            PARAM_ID,
            /// Ack status.
            ACK_STATUS = Field::enumerated(
                "status", 8, 8, &ParamStatus::NAMES, "accepted, or why not",
            ),
            /// Ack value.
            ACK_VALUE = Field::float32(
                "value", 16, "", "value now in force (or the rejected value)",
            ),
        ],
        write(w) Message::ParamAck { id, status, value } => {
            w.int(&PARAM_ID, i64::from(*id))?;
            w.int(&ACK_STATUS, i64::from(status.number()))?;
            w.phys(&ACK_VALUE, *value)?;
        },
        read(r, low) Message::ParamAck {
            id: r.int(&PARAM_ID)? as u8,
            status: en(r, &ACK_STATUS, ParamStatus::from_u8)?,
            value: r.phys(&ACK_VALUE)?,
        },
        golden: [
            "ParamAck force_kp accepted 4", node 1, classic, 0x231, "01 00 00 00 80 40"
                => Message::ParamAck {
                    id: ParamId::ForceKp.number(),
                    status: ParamStatus::Accepted,
                    value: 4.0,
                };
            "ParamAck save locked", node 1, classic, 0x231, "ff 04 00 00 00 00"
                => Message::ParamAck {
                    id: PARAM_ACK_SAVE_ID,
                    status: ParamStatus::Locked,
                    value: 0.0,
                };
        ],
    }

    /// Periodic heartbeat: state, fault, bench flag, uptime, instance nonce.
    Heartbeat {
        /// State, mode, controller and fault.
        status: NodeStatus,
        /// The node runs the bench configuration (only the motor's sensors wired; the
        /// force, joint-position and joint-impedance modes are refused): the top bit of the
        /// fault byte, free because fault codes stay below 128.
        bench: bool,
        /// Uptime, ms (wraps after 49.7 days).
        uptime_ms: u32,
        /// Per-node instance nonce (a hash of the MCU unique id, 0 = unset): two nodes
        /// configured with the same id send different values, so each sees the other's
        /// heartbeats even when state and uptime are equal.
        instance: u16,
    } = 0x30 {
        len: 8, classic, Node, NodeToHost,
        doc: "periodic (ParamId::HeartbeatRateHz): state, fault, bench flag, uptime, instance nonce",
        fields: [
            /// Heartbeat: node state.
            HB_STATE = state_at(0),
            /// Heartbeat: control mode.
            HB_MODE = mode_at(3),
            /// Heartbeat: force controller.
            HB_CONTROLLER = controller_at(6),
            /// Heartbeat: latched fault, 7 bits (fault codes stay below 128,
            /// `FaultCode::HEARTBEAT_MAX`).
            HB_FAULT = Field::enumerated("fault", 8, 7, &FAULT_NAMES, "latched fault code"),
            /// Heartbeat: the bench configuration (1 = only the motor's sensors wired).
            HB_BENCH = Field::integer(
                "bench", 15, 1, false, "1 = bench configuration (motor sensors only)",
            ),
            /// Heartbeat uptime.
            HB_UPTIME = Field::integer("uptime_ms", 16, 32, false, "uptime, ms (wraps)"),
            /// Heartbeat instance nonce: tells two nodes with the same id apart even when every
            /// other bit of their heartbeats is equal.
            HB_INSTANCE = Field::integer(
                "instance", 48, 16, false, "instance nonce (hash of the MCU unique id, 0 = unset)",
            ),
        ],
        write(w) Message::Heartbeat { status, bench, uptime_ms, instance } => {
            write_status(w, [&HB_STATE, &HB_MODE, &HB_CONTROLLER, &HB_FAULT], status)?;
            w.int(&HB_BENCH, i64::from(*bench))?;
            w.int(&HB_UPTIME, i64::from(*uptime_ms))?;
            w.int(&HB_INSTANCE, i64::from(*instance))?;
        },
        read(r, low) Message::Heartbeat {
            status: read_status(r, [&HB_STATE, &HB_MODE, &HB_CONTROLLER, &HB_FAULT])?,
            bench: r.int(&HB_BENCH)? != 0,
            uptime_ms: r.int(&HB_UPTIME)? as u32,
            instance: r.int(&HB_INSTANCE)? as u16,
        },
        golden: [
            "Heartbeat enabled/force/pd_m_dob, 1000 ms, instance 0xbeef", node 1, classic, 0x301,
            "d2 00 e8 03 00 00 ef be" => Message::Heartbeat {
                status: STATUS,
                bench: false,
                uptime_ms: 1000,
                instance: 0xbeef,
            };
            "Heartbeat bench, ready/current, 1000 ms, instance 0xbeef", node 1, classic, 0x301,
            "49 80 e8 03 00 00 ef be" => Message::Heartbeat {
                status: NodeStatus {
                    state: NodeState::Ready,
                    mode: ControlMode::Current,
                    controller: ForceController::PdM,
                    fault: FaultCode::None,
                },
                bench: true,
                uptime_ms: 1000,
                instance: 0xbeef,
            };
        ],
    }

    /// Asks for a [`Message::VersionReply`] and a [`Message::BusStats`].
    VersionQuery = 0x31 {
        len: 0, classic, NodeOrAll, HostToNode,
        doc: "asks for VersionReply and BusStats; node 0 asks every node",
        fields: [],
        write(w) Message::VersionQuery => {},
        read(r, low) Message::VersionQuery,
        golden: [
            "VersionQuery, all nodes", node 0, classic, 0x310, "" => Message::VersionQuery;
        ],
    }

    /// Firmware version and protocol hash.
    VersionReply {
        /// Firmware version.
        firmware: FwVersion,
        /// The [`crate::PROTOCOL_HASH`] the firmware was built with.
        protocol_hash: u32,
    } = 0x32 {
        len: 8, classic, Node, NodeToHost,
        doc: "firmware version and protocol hash",
        fields: [
            /// Firmware major version.
            VER_MAJOR = Field::integer("fw_major", 0, 8, false, "firmware major"),
            /// Firmware minor version.
            VER_MINOR = Field::integer("fw_minor", 8, 8, false, "firmware minor"),
            /// Firmware patch version.
            VER_PATCH = Field::integer("fw_patch", 16, 8, false, "firmware patch"),
            /// Protocol hash.
            VER_HASH = Field::integer(
                "protocol_hash", 32, 32, false, "PROTOCOL_HASH the firmware was built with",
            ),
        ],
        write(w) Message::VersionReply { firmware, protocol_hash } => {
            w.int(&VER_MAJOR, i64::from(firmware.major))?;
            w.int(&VER_MINOR, i64::from(firmware.minor))?;
            w.int(&VER_PATCH, i64::from(firmware.patch))?;
            w.int(&VER_HASH, i64::from(*protocol_hash))?;
        },
        read(r, low) Message::VersionReply {
            firmware: FwVersion {
                major: r.int(&VER_MAJOR)? as u8,
                minor: r.int(&VER_MINOR)? as u8,
                patch: r.int(&VER_PATCH)? as u8,
            },
            protocol_hash: r.int(&VER_HASH)? as u32,
        },
        golden: [
            "VersionReply 0.1.0, hash 0xdeadbeef", node 1, classic, 0x321,
            "00 01 00 00 ef be ad de" => Message::VersionReply {
                firmware: FwVersion { major: 0, minor: 1, patch: 0 },
                protocol_hash: 0xdead_beef,
            };
        ],
    }

    /// Bus error counters since reset, sent after the [`Message::VersionReply`] that answers a
    /// [`Message::VersionQuery`], so the host can see a node that is losing frames. Each
    /// counter saturates at its field's largest value.
    BusStats {
        /// Frames the node refused: by its decoder (including the end-to-end check), or as a
        /// repeated or stale sequence counter (saturating, 24 bits on the wire).
        rx_errors: u32,
        /// Messages lost to a full transmit queue or refused by the encoder (saturating, 24 bits
        /// on the wire).
        tx_dropped: u32,
        /// Setpoint frames missing between two accepted ones, from their sequence counters'
        /// jumps (saturating, 16 bits on the wire).
        setpoints_lost: u32,
    } = 0x33 {
        len: 8, classic, Node, NodeToHost,
        doc: "bus error counters since reset, sent after VersionReply",
        fields: [
            /// Frames the node refused.
            STATS_RX_ERRORS = Field::integer(
                "rx_errors", 0, 24, false,
                "frames refused by the decoder or the sequence check (saturating)",
            ),
            /// Messages the node could not send.
            STATS_TX_DROPPED = Field::integer(
                "tx_dropped", 24, 24, false,
                "messages lost to a full transmit queue or refused by the encoder (saturating)",
            ),
            /// Setpoint frames the sequence counters show missing.
            STATS_SETPOINTS_LOST = Field::integer(
                "setpoints_lost", 48, 16, false,
                "setpoint frames missing by their sequence counters (saturating)",
            ),
        ],
        write(w) Message::BusStats { rx_errors, tx_dropped, setpoints_lost } => {
            w.int(&STATS_RX_ERRORS, i64::from((*rx_errors).min(0xFF_FFFF)))?;
            w.int(&STATS_TX_DROPPED, i64::from((*tx_dropped).min(0xFF_FFFF)))?;
            w.int(&STATS_SETPOINTS_LOST, i64::from((*setpoints_lost).min(0xFFFF)))?;
        },
        read(r, low) Message::BusStats {
            rx_errors: r.int(&STATS_RX_ERRORS)? as u32,
            tx_dropped: r.int(&STATS_TX_DROPPED)? as u32,
            setpoints_lost: r.int(&STATS_SETPOINTS_LOST)? as u32,
        },
        golden: [
            "BusStats 3 rx errors, 70000 tx dropped, 5 setpoints lost", node 1, classic, 0x331,
            "03 00 00 70 11 01 05 00" => Message::BusStats {
                rx_errors: 3,
                tx_dropped: 70_000,
                setpoints_lost: 5,
            };
            "BusStats saturated", node 1, classic, 0x331, "ff ff ff ff ff ff ff ff"
                => Message::BusStats {
                    rx_errors: 0xFF_FFFF,
                    tx_dropped: 0xFF_FFFF,
                    setpoints_lost: 0xFFFF,
                };
        ],
    }

    /// Opens a firmware-update session (docs/protocol.md, "Firmware update"): accepted only by
    /// a disabled (or ready) node, answered by an [`Message::UpdateAck`] that grants the first
    /// window, or refused with its [`UpdateStatus`].
    UpdateBegin {
        /// Sealed image length, bytes (the header's `image_len`; the signature is not counted).
        image_len: u32,
        /// The chip the image was built for (`vlca_image::ChipId` number).
        chip: u8,
        /// The [`crate::PROTOCOL_HASH`] the image speaks.
        protocol_hash: u32,
    } = 0x40 {
        len: 8, classic, NodeOrAll, HostToNode,
        doc: "opens a firmware-update session (disabled node only); answered by UpdateAck",
        fields: [
            /// UpdateBegin: image length.
            UPD_IMAGE_LEN = Field::integer("image_len", 0, 24, false, "sealed image length, bytes"),
            /// UpdateBegin: chip.
            UPD_CHIP = Field::integer("chip", 24, 8, false, "chip id of the image (vlca-image ChipId)"),
            /// UpdateBegin: protocol hash.
            UPD_PROTOCOL = Field::integer(
                "protocol_hash", 32, 32, false, "PROTOCOL_HASH the image speaks",
            ),
        ],
        write(w) Message::UpdateBegin { image_len, chip, protocol_hash } => {
            w.int(&UPD_IMAGE_LEN, i64::from(*image_len))?;
            w.int(&UPD_CHIP, i64::from(*chip))?;
            w.int(&UPD_PROTOCOL, i64::from(*protocol_hash))?;
        },
        read(r, low) Message::UpdateBegin {
            image_len: r.int(&UPD_IMAGE_LEN)? as u32,
            chip: r.int(&UPD_CHIP)? as u8,
            protocol_hash: r.int(&UPD_PROTOCOL)? as u32,
        },
        golden: [
            "UpdateBegin 55296 B, chip 1, hash 0xdeadbeef", node 1, classic, 0x401,
            "00 d8 00 01 ef be ad de" => Message::UpdateBegin {
                image_len: 55_296,
                chip: 1,
                protocol_hash: 0xdead_beef,
            };
            "UpdateBegin, all nodes", node 0, classic, 0x400,
            "00 d8 00 01 ef be ad de" => Message::UpdateBegin {
                image_len: 55_296,
                chip: 1,
                protocol_hash: 0xdead_beef,
            };
        ],
    }

    /// One block of the transfer (the signature, then the image) in a classic frame.
    UpdateData {
        /// Block number, wrapping (block `n` starts at transfer byte `6 n`).
        seq: u16,
        /// The block's bytes (the last block is padded with zeros).
        data: [u8; crate::update::CLASSIC_BLOCK_LEN],
    } = 0x41 {
        len: 8, classic, NodeOrAll, HostToNode,
        doc: "one 6-byte block of the update transfer (signature, then image)",
        fields: [
            /// Update block sequence number.
            UPD_SEQ = Field::integer("seq", 0, 16, false, "block number (wraps)"),
            /// UpdateData: block bytes 0..=3.
            UPD_D0 = Field::integer("d0", 16, 32, false, "block bytes 0..=3"),
            /// UpdateData: block bytes 4..=5.
            UPD_D1 = Field::integer("d1", 48, 16, false, "block bytes 4..=5"),
        ],
        write(w) Message::UpdateData { seq, data } => {
            w.int(&UPD_SEQ, i64::from(*seq))?;
            write_block(w, &UPDATE_DATA_FIELDS, data)?;
        },
        read(r, low) {
            let seq = r.int(&UPD_SEQ)? as u16;
            let mut data = [0u8; crate::update::CLASSIC_BLOCK_LEN];
            read_block(r, &UPDATE_DATA_FIELDS, &mut data)?;
            Message::UpdateData { seq, data }
        },
        golden: [
            "UpdateData seq 0x0102", node 0, classic, 0x410, "02 01 10 11 12 13 14 15"
                => Message::UpdateData { seq: 0x0102, data: [0x10, 0x11, 0x12, 0x13, 0x14, 0x15] };
        ],
    }

    /// One block of the transfer in a CAN FD frame.
    UpdateDataFd {
        /// Block number, wrapping (block `n` starts at transfer byte `62 n`).
        seq: u16,
        /// The block's bytes (the last block is padded with zeros).
        data: [u8; crate::update::FD_BLOCK_LEN],
    } = 0x42 {
        len: 64, fd_only, NodeOrAll, HostToNode,
        doc: "CAN FD only: one 62-byte block of the update transfer",
        fields: [
            UPD_SEQ,
            /// UpdateDataFd: image bytes 2..=5 of the frame, little-endian.
            UPD_FD_W0 = Field::integer("w0", 16, 32, false, "block bytes 0..=3"),
            /// UpdateDataFd: image bytes 6..=9 of the frame, little-endian.
            UPD_FD_W1 = Field::integer("w1", 48, 32, false, "block bytes 4..=7"),
            /// UpdateDataFd: image bytes 10..=13 of the frame, little-endian.
            UPD_FD_W2 = Field::integer("w2", 80, 32, false, "block bytes 8..=11"),
            /// UpdateDataFd: image bytes 14..=17 of the frame, little-endian.
            UPD_FD_W3 = Field::integer("w3", 112, 32, false, "block bytes 12..=15"),
            /// UpdateDataFd: image bytes 18..=21 of the frame, little-endian.
            UPD_FD_W4 = Field::integer("w4", 144, 32, false, "block bytes 16..=19"),
            /// UpdateDataFd: image bytes 22..=25 of the frame, little-endian.
            UPD_FD_W5 = Field::integer("w5", 176, 32, false, "block bytes 20..=23"),
            /// UpdateDataFd: image bytes 26..=29 of the frame, little-endian.
            UPD_FD_W6 = Field::integer("w6", 208, 32, false, "block bytes 24..=27"),
            /// UpdateDataFd: image bytes 30..=33 of the frame, little-endian.
            UPD_FD_W7 = Field::integer("w7", 240, 32, false, "block bytes 28..=31"),
            /// UpdateDataFd: image bytes 34..=37 of the frame, little-endian.
            UPD_FD_W8 = Field::integer("w8", 272, 32, false, "block bytes 32..=35"),
            /// UpdateDataFd: image bytes 38..=41 of the frame, little-endian.
            UPD_FD_W9 = Field::integer("w9", 304, 32, false, "block bytes 36..=39"),
            /// UpdateDataFd: image bytes 42..=45 of the frame, little-endian.
            UPD_FD_W10 = Field::integer("w10", 336, 32, false, "block bytes 40..=43"),
            /// UpdateDataFd: image bytes 46..=49 of the frame, little-endian.
            UPD_FD_W11 = Field::integer("w11", 368, 32, false, "block bytes 44..=47"),
            /// UpdateDataFd: image bytes 50..=53 of the frame, little-endian.
            UPD_FD_W12 = Field::integer("w12", 400, 32, false, "block bytes 48..=51"),
            /// UpdateDataFd: image bytes 54..=57 of the frame, little-endian.
            UPD_FD_W13 = Field::integer("w13", 432, 32, false, "block bytes 52..=55"),
            /// UpdateDataFd: image bytes 58..=61 of the frame, little-endian.
            UPD_FD_W14 = Field::integer("w14", 464, 32, false, "block bytes 56..=59"),
            /// UpdateDataFd: the last two block bytes.
            UPD_FD_W15 = Field::integer("w15", 496, 16, false, "block bytes 60..=61"),
        ],
        write(w) Message::UpdateDataFd { seq, data } => {
            w.int(&UPD_SEQ, i64::from(*seq))?;
            write_block(w, &UPDATE_DATA_FD_FIELDS, data)?;
        },
        read(r, low) {
            let seq = r.int(&UPD_SEQ)? as u16;
            let mut data = [0u8; crate::update::FD_BLOCK_LEN];
            read_block(r, &UPDATE_DATA_FD_FIELDS, &mut data)?;
            Message::UpdateDataFd { seq, data }
        },
        golden: [
            "UpdateDataFd seq 7, bytes 0..61", node 0, fd_only, 0x420,
            "07 00 00 01 02 03 04 05 06 07 08 09 0a 0b 0c 0d 0e 0f 10 11 12 13 14 15 16 17 18 19 1a 1b 1c 1d \
             1e 1f 20 21 22 23 24 25 26 27 28 29 2a 2b 2c 2d 2e 2f 30 31 32 33 34 35 36 37 38 39 3a 3b 3c 3d" => Message::UpdateDataFd { seq: 7, data: FD_BLOCK };
        ],
    }

    /// Acknowledgement or refusal of update blocks, with the window the host may send next.
    UpdateAck {
        /// The next block the node expects.
        next_seq: u16,
        /// Blocks the host may send from `next_seq` on (0: wait for the next acknowledgement).
        window: u16,
        /// `ok`, or why the last block or begin was refused.
        status: UpdateStatus,
    } = 0x43 {
        len: 5, classic, Node, NodeToHost,
        doc: "update acknowledgement: next block expected, window granted, status",
        fields: [
            /// UpdateAck: next block.
            UPD_NEXT = Field::integer("next_seq", 0, 16, false, "next block expected"),
            /// UpdateAck: window.
            UPD_WINDOW = Field::integer(
                "window", 16, 16, false, "blocks the host may send from next_seq on",
            ),
            /// UpdateAck: status.
            UPD_ACK_STATUS = Field::enumerated(
                "status", 32, 8, &UpdateStatus::NAMES, "ok, or why not",
            ),
        ],
        write(w) Message::UpdateAck { next_seq, window, status } => {
            w.int(&UPD_NEXT, i64::from(*next_seq))?;
            w.int(&UPD_WINDOW, i64::from(*window))?;
            w.int(&UPD_ACK_STATUS, i64::from(status.number()))?;
        },
        read(r, low) Message::UpdateAck {
            next_seq: r.int(&UPD_NEXT)? as u16,
            window: r.int(&UPD_WINDOW)? as u16,
            status: en(r, &UPD_ACK_STATUS, UpdateStatus::from_u8)?,
        },
        golden: [
            "UpdateAck next 342, window 341, ok", node 1, classic, 0x431, "56 01 55 01 00"
                => Message::UpdateAck { next_seq: 342, window: 341, status: UpdateStatus::Ok };
            "UpdateAck window_overflow", node 1, classic, 0x431, "56 01 00 00 0c"
                => Message::UpdateAck {
                    next_seq: 342,
                    window: 0,
                    status: UpdateStatus::WindowOverflow,
                };
        ],
    }

    /// Ends the transfer: the node checks the image and its signature and marks the swap.
    UpdateCommit {
        /// The image's CRC-32, as its header carries it.
        image_crc: u32,
    } = 0x44 {
        len: 4, classic, NodeOrAll, HostToNode,
        doc: "ends the update transfer; answered by UpdateReport",
        fields: [
            /// UpdateCommit: the image CRC.
            UPD_CRC = Field::integer("image_crc", 0, 32, false, "the image header's CRC-32"),
        ],
        write(w) Message::UpdateCommit { image_crc } => {
            w.int(&UPD_CRC, i64::from(*image_crc))?;
        },
        read(r, low) Message::UpdateCommit { image_crc: r.int(&UPD_CRC)? as u32 },
        golden: [
            "UpdateCommit crc 0x12345678", node 2, classic, 0x442, "78 56 34 12"
                => Message::UpdateCommit { image_crc: 0x1234_5678 };
        ],
    }

    /// Where the node's update stands: the answer to a commit, an abort, a report request and
    /// a confirm, and the outcome of a trial boot's self-check.
    UpdateReport {
        /// Outcome of the last request.
        status: UpdateStatus,
        /// Where the update logic stands.
        phase: UpdatePhase,
        /// The next block expected (0 outside a session).
        next_seq: u16,
        /// Image bytes written to the update partition in this session (a resumed session
        /// counts the pages its interrupted one wrote).
        written: u32,
    } = 0x45 {
        len: 8, classic, Node, NodeToHost,
        doc: "update status: outcome, phase, next block, bytes written",
        fields: [
            /// UpdateReport: status.
            UPD_REP_STATUS = Field::enumerated(
                "status", 0, 8, &UpdateStatus::NAMES, "outcome of the last request",
            ),
            /// UpdateReport: phase.
            UPD_REP_PHASE = Field::enumerated(
                "phase", 8, 8, &UpdatePhase::NAMES, "where the update stands",
            ),
            /// UpdateReport: next block.
            UPD_REP_NEXT = Field::integer("next_seq", 16, 16, false, "next block expected"),
            /// UpdateReport: bytes written.
            UPD_REP_WRITTEN = Field::integer(
                "written", 32, 32, false, "image bytes written to the update partition",
            ),
        ],
        write(w) Message::UpdateReport { status, phase, next_seq, written } => {
            w.int(&UPD_REP_STATUS, i64::from(status.number()))?;
            w.int(&UPD_REP_PHASE, i64::from(phase.number()))?;
            w.int(&UPD_REP_NEXT, i64::from(*next_seq))?;
            w.int(&UPD_REP_WRITTEN, i64::from(*written))?;
        },
        read(r, low) Message::UpdateReport {
            status: en(r, &UPD_REP_STATUS, UpdateStatus::from_u8)?,
            phase: en(r, &UPD_REP_PHASE, UpdatePhase::from_u8)?,
            next_seq: r.int(&UPD_REP_NEXT)? as u16,
            written: r.int(&UPD_REP_WRITTEN)? as u32,
        },
        golden: [
            "UpdateReport ok, marked, 9227, 55296 B", node 1, classic, 0x451,
            "00 03 0b 24 00 d8 00 00" => Message::UpdateReport {
                status: UpdateStatus::Ok,
                phase: UpdatePhase::Marked,
                next_seq: 9227,
                written: 55_296,
            };
        ],
    }

    /// Abort the session, ask for an [`Message::UpdateReport`], or confirm a trial boot.
    UpdateControl(UpdateCommand) = 0x46 {
        len: 1, classic, NodeOrAll, HostToNode,
        doc: "update control: abort, report, or confirm a trial boot",
        fields: [
            /// UpdateControl: the command.
            UPD_COMMAND = Field::enumerated(
                "command", 0, 8, &UpdateCommand::NAMES, "abort, report or confirm",
            ),
        ],
        write(w) Message::UpdateControl(cmd) => {
            w.int(&UPD_COMMAND, i64::from(cmd.number()))?;
        },
        read(r, low) Message::UpdateControl(en(r, &UPD_COMMAND, UpdateCommand::from_u8)?),
        golden: [
            "UpdateControl abort", node 1, classic, 0x461, "01"
                => Message::UpdateControl(UpdateCommand::Abort);
            "UpdateControl confirm, all nodes", node 0, classic, 0x460, "03"
                => Message::UpdateControl(UpdateCommand::Confirm);
        ],
    }

    /// Continues a session that ended without a commit (a timeout, an abort) from the last
    /// page the node wrote (docs/protocol.md, "Firmware update", "Resume"): answered by an
    /// [`Message::UpdateAck`] whose `next_seq` is the first block to send, or refused with
    /// `not_resumable` (the host then begins again).
    UpdateResume {
        /// Sealed image length, bytes (as in the interrupted session's `UpdateBegin`).
        image_len: u32,
        /// The image's CRC-32, as its header carries it: which image the retained pages are of.
        image_crc: u32,
    } = 0x47 {
        len: 7, classic, NodeOrAll, HostToNode,
        doc: "resumes an interrupted update session at the node's last written page; answered by UpdateAck",
        fields: [
            /// UpdateResume: image length.
            UPD_RES_LEN = Field::integer("image_len", 0, 24, false, "sealed image length, bytes"),
            /// UpdateResume: the image CRC.
            UPD_RES_CRC = Field::integer("image_crc", 24, 32, false, "the image header's CRC-32"),
        ],
        write(w) Message::UpdateResume { image_len, image_crc } => {
            w.int(&UPD_RES_LEN, i64::from(*image_len))?;
            w.int(&UPD_RES_CRC, i64::from(*image_crc))?;
        },
        read(r, low) Message::UpdateResume {
            image_len: r.int(&UPD_RES_LEN)? as u32,
            image_crc: r.int(&UPD_RES_CRC)? as u32,
        },
        golden: [
            "UpdateResume 55296 B, crc 0x12345678", node 1, classic, 0x471,
            "00 d8 00 78 56 34 12" => Message::UpdateResume {
                image_len: 55_296,
                image_crc: 0x1234_5678,
            };
            "UpdateResume, all nodes", node 0, classic, 0x470,
            "00 d8 00 78 56 34 12" => Message::UpdateResume {
                image_len: 55_296,
                image_crc: 0x1234_5678,
            };
        ],
    }
}
