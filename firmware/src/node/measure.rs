//! Measurement: a force-loop sample to physical quantities (the elastomer force and deflection,
//! the motor and joint angles and velocities, the moment arm, the load cell, temperatures and
//! bus voltage), written into the telemetry snapshot the other jobs read.

use super::Node;
use crate::config::Config;
use crate::fastmath;
use crate::filter::{LowPass, LowPassDerivative};
use crate::io::{ForceSample, Instant};
use crate::sensing::checks::MotorEncoderCheck;
use crate::sensing::ElastomerSensor;

/// The measurement chain: the elastomer sensor, the velocity filters and the motor-encoder
/// check. Its scales, cutoffs and rates cannot change while the bridge is enabled, so it is
/// rebuilt (its filters restart) by a configuration change made with the bridge off, and by a
/// fault clear.
#[derive(Clone, Copy, Debug)]
pub struct Measurement {
    pub(super) sensor: ElastomerSensor,
    pub(super) enc_check: MotorEncoderCheck,
    motor_vel: LowPass,
    joint_vel: LowPassDerivative,
    joint_vel_fused: LowPass,
    last_motor_counts: Option<i32>,
    last_deflection_m: Option<f32>,
}

/// Smallest moment arm the fused joint velocity divides by, m (the leg's tables keep
/// |r| ≥ 5 mm; below 1 mm the division would amplify the motor encoder's noise).
const MIN_FUSION_ARM_M: f32 = 1.0e-3;

impl Measurement {
    /// A chain with no samples yet.
    pub fn new(c: &Config) -> Self {
        let rate = c.rates.force_loop_hz as f32;
        Self {
            sensor: ElastomerSensor::new(c),
            enc_check: MotorEncoderCheck::new(c),
            motor_vel: LowPass::new(c.force.motor_velocity_cutoff_hz, rate),
            joint_vel: LowPassDerivative::new(c.joint.velocity_cutoff_hz, rate),
            joint_vel_fused: LowPass::new(c.joint.velocity_cutoff_hz, rate),
            last_motor_counts: None,
            last_deflection_m: None,
        }
    }
}

impl Node {
    pub(super) fn measure(&mut self, now: Instant, s: &ForceSample) {
        let c = &self.config;
        let rate = c.rates.force_loop_hz as f32;
        let sign = if c.motor.encoder_reversed { -1.0 } else { 1.0 };
        let rad_per_count = sign * fastmath::TAU / c.motor.encoder_counts_per_rev as f32;
        let dc = match self.measure.last_motor_counts {
            Some(last) => s.motor_counts.wrapping_sub(last),
            None => 0,
        };
        self.measure.last_motor_counts = Some(s.motor_counts);
        let w = self
            .measure
            .motor_vel
            .step(dc as f32 * rad_per_count * rate);
        self.t.motor_vel_rad_s = w;
        self.t.motor_pos_rad = s.motor_counts as f32 * rad_per_count;
        let wiring = c.wiring;
        // An unwired joint encoder reads whatever its input floats to: the bench
        // configuration takes the joint at rest at 0 instead.
        let q = if wiring.joint_encoder() {
            s.joint_abs_counts as f32 * (fastmath::TAU / c.joint.encoder_counts_per_rev as f32)
        } else {
            0.0
        };
        self.t.joint_pos_rad = q;
        self.t.joint_vel_rad_s = self.measure.joint_vel.step(q);
        self.t.moment_arm_m = self.derived.control.modes.moment_arm().arm_m(q);
        self.t.load_cell_n = if wiring.load_cell() {
            fastmath::finite_or(s.load_cell_n, 0.0)
        } else {
            0.0
        };
        self.t.housing_temp_c = fastmath::finite_or(s.housing_temp_c, self.t.housing_temp_c);
        self.t.bus_v = fastmath::finite_or(s.bus_v, 0.0);
        self.t.i_q_a = self.last_foc.i_q_a;
        self.t.i_d_a = self.last_foc.i_d_a;
        self.t.duties = self.last_foc.duties;
        self.t.command_age_s = match self.last_command_us {
            Some(t) => now.micros.saturating_sub(t) as f32 * 1.0e-6,
            None => f32::INFINITY,
        };
        // Unwired deflection inputs float: not read at all, so neither their range nor their
        // agreement is checked, and the force and deflection stay 0.
        if wiring.deflection() {
            match self
                .measure
                .sensor
                .step(s.deflection_abs_counts, s.deflection_quad_counts)
            {
                Ok(r) => {
                    self.t.force_n = r.force_n;
                    self.t.deflection_m = r.deflection_m;
                }
                Err(code) => self.raise_fault(now, code, s.deflection_abs_counts as u16),
            }
        }
        // The joint's screw displacement this period, the motor's less the elastomer's
        // compression (the kinematics the encoder check uses: ω_m = N_m (r q̇ + ẋ_r)), over the
        // moment arm. Both increments are raw differences through one low-pass, so the rotor's
        // motion against the output through the elastomer cancels instead of leaking in through
        // two different filters. At a linkage dead point the arm gives no joint velocity: the
        // encoder derivative stands in.
        let dx_r = match self.measure.last_deflection_m {
            Some(last) => self.t.deflection_m - last,
            None => 0.0,
        };
        self.measure.last_deflection_m = Some(self.t.deflection_m);
        let arm = self.t.moment_arm_m;
        // Without a joint encoder there is no joint: the motor's motion is not the joint's.
        let qd = if !wiring.joint_encoder() {
            0.0
        } else if arm.abs() >= MIN_FUSION_ARM_M {
            (dc as f32 * rad_per_count / self.config.drivetrain.reduction_rad_per_m - dx_r) * rate
                / arm
        } else {
            self.t.joint_vel_rad_s
        };
        self.t.joint_vel_fused_rad_s = self.measure.joint_vel_fused.step(qd);
    }
}
