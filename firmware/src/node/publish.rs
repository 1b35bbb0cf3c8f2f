//! Frames out: telemetry at its rate, heartbeats at theirs and on every state change, faults,
//! acknowledgements and replies. The loops only queue [`Message`]s ([`super::tx`]); they are
//! encoded in [`Node::poll_tx`], outside the force-loop interrupt.

use super::{mode_of, wire_state, Node, RECENT_TX};
use crate::fastmath;
use crate::io::Instant;
use vlca_protocol::{
    encode, CanFrame, Message, NodeStatus, ParamStatus, Telemetry as WireTelemetry,
    TelemetrySnapshot,
};

impl Node {
    /// The protocol's telemetry snapshot, as sent in a `TelemetryFd` frame.
    pub fn wire_snapshot(&self) -> TelemetrySnapshot {
        let t = &self.t;
        TelemetrySnapshot {
            force_n: t.force_n,
            load_cell_n: t.load_cell_n,
            motor_pos_rad: t.motor_pos_rad,
            motor_vel_rad_s: t.motor_vel_rad_s,
            joint_pos_rad: t.joint_pos_rad,
            joint_vel_rad_s: t.joint_vel_fused_rad_s,
            i_q_a: t.i_q_a,
            bus_v: t.bus_v,
            winding_temp_c: t.winding_temp_c,
            housing_temp_c: t.housing_temp_c,
            time_to_derate_s: t.time_to_derate_s,
            command_age_s: t.command_age_s,
            sequence: t.sequence,
            status: self.status(),
        }
    }

    /// State, mode, controller and fault as the wire carries them.
    pub fn status(&self) -> NodeStatus {
        NodeStatus {
            state: wire_state(self.state),
            mode: mode_of(&self.setpoint),
            controller: self.kept.force.controller(),
            fault: self.fault,
        }
    }

    /// Next frame to transmit (telemetry, acknowledgements, faults), if any. Messages are
    /// encoded here, not in the loops; one that cannot be encoded is skipped.
    pub fn poll_tx(&mut self) -> Option<CanFrame> {
        while let Some(msg) = self.tx.pop() {
            let fd = matches!(msg, Message::TelemetryFd(_));
            if let Ok(f) = encode(self.node_id, &msg, fd) {
                if let Some(slot) = self.recent_tx.get_mut(self.recent_tx_next) {
                    *slot = Some(f);
                }
                self.recent_tx_next = (self.recent_tx_next + 1) % RECENT_TX;
                return Some(f);
            }
            self.encode_failures = self.encode_failures.saturating_add(1);
        }
        None
    }

    pub(super) fn publish(&mut self, now: Instant) {
        let r = self.config.rates;
        if let Some(divider) = r.force_loop_hz.checked_div(r.telemetry_hz) {
            let divider = divider.max(1);
            self.telemetry_tick += 1;
            if self.telemetry_tick >= divider {
                self.telemetry_tick = 0;
                self.send_telemetry();
            }
        }
        if r.heartbeat_hz > 0 && now.micros >= self.next_heartbeat_us {
            self.send_heartbeat(now);
        }
        self.t.tx_dropped = self.tx.dropped().saturating_add(self.encode_failures);
    }

    pub(super) fn send_telemetry(&mut self) {
        self.t.sequence = self.t.sequence.wrapping_add(1);
        let snap = self.wire_snapshot();
        if self.config.rates.telemetry_fd {
            self.send(&Message::TelemetryFd(snap), true);
        } else {
            let msg = Message::Telemetry(WireTelemetry::from_snapshot(&snap, self.telemetry_index));
            self.telemetry_index = self.telemetry_index.wrapping_add(1);
            self.send(&msg, true);
        }
    }

    pub(super) fn send_heartbeat(&mut self, now: Instant) {
        let hz = self.config.rates.heartbeat_hz.max(1) as u64;
        self.next_heartbeat_us = now.micros + 1_000_000 / hz;
        let msg = Message::Heartbeat {
            status: self.status(),
            bench: self.config.wiring.bench(),
            uptime_ms: (now.micros / 1000) as u32,
            instance: self.instance,
        };
        self.tx.push(msg, false);
    }

    pub(super) fn send_ack(&mut self, id: u8, status: ParamStatus, value: f32) {
        // NaN cannot be encoded as a physical field; a refused NaN is echoed as 0.
        let value = fastmath::finite_or(value, 0.0);
        self.send(&Message::ParamAck { id, status, value }, false);
    }

    pub(super) fn send(&mut self, msg: &Message, droppable: bool) {
        self.tx.push(*msg, droppable);
    }
}
