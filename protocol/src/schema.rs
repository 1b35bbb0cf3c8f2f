//! The protocol definition as data: every message, its CAN id kind, length, addressing and
//! fields (bit position, width, scaling, unit).
//!
//! This one table drives the encoder and decoder ([`crate::message`]), the reserved-bit check,
//! the DBC generator, the generated tables in `docs/protocol.md` and [`PROTOCOL_HASH`], so they
//! cannot drift apart.
//!
//! Bit numbering is little-endian ("Intel" in DBC terms): bit `i` is bit `i % 8` of byte
//! `i / 8`, and multi-byte fields are little-endian.

use crate::fault::FaultCode;
use crate::param::PARAMS;
use crate::scale as s;
use crate::types::{ControlMode, ForceController, NmtCommand, NodeState, ParamStatus};

/// How a field's raw bits map to a value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FieldKind {
    /// A physical value: `raw * scale`. Encoders round, saturate and refuse non-finite values.
    Scaled,
    /// Like `Scaled` but unsigned, and the largest raw value means +infinity.
    ScaledInfMax,
    /// A plain integer (counters, ids, keys, group slots).
    Integer,
    /// An enumeration; the names are indexed by raw value and an empty name marks an invalid
    /// number (the decoder rejects it).
    Enum(&'static [&'static str]),
    /// Raw IEEE-754 single-precision bits (parameter values; NaN passes through so that the
    /// node's range check can reject it).
    Float32,
}

/// The field's role in a multiplexed message (the classic telemetry frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mux {
    /// Always present.
    None,
    /// The multiplexer selector.
    Selector,
    /// Present when the selector equals this slot number.
    Slot(u8),
}

/// One field of a message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Field {
    /// Signal name (unit-suffixed, as in the Rust representation).
    pub name: &'static str,
    /// First bit (little-endian numbering, see the module docs).
    pub start: u16,
    /// Width in bits, 1..=32.
    pub bits: u8,
    /// Two's-complement signed.
    pub signed: bool,
    /// SI units per count (1 for integers and enums).
    pub scale: f32,
    /// Unit ("" for none).
    pub unit: &'static str,
    /// Interpretation.
    pub kind: FieldKind,
    /// Multiplexing role.
    pub mux: Mux,
    /// One-line description.
    pub doc: &'static str,
}

impl Field {
    /// A scaled physical field.
    pub const fn scaled(
        name: &'static str,
        start: u16,
        bits: u8,
        signed: bool,
        scale: f32,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            name,
            start,
            bits,
            signed,
            scale,
            unit,
            kind: FieldKind::Scaled,
            mux: Mux::None,
            doc,
        }
    }

    /// An unsigned scaled field whose largest raw value means +infinity.
    pub const fn inf_max(
        name: &'static str,
        start: u16,
        bits: u8,
        scale: f32,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::ScaledInfMax,
            ..Self::scaled(name, start, bits, false, scale, unit, doc)
        }
    }

    /// An integer field.
    pub const fn integer(
        name: &'static str,
        start: u16,
        bits: u8,
        signed: bool,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Integer,
            ..Self::scaled(name, start, bits, signed, 1.0, "", doc)
        }
    }

    /// An enumeration field.
    pub const fn enumerated(
        name: &'static str,
        start: u16,
        bits: u8,
        names: &'static [&'static str],
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Enum(names),
            ..Self::scaled(name, start, bits, false, 1.0, "", doc)
        }
    }

    /// A raw f32 field (32 bits).
    pub const fn float32(
        name: &'static str,
        start: u16,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Float32,
            ..Self::scaled(name, start, 32, false, 1.0, unit, doc)
        }
    }

    /// The same field as a multiplexed slot.
    pub const fn in_slot(self, slot: u8) -> Self {
        Self {
            mux: Mux::Slot(slot),
            ..self
        }
    }

    /// The same field as the multiplexer selector.
    pub const fn as_selector(self) -> Self {
        Self {
            mux: Mux::Selector,
            ..self
        }
    }

    /// Smallest and largest raw value.
    pub const fn raw_range(&self) -> (i64, i64) {
        let bits = self.bits as u32;
        if self.signed {
            (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
        } else {
            (0, (1i64 << bits) - 1)
        }
    }

    /// Writes `raw` (truncated to the field width, two's complement) into `buf`.
    ///
    /// Bytes beyond `buf` are skipped, so this never panics.
    pub fn put(&self, buf: &mut [u8], raw: i64) {
        let mask: u64 = (1u64 << self.bits) - 1;
        let shift = u32::from(self.start % 8);
        let first = usize::from(self.start / 8);
        let value = ((raw as u64) & mask) << shift;
        let clear = mask << shift;
        for k in 0..5usize {
            if let Some(b) = buf.get_mut(first + k) {
                let sh = 8 * k as u32;
                let keep = !((clear >> sh) as u8);
                *b = (*b & keep) | ((value >> sh) as u8);
            }
        }
    }

    /// Reads the raw value (sign-extended for signed fields). Bytes beyond `buf` read as 0.
    pub fn get(&self, buf: &[u8]) -> i64 {
        let shift = u32::from(self.start % 8);
        let first = usize::from(self.start / 8);
        let mut acc: u64 = 0;
        for k in 0..5usize {
            if let Some(b) = buf.get(first + k) {
                acc |= u64::from(*b) << (8 * k as u32);
            }
        }
        let mask: u64 = (1u64 << self.bits) - 1;
        let raw = (acc >> shift) & mask;
        if self.signed && (raw >> (self.bits - 1)) & 1 == 1 {
            raw as i64 - (1i64 << self.bits)
        } else {
            raw as i64
        }
    }

    /// The raw value for a physical value: rounded to the nearest count and saturated.
    ///
    /// Non-finite values are refused, except `+inf` in a [`FieldKind::ScaledInfMax`] field (the
    /// largest raw value) and anything in a [`FieldKind::Float32`] field (raw bits).
    pub fn quantize(&self, value: f32) -> Result<i64, crate::EncodeError> {
        let (lo, hi) = self.raw_range();
        match self.kind {
            FieldKind::Float32 => Ok(i64::from(value.to_bits())),
            FieldKind::ScaledInfMax if value == f32::INFINITY => Ok(hi),
            _ if !value.is_finite() => Err(crate::EncodeError::NonFinite(self.name)),
            _ => Ok(round_to_i64(value / self.scale).clamp(lo, hi)),
        }
    }

    /// The physical value of a raw value.
    pub fn value(&self, raw: i64) -> f32 {
        match self.kind {
            FieldKind::Float32 => f32::from_bits(raw as u32),
            FieldKind::ScaledInfMax if raw >= self.raw_range().1 => f32::INFINITY,
            _ => raw as f32 * self.scale,
        }
    }

    /// Smallest and largest physical value (for the docs and the DBC).
    pub fn value_range(&self) -> (f32, f32) {
        let (lo, hi) = self.raw_range();
        (lo as f32 * self.scale, hi as f32 * self.scale)
    }
}

/// Rounds half away from zero; saturates at the i64 range (no std needed).
fn round_to_i64(x: f32) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

/// Which values the 4-bit low part of the CAN id may take for a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Addressing {
    /// Broadcast only: the low 4 bits are 0.
    Broadcast,
    /// The low 4 bits are a group number 0..=15.
    Group,
    /// To one node (1..=15) or to all (0).
    NodeOrAll,
    /// To or from one node (1..=15) only.
    Node,
}

/// Who sends a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// The host (or any controller) sends it.
    HostToNode,
    /// An actuator sends it.
    NodeToHost,
}

/// The 7-bit message kind: the high bits of the CAN id. Lower kinds win arbitration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum MessageKind {
    /// Emergency stop (id 0x000, the highest priority).
    EmergencyStop = 0x00,
    /// Fault frame, sent on the transition into a fault.
    Fault = 0x01,
    /// Node management: enable, disable, clear faults.
    Nmt = 0x02,
    /// Group setpoint: four nodes' primary setpoints in one frame.
    GroupSetpoint = 0x03,
    /// q-axis current setpoint.
    CurrentSetpoint = 0x04,
    /// Elastomer force setpoint with feed-forward.
    ForceSetpoint = 0x05,
    /// Joint position setpoint with velocity and feed-forward torque.
    JointPositionSetpoint = 0x06,
    /// Motor position setpoint with velocity.
    MotorPositionSetpoint = 0x07,
    /// Joint impedance setpoint.
    JointImpedanceSetpoint = 0x08,
    /// Force-loop controller selection.
    SelectController = 0x09,
    /// Fast telemetry (classic, 8 bytes, multiplexed slow slot).
    Telemetry = 0x10,
    /// Full telemetry in one CAN FD frame.
    TelemetryFd = 0x11,
    /// Parameter read request.
    ParamRead = 0x20,
    /// Parameter write request.
    ParamWrite = 0x21,
    /// Save parameters to persistent storage (needs the unlock key).
    ParamSave = 0x22,
    /// Parameter acknowledgement.
    ParamAck = 0x23,
    /// Heartbeat: state, fault, uptime, instance nonce.
    Heartbeat = 0x30,
    /// Version query.
    VersionQuery = 0x31,
    /// Version reply with the protocol hash.
    VersionReply = 0x32,
}

impl MessageKind {
    /// Every kind, in id order.
    pub const ALL: [MessageKind; 19] = [
        MessageKind::EmergencyStop,
        MessageKind::Fault,
        MessageKind::Nmt,
        MessageKind::GroupSetpoint,
        MessageKind::CurrentSetpoint,
        MessageKind::ForceSetpoint,
        MessageKind::JointPositionSetpoint,
        MessageKind::MotorPositionSetpoint,
        MessageKind::JointImpedanceSetpoint,
        MessageKind::SelectController,
        MessageKind::Telemetry,
        MessageKind::TelemetryFd,
        MessageKind::ParamRead,
        MessageKind::ParamWrite,
        MessageKind::ParamSave,
        MessageKind::ParamAck,
        MessageKind::Heartbeat,
        MessageKind::VersionQuery,
        MessageKind::VersionReply,
    ];

    /// Decodes the 7-bit kind.
    pub fn from_u8(raw: u8) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| *k as u8 == raw)
    }

    /// The definition of this kind.
    pub const fn def(self) -> &'static MessageDef {
        match self {
            MessageKind::EmergencyStop => &MESSAGES[0],
            MessageKind::Fault => &MESSAGES[1],
            MessageKind::Nmt => &MESSAGES[2],
            MessageKind::GroupSetpoint => &MESSAGES[3],
            MessageKind::CurrentSetpoint => &MESSAGES[4],
            MessageKind::ForceSetpoint => &MESSAGES[5],
            MessageKind::JointPositionSetpoint => &MESSAGES[6],
            MessageKind::MotorPositionSetpoint => &MESSAGES[7],
            MessageKind::JointImpedanceSetpoint => &MESSAGES[8],
            MessageKind::SelectController => &MESSAGES[9],
            MessageKind::Telemetry => &MESSAGES[10],
            MessageKind::TelemetryFd => &MESSAGES[11],
            MessageKind::ParamRead => &MESSAGES[12],
            MessageKind::ParamWrite => &MESSAGES[13],
            MessageKind::ParamSave => &MESSAGES[14],
            MessageKind::ParamAck => &MESSAGES[15],
            MessageKind::Heartbeat => &MESSAGES[16],
            MessageKind::VersionQuery => &MESSAGES[17],
            MessageKind::VersionReply => &MESSAGES[18],
        }
    }

    /// The CAN id for this kind and a 4-bit low part (node or group).
    pub const fn can_id(self, low: u8) -> u16 {
        ((self as u16) << ID_LOW_BITS) | (low as u16 & 0x0F)
    }
}

/// Width of the low (node or group) part of the 11-bit CAN id.
pub const ID_LOW_BITS: u32 = 4;

/// One message's definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageDef {
    /// The kind (high 7 bits of the id).
    pub kind: MessageKind,
    /// Name (the `Message` variant).
    pub name: &'static str,
    /// Payload length in bytes (exact; the decoder rejects any other length).
    pub len: u8,
    /// Only valid in CAN FD framing.
    pub fd_only: bool,
    /// What the low 4 bits of the id mean.
    pub addressing: Addressing,
    /// Who sends it.
    pub direction: Direction,
    /// The fields.
    pub fields: &'static [Field],
    /// One-line description.
    pub doc: &'static str,
}

impl MessageDef {
    /// True when every payload bit not covered by a field is zero.
    pub fn reserved_bits_clear(&self, data: &[u8]) -> bool {
        let mut mask = [0u8; crate::frame::MAX_FD_LEN];
        for f in self.fields {
            f.put(&mut mask, -1);
        }
        data.iter().zip(mask.iter()).all(|(d, m)| d & !m == 0)
    }

    /// The field with this name, if any (the first one for multiplexed names).
    pub fn field(&self, name: &str) -> Option<&'static Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// Fault-code names indexed by code, for the enum fields.
pub const FAULT_NAMES: [&str; FaultCode::ALL.len()] = {
    let mut n = [""; FaultCode::ALL.len()];
    let mut i = 0;
    while i < FaultCode::ALL.len() {
        n[i] = FaultCode::ALL[i].name();
        i += 1;
    }
    n
};

/// Names of the classic telemetry slots, indexed by selector value.
pub const TELEMETRY_SLOT_NAMES: [&str; 11] = [
    "status",
    "sequence",
    "load_cell",
    "motor_pos",
    "motor_vel",
    "i_q",
    "bus_v",
    "winding_temp",
    "housing_temp",
    "time_to_derate",
    "command_age",
];

/// Field constants, one per wire field, used by the encoder and decoder.
pub mod fields {
    use super::*;

    macro_rules! status_fields {
        ($state:ident, $mode:ident, $ctrl:ident, $fault:ident, $at:expr) => {
            /// Node state (3 bits).
            pub const $state: Field =
                Field::enumerated("state", $at, 3, &NodeState::NAMES, "node state");
            /// Active control mode (3 bits).
            pub const $mode: Field = Field::enumerated(
                "mode",
                $at + 3,
                3,
                &ControlMode::NAMES,
                "active control mode",
            );
            /// Selected force controller (2 bits).
            pub const $ctrl: Field = Field::enumerated(
                "controller",
                $at + 6,
                2,
                &ForceController::NAMES,
                "selected force controller",
            );
            /// Latched fault code (8 bits).
            pub const $fault: Field =
                Field::enumerated("fault", $at + 8, 8, &FAULT_NAMES, "latched fault code");
        };
    }

    // Fault
    /// Fault: the code.
    pub const FAULT_CODE: Field =
        Field::enumerated("code", 0, 8, &FAULT_NAMES, "the fault that was raised");
    /// Fault: state after the transition.
    pub const FAULT_STATE: Field = Field::enumerated(
        "state",
        8,
        8,
        &NodeState::NAMES,
        "node state after the transition",
    );
    /// Fault: fault-specific detail.
    pub const FAULT_DETAIL: Field = Field::integer(
        "detail",
        16,
        16,
        false,
        "fault-specific detail (e.g. the offending raw value)",
    );
    /// Fault: uptime at the transition.
    pub const FAULT_UPTIME: Field =
        Field::integer("uptime_ms", 32, 32, false, "uptime at the transition, ms");

    // Nmt
    /// Nmt: the command.
    pub const NMT_COMMAND: Field = Field::enumerated(
        "command",
        0,
        8,
        &NmtCommand::NAMES,
        "node-management command",
    );

    // Group setpoint
    /// Group setpoint slots 0..3.
    pub const GROUP_SLOTS: [Field; 4] = [
        Field::integer("slot0", 0, 16, true, "slot 0 setpoint, counts"),
        Field::integer("slot1", 16, 16, true, "slot 1 setpoint, counts"),
        Field::integer("slot2", 32, 16, true, "slot 2 setpoint, counts"),
        Field::integer("slot3", 48, 16, true, "slot 3 setpoint, counts"),
    ];

    // Setpoints
    /// Current setpoint.
    pub const CUR_I_Q: Field =
        Field::scaled("i_q_a", 0, 16, true, s::CURRENT_A, "A", "q-axis current");
    /// Force setpoint.
    pub const FORCE_SP: Field =
        Field::scaled("force_n", 0, 16, true, s::FORCE_N, "N", "elastomer force");
    /// Force feed-forward.
    pub const FORCE_FF: Field =
        Field::scaled("ff_n", 16, 16, true, s::FORCE_N, "N", "force feed-forward");
    /// Joint position setpoint.
    pub const JPOS_POS: Field = Field::scaled(
        "pos_rad",
        0,
        16,
        true,
        s::JOINT_POS_RAD,
        "rad",
        "joint position",
    );
    /// Joint velocity setpoint.
    pub const JPOS_VEL: Field = Field::scaled(
        "vel_rad_s",
        16,
        16,
        true,
        s::JOINT_VEL_RAD_S,
        "rad/s",
        "joint velocity",
    );
    /// Joint feed-forward torque.
    pub const JPOS_FF: Field = Field::scaled(
        "ff_torque_nm",
        32,
        16,
        true,
        s::TORQUE_NM,
        "N.m",
        "feed-forward joint torque",
    );
    /// Motor position setpoint.
    pub const MPOS_POS: Field = Field::scaled(
        "pos_rad",
        0,
        32,
        true,
        s::MOTOR_POS_RAD,
        "rad",
        "motor position",
    );
    /// Motor velocity setpoint.
    pub const MPOS_VEL: Field = Field::scaled(
        "vel_rad_s",
        32,
        16,
        true,
        s::MOTOR_VEL_RAD_S,
        "rad/s",
        "motor velocity",
    );
    /// Impedance stiffness.
    pub const IMP_K: Field = Field::scaled(
        "stiffness_nm_per_rad",
        0,
        16,
        false,
        s::STIFFNESS_NM_PER_RAD,
        "N.m/rad",
        "joint stiffness",
    );
    /// Impedance damping.
    pub const IMP_B: Field = Field::scaled(
        "damping_nms_per_rad",
        16,
        16,
        false,
        s::DAMPING_NMS_PER_RAD,
        "N.m.s/rad",
        "joint damping",
    );
    /// Impedance setpoint.
    pub const IMP_POS: Field = Field::scaled(
        "setpoint_rad",
        32,
        16,
        true,
        s::JOINT_POS_RAD,
        "rad",
        "joint position setpoint",
    );
    /// Impedance feed-forward torque.
    pub const IMP_FF: Field = Field::scaled(
        "ff_torque_nm",
        48,
        16,
        true,
        s::TORQUE_NM,
        "N.m",
        "feed-forward joint torque",
    );
    /// Controller selection.
    pub const SEL_CONTROLLER: Field = Field::enumerated(
        "controller",
        0,
        8,
        &ForceController::NAMES,
        "force-loop controller",
    );

    // Classic telemetry
    /// Fast elastomer force.
    pub const TM_FORCE: Field = Field::scaled(
        "force_n",
        0,
        15,
        true,
        s::FORCE_FAST_N,
        "N",
        "elastomer force F_k = k_r x_r",
    );
    /// Fast joint position.
    pub const TM_JPOS: Field = Field::scaled(
        "joint_pos_rad",
        15,
        15,
        true,
        s::JOINT_POS_FAST_RAD,
        "rad",
        "joint position",
    );
    /// Fast joint velocity.
    pub const TM_JVEL: Field = Field::scaled(
        "joint_vel_rad_s",
        30,
        14,
        true,
        s::JOINT_VEL_FAST_RAD_S,
        "rad/s",
        "joint velocity",
    );
    /// Slot selector.
    pub const TM_SLOT: Field = Field::enumerated(
        "slot",
        44,
        4,
        &TELEMETRY_SLOT_NAMES,
        "which slow field bits 48..63 carry; rotates 0..10 every frame",
    )
    .as_selector();
    status_fields!(TM_STATE, TM_MODE, TM_CONTROLLER, TM_FAULT, 48);
    /// Slot 1: sequence counter.
    pub const TM_SEQ: Field =
        Field::integer("sequence", 48, 16, false, "telemetry frames sent, wraps").in_slot(1);
    /// Slot 2: load cell.
    pub const TM_LOAD: Field = Field::scaled(
        "load_cell_n",
        48,
        16,
        true,
        s::FORCE_N,
        "N",
        "load-cell force",
    )
    .in_slot(2);
    /// Slot 3: motor position (coarse).
    pub const TM_MPOS: Field = Field::scaled(
        "motor_pos_rad",
        48,
        16,
        true,
        s::MOTOR_POS_COARSE_RAD,
        "rad",
        "motor position (coarse, saturating)",
    )
    .in_slot(3);
    /// Slot 4: motor velocity.
    pub const TM_MVEL: Field = Field::scaled(
        "motor_vel_rad_s",
        48,
        16,
        true,
        s::MOTOR_VEL_RAD_S,
        "rad/s",
        "motor velocity",
    )
    .in_slot(4);
    /// Slot 5: q-axis current.
    pub const TM_IQ: Field =
        Field::scaled("i_q_a", 48, 16, true, s::CURRENT_A, "A", "q-axis current").in_slot(5);
    /// Slot 6: bus voltage.
    pub const TM_BUS: Field =
        Field::scaled("bus_v", 48, 16, false, s::BUS_V, "V", "bus voltage").in_slot(6);
    /// Slot 7: winding temperature.
    pub const TM_TW: Field = Field::scaled(
        "winding_temp_c",
        48,
        16,
        true,
        s::TEMP_C,
        "degC",
        "estimated winding temperature",
    )
    .in_slot(7);
    /// Slot 8: housing temperature.
    pub const TM_TH: Field = Field::scaled(
        "housing_temp_c",
        48,
        16,
        true,
        s::TEMP_C,
        "degC",
        "measured housing temperature",
    )
    .in_slot(8);
    /// Slot 9: time to derate.
    pub const TM_TTD: Field = Field::inf_max(
        "time_to_derate_s",
        48,
        16,
        s::TIME_TO_DERATE_S,
        "s",
        "time left before derating at the present current; max = never",
    )
    .in_slot(9);
    /// Slot 10: command age.
    pub const TM_AGE: Field = Field::inf_max(
        "command_age_s",
        48,
        16,
        s::COMMAND_AGE_S,
        "s",
        "age of the last accepted command; max = none yet",
    )
    .in_slot(10);

    // FD telemetry
    /// FD: elastomer force.
    pub const FD_FORCE: Field =
        Field::scaled("force_n", 0, 16, true, s::FORCE_N, "N", "elastomer force");
    /// FD: load-cell force.
    pub const FD_LOAD: Field = Field::scaled(
        "load_cell_n",
        16,
        16,
        true,
        s::FORCE_N,
        "N",
        "load-cell force",
    );
    /// FD: motor position.
    pub const FD_MPOS: Field = Field::scaled(
        "motor_pos_rad",
        32,
        32,
        true,
        s::MOTOR_POS_RAD,
        "rad",
        "motor position",
    );
    /// FD: motor velocity.
    pub const FD_MVEL: Field = Field::scaled(
        "motor_vel_rad_s",
        64,
        16,
        true,
        s::MOTOR_VEL_RAD_S,
        "rad/s",
        "motor velocity",
    );
    /// FD: joint position.
    pub const FD_JPOS: Field = Field::scaled(
        "joint_pos_rad",
        80,
        16,
        true,
        s::JOINT_POS_RAD,
        "rad",
        "joint position",
    );
    /// FD: joint velocity.
    pub const FD_JVEL: Field = Field::scaled(
        "joint_vel_rad_s",
        96,
        16,
        true,
        s::JOINT_VEL_RAD_S,
        "rad/s",
        "joint velocity",
    );
    /// FD: q-axis current.
    pub const FD_IQ: Field =
        Field::scaled("i_q_a", 112, 16, true, s::CURRENT_A, "A", "q-axis current");
    /// FD: bus voltage.
    pub const FD_BUS: Field = Field::scaled("bus_v", 128, 16, false, s::BUS_V, "V", "bus voltage");
    /// FD: winding temperature.
    pub const FD_TW: Field = Field::scaled(
        "winding_temp_c",
        144,
        16,
        true,
        s::TEMP_C,
        "degC",
        "estimated winding temperature",
    );
    /// FD: housing temperature.
    pub const FD_TH: Field = Field::scaled(
        "housing_temp_c",
        160,
        16,
        true,
        s::TEMP_C,
        "degC",
        "measured housing temperature",
    );
    /// FD: time to derate.
    pub const FD_TTD: Field = Field::inf_max(
        "time_to_derate_s",
        176,
        16,
        s::TIME_TO_DERATE_S,
        "s",
        "time left before derating; max = never",
    );
    /// FD: command age.
    pub const FD_AGE: Field = Field::inf_max(
        "command_age_s",
        192,
        16,
        s::COMMAND_AGE_S,
        "s",
        "age of the last accepted command; max = none yet",
    );
    /// FD: sequence counter.
    pub const FD_SEQ: Field =
        Field::integer("sequence", 208, 16, false, "telemetry frames sent, wraps");
    status_fields!(FD_STATE, FD_MODE, FD_CONTROLLER, FD_FAULT, 224);

    // Parameters
    /// Parameter id.
    pub const PARAM_ID: Field = Field::integer("id", 0, 8, false, "parameter id (ParamId)");
    /// Parameter value (write).
    pub const PARAM_VALUE: Field =
        Field::float32("value", 8, "", "value in the parameter's SI unit");
    /// Save unlock key.
    pub const PARAM_KEY: Field =
        Field::integer("key", 0, 32, false, "unlock key, must equal PARAM_SAVE_KEY");
    /// Ack status.
    pub const ACK_STATUS: Field =
        Field::enumerated("status", 8, 8, &ParamStatus::NAMES, "accepted, or why not");
    /// Ack value.
    pub const ACK_VALUE: Field = Field::float32(
        "value",
        16,
        "",
        "value now in force (or the rejected value)",
    );

    // Heartbeat
    status_fields!(HB_STATE, HB_MODE, HB_CONTROLLER, HB_FAULT, 0);
    /// Heartbeat uptime.
    pub const HB_UPTIME: Field = Field::integer("uptime_ms", 16, 32, false, "uptime, ms (wraps)");
    /// Heartbeat instance nonce: tells two nodes with the same id apart even when every other
    /// bit of their heartbeats is equal.
    pub const HB_INSTANCE: Field = Field::integer(
        "instance",
        48,
        16,
        false,
        "instance nonce (hash of the MCU unique id, 0 = unset)",
    );

    // Version
    /// Firmware major version.
    pub const VER_MAJOR: Field = Field::integer("fw_major", 0, 8, false, "firmware major");
    /// Firmware minor version.
    pub const VER_MINOR: Field = Field::integer("fw_minor", 8, 8, false, "firmware minor");
    /// Firmware patch version.
    pub const VER_PATCH: Field = Field::integer("fw_patch", 16, 8, false, "firmware patch");
    /// Protocol hash.
    pub const VER_HASH: Field = Field::integer(
        "protocol_hash",
        32,
        32,
        false,
        "PROTOCOL_HASH the firmware was built with",
    );
}

use fields::*;

/// Every message definition, in id order (index = position in [`MessageKind::ALL`]).
pub static MESSAGES: [MessageDef; 19] = [
    MessageDef {
        kind: MessageKind::EmergencyStop,
        name: "EmergencyStop",
        len: 0,
        fd_only: false,
        addressing: Addressing::Broadcast,
        direction: Direction::HostToNode,
        fields: &[],
        doc: "every node faults with emergency_stop and switches its bridge off",
    },
    MessageDef {
        kind: MessageKind::Fault,
        name: "Fault",
        len: 8,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[FAULT_CODE, FAULT_STATE, FAULT_DETAIL, FAULT_UPTIME],
        doc: "sent once on every transition into a fault",
    },
    MessageDef {
        kind: MessageKind::Nmt,
        name: "Nmt",
        len: 1,
        fd_only: false,
        addressing: Addressing::NodeOrAll,
        direction: Direction::HostToNode,
        fields: &[NMT_COMMAND],
        doc: "enable, disable or clear faults; node 0 addresses every node",
    },
    MessageDef {
        kind: MessageKind::GroupSetpoint,
        name: "GroupSetpoint",
        len: 8,
        fd_only: false,
        addressing: Addressing::Group,
        direction: Direction::HostToNode,
        fields: &GROUP_SLOTS,
        doc: "primary setpoints of up to four nodes (ParamId::GroupId/GroupSlot); \
              scale follows each node's mode; -32768 = no setpoint",
    },
    MessageDef {
        kind: MessageKind::CurrentSetpoint,
        name: "CurrentSetpoint",
        len: 2,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[CUR_I_Q],
        doc: "current mode: q-axis current",
    },
    MessageDef {
        kind: MessageKind::ForceSetpoint,
        name: "ForceSetpoint",
        len: 4,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[FORCE_SP, FORCE_FF],
        doc: "force mode: elastomer force with feed-forward",
    },
    MessageDef {
        kind: MessageKind::JointPositionSetpoint,
        name: "JointPositionSetpoint",
        len: 6,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[JPOS_POS, JPOS_VEL, JPOS_FF],
        doc: "joint-position mode",
    },
    MessageDef {
        kind: MessageKind::MotorPositionSetpoint,
        name: "MotorPositionSetpoint",
        len: 6,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[MPOS_POS, MPOS_VEL],
        doc: "motor-position mode",
    },
    MessageDef {
        kind: MessageKind::JointImpedanceSetpoint,
        name: "JointImpedanceSetpoint",
        len: 8,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[IMP_K, IMP_B, IMP_POS, IMP_FF],
        doc: "joint-impedance mode",
    },
    MessageDef {
        kind: MessageKind::SelectController,
        name: "SelectController",
        len: 1,
        fd_only: false,
        addressing: Addressing::NodeOrAll,
        direction: Direction::HostToNode,
        fields: &[SEL_CONTROLLER],
        doc: "selects the force-loop controller",
    },
    MessageDef {
        kind: MessageKind::Telemetry,
        name: "Telemetry",
        len: 8,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[
            TM_FORCE,
            TM_JPOS,
            TM_JVEL,
            TM_SLOT,
            TM_STATE.in_slot(0),
            TM_MODE.in_slot(0),
            TM_CONTROLLER.in_slot(0),
            TM_FAULT.in_slot(0),
            TM_SEQ,
            TM_LOAD,
            TM_MPOS,
            TM_MVEL,
            TM_IQ,
            TM_BUS,
            TM_TW,
            TM_TH,
            TM_TTD,
            TM_AGE,
        ],
        doc: "one per control cycle: fast fields + one rotating slow slot",
    },
    MessageDef {
        kind: MessageKind::TelemetryFd,
        name: "TelemetryFd",
        len: 32,
        fd_only: true,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[
            FD_FORCE,
            FD_LOAD,
            FD_MPOS,
            FD_MVEL,
            FD_JPOS,
            FD_JVEL,
            FD_IQ,
            FD_BUS,
            FD_TW,
            FD_TH,
            FD_TTD,
            FD_AGE,
            FD_SEQ,
            FD_STATE,
            FD_MODE,
            FD_CONTROLLER,
            FD_FAULT,
        ],
        doc: "CAN FD only: every telemetry field in one frame",
    },
    MessageDef {
        kind: MessageKind::ParamRead,
        name: "ParamRead",
        len: 1,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[PARAM_ID],
        doc: "read a parameter; answered by ParamAck",
    },
    MessageDef {
        kind: MessageKind::ParamWrite,
        name: "ParamWrite",
        len: 5,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[PARAM_ID, PARAM_VALUE],
        doc: "write a parameter (RAM); answered by ParamAck",
    },
    MessageDef {
        kind: MessageKind::ParamSave,
        name: "ParamSave",
        len: 4,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::HostToNode,
        fields: &[PARAM_KEY],
        doc: "save parameters to flash; answered by ParamAck with id 255",
    },
    MessageDef {
        kind: MessageKind::ParamAck,
        name: "ParamAck",
        len: 6,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[PARAM_ID, ACK_STATUS, ACK_VALUE],
        doc: "answer to ParamRead, ParamWrite and ParamSave",
    },
    MessageDef {
        kind: MessageKind::Heartbeat,
        name: "Heartbeat",
        len: 8,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[
            HB_STATE,
            HB_MODE,
            HB_CONTROLLER,
            HB_FAULT,
            HB_UPTIME,
            HB_INSTANCE,
        ],
        doc: "periodic (ParamId::HeartbeatRateHz): state, fault, uptime, instance nonce",
    },
    MessageDef {
        kind: MessageKind::VersionQuery,
        name: "VersionQuery",
        len: 0,
        fd_only: false,
        addressing: Addressing::NodeOrAll,
        direction: Direction::HostToNode,
        fields: &[],
        doc: "asks for VersionReply; node 0 asks every node",
    },
    MessageDef {
        kind: MessageKind::VersionReply,
        name: "VersionReply",
        len: 8,
        fd_only: false,
        addressing: Addressing::Node,
        direction: Direction::NodeToHost,
        fields: &[VER_MAJOR, VER_MINOR, VER_PATCH, VER_HASH],
        doc: "firmware version and protocol hash",
    },
];

use crate::fnv::{fnv_names, fnv_str, fnv_u32, FNV_OFFSET};

const fn hash_field(mut h: u32, f: &Field) -> u32 {
    h = fnv_str(h, f.name);
    h = fnv_u32(h, f.start as u32);
    h = fnv_u32(h, f.bits as u32);
    h = fnv_u32(h, f.signed as u32);
    h = fnv_u32(h, f.scale.to_bits());
    h = fnv_str(h, f.unit);
    h = match f.kind {
        FieldKind::Scaled => fnv_u32(h, 0),
        FieldKind::ScaledInfMax => fnv_u32(h, 1),
        FieldKind::Integer => fnv_u32(h, 2),
        FieldKind::Enum(names) => fnv_names(fnv_u32(h, 3), names),
        FieldKind::Float32 => fnv_u32(h, 4),
    };
    match f.mux {
        Mux::None => fnv_u32(h, 0),
        Mux::Selector => fnv_u32(h, 1),
        Mux::Slot(n) => fnv_u32(h, 0x100 | n as u32),
    }
}

const fn compute_hash() -> u32 {
    let mut h = fnv_str(FNV_OFFSET, "vlca-protocol v1");
    let mut m = 0;
    while m < MESSAGES.len() {
        let d = &MESSAGES[m];
        h = fnv_str(h, d.name);
        h = fnv_u32(h, d.kind as u32);
        h = fnv_u32(h, d.len as u32);
        h = fnv_u32(h, d.fd_only as u32);
        h = fnv_u32(h, d.addressing as u32);
        h = fnv_u32(h, d.direction as u32);
        let mut f = 0;
        while f < d.fields.len() {
            h = hash_field(h, &d.fields[f]);
            f += 1;
        }
        m += 1;
    }
    let mut p = 0;
    while p < PARAMS.len() {
        let i = &PARAMS[p];
        h = fnv_u32(h, i.id as u32);
        h = fnv_str(h, i.name);
        h = fnv_str(h, i.unit);
        h = fnv_u32(h, i.min.to_bits());
        h = fnv_u32(h, i.max.to_bits());
        h = fnv_u32(h, i.integer as u32);
        h = fnv_u32(h, i.read_only as u32);
        h = fnv_u32(h, i.while_enabled as u32);
        p += 1;
    }
    h = fnv_u32(h, crate::param::PARAM_SAVE_KEY);
    h = fnv_u32(h, crate::param::PARAM_ACK_SAVE_ID as u32);
    h = fnv_u32(h, s::GROUP_SLOT_EMPTY as u16 as u32);
    h
}

/// FNV-1a (32 bit) over a canonical description of every message, field, scale, enumeration
/// and parameter. Any change to the wire definition changes it; nodes report it in
/// `VersionReply` and the host refuses to drive a node whose hash differs.
pub const PROTOCOL_HASH: u32 = compute_hash();

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_in_kind_order_and_self_consistent() {
        for (i, k) in MessageKind::ALL.iter().enumerate() {
            let d = k.def();
            assert_eq!(d.kind, *k);
            assert_eq!(MESSAGES[i].kind, *k);
            assert_eq!(MessageKind::from_u8(*k as u8), Some(*k));
            for f in d.fields {
                assert!(f.bits >= 1 && f.bits <= 32, "{}.{}", d.name, f.name);
                let end = usize::from(f.start) + usize::from(f.bits);
                assert!(
                    end <= usize::from(d.len) * 8,
                    "{}.{} overflows",
                    d.name,
                    f.name
                );
            }
        }
        assert_eq!(MessageKind::from_u8(0x7F), None);
    }

    #[test]
    fn fields_do_not_overlap_within_a_mux_slot() {
        for d in &MESSAGES {
            for (i, a) in d.fields.iter().enumerate() {
                for b in d.fields.iter().skip(i + 1) {
                    let same_layer = match (a.mux, b.mux) {
                        (Mux::Slot(x), Mux::Slot(y)) => x == y,
                        _ => true,
                    };
                    let overlap = a.start < b.start + u16::from(b.bits)
                        && b.start < a.start + u16::from(a.bits);
                    assert!(
                        !(same_layer && overlap),
                        "{}: {} overlaps {}",
                        d.name,
                        a.name,
                        b.name
                    );
                }
            }
        }
    }

    #[test]
    fn put_get_round_trip_at_odd_offsets() {
        let f = Field::integer("x", 13, 15, true, "");
        let mut buf = [0xFFu8; 8];
        f.put(&mut buf, -12345);
        assert_eq!(f.get(&buf), -12345);
        // Neighbouring bits untouched.
        assert_eq!(buf[0], 0xFF);
        assert_eq!(buf[1] & 0x1F, 0x1F);
        let g = Field::integer("y", 32, 32, false, "");
        g.put(&mut buf, 0xDEAD_BEEF);
        assert_eq!(g.get(&buf), 0xDEAD_BEEF);
        // Out of the buffer: ignored, reads as 0.
        let h = Field::integer("z", 100, 8, false, "");
        h.put(&mut buf, 5);
        assert_eq!(h.get(&buf), 0);
    }

    #[test]
    fn quantize_saturates_and_rounds() {
        let f = fields::FORCE_SP;
        assert_eq!(f.quantize(1.0e9), Ok(32767));
        assert_eq!(f.quantize(-1.0e9), Ok(-32768));
        assert_eq!(f.quantize(0.13), Ok(1));
        assert_eq!(f.quantize(-0.13), Ok(-1));
        assert!(f.quantize(f32::NAN).is_err());
        assert!(f.quantize(f32::INFINITY).is_err());
        let t = fields::TM_TTD;
        assert_eq!(t.quantize(f32::INFINITY), Ok(65535));
        assert_eq!(t.value(65535), f32::INFINITY);
        assert_eq!(t.quantize(-3.0), Ok(0));
        assert!(t.quantize(f32::NAN).is_err());
    }

    #[test]
    fn hash_is_pinned_and_sensitive() {
        // Changing the wire definition must change this number: update it deliberately, and the
        // firmware, host and image-header owners learn of it from the failing test.
        assert_eq!(PROTOCOL_HASH, compute_hash());
        assert_eq!(PROTOCOL_HASH, 0xffbb_4d1d);
        let f = fields::FORCE_SP;
        let h = hash_field(FNV_OFFSET, &f);
        let variants = [
            Field {
                start: f.start + 1,
                ..f
            },
            Field {
                bits: f.bits - 1,
                ..f
            },
            Field {
                signed: !f.signed,
                ..f
            },
            Field { scale: 0.5, ..f },
            Field { name: "force", ..f },
            Field { unit: "kN", ..f },
            f.in_slot(0),
        ];
        for v in variants {
            assert_ne!(hash_field(FNV_OFFSET, &v), h, "{v:?}");
        }
        // The doc string is not part of the contract.
        assert_eq!(hash_field(FNV_OFFSET, &Field { doc: "x", ..f }), h);
    }
}
