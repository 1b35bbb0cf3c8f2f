//! Messages as named fields: the bridge between `vlca_protocol::Message` and Python keyword
//! arguments and dictionaries.
//!
//! Decoding always goes through `vlca_protocol::decode` (so Python rejects exactly the frames the
//! Rust tools reject); the resulting `Message` is then flattened into `(field name, value)` pairs.
//! Encoding builds a `Message` from named fields and calls `vlca_protocol::encode`. The field
//! names are the signal names of `vlca_protocol::schema` (and so of the generated DBC): nested
//! structures are flattened (`NodeStatus` becomes `state`, `mode`, `controller`, `fault`; the
//! classic telemetry slot becomes `slot` plus the one slow field it carries). A unit test checks
//! every message's names against the schema.

use std::collections::HashMap;

use vlca_protocol::schema::{MessageKind, TELEMETRY_SLOT_NAMES};
use vlca_protocol::{
    ControlMode, FaultCode, ForceController, FwVersion, Message, NmtCommand, NodeState, NodeStatus,
    ParamStatus, Telemetry, TelemetrySlot, TelemetrySnapshot,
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
}

impl EnumType {
    /// Every enumeration.
    pub const ALL: [EnumType; 7] = [
        EnumType::FaultCode,
        EnumType::NodeState,
        EnumType::ControlMode,
        EnumType::ForceController,
        EnumType::NmtCommand,
        EnumType::ParamStatus,
        EnumType::TelemetrySlot,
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
            EnumType::TelemetrySlot => TELEMETRY_SLOT_NAMES
                .iter()
                .enumerate()
                .map(|(i, n)| (*n, i as u8))
                .collect(),
        }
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

fn status_fields(s: &NodeStatus) -> [(&'static str, Value); 4] {
    [
        ("state", Value::Enum(EnumType::NodeState, s.state.number())),
        ("mode", Value::Enum(EnumType::ControlMode, s.mode.number())),
        (
            "controller",
            Value::Enum(EnumType::ForceController, s.controller.number()),
        ),
        ("fault", Value::Enum(EnumType::FaultCode, s.fault.code())),
    ]
}

fn slot_fields(slot: &TelemetrySlot) -> Vec<(&'static str, Value)> {
    use Value::Float as F;
    let mut v = vec![("slot", Value::Enum(EnumType::TelemetrySlot, slot.index()))];
    match *slot {
        TelemetrySlot::Status(s) => v.extend(status_fields(&s)),
        TelemetrySlot::Sequence(n) => v.push(("sequence", Value::Int(i64::from(n)))),
        TelemetrySlot::LoadCellForce { force_n } => v.push(("load_cell_n", F(force_n))),
        TelemetrySlot::MotorPosition { pos_rad } => v.push(("motor_pos_rad", F(pos_rad))),
        TelemetrySlot::MotorVelocity { vel_rad_s } => v.push(("motor_vel_rad_s", F(vel_rad_s))),
        TelemetrySlot::CurrentQ { i_q_a } => v.push(("i_q_a", F(i_q_a))),
        TelemetrySlot::BusVoltage { bus_v } => v.push(("bus_v", F(bus_v))),
        TelemetrySlot::WindingTemp { temp_c } => v.push(("winding_temp_c", F(temp_c))),
        TelemetrySlot::HousingTemp { temp_c } => v.push(("housing_temp_c", F(temp_c))),
        TelemetrySlot::TimeToDerate { time_s } => v.push(("time_to_derate_s", F(time_s))),
        TelemetrySlot::CommandAge { age_s } => v.push(("command_age_s", F(age_s))),
    }
    v
}

/// The snapshot's fields, in schema order.
pub fn snapshot_fields(t: &TelemetrySnapshot) -> Vec<(&'static str, Value)> {
    use Value::Float as F;
    let mut v = vec![
        ("force_n", F(t.force_n)),
        ("load_cell_n", F(t.load_cell_n)),
        ("motor_pos_rad", F(t.motor_pos_rad)),
        ("motor_vel_rad_s", F(t.motor_vel_rad_s)),
        ("joint_pos_rad", F(t.joint_pos_rad)),
        ("joint_vel_rad_s", F(t.joint_vel_rad_s)),
        ("i_q_a", F(t.i_q_a)),
        ("bus_v", F(t.bus_v)),
        ("winding_temp_c", F(t.winding_temp_c)),
        ("housing_temp_c", F(t.housing_temp_c)),
        ("time_to_derate_s", F(t.time_to_derate_s)),
        ("command_age_s", F(t.command_age_s)),
        ("sequence", Value::Int(i64::from(t.sequence))),
    ];
    v.extend(status_fields(&t.status));
    v
}

/// Flattens a message into `(field name, value)` pairs with the schema's signal names.
///
/// `GroupSetpoint` also carries `group` (the low id bits, not a payload field).
pub fn message_to_fields(msg: &Message) -> Vec<(&'static str, Value)> {
    use Value::{Enum as E, Float as F, Int as I};
    match msg {
        Message::EmergencyStop | Message::VersionQuery => vec![],
        Message::Fault {
            code,
            state,
            detail,
            uptime_ms,
        } => vec![
            ("code", E(EnumType::FaultCode, code.code())),
            ("state", E(EnumType::NodeState, state.number())),
            ("detail", I(i64::from(*detail))),
            ("uptime_ms", I(i64::from(*uptime_ms))),
        ],
        Message::Nmt(cmd) => vec![("command", E(EnumType::NmtCommand, cmd.number()))],
        Message::GroupSetpoint { group, values } => {
            let mut v = vec![("group", I(i64::from(*group)))];
            for (name, x) in ["slot0", "slot1", "slot2", "slot3"].iter().zip(values) {
                v.push((name, I(i64::from(*x))));
            }
            v
        }
        Message::CurrentSetpoint { i_q_a } => vec![("i_q_a", F(*i_q_a))],
        Message::ForceSetpoint { force_n, ff_n } => {
            vec![("force_n", F(*force_n)), ("ff_n", F(*ff_n))]
        }
        Message::JointPositionSetpoint {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
        } => vec![
            ("pos_rad", F(*pos_rad)),
            ("vel_rad_s", F(*vel_rad_s)),
            ("ff_torque_nm", F(*ff_torque_nm)),
        ],
        Message::MotorPositionSetpoint { pos_rad, vel_rad_s } => {
            vec![("pos_rad", F(*pos_rad)), ("vel_rad_s", F(*vel_rad_s))]
        }
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        } => vec![
            ("stiffness_nm_per_rad", F(*stiffness_nm_per_rad)),
            ("damping_nms_per_rad", F(*damping_nms_per_rad)),
            ("setpoint_rad", F(*setpoint_rad)),
            ("ff_torque_nm", F(*ff_torque_nm)),
        ],
        Message::SelectController { controller } => vec![(
            "controller",
            E(EnumType::ForceController, controller.number()),
        )],
        Message::Telemetry(t) => {
            let mut v = vec![
                ("force_n", F(t.force_n)),
                ("joint_pos_rad", F(t.joint_pos_rad)),
                ("joint_vel_rad_s", F(t.joint_vel_rad_s)),
            ];
            v.extend(slot_fields(&t.slot));
            v
        }
        Message::TelemetryFd(t) => snapshot_fields(t),
        Message::ParamRead { id } => vec![("id", I(i64::from(*id)))],
        Message::ParamWrite { id, value } => vec![("id", I(i64::from(*id))), ("value", F(*value))],
        Message::ParamSave { key } => vec![("key", I(i64::from(*key)))],
        Message::ParamAck { id, status, value } => vec![
            ("id", I(i64::from(*id))),
            ("status", E(EnumType::ParamStatus, status.number())),
            ("value", F(*value)),
        ],
        Message::Heartbeat {
            status,
            uptime_ms,
            instance,
        } => {
            let mut v = status_fields(status).to_vec();
            v.push(("uptime_ms", I(i64::from(*uptime_ms))));
            v.push(("instance", I(i64::from(*instance))));
            v
        }
        Message::VersionReply {
            firmware,
            protocol_hash,
        } => vec![
            ("fw_major", I(i64::from(firmware.major))),
            ("fw_minor", I(i64::from(firmware.minor))),
            ("fw_patch", I(i64::from(firmware.patch))),
            ("protocol_hash", I(i64::from(*protocol_hash))),
        ],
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

    fn int<T: TryFrom<i64>>(&mut self, field: &'static str) -> Result<T, FieldError> {
        match self.get(field)?.cloned() {
            Some(Input::Int(i)) => T::try_from(i).map_err(|_| {
                self.bad(
                    field,
                    format!(
                        "{i} does not fit the field's {} range",
                        std::any::type_name::<T>()
                    ),
                )
            }),
            Some(Input::Float(x)) if x.fract() == 0.0 && x.abs() < 9.0e15 => {
                let i = x as i64;
                T::try_from(i).map_err(|_| self.bad(field, format!("{i} out of range")))
            }
            Some(_) => Err(self.bad(field, "expected an integer")),
            None => Err(self.missing(field)),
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

    fn status(&mut self) -> Result<NodeStatus, FieldError> {
        let bad = |s: &Self, f: &'static str| s.bad(f, "invalid");
        let state = self.enumerated("state", EnumType::NodeState)?;
        let mode = self.enumerated("mode", EnumType::ControlMode)?;
        let controller = self.enumerated("controller", EnumType::ForceController)?;
        let fault = self.enumerated("fault", EnumType::FaultCode)?;
        Ok(NodeStatus {
            state: NodeState::from_u8(state).ok_or_else(|| bad(self, "state"))?,
            mode: ControlMode::from_u8(mode).ok_or_else(|| bad(self, "mode"))?,
            controller: ForceController::from_u8(controller)
                .ok_or_else(|| bad(self, "controller"))?,
            fault: FaultCode::from_code(fault).ok_or_else(|| bad(self, "fault"))?,
        })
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
    let mut f = Fields {
        kind: k.def().name,
        map,
        used: Vec::new(),
    };
    let zero = Some(0.0);
    let msg = match k {
        MessageKind::EmergencyStop => Message::EmergencyStop,
        MessageKind::VersionQuery => Message::VersionQuery,
        MessageKind::Fault => {
            let code = f.enumerated("code", EnumType::FaultCode)?;
            let state = f.enumerated("state", EnumType::NodeState)?;
            Message::Fault {
                code: FaultCode::from_code(code).ok_or_else(|| f.bad("code", "invalid"))?,
                state: NodeState::from_u8(state).ok_or_else(|| f.bad("state", "invalid"))?,
                detail: f.int("detail")?,
                uptime_ms: f.int("uptime_ms")?,
            }
        }
        MessageKind::Nmt => {
            let c = f.enumerated("command", EnumType::NmtCommand)?;
            Message::Nmt(NmtCommand::from_u8(c).ok_or_else(|| f.bad("command", "invalid"))?)
        }
        MessageKind::GroupSetpoint => Message::GroupSetpoint {
            group: f.int("group")?,
            values: [
                f.int("slot0")?,
                f.int("slot1")?,
                f.int("slot2")?,
                f.int("slot3")?,
            ],
        },
        MessageKind::CurrentSetpoint => Message::CurrentSetpoint {
            i_q_a: f.float("i_q_a", None)?,
        },
        MessageKind::ForceSetpoint => Message::ForceSetpoint {
            force_n: f.float("force_n", None)?,
            ff_n: f.float("ff_n", zero)?,
        },
        MessageKind::JointPositionSetpoint => Message::JointPositionSetpoint {
            pos_rad: f.float("pos_rad", None)?,
            vel_rad_s: f.float("vel_rad_s", zero)?,
            ff_torque_nm: f.float("ff_torque_nm", zero)?,
        },
        MessageKind::MotorPositionSetpoint => Message::MotorPositionSetpoint {
            pos_rad: f.float("pos_rad", None)?,
            vel_rad_s: f.float("vel_rad_s", zero)?,
        },
        MessageKind::JointImpedanceSetpoint => Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: f.float("stiffness_nm_per_rad", None)?,
            damping_nms_per_rad: f.float("damping_nms_per_rad", None)?,
            setpoint_rad: f.float("setpoint_rad", None)?,
            ff_torque_nm: f.float("ff_torque_nm", zero)?,
        },
        MessageKind::SelectController => {
            let c = f.enumerated("controller", EnumType::ForceController)?;
            Message::SelectController {
                controller: ForceController::from_u8(c)
                    .ok_or_else(|| f.bad("controller", "invalid"))?,
            }
        }
        MessageKind::Telemetry => {
            let force_n = f.float("force_n", None)?;
            let joint_pos_rad = f.float("joint_pos_rad", None)?;
            let joint_vel_rad_s = f.float("joint_vel_rad_s", None)?;
            let slot = match f.enumerated("slot", EnumType::TelemetrySlot)? {
                0 => TelemetrySlot::Status(f.status()?),
                1 => TelemetrySlot::Sequence(f.int("sequence")?),
                2 => TelemetrySlot::LoadCellForce {
                    force_n: f.float("load_cell_n", None)?,
                },
                3 => TelemetrySlot::MotorPosition {
                    pos_rad: f.float("motor_pos_rad", None)?,
                },
                4 => TelemetrySlot::MotorVelocity {
                    vel_rad_s: f.float("motor_vel_rad_s", None)?,
                },
                5 => TelemetrySlot::CurrentQ {
                    i_q_a: f.float("i_q_a", None)?,
                },
                6 => TelemetrySlot::BusVoltage {
                    bus_v: f.float("bus_v", None)?,
                },
                7 => TelemetrySlot::WindingTemp {
                    temp_c: f.float("winding_temp_c", None)?,
                },
                8 => TelemetrySlot::HousingTemp {
                    temp_c: f.float("housing_temp_c", None)?,
                },
                9 => TelemetrySlot::TimeToDerate {
                    time_s: f.float("time_to_derate_s", None)?,
                },
                _ => TelemetrySlot::CommandAge {
                    age_s: f.float("command_age_s", None)?,
                },
            };
            Message::Telemetry(Telemetry {
                force_n,
                joint_pos_rad,
                joint_vel_rad_s,
                slot,
            })
        }
        MessageKind::TelemetryFd => Message::TelemetryFd(TelemetrySnapshot {
            force_n: f.float("force_n", None)?,
            load_cell_n: f.float("load_cell_n", None)?,
            motor_pos_rad: f.float("motor_pos_rad", None)?,
            motor_vel_rad_s: f.float("motor_vel_rad_s", None)?,
            joint_pos_rad: f.float("joint_pos_rad", None)?,
            joint_vel_rad_s: f.float("joint_vel_rad_s", None)?,
            i_q_a: f.float("i_q_a", None)?,
            bus_v: f.float("bus_v", None)?,
            winding_temp_c: f.float("winding_temp_c", None)?,
            housing_temp_c: f.float("housing_temp_c", None)?,
            time_to_derate_s: f.float("time_to_derate_s", None)?,
            command_age_s: f.float("command_age_s", None)?,
            sequence: f.int("sequence")?,
            status: f.status()?,
        }),
        MessageKind::ParamRead => Message::ParamRead { id: f.int("id")? },
        MessageKind::ParamWrite => Message::ParamWrite {
            id: f.int("id")?,
            value: f.float("value", None)?,
        },
        MessageKind::ParamSave => Message::ParamSave { key: f.int("key")? },
        MessageKind::ParamAck => {
            let id = f.int("id")?;
            let s = f.enumerated("status", EnumType::ParamStatus)?;
            Message::ParamAck {
                id,
                status: ParamStatus::from_u8(s).ok_or_else(|| f.bad("status", "invalid"))?,
                value: f.float("value", None)?,
            }
        }
        MessageKind::Heartbeat => Message::Heartbeat {
            status: f.status()?,
            uptime_ms: f.int("uptime_ms")?,
            instance: f.int("instance")?,
        },
        MessageKind::VersionReply => Message::VersionReply {
            firmware: FwVersion {
                major: f.int("fw_major")?,
                minor: f.int("fw_minor")?,
                patch: f.int("fw_patch")?,
            },
            protocol_hash: f.int("protocol_hash")?,
        },
    };
    f.finish()?;
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_protocol::schema::{FieldKind, Mux};
    use vlca_protocol::{decode, encode, NodeId};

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
