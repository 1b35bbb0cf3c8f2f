//! Message representations and the [`encode`] / [`decode`] entry points.
//!
//! ```
//! use vlca_protocol::{decode, encode, Message, NodeId};
//! let knee = NodeId::actuator(2).unwrap();
//! let msg = Message::ForceSetpoint { force_n: 120.0, ff_n: 5.0 };
//! let frame = encode(knee, &msg, false).unwrap();
//! assert_eq!(frame.id().raw(), 0x052);
//! assert_eq!(decode(&frame), Ok((knee, msg)));
//! ```

use crate::frame::{CanFrame, CanId, MAX_FD_LEN};
use crate::schema::{Addressing, Field, FieldKind, MessageKind};
use crate::types::{ControlMode, NodeId, NodeStatus};

/// Number of slots the classic telemetry frame rotates through.
pub const TELEMETRY_SLOT_COUNT: u8 = 11;

/// One slow field carried by the multiplexed slot of the classic [`Telemetry`] frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TelemetrySlot {
    /// Slot 0: state, mode, controller, fault.
    Status(NodeStatus),
    /// Slot 1: telemetry frames sent (wraps at 65536).
    Sequence(u16),
    /// Slot 2: load-cell force, N.
    LoadCellForce {
        /// Load-cell force, N.
        force_n: f32,
    },
    /// Slot 3: motor position (coarse, saturating), rad.
    MotorPosition {
        /// Motor position, rad.
        pos_rad: f32,
    },
    /// Slot 4: motor velocity, rad/s.
    MotorVelocity {
        /// Motor velocity, rad/s.
        vel_rad_s: f32,
    },
    /// Slot 5: q-axis current, A.
    CurrentQ {
        /// q-axis current, A.
        i_q_a: f32,
    },
    /// Slot 6: bus voltage, V.
    BusVoltage {
        /// Bus voltage, V.
        bus_v: f32,
    },
    /// Slot 7: estimated winding temperature, °C.
    WindingTemp {
        /// Winding temperature, °C.
        temp_c: f32,
    },
    /// Slot 8: measured housing temperature, °C.
    HousingTemp {
        /// Housing temperature, °C.
        temp_c: f32,
    },
    /// Slot 9: time left before derating at the present current, s (+inf: never).
    TimeToDerate {
        /// Time to derate, s.
        time_s: f32,
    },
    /// Slot 10: age of the last accepted command, s (+inf: none yet).
    CommandAge {
        /// Command age, s.
        age_s: f32,
    },
}

impl TelemetrySlot {
    /// The selector value (0..=10).
    pub const fn index(&self) -> u8 {
        match self {
            TelemetrySlot::Status(_) => 0,
            TelemetrySlot::Sequence(_) => 1,
            TelemetrySlot::LoadCellForce { .. } => 2,
            TelemetrySlot::MotorPosition { .. } => 3,
            TelemetrySlot::MotorVelocity { .. } => 4,
            TelemetrySlot::CurrentQ { .. } => 5,
            TelemetrySlot::BusVoltage { .. } => 6,
            TelemetrySlot::WindingTemp { .. } => 7,
            TelemetrySlot::HousingTemp { .. } => 8,
            TelemetrySlot::TimeToDerate { .. } => 9,
            TelemetrySlot::CommandAge { .. } => 10,
        }
    }
}

/// The classic fast telemetry frame: sent once per control cycle.
///
/// The fast fields go every cycle; `slot` rotates 0, 1, ..., 10, 0, ... so every slow field is
/// refreshed every 11 cycles (91 Hz at 1 kHz), and a gap in the rotation reveals a lost frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    /// Elastomer force F_k, N (0.5 N resolution, +-8192 N).
    pub force_n: f32,
    /// Joint position, rad (2e-4 rad resolution, +-3.2768 rad).
    pub joint_pos_rad: f32,
    /// Joint velocity, rad/s (4e-3 rad/s resolution, +-32.768 rad/s).
    pub joint_vel_rad_s: f32,
    /// The slow field of this cycle.
    pub slot: TelemetrySlot,
}

impl Telemetry {
    /// The frame for rotation index `index` (taken modulo [`TELEMETRY_SLOT_COUNT`]) from a full
    /// snapshot: what the firmware sends each cycle.
    pub fn from_snapshot(snap: &TelemetrySnapshot, index: u32) -> Self {
        let slot = match index % u32::from(TELEMETRY_SLOT_COUNT) {
            0 => TelemetrySlot::Status(snap.status),
            1 => TelemetrySlot::Sequence(snap.sequence),
            2 => TelemetrySlot::LoadCellForce {
                force_n: snap.load_cell_n,
            },
            3 => TelemetrySlot::MotorPosition {
                pos_rad: snap.motor_pos_rad,
            },
            4 => TelemetrySlot::MotorVelocity {
                vel_rad_s: snap.motor_vel_rad_s,
            },
            5 => TelemetrySlot::CurrentQ { i_q_a: snap.i_q_a },
            6 => TelemetrySlot::BusVoltage { bus_v: snap.bus_v },
            7 => TelemetrySlot::WindingTemp {
                temp_c: snap.winding_temp_c,
            },
            8 => TelemetrySlot::HousingTemp {
                temp_c: snap.housing_temp_c,
            },
            9 => TelemetrySlot::TimeToDerate {
                time_s: snap.time_to_derate_s,
            },
            _ => TelemetrySlot::CommandAge {
                age_s: snap.command_age_s,
            },
        };
        Self {
            force_n: snap.force_n,
            joint_pos_rad: snap.joint_pos_rad,
            joint_vel_rad_s: snap.joint_vel_rad_s,
            slot,
        }
    }
}

/// Every telemetry field: the payload of [`Message::TelemetryFd`], and what a host assembles
/// from classic [`Telemetry`] frames with [`TelemetrySnapshot::merge`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetrySnapshot {
    /// Elastomer force F_k, N.
    pub force_n: f32,
    /// Load-cell force, N.
    pub load_cell_n: f32,
    /// Motor position, rad.
    pub motor_pos_rad: f32,
    /// Motor velocity, rad/s.
    pub motor_vel_rad_s: f32,
    /// Joint position, rad.
    pub joint_pos_rad: f32,
    /// Joint velocity, rad/s.
    pub joint_vel_rad_s: f32,
    /// q-axis current, A.
    pub i_q_a: f32,
    /// Bus voltage, V.
    pub bus_v: f32,
    /// Estimated winding temperature, °C.
    pub winding_temp_c: f32,
    /// Measured housing temperature, °C.
    pub housing_temp_c: f32,
    /// Time left before derating at the present current, s (+inf: never).
    pub time_to_derate_s: f32,
    /// Age of the last accepted command, s (+inf: none yet).
    pub command_age_s: f32,
    /// Telemetry frames sent (wraps).
    pub sequence: u16,
    /// State, mode, controller and fault.
    pub status: NodeStatus,
}

impl Default for TelemetrySnapshot {
    fn default() -> Self {
        Self {
            force_n: 0.0,
            load_cell_n: 0.0,
            motor_pos_rad: 0.0,
            motor_vel_rad_s: 0.0,
            joint_pos_rad: 0.0,
            joint_vel_rad_s: 0.0,
            i_q_a: 0.0,
            bus_v: 0.0,
            winding_temp_c: 0.0,
            housing_temp_c: 0.0,
            time_to_derate_s: f32::INFINITY,
            command_age_s: f32::INFINITY,
            sequence: 0,
            status: NodeStatus::default(),
        }
    }
}

impl TelemetrySnapshot {
    /// Updates the fast fields and the one slow field a classic frame carries.
    pub fn merge(&mut self, t: &Telemetry) {
        self.force_n = t.force_n;
        self.joint_pos_rad = t.joint_pos_rad;
        self.joint_vel_rad_s = t.joint_vel_rad_s;
        match t.slot {
            TelemetrySlot::Status(s) => self.status = s,
            TelemetrySlot::Sequence(n) => self.sequence = n,
            TelemetrySlot::LoadCellForce { force_n } => self.load_cell_n = force_n,
            TelemetrySlot::MotorPosition { pos_rad } => self.motor_pos_rad = pos_rad,
            TelemetrySlot::MotorVelocity { vel_rad_s } => self.motor_vel_rad_s = vel_rad_s,
            TelemetrySlot::CurrentQ { i_q_a } => self.i_q_a = i_q_a,
            TelemetrySlot::BusVoltage { bus_v } => self.bus_v = bus_v,
            TelemetrySlot::WindingTemp { temp_c } => self.winding_temp_c = temp_c,
            TelemetrySlot::HousingTemp { temp_c } => self.housing_temp_c = temp_c,
            TelemetrySlot::TimeToDerate { time_s } => self.time_to_derate_s = time_s,
            TelemetrySlot::CommandAge { age_s } => self.command_age_s = age_s,
        }
    }
}

pub use crate::table::{FieldSink, FieldSource, Message};

impl Message {
    /// The message name (the variant).
    pub const fn name(&self) -> &'static str {
        self.kind().def().name
    }

    /// The control mode a per-node setpoint selects, if this is one.
    pub const fn setpoint_mode(&self) -> Option<ControlMode> {
        match self {
            Message::CurrentSetpoint { .. } => Some(ControlMode::Current),
            Message::ForceSetpoint { .. } => Some(ControlMode::Force),
            Message::JointPositionSetpoint { .. } => Some(ControlMode::JointPosition),
            Message::MotorPositionSetpoint { .. } => Some(ControlMode::MotorPosition),
            Message::JointImpedanceSetpoint { .. } => Some(ControlMode::JointImpedance),
            _ => None,
        }
    }
}

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// A physical field was NaN or infinite (the field name is given).
    NonFinite(&'static str),
    /// The message exists only in CAN FD framing.
    NeedsFd,
    /// The node (or group) is not valid for this message: broadcast-only messages need
    /// [`NodeId::BROADCAST`], per-node messages need 1..=15, groups are 0..=15.
    BadAddress,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::NonFinite(name) => write!(f, "field `{name}` is NaN or infinite"),
            EncodeError::NeedsFd => f.write_str("message needs CAN FD framing"),
            EncodeError::BadAddress => f.write_str("node or group id not valid for this message"),
        }
    }
}

/// Why a frame is not a valid protocol message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// The payload length is not the message's length (or an FD-only message came classic).
    WrongLength,
    /// The id names no message (unknown kind, or a node/broadcast address the kind forbids).
    UnknownId,
    /// An enumeration field holds a number that names no variant.
    OutOfRangeEnum,
    /// A reserved (unused) payload bit is set.
    ReservedBits,
    /// The end-to-end check byte does not match the id and payload
    /// ([`crate::schema::FieldKind::Crc8`]): the frame was corrupted, it is not followed.
    Checksum,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            DecodeError::WrongLength => "wrong payload length for this message",
            DecodeError::UnknownId => "CAN id names no protocol message",
            DecodeError::OutOfRangeEnum => "enumeration field out of range",
            DecodeError::ReservedBits => "reserved bits set",
            DecodeError::Checksum => "end-to-end check does not match",
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for EncodeError {}
#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}

/// The encoder's sink: quantizes and packs each field into the payload.
struct Writer {
    buf: [u8; MAX_FD_LEN],
}

impl FieldSink for Writer {
    type Error = EncodeError;

    fn phys(&mut self, field: &'static Field, value: f32) -> Result<(), EncodeError> {
        let raw = field.quantize(value)?;
        field.put(&mut self.buf, raw);
        Ok(())
    }

    fn int(&mut self, field: &'static Field, raw: i64) -> Result<(), EncodeError> {
        field.put(&mut self.buf, raw);
        Ok(())
    }
}

/// Encodes a message sent by or to `node` into a classic (`fd == false`) or CAN FD frame.
///
/// Physical values are rounded to the field's resolution and saturated at its range; NaN and
/// infinities are refused with [`EncodeError::NonFinite`] (except +inf in the two "time"
/// telemetry fields, where it means "never"). For [`Message::GroupSetpoint`] pass
/// [`NodeId::BROADCAST`]; the group number goes into the id.
pub fn encode(node: NodeId, msg: &Message, fd: bool) -> Result<CanFrame, EncodeError> {
    let kind = msg.kind();
    let def = kind.def();
    if def.fd_only && !fd {
        return Err(EncodeError::NeedsFd);
    }
    let low = match def.addressing {
        Addressing::Broadcast if node.is_broadcast() => 0,
        Addressing::Group if node.is_broadcast() => match msg {
            Message::GroupSetpoint { group, .. } | Message::GroupSetpointFd { group, .. }
                if *group <= NodeId::MAX =>
            {
                *group
            }
            _ => return Err(EncodeError::BadAddress),
        },
        Addressing::NodeOrAll => node.raw(),
        Addressing::Node if !node.is_broadcast() => node.raw(),
        _ => return Err(EncodeError::BadAddress),
    };
    let mut w = Writer {
        buf: [0u8; MAX_FD_LEN],
    };
    msg.write(&mut w)?;
    let id = CanId::new(kind.can_id(low)).ok_or(EncodeError::BadAddress)?;
    for f in def.fields.iter().filter(|f| f.kind == FieldKind::Crc8) {
        let at = usize::from(f.start / 8);
        let check = crate::schema::e2e_check(id.raw(), &w.buf, at);
        f.put(&mut w.buf, i64::from(check));
    }
    let data = w.buf.get(..usize::from(def.len)).unwrap_or(&[]);
    let frame = if fd {
        CanFrame::fd(id, data)
    } else {
        CanFrame::classic(id, data)
    };
    frame.map_err(|_| EncodeError::NeedsFd)
}

/// The decoder's source: unpacks each field from the payload.
struct Reader<'a> {
    data: &'a [u8],
}

impl FieldSource for Reader<'_> {
    type Error = DecodeError;

    fn phys(&mut self, field: &'static Field) -> Result<f32, DecodeError> {
        Ok(field.value(field.get(self.data)))
    }

    fn int(&mut self, field: &'static Field) -> Result<i64, DecodeError> {
        Ok(field.get(self.data))
    }

    fn invalid(&mut self, _field: &'static Field) -> DecodeError {
        DecodeError::OutOfRangeEnum
    }
}

/// Decodes a frame into the node it is from (or addressed to) and the message.
///
/// Broadcast messages (emergency stop, group setpoints) return [`NodeId::BROADCAST`]. Every
/// invalid frame is rejected with a typed error; no input panics.
pub fn decode(frame: &CanFrame) -> Result<(NodeId, Message), DecodeError> {
    let raw_id = frame.id().raw();
    let kind = MessageKind::from_u8((raw_id >> crate::schema::ID_LOW_BITS) as u8)
        .ok_or(DecodeError::UnknownId)?;
    let low = (raw_id & 0x0F) as u8;
    let def = kind.def();
    let node = match def.addressing {
        Addressing::Broadcast if low == 0 => NodeId::BROADCAST,
        Addressing::Group => NodeId::BROADCAST,
        Addressing::NodeOrAll => NodeId::new(low).ok_or(DecodeError::UnknownId)?,
        Addressing::Node if low != 0 => NodeId::new(low).ok_or(DecodeError::UnknownId)?,
        _ => return Err(DecodeError::UnknownId),
    };
    let data = frame.data();
    if data.len() != usize::from(def.len) || (def.fd_only && !frame.is_fd()) {
        return Err(DecodeError::WrongLength);
    }
    if !def.reserved_bits_clear(data) {
        return Err(DecodeError::ReservedBits);
    }
    for f in def.fields.iter().filter(|f| f.kind == FieldKind::Crc8) {
        let at = usize::from(f.start / 8);
        if f.get(data) != i64::from(crate::schema::e2e_check(raw_id, data, at)) {
            return Err(DecodeError::Checksum);
        }
    }
    let msg = Message::read(kind, low, &mut Reader { data })?;
    Ok((node, msg))
}

/// Converts a group-setpoint slot value (SI units of `mode`) to counts: rounded, saturated to
/// -32767..=32767 (-32768 is [`crate::scale::GROUP_SLOT_EMPTY`]).
pub fn group_slot_from_si(mode: ControlMode, value: f32) -> Result<i16, EncodeError> {
    let scale = mode.group_scale().ok_or(EncodeError::BadAddress)?;
    if !value.is_finite() {
        return Err(EncodeError::NonFinite("group slot"));
    }
    let x = value / scale;
    let r = if x >= 0.0 { x + 0.5 } else { x - 0.5 };
    Ok((r as i32).clamp(-32767, 32767) as i16)
}

/// Converts a group-setpoint slot value to SI units of `mode`; `None` for an empty slot or in
/// `Idle`.
pub fn group_slot_to_si(mode: ControlMode, raw: i16) -> Option<f32> {
    if raw == crate::scale::GROUP_SLOT_EMPTY {
        return None;
    }
    mode.group_scale().map(|s| f32::from(raw) * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::fields as f;

    fn node(n: u8) -> NodeId {
        NodeId::actuator(n).unwrap()
    }

    #[test]
    fn addressing_rules() {
        assert_eq!(
            encode(node(1), &Message::EmergencyStop, false),
            Err(EncodeError::BadAddress)
        );
        assert_eq!(
            encode(
                NodeId::BROADCAST,
                &Message::CurrentSetpoint { i_q_a: 1.0 },
                false
            ),
            Err(EncodeError::BadAddress)
        );
        let g = Message::GroupSetpoint {
            group: 16,
            values: [0; 4],
        };
        assert_eq!(
            encode(NodeId::BROADCAST, &g, false),
            Err(EncodeError::BadAddress)
        );
        let fd = Message::TelemetryFd(TelemetrySnapshot::default());
        assert_eq!(encode(node(1), &fd, false), Err(EncodeError::NeedsFd));
        // Estop with a node id in the low bits is not a valid id.
        let f = CanFrame::from_parts(0x003, &[], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::UnknownId));
        // Telemetry "from" node 0.
        let f = CanFrame::from_parts(0x100, &[0; 8], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::UnknownId));
    }

    #[test]
    fn rejects_invalid_frames_with_typed_errors() {
        let f = CanFrame::from_parts(0x7F0, &[], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::UnknownId));
        let f = CanFrame::from_parts(0x021, &[1, 0], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::WrongLength));
        let f = CanFrame::from_parts(0x021, &[0], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::OutOfRangeEnum));
        let f = CanFrame::from_parts(0x021, &[5], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::OutOfRangeEnum));
        // VersionReply byte 3 is reserved.
        let f = CanFrame::from_parts(0x321, &[1, 0, 0, 0x80, 0, 0, 0, 0], false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::ReservedBits));
        // Telemetry slot selector 11 does not exist.
        let mut d = [0u8; 8];
        f::TM_SLOT.put(&mut d, 11);
        let f = CanFrame::from_parts(0x101, &d, false).unwrap();
        assert_eq!(decode(&f), Err(DecodeError::OutOfRangeEnum));
    }

    #[test]
    fn non_finite_is_refused_and_saturation_applies() {
        let m = Message::ForceSetpoint {
            force_n: f32::NAN,
            ff_n: 0.0,
        };
        assert_eq!(
            encode(node(1), &m, false),
            Err(EncodeError::NonFinite("force_n"))
        );
        let m = Message::ForceSetpoint {
            force_n: 1.0e6,
            ff_n: -1.0e6,
        };
        let (_, back) = decode(&encode(node(1), &m, false).unwrap()).unwrap();
        assert_eq!(
            back,
            Message::ForceSetpoint {
                force_n: 8191.75,
                ff_n: -8192.0
            }
        );
    }

    #[test]
    fn snapshot_rotation_covers_every_slot() {
        let snap = TelemetrySnapshot {
            force_n: 100.0,
            load_cell_n: 99.0,
            motor_pos_rad: 12.0,
            motor_vel_rad_s: -3.0,
            joint_pos_rad: 0.5,
            joint_vel_rad_s: 1.0,
            i_q_a: 2.0,
            bus_v: 48.0,
            winding_temp_c: 60.0,
            housing_temp_c: 30.0,
            time_to_derate_s: 12.5,
            command_age_s: 0.001,
            sequence: 77,
            status: NodeStatus::default(),
        };
        let mut assembled = TelemetrySnapshot::default();
        for i in 0..u32::from(TELEMETRY_SLOT_COUNT) {
            let t = Telemetry::from_snapshot(&snap, i);
            assert_eq!(u32::from(t.slot.index()), i);
            assembled.merge(&t);
        }
        assert_eq!(assembled, snap);
    }

    #[test]
    fn group_slot_helpers() {
        assert_eq!(group_slot_from_si(ControlMode::Force, 100.0), Ok(400));
        assert_eq!(group_slot_from_si(ControlMode::Force, -1.0e9), Ok(-32767));
        assert_eq!(group_slot_to_si(ControlMode::Force, 400), Some(100.0));
        assert_eq!(group_slot_to_si(ControlMode::Force, i16::MIN), None);
        assert_eq!(group_slot_to_si(ControlMode::Idle, 1), None);
        assert!(group_slot_from_si(ControlMode::Idle, 1.0).is_err());
    }
}
