//! Validated configuration, built once and kept apart from the mutable state (idsp style).
//!
//! [`Config::default`] holds the paper's values (`docs/paper.md` §1 and §2) and the sensor
//! resolutions fixed for the whole project; every default names its source. [`Config::validate`]
//! returns a typed [`ConfigError`] for the first bad value; [`crate::Node::new`] refuses an
//! invalid configuration by entering the fault state with `FaultCode::ConfigInvalid`.
//!
//! Which values may change while the bridge is enabled is decided by
//! [`crate::node::param_live_ok`] (documented in `docs/firmware.md`).

use crate::fastmath;
use crate::thermal::nominal;
use vlca_protocol::ForceController;

/// Number of points in the moment-arm table.
pub const MOMENT_ARM_POINTS: usize = 16;

/// Largest winding temperature the motor tolerates, °C (EC-max 40 data sheet, `docs/paper.md` §1).
pub const WINDING_MAX_C: f32 = 155.0;

/// Temperature coefficient of copper resistance, 1/K (annealed copper at 20 °C, IEC 60028).
pub const COPPER_TEMPCO_PER_K: f32 = 0.0039;

/// Loop rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// Current-loop rate, Hz (10 000..=40 000; default 20 kHz, docs/firmware.md "Loops and rates").
    pub current_loop_hz: u32,
    /// Force/position-loop rate, Hz (100..=4 000; default 1 kHz, the paper's 1 ms update,
    /// `docs/paper.md` §2).
    pub force_loop_hz: u32,
    /// Telemetry frames per second (0 = off, at most the force-loop rate; the node sends one
    /// every `force_loop_hz / telemetry_hz` force steps). Default: every force step.
    pub telemetry_hz: u32,
    /// Send telemetry as one CAN FD frame ([`vlca_protocol::Message::TelemetryFd`]) instead
    /// of the classic multiplexed frame.
    pub telemetry_fd: bool,
    /// Heartbeats per second (0 = off, at most 100). Default 10.
    pub heartbeat_hz: u32,
}

/// Motor electrical and encoder data (Maxon EC-max 40 120 W 48 V, part 283870, `docs/paper.md` §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motor {
    /// Phase-to-phase terminal resistance at `resistance_ref_c`, Ω (1.03, `docs/paper.md` §1).
    pub resistance_ph_ph_ohm: f32,
    /// Temperature at which `resistance_ph_ph_ohm` holds, °C (data sheet values are at 25 °C).
    pub resistance_ref_c: f32,
    /// Phase-to-phase inductance, H (0.204 mH, `docs/paper.md` §1).
    pub inductance_ph_ph_h: f32,
    /// Torque constant, N·m/A (0.0448, `docs/paper.md` §1).
    pub torque_constant_nm_per_a: f32,
    /// Pole pairs (1, `docs/paper.md` §1).
    pub pole_pairs: u32,
    /// Motor quadrature encoder counts per mechanical revolution (2048 = 512 CPT x4, common
    /// conventions).
    pub encoder_counts_per_rev: u32,
    /// Electrical angle at zero encoder counts, rad: measured by commissioning
    /// ([`crate::commission`]); with an incremental encoder it holds for one power cycle only.
    pub electrical_offset_rad: f32,
    /// The encoder counts down when the field turns forward (measured by commissioning). The
    /// core negates the counts at its input, so every angle and velocity follows the field.
    pub encoder_reversed: bool,
    /// The encoder loses its zero at power-up (a quadrature encoder): the offset must be found
    /// again every power cycle before an enable. False for an absolute encoder, and for the
    /// simulator's ideal wiring whose encoder zero is the electrical zero.
    pub encoder_incremental: bool,
    /// Resistance, inductance, direction and current-loop gains were measured (a commissioning
    /// run) or are the data sheet's for an ideal plant. A node refuses to enable without.
    pub commissioned: bool,
    /// The board reads the motor's Hall sensors ([`crate::io::CurrentSample::hall`]).
    pub hall_sensors: bool,
    /// Electrical angle where the Hall pattern's first sector (state A·C) starts, rad
    /// (measured by commissioning; docs/firmware.md "Commissioning").
    pub hall_offset_rad: f32,
    /// The Hall pattern runs against the field (measured by commissioning).
    pub hall_reversed: bool,
    /// Speed above which the encoder is considered implausible, rad/s (1.5 x the no-load speed
    /// 10 100 rpm = 1058 rad/s, `docs/paper.md` §1).
    pub max_speed_rad_s: f32,
}

impl Motor {
    /// Per-phase resistance at the reference temperature (half the phase-to-phase value, star).
    pub fn phase_resistance_ohm(&self) -> f32 {
        0.5 * self.resistance_ph_ph_ohm
    }
    /// Per-phase (= d- and q-axis, surface magnets) inductance.
    pub fn phase_inductance_h(&self) -> f32 {
        0.5 * self.inductance_ph_ph_h
    }
    /// Permanent-magnet flux linkage for the amplitude-invariant Clarke transform,
    /// `ψ = k_τ / (1.5 p)`, V·s/rad.
    pub fn flux_linkage_wb(&self) -> f32 {
        self.torque_constant_nm_per_a / (1.5 * self.pole_pairs as f32)
    }
}

/// Current-loop tuning and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurrentLoop {
    /// d/q PI proportional gain, V/A. Default by pole-zero cancellation for a 1 kHz
    /// closed-loop bandwidth (1/20 of the 20 kHz rate, leaving phase margin for the one-sample
    /// PWM delay): `K_p = L_ph ω_c` = 0.102 mH · 2π·1 kHz = 0.641 V/A.
    pub kp_v_per_a: f32,
    /// d/q PI integral gain, V/(A·s): `K_i = R_ph ω_c` = 0.515 Ω · 2π·1 kHz = 3236 V/(A·s).
    pub ki_v_per_as: f32,
    /// q-axis current limit before thermal derating, A (31 A, the paper's peak test,
    /// `docs/paper.md` §4).
    pub i_max_a: f32,
    /// Phase-current magnitude that trips `OverCurrent` at once, A (40 A: above the 31 A
    /// command plus ripple, below the 46.6 A stall current 48 V / 1.03 Ω).
    pub i_trip_a: f32,
    /// Fraction of the inscribed circle (bus/√3) the voltage vector may use, for dead time
    /// and the current-sampling window (0.95).
    pub modulation_limit: f32,
    /// Largest acceptable phase-current offset at calibration, A (2 A: a healthy shunt amplifier
    /// is well under 0.5 A).
    pub offset_max_a: f32,
    /// Number of current samples averaged for the offset at enable (16..=4096; 64 = 3.2 ms at
    /// 20 kHz).
    pub offset_samples: u32,
    /// Closed-loop bandwidth the gains are designed for, Hz (1 kHz, see `kp_v_per_a`):
    /// commissioning sets `K_p = L ω_c`, `K_i = R ω_c` from the measured R and L.
    pub bandwidth_hz: f32,
}

/// Limits of a commissioning run ([`crate::commission`]; docs/firmware.md "Commissioning").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Commissioning {
    /// Test current, A (6 A: 0.27 N·m of alignment torque, 19 % of the 31 A peak, 28 W of
    /// copper loss in the 0.515 Ω phase, well under the winding's continuous rating).
    pub current_a: f32,
    /// Highest test voltage vector, V (8 V: 6 A through a 1.03 Ω phase, the upper resistance
    /// bound, takes 6.2 V; a current still missing at 8 V means an open phase).
    pub max_voltage_v: f32,
    /// Square-wave amplitude of the inductance step, V (2 V: about 1 A of ripple in 0.102 mH
    /// at 20 kHz).
    pub inductance_voltage_v: f32,
    /// Speed of the open-loop rotation, electrical turns per second (1: one turn forward and
    /// one back take 2 s).
    pub speed_turns_per_s: f32,
    /// Elastomer force that stops the run, N (300: a blocked or loaded output; the rotation
    /// would otherwise load the elastomer).
    pub force_limit_n: f32,
    /// Whole run, s.
    pub timeout_s: f32,
    /// Plausible phase-to-phase resistance, Ω (half and twice the EC-max 40's 1.03 Ω).
    pub resistance_range_ohm: [f32; 2],
    /// Plausible phase-to-phase inductance, H (half and twice the EC-max 40's 0.204 mH).
    pub inductance_range_h: [f32; 2],
    /// Largest spread of the three axes' resistances, as a fraction of their mean (0.15).
    pub resistance_spread: f32,
    /// Largest relative error of the counted counts per electrical turn (0.05).
    pub counts_tolerance: f32,
    /// Largest RMS deviation of the offset samples from their mean, rad (0.2: 11 electrical
    /// degrees; a rotor that does not follow the field spreads over the whole turn).
    pub offset_rms_max_rad: f32,
}

/// Drivetrain and nominal fixed-output plant (`docs/paper.md` §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drivetrain {
    /// Ball-screw efficiency η (0.9).
    pub screw_efficiency: f32,
    /// Motor-to-screw reduction N_m, rad/m (3316 = 2π·2.111/0.004).
    pub reduction_rad_per_m: f32,
    /// Reflected mass M = J_m N_m² + m_r, kg (419.1).
    pub reflected_mass_kg: f32,
    /// Reflected damping B = b_m N_m² + b_r, N·s/m (22 199).
    pub reflected_damping_ns_per_m: f32,
}

/// Force-loop gains (`docs/paper.md` §2) and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceLoop {
    /// Controller selected at boot (the protocol's enum; the paper's four, `docs/paper.md` §2).
    pub controller: ForceController,
    /// K_p (4), dimensionless.
    pub kp: f32,
    /// K_d,m (15), N per rad/s of motor velocity.
    pub kd_m: f32,
    /// K_i (300), 1/s.
    pub ki: f32,
    /// PD_f's derivative gain K_d,f, s: the paper normalises it as K_d,m N_m / k_r
    /// (15 · 3316 / 5.5e6 = 9.04e-3 s).
    pub kd_f: f32,
    /// DOB Q-filter cutoff, Hz (60 in the paper's experiment).
    pub q_cutoff_hz: f32,
    /// Q-filter damping ratio (1/√2, Butterworth; the paper only says "second order").
    pub q_zeta: f32,
    /// Cutoff of PD_f's low-pass differentiator Q_d, Hz (the paper does not state it; 100 Hz).
    pub pd_f_derivative_cutoff_hz: f32,
    /// Cutoff of the motor-velocity low-pass, Hz; 0 (the default) leaves the velocity as the
    /// encoder difference over one force step, as the paper's quadrature-encoder D_m term (any
    /// filter adds phase lag inside the force loop). A cutoff at or above half the force-loop
    /// rate is also a pass-through.
    pub motor_velocity_cutoff_hz: f32,
    /// Motor-force command saturation |u|, N (5900, the expected peak force, `docs/paper.md` §4).
    pub force_max_n: f32,
}

/// Stress-relaxation (creep) model of the elastomer: a one-term Prony series (standard linear
/// solid), `F = k_r (x - g·z)`, `τ ż = x - z`. Under a held deflection the force relaxes by the
/// fraction `g` with time constant `τ`. `g = 0` turns the compensation off (the default: the
/// compensation is optional and must match the fitted elastomer; see [`Creep::PU90A`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Creep {
    /// Relaxed fraction g = k_1/k_0 in `[0, 0.5]` (0 = off).
    pub fraction: f32,
    /// Relaxation time constant τ, s.
    pub tau_s: f32,
}

impl Creep {
    /// Polyurethane 90A: 15.3 % relaxation after 300 s (`docs/paper.md` §6). The paper gives only
    /// the 300 s figure; with τ = 60 s chosen, g = 0.153/(1 - e^-5) = 0.154.
    pub const PU90A: Creep = Creep {
        fraction: 0.154,
        tau_s: 60.0,
    };

    /// True when the compensation is applied.
    pub fn enabled(&self) -> bool {
        self.fraction > 0.0
    }
}

/// Elastomer and deflection sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Elastomer {
    /// Stiffness k_r, N/m (5.5e6, identified, `docs/paper.md` §1).
    pub stiffness_n_per_m: f32,
    /// Absolute sensor resolution, m per count (1 µm, common conventions).
    pub abs_m_per_count: f32,
    /// Absolute sensor valid range, ± counts (2000, common conventions).
    pub abs_range_counts: i32,
    /// Quadrature sensor resolution, m per count (0.1 µm, common conventions).
    pub quad_m_per_count: f32,
    /// Deflection zero offset subtracted from the fused deflection, m (calibration; 0).
    pub offset_m: f32,
    /// Cutoff of the complementary filter that pulls the quadrature offset towards the absolute
    /// reading, Hz (0.5 Hz: below it the absolute sensor wins, above it the quadrature one).
    pub fusion_cutoff_hz: f32,
    /// Disagreement between the absolute reading and the fused deflection that counts as a
    /// fault, m (50 µm = 50 absolute counts).
    pub disagree_m: f32,
    /// How long the disagreement must persist, ms.
    pub disagree_ms: u32,
    /// Creep model.
    pub creep: Creep,
}

/// Load-cell cross-check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadCell {
    /// Run the check (off for actuators without a load cell).
    pub check_enabled: bool,
    /// Absolute tolerance, N.
    pub tolerance_n: f32,
    /// Relative tolerance, fraction of |load cell|.
    pub tolerance_fraction: f32,
    /// Persistence before `LoadCellDisagree`, ms (long enough to ride through impacts).
    pub persist_ms: u32,
}

/// Screw-force to joint-torque moment arm r(q), τ = r(q)·F, as a table over joint angle with
/// linear interpolation (clamped at the ends).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentArm {
    /// Joint angle of the first point, rad.
    pub q_start_rad: f32,
    /// Spacing of the points, rad (> 0).
    pub q_step_rad: f32,
    /// Moment arm at each point, m (one sign, |r| >= 5 mm).
    pub arm_m: [f32; MOMENT_ARM_POINTS],
}

impl MomentArm {
    /// A constant moment arm over the whole circle.
    pub fn constant(arm_m: f32) -> Self {
        Self {
            q_start_rad: -fastmath::PI,
            q_step_rad: fastmath::TAU / (MOMENT_ARM_POINTS as f32 - 1.0),
            arm_m: [arm_m; MOMENT_ARM_POINTS],
        }
    }
}

/// Joint encoder, joint-space modes and the moment arm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joint {
    /// Absolute joint encoder counts per revolution (16384, 14 bit, common conventions).
    pub encoder_counts_per_rev: u32,
    /// Lowest valid joint angle, rad.
    pub min_rad: f32,
    /// Highest valid joint angle, rad.
    pub max_rad: f32,
    /// How far outside `[min_rad, max_rad]` the joint encoder may read before
    /// `JointEncoderRange` (0.2 rad: room for overshoot at the ends of the moment-arm table;
    /// the check is for a broken encoder, not a soft joint limit).
    pub range_margin_rad: f32,
    /// Cutoff of the joint-velocity differentiator, Hz (`docs/paper.md` §7: low-pass
    /// differentiated absolute joint encoder).
    pub velocity_cutoff_hz: f32,
    /// Moment arm map. Default: constant 0.0458 m = 270 N·m peak joint torque (`docs/paper.md` §7)
    /// / 5900 N expected peak force (`docs/paper.md` §4).
    pub moment_arm: MomentArm,
    /// The polynomial `r(q) = c0 + c1 q + c2 q²` the table was last sampled from (the protocol's
    /// moment-arm parameters; writing one re-samples the table over `[min_rad, max_rad]`).
    pub moment_arm_poly: [f32; 3],
    /// Joint-position stiffness K_q, N·m/rad (300: about 3 Hz with the 0.88 kg·m² motor inertia
    /// reflected through N_m and r).
    pub position_kp_nm_per_rad: f32,
    /// Joint-position damping on motor-derived joint velocity, N·m·s/rad (20: ζ ≈ 0.6).
    pub position_kd_nms_per_rad: f32,
    /// Largest disagreement between the motor velocity and the one implied by joint and
    /// deflection rates, rad/s, before `MotorEncoderLost` (0 turns the check off).
    pub encoder_consistency_rad_s: f32,
    /// Persistence of that disagreement, ms.
    pub encoder_consistency_ms: u32,
}

/// Motor-position mode gains, in q current per motor-shaft error (the protocol's units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorPosition {
    /// Stiffness, A/rad (45 A/rad = 2 N·m/rad at k_τ 0.0448 N·m/A: about 18 Hz on the bare
    /// 3.8e-5 kg·m² motor-side inertia, `docs/paper.md` §1).
    pub kp_a_per_rad: f32,
    /// Damping, A·s/rad (0.45 A·s/rad = 0.02 N·m·s/rad: ζ ≈ 0.6 on that inertia).
    pub kd_as_per_rad: f32,
}

/// Two-node thermal observer and limits.
///
/// The defaults are the motor's nominal thermal model, `crate::thermal::nominal` (the one
/// definition the simulator's plant is also built from): R_wh = 0.45 K/W, C_w = 3.96 s / 0.45 K/W
/// = 8.8 J/K, housing C_h = 1240 s / 12 K/W = 103 J/K (data-sheet time constants,
/// `docs/paper.md` §1; the choices and the paper's statements behind them in docs/sim.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thermal {
    /// Winding heat capacity, J/K.
    pub winding_capacity_j_per_k: f32,
    /// Winding-to-housing thermal resistance, K/W.
    pub winding_housing_k_per_w: f32,
    /// Housing heat capacity, J/K.
    pub housing_capacity_j_per_k: f32,
    /// Housing-to-sensor (boundary) thermal resistance, K/W (0.1: the sensor sits on the
    /// housing or in the coolant next to it).
    pub housing_boundary_k_per_w: f32,
    /// Copper temperature coefficient, 1/K.
    pub tempco_per_k: f32,
    /// Derating starts here, °C (140: the paper's 31 A, 0.5 s peak test, `docs/paper.md` §4, must run
    /// without derating from 25 °C; the observer reaches the soft limit after the time printed by
    /// the firmware report).
    pub soft_limit_c: f32,
    /// Current is zero and `WindingOverTemp` trips here, °C (< 155).
    pub hard_limit_c: f32,
    /// Measured housing temperature that trips `HousingOverTemp`, °C.
    pub housing_limit_c: f32,
    /// The motor has a stator thermistor wired to the board (`ForceSample::motor_ntc_c`): the
    /// observer then corrects its winding estimate with it (`crate::thermal`). Set by the board
    /// data (`vlca_board_config`), not a protocol parameter (the table has no free slot for it
    /// without a protocol change); false by default.
    pub motor_ntc_fitted: bool,
}

/// Safety limits and the watchdog.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Safety {
    /// Command watchdog timeout, ms (2..=5000).
    pub watchdog_timeout_ms: u32,
    /// After a damped stop, time before the bridge opens, ms.
    pub damping_time_ms: u32,
    /// Bus under-voltage trip, V (48 V nominal supply, `docs/paper.md` §1).
    pub bus_under_v: f32,
    /// Bus over-voltage trip, V.
    pub bus_over_v: f32,
    /// Braking threshold, V: above it the current loop stops regenerating (a q current that
    /// opposes the motor's rotation, `i_q ω_m < 0`, is replaced by zero, and scaled down over
    /// the 1 V below, `safety::BRAKE_RAMP_V`), because a bench supply cannot sink current and
    /// the regenerated energy only charges the bus capacitance.
    /// Must lie strictly between the two trips. Default 56 V: above the simulated brake
    /// chopper's 52 V (which then acts first) and 2 V below the 58 V trip. Set by the board
    /// (`vlca_board_config::BusSense::brake_v`), not a protocol parameter.
    pub bus_brake_v: f32,
    /// Highest bus voltage the board's sense reads with headroom, V: both bus limits must lie
    /// at or below it, or the trip could never fire (the B-G431B-ESC1's divider reads at most
    /// 34.3 V, so the core's 58 V default is refused there). Set by the board
    /// (`vlca_board_config::BoardConfig::core_config`), not a protocol parameter, so a
    /// parameter write cannot move a limit out of the measurable range. 100 V without a board.
    pub bus_measurable_max_v: f32,
    /// Consecutive current-loop samples beyond a bus limit before it trips.
    pub bus_persist_samples: u32,
}

/// Which of the actuator's sensors are wired (the `sensor_wiring` parameter; docs/firmware.md
/// "Bench configuration"). The motor's own sensors (phase currents, bus voltage, motor
/// encoder, housing temperature, Halls if configured) are always wired.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SensorWiring {
    /// The actuator: joint encoder, both deflection sensors and the load-cell input (whose
    /// check `LoadCell::check_enabled` still decides).
    #[default]
    Full,
    /// The bench configuration, a bare motor: no joint encoder, no elastomer deflection
    /// sensors, no load cell. Their readings are ignored, their checks are off, and the modes
    /// that need them (force with any controller, joint position, joint impedance) are
    /// refused with `FaultCode::ModeUnavailable`.
    MotorOnly,
}

impl SensorWiring {
    /// The `sensor_wiring` parameter's value.
    pub const fn number(self) -> u8 {
        match self {
            SensorWiring::Full => 0,
            SensorWiring::MotorOnly => 1,
        }
    }

    /// From the parameter's value; `None` for a number that names no wiring.
    pub const fn from_number(n: u32) -> Option<Self> {
        match n {
            0 => Some(SensorWiring::Full),
            1 => Some(SensorWiring::MotorOnly),
            _ => None,
        }
    }

    /// The bench configuration: not every sensor is wired (what the heartbeat's flag says).
    pub const fn bench(self) -> bool {
        !matches!(self, SensorWiring::Full)
    }

    /// The joint encoder is wired.
    pub const fn joint_encoder(self) -> bool {
        matches!(self, SensorWiring::Full)
    }

    /// Both elastomer deflection sensors are wired.
    pub const fn deflection(self) -> bool {
        matches!(self, SensorWiring::Full)
    }

    /// The load-cell input is wired.
    pub const fn load_cell(self) -> bool {
        matches!(self, SensorWiring::Full)
    }

    /// Whether a control mode can run with these sensors: the force-based modes need the
    /// deflection sensors, the joint modes the joint encoder (joint impedance both).
    pub const fn supports(self, mode: vlca_protocol::ControlMode) -> bool {
        use vlca_protocol::ControlMode as M;
        match mode {
            M::Idle | M::Current | M::MotorPosition => true,
            M::Force => self.deflection(),
            M::JointPosition => self.joint_encoder(),
            M::JointImpedance => self.joint_encoder() && self.deflection(),
        }
    }
}

/// Node configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// CAN node id (1..=15).
    pub node_id: u8,
    /// Group-setpoint group this node listens to (0..=15).
    pub group_id: u8,
    /// Slot in the group frame (0..=3; -1 = not in a group).
    pub group_slot: i8,
    /// Loop rates.
    pub rates: Rates,
    /// Motor data.
    pub motor: Motor,
    /// Current loop.
    pub current: CurrentLoop,
    /// Commissioning limits.
    pub commissioning: Commissioning,
    /// Drivetrain / nominal plant.
    pub drivetrain: Drivetrain,
    /// Force loop.
    pub force: ForceLoop,
    /// Elastomer sensing.
    pub elastomer: Elastomer,
    /// Load-cell cross-check.
    pub load_cell: LoadCell,
    /// Joint side.
    pub joint: Joint,
    /// Motor-position mode.
    pub motor_position: MotorPosition,
    /// Thermal model.
    pub thermal: Thermal,
    /// Safety limits.
    pub safety: Safety,
    /// Which sensors are wired (the `sensor_wiring` parameter).
    pub wiring: SensorWiring,
    /// This node drives a joint of the leg: its image or board data says so
    /// (`vlca_board_config::BoardConfig::leg_joint`, the simulator's `leg_firmware_config`).
    /// The leg's control needs the joint encoder, the elastomer and the moment arm, so a leg
    /// joint refuses the bench wiring ([`ConfigError::BenchOnLeg`]). Not a protocol parameter,
    /// so no write can clear it.
    pub leg_joint: bool,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            node_id: 1,
            group_id: 0,
            group_slot: -1,
            rates: Rates {
                current_loop_hz: 20_000,
                force_loop_hz: 1_000,
                telemetry_hz: 1_000,
                telemetry_fd: false,
                heartbeat_hz: 10,
            },
            motor: Motor {
                resistance_ph_ph_ohm: 1.03,
                resistance_ref_c: 25.0,
                inductance_ph_ph_h: 0.204e-3,
                torque_constant_nm_per_a: 0.0448,
                pole_pairs: 1,
                encoder_counts_per_rev: 2048,
                electrical_offset_rad: 0.0,
                encoder_reversed: false,
                encoder_incremental: false,
                commissioned: true,
                hall_sensors: false,
                hall_offset_rad: 0.0,
                hall_reversed: false,
                max_speed_rad_s: 1587.0,
            },
            current: CurrentLoop {
                kp_v_per_a: 0.5 * 0.204e-3 * fastmath::TAU * 1_000.0,
                ki_v_per_as: 0.5 * 1.03 * fastmath::TAU * 1_000.0,
                i_max_a: 31.0,
                i_trip_a: 40.0,
                modulation_limit: 0.95,
                offset_max_a: 2.0,
                offset_samples: 64,
                bandwidth_hz: 1_000.0,
            },
            commissioning: Commissioning {
                current_a: 6.0,
                max_voltage_v: 8.0,
                inductance_voltage_v: 2.0,
                speed_turns_per_s: 1.0,
                force_limit_n: 300.0,
                timeout_s: 8.0,
                resistance_range_ohm: [0.515, 2.06],
                inductance_range_h: [0.102e-3, 0.408e-3],
                resistance_spread: 0.15,
                counts_tolerance: 0.05,
                offset_rms_max_rad: 0.2,
            },
            drivetrain: Drivetrain {
                screw_efficiency: 0.9,
                reduction_rad_per_m: 3316.0,
                reflected_mass_kg: 419.1,
                reflected_damping_ns_per_m: 22_199.0,
            },
            force: ForceLoop {
                controller: ForceController::PdMDob,
                kp: 4.0,
                kd_m: 15.0,
                ki: 300.0,
                kd_f: 15.0 * 3316.0 / 5.5e6,
                q_cutoff_hz: 60.0,
                q_zeta: core::f32::consts::FRAC_1_SQRT_2,
                pd_f_derivative_cutoff_hz: 100.0,
                motor_velocity_cutoff_hz: 0.0,
                force_max_n: 5900.0,
            },
            elastomer: Elastomer {
                stiffness_n_per_m: 5.5e6,
                abs_m_per_count: 1.0e-6,
                abs_range_counts: 2000,
                quad_m_per_count: 1.0e-7,
                offset_m: 0.0,
                fusion_cutoff_hz: 0.5,
                disagree_m: 50.0e-6,
                disagree_ms: 10,
                creep: Creep {
                    fraction: 0.0,
                    tau_s: Creep::PU90A.tau_s,
                },
            },
            load_cell: LoadCell {
                check_enabled: true,
                tolerance_n: 300.0,
                tolerance_fraction: 0.2,
                persist_ms: 100,
            },
            joint: Joint {
                encoder_counts_per_rev: 16_384,
                min_rad: -fastmath::PI,
                max_rad: fastmath::PI,
                range_margin_rad: 0.2,
                velocity_cutoff_hz: 50.0,
                moment_arm: MomentArm::constant(0.0458),
                moment_arm_poly: [0.0458, 0.0, 0.0],
                position_kp_nm_per_rad: 300.0,
                position_kd_nms_per_rad: 20.0,
                encoder_consistency_rad_s: 300.0,
                encoder_consistency_ms: 50,
            },
            motor_position: MotorPosition {
                kp_a_per_rad: 45.0,
                kd_as_per_rad: 0.45,
            },
            thermal: Thermal {
                winding_capacity_j_per_k: nominal::C_W_J_PER_K,
                winding_housing_k_per_w: nominal::R_WH_K_PER_W,
                housing_capacity_j_per_k: nominal::C_H_J_PER_K,
                housing_boundary_k_per_w: 0.1,
                tempco_per_k: COPPER_TEMPCO_PER_K,
                soft_limit_c: 140.0,
                hard_limit_c: 150.0,
                housing_limit_c: 100.0,
                motor_ntc_fitted: false,
            },
            safety: Safety {
                watchdog_timeout_ms: 50,
                damping_time_ms: 200,
                bus_under_v: 20.0,
                bus_over_v: 58.0,
                bus_brake_v: 56.0,
                bus_measurable_max_v: 100.0,
                bus_persist_samples: 10,
            },
            wiring: SensorWiring::Full,
            leg_joint: false,
        }
    }
}

/// The first invalid value found by [`Config::validate`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigError {
    /// Node id outside 1..=15, group id above 15 or group slot outside -1..=3.
    NodeId,
    /// Current-loop rate outside 10..=40 kHz.
    CurrentLoopRate,
    /// Force-loop rate outside 100..=4000 Hz or above a fifth of the current-loop rate.
    ForceLoopRate,
    /// Telemetry rate above the force-loop rate or heartbeat rate above 100 Hz.
    TelemetryRate,
    /// A motor parameter is non-positive, non-finite or implausible.
    Motor,
    /// A current-loop gain or limit is bad.
    CurrentLoop,
    /// A commissioning limit is non-positive, non-finite, an empty range, or a test current
    /// above half the current limit.
    Commissioning,
    /// Drivetrain parameter non-positive or non-finite.
    Drivetrain,
    /// A force-loop gain or limit is negative, non-finite or makes a filter degenerate.
    ForceGains,
    /// Elastomer stiffness, sensor scale or fusion parameter bad.
    Elastomer,
    /// Creep model parameter bad.
    Creep,
    /// Load-cell check tolerance bad.
    LoadCell,
    /// Joint range, encoder or gains bad.
    Joint,
    /// Moment-arm table bad (non-finite, mixed sign, |r| < 5 mm or > 0.5 m, step <= 0).
    MomentArm,
    /// Motor-position gains bad.
    MotorPosition,
    /// Thermal parameters bad (limits must satisfy soft < hard < 155 °C).
    Thermal,
    /// Watchdog, damping time or bus limits bad (under-voltage < braking threshold <
    /// over-voltage ≤ measurable).
    Safety,
    /// The bench wiring ([`SensorWiring::MotorOnly`]) on a node that drives a leg joint.
    BenchOnLeg,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = match self {
            ConfigError::NodeId => "node id must be 1..=15, group 0..=15, slot -1..=3",
            ConfigError::CurrentLoopRate => "current-loop rate must be 10..=40 kHz",
            ConfigError::ForceLoopRate => {
                "force-loop rate must be 100..=4000 Hz and at most a fifth of the current-loop rate"
            }
            ConfigError::TelemetryRate => "telemetry or heartbeat rate out of range",
            ConfigError::Motor => "motor parameter out of range",
            ConfigError::CurrentLoop => "current-loop bandwidth or limit out of range",
            ConfigError::Commissioning => "commissioning limit out of range",
            ConfigError::Drivetrain => "drivetrain parameter out of range",
            ConfigError::ForceGains => "force-loop gain or limit out of range",
            ConfigError::Elastomer => "elastomer parameter out of range",
            ConfigError::Creep => "creep model parameter out of range",
            ConfigError::LoadCell => "load-cell check parameter out of range",
            ConfigError::Joint => "joint parameter out of range",
            ConfigError::MomentArm => "moment-arm table invalid",
            ConfigError::MotorPosition => "motor-position gain out of range",
            ConfigError::Thermal => "thermal parameter out of range",
            ConfigError::Safety => "safety limit out of range",
            ConfigError::BenchOnLeg => "a leg joint cannot run the bench configuration",
        };
        f.write_str(s)
    }
}

fn pos(x: f32) -> bool {
    x.is_finite() && x > 0.0
}
fn non_neg(x: f32) -> bool {
    x.is_finite() && x >= 0.0
}
fn check(ok: bool, e: ConfigError) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(e)
    }
}

impl Config {
    /// The paper's configuration with another node id.
    pub fn with_node_id(node_id: u8) -> Result<Self, ConfigError> {
        let c = Self {
            node_id,
            ..Self::default()
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks every value; the error names the first group that is wrong.
    pub fn validate(&self) -> Result<(), ConfigError> {
        use ConfigError as E;
        check(
            (1..=15).contains(&self.node_id)
                && self.group_id <= 15
                && (-1..=3).contains(&self.group_slot),
            E::NodeId,
        )?;
        let r = &self.rates;
        check(
            (10_000..=40_000).contains(&r.current_loop_hz),
            E::CurrentLoopRate,
        )?;
        check(
            (100..=4_000).contains(&r.force_loop_hz) && r.force_loop_hz * 5 <= r.current_loop_hz,
            E::ForceLoopRate,
        )?;
        check(
            r.telemetry_hz <= r.force_loop_hz && r.heartbeat_hz <= 100,
            E::TelemetryRate,
        )?;

        let m = &self.motor;
        check(
            pos(m.resistance_ph_ph_ohm)
                && m.resistance_ph_ph_ohm < 100.0
                && m.resistance_ref_c.is_finite()
                && pos(m.inductance_ph_ph_h)
                && m.inductance_ph_ph_h < 1.0
                && pos(m.torque_constant_nm_per_a)
                && m.torque_constant_nm_per_a < 10.0
                && (1..=50).contains(&m.pole_pairs)
                && (16..=1 << 24).contains(&m.encoder_counts_per_rev)
                && m.electrical_offset_rad.is_finite()
                && m.electrical_offset_rad.abs() <= fastmath::TAU
                && m.hall_offset_rad.is_finite()
                && m.hall_offset_rad.abs() <= fastmath::TAU
                && pos(m.max_speed_rad_s),
            E::Motor,
        )?;

        let c = &self.current;
        check(
            pos(c.kp_v_per_a)
                && c.kp_v_per_a <= 100.0
                && non_neg(c.ki_v_per_as)
                && c.ki_v_per_as <= 1.0e6
                && pos(c.i_max_a)
                && pos(c.i_trip_a)
                && c.i_trip_a > c.i_max_a
                && c.i_trip_a <= 200.0
                && c.modulation_limit > 0.1
                && c.modulation_limit <= 1.0
                && pos(c.offset_max_a)
                && (16..=4096).contains(&c.offset_samples)
                && pos(c.bandwidth_hz)
                && c.bandwidth_hz * 10.0 <= r.current_loop_hz as f32,
            E::CurrentLoop,
        )?;

        let k = &self.commissioning;
        let range = |[lo, hi]: [f32; 2]| pos(lo) && hi.is_finite() && lo < hi;
        check(
            pos(k.current_a)
                && k.current_a <= 0.5 * c.i_max_a
                && pos(k.max_voltage_v)
                && k.max_voltage_v <= 48.0
                && pos(k.inductance_voltage_v)
                && k.inductance_voltage_v < k.max_voltage_v
                && pos(k.speed_turns_per_s)
                && k.speed_turns_per_s <= 10.0
                && pos(k.force_limit_n)
                && pos(k.timeout_s)
                && k.timeout_s <= 60.0
                && range(k.resistance_range_ohm)
                && range(k.inductance_range_h)
                && pos(k.resistance_spread)
                && pos(k.counts_tolerance)
                && k.counts_tolerance < 0.5
                && pos(k.offset_rms_max_rad),
            E::Commissioning,
        )?;

        let d = &self.drivetrain;
        check(
            pos(d.screw_efficiency)
                && d.screw_efficiency <= 1.0
                && pos(d.reduction_rad_per_m)
                && pos(d.reflected_mass_kg)
                && non_neg(d.reflected_damping_ns_per_m),
            E::Drivetrain,
        )?;

        let f = &self.force;
        let ff = r.force_loop_hz as f32;
        check(
            non_neg(f.kp)
                && f.kp <= 100.0
                && non_neg(f.kd_m)
                && f.kd_m <= 1000.0
                && non_neg(f.ki)
                && f.ki <= 100_000.0
                && non_neg(f.kd_f)
                && f.kd_f <= 10.0
                && pos(f.q_cutoff_hz)
                && f.q_cutoff_hz < 0.45 * ff
                && f.q_zeta > 0.1
                && f.q_zeta <= 2.0
                && pos(f.pd_f_derivative_cutoff_hz)
                && non_neg(f.motor_velocity_cutoff_hz)
                && pos(f.force_max_n)
                && f.force_max_n <= 20_000.0,
            E::ForceGains,
        )?;

        let e = &self.elastomer;
        check(
            pos(e.stiffness_n_per_m)
                && e.stiffness_n_per_m >= 1.0e3
                && e.stiffness_n_per_m <= 1.0e9
                && pos(e.abs_m_per_count)
                && e.abs_range_counts > 0
                && pos(e.quad_m_per_count)
                && e.offset_m.is_finite()
                && e.offset_m.abs() <= 0.002
                && pos(e.fusion_cutoff_hz)
                && e.fusion_cutoff_hz < 0.45 * ff
                && pos(e.disagree_m)
                && e.disagree_ms <= 10_000,
            E::Elastomer,
        )?;
        check(
            e.creep.fraction.is_finite()
                && (0.0..=0.5).contains(&e.creep.fraction)
                && pos(e.creep.tau_s)
                && e.creep.tau_s <= 1.0e5,
            E::Creep,
        )?;

        let l = &self.load_cell;
        check(
            pos(l.tolerance_n)
                && non_neg(l.tolerance_fraction)
                && l.tolerance_fraction <= 1.0
                && l.persist_ms <= 60_000,
            E::LoadCell,
        )?;

        let j = &self.joint;
        check(
            (16..=1 << 24).contains(&j.encoder_counts_per_rev)
                && j.min_rad.is_finite()
                && j.max_rad.is_finite()
                && j.min_rad < j.max_rad
                && non_neg(j.range_margin_rad)
                && j.max_rad - j.min_rad <= 4.0 * fastmath::TAU
                && pos(j.velocity_cutoff_hz)
                && non_neg(j.position_kp_nm_per_rad)
                && non_neg(j.position_kd_nms_per_rad)
                && non_neg(j.encoder_consistency_rad_s)
                && j.encoder_consistency_ms <= 10_000,
            E::Joint,
        )?;
        let a = &j.moment_arm;
        let sign = a.arm_m.first().copied().unwrap_or(0.0).signum();
        check(
            pos(a.q_step_rad)
                && a.q_start_rad.is_finite()
                && j.moment_arm_poly.iter().all(|v| v.is_finite())
                && a.arm_m.iter().all(|&r| {
                    r.is_finite() && r.signum() == sign && (0.005..=0.5).contains(&r.abs())
                }),
            E::MomentArm,
        )?;

        let p = &self.motor_position;
        check(
            non_neg(p.kp_a_per_rad)
                && p.kp_a_per_rad <= 1000.0
                && non_neg(p.kd_as_per_rad)
                && p.kd_as_per_rad <= 100.0,
            E::MotorPosition,
        )?;

        let t = &self.thermal;
        check(
            pos(t.winding_capacity_j_per_k)
                && pos(t.winding_housing_k_per_w)
                && pos(t.housing_capacity_j_per_k)
                && pos(t.housing_boundary_k_per_w)
                && non_neg(t.tempco_per_k)
                && t.tempco_per_k < 0.01
                && t.soft_limit_c.is_finite()
                && t.hard_limit_c.is_finite()
                && t.soft_limit_c < t.hard_limit_c
                && t.hard_limit_c < WINDING_MAX_C
                && t.housing_limit_c.is_finite()
                && t.housing_limit_c < WINDING_MAX_C,
            E::Thermal,
        )?;

        let s = &self.safety;
        check(
            (1..=5000).contains(&s.watchdog_timeout_ms)
                && s.damping_time_ms <= 5000
                && pos(s.bus_under_v)
                && pos(s.bus_over_v)
                && s.bus_under_v < s.bus_brake_v
                && s.bus_brake_v < s.bus_over_v
                && s.bus_over_v <= s.bus_measurable_max_v
                && s.bus_measurable_max_v <= 100.0
                && (1..=1000).contains(&s.bus_persist_samples),
            E::Safety,
        )?;
        check(!(self.leg_joint && self.wiring.bench()), E::BenchOnLeg)?;
        Ok(())
    }

    /// Force per ampere N = η·k_τ·N_m, N/A (133.7 with the defaults, `docs/paper.md` §1).
    pub fn force_per_amp(&self) -> f32 {
        self.drivetrain.screw_efficiency
            * self.motor.torque_constant_nm_per_a
            * self.drivetrain.reduction_rad_per_m
    }

    /// Current-loop period, s.
    pub fn current_dt_s(&self) -> f32 {
        1.0 / self.rates.current_loop_hz.max(1) as f32
    }

    /// Samples the moment-arm polynomial `c0 + c1 q + c2 q²` into the table over the joint
    /// range and records the coefficients.
    pub fn set_moment_arm_poly(&mut self, c: [f32; 3]) {
        let j = &mut self.joint;
        let step = (j.max_rad - j.min_rad) / (MOMENT_ARM_POINTS as f32 - 1.0);
        j.moment_arm.q_start_rad = j.min_rad;
        j.moment_arm.q_step_rad = step;
        for (k, r) in j.moment_arm.arm_m.iter_mut().enumerate() {
            let q = j.min_rad + step * k as f32;
            *r = c[0] + q * (c[1] + q * c[2]);
        }
        j.moment_arm_poly = c;
    }

    /// Force-loop period, s.
    pub fn force_dt_s(&self) -> f32 {
        1.0 / self.rates.force_loop_hz.max(1) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_paper() {
        let c = Config::default();
        assert_eq!(c.validate(), Ok(()));
        assert!(
            (c.force_per_amp() - 133.7).abs() < 0.1,
            "{}",
            c.force_per_amp()
        );
        assert_eq!(c.force.kp, 4.0);
        assert_eq!(c.force.kd_m, 15.0);
        assert_eq!(c.force.ki, 300.0);
        assert_eq!(c.force.q_cutoff_hz, 60.0);
    }

    #[test]
    fn each_bad_value_gives_its_error() {
        type Case = (fn(&mut Config), ConfigError);
        let cases: [Case; 20] = [
            (|c| c.node_id = 0, ConfigError::NodeId),
            (
                |c| c.rates.current_loop_hz = 50_000,
                ConfigError::CurrentLoopRate,
            ),
            (
                |c| c.rates.force_loop_hz = 5_000,
                ConfigError::ForceLoopRate,
            ),
            (|c| c.rates.telemetry_hz = 2_000, ConfigError::TelemetryRate),
            (
                |c| c.motor.resistance_ph_ph_ohm = f32::NAN,
                ConfigError::Motor,
            ),
            (|c| c.current.i_trip_a = 10.0, ConfigError::CurrentLoop),
            (
                |c| c.drivetrain.screw_efficiency = 1.5,
                ConfigError::Drivetrain,
            ),
            (|c| c.force.kp = -1.0, ConfigError::ForceGains),
            (
                |c| c.elastomer.stiffness_n_per_m = 0.0,
                ConfigError::Elastomer,
            ),
            (|c| c.elastomer.creep.fraction = 1.0, ConfigError::Creep),
            (
                |c| c.load_cell.tolerance_n = f32::INFINITY,
                ConfigError::LoadCell,
            ),
            (|c| c.joint.min_rad = 5.0, ConfigError::Joint),
            (
                |c| c.joint.moment_arm.arm_m[3] = -0.04,
                ConfigError::MomentArm,
            ),
            (
                |c| c.motor_position.kp_a_per_rad = -2.0,
                ConfigError::MotorPosition,
            ),
            (|c| c.thermal.hard_limit_c = 160.0, ConfigError::Thermal),
            (|c| c.safety.watchdog_timeout_ms = 0, ConfigError::Safety),
            (|c| c.safety.bus_brake_v = 58.0, ConfigError::Safety),
            (|c| c.safety.bus_brake_v = 20.0, ConfigError::Safety),
            (|c| c.safety.bus_brake_v = f32::NAN, ConfigError::Safety),
            (
                |c| {
                    c.leg_joint = true;
                    c.wiring = SensorWiring::MotorOnly;
                },
                ConfigError::BenchOnLeg,
            ),
        ];
        for (mutate, want) in cases {
            let mut c = Config::default();
            mutate(&mut c);
            assert_eq!(c.validate(), Err(want));
        }
    }

    #[test]
    fn q_cutoff_must_stay_below_nyquist() {
        let mut c = Config::default();
        c.force.q_cutoff_hz = 480.0;
        assert_eq!(c.validate(), Err(ConfigError::ForceGains));
    }
}
