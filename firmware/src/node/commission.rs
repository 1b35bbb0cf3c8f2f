//! Commissioning on the node: entering and leaving the state, the current-period step, the
//! status frames and the enable checks that commissioning data gates.
//!
//! The run itself is protocol-free ([`crate::commission::Commissioner`]); this module measures
//! the phase-current offsets first (bridge open, as at an enable), feeds the run, drives the
//! bridge with its voltages and writes its results into the configuration.

use super::Node;
use crate::commission::hall::{self, HallPattern, HALL_INVALID_PERSIST};
use crate::commission::{Commissioner, Outcome};
use crate::fastmath;
use crate::foc::offset::OffsetStatus;
use crate::foc::{svm, transforms, FocOutput};
use crate::io::{CurrentSample, Instant, PhaseDuties};
use crate::safety::state::{Event, State};
use vlca_protocol::{CommissionStep, FaultCode, Message};

/// Status frames per second while a run is in progress.
const STATUS_HZ: u64 = 10;

impl Node {
    /// Starts a run (what `NmtCommand::Commission` does): only from `Ready`, so only with the
    /// bridge off, valid sensors and the bus in range.
    pub(super) fn start_commissioning(&mut self, now: Instant) {
        if self.state != State::Ready {
            return;
        }
        self.kept.foc.offsets.start();
        self.commission_offsets = true;
        self.commissioner = Some(Commissioner::new(&self.config, self.t.winding_temp_c));
        self.next_commission_status_us = now.micros;
        self.transition(now, Event::Commission);
    }

    /// Ends a run without results (a disable, a lost bus), with its `Aborted` status.
    pub(super) fn abort_commissioning(&mut self, now: Instant, e: Event) {
        if self.state == State::Commissioning {
            self.commissioner = None;
            self.transition(now, e);
            self.send_commission_status(CommissionStep::Aborted, FaultCode::None);
        }
    }

    /// The enable's gate: a node without commissioning data, or an incremental encoder whose
    /// angle this power cycle has not found, or a setpoint whose mode the wired sensors cannot
    /// run, refuses with the fault that says which.
    pub(super) fn enable_refusal(&self) -> Option<FaultCode> {
        if !self.config.wiring.supports(super::mode_of(&self.setpoint)) {
            Some(FaultCode::ModeUnavailable)
        } else if !self.config.motor.commissioned {
            Some(FaultCode::NotCommissioned)
        } else if !self.rotor_angle_known() {
            Some(FaultCode::RotorAngleUnknown)
        } else {
            None
        }
    }

    /// The current period of a run: offsets first with the bridge open, then the run's
    /// voltages. Kept out of line so the normal current step pays one compare for it.
    #[inline(never)]
    pub(super) fn commission_current_step(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        i: [f32; 3],
    ) -> PhaseDuties {
        self.kept.foc.reset();
        self.last_foc = FocOutput::default();
        self.t.bridge_enabled = false;
        self.t.regen_limited = false;
        if self.commission_offsets {
            match self.kept.foc.offsets.add(i) {
                OffsetStatus::Running => {}
                OffsetStatus::Done => self.commission_offsets = false,
                OffsetStatus::Failed => {
                    self.fail_commissioning(now, FaultCode::CurrentOffsetCalibration)
                }
            }
            return PhaseDuties::default();
        }
        let [oa, ob, oc] = self.kept.foc.offsets.offsets;
        let [a, b, c] = i;
        let ab = transforms::clarke(a - oa, b - ob, c - oc);
        let Some(run) = self.commissioner.as_mut() else {
            return PhaseDuties::default();
        };
        match run.step(ab, sample.motor_counts, sample.hall, sample.bus_v) {
            Outcome::Drive(v) => {
                self.i2_sum += ab.x * ab.x + ab.y * ab.y;
                self.i2_count = self.i2_count.saturating_add(1);
                let [da, db, dc] = svm::modulate(v, 1.0 / sample.bus_v);
                self.t.bridge_enabled = true;
                PhaseDuties {
                    a: da,
                    b: db,
                    c: dc,
                    enabled: true,
                    active_short: false,
                }
            }
            Outcome::Done(r) => {
                self.commissioner = None;
                let c = r.apply(&self.config);
                if c.validate().is_err() {
                    self.fail_commissioning(now, FaultCode::CommissionResistance);
                    return PhaseDuties::default();
                }
                self.apply_config(c, false);
                self.angle_known = true;
                self.update_hall_tracking();
                self.commission_result = Some(r);
                self.transition(now, Event::CommissionDone);
                self.send_commission_status(CommissionStep::Done, FaultCode::None);
                PhaseDuties::default()
            }
            Outcome::Failed(code) => {
                self.fail_commissioning(now, code);
                PhaseDuties::default()
            }
        }
    }

    fn fail_commissioning(&mut self, now: Instant, code: FaultCode) {
        self.send_commission_status(CommissionStep::Failed, code);
        self.commissioner = None;
        self.commission_offsets = false;
        self.raise_fault(now, code, 0);
    }

    /// The force period of a run: the force limit, and the status frame at its rate.
    pub(super) fn supervise_commissioning(&mut self, now: Instant) {
        if self.state != State::Commissioning {
            if self.commissioner.is_some() {
                // Left by a fault raised elsewhere (over-current, a sensor): the run is over.
                self.send_commission_status(CommissionStep::Failed, self.fault);
                self.commissioner = None;
                self.commission_offsets = false;
            }
            return;
        }
        // The force stop reads the elastomer: on the bench (no deflection sensors, so the force
        // stays 0) it is off, and a rotor that cannot follow the field is still caught by the
        // offset step's spread (`CommissionMotion`).
        if self.config.wiring.deflection()
            && !(self.t.force_n.abs() <= self.config.commissioning.force_limit_n)
        {
            self.fail_commissioning(now, FaultCode::CommissionMotion);
            return;
        }
        if now.micros >= self.next_commission_status_us {
            self.next_commission_status_us = now.micros + 1_000_000 / STATUS_HZ;
            if let Some((step, _)) = self.commission_progress() {
                self.send_commission_status(step, FaultCode::None);
            }
        }
    }

    /// Follows the Hall sensors until they give this power cycle's rotor angle: whether the
    /// board reads them, has their pattern from commissioning, and an incremental encoder
    /// whose offset is not known yet.
    pub(super) fn update_hall_tracking(&mut self) {
        let m = &self.config.motor;
        self.hall_tracking =
            m.hall_sensors && m.commissioned && m.encoder_incremental && !self.angle_known;
        self.slow_current |= self.hall_tracking;
    }

    /// One current step of the Hall start: the first valid state sets the offset from its
    /// sector's centre (±30°), the first edge between adjacent sectors sets it exactly. A state
    /// of 0 or 7 for [`HALL_INVALID_PERSIST`] steps is `HallInvalid`.
    #[inline(never)]
    pub(super) fn track_hall(&mut self, now: Instant, counts: i32, state: u8) {
        let Some(sector) = hall::sector(state) else {
            self.hall_invalid = self.hall_invalid.saturating_add(1);
            if self.hall_invalid >= HALL_INVALID_PERSIST {
                self.hall_tracking = false;
                self.raise_fault(now, FaultCode::HallInvalid, u16::from(state));
            }
            return;
        };
        self.hall_invalid = 0;
        let m = &self.config.motor;
        let pattern = HallPattern {
            offset_turns: m.hall_offset_rad * (1.0 / fastmath::TAU),
            reversed: m.hall_reversed,
        };
        // The encoder's electrical angle without the offset.
        let enc = self.kept.foc.electrical_turns(counts) - self.kept.foc.params().offset_turns;
        if !self.angle_coarse {
            self.set_offset_turns(pattern.center_turns(sector) - enc);
            self.angle_coarse = true;
        } else if sector != self.hall_sector {
            if let Some(edge) = pattern.edge_turns(self.hall_sector, sector) {
                self.set_offset_turns(edge - enc);
                self.angle_known = true;
                self.hall_tracking = false;
            }
        }
        self.hall_sector = sector;
    }

    /// Sets this power cycle's electrical offset, turns (wrapped to half a turn), in the
    /// current controller and the configuration the parameters read.
    fn set_offset_turns(&mut self, turns: f32) {
        let t = turns - fastmath::floor(turns + 0.5);
        let mut p = *self.kept.foc.params();
        p.offset_turns = t;
        self.kept.foc.set_params(p);
        self.config.motor.electrical_offset_rad = t * fastmath::TAU;
        // A new commutation reference: the index's reference follows it.
        self.index.rereference();
    }

    fn send_commission_status(&mut self, step: CommissionStep, fault: FaultCode) {
        let pct = match step {
            CommissionStep::Done => 100,
            _ => self.commissioner.map_or(0, |c| c.progress().1),
        };
        self.send(
            &Message::CommissionStatus {
                step,
                progress_pct: pct,
                fault,
            },
            false,
        );
    }
}
