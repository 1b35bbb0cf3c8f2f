//! The one fault enumeration shared by firmware, simulator and host.
//!
//! The numbers are part of the wire contract: they never change and are never reused. Add new
//! codes at the end.

/// A fault code, as carried in fault frames, heartbeats and parameter acknowledgements.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FaultCode {
    /// No fault.
    None = 0,
    /// Phase current above the hard limit (also a phase short).
    OverCurrent = 1,
    /// Bus voltage above the limit (regeneration).
    BusOverVoltage = 2,
    /// Bus voltage below the limit (sag or supply loss).
    BusUnderVoltage = 3,
    /// Estimated winding temperature reached the hard limit.
    WindingOverTemp = 4,
    /// No valid command within the watchdog timeout.
    CommandTimeout = 5,
    /// Motor quadrature encoder lost or implausible.
    MotorEncoderLost = 6,
    /// An elastomer deflection sensor is out of its range.
    DeflectionSensorRange = 7,
    /// The absolute and quadrature deflection sensors disagree.
    DeflectionSensorDisagree = 8,
    /// The load cell persistently disagrees with the elastomer force.
    LoadCellDisagree = 9,
    /// The joint encoder is out of its range.
    JointEncoderRange = 10,
    /// A setpoint was NaN or infinite.
    NonFiniteSetpoint = 11,
    /// A measurement was NaN or infinite.
    NonFiniteMeasurement = 12,
    /// Phase-current offset calibration failed at enable.
    CurrentOffsetCalibration = 13,
    /// Measured housing temperature above its limit.
    HousingOverTemp = 14,
    /// Emergency stop received.
    EmergencyStop = 15,
    /// Another node answers with this node's id.
    DuplicateNodeId = 16,
    /// The configuration failed validation.
    ConfigInvalid = 17,
    /// The CAN controller went bus-off.
    BusOff = 18,
    /// The firmware image header failed its check at boot.
    ImageHeaderInvalid = 19,
    /// Enable refused: the motor's resistance, inductance and encoder direction were never
    /// measured (no commissioning data).
    NotCommissioned = 20,
    /// Enable refused: the encoder is incremental and this power cycle has not found the
    /// rotor's electrical angle yet (commission, or wait for the Hall or index reference).
    RotorAngleUnknown = 21,
    /// Commissioning: the resistance is out of its plausible range or differs between axes.
    CommissionResistance = 22,
    /// Commissioning: the inductance is out of its plausible range.
    CommissionInductance = 23,
    /// Commissioning: the test current could not be established on one axis at the voltage
    /// limit (a phase left unconnected).
    CommissionPhaseOpen = 24,
    /// Commissioning: the encoder counted too few or a wrong number of counts per electrical
    /// turn (a wrong counts-per-revolution setting, a dead encoder).
    CommissionEncoder = 25,
    /// Commissioning: the rotor did not follow the field (blocked output, force over the
    /// commissioning limit, offsets that disagree).
    CommissionMotion = 26,
    /// Commissioning took longer than its timeout.
    CommissionTimeout = 27,
    /// The Hall sensors read an impossible state (all high or all low), or do not show the
    /// six states of the 120° pattern over a turn (a stuck or miswired sensor).
    HallInvalid = 28,
    /// The setpoint's mode needs a sensor that the node's configuration declares unwired (a
    /// force, joint-position or joint-impedance setpoint in the bench configuration): the
    /// setpoint, or the enable with it, is refused (docs/firmware.md "Bench configuration").
    ModeUnavailable = 29,
    /// The motor encoder's index came at a different count within the revolution than the
    /// first index after power-up: counts were lost or gained (noise, a missed edge), so the
    /// commutation angle is no longer trustworthy. The `Fault` frame's detail is the slip in
    /// counts (signed, as an `i16`).
    MotorEncoderCounts = 30,
}

impl FaultCode {
    /// Every code, in numeric order.
    pub const ALL: [FaultCode; 31] = [
        FaultCode::None,
        FaultCode::OverCurrent,
        FaultCode::BusOverVoltage,
        FaultCode::BusUnderVoltage,
        FaultCode::WindingOverTemp,
        FaultCode::CommandTimeout,
        FaultCode::MotorEncoderLost,
        FaultCode::DeflectionSensorRange,
        FaultCode::DeflectionSensorDisagree,
        FaultCode::LoadCellDisagree,
        FaultCode::JointEncoderRange,
        FaultCode::NonFiniteSetpoint,
        FaultCode::NonFiniteMeasurement,
        FaultCode::CurrentOffsetCalibration,
        FaultCode::HousingOverTemp,
        FaultCode::EmergencyStop,
        FaultCode::DuplicateNodeId,
        FaultCode::ConfigInvalid,
        FaultCode::BusOff,
        FaultCode::ImageHeaderInvalid,
        FaultCode::NotCommissioned,
        FaultCode::RotorAngleUnknown,
        FaultCode::CommissionResistance,
        FaultCode::CommissionInductance,
        FaultCode::CommissionPhaseOpen,
        FaultCode::CommissionEncoder,
        FaultCode::CommissionMotion,
        FaultCode::CommissionTimeout,
        FaultCode::HallInvalid,
        FaultCode::ModeUnavailable,
        FaultCode::MotorEncoderCounts,
    ];

    /// Largest code the heartbeat's 7-bit fault field carries: its eighth bit is the bench
    /// flag, so codes must stay at or below this (checked at compile time below).
    pub const HEARTBEAT_MAX: u8 = 127;

    /// The stable wire number.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Decodes a wire number; `None` for an unknown code.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }

    /// A short stable name, for logs, the DBC value table and the CLI.
    pub const fn name(self) -> &'static str {
        match self {
            FaultCode::None => "none",
            FaultCode::OverCurrent => "over_current",
            FaultCode::BusOverVoltage => "bus_over_voltage",
            FaultCode::BusUnderVoltage => "bus_under_voltage",
            FaultCode::WindingOverTemp => "winding_over_temp",
            FaultCode::CommandTimeout => "command_timeout",
            FaultCode::MotorEncoderLost => "motor_encoder_lost",
            FaultCode::DeflectionSensorRange => "deflection_sensor_range",
            FaultCode::DeflectionSensorDisagree => "deflection_sensor_disagree",
            FaultCode::LoadCellDisagree => "load_cell_disagree",
            FaultCode::JointEncoderRange => "joint_encoder_range",
            FaultCode::NonFiniteSetpoint => "non_finite_setpoint",
            FaultCode::NonFiniteMeasurement => "non_finite_measurement",
            FaultCode::CurrentOffsetCalibration => "current_offset_calibration",
            FaultCode::HousingOverTemp => "housing_over_temp",
            FaultCode::EmergencyStop => "emergency_stop",
            FaultCode::DuplicateNodeId => "duplicate_node_id",
            FaultCode::ConfigInvalid => "config_invalid",
            FaultCode::BusOff => "bus_off",
            FaultCode::ImageHeaderInvalid => "image_header_invalid",
            FaultCode::NotCommissioned => "not_commissioned",
            FaultCode::RotorAngleUnknown => "rotor_angle_unknown",
            FaultCode::CommissionResistance => "commission_resistance",
            FaultCode::CommissionInductance => "commission_inductance",
            FaultCode::CommissionPhaseOpen => "commission_phase_open",
            FaultCode::CommissionEncoder => "commission_encoder",
            FaultCode::CommissionMotion => "commission_motion",
            FaultCode::CommissionTimeout => "commission_timeout",
            FaultCode::HallInvalid => "hall_invalid",
            FaultCode::ModeUnavailable => "mode_unavailable",
            FaultCode::MotorEncoderCounts => "motor_encoder_counts",
        }
    }
}

// The heartbeat's fault field is 7 bits wide (its top bit is the bench flag).
const _: () = assert!(FaultCode::ALL.len() <= FaultCode::HEARTBEAT_MAX as usize + 1);

impl core::fmt::Display for FaultCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_stable_and_dense() {
        for (i, c) in FaultCode::ALL.iter().enumerate() {
            assert_eq!(c.code() as usize, i);
            assert_eq!(FaultCode::from_code(i as u8), Some(*c));
        }
        assert_eq!(FaultCode::from_code(FaultCode::ALL.len() as u8), None);
        // Pinned: changing these breaks deployed hosts.
        assert_eq!(FaultCode::OverCurrent.code(), 1);
        assert_eq!(FaultCode::CommandTimeout.code(), 5);
        assert_eq!(FaultCode::ImageHeaderInvalid.code(), 19);
    }
}
