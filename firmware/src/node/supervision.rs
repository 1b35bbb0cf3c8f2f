//! Supervision: the state machine ([`crate::safety::state`]), the command watchdog, the fault
//! checks and their reactions, and the thermal observer that sets the current limit.
//!
//! Faults and state changes are announced through [`super::publish`] (a `Fault` frame, a
//! heartbeat): this module decides, publishing encodes.

use super::measure::Measurement;
use super::{mode_of, Node};
use crate::config::Config;
use crate::io::{ForceSample, Instant};
use crate::modes::Setpoint;
use crate::safety::state::{Event, State};
use crate::safety::{reaction, ElectricalChecks, FaultReaction};
use crate::sensing::checks::LoadCellCheck;
use vlca_protocol::{ControlMode, FaultCode, Message, NmtCommand, NodeState};

/// The checks whose limits come from the configuration: the phase currents and bus voltage, and
/// the load cell against the elastomer. Rebuilt with every configuration change and by a fault
/// clear (their persistence counts restart).
#[derive(Clone, Copy, Debug)]
pub struct Checks {
    pub(super) elec: ElectricalChecks,
    pub(super) load: LoadCellCheck,
}

impl Checks {
    /// From the configured limits.
    pub fn new(c: &Config) -> Self {
        Self {
            elec: ElectricalChecks::new(c),
            load: LoadCellCheck::new(c),
        }
    }
}

impl Node {
    /// Applies a setpoint directly (what a setpoint frame does), for the simulator and tests.
    /// A non-finite setpoint raises `NonFiniteSetpoint`.
    pub fn command(&mut self, now: Instant, sp: Setpoint) {
        // An open update session refuses motion (the setpoint is dropped, not followed later).
        if self.refused_by_update(false) {
            return;
        }
        if !sp.is_finite() {
            self.raise_fault(now, FaultCode::NonFiniteSetpoint, 0);
            return;
        }
        let old_mode = mode_of(&self.setpoint);
        let new_mode = mode_of(&sp);
        // A mode whose sensors are not wired (the bench configuration) is refused whatever the
        // state: the fault says why, and a later enable cannot start it.
        if !self.config.wiring.supports(new_mode) {
            self.raise_fault(
                now,
                FaultCode::ModeUnavailable,
                u16::from(new_mode.number()),
            );
            return;
        }
        if old_mode != new_mode {
            // Bumpless entry into a force-based mode.
            self.kept
                .force
                .reset(&self.derived.control.force, self.t.force_n);
        }
        self.setpoint = sp;
        self.t.mode = new_mode;
        self.last_command_us = Some(now.micros);
        self.watchdog.kick(now);
    }

    /// Applies a node-management command directly (what an `Nmt` frame does).
    pub fn nmt(&mut self, now: Instant, cmd: NmtCommand) {
        match cmd {
            NmtCommand::Enable if self.refused_by_update(true) => {}
            NmtCommand::Enable => {
                if self.state == State::Disabled && self.ready_conditions() {
                    self.transition(now, Event::ChecksOk);
                }
                if self.state == State::Ready {
                    if let Some(code) = self.enable_refusal() {
                        self.raise_fault(now, code, 0);
                        return;
                    }
                    self.kept.foc.offsets.start();
                    self.transition(now, Event::Enable);
                }
            }
            NmtCommand::Disable => {
                if self.state == State::Commissioning {
                    self.abort_commissioning(now, Event::Disable);
                    return;
                }
                if self.state == State::Enabled {
                    self.stop_until_us =
                        now.micros + self.config.safety.damping_time_ms as u64 * 1000;
                }
                self.transition(now, Event::Disable);
            }
            NmtCommand::Commission => {
                if self.state == State::Disabled && self.ready_conditions() {
                    self.transition(now, Event::ChecksOk);
                }
                self.start_commissioning(now);
            }
            NmtCommand::ClearFaults => {
                if self.state == State::Fault {
                    self.clear(now);
                } else if self.state == State::Disabled || self.state == State::Ready {
                    // Forget the reason of a past watchdog stop.
                    self.fault = FaultCode::None;
                    self.t.fault = FaultCode::None;
                }
            }
        }
    }

    /// Reports a fault detected outside the core (the board: CAN bus-off, image header).
    pub fn report_fault(&mut self, now: Instant, code: FaultCode) {
        self.raise_fault(now, code, 0);
    }

    pub(super) fn ready_conditions(&self) -> bool {
        self.sensors_seen && self.bus_ok && self.state != State::Fault
    }

    pub(super) fn transition(&mut self, now: Instant, e: Event) {
        let next = self.state.next(e);
        if next != self.state {
            if next == State::Enabled {
                // A new enable forgets the reason of a past watchdog stop and starts the force
                // controller afresh (no stale integrator or disturbance estimate), and the
                // setpoints' sequences start afresh: the first frame of each kind is taken
                // with any counter (docs/protocol.md, "End-to-end protection").
                self.e2e_counters = [None; vlca_protocol::e2e::COUNTER_SLOTS];
                self.fault = FaultCode::None;
                self.t.fault = FaultCode::None;
                self.kept
                    .force
                    .reset(&self.derived.control.force, self.t.force_n);
            }
            self.state = next;
            self.t.state = next;
            // The current step's slow path clears itself once it has nothing to do.
            self.slow_current |= next == State::Commissioning;
            self.send_heartbeat(now);
        }
    }

    pub(super) fn raise_fault(&mut self, now: Instant, code: FaultCode, detail: u16) {
        if code == FaultCode::None {
            return;
        }
        if self.state == State::Fault {
            // Latched: the first fault stays; an electrical fault still opens the bridge (an
            // over-voltage at speed shorts it, in the current step).
            if reaction(code) != FaultReaction::DampThenOff {
                self.damping = false;
            }
            return;
        }
        let was_active = self.state.bridge_active();
        self.state = State::Fault;
        self.t.state = State::Fault;
        self.fault = code;
        self.t.fault = code;
        self.damping = was_active && reaction(code) == FaultReaction::DampThenOff;
        self.stop_until_us = now.micros + self.config.safety.damping_time_ms as u64 * 1000;
        self.watchdog.disarm();
        self.send(
            &Message::Fault {
                code,
                state: NodeState::Fault,
                detail,
                uptime_ms: (now.micros / 1000) as u32,
            },
            false,
        );
        self.send_heartbeat(now);
    }

    pub(super) fn clear(&mut self, now: Instant) {
        self.fault = FaultCode::None;
        self.t.fault = FaultCode::None;
        self.damping = false;
        self.setpoint = Setpoint::Idle;
        self.t.mode = ControlMode::Idle;
        // The checks and the measurement chain start afresh, and so do the integrators; the
        // offsets, the thermal estimate and the selected controller stay.
        self.derived.checks = Checks::new(&self.config);
        self.measure = Measurement::new(&self.config);
        self.kept.foc.reset();
        self.kept.force.reset(&self.derived.control.force, 0.0);
        self.sensors_seen = false;
        self.transition(now, Event::ClearFaults);
    }

    pub(super) fn supervise(&mut self, now: Instant, s: &ForceSample) {
        if !(s.load_cell_n.is_finite() && s.housing_temp_c.is_finite() && s.bus_v.is_finite()) {
            self.raise_fault(now, FaultCode::NonFiniteMeasurement, 0);
        }
        let q = self.t.joint_pos_rad;
        let j = &self.config.joint;
        if self.config.wiring.joint_encoder()
            && (q < j.min_rad - j.range_margin_rad || q > j.max_rad + j.range_margin_rad)
        {
            self.raise_fault(now, FaultCode::JointEncoderRange, s.joint_abs_counts as u16);
        }
        // Motor encoder against the kinematics: ω_m = N_m (r(q) q̇ + ẋ_r).
        let implied = self.config.drivetrain.reduction_rad_per_m
            * (self.t.moment_arm_m * self.t.joint_vel_rad_s
                + self.measure.sensor.last().deflection_rate_m_s);
        // Not while commissioning: the encoder's direction is what it measures.
        if let Some(code) = self
            .measure
            .enc_check
            .update(self.t.motor_vel_rad_s, implied)
            .filter(|_| self.state != State::Commissioning)
        {
            self.raise_fault(now, code, 0);
        }
        // Lost counts, at each index. An incremental encoder's commutation offset is then
        // wrong by the slip: the node forgets the rotor angle, so that the next enable waits
        // for a new one (commissioning or a Hall edge, which re-reference the index).
        if let Some(slip) = self.index.update(s.motor_index_counts) {
            let detail = slip.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16 as u16;
            self.raise_fault(now, FaultCode::MotorEncoderCounts, detail);
            if self.config.motor.encoder_incremental {
                self.angle_known = false;
                self.angle_coarse = false;
                self.update_hall_tracking();
            }
        }
        if let Some(code) = self
            .derived
            .checks
            .load
            .update(self.t.force_n, self.t.load_cell_n)
        {
            self.raise_fault(now, code, 0);
        }
        if self.t.housing_temp_c > self.config.thermal.housing_limit_c {
            self.raise_fault(now, FaultCode::HousingOverTemp, 0);
        }
        // Thermal observer at about 100 Hz on the mean i² of the current steps since.
        self.thermal_tick = self.thermal_tick.saturating_add(1);
        if self.thermal_tick >= self.kept.thermal.divider() {
            self.thermal_tick = 0;
            let i2 = if self.i2_count > 0 {
                self.i2_sum / self.i2_count as f32
            } else {
                0.0
            };
            self.i2_sum = 0.0;
            self.i2_count = 0;
            if self
                .kept
                .thermal
                .step_with_ntc(i2, self.t.housing_temp_c, s.motor_ntc_c)
            {
                self.raise_fault(now, FaultCode::WindingOverTemp, 0);
            }
            let e = *self.kept.thermal.estimate();
            self.t.winding_temp_c = e.winding_c;
            self.t.time_to_derate_s = e.time_to_derate_s;
            self.current_limit_a = e.current_limit_a.min(self.config.current.i_max_a);
            self.t.current_limit_a = self.current_limit_a;
        }
        // Readiness.
        self.sensors_seen = true;
        self.bus_ok = self.derived.checks.elec.bus_ok(s.bus_v);
        match self.state {
            State::Disabled if self.bus_ok => self.transition(now, Event::ChecksOk),
            State::Ready if !self.bus_ok => self.transition(now, Event::ChecksBad),
            State::Calibrating if !self.bus_ok => self.transition(now, Event::ChecksBad),
            State::Commissioning if !self.bus_ok => self.abort_commissioning(now, Event::ChecksBad),
            _ => {}
        }
        self.supervise_commissioning(now);
        // Watchdog and the ends of damped stops.
        if self.state == State::Enabled && self.watchdog.expired(now) {
            self.watchdog.disarm();
            self.fault = FaultCode::CommandTimeout;
            self.t.fault = FaultCode::CommandTimeout;
            self.stop_until_us = now.micros + self.config.safety.damping_time_ms as u64 * 1000;
            self.transition(now, Event::WatchdogExpired);
            self.send(
                &Message::Fault {
                    code: FaultCode::CommandTimeout,
                    state: NodeState::Stopping,
                    detail: 0,
                    uptime_ms: (now.micros / 1000) as u32,
                },
                false,
            );
        }
        if self.state == State::Stopping && now.micros >= self.stop_until_us {
            self.transition(now, Event::StopDone);
        }
        if self.state == State::Fault && self.damping && now.micros >= self.stop_until_us {
            self.damping = false;
        }
        if let Some(cal) = self.calibration.as_mut() {
            cal.add(self.t.deflection_m, self.t.load_cell_n);
        }
    }
}
