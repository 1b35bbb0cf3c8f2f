//! Small validated representation types shared by every message: node ids, node state, control
//! mode, force controller, node-management commands and parameter-acknowledgement statuses.
//!
//! Every enum has stable wire numbers (`as u8`), a `from_u8` decoder that returns `None` for an
//! unknown number, and a stable lower-case `name` used in logs, the CLI and the DBC value tables.

use crate::fault::FaultCode;

/// A node address on the bus: 1..=15 for actuators, 0 for "broadcast / the host".
///
/// It is the low 4 bits of every CAN id (see `docs/protocol.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

impl NodeId {
    /// Broadcast (commands to every node) and the host's own address.
    pub const BROADCAST: NodeId = NodeId(0);
    /// Largest node id (the node field is 4 bits wide).
    pub const MAX: u8 = 15;

    /// Any address, broadcast included: `None` above [`NodeId::MAX`].
    pub const fn new(raw: u8) -> Option<Self> {
        if raw <= Self::MAX {
            Some(Self(raw))
        } else {
            None
        }
    }

    /// An actuator address (1..=15): `None` for 0 or above [`NodeId::MAX`].
    pub const fn actuator(raw: u8) -> Option<Self> {
        if raw >= 1 && raw <= Self::MAX {
            Some(Self(raw))
        } else {
            None
        }
    }

    /// The raw 4-bit value.
    pub const fn raw(self) -> u8 {
        self.0
    }

    /// True for the broadcast / host address 0.
    pub const fn is_broadcast(self) -> bool {
        self.0 == 0
    }
}

impl core::fmt::Display for NodeId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Declares a `#[repr(u8)]` wire enum with `ALL`, `NAMES`, `from_u8`, `name` and `from_name`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident { $( $(#[$vmeta:meta])* $variant:ident = $num:literal => $text:literal ),+ $(,)? }
        names: $len:literal
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $( $(#[$vmeta])* $variant = $num ),+ }

        impl $name {
            /// Every variant, in numeric order.
            pub const ALL: &'static [$name] = &[ $( $name::$variant ),+ ];

            /// Names indexed by wire number; an empty string marks a number that is not valid.
            pub const NAMES: [&'static str; $len] = {
                let mut n = [""; $len];
                $( n[$num] = $text; )+
                n
            };

            /// Decodes a wire number; `None` when it names no variant.
            pub const fn from_u8(raw: u8) -> Option<Self> {
                match raw {
                    $( $num => Some($name::$variant), )+
                    _ => None,
                }
            }

            /// The stable wire number.
            pub const fn number(self) -> u8 {
                self as u8
            }

            /// A short stable lower-case name.
            pub const fn name(self) -> &'static str {
                match self { $( $name::$variant => $text ),+ }
            }

            /// The variant with this [`name`](Self::name) (as the CLI parses it); `None` when
            /// no variant has it.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.name() == name)
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

// The update messages' enumerations (`crate::update`) are declared with the same macro.
pub(crate) use wire_enum;

wire_enum! {
    /// The node state machine, CiA 402 style: disabled -> ready -> enabled -> fault.
    ///
    /// `Stopping` is the watchdog's safe ramp (zero force with motor damping) before `Disabled`.
    pub enum NodeState {
        /// Bridge off; parameters may be written.
        Disabled = 0 => "disabled",
        /// Calibrated and ready to enable.
        Ready = 1 => "ready",
        /// Bridge on, following setpoints.
        Enabled = 2 => "enabled",
        /// Safe ramp after a watchdog expiry or a disable, then `Disabled`.
        Stopping = 3 => "stopping",
        /// Latched fault; leaving it takes `NmtCommand::ClearFaults`.
        Fault = 4 => "fault",
        /// Measuring the motor and its encoder (`NmtCommand::Commission`): the bridge drives
        /// bounded test currents, setpoints are ignored; then `Ready`.
        Commissioning = 5 => "commissioning",
    }
    names: 6
}

wire_enum! {
    /// What the node is controlling, set by the last per-node setpoint message it accepted.
    ///
    /// The meaning of a group-setpoint slot follows this mode (see [`ControlMode::group_scale`]).
    pub enum ControlMode {
        /// No setpoint received yet (zero current).
        Idle = 0 => "idle",
        /// q-axis current.
        Current = 1 => "current",
        /// Elastomer force with the selected [`ForceController`].
        Force = 2 => "force",
        /// Joint position (joint encoder), with motor-velocity damping.
        JointPosition = 3 => "joint_position",
        /// Motor position (motor encoder), for the high-power motions.
        MotorPosition = 4 => "motor_position",
        /// Joint impedance built on the force loop.
        JointImpedance = 5 => "joint_impedance",
    }
    names: 6
}

wire_enum! {
    /// The force-loop controller (docs/paper.md §2, the paper's four controllers).
    pub enum ForceController {
        /// P on force error + D on the differentiated elastomer deflection.
        PdF = 0 => "pd_f",
        /// P on force error + D on motor velocity.
        PdM = 1 => "pd_m",
        /// PD_m plus an integral term.
        PidM = 2 => "pid_m",
        /// PD_m with the disturbance observer (inverse nominal PD_m loop, second-order Q filter).
        PdMDob = 3 => "pd_m_dob",
    }
    names: 4
}

wire_enum! {
    /// The step a commissioning run is in, or how it ended (the `CommissionStatus` message).
    pub enum CommissionStep {
        /// Phase-current offsets, bridge off.
        Offsets = 0 => "offsets",
        /// Phase resistance on three axes, two currents each.
        Resistance = 1 => "resistance",
        /// Inductance from the current ripple of a square-wave voltage.
        Inductance = 2 => "inductance",
        /// Slow open-loop rotation: encoder direction, counts per turn, electrical offset.
        Rotation = 3 => "rotation",
        /// Finished: the results are in the parameter table.
        Done = 4 => "done",
        /// Stopped by a fault (the message's `fault` says which).
        Failed = 5 => "failed",
        /// Stopped by a disable or a lost bus voltage; nothing was changed.
        Aborted = 6 => "aborted",
    }
    names: 7
}

wire_enum! {
    /// Node-management commands (the `Nmt` message). 0 is deliberately invalid so that an
    /// all-zero payload never enables a node.
    pub enum NmtCommand {
        /// Disabled/Ready -> Enabled (runs the current-offset calibration first).
        Enable = 1 => "enable",
        /// Enabled -> Stopping -> Disabled.
        Disable = 2 => "disable",
        /// Fault -> Disabled, if the cause is gone.
        ClearFaults = 3 => "clear_faults",
        /// Ready -> Commissioning: measure R, L, the encoder's direction and counts and the
        /// electrical offset (the motor turns; docs/firmware.md "Commissioning").
        Commission = 4 => "commission",
    }
    names: 5
}

wire_enum! {
    /// The answer to a parameter read, write or save (the `ParamAck` message).
    pub enum ParamStatus {
        /// Read value returned, or write/save accepted.
        Accepted = 0 => "accepted",
        /// Value outside the parameter's range, not finite, or not an integer where one is needed.
        OutOfRange = 1 => "out_of_range",
        /// The parameter cannot be written.
        ReadOnly = 2 => "read_only",
        /// The parameter cannot change (or cannot be raised) while the node is enabled.
        NotWhileEnabled = 3 => "not_while_enabled",
        /// Save refused: wrong unlock key.
        Locked = 4 => "locked",
        /// No parameter with this id.
        UnknownId = 5 => "unknown_id",
        /// Writing to persistent storage failed.
        StorageFailed = 6 => "storage_failed",
        /// The value is in range but this node's role refuses it: the bench configuration
        /// (`ParamId::SensorWiring` = 1) on a node that drives a leg joint.
        NotSupported = 7 => "not_supported",
    }
    names: 8
}

impl ControlMode {
    /// SI units per count of a group-setpoint slot when the receiving node is in this mode, or
    /// `None` in `Idle` (the node ignores group slots until a per-node setpoint sets its mode).
    ///
    /// The slot replaces the primary setpoint of the mode; secondary fields (velocity,
    /// feed-forward, impedance gains) keep the values of the last per-node setpoint.
    pub const fn group_scale(self) -> Option<f32> {
        use crate::scale;
        match self {
            ControlMode::Idle => None,
            ControlMode::Current => Some(scale::CURRENT_A),
            ControlMode::Force => Some(scale::FORCE_N),
            ControlMode::JointPosition => Some(scale::JOINT_POS_RAD),
            ControlMode::MotorPosition => Some(scale::MOTOR_POS_COARSE_RAD),
            ControlMode::JointImpedance => Some(scale::JOINT_POS_RAD),
        }
    }

    /// The unit of a group-setpoint slot in this mode (empty in `Idle`).
    pub const fn group_unit(self) -> &'static str {
        match self {
            ControlMode::Idle => "",
            ControlMode::Current => "A",
            ControlMode::Force => "N",
            ControlMode::JointPosition
            | ControlMode::MotorPosition
            | ControlMode::JointImpedance => "rad",
        }
    }
}

/// The node's state, active mode, force controller and fault, as carried by heartbeats and
/// telemetry (16 bits on the wire: state 3, mode 3, controller 2, fault 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NodeStatus {
    /// State machine state.
    pub state: NodeState,
    /// Active control mode.
    pub mode: ControlMode,
    /// Selected force-loop controller.
    pub controller: ForceController,
    /// Latched fault (`FaultCode::None` when healthy).
    pub fault: FaultCode,
}

impl Default for NodeStatus {
    fn default() -> Self {
        Self {
            state: NodeState::Disabled,
            mode: ControlMode::Idle,
            controller: ForceController::PdM,
            fault: FaultCode::None,
        }
    }
}

/// A firmware version (semantic versioning).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FwVersion {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
    /// Patch version.
    pub patch: u8,
}

impl core::fmt::Display for FwVersion {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_ids_validate() {
        assert_eq!(NodeId::new(16), None);
        assert_eq!(NodeId::actuator(0), None);
        assert_eq!(NodeId::actuator(15).map(NodeId::raw), Some(15));
        assert!(NodeId::new(0).is_some_and(NodeId::is_broadcast));
    }

    #[test]
    fn enums_round_trip_and_names_match() {
        for s in NodeState::ALL {
            assert_eq!(NodeState::from_u8(s.number()), Some(*s));
            assert_eq!(NodeState::NAMES[s.number() as usize], s.name());
        }
        for m in ControlMode::ALL {
            assert_eq!(ControlMode::from_u8(m.number()), Some(*m));
        }
        for c in ForceController::ALL {
            assert_eq!(ForceController::from_name(c.name()), Some(*c));
            assert_eq!(ForceController::from_u8(c.number()), Some(*c));
        }
        assert_eq!(ForceController::from_name("pd-m"), None);
        assert_eq!(NmtCommand::from_u8(0), None);
        assert_eq!(NmtCommand::NAMES[0], "");
        assert_eq!(ParamStatus::from_u8(8), None);
    }
}
