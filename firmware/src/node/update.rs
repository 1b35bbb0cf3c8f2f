//! The node's side of a firmware update: the update messages handed to the
//! [`crate::update::Updater`] (which holds the logic), the flash jobs a board runs through
//! [`Node::update_service`], and the reset request that starts the swap or the rollback.

use super::Node;
use crate::io::Instant;
use crate::update::{BlockKind, NodeView, UpdateConfig, UpdateStorage};
use vlca_protocol::{Message, NodeId, UpdatePhase};

impl Node {
    /// Lets the node take updates into the board's update partition (call it at boot). Without
    /// it every `UpdateBegin` is refused with `not_supported`.
    pub fn set_update_config(&mut self, config: UpdateConfig) {
        self.update.configure(config);
    }

    /// Runs at most one bounded flash job of the update logic: writing a received page,
    /// verifying the signature and marking the swap, or marking a trial boot good once its
    /// self-check passed; and the session timeout and the self-check itself.
    ///
    /// The board calls it regularly (every force step is enough). A job stalls its caller: on
    /// a single-bank STM32G4 an erase or a program stalls every fetch from flash, so the
    /// current loop's interrupt waits too, and a board may run the jobs in that interrupt. So
    /// no job runs while the bridge may drive ([`NodeView::energized`](crate::update::NodeView)):
    /// sessions need a disabled node, and a trial boot that passed its self-check while
    /// enabled is marked good (`mark_booted` erases the state page) at the next moment the
    /// bridge is off. The board's watchdog must allow the longest job: a page erase and
    /// program, about 43 ms on the STM32G4 (docs/flashing.md).
    pub fn update_service<S: UpdateStorage>(&mut self, now: Instant, storage: &mut S) {
        let view = self.update_view();
        if let Some(m) = self.update.service(now.micros, &view, storage) {
            self.send(&m, false);
        }
    }

    /// True once after the node marked a verified image for the swap, or after a trial boot
    /// failed its self-check, and only while the bridge is off: the board resets the chip
    /// (after draining [`Node::poll_tx`], so that the report goes out) and the bootloader swaps
    /// the images or rolls back.
    pub fn take_reset_request(&mut self) -> bool {
        !self.energized() && self.update.take_reset_request()
    }

    /// Where the update logic stands.
    pub fn update_phase(&self) -> UpdatePhase {
        self.update.phase()
    }

    /// True while an update session is open (enables and motion commands are refused).
    pub fn updating(&self) -> bool {
        self.update.is_open()
    }

    /// Enables and motion commands refused because an update session was open.
    pub fn update_refusals(&self) -> u32 {
        self.update.refused()
    }

    fn update_view(&self) -> NodeView {
        NodeView {
            state: self.state,
            fault: self.fault,
            sensors_ok: self.sensors_seen && self.bus_ok,
            energized: self.energized(),
        }
    }

    /// Hands an update message addressed to this node or to all to the update logic.
    pub(super) fn update_frame(&mut self, now: Instant, to: NodeId, msg: &Message) {
        if to != self.node_id && !to.is_broadcast() {
            return;
        }
        let view = self.update_view();
        let t = now.micros;
        let reply = match *msg {
            Message::UpdateBegin {
                image_len,
                chip,
                protocol_hash,
            } => Some(self.update.begin(t, &view, image_len, chip, protocol_hash)),
            Message::UpdateResume {
                image_len,
                image_crc,
            } => Some(self.update.resume(t, &view, image_len, image_crc)),
            Message::UpdateData { seq, data } => {
                self.update.block(t, BlockKind::Classic, seq, &data)
            }
            Message::UpdateDataFd { seq, data } => self.update.block(t, BlockKind::Fd, seq, &data),
            Message::UpdateCommit { image_crc } => self.update.commit(t, image_crc),
            Message::UpdateControl(cmd) => Some(self.update.control(&view, cmd)),
            _ => None,
        };
        if let Some(m) = reply {
            self.send(&m, false);
        }
    }

    /// True (and counted) when a session refuses an enable or a motion command; a refused
    /// enable is answered with an `UpdateReport` whose status is `busy`.
    pub(super) fn refused_by_update(&mut self, enable: bool) -> bool {
        if !self.update.is_open() {
            return false;
        }
        let m = self.update.refuse();
        if enable {
            self.send(&m, false);
        }
        true
    }
}
