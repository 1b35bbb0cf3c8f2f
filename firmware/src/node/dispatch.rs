//! Frames in: each received frame decoded and handed to the job it concerns (setpoints and
//! node management to supervision, parameter requests to [`super::params`], queries to
//! [`super::publish`]), and the duplicate-node-id check on frames that carry our id.

use super::{mode_of, Node, FIRMWARE_VERSION};
use crate::io::Instant;
use crate::modes::Setpoint;
use crate::safety::state::State;
use vlca_protocol::e2e::{check_counter, classic_form, counter_slot, CounterCheck};
use vlca_protocol::{
    decode, group_slot_to_si, CanFrame, FaultCode, Message, ParamId, ParamStatus,
    PARAM_ACK_SAVE_ID, PARAM_SAVE_KEY, PROTOCOL_HASH,
};

impl Node {
    /// Handles one received frame (commands, parameters, node management).
    pub fn handle_frame(&mut self, now: Instant, frame: &CanFrame) {
        let (node, msg) = match decode(frame) {
            Ok(x) => x,
            Err(_) => {
                self.t.rx_errors = self.t.rx_errors.saturating_add(1);
                return;
            }
        };
        let mine = node == self.node_id;
        // A CAN FD setpoint for us is judged by its sequence counter, then followed as its
        // classic form.
        let msg = match counter_slot(&msg) {
            Some((slot, counter)) if mine || self.my_group(&msg) => {
                if !self.counter_accepted(slot, counter) {
                    return;
                }
                classic_form(&msg)
            }
            Some(_) => return,
            None => msg,
        };
        match msg {
            #[cfg(feature = "update")]
            Message::UpdateBegin { .. }
            | Message::UpdateResume { .. }
            | Message::UpdateData { .. }
            | Message::UpdateDataFd { .. }
            | Message::UpdateCommit { .. }
            | Message::UpdateControl(_) => self.update_frame(now, node, &msg),
            Message::EmergencyStop => self.raise_fault(now, FaultCode::EmergencyStop, 0),
            Message::GroupSetpoint { group, values } => self.group_setpoint(now, group, values),
            Message::Nmt(cmd) if mine || node.is_broadcast() => self.nmt(now, cmd),
            Message::CurrentSetpoint { i_q_a } if mine => {
                self.command(now, Setpoint::Current { i_q_a })
            }
            Message::ForceSetpoint { force_n, ff_n } if mine => self.command(
                now,
                Setpoint::Force {
                    force_n,
                    feed_forward_n: ff_n,
                },
            ),
            Message::JointPositionSetpoint {
                pos_rad,
                vel_rad_s,
                ff_torque_nm,
            } if mine => self.command(
                now,
                Setpoint::JointPosition {
                    pos_rad,
                    vel_rad_s,
                    torque_ff_nm: ff_torque_nm,
                },
            ),
            Message::MotorPositionSetpoint {
                pos_rad,
                vel_rad_s,
                current_ff_a,
            } if mine => self.command(
                now,
                Setpoint::MotorPosition {
                    pos_rad,
                    vel_rad_s,
                    current_ff_a,
                },
            ),
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad,
                damping_nms_per_rad,
                setpoint_rad,
                ff_torque_nm,
            } if mine => self.command(
                now,
                Setpoint::JointImpedance {
                    stiffness_nm_per_rad,
                    damping_nms_per_rad,
                    pos_rad: setpoint_rad,
                    vel_rad_s: 0.0,
                    torque_ff_nm: ff_torque_nm,
                },
            ),
            Message::SelectController { controller } if mine => self.select_controller(controller),
            Message::ParamRead { id } if mine => {
                let (status, value) = match ParamId::from_u8(id) {
                    Some(p) => (ParamStatus::Accepted, self.read_param(p)),
                    None => (ParamStatus::UnknownId, 0.0),
                };
                self.send_ack(id, status, value);
            }
            Message::ParamWrite { id, value } if mine => match ParamId::from_u8(id) {
                Some(p) => {
                    let status = self.write_param(p, value);
                    let now_value = if status == ParamStatus::Accepted {
                        self.read_param(p)
                    } else {
                        value
                    };
                    self.send_ack(id, status, now_value);
                }
                None => self.send_ack(id, ParamStatus::UnknownId, value),
            },
            Message::ParamSave { key } if mine => {
                // docs/protocol.md: saving is refused while the bridge may drive the winding,
                // so that a flash erase never competes with the current loop.
                let status = if self.energized() {
                    ParamStatus::NotWhileEnabled
                } else if key == PARAM_SAVE_KEY {
                    self.save_requested = true;
                    ParamStatus::Accepted
                } else {
                    ParamStatus::Locked
                };
                self.send_ack(PARAM_ACK_SAVE_ID, status, 0.0);
            }
            Message::VersionQuery if mine => {
                self.send(
                    &Message::VersionReply {
                        firmware: FIRMWARE_VERSION,
                        protocol_hash: PROTOCOL_HASH,
                    },
                    false,
                );
                let tx_dropped = self.tx.dropped().saturating_add(self.encode_failures);
                let rx_errors = self.t.rx_errors;
                let setpoints_lost = self.t.setpoints_lost;
                self.send(
                    &Message::BusStats {
                        rx_errors,
                        tx_dropped,
                        setpoints_lost,
                    },
                    false,
                );
            }
            // A heartbeat with our id and another instance nonce comes from a second node with
            // our id, whatever its timing or state: bit-identical heartbeats cannot hide it.
            Message::Heartbeat { instance, .. } if mine && instance != self.instance => {
                self.raise_fault(now, FaultCode::DuplicateNodeId, 0);
            }
            // Our own heartbeat or telemetry echoed by the bus is fine; any other with our id
            // comes from a second node with the same id (the only check when both nonces are
            // equal: unset, or a 1-in-65535 collision).
            Message::Heartbeat { .. } | Message::Telemetry(_) | Message::TelemetryFd(_)
                if mine && !self.recent_tx.contains(&Some(*frame)) =>
            {
                self.raise_fault(now, FaultCode::DuplicateNodeId, 0);
            }
            _ => {}
        }
    }

    /// Whether `msg` is a group setpoint for a slot of ours.
    fn my_group(&self, msg: &Message) -> bool {
        match msg {
            Message::GroupSetpointFd { group, .. } => {
                self.config.group_slot >= 0 && *group == self.config.group_id
            }
            _ => false,
        }
    }

    /// The sequence check of a CAN FD setpoint (docs/protocol.md, "End-to-end protection"):
    /// while enabled, a repeated or stale counter is refused (and so does not feed the
    /// watchdog) and a jump is counted; outside the enabled state every counter is taken and
    /// none remembered, so that the first frame after an enable starts the sequence.
    fn counter_accepted(&mut self, slot: usize, counter: u8) -> bool {
        if self.state != State::Enabled {
            return true;
        }
        let Some(last) = self.e2e_counters.get_mut(slot) else {
            return false;
        };
        let verdict = check_counter(*last, counter);
        match verdict {
            CounterCheck::First | CounterCheck::Next => {}
            CounterCheck::Lost(n) => {
                self.t.setpoints_lost = self.t.setpoints_lost.saturating_add(u32::from(n));
            }
            CounterCheck::Repeated | CounterCheck::Stale => {
                self.t.setpoints_refused = self.t.setpoints_refused.saturating_add(1);
                self.t.rx_errors = self.t.rx_errors.saturating_add(1);
            }
        }
        if verdict.accepted() {
            *last = Some(counter);
        }
        verdict.accepted()
    }

    pub(super) fn group_setpoint(&mut self, now: Instant, group: u8, values: [i16; 4]) {
        let slot = self.config.group_slot;
        if slot < 0 || group != self.config.group_id {
            return;
        }
        let raw = match values.get(slot as usize) {
            Some(&r) => r,
            None => return,
        };
        let mode = mode_of(&self.setpoint);
        let v = match group_slot_to_si(mode, raw) {
            Some(v) => v,
            None => return,
        };
        let mut sp = self.setpoint;
        match &mut sp {
            Setpoint::Idle => return,
            Setpoint::Current { i_q_a } => *i_q_a = v,
            Setpoint::Force { force_n, .. } => *force_n = v,
            Setpoint::JointPosition { pos_rad, .. }
            | Setpoint::MotorPosition { pos_rad, .. }
            | Setpoint::JointImpedance { pos_rad, .. } => *pos_rad = v,
        }
        self.command(now, sp);
    }
}
