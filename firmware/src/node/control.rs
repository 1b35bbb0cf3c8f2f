//! Control: the current step, and the protocol-free force-period controller.
//!
//! [`ControlConfig::force_step`] steps on measured quantities ([`Measured`]) and a [`Drive`]
//! chosen by supervision; it knows no frames, no messages and no state machine. Its
//! configuration ([`ControlConfig`]) is rebuilt from the [`Config`] on every change; its state
//! (the current controller's integrators and offsets, the force controllers' selection and
//! state) is the node's kept state, never rebuilt.

use super::Node;
use crate::config::Config;
use crate::fastmath;
use crate::foc::offset::OffsetStatus;
use crate::foc::FocOutput;
use crate::force::ceiling::ForceCeiling;
use crate::force::{ForceInput, ForceParams, ForceState};
use crate::io::{CurrentSample, Instant, PhaseDuties};
use crate::modes::{Demand, JointState, Modes, Setpoint};
use crate::safety::state::{Event, State};
use vlca_protocol::FaultCode;

/// What the motor should do this force period, as supervision decides it.
#[derive(Clone, Copy, Debug)]
pub enum Drive<'a> {
    /// Follow the setpoint (enabled).
    Track(&'a Setpoint),
    /// Zero force with motor damping: PD_m at F_r = 0 (a watchdog or disable stop).
    Stop,
    /// Pure motor damping (a fault's damped stop: the force measurement may be the fault).
    Damp,
    /// No current.
    Off,
}

/// The measured quantities the controller steps on.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measured {
    /// Elastomer force F_k, N.
    pub force_n: f32,
    /// Elastomer deflection rate, m/s.
    pub deflection_rate_m_s: f32,
    /// Joint state (angles, velocities, moment arm).
    pub joint: JointState,
}

/// What one controller step produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// q current reference within the current limit, A.
    pub i_q_ref_a: f32,
    /// Force reference handed to the force loop, N (0 outside force-based modes).
    pub force_ref_n: f32,
    /// The observer's disturbance estimate, N.
    pub disturbance_n: f32,
}

/// The controller's configuration: rebuilt whole from the [`Config`] on every change.
#[derive(Clone, Copy, Debug)]
pub struct ControlConfig {
    /// The four force controllers.
    pub force: ForceParams,
    /// The position and impedance modes and the moment-arm map.
    pub modes: Modes,
    /// The force ceiling.
    pub ceiling: ForceCeiling,
    n_per_a: f32,
    kp: f32,
    kd_m: f32,
}

impl ControlConfig {
    /// From the configuration.
    pub fn new(c: &Config) -> Self {
        Self {
            force: ForceParams::from_config(c),
            modes: Modes::new(c),
            ceiling: ForceCeiling::new(c),
            n_per_a: c.force_per_amp(),
            kp: c.force.kp,
            kd_m: c.force.kd_m,
        }
    }

    /// One force-loop step: the q current reference for `drive`, within `current_limit_a`.
    #[inline]
    pub fn force_step(
        &self,
        force: &mut ForceState,
        drive: Drive<'_>,
        m: &Measured,
        current_limit_a: f32,
    ) -> ControlOutput {
        let n = self.n_per_a;
        let w = m.joint.motor_rad_s;
        let f_k = m.force_n;
        let lim = current_limit_a;
        // The force ceiling bounds what the motor adds in every state that trusts the force
        // measurement (not in a fault's pure damping: the measurement may be the fault).
        let bounds = self.ceiling.bounds(f_k, m.deflection_rate_m_s);
        let mut force_ref_n = 0.0;
        let mut disturbance_n = 0.0;
        let i = match drive {
            Drive::Track(sp) => match self.modes.demand(sp, &m.joint) {
                Demand::Current(i) => bounds.clamp(i * n) / n,
                Demand::Force {
                    reference_n,
                    feed_forward_n,
                } => {
                    force_ref_n = reference_n;
                    let o = self.force.step(
                        force,
                        &ForceInput {
                            reference_n,
                            feed_forward_n,
                            measured_n: f_k,
                            motor_velocity_rad_s: w,
                            current_limit_a: lim,
                            bounds,
                        },
                    );
                    disturbance_n = o.disturbance_n;
                    o.i_q_ref_a
                }
            },
            Drive::Stop => bounds.clamp(-self.kp * f_k - self.kd_m * w) / n,
            Drive::Damp => -self.kd_m * w / n,
            Drive::Off => 0.0,
        };
        ControlOutput {
            i_q_ref_a: fastmath::clamp_sym(i, lim),
            force_ref_n,
            disturbance_n,
        }
    }
}

impl Node {
    /// Current-loop step: phase currents and rotor position in, three duties out.
    ///
    /// Two reactions to a rising bus act here, every period: above the braking threshold a q
    /// reference that would regenerate (`i_q ω_m < 0`) is replaced by zero, and an over-voltage
    /// at speed shorts the motor ([`crate::safety::ActiveShort`]) instead of opening the bridge.
    pub fn current_step(&mut self, now: Instant, sample: &CurrentSample) -> PhaseDuties {
        let i = [sample.i_a_a, sample.i_b_a, sample.i_c_a];
        let fault = self
            .derived
            .checks
            .elec
            .check(i, sample.bus_v, self.state.drives_bridge());
        if let Some(code) = fault {
            self.raise_fault(now, code, 0);
        }
        let over_voltage = fault == Some(FaultCode::BusOverVoltage);
        if (over_voltage || self.kept.short.on)
            && self
                .kept
                .short
                .update(over_voltage, sample.bus_v, self.t.motor_vel_rad_s)
        {
            self.kept.foc.reset();
            self.last_foc = FocOutput::default();
            self.t.bridge_enabled = false;
            self.t.active_short = true;
            return PhaseDuties::ACTIVE_SHORT;
        }
        self.t.active_short = false;
        let active = self.state.bridge_active() || (self.state == State::Fault && self.damping);
        if self.state == State::Calibrating {
            match self.kept.foc.offsets.add(i) {
                OffsetStatus::Running => {}
                OffsetStatus::Done => {
                    self.kept.foc.reset();
                    self.watchdog.arm(now);
                    self.transition(now, Event::CalibrationDone);
                }
                OffsetStatus::Failed => {
                    self.raise_fault(now, FaultCode::CurrentOffsetCalibration, 0);
                }
            }
        }
        if !active || !(sample.bus_v > 1.0) {
            // Commissioning, and the Hall start of a node that is not switching: in the
            // branch the normal step takes with the bridge off, so that it costs the
            // switching step nothing.
            if self.slow_current {
                return self.current_step_slow(now, sample, i);
            }
            self.kept.foc.reset();
            self.last_foc = FocOutput::default();
            self.t.bridge_enabled = false;
            self.t.regen_limited = false;
            return PhaseDuties::default();
        }
        // A bench supply cannot sink current: a reference that opposes the rotation (it
        // turns mechanical energy into charge on the bus) is scaled down over the ramp below
        // the braking threshold and is zero above it; the motor coasts instead. A ramp, not a
        // step, so that the current loop follows it: a step at the threshold leaves the
        // winding's current to decay into the bus after the bus is already there.
        let w = self.t.motor_vel_rad_s;
        let mut i_q_ref = self.i_q_ref_a;
        let mut regen = false;
        if i_q_ref * w < 0.0 {
            let room = (self.derived.checks.elec.brake_v - sample.bus_v)
                * (1.0 / crate::safety::BRAKE_RAMP_V);
            if !(room >= 1.0) {
                regen = true;
                // NaN (an unreadable bus) gives no regeneration at all.
                i_q_ref *= if room > 0.0 { room } else { 0.0 };
            }
        }
        self.t.regen_limited = regen;
        let out = self
            .kept
            .foc
            .step(i, sample.motor_counts, sample.bus_v, i_q_ref, w);
        self.i2_sum += out.i_d_a * out.i_d_a + out.i_q_a * out.i_q_a;
        self.i2_count = self.i2_count.saturating_add(1);
        self.last_foc = out;
        self.t.bridge_enabled = true;
        // The Hall start goes on while the bridge switches: an enable on the sector's centre
        // is refined at the first edge the motion crosses.
        if self.hall_tracking {
            self.track_hall(now, sample.motor_counts, sample.hall);
        }
        let [a, b, c] = out.duties;
        PhaseDuties {
            a,
            b,
            c,
            enabled: true,
            active_short: false,
        }
    }

    /// The bridge-off branch of the current step with more to do: a commissioning run (which
    /// drives the bridge itself), or the Hall start. Out of line.
    #[inline(never)]
    fn current_step_slow(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        i: [f32; 3],
    ) -> PhaseDuties {
        if self.state == State::Commissioning {
            return self.commission_current_step(now, sample, i);
        }
        if self.hall_tracking {
            self.track_hall(now, sample.motor_counts, sample.hall);
        } else {
            self.slow_current = false;
        }
        self.kept.foc.reset();
        self.last_foc = FocOutput::default();
        self.t.bridge_enabled = false;
        self.t.regen_limited = false;
        PhaseDuties::default()
    }

    /// The controller's step on this force period's measurements.
    pub(super) fn control(&mut self) {
        let t = &self.t;
        let m = Measured {
            force_n: t.force_n,
            deflection_rate_m_s: self.measure.sensor.last().deflection_rate_m_s,
            joint: JointState {
                q_rad: t.joint_pos_rad,
                qd_joint_rad_s: t.joint_vel_rad_s,
                motor_rad: t.motor_pos_rad,
                motor_rad_s: t.motor_vel_rad_s,
                arm_m: t.moment_arm_m,
            },
        };
        let drive = match self.state {
            State::Enabled => Drive::Track(&self.setpoint),
            State::Stopping => Drive::Stop,
            State::Fault if self.damping => Drive::Damp,
            _ => Drive::Off,
        };
        let o =
            self.derived
                .control
                .force_step(&mut self.kept.force, drive, &m, self.current_limit_a);
        self.i_q_ref_a = o.i_q_ref_a;
        self.t.i_q_ref_a = o.i_q_ref_a;
        self.t.force_ref_n = o.force_ref_n;
        self.t.disturbance_n = o.disturbance_n;
    }
}
