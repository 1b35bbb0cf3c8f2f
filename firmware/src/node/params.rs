//! The protocol's parameters ([`vlca_protocol::ParamId`]) mapped onto the [`Config`].
//!
//! The range and enable-state rules are the protocol's ([`ParamId::check_write`]); the
//! firmware then validates the whole changed configuration ([`Config::validate`]) so
//! cross-parameter rules (soft < hard thermal limit, telemetry rate ≤ force-loop rate, ...)
//! hold too. A refused write leaves the configuration untouched.
//!
//! Applying a configuration rebuilds what derives from it and keeps the state (see
//! [`super`]): no state is copied out and restored.

use super::measure::Measurement;
use super::{Derived, Node};
use crate::config::{Config, ConfigError, SensorWiring};
use crate::fastmath;
use crate::safety::state::State;
use crate::sensing::checks::IndexCheck;
use vlca_protocol::{ParamId, ParamStatus};

/// The value of `id` in `c`. `offsets_a` supplies the measured current offsets (read-only).
pub fn read(c: &Config, id: ParamId, offsets_a: [f32; 3]) -> f32 {
    use ParamId as P;
    let [oa, ob, _] = offsets_a;
    match id {
        P::ForceKp => c.force.kp,
        P::ForceKdM => c.force.kd_m,
        P::ForceKi => c.force.ki,
        P::ForceKdF => c.force.kd_f,
        P::DobQCutoffHz => c.force.q_cutoff_hz,
        P::JointKp => c.joint.position_kp_nm_per_rad,
        P::JointKd => c.joint.position_kd_nms_per_rad,
        P::MotorPosKp => c.motor_position.kp_a_per_rad,
        P::MotorPosKd => c.motor_position.kd_as_per_rad,
        P::CurrentKp => c.current.kp_v_per_a,
        P::CurrentKi => c.current.ki_v_per_as,
        P::CurrentLimitA => c.current.i_max_a,
        P::ForceLimitN => c.force.force_max_n,
        P::CurrentLoopHz => c.rates.current_loop_hz as f32,
        P::ForceLoopHz => c.rates.force_loop_hz as f32,
        P::StiffnessNPerM => c.elastomer.stiffness_n_per_m,
        P::DeflectionOffsetM => c.elastomer.offset_m,
        P::NodeId => c.node_id as f32,
        P::WatchdogTimeoutS => c.safety.watchdog_timeout_ms as f32 * 1.0e-3,
        P::ThermalSoftLimitC => c.thermal.soft_limit_c,
        P::ThermalHardLimitC => c.thermal.hard_limit_c,
        P::CreepFraction => c.elastomer.creep.fraction,
        P::CreepTauS => c.elastomer.creep.tau_s,
        P::MomentArmC0M => c.joint.moment_arm_poly[0],
        P::MomentArmC1MPerRad => c.joint.moment_arm_poly[1],
        P::MomentArmC2MPerRad2 => c.joint.moment_arm_poly[2],
        P::GroupId => c.group_id as f32,
        P::GroupSlot => c.group_slot as f32,
        P::TelemetryRateHz => c.rates.telemetry_hz as f32,
        P::HeartbeatRateHz => c.rates.heartbeat_hz as f32,
        P::LoadCellToleranceN => c.load_cell.tolerance_n,
        P::BusOverVoltageV => c.safety.bus_over_v,
        P::BusUnderVoltageV => c.safety.bus_under_v,
        P::CurrentOffsetA => oa,
        P::CurrentOffsetB => ob,
        P::MotorResistanceOhm => c.motor.resistance_ph_ph_ohm,
        P::MotorInductanceH => c.motor.inductance_ph_ph_h,
        P::EncoderReversed => flag(c.motor.encoder_reversed),
        P::ElectricalOffsetRad => c.motor.electrical_offset_rad,
        P::Commissioned => flag(c.motor.commissioned),
        P::EncoderIncremental => flag(c.motor.encoder_incremental),
        P::CommissionCurrentA => c.commissioning.current_a,
        P::HallSensors => flag(c.motor.hall_sensors),
        P::HallOffsetRad => c.motor.hall_offset_rad,
        P::HallReversed => flag(c.motor.hall_reversed),
        P::SensorWiring => c.wiring.number() as f32,
    }
}

/// Writes `v` (already range-checked by the protocol rule) into `c`. Returns false for a
/// read-only parameter. Integer parameters are rounded.
pub fn write(c: &mut Config, id: ParamId, v: f32) -> bool {
    use ParamId as P;
    let whole = fastmath::floor(v + 0.5);
    let as_u32 = if whole > 0.0 { whole as u32 } else { 0 };
    match id {
        P::ForceKp => c.force.kp = v,
        P::ForceKdM => c.force.kd_m = v,
        P::ForceKi => c.force.ki = v,
        P::ForceKdF => c.force.kd_f = v,
        P::DobQCutoffHz => c.force.q_cutoff_hz = v,
        P::JointKp => c.joint.position_kp_nm_per_rad = v,
        P::JointKd => c.joint.position_kd_nms_per_rad = v,
        P::MotorPosKp => c.motor_position.kp_a_per_rad = v,
        P::MotorPosKd => c.motor_position.kd_as_per_rad = v,
        P::CurrentKp => c.current.kp_v_per_a = v,
        P::CurrentKi => c.current.ki_v_per_as = v,
        P::CurrentLimitA => c.current.i_max_a = v,
        P::ForceLimitN => c.force.force_max_n = v,
        P::CurrentLoopHz => c.rates.current_loop_hz = as_u32,
        P::ForceLoopHz => c.rates.force_loop_hz = as_u32,
        P::StiffnessNPerM => c.elastomer.stiffness_n_per_m = v,
        P::DeflectionOffsetM => c.elastomer.offset_m = v,
        P::NodeId => c.node_id = as_u32.min(255) as u8,
        P::WatchdogTimeoutS => {
            c.safety.watchdog_timeout_ms = (fastmath::floor(v * 1000.0 + 0.5) as u32).max(1)
        }
        P::ThermalSoftLimitC => c.thermal.soft_limit_c = v,
        P::ThermalHardLimitC => c.thermal.hard_limit_c = v,
        P::CreepFraction => c.elastomer.creep.fraction = v,
        P::CreepTauS => c.elastomer.creep.tau_s = v,
        P::MomentArmC0M => {
            let [_, c1, c2] = c.joint.moment_arm_poly;
            c.set_moment_arm_poly([v, c1, c2]);
        }
        P::MomentArmC1MPerRad => {
            let [c0, _, c2] = c.joint.moment_arm_poly;
            c.set_moment_arm_poly([c0, v, c2]);
        }
        P::MomentArmC2MPerRad2 => {
            let [c0, c1, _] = c.joint.moment_arm_poly;
            c.set_moment_arm_poly([c0, c1, v]);
        }
        P::GroupId => c.group_id = as_u32.min(255) as u8,
        P::GroupSlot => c.group_slot = (whole as i32).clamp(-128, 127) as i8,
        P::TelemetryRateHz => c.rates.telemetry_hz = as_u32,
        P::HeartbeatRateHz => c.rates.heartbeat_hz = as_u32,
        P::LoadCellToleranceN => c.load_cell.tolerance_n = v,
        P::BusOverVoltageV => c.safety.bus_over_v = v,
        P::BusUnderVoltageV => c.safety.bus_under_v = v,
        P::MotorResistanceOhm => c.motor.resistance_ph_ph_ohm = v,
        P::MotorInductanceH => c.motor.inductance_ph_ph_h = v,
        P::EncoderReversed => c.motor.encoder_reversed = as_u32 != 0,
        P::ElectricalOffsetRad => c.motor.electrical_offset_rad = v,
        P::EncoderIncremental => c.motor.encoder_incremental = as_u32 != 0,
        P::CommissionCurrentA => c.commissioning.current_a = v,
        P::HallSensors => c.motor.hall_sensors = as_u32 != 0,
        P::HallOffsetRad => c.motor.hall_offset_rad = v,
        P::HallReversed => c.motor.hall_reversed = as_u32 != 0,
        P::SensorWiring => match SensorWiring::from_number(as_u32) {
            Some(w) => c.wiring = w,
            // The protocol's range (0..=1) admits only numbers that name a wiring.
            None => return false,
        },
        P::CurrentOffsetA | P::CurrentOffsetB | P::Commissioned => return false,
    }
    true
}

const fn flag(b: bool) -> f32 {
    if b {
        1.0
    } else {
        0.0
    }
}

impl Node {
    /// True while the bridge may drive the winding (enabled, stopping, calibrating, or a fault
    /// with the damping brake): structural writes and saves wait until it is not.
    pub(crate) fn energized(&self) -> bool {
        self.state.drives_bridge()
            || self.state == State::Calibrating
            || (self.state == State::Fault && self.damping)
    }

    /// The value of a parameter now in force.
    pub fn read_param(&self, id: ParamId) -> f32 {
        read(&self.config, id, self.kept.foc.offsets.offsets)
    }

    /// Writes a parameter under the protocol's range and enable-state rules and the
    /// configuration's cross-checks. Live-changeable parameters are applied bumplessly.
    pub fn write_param(&mut self, id: ParamId, value: f32) -> ParamStatus {
        let enabled = self.energized();
        let status = id.check_write(value, self.read_param(id), enabled);
        if status != ParamStatus::Accepted {
            return status;
        }
        let mut c = self.config;
        if !write(&mut c, id, value) {
            return ParamStatus::ReadOnly;
        }
        match c.validate() {
            Ok(()) => {}
            // The value is in range; the node's role refuses it (docs/firmware.md "Bench
            // configuration").
            Err(ConfigError::BenchOnLeg) => return ParamStatus::NotSupported,
            Err(_) => return ParamStatus::OutOfRange,
        }
        self.apply_config(c, enabled);
        ParamStatus::Accepted
    }

    /// Replaces the whole configuration (the board restoring saved parameters, or the
    /// simulator). Refused while the bridge is enabled; an invalid one is refused with its error.
    pub fn set_config(&mut self, c: Config) -> Result<(), ConfigError> {
        c.validate()?;
        if self.energized() {
            return Err(ConfigError::Safety);
        }
        self.apply_config(c, false);
        Ok(())
    }

    /// Applies a validated configuration. What derives from it is rebuilt; the kept state
    /// follows the new parameters (`live`: the bridge is enabled, so only the protocol's
    /// `Any`/`LowerOnly` parameters can have changed).
    pub(super) fn apply_config(&mut self, c: Config, live: bool) {
        let derived = Derived::new(&c);
        let k = &mut self.kept;
        k.foc.configure(&c);
        k.force.retune(
            &self.derived.control.force,
            &derived.control.force,
            self.t.force_n,
        );
        k.thermal.configure(&c);
        k.short.configure(&c);
        self.derived = derived;
        if live {
            // A lowered current limit applies at once, not at the next thermal update.
            self.current_limit_a = self.current_limit_a.min(c.current.i_max_a);
            self.t.current_limit_a = self.current_limit_a;
        } else {
            // Sensor scales, filter cutoffs and loop rates may have changed.
            self.measure = Measurement::new(&c);
            // The counts per revolution or the commutation offset may have changed.
            self.index = IndexCheck::new(&c);
        }
        self.watchdog.set_timeout_ms(c.safety.watchdog_timeout_ms);
        self.config = c;
        self.update_hall_tracking();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_protocol::PARAMS;

    #[test]
    fn every_writable_parameter_round_trips_through_the_config() {
        for info in PARAMS.iter() {
            let mut c = Config::default();
            let before = read(&c, info.id, [0.0; 3]);
            assert!(before.is_finite(), "{}", info.name);
            if info.read_only {
                assert!(!write(&mut c, info.id, before));
                continue;
            }
            // A value inside the protocol range.
            let v = if info.integer {
                fastmath::floor(0.5 * (info.min + info.max))
            } else {
                info.min + 0.37 * (info.max - info.min)
            };
            assert!(write(&mut c, info.id, v));
            let after = read(&c, info.id, [0.0; 3]);
            let tol = if info.id == ParamId::WatchdogTimeoutS {
                5e-4
            } else {
                1e-6 * v.abs().max(1.0)
            };
            assert!(
                (after - v).abs() <= tol,
                "{}: wrote {v}, read {after}",
                info.name
            );
        }
    }

    #[test]
    fn defaults_are_inside_the_protocol_ranges() {
        let c = Config::default();
        for info in PARAMS.iter() {
            let v = read(&c, info.id, [0.0; 3]);
            assert!(
                info.id.in_range(v),
                "{} = {v} outside [{}, {}]",
                info.name,
                info.min,
                info.max
            );
        }
    }
}
