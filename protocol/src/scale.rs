//! Fixed-point scaling on the wire: SI units per count of every scaled field.
//!
//! A field's value is `raw * scale`. Encoders round to the nearest count and saturate at the
//! field's raw range; they refuse NaN and infinities ([`crate::EncodeError::NonFinite`]), except
//! the two "time" fields whose largest raw value means "infinite" (see [`TIME_TO_DERATE_S`] and
//! [`COMMAND_AGE_S`]). The ranges follow from the widths in [`crate::schema`]; each choice is
//! explained in `docs/protocol.md`.

/// Force (elastomer, load cell, force setpoints), N per count. 16 bits signed: +-8191.75 N,
/// above the 5900 N peak screw force the paper expects (docs/paper.md §4).
pub const FORCE_N: f32 = 0.25;
/// Fast-telemetry elastomer force, N per count (15 bits signed: +-8192 N). 0.5 N is below one
/// count of the quadrature deflection sensor (0.1 um x k_r 5.5e6 N/m = 0.55 N, docs/paper.md §1).
pub const FORCE_FAST_N: f32 = 0.5;
/// q-axis current, A per count. 16 bits signed: +-65.5 A, above the 31 A peak test (docs/paper.md §4).
pub const CURRENT_A: f32 = 0.002;
/// Joint position, rad per count. 16 bits signed: +-3.2767 rad (one full turn); finer than the
/// 14-bit joint encoder's 3.8e-4 rad count.
pub const JOINT_POS_RAD: f32 = 1e-4;
/// Fast-telemetry joint position, rad per count (15 bits signed: +-3.2768 rad).
pub const JOINT_POS_FAST_RAD: f32 = 2e-4;
/// Joint velocity, rad/s per count. 16 bits signed: +-32.767 rad/s, above the 20+ rad/s joint
/// speed of docs/paper.md §7.
pub const JOINT_VEL_RAD_S: f32 = 1e-3;
/// Fast-telemetry joint velocity, rad/s per count (14 bits signed: +-32.768 rad/s).
pub const JOINT_VEL_FAST_RAD_S: f32 = 4e-3;
/// Motor position, rad per count, 32 bits signed (+-214748 rad on the wire). The f32 value
/// keeps one-count resolution while its ulp is below a count, up to 2^23 counts = +-838 rad
/// (+-0.25 m of screw travel at N_m = 3316 rad/m, docs/paper.md §1); beyond that the resolution
/// is the f32 ulp.
pub const MOTOR_POS_RAD: f32 = 1e-4;
/// Coarse motor position (group setpoints, classic telemetry slot), rad per count. 16 bits
/// signed: +-655.34 rad = +-0.198 m of screw travel (N_m = 3316 rad/m, docs/paper.md §1).
pub const MOTOR_POS_COARSE_RAD: f32 = 0.02;
/// Motor velocity, rad/s per count. 16 bits signed: +-1638 rad/s, above the 10 100 rpm
/// (1058 rad/s) no-load speed of the EC-max 40 (docs/paper.md §1).
pub const MOTOR_VEL_RAD_S: f32 = 0.05;
/// Joint torque, N·m per count. 16 bits signed: +-327.67 N·m, above the 270 N·m joint peak
/// (docs/paper.md §7).
pub const TORQUE_NM: f32 = 0.01;
/// Joint stiffness, N·m/rad per count. 16 bits unsigned: 0..6553.5 N·m/rad.
pub const STIFFNESS_NM_PER_RAD: f32 = 0.1;
/// Joint damping, N·m·s/rad per count. 16 bits unsigned: 0..655.35 N·m·s/rad.
pub const DAMPING_NMS_PER_RAD: f32 = 0.01;
/// Bus voltage, V per count. 16 bits unsigned: 0..655.35 V.
pub const BUS_V: f32 = 0.01;
/// Temperature, °C per count. 16 bits signed: +-327.67 °C.
pub const TEMP_C: f32 = 0.01;
/// Time left before thermal derating, s per count. 16 bits unsigned; the largest raw value
/// (65535) means "6553.5 s or more, or never at the present current" and decodes as +infinity.
pub const TIME_TO_DERATE_S: f32 = 0.1;
/// Age of the last accepted command, s per count (0.1 ms). 16 bits unsigned; the largest raw
/// value (65535) means "6.5535 s or more, or no command yet" and decodes as +infinity.
pub const COMMAND_AGE_S: f32 = 1e-4;

/// Value of a group-setpoint slot that carries no setpoint (the node ignores it).
pub const GROUP_SLOT_EMPTY: i16 = i16::MIN;
