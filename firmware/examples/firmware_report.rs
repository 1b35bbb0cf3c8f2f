//! Prints the firmware's defaults, derived gains, fault table and parameter rules: the source
//! of every number in `docs/firmware.md`.
//!
//! `cargo run -p vlca-firmware --example firmware_report`

use vlca_firmware::config::Config;
use vlca_firmware::foc::FocParams;
use vlca_firmware::force::ceiling::ForceCeiling;
use vlca_firmware::force::dob::Dob;
use vlca_firmware::force::ForceParams;
use vlca_firmware::safety::{reaction, FaultReaction};
use vlca_firmware::thermal::ThermalObserver;
use vlca_protocol::{FaultCode, WhileEnabled, PARAMS};

fn detection(c: &Config, code: FaultCode) -> String {
    let fs = c.rates.force_loop_hz as f32;
    let cs = c.rates.current_loop_hz as f32;
    let force_ms = 1000.0 / fs;
    let cur_us = 1.0e6 / cs;
    let th = ThermalObserver::new(c);
    match code {
        FaultCode::None => "-".into(),
        FaultCode::OverCurrent => format!(
            "|i_a|, |i_b| or |i_c| > {} A in one current step ({cur_us:.0} us)",
            c.current.i_trip_a
        ),
        FaultCode::BusOverVoltage => format!(
            "bus > {} V for {} current steps ({:.2} ms)",
            c.safety.bus_over_v,
            c.safety.bus_persist_samples,
            c.safety.bus_persist_samples as f32 * cur_us / 1000.0
        ),
        FaultCode::BusUnderVoltage => format!(
            "bus < {} V for {} current steps ({:.2} ms) with the bridge on",
            c.safety.bus_under_v,
            c.safety.bus_persist_samples,
            c.safety.bus_persist_samples as f32 * cur_us / 1000.0
        ),
        FaultCode::WindingOverTemp => format!(
            "observer winding estimate >= {} degC (checked every {:.0} ms)",
            c.thermal.hard_limit_c,
            th.dt_s() * 1000.0
        ),
        FaultCode::CommandTimeout => format!(
            "no valid setpoint for {} ms while enabled (seen within one force step, {force_ms:.1} ms)",
            c.safety.watchdog_timeout_ms
        ),
        FaultCode::MotorEncoderLost => format!(
            "|w_m| > {} rad/s at once, or |w_m - N_m (r q' + x_r')| > {} rad/s for {} ms",
            c.motor.max_speed_rad_s, c.joint.encoder_consistency_rad_s, c.joint.encoder_consistency_ms
        ),
        FaultCode::DeflectionSensorRange => format!(
            "|absolute deflection| > {} counts in one force step ({force_ms:.1} ms)",
            c.elastomer.abs_range_counts
        ),
        FaultCode::DeflectionSensorDisagree => format!(
            "|x_abs - x_fused| > {:.0} um for {} ms",
            c.elastomer.disagree_m * 1e6,
            c.elastomer.disagree_ms
        ),
        FaultCode::LoadCellDisagree => format!(
            "|F_k - F_lc| > max({} N, {} |F_lc|) for {} ms",
            c.load_cell.tolerance_n, c.load_cell.tolerance_fraction, c.load_cell.persist_ms
        ),
        FaultCode::JointEncoderRange => format!(
            "joint angle outside [{:.4}, {:.4}] rad (range +- {} rad margin) in one force step",
            c.joint.min_rad - c.joint.range_margin_rad,
            c.joint.max_rad + c.joint.range_margin_rad,
            c.joint.range_margin_rad
        ),
        FaultCode::NonFiniteSetpoint => "a setpoint field is NaN or infinite, when it arrives".into(),
        FaultCode::NonFiniteMeasurement => {
            "a current, voltage, load-cell or temperature sample is NaN or infinite, in its step".into()
        }
        FaultCode::CurrentOffsetCalibration => format!(
            "a phase offset > {} A after {} samples ({:.1} ms) at enable",
            c.current.offset_max_a,
            c.current.offset_samples,
            c.current.offset_samples as f32 * cur_us / 1000.0
        ),
        FaultCode::HousingOverTemp => format!(
            "measured housing > {} degC in one force step",
            c.thermal.housing_limit_c
        ),
        FaultCode::EmergencyStop => "EmergencyStop frame, when it arrives".into(),
        FaultCode::DuplicateNodeId => {
            "a heartbeat with this id and another instance nonce, at once; or a heartbeat or telemetry frame with this id that is not one of this node's last 8 frames".into()
        }
        FaultCode::ConfigInvalid => "Config::validate fails at Node::new".into(),
        FaultCode::BusOff | FaultCode::ImageHeaderInvalid => {
            "raised by the board (CAN controller, boot check), not by the core".into()
        }
        FaultCode::NotCommissioned => {
            "an enable while the commissioned flag is clear (no commissioning data)".into()
        }
        FaultCode::RotorAngleUnknown => {
            "an enable with an incremental encoder before this power cycle's commissioning".into()
        }
        FaultCode::CommissionResistance => format!(
            "commissioning: R ph-ph outside [{}, {}] Ohm or the three axes spread > {} of their mean",
            c.commissioning.resistance_range_ohm[0],
            c.commissioning.resistance_range_ohm[1],
            c.commissioning.resistance_spread
        ),
        FaultCode::CommissionInductance => format!(
            "commissioning: L ph-ph outside [{:.3}, {:.3}] mH, or no ripple",
            c.commissioning.inductance_range_h[0] * 1e3,
            c.commissioning.inductance_range_h[1] * 1e3
        ),
        FaultCode::CommissionPhaseOpen => format!(
            "commissioning: an axis does not reach half its test current at <= {} V",
            c.commissioning.max_voltage_v
        ),
        FaultCode::CommissionEncoder => format!(
            "commissioning: counts over one electrical turn off by > {} of cpr/pole pairs",
            c.commissioning.counts_tolerance
        ),
        FaultCode::CommissionMotion => format!(
            "commissioning: |F_k| > {} N, or offset samples with RMS > {} rad",
            c.commissioning.force_limit_n, c.commissioning.offset_rms_max_rad
        ),
        FaultCode::CommissionTimeout => format!(
            "commissioning longer than {} s",
            c.commissioning.timeout_s
        ),
        FaultCode::HallInvalid => format!(
            "Halls in state 0 or 7 for {} current steps, or commissioning sees not the six states of the pattern within {} deg",
            vlca_firmware::commission::hall::HALL_INVALID_PERSIST,
            vlca_firmware::commission::hall::HALL_TOLERANCE_DEG
        ),
        FaultCode::ModeUnavailable => "a force, joint-position or joint-impedance setpoint, or an enable with one, while sensor_wiring is 1 (bench)".into(),
        FaultCode::MotorEncoderCounts => format!(
            "a motor-encoder index more than {} counts from this power cycle's first index's count within the revolution (detail: the slip, counts)",
            vlca_firmware::sensing::checks::INDEX_TOLERANCE_COUNTS
        ),
    }
}

fn commissioning(c: &Config) {
    let run = vlca_firmware::commission::Commissioner::new(c, 25.0);
    let p = c.motor.pole_pairs as f32;
    let kt = 1.5 * p * p * c.motor.flux_linkage_wb();
    let nm = c.drivetrain.reduction_rad_per_m;
    let j = c.drivetrain.reflected_mass_kg / (nm * nm);
    let k = kt * c.commissioning.current_a;
    let wn = (k / j).sqrt();
    // The drivetrain's own damping at the motor, without the elastomer's (a free output moves
    // with the rotor): docs/sim.md "Drivetrain".
    let b = (c.drivetrain.reflected_damping_ns_per_m - 2.0e4) / (nm * nm);
    println!("## Commissioning");
    println!(
        "planned run       {:.2} s (timeout {} s)",
        run.planned_s(),
        c.commissioning.timeout_s
    );
    println!(
        "alignment mode    {:.1} Hz at {} A (J = {:.2e} kg m^2, k = {:.3} N m/rad)",
        wn / std::f32::consts::TAU,
        c.commissioning.current_a,
        j,
        k
    );
    println!(
        "drivetrain zeta   {:.3} (b_m = {:.2e} N m s/rad)",
        b / (2.0 * (k * j).sqrt()),
        b
    );
    println!(
        "damping gain      {:.3} A per electrical rad/s (zeta 1)",
        run.damping_gain()
    );
    println!();
}

fn main() {
    let c = Config::default();
    let n = c.force_per_amp();
    commissioning(&c);
    println!("# vlca-firmware report (Config::default)");
    println!();
    println!("## Rates");
    println!(
        "current loop      {} Hz (10000..=40000)",
        c.rates.current_loop_hz
    );
    println!(
        "force loop        {} Hz (100..=4000)",
        c.rates.force_loop_hz
    );
    println!("telemetry         {} Hz", c.rates.telemetry_hz);
    println!("heartbeat         {} Hz", c.rates.heartbeat_hz);
    let th = ThermalObserver::new(&c);
    println!("thermal observer  {:.0} Hz", 1.0 / th.dt_s());
    println!();
    println!("## Current loop");
    let foc = FocParams::from_config(&c);
    println!(
        "R_ph {:.4} ohm, L_ph {:.4e} H, psi {:.5} V.s/rad",
        c.motor.phase_resistance_ohm(),
        c.motor.phase_inductance_h(),
        c.motor.flux_linkage_wb()
    );
    println!(
        "K_p {:.4} V/A, K_i {:.1} V/(A.s)",
        c.current.kp_v_per_a, c.current.ki_v_per_as
    );
    println!(
        "voltage circle    {:.4} x V_bus ({:.2} V at 48 V)",
        foc.v_max_per_bus,
        foc.v_max_per_bus * 48.0
    );
    println!(
        "current limit     {} A, trip {} A",
        c.current.i_max_a, c.current.i_trip_a
    );
    println!();
    println!("## Force loop");
    let fp = ForceParams::from_config(&c);
    println!("N = eta k_tau N_m = {:.2} N/A", n);
    println!(
        "K_p {}, K_d,m {} N.s/rad, K_i {} 1/s, K_d,f {:.4e} s (K_d,m N_m / k_r = {:.4e})",
        c.force.kp,
        c.force.kd_m,
        c.force.ki,
        fp.kd_f(),
        c.force.kd_m * c.drivetrain.reduction_rad_per_m / c.elastomer.stiffness_n_per_m
    );
    println!(
        "Q cutoff {} Hz, zeta {:.4}",
        c.force.q_cutoff_hz, c.force.q_zeta
    );
    println!("force limit {} N", c.force.force_max_n);
    let m = c.drivetrain.reflected_mass_kg;
    let bprime =
        c.drivetrain.reflected_damping_ns_per_m + c.force.kd_m * c.drivetrain.reduction_rad_per_m;
    let kprime = c.elastomer.stiffness_n_per_m * (c.force.kp + 1.0);
    let wn = (kprime / m).sqrt();
    println!(
        "nominal P_c: M {} kg, B' = B + K_d,m N_m = {:.0} N.s/m, K' = k_r (K_p+1) = {:.4e} N/m -> {:.1} Hz, zeta {:.3}",
        m, bprime, kprime, wn / std::f32::consts::TAU, bprime / (2.0 * (kprime * m).sqrt())
    );
    if let Some(d) = Dob::new(&c) {
        let (q, qp) = d.filters();
        println!("Q (z):        b {:?} a {:?}", q.b, q.a);
        println!("Q P_c^-1 (z): b {:?} a {:?}", qp.b, qp.a);
    }
    let ceiling = ForceCeiling::new(&c);
    let sine_rate = std::f32::consts::TAU * 40.0 * 500.0 / c.elastomer.stiffness_n_per_m;
    let b = ceiling.bounds(0.0, sine_rate);
    println!(
        "force ceiling: omega_n = sqrt(k_r / M) = {:.1} rad/s, horizon {:.2} ms; bounds at F = 0 \
         during a 40 Hz +-500 N sine: {:.0} .. {:.0} N",
        ceiling.omega_n_rad_s(),
        ceiling.horizon_s() * 1e3,
        b.min_n,
        b.max_n
    );
    // The bench configuration reads no elastomer: the ceiling sees F = 0 and no rate.
    let bench = ceiling.bounds(0.0, 0.0);
    println!(
        "force ceiling in the bench configuration (F = 0, no rate): {:.0} .. {:.0} N = {:.1} .. {:.1} A",
        bench.min_n,
        bench.max_n,
        bench.min_n / c.force_per_amp(),
        bench.max_n / c.force_per_amp()
    );
    println!(
        "PD_f derivative low-pass {} Hz, motor-velocity low-pass {} Hz (0 = unfiltered)",
        c.force.pd_f_derivative_cutoff_hz, c.force.motor_velocity_cutoff_hz
    );
    println!();
    println!("## Sensing");
    let e = &c.elastomer;
    println!(
        "k_r {:.3e} N/m, absolute {} um/count (+-{} counts), quadrature {} um/count, fusion {} Hz, offset {} m",
        e.stiffness_n_per_m, e.abs_m_per_count * 1e6, e.abs_range_counts, e.quad_m_per_count * 1e6, e.fusion_cutoff_hz, e.offset_m
    );
    let pu = vlca_firmware::config::Creep::PU90A;
    println!(
        "creep: default g {} (off); PU90A g {} tau {} s -> {:.2} % relaxation after 300 s",
        e.creep.fraction,
        pu.fraction,
        pu.tau_s,
        100.0
            * vlca_firmware::sensing::creep::CreepModel::relaxation_after(
                pu.fraction,
                pu.tau_s,
                300.0
            )
    );
    println!(
        "stiffness calibration: at least {} samples, R^2 >= 0.9",
        vlca_firmware::sensing::calibration::StiffnessCalibration::MIN_SAMPLES
    );
    println!();
    println!("## Modes");
    println!(
        "joint position K_q {} N.m/rad, D_q {} N.m.s/rad; motor position K_p {} A/rad, K_d {} A.s/rad",
        c.joint.position_kp_nm_per_rad, c.joint.position_kd_nms_per_rad, c.motor_position.kp_a_per_rad, c.motor_position.kd_as_per_rad
    );
    println!(
        "moment arm: {} points, default constant {} m; joint velocity low-pass {} Hz",
        vlca_firmware::config::MOMENT_ARM_POINTS,
        c.joint.moment_arm.arm_m[0],
        c.joint.velocity_cutoff_hz
    );
    println!(
        "transmit queue {} frames",
        vlca_firmware::node::tx::TX_CAPACITY
    );
    println!();
    println!("## Thermal");
    let t = &c.thermal;
    println!(
        "C_w {} J/K, R_wh {} K/W (tau_w {:.2} s), C_h {} J/K, R_hb {} K/W",
        t.winding_capacity_j_per_k,
        t.winding_housing_k_per_w,
        t.winding_capacity_j_per_k * t.winding_housing_k_per_w,
        t.housing_capacity_j_per_k,
        t.housing_boundary_k_per_w
    );
    println!(
        "tempco {} 1/K, soft {} degC, hard {} degC, housing limit {} degC",
        t.tempco_per_k, t.soft_limit_c, t.hard_limit_c, t.housing_limit_c
    );
    let mut o = ThermalObserver::new(&c);
    o.step(0.0, 25.0);
    for i in [6.43_f32, 15.0, 31.0] {
        println!(
            "time to derate from 25 degC at {i} A: {:.2} s",
            o.time_to_derate(i * i)
        );
    }
    println!();
    println!("## Safety");
    println!(
        "watchdog {} ms, damped stop {} ms, bus {}..{} V, braking threshold {} V (no regeneration above it)",
        c.safety.watchdog_timeout_ms,
        c.safety.damping_time_ms,
        c.safety.bus_under_v,
        c.safety.bus_over_v,
        c.safety.bus_brake_v
    );
    {
        let s = vlca_firmware::safety::ActiveShort::new(&c);
        let psi = c.motor.flux_linkage_wb() * c.motor.pole_pairs as f32;
        let (r, l) = (c.motor.phase_resistance_ohm(), c.motor.phase_inductance_h());
        // The short-circuit current psi w / |R + j w L| reaches the over-current trip at
        // w = R I / sqrt(psi^2 - (L I)^2).
        let i = c.current.i_trip_a;
        let w_trip = r * i / (psi * psi - l * l * i * i).sqrt();
        println!(
            "rectifier speed V_bus/(sqrt3 psi p): {:.0} rad/s at 48 V, {:.0} rad/s at 27 V; braking ramp {} V; current-loop closed-loop time constant L/K_p {:.3} ms; active-short current reaches the {} A trip at {:.0} rad/s",
            s.rectifier_speed_rad_s(48.0),
            s.rectifier_speed_rad_s(27.0),
            vlca_firmware::safety::BRAKE_RAMP_V,
            l / c.current.kp_v_per_a * 1e3,
            i,
            w_trip
        );
    }
    println!();
    println!("## Faults (code | name | detection | reaction)");
    for &f in FaultCode::ALL.iter().skip(1) {
        let r = match reaction(f) {
            FaultReaction::BridgeOff => "bridge off at once".to_string(),
            FaultReaction::ActiveShortAtSpeed => {
                let s = vlca_firmware::safety::ActiveShort::new(&c);
                let w = s.rectifier_speed_rad_s(c.safety.bus_over_v);
                format!(
                    "active short (all low sides on) if |w_m| >= {:.2} x the rectifier speed ({:.0} rad/s at {} V), held until below {:.2} x; else bridge off at once",
                    vlca_firmware::safety::SHORT_ENTER_FRACTION,
                    w,
                    c.safety.bus_over_v,
                    vlca_firmware::safety::SHORT_RELEASE_FRACTION
                )
            }
            FaultReaction::DampThenOff => format!(
                "motor damping i_q = -K_d,m w_m / N for {} ms (if the bridge was on), then off",
                c.safety.damping_time_ms
            ),
        };
        let r = if f == FaultCode::CommandTimeout {
            format!("state Stopping: PD_m at F_r = 0 (zero force + motor damping) for {} ms, then Disabled", c.safety.damping_time_ms)
        } else {
            r
        };
        println!("{} | {} | {} | {}", f.code(), f.name(), detection(&c, f), r);
    }
    println!();
    println!("## Parameters (id | name | while enabled)");
    for p in PARAMS.iter() {
        let w = match p.while_enabled {
            WhileEnabled::Any => "any time",
            WhileEnabled::LowerOnly => "only lowered",
            WhileEnabled::Never => "not while enabled",
        };
        let w = if p.read_only { "read-only" } else { w };
        println!("{} | {} | {}", p.id.number(), p.name, w);
    }
}
