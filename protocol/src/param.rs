//! Typed parameter ids with stable numbers, their ranges, and the range/enable-state check.
//!
//! Parameter values travel as f32 in SI units (the `ParamWrite`/`ParamAck` messages). The
//! range check lives here so that firmware, simulator and host agree on it; the firmware's
//! `Config` validation adds cross-parameter checks (for example soft limit < hard limit).
//!
//! The ranges are protocol limits (what a node may be asked to accept), not tuned values; the
//! defaults live in the firmware `Config`.

use crate::types::ParamStatus;

/// Whether a parameter may change while the node is enabled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum WhileEnabled {
    /// Only while not enabled (structure, rates, calibration, identity).
    Never = 0,
    /// Any time (gains and rates whose change is bumpless or harmless).
    Any = 1,
    /// While enabled it may only be lowered (limits: lowering tightens them).
    LowerOnly = 2,
}

/// Static description of one parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamInfo {
    /// The parameter.
    pub id: ParamId,
    /// Stable name (CLI, docs).
    pub name: &'static str,
    /// SI unit ("" for dimensionless or the paper's gain units).
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// The value must be a whole number.
    pub integer: bool,
    /// Writes are refused with `ReadOnly`.
    pub read_only: bool,
    /// Enable-state rule.
    pub while_enabled: WhileEnabled,
    /// One-line description.
    pub doc: &'static str,
}

macro_rules! params {
    ($( $(#[$m:meta])* $v:ident = $n:literal, $name:literal, $unit:literal, $min:expr, $max:expr,
        $int:literal, $ro:literal, $we:ident, $doc:literal; )+) => {
        /// A parameter id. The numbers are part of the wire contract: never change or reuse one.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum ParamId { $( $(#[$m])* $v = $n ),+ }

        /// Every parameter, in id order.
        pub static PARAMS: [ParamInfo; 0 $( + { let _ = $n; 1 } )+] = [
            $( ParamInfo {
                id: ParamId::$v,
                name: $name,
                unit: $unit,
                min: $min,
                max: $max,
                integer: $int,
                read_only: $ro,
                while_enabled: WhileEnabled::$we,
                doc: crate::schema::host_only($doc),
            } ),+
        ];

        impl ParamId {
            /// Decodes a wire id; `None` for an unknown id (answer with `UnknownId`).
            pub const fn from_u8(raw: u8) -> Option<Self> {
                match raw { $( $n => Some(ParamId::$v), )+ _ => None }
            }
        }
    };
}

// Sources of the bounds: 155 °C max winding temperature, 31 A peak test, 5900 N expected peak
// force, 1 kHz / 20 kHz default rates (docs/paper.md §1, §2, §4; docs/firmware.md "Loops and rates"
// for the 10-40 kHz current and up-to-4 kHz force-loop ranges). The rest are generous sanity
// bounds.
params! {
    /// Force-loop proportional gain K_p (paper default 4, docs/paper.md §2).
    ForceKp = 1, "force_kp", "", 0.0, 100.0, false, false, Any, "force-loop K_p";
    /// Force-loop motor-velocity damping gain K_d,m (paper default 15).
    ForceKdM = 2, "force_kd_m", "", 0.0, 1000.0, false, false, Any, "force-loop K_d,m";
    /// Force-loop integral gain K_i (paper default 300).
    ForceKi = 3, "force_ki", "", 0.0, 10000.0, false, false, Any, "force-loop K_i (PID_m)";
    /// Force-loop deflection-rate gain K_d,f (PD_f).
    ForceKdF = 4, "force_kd_f", "", 0.0, 10.0, false, false, Any, "force-loop K_d,f (PD_f)";
    /// Disturbance-observer Q-filter cutoff (paper: 60 Hz in the experiment).
    DobQCutoffHz = 5, "dob_q_cutoff_hz", "Hz", 1.0, 1000.0, false, false, Any, "DOB Q-filter cutoff";
    /// Joint-position proportional gain.
    JointKp = 6, "joint_kp", "N.m/rad", 0.0, 10000.0, false, false, Any, "joint-position K_p";
    /// Joint-position damping gain (on motor velocity, as in the paper).
    JointKd = 7, "joint_kd", "N.m.s/rad", 0.0, 1000.0, false, false, Any, "joint-position K_d";
    /// Motor-position proportional gain.
    MotorPosKp = 8, "motor_pos_kp", "A/rad", 0.0, 1000.0, false, false, Any, "motor-position K_p";
    /// Motor-position damping gain.
    MotorPosKd = 9, "motor_pos_kd", "A.s/rad", 0.0, 100.0, false, false, Any, "motor-position K_d";
    /// Current-loop proportional gain.
    CurrentKp = 10, "current_kp", "V/A", 0.0, 100.0, false, false, Never, "d/q current PI K_p";
    /// Current-loop integral gain.
    CurrentKi = 11, "current_ki", "V/(A.s)", 0.0, 1.0e6, false, false, Never, "d/q current PI K_i";
    /// q-axis current limit.
    CurrentLimitA = 12, "current_limit_a", "A", 0.0, 40.0, false, false, LowerOnly, "q-axis current limit";
    /// Elastomer force limit (setpoint saturation).
    ForceLimitN = 13, "force_limit_n", "N", 0.0, 8000.0, false, false, LowerOnly, "force setpoint limit";
    /// Current-loop rate.
    CurrentLoopHz = 14, "current_loop_hz", "Hz", 10000.0, 40000.0, true, false, Never, "current-loop rate";
    /// Force/position-loop rate.
    ForceLoopHz = 15, "force_loop_hz", "Hz", 100.0, 4000.0, true, false, Never, "force-loop rate";
    /// Elastomer stiffness k_r (calibrated against the load cell).
    StiffnessNPerM = 16, "stiffness_n_per_m", "N/m", 1.0e5, 1.0e8, false, false, Never, "elastomer stiffness k_r";
    /// Elastomer deflection offset (calibration).
    DeflectionOffsetM = 17, "deflection_offset_m", "m", -0.002, 0.002, false, false, Never, "deflection zero offset";
    /// This node's id (takes effect after save and reboot).
    NodeId = 18, "node_id", "", 1.0, 15.0, true, false, Never, "node id";
    /// Command watchdog timeout.
    WatchdogTimeoutS = 19, "watchdog_timeout_s", "s", 0.001, 5.0, false, false, LowerOnly, "command watchdog timeout";
    /// Winding temperature where derating starts.
    ThermalSoftLimitC = 20, "thermal_soft_limit_c", "degC", 20.0, 154.0, false, false, LowerOnly, "derating starts";
    /// Winding temperature fault limit (below the 155 °C winding maximum, docs/paper.md §1).
    ThermalHardLimitC = 21, "thermal_hard_limit_c", "degC", 20.0, 154.0, false, false, LowerOnly, "thermal fault";
    /// Stress-relaxation (creep) fraction of the elastomer model (PU 90A: 0.153, docs/paper.md §6).
    CreepFraction = 22, "creep_fraction", "", 0.0, 0.5, false, false, Never, "creep model: relaxed fraction";
    /// Stress-relaxation time constant of the elastomer model.
    CreepTauS = 23, "creep_tau_s", "s", 0.1, 10000.0, false, false, Never, "creep model: time constant";
    /// Moment arm r(q) = c0 + c1 q + c2 q^2: constant term.
    MomentArmC0M = 24, "moment_arm_c0_m", "m", 0.0, 0.5, false, false, Never, "moment arm c0";
    /// Moment arm: linear term.
    MomentArmC1MPerRad = 25, "moment_arm_c1_m_per_rad", "m/rad", -1.0, 1.0, false, false, Never, "moment arm c1";
    /// Moment arm: quadratic term.
    MomentArmC2MPerRad2 = 26, "moment_arm_c2_m_per_rad2", "m/rad^2", -1.0, 1.0, false, false, Never, "moment arm c2";
    /// Group-setpoint group this node listens to.
    GroupId = 27, "group_id", "", 0.0, 15.0, true, false, Never, "group number";
    /// Slot in the group frame (-1 = not in a group).
    GroupSlot = 28, "group_slot", "", -1.0, 3.0, true, false, Never, "group slot";
    /// Telemetry rate (0 = off); at most the force-loop rate.
    TelemetryRateHz = 29, "telemetry_rate_hz", "Hz", 0.0, 4000.0, true, false, Any, "telemetry rate";
    /// Heartbeat rate (0 = off).
    HeartbeatRateHz = 30, "heartbeat_rate_hz", "Hz", 0.0, 100.0, true, false, Any, "heartbeat rate";
    /// Tolerated load-cell vs elastomer force disagreement before a fault.
    LoadCellToleranceN = 31, "load_cell_tolerance_n", "N", 0.0, 8000.0, false, false, LowerOnly, "cross-check tolerance";
    /// Bus over-voltage fault limit.
    BusOverVoltageV = 32, "bus_over_voltage_v", "V", 10.0, 100.0, false, false, LowerOnly, "bus over-voltage limit";
    /// Bus under-voltage fault limit.
    BusUnderVoltageV = 33, "bus_under_voltage_v", "V", 0.0, 100.0, false, false, Never, "bus under-voltage limit";
    /// Phase A current offset measured at enable (read-only).
    CurrentOffsetA = 34, "current_offset_a_a", "A", -100.0, 100.0, false, true, Never, "phase A offset";
    /// Phase B current offset measured at enable (read-only).
    CurrentOffsetB = 35, "current_offset_b_a", "A", -100.0, 100.0, false, true, Never, "phase B offset";
    /// Motor phase-to-phase resistance at 25 °C (EC-max 40: 1.03 Ω, docs/paper.md §1); written by
    /// commissioning.
    MotorResistanceOhm = 36, "motor_resistance_ohm", "Ohm", 0.01, 100.0, false, false, Never, "phase-to-phase resistance at 25 degC";
    /// Motor phase-to-phase inductance (EC-max 40: 0.204 mH, docs/paper.md §1); written by
    /// commissioning.
    MotorInductanceH = 37, "motor_inductance_h", "H", 1.0e-6, 0.1, false, false, Never, "phase-to-phase inductance";
    /// The motor encoder counts down when the field turns forward (1) or up (0).
    EncoderReversed = 38, "encoder_reversed", "", 0.0, 1.0, true, false, Never, "encoder counts against the field";
    /// Electrical angle at zero encoder counts (with an incremental encoder: this power cycle's).
    ElectricalOffsetRad = 39, "electrical_offset_rad", "rad", -7.0, 7.0, false, false, Never, "electrical angle at zero counts";
    /// Commissioning data present (1): set by a successful commissioning run (read-only).
    Commissioned = 40, "commissioned", "", 0.0, 1.0, true, true, Never, "commissioning data present";
    /// The encoder keeps its zero across power cycles (0, absolute) or not (1, incremental).
    EncoderIncremental = 41, "encoder_incremental", "", 0.0, 1.0, true, false, Never, "encoder loses its zero at power-up";
    /// Test current of the commissioning run.
    CommissionCurrentA = 42, "commission_current_a", "A", 0.5, 20.0, false, false, Never, "commissioning test current";
    /// The board reads the motor's Hall sensors (1): commissioning measures their pattern and
    /// an incremental encoder starts from them without an alignment move.
    HallSensors = 43, "hall_sensors", "", 0.0, 1.0, true, false, Never, "Hall sensors read";
    /// Electrical angle where the Hall pattern's first sector starts; written by commissioning.
    HallOffsetRad = 44, "hall_offset_rad", "rad", -7.0, 7.0, false, false, Never, "Hall pattern angle";
    /// The Hall pattern runs against the field (1); written by commissioning.
    HallReversed = 45, "hall_reversed", "", 0.0, 1.0, true, false, Never, "Hall pattern reversed";
    /// Which sensors are wired: 0 all (the actuator), 1 the motor's only (the bench
    /// configuration: no joint encoder, deflection sensors or load cell; their checks and the
    /// modes that need them are off). A leg-joint node refuses 1 with `NotSupported`.
    SensorWiring = 46, "sensor_wiring", "", 0.0, 1.0, true, false, Never, "0 all sensors, 1 motor only (bench)";
}

/// The key `ParamSave` must carry (the bytes "SAVE"); any other key is answered `Locked`.
pub const PARAM_SAVE_KEY: u32 = u32::from_le_bytes(*b"SAVE");

/// The `id` of the `ParamAck` that answers a `ParamSave`.
pub const PARAM_ACK_SAVE_ID: u8 = 0xFF;

impl ParamId {
    /// The stable wire number.
    pub const fn number(self) -> u8 {
        self as u8
    }

    /// The static description.
    pub fn info(self) -> &'static ParamInfo {
        // PARAMS is in id order starting at 1; the fallback search keeps this panic-free.
        match PARAMS.get(usize::from(self.number()).wrapping_sub(1)) {
            Some(i) if i.id == self => i,
            _ => PARAMS.iter().find(|i| i.id == self).unwrap_or(&PARAMS[0]),
        }
    }

    /// Stable name.
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// Looks a parameter up by its stable name (for the CLI).
    pub fn from_name(name: &str) -> Option<Self> {
        PARAMS.iter().find(|i| i.name == name).map(|i| i.id)
    }

    /// Checks a value against the range only (finite, within `[min, max]`, whole if needed).
    pub fn in_range(self, value: f32) -> bool {
        let i = self.info();
        value.is_finite()
            && value >= i.min
            && value <= i.max
            && (!i.integer || value == (value as i32) as f32)
    }

    /// Whether a write of `value` is accepted, given the value now in force and whether the
    /// node is enabled. Order: read-only, range, enable-state rule.
    pub fn check_write(self, value: f32, current: f32, enabled: bool) -> ParamStatus {
        let i = self.info();
        if i.read_only {
            return ParamStatus::ReadOnly;
        }
        if !self.in_range(value) {
            return ParamStatus::OutOfRange;
        }
        if enabled {
            match i.while_enabled {
                WhileEnabled::Never => return ParamStatus::NotWhileEnabled,
                WhileEnabled::LowerOnly if value > current => return ParamStatus::NotWhileEnabled,
                _ => {}
            }
        }
        ParamStatus::Accepted
    }
}

impl core::fmt::Display for ParamId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_dense_stable_and_unique() {
        for (i, p) in PARAMS.iter().enumerate() {
            assert_eq!(p.id.number() as usize, i + 1);
            assert_eq!(ParamId::from_u8(p.id.number()), Some(p.id));
            assert_eq!(p.id.info().name, p.name);
            assert_eq!(ParamId::from_name(p.name), Some(p.id));
            assert!(p.min <= p.max, "{}", p.name);
        }
        assert_eq!(ParamId::from_u8(0), None);
        assert_eq!(ParamId::from_u8(PARAM_ACK_SAVE_ID), None);
        // Pinned numbers.
        assert_eq!(ParamId::ForceKp.number(), 1);
        assert_eq!(ParamId::NodeId.number(), 18);
        assert_eq!(ParamId::WatchdogTimeoutS.number(), 19);
    }

    #[test]
    fn check_write_rules() {
        use ParamStatus::*;
        assert_eq!(ParamId::ForceKp.check_write(4.0, 1.0, true), Accepted);
        assert_eq!(
            ParamId::ForceKp.check_write(f32::NAN, 1.0, false),
            OutOfRange
        );
        assert_eq!(
            ParamId::ForceKp.check_write(f32::INFINITY, 1.0, false),
            OutOfRange
        );
        assert_eq!(ParamId::ForceKp.check_write(-1.0, 1.0, false), OutOfRange);
        assert_eq!(ParamId::NodeId.check_write(2.5, 1.0, false), OutOfRange);
        assert_eq!(ParamId::NodeId.check_write(2.0, 1.0, false), Accepted);
        assert_eq!(ParamId::NodeId.check_write(2.0, 1.0, true), NotWhileEnabled);
        assert_eq!(
            ParamId::CurrentLimitA.check_write(10.0, 20.0, true),
            Accepted
        );
        assert_eq!(
            ParamId::CurrentLimitA.check_write(30.0, 20.0, true),
            NotWhileEnabled
        );
        assert_eq!(
            ParamId::CurrentOffsetA.check_write(0.0, 0.0, false),
            ReadOnly
        );
        assert_eq!(
            ParamId::ThermalHardLimitC.check_write(155.0, 150.0, false),
            OutOfRange
        );
    }
}
