//! The seam between the control core and whatever drives it (a board's interrupts, the QEMU
//! target, or the simulator's scheduler).
//!
//! Measurements and time come in as arguments; actuation goes out as return values. The board
//! converts raw ADC readings to physical units with its own gains; encoder positions stay in
//! counts, as the timers deliver them.

/// Time since boot in microseconds, passed into every step (smoltcp style: never read a clock).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Instant {
    /// Microseconds since boot.
    pub micros: u64,
}

impl Instant {
    /// An instant `micros` microseconds after boot.
    pub const fn from_micros(micros: u64) -> Self {
        Self { micros }
    }
}

/// Sampled at the current-loop interrupt (synchronised with the PWM-centred ADC conversion).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CurrentSample {
    /// Phase A current, A.
    pub i_a_a: f32,
    /// Phase B current, A.
    pub i_b_a: f32,
    /// Phase C current, A.
    pub i_c_a: f32,
    /// DC bus voltage, V.
    pub bus_v: f32,
    /// Motor quadrature encoder, accumulated counts (wraps).
    pub motor_counts: i32,
    /// Motor Hall sensors, one bit each (bit 0 = A, 1 = B, 2 = C); 0 when the board reads none
    /// (`Config::motor.hall_sensors` says whether it does).
    pub hall: u8,
}

/// Three PWM duty cycles in `[0, 1]`, the only output of the current loop.
///
/// Three bridge states: switching (`enabled`, the duties), open (`!enabled`, all six switches
/// off: the body diodes rectify any back-EMF above the bus into it) and the active short
/// ([`PhaseDuties::ACTIVE_SHORT`]: all three low sides on, all high sides off, so the phase
/// voltages are zero and the back-EMF drives current through the winding, not into the bus).
/// The short is `enabled` with zero duties, which is what it is to a consumer that reads only
/// the duties; `active_short` says it explicitly, so that a board maps it to the timer without
/// rounding (every compare at 0) and a plant without a dead-time error.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseDuties {
    /// Phase A duty.
    pub a: f32,
    /// Phase B duty.
    pub b: f32,
    /// Phase C duty.
    pub c: f32,
    /// False when the bridge must be switched off (all switches open).
    pub enabled: bool,
    /// All three low-side switches on, all high sides off (with `enabled` and zero duties).
    pub active_short: bool,
}

impl PhaseDuties {
    /// The active short circuit: every low side on (duty 0 on every phase), no switching.
    pub const ACTIVE_SHORT: PhaseDuties = PhaseDuties {
        a: 0.0,
        b: 0.0,
        c: 0.0,
        enabled: true,
        active_short: true,
    };
}

/// Sampled at the force/position-loop interrupt.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceSample {
    /// Motor quadrature encoder, accumulated counts (wraps).
    pub motor_counts: i32,
    /// The motor encoder's count latched at its index pulse since the last force step, on the
    /// same accumulated scale as `motor_counts` (`None` without an index since then, and on a
    /// board without an index input). Latched on the index's rising edge in either direction;
    /// the core checks it for lost counts (`sensing::checks::IndexCheck`).
    pub motor_index_counts: Option<i32>,
    /// Absolute elastomer deflection sensor, raw counts.
    pub deflection_abs_counts: i32,
    /// Quadrature elastomer deflection sensor, accumulated counts.
    pub deflection_quad_counts: i32,
    /// Absolute joint encoder, raw counts.
    pub joint_abs_counts: i32,
    /// Load cell force, N (0 when the actuator has no load cell).
    pub load_cell_n: f32,
    /// Measured housing (or coolant) temperature, °C.
    pub housing_temp_c: f32,
    /// Motor (stator end-winding) thermistor temperature, °C: read only when
    /// `Config::thermal.motor_ntc_fitted` says the board has one (NaN from a board without;
    /// docs/firmware.md, "Thermal").
    pub motor_ntc_c: f32,
    /// DC bus voltage, V.
    pub bus_v: f32,
}
