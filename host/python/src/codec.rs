//! Messages as named fields: the bridge between `vlca_protocol::Message` and Python keyword
//! arguments and dictionaries.
//!
//! Nothing here knows a message by hand. The field names are the signal names of
//! `vlca_protocol::schema` (and so of the generated DBC), and the mapping between a `Message`
//! variant and its fields is the one the protocol's message table defines:
//! - a received frame is checked with `vlca_protocol::decode` (so Python rejects exactly the
//!   frames the Rust tools reject), then read field by field with the schema's mux-aware walker
//!   [`MessageDef::fields_in`] ([`frame_fields`]);
//! - a `Message` becomes named fields through `Message::write` ([`message_to_fields`]);
//! - named fields become a `Message` through `Message::read` ([`message_from_fields`]), then
//!   `vlca_protocol::encode` makes the frame.
//!
//! Nested structures come out flat (`NodeStatus` becomes `state`, `mode`, `controller`,
//! `fault`; the classic telemetry slot becomes `slot` plus the one slow field it carries), and
//! `GroupSetpoint` and `GroupSetpointFd` also carry `group`, the low id bits.

use std::collections::HashMap;

use std::convert::Infallible;

use vlca_protocol::schema::{
    Addressing, Field, FieldKind, MessageDef, MessageKind, TELEMETRY_SLOT_NAMES,
};
use vlca_protocol::table::{FieldSink, FieldSource};
use vlca_protocol::{
    CanFrame, CommissionStep, ControlMode, FaultCode, ForceController, Message, NmtCommand,
    NodeState, ParamStatus, TelemetrySnapshot, UpdateCommand, UpdatePhase, UpdateStatus,
};

/// The enumerations a field can hold; Python maps each to its `IntEnum` class of the same name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EnumType {
    /// `vlca_protocol::FaultCode`.
    FaultCode,
    /// `vlca_protocol::NodeState`.
    NodeState,
    /// `vlca_protocol::ControlMode`.
    ControlMode,
    /// `vlca_protocol::ForceController`.
    ForceController,
    /// `vlca_protocol::NmtCommand`.
    NmtCommand,
    /// `vlca_protocol::ParamStatus`.
    ParamStatus,
    /// The classic telemetry slot selector (`vlca_protocol::schema::TELEMETRY_SLOT_NAMES`).
    TelemetrySlot,
    /// `vlca_protocol::CommissionStep`.
    CommissionStep,
    /// `vlca_protocol::UpdateStatus`.
    UpdateStatus,
    /// `vlca_protocol::UpdatePhase`.
    UpdatePhase,
    /// `vlca_protocol::UpdateCommand`.
    UpdateCommand,
}

impl EnumType {
    /// Every enumeration.
    pub const ALL: [EnumType; 11] = [
        EnumType::FaultCode,
        EnumType::NodeState,
        EnumType::ControlMode,
        EnumType::ForceController,
        EnumType::NmtCommand,
        EnumType::ParamStatus,
        EnumType::TelemetrySlot,
        EnumType::CommissionStep,
        EnumType::UpdateStatus,
        EnumType::UpdatePhase,
        EnumType::UpdateCommand,
    ];

    /// The Python class name.
    pub const fn name(self) -> &'static str {
        match self {
            EnumType::FaultCode => "FaultCode",
            EnumType::NodeState => "NodeState",
            EnumType::ControlMode => "ControlMode",
            EnumType::ForceController => "ForceController",
            EnumType::NmtCommand => "NmtCommand",
            EnumType::ParamStatus => "ParamStatus",
            EnumType::TelemetrySlot => "TelemetrySlot",
            EnumType::CommissionStep => "CommissionStep",
            EnumType::UpdateStatus => "UpdateStatus",
            EnumType::UpdatePhase => "UpdatePhase",
            EnumType::UpdateCommand => "UpdateCommand",
        }
    }

    /// `(lower-case name, number)` of every member, from the Rust definitions.
    pub fn members(self) -> Vec<(&'static str, u8)> {
        match self {
            EnumType::FaultCode => FaultCode::ALL
                .iter()
                .map(|c| (c.name(), c.code()))
                .collect(),
            EnumType::NodeState => NodeState::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::ControlMode => ControlMode::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::ForceController => ForceController::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::NmtCommand => NmtCommand::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::ParamStatus => ParamStatus::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::CommissionStep => CommissionStep::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::TelemetrySlot => TELEMETRY_SLOT_NAMES
                .iter()
                .enumerate()
                .map(|(i, n)| (*n, i as u8))
                .collect(),
            EnumType::UpdateStatus => UpdateStatus::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::UpdatePhase => UpdatePhase::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
            EnumType::UpdateCommand => UpdateCommand::ALL
                .iter()
                .map(|c| (c.name(), c.number()))
                .collect(),
        }
    }

    /// The enumeration behind an enum field, found by its name table.
    pub fn of_names(names: &[&str]) -> Option<EnumType> {
        EnumType::ALL.into_iter().find(|t| {
            let m = t.members();
            m.len() == names.iter().filter(|n| !n.is_empty()).count()
                && m.iter()
                    .all(|(n, v)| names.get(usize::from(*v)).is_some_and(|x| x == n))
        })
    }

    /// The number of a member given by its lower-case name (or upper-case Python member name).
    pub fn number_of(self, name: &str) -> Option<u8> {
        let lower = name.to_ascii_lowercase();
        self.members()
            .into_iter()
            .find(|(n, _)| *n == lower)
            .map(|(_, v)| v)
    }
}

/// A decoded field value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A physical value in SI units (the f32 that `vlca_protocol::decode` produced).
    Float(f32),
    /// An integer (counters, ids, keys, group slots).
    Int(i64),
    /// An enumeration member by number.
    Enum(EnumType, u8),
}

/// A field value given by Python.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// An `int` (also an `IntEnum` member or a `bool`).
    Int(i64),
    /// A `float`.
    Float(f64),
    /// A `str` (an enumeration member's name).
    Name(String),
}

/// Why named fields do not make a message.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FieldError {
    /// No message has this name.
    #[error("unknown message kind `{0}` (see vlca.MESSAGES for the names)")]
    UnknownKind(String),
    /// A required field is missing.
    #[error("{kind}: missing field `{field}`")]
    Missing {
        /// The message.
        kind: &'static str,
        /// The field.
        field: &'static str,
    },
    /// A field the message does not have.
    #[error("{kind}: unknown field(s) {fields} (expected {expected})")]
    Unknown {
        /// The message.
        kind: &'static str,
        /// The extra names.
        fields: String,
        /// The names the message takes.
        expected: String,
    },
    /// A value of the wrong type or outside the field's integer range.
    #[error("{kind}.{field}: {reason}")]
    BadValue {
        /// The message.
        kind: &'static str,
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// The snapshot's fields, in schema order: those of the `TelemetryFd` message that carries it.
pub fn snapshot_fields(t: &TelemetrySnapshot) -> Vec<(&'static str, Value)> {
    message_to_fields(&Message::TelemetryFd(*t))
}

/// A field's value as Python sees it: enumerations by member, integers as integers, the rest
/// as the physical f32.
fn field_value(f: &Field, raw: i64, phys: f32) -> Value {
    match f.kind {
        FieldKind::Enum(names) => match (EnumType::of_names(names), u8::try_from(raw)) {
            (Some(t), Ok(n)) => Value::Enum(t, n),
            _ => Value::Int(raw),
        },
        FieldKind::Integer | FieldKind::Crc8 => Value::Int(raw),
        FieldKind::Scaled | FieldKind::ScaledInfMax | FieldKind::Float32 => Value::Float(phys),
    }
}

/// The `group` pseudo-field of a group message (the low id bits).
const GROUP: &str = "group";

/// The fields of a frame that `vlca_protocol::decode` accepted as a `def` message, read with
/// the schema's walker (only the slot the selector chooses), with the schema's signal names.
pub fn frame_fields(def: &'static MessageDef, frame: &CanFrame) -> Vec<(&'static str, Value)> {
    let mut v = Vec::new();
    if def.addressing == Addressing::Group {
        v.push((GROUP, Value::Int(i64::from(frame.id().raw() & 0x0F))));
    }
    // The end-to-end check is the codec's: `decode` has verified it, `encode` writes it.
    for (f, raw) in def
        .fields_in(frame.data())
        .filter(|(f, _)| f.kind != FieldKind::Crc8)
    {
        v.push((f.name, field_value(f, raw, f.value(raw))));
    }
    v
}

/// Collects what `Message::write` hands out as named values (exact f32s, not quantized).
struct Collect(Vec<(&'static str, Value)>);

impl FieldSink for Collect {
    type Error = Infallible;

    fn phys(&mut self, field: &'static Field, value: f32) -> Result<(), Infallible> {
        self.0.push((field.name, field_value(field, 0, value)));
        Ok(())
    }

    fn int(&mut self, field: &'static Field, raw: i64) -> Result<(), Infallible> {
        self.0.push((field.name, field_value(field, raw, 0.0)));
        Ok(())
    }
}

/// Flattens a message into `(field name, value)` pairs with the schema's signal names.
///
/// `GroupSetpoint` and `GroupSetpointFd` also carry `group` (the low id bits, not a payload
/// field).
pub fn message_to_fields(msg: &Message) -> Vec<(&'static str, Value)> {
    let mut c = Collect(Vec::new());
    if let Message::GroupSetpoint { group, .. } | Message::GroupSetpointFd { group, .. } = msg {
        c.0.push((GROUP, Value::Int(i64::from(*group))));
    }
    match msg.write(&mut c) {
        Ok(()) => c.0,
        Err(never) => match never {},
    }
}

/// The message kind with this name (`"ForceSetpoint"`, the `Message` variant).
pub fn kind_by_name(name: &str) -> Option<MessageKind> {
    MessageKind::ALL
        .iter()
        .copied()
        .find(|k| k.def().name == name)
}

/// Reads named fields, remembering which were used so that extra names can be reported.
struct Fields<'a> {
    kind: &'static str,
    map: &'a HashMap<String, Input>,
    used: Vec<&'static str>,
}

impl Fields<'_> {
    fn get(&mut self, field: &'static str) -> Result<Option<&Input>, FieldError> {
        self.used.push(field);
        Ok(self.map.get(field))
    }

    fn bad(&self, field: &'static str, reason: impl Into<String>) -> FieldError {
        FieldError::BadValue {
            kind: self.kind,
            field,
            reason: reason.into(),
        }
    }

    fn missing(&self, field: &'static str) -> FieldError {
        FieldError::Missing {
            kind: self.kind,
            field,
        }
    }

    /// A physical value; `default` makes the field optional.
    fn float(&mut self, field: &'static str, default: Option<f32>) -> Result<f32, FieldError> {
        match self.get(field)?.cloned() {
            Some(Input::Float(x)) => Ok(x as f32),
            Some(Input::Int(i)) => Ok(i as f32),
            Some(Input::Name(_)) => Err(self.bad(field, "expected a number, got a string")),
            None => default.ok_or_else(|| self.missing(field)),
        }
    }

    /// An integer within `lo..=hi`; a float with no fractional part is taken too.
    fn int_in(&mut self, field: &'static str, lo: i64, hi: i64) -> Result<i64, FieldError> {
        let i = match self.get(field)?.cloned() {
            Some(Input::Int(i)) => i,
            Some(Input::Float(x)) if x.fract() == 0.0 && x.abs() < 9.0e15 => x as i64,
            Some(_) => return Err(self.bad(field, "expected an integer")),
            None => return Err(self.missing(field)),
        };
        if (lo..=hi).contains(&i) {
            Ok(i)
        } else {
            Err(self.bad(
                field,
                format!("{i} does not fit the field's range {lo}..={hi}"),
            ))
        }
    }

    fn enumerated(&mut self, field: &'static str, ty: EnumType) -> Result<u8, FieldError> {
        let number = match self.get(field)?.cloned() {
            Some(Input::Int(i)) => u8::try_from(i).ok(),
            Some(Input::Name(n)) => ty.number_of(&n),
            Some(Input::Float(_)) => None,
            None => return Err(self.missing(field)),
        };
        number
            .filter(|n| ty.members().iter().any(|(_, v)| v == n))
            .ok_or_else(|| self.bad(field, format!("not a {} member", ty.name())))
    }

    fn finish(self) -> Result<(), FieldError> {
        let mut extra: Vec<&str> = self
            .map
            .keys()
            .map(String::as_str)
            .filter(|k| !self.used.contains(k))
            .collect();
        if extra.is_empty() {
            return Ok(());
        }
        extra.sort_unstable();
        Err(FieldError::Unknown {
            kind: self.kind,
            fields: extra.join(", "),
            expected: if self.used.is_empty() {
                "none".to_string()
            } else {
                self.used.join(", ")
            },
        })
    }
}

/// Feed-forward fields and setpoint velocities may be left out (they default to 0).
fn optional(field: &Field) -> bool {
    field.name.starts_with("ff_") || field.name == "vel_rad_s"
}

impl FieldSource for Fields<'_> {
    type Error = FieldError;

    fn phys(&mut self, field: &'static Field) -> Result<f32, FieldError> {
        self.float(field.name, optional(field).then_some(0.0))
    }

    fn int(&mut self, field: &'static Field) -> Result<i64, FieldError> {
        match field.kind {
            FieldKind::Enum(names) => match EnumType::of_names(names) {
                Some(ty) => self.enumerated(field.name, ty).map(i64::from),
                None => Err(self.bad(field.name, "unknown enumeration")),
            },
            _ => {
                let (lo, hi) = field.raw_range();
                self.int_in(field.name, lo, hi)
            }
        }
    }

    fn invalid(&mut self, field: &'static Field) -> FieldError {
        self.bad(field.name, "invalid")
    }
}

/// Every field name a message takes from Python, in schema order: `group` for a group
/// message, then the schema's fields (every multiplexed slot's too), without the end-to-end
/// check that `encode` writes.
pub fn field_names(def: &MessageDef) -> Vec<&'static str> {
    let group = (def.addressing == Addressing::Group).then_some(GROUP);
    group
        .into_iter()
        .chain(
            def.fields
                .iter()
                .filter(|f| f.kind != FieldKind::Crc8)
                .map(|f| f.name),
        )
        .collect()
}

/// Builds the message `kind` from named fields.
///
/// Feed-forward fields (`ff_n`, `ff_torque_nm`) and setpoint velocities default to 0; every other
/// field is required. Enumeration fields take a number or a member name. Unknown names are an
/// error, so a typo never silently sends a zero.
pub fn message_from_fields(
    kind: &str,
    map: &HashMap<String, Input>,
) -> Result<Message, FieldError> {
    let k = kind_by_name(kind).ok_or_else(|| FieldError::UnknownKind(kind.to_string()))?;
    // A name no field of the message has is reported first, by name: a typo (`forc_n`) must
    // not surface as the missing field it was meant to be.
    let names = field_names(k.def());
    let mut unknown: Vec<&str> = map
        .keys()
        .map(String::as_str)
        .filter(|n| !names.contains(n))
        .collect();
    if !unknown.is_empty() {
        unknown.sort_unstable();
        return Err(FieldError::Unknown {
            kind: k.def().name,
            fields: unknown.join(", "),
            expected: if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            },
        });
    }
    let mut f = Fields {
        kind: k.def().name,
        map,
        used: Vec::new(),
    };
    let low = match k.def().addressing {
        Addressing::Group => f.int_in(GROUP, 0, i64::from(u8::MAX))? as u8,
        _ => 0,
    };
    let msg = Message::read(k, low, &mut f)?;
    f.finish()?;
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_protocol::schema::Mux;
    use vlca_protocol::{decode, encode, FwVersion, NodeId, NodeStatus, Telemetry};

    fn samples() -> Vec<Message> {
        let status = NodeStatus {
            state: NodeState::Enabled,
            mode: ControlMode::Force,
            controller: ForceController::PdMDob,
            fault: FaultCode::None,
        };
        let snap = TelemetrySnapshot {
            force_n: 812.5,
            load_cell_n: 800.25,
            motor_pos_rad: 12.5,
            motor_vel_rad_s: -40.0,
            joint_pos_rad: 0.5,
            joint_vel_rad_s: -1.25,
            i_q_a: 7.5,
            bus_v: 48.0,
            winding_temp_c: 95.5,
            housing_temp_c: 40.25,
            time_to_derate_s: f32::INFINITY,
            command_age_s: 0.0012,
            sequence: 4242,
            status,
        };
        let mut v = vec![
            Message::EmergencyStop,
            Message::Fault {
                code: FaultCode::WindingOverTemp,
                state: NodeState::Fault,
                detail: 7,
                uptime_ms: 123_456,
            },
            Message::Nmt(NmtCommand::Enable),
            Message::GroupSetpoint {
                group: 3,
                values: [1, -2, 300, i16::MIN],
            },
            Message::CurrentSetpoint { i_q_a: -3.5 },
            Message::ForceSetpoint {
                force_n: 120.0,
                ff_n: 5.0,
            },
            Message::JointPositionSetpoint {
                pos_rad: 0.5,
                vel_rad_s: 0.25,
                ff_torque_nm: 1.0,
            },
            Message::MotorPositionSetpoint {
                pos_rad: 10.0,
                vel_rad_s: 2.0,
                current_ff_a: -1.5,
            },
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 200.0,
                damping_nms_per_rad: 3.0,
                setpoint_rad: 0.1,
                ff_torque_nm: -2.0,
            },
            Message::SelectController {
                controller: ForceController::PidM,
            },
            Message::TelemetryFd(snap),
            Message::ParamRead { id: 1 },
            Message::ParamWrite { id: 1, value: 4.0 },
            Message::ParamSave {
                key: vlca_protocol::PARAM_SAVE_KEY,
            },
            Message::ParamAck {
                id: 19,
                status: ParamStatus::NotWhileEnabled,
                value: 0.1,
            },
            Message::Heartbeat {
                status,
                bench: true,
                uptime_ms: 99,
                instance: 0xbeef,
            },
            Message::VersionQuery,
            Message::VersionReply {
                firmware: FwVersion {
                    major: 1,
                    minor: 2,
                    patch: 3,
                },
                protocol_hash: vlca_protocol::PROTOCOL_HASH,
            },
        ];
        for i in 0..u32::from(vlca_protocol::TELEMETRY_SLOT_COUNT) {
            v.push(Message::Telemetry(Telemetry::from_snapshot(&snap, i)));
        }
        // Every message's golden cases too, so a new table entry is covered without a
        // hand-written sample here.
        v.extend(
            vlca_protocol::gen::golden_cases()
                .into_iter()
                .map(|c| c.msg),
        );
        v
    }

    fn node_for(m: &Message) -> NodeId {
        match m.kind().def().addressing {
            vlca_protocol::schema::Addressing::Broadcast
            | vlca_protocol::schema::Addressing::Group => NodeId::BROADCAST,
            _ => NodeId::actuator(2).unwrap(),
        }
    }

    fn to_input(v: &Value) -> Input {
        match v {
            Value::Float(x) => Input::Float(f64::from(*x)),
            Value::Int(i) => Input::Int(*i),
            Value::Enum(_, n) => Input::Int(i64::from(*n)),
        }
    }

    #[test]
    fn every_kind_has_a_sample() {
        let s = samples();
        for k in MessageKind::ALL {
            assert!(s.iter().any(|m| m.kind() == k), "{k:?}");
        }
    }

    #[test]
    fn field_names_are_the_schema_signal_names() {
        for m in samples() {
            let def = m.kind().def();
            let names: Vec<&str> = message_to_fields(&m)
                .iter()
                .map(|(n, _)| *n)
                .filter(|n| *n != "group")
                .collect();
            let slot = match &m {
                Message::Telemetry(t) => Some(t.slot.index()),
                _ => None,
            };
            let expected: Vec<&str> = def
                .fields
                .iter()
                .filter(|f| match f.mux {
                    Mux::Slot(s) => Some(s) == slot,
                    _ => true,
                })
                // The end-to-end check is the codec's, not a value of the message.
                .filter(|f| f.kind != FieldKind::Crc8)
                .map(|f| f.name)
                .collect();
            let (mut a, mut b) = (names.clone(), expected.clone());
            a.sort_unstable();
            b.sort_unstable();
            assert_eq!(a, b, "{}", def.name);
        }
    }

    #[test]
    fn flattened_values_match_the_schema_reading_of_the_bytes() {
        for m in samples() {
            let fd = m.kind().def().fd_only;
            let frame = encode(node_for(&m), &m, fd).unwrap();
            let (_, back) = decode(&frame).unwrap();
            let def = m.kind().def();
            for (name, value) in message_to_fields(&back) {
                if name == "group" {
                    continue;
                }
                let field = def
                    .fields
                    .iter()
                    .find(|f| {
                        f.name == name
                            && match (f.mux, &back) {
                                (Mux::Slot(s), Message::Telemetry(t)) => s == t.slot.index(),
                                _ => true,
                            }
                    })
                    .unwrap();
                let raw = field.get(frame.data());
                match (value, field.kind) {
                    (Value::Float(x), FieldKind::Float32) => {
                        assert_eq!(x.to_bits() as i64, raw, "{name}")
                    }
                    (Value::Float(x), _) => assert_eq!(x.to_bits(), field.value(raw).to_bits()),
                    (Value::Int(i), _) => assert_eq!(i, raw, "{name}"),
                    (Value::Enum(_, n), _) => assert_eq!(i64::from(n), raw, "{name}"),
                }
            }
        }
    }

    #[test]
    fn fields_round_trip_to_the_same_message() {
        for m in samples() {
            let map: HashMap<String, Input> = message_to_fields(&m)
                .iter()
                .map(|(n, v)| (n.to_string(), to_input(v)))
                .collect();
            let back = message_from_fields(m.kind().def().name, &map).unwrap();
            assert_eq!(back, m);
        }
    }

    #[test]
    fn bad_fields_are_typed_errors() {
        let mut map = HashMap::new();
        assert_eq!(
            message_from_fields("Nope", &map),
            Err(FieldError::UnknownKind("Nope".into()))
        );
        assert!(matches!(
            message_from_fields("ForceSetpoint", &map),
            Err(FieldError::Missing {
                field: "force_n",
                ..
            })
        ));
        // A typo is named, even when it stands for a required field.
        map.insert("forc_n".into(), Input::Float(10.0));
        match message_from_fields("ForceSetpoint", &map) {
            Err(FieldError::Unknown {
                fields, expected, ..
            }) => {
                assert_eq!(fields, "forc_n");
                assert_eq!(expected, "force_n, ff_n");
            }
            other => panic!("{other:?}"),
        }
        map.remove("forc_n");
        map.insert("force_n".into(), Input::Float(10.0));
        map.insert("forse_ff".into(), Input::Float(1.0));
        assert!(matches!(
            message_from_fields("ForceSetpoint", &map),
            Err(FieldError::Unknown { .. })
        ));
        let mut nmt = HashMap::new();
        nmt.insert("command".into(), Input::Name("ENABLE".into()));
        assert_eq!(
            message_from_fields("Nmt", &nmt),
            Ok(Message::Nmt(NmtCommand::Enable))
        );
        nmt.insert("command".into(), Input::Int(0));
        assert!(matches!(
            message_from_fields("Nmt", &nmt),
            Err(FieldError::BadValue { .. })
        ));
        let mut p = HashMap::new();
        p.insert("id".into(), Input::Int(300));
        assert!(matches!(
            message_from_fields("ParamRead", &p),
            Err(FieldError::BadValue { .. })
        ));
    }

    #[test]
    fn enum_tables_come_from_rust() {
        assert_eq!(EnumType::NodeState.number_of("ENABLED"), Some(2));
        assert_eq!(EnumType::TelemetrySlot.members().len(), 11);
        assert_eq!(EnumType::FaultCode.members().len(), FaultCode::ALL.len());
    }
}
