//! Safety: the CiA 402-style state machine ([`state`]), the command watchdog ([`watchdog`]), and
//! the fault reactions and fast electrical checks used by the current loop.

pub mod state;
pub mod watchdog;

use vlca_protocol::FaultCode;

/// What the bridge does after a fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultReaction {
    /// Open all switches at once (the current path itself is suspect).
    BridgeOff,
    /// The over-voltage reaction: an active short circuit (all three low sides on) while the
    /// motor turns fast enough for the open bridge's body diodes to rectify its back-EMF into
    /// the bus, else (and once it has slowed) open, as [`FaultReaction::BridgeOff`]. Opening at
    /// speed would keep pumping a bus that a bench supply cannot sink; the short puts the
    /// back-EMF across the winding, which brakes the rotor in its own resistance. See
    /// [`ActiveShort`].
    ActiveShortAtSpeed,
    /// Motor damping `i_q = −K_d,m ω_m / N` for `damping_time_ms`, then open the bridge. Used
    /// when current control and the motor encoder are still trustworthy, so the load is
    /// lowered slowly instead of dropped.
    DampThenOff,
}

/// The documented reaction to each fault (`docs/firmware.md`).
pub const fn reaction(code: FaultCode) -> FaultReaction {
    match code {
        FaultCode::BusOverVoltage => FaultReaction::ActiveShortAtSpeed,
        FaultCode::OverCurrent
        | FaultCode::BusUnderVoltage
        | FaultCode::MotorEncoderLost
        // Slipped counts move the commutation angle: damping would drive with a wrong one.
        | FaultCode::MotorEncoderCounts
        | FaultCode::NonFiniteMeasurement
        | FaultCode::CurrentOffsetCalibration
        | FaultCode::ConfigInvalid
        | FaultCode::ImageHeaderInvalid
        // Commissioning faults arise with the bridge driving test currents in its own frame,
        // before the encoder's direction and offset are known: damping would need them.
        | FaultCode::NotCommissioned
        | FaultCode::RotorAngleUnknown
        | FaultCode::CommissionResistance
        | FaultCode::CommissionInductance
        | FaultCode::CommissionPhaseOpen
        | FaultCode::CommissionEncoder
        | FaultCode::CommissionMotion
        | FaultCode::CommissionTimeout
        | FaultCode::HallInvalid
        | FaultCode::None => FaultReaction::BridgeOff,
        FaultCode::WindingOverTemp
        | FaultCode::CommandTimeout
        | FaultCode::DeflectionSensorRange
        | FaultCode::DeflectionSensorDisagree
        | FaultCode::LoadCellDisagree
        | FaultCode::JointEncoderRange
        | FaultCode::NonFiniteSetpoint
        | FaultCode::HousingOverTemp
        | FaultCode::EmergencyStop
        | FaultCode::DuplicateNodeId
        | FaultCode::BusOff
        // A refused mode leaves current control and the motor encoder sound.
        | FaultCode::ModeUnavailable => FaultReaction::DampThenOff,
    }
}

/// Width of the ramp below the braking threshold over which a regenerating q reference is
/// scaled from all of it down to zero, V. 1 V: at the ESC1's 26 V threshold the ramp starts
/// at its 25 V rating, and a 1 mF bus rising at a 10 A brake (about 4.5 V/ms) crosses it in
/// about 0.2 ms, slower than the current loop's 0.16 ms time constant.
pub const BRAKE_RAMP_V: f32 = 1.0;

/// √3.
const SQRT_3: f32 = 1.732_050_8;

/// Fraction of the rectifier speed (where the phase back-EMF amplitude reaches `V_bus/√3`, and
/// the open bridge's diodes start to conduct into the bus) above which an over-voltage shorts
/// the motor: 0.8 leaves room for the force loop's velocity, which is up to one force period
/// old, and for the winding's inductive voltage.
pub const SHORT_ENTER_FRACTION: f32 = 0.8;

/// Fraction of the rectifier speed below which the active short ends and the bridge opens
/// (hysteresis against [`SHORT_ENTER_FRACTION`], so that a speed near the threshold does not
/// toggle the bridge every period).
pub const SHORT_RELEASE_FRACTION: f32 = 0.6;

/// Force periods the speed must stay below the release speed before the short ends: a rebuilt
/// measurement chain (a fault clear, a configuration change) reads a zero speed at its first
/// force step, which must not open the bridge on a rotor that still turns.
pub const SHORT_RELEASE_FORCE_PERIODS: u32 = 3;

/// The active-short decision: shorts on an over-voltage at speed, holds until the motor has
/// slowed. It reads only the bus voltage and the motor speed, and holds through any later
/// fault (the short needs no measurement; a speed it cannot read keeps it shorted).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveShort {
    /// `1 / (√3 ψ p)`: the motor speed per bus volt at which the phase back-EMF amplitude
    /// `ψ p ω_m` equals `V_bus / √3`, rad/s per V.
    rectifier_rad_s_per_v: f32,
    /// Current steps the speed must stay below the release speed.
    release_steps: u32,
    /// Current steps it has stayed there.
    slow_steps: u32,
    /// Whether the bridge is shorted now.
    pub on: bool,
}

impl ActiveShort {
    /// From the motor's flux linkage and pole pairs and the loop rates.
    pub fn new(c: &crate::config::Config) -> Self {
        let k = c.motor.flux_linkage_wb() * c.motor.pole_pairs as f32 * SQRT_3;
        let per_force = c.rates.current_loop_hz / c.rates.force_loop_hz.max(1);
        Self {
            rectifier_rad_s_per_v: if k > 0.0 { 1.0 / k } else { 0.0 },
            release_steps: SHORT_RELEASE_FORCE_PERIODS.saturating_mul(per_force.max(1)),
            slow_steps: 0,
            on: false,
        }
    }

    /// Follows a new configuration (flux linkage, rates), keeping whether it is shorted.
    pub fn configure(&mut self, c: &crate::config::Config) {
        let n = Self::new(c);
        self.rectifier_rad_s_per_v = n.rectifier_rad_s_per_v;
        self.release_steps = n.release_steps;
    }

    /// The motor speed above which the open bridge rectifies into a bus at `bus_v`, rad/s.
    pub fn rectifier_speed_rad_s(&self, bus_v: f32) -> f32 {
        bus_v * self.rectifier_rad_s_per_v
    }

    /// One current step: `over_voltage` is this step's `BusOverVoltage`. Returns whether the
    /// bridge is shorted.
    #[inline]
    pub fn update(&mut self, over_voltage: bool, bus_v: f32, motor_rad_s: f32) -> bool {
        let w = motor_rad_s.abs();
        let w_rect = self.rectifier_speed_rad_s(bus_v);
        if self.on {
            // NaN compares false: an unreadable speed or bus keeps the short.
            if w < SHORT_RELEASE_FRACTION * w_rect {
                self.slow_steps = self.slow_steps.saturating_add(1);
                if self.slow_steps >= self.release_steps {
                    self.on = false;
                }
            } else {
                self.slow_steps = 0;
            }
        } else if over_voltage && !(w < SHORT_ENTER_FRACTION * w_rect) {
            self.on = true;
            self.slow_steps = 0;
        }
        self.on
    }
}

/// The current-loop checks: finite samples, phase over-current, bus voltage with persistence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElectricalChecks {
    i_trip: f32,
    under_v: f32,
    over_v: f32,
    /// The braking threshold, V (`Config::safety.bus_brake_v`).
    pub brake_v: f32,
    persist: u32,
    under_count: u32,
    over_count: u32,
}

impl ElectricalChecks {
    /// From the configuration.
    pub fn new(c: &crate::config::Config) -> Self {
        Self {
            i_trip: c.current.i_trip_a,
            under_v: c.safety.bus_under_v,
            over_v: c.safety.bus_over_v,
            brake_v: c.safety.bus_brake_v,
            persist: c.safety.bus_persist_samples,
            under_count: 0,
            over_count: 0,
        }
    }

    /// Checks one current sample. `armed_under` enables the under-voltage trip (only with the
    /// bridge active; a node waiting for its supply simply stays disabled).
    #[inline]
    pub fn check(&mut self, i: [f32; 3], bus_v: f32, armed_under: bool) -> Option<FaultCode> {
        let [a, b, c] = i;
        if !(a.is_finite() && b.is_finite() && c.is_finite() && bus_v.is_finite()) {
            return Some(FaultCode::NonFiniteMeasurement);
        }
        if a.abs() > self.i_trip || b.abs() > self.i_trip || c.abs() > self.i_trip {
            return Some(FaultCode::OverCurrent);
        }
        self.over_count = if bus_v > self.over_v {
            self.over_count + 1
        } else {
            0
        };
        if self.over_count >= self.persist {
            return Some(FaultCode::BusOverVoltage);
        }
        self.under_count = if bus_v < self.under_v {
            self.under_count + 1
        } else {
            0
        };
        if armed_under && self.under_count >= self.persist {
            return Some(FaultCode::BusUnderVoltage);
        }
        None
    }

    /// True when the bus voltage is inside the limits (for the disabled → ready transition).
    pub fn bus_ok(&self, bus_v: f32) -> bool {
        bus_v.is_finite() && bus_v >= self.under_v && bus_v <= self.over_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn every_fault_has_a_reaction_and_electrical_ones_open_the_bridge() {
        for &c in FaultCode::ALL.iter() {
            let r = reaction(c);
            if matches!(c, FaultCode::OverCurrent | FaultCode::BusUnderVoltage) {
                assert_eq!(r, FaultReaction::BridgeOff);
            }
        }
        assert_eq!(
            reaction(FaultCode::BusOverVoltage),
            FaultReaction::ActiveShortAtSpeed
        );
        assert_eq!(
            reaction(FaultCode::CommandTimeout),
            FaultReaction::DampThenOff
        );
    }

    #[test]
    fn the_active_short_starts_only_at_speed_and_holds_until_the_motor_has_slowed() {
        let c = Config::default();
        let mut s = ActiveShort::new(&c);
        // ψ = 0.02987 V·s/rad, one pole pair: at 48 V the diodes conduct above 928 rad/s.
        let w = s.rectifier_speed_rad_s(48.0);
        assert!((w - 927.8).abs() < 1.0, "{w}");
        // No over-voltage: never.
        assert!(!s.update(false, 48.0, 2.0 * w));
        // An over-voltage at standstill (a supply set too high) opens the bridge instead.
        assert!(!s.update(true, 48.0, 0.0));
        assert!(!s.update(true, 48.0, 0.79 * w));
        // At speed: short, held below the entry speed and through the end of the over-voltage.
        assert!(s.update(true, 48.0, 0.81 * w));
        assert!(s.update(false, 48.0, 0.7 * w));
        assert!(s.update(false, f32::NAN, f32::NAN), "unreadable: held");
        assert!(s.update(false, 48.0, -0.61 * w), "either direction");
        // Slowed: released after three force periods (60 current steps) below 0.6 ×.
        for _ in 0..59 {
            assert!(s.update(false, 48.0, 0.59 * w));
        }
        assert!(!s.update(false, 48.0, 0.59 * w), "slowed: released");
    }

    #[test]
    fn electrical_checks() {
        let c = Config::default();
        let mut e = ElectricalChecks::new(&c);
        assert_eq!(e.check([1.0, -0.5, -0.5], 48.0, true), None);
        assert_eq!(
            e.check([41.0, 0.0, 0.0], 48.0, true),
            Some(FaultCode::OverCurrent)
        );
        assert_eq!(
            e.check([0.0, -41.0, 0.0], 48.0, true),
            Some(FaultCode::OverCurrent)
        );
        assert_eq!(
            e.check([f32::NAN, 0.0, 0.0], 48.0, true),
            Some(FaultCode::NonFiniteMeasurement)
        );
        for _ in 0..9 {
            assert_eq!(e.check([0.0; 3], 60.0, true), None);
        }
        assert_eq!(
            e.check([0.0; 3], 60.0, true),
            Some(FaultCode::BusOverVoltage)
        );
        for _ in 0..20 {
            assert_eq!(e.check([0.0; 3], 10.0, false), None);
        }
        assert_eq!(
            e.check([0.0; 3], 10.0, true),
            Some(FaultCode::BusUnderVoltage)
        );
        assert!(e.bus_ok(48.0) && !e.bus_ok(10.0) && !e.bus_ok(f32::NAN));
    }
}
