//! The host side of a firmware update (feature `std`): one node's session, [`HostUpdate`]
//! (begin, windows of blocks, go-back on a refusal, a resend on a silence, commit), the one
//! implementation that `vlca flash --bus` (`vlca_host::update`) and the simulator's update
//! tests (`vlca_sim::update`) both drive. docs/protocol.md ("Firmware update") has the
//! session; docs/flashing.md ("Update over the bus") the workflow.
//!
//! The session is pure state: the caller passes the time and the frames it received, and sends
//! the frames [`HostUpdate::poll`] returns. Several nodes share one stream of broadcast blocks
//! through [`HostUpdate::granted_block`] and [`HostUpdate::sent_block`].
//!
//! With [`HostUpdate::set_resume`], a session opens with `UpdateResume` instead of the begin:
//! a node that retains an interrupted session of this image grants the blocks after its last
//! written page ([`HostUpdate::resumed_from`]); one that answers `not_resumable`, or stays
//! silent for [`HostUpdate::timeout_us`] (firmware without resume), gets the begin.
//!
//! ```
//! use vlca_protocol::update_host::{HostPhase, HostUpdate};
//! use vlca_protocol::{decode, Message, NodeId};
//! let image = [0u8; 2048];
//! let node = NodeId::actuator(1).unwrap();
//! let mut h = HostUpdate::new(node, &image, 1, 0x1234_5678, &[7; 64], false);
//! // The first frame is the begin, and nothing follows until the node grants a window.
//! let f = h.poll(0).unwrap();
//! assert!(matches!(decode(&f), Ok((_, Message::UpdateBegin { image_len: 2048, .. }))));
//! assert_eq!(h.poll(0), None);
//! assert_eq!(h.phase(), HostPhase::Begin);
//! ```

use std::vec::Vec;

use crate::update::{CLASSIC_BLOCK_LEN, FD_BLOCK_LEN};
use crate::{decode, encode, CanFrame, Message, NodeId, UpdatePhase, UpdateStatus, PROTOCOL_HASH};

/// After a rewind, refusals of later blocks are the blocks that were in flight: ignored for
/// this long (a node's 1 ms frame handling plus a short transmit queue).
const REWIND_HOLDOFF_US: u64 = 3_000;

/// Where the host's session stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostPhase {
    /// Waiting for the begin's acknowledgement.
    Begin,
    /// Sending blocks.
    Streaming,
    /// Commit sent, waiting for the report.
    Committing,
    /// The node verified and marked the image.
    Done,
    /// The node refused, with this status.
    Failed(UpdateStatus),
    /// The node stayed silent for [`HostUpdate::give_up_us`] (off the bus, or reset).
    Silent,
}

/// Counters of a host session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HostStats {
    /// Frames the host sent (begin, blocks, commit, requests).
    pub frames_sent: u64,
    /// Blocks sent, resends included.
    pub blocks_sent: u64,
    /// Refusals (stale, gap, overflow) received.
    pub naks: u64,
    /// Resends after a silence.
    pub timeouts: u64,
    /// Sessions restarted after a CRC mismatch or an abort.
    pub restarts: u64,
}

/// The host side of one node's update (what `vlca flash --bus` does per node).
#[derive(Clone, Debug)]
pub struct HostUpdate {
    node: NodeId,
    fd: bool,
    image_len: u32,
    chip: u8,
    image_crc: u32,
    stream: Vec<u8>,
    block: usize,
    total_blocks: u32,
    /// Next block to send.
    next: u32,
    /// The node's next expected block.
    acked: u32,
    /// Blocks may be sent up to this one (exclusive).
    window_end: u32,
    phase: HostPhase,
    /// A frame to send before any block (begin, commit, a request).
    control: Option<Message>,
    last_rx_us: u64,
    /// The last answer of the node (any update frame), for [`Self::give_up_us`].
    heard_us: u64,
    /// The last rewind (time, block), to ignore the refusals of the blocks that were in flight.
    rewound_at_us: u64,
    rewound_to: u32,
    /// Silence after which the host resends, µs: longer than the node's longest flash job.
    pub timeout_us: u64,
    /// Silence after which the session ends as [`HostPhase::Silent`], µs (`u64::MAX`: never).
    pub give_up_us: u64,
    /// Restarts allowed after a CRC mismatch or an abort.
    pub max_restarts: u64,
    /// Open with `UpdateResume` ([`Self::set_resume`]).
    resume: bool,
    /// The control frame in flight is a resume (its refusal or silence falls back to a begin).
    resuming: bool,
    resumed_from: u32,
    stats: HostStats,
}

impl HostUpdate {
    /// A session sending the sealed `image` (its header's `chip` and CRC-32 `image_crc`),
    /// signed with `signature`, to `node`, in CAN FD blocks if `fd`.
    pub fn new(
        node: NodeId,
        image: &[u8],
        chip: u8,
        image_crc: u32,
        signature: &[u8; 64],
        fd: bool,
    ) -> Self {
        let block = if fd { FD_BLOCK_LEN } else { CLASSIC_BLOCK_LEN };
        let stream: Vec<u8> = signature.iter().chain(image.iter()).copied().collect();
        let total_blocks = stream.len().div_ceil(block) as u32;
        let mut h = Self {
            node,
            fd,
            image_len: image.len() as u32,
            chip,
            image_crc,
            stream,
            block,
            total_blocks,
            next: 0,
            acked: 0,
            window_end: 0,
            phase: HostPhase::Begin,
            control: None,
            last_rx_us: 0,
            heard_us: 0,
            rewound_at_us: 0,
            rewound_to: 0,
            timeout_us: 100_000,
            give_up_us: u64::MAX,
            max_restarts: 3,
            resume: false,
            resuming: false,
            resumed_from: 0,
            stats: HostStats::default(),
        };
        h.restart(0);
        h.stats.restarts = 0;
        h
    }

    /// Starts the session again from the begin at `now_us` (the clock of the following calls).
    pub fn start_at(&mut self, now_us: u64) {
        let restarts = self.stats.restarts;
        self.restart(now_us);
        self.stats.restarts = restarts;
    }

    fn restart(&mut self, now_us: u64) {
        self.next = 0;
        self.acked = 0;
        self.window_end = 0;
        self.resumed_from = 0;
        self.phase = HostPhase::Begin;
        self.resuming = self.resume;
        self.control = Some(self.opening());
        self.last_rx_us = now_us;
        self.heard_us = now_us;
        self.stats.restarts += 1;
    }

    /// The frame that opens the session: the resume while one is tried, else the begin.
    fn opening(&self) -> Message {
        if self.resuming {
            Message::UpdateResume {
                image_len: self.image_len,
                image_crc: self.image_crc,
            }
        } else {
            Message::UpdateBegin {
                image_len: self.image_len,
                chip: self.chip,
                protocol_hash: PROTOCOL_HASH,
            }
        }
    }

    /// The node cannot resume: the begin, at once.
    fn fall_back_to_begin(&mut self, now_us: u64) {
        self.resuming = false;
        self.control = Some(self.opening());
        self.last_rx_us = now_us;
    }

    /// The block a resume's acknowledgement names: `seq` is its low 16 bits, and the node
    /// resumes inside the transfer; `None` if that leaves more than one block (a classic
    /// transfer of more than 65536 blocks), which the host then begins again.
    fn resume_index(&self, seq: u16) -> Option<u32> {
        let mut found = None;
        let mut idx = u32::from(seq);
        while idx <= self.total_blocks {
            if found.is_some() {
                return None;
            }
            found = Some(idx);
            idx = idx.checked_add(1 << 16)?;
        }
        found
    }

    /// Open the session with `UpdateResume`, and begin only if the node cannot resume
    /// (`vlca flash` sets it unless `--no-resume`). Off by default: a session starts at block
    /// 0. Set before the first frame is sent; it also applies to the restarts.
    pub fn set_resume(&mut self, on: bool) {
        self.resume = on;
        if self.phase == HostPhase::Begin && self.control.is_some() {
            self.resuming = on;
            self.control = Some(self.opening());
        }
    }

    /// The block the node resumed at (0 for a session that began at block 0).
    pub fn resumed_from(&self) -> u32 {
        self.resumed_from
    }

    /// The node this session updates.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Where the session stands.
    pub fn phase(&self) -> HostPhase {
        self.phase
    }

    /// Counters.
    pub fn stats(&self) -> HostStats {
        self.stats
    }

    /// Blocks in the transfer.
    pub fn total_blocks(&self) -> u32 {
        self.total_blocks
    }

    /// Blocks the node has acknowledged.
    pub fn acked_blocks(&self) -> u32 {
        self.acked
    }

    /// True once the node marked the image, refused it, or went silent.
    pub fn finished(&self) -> bool {
        matches!(
            self.phase,
            HostPhase::Done | HostPhase::Failed(_) | HostPhase::Silent
        )
    }

    /// The frame of `m` to `to`; `None` only for a begin whose image length exceeds the
    /// field ([`crate::update::MAX_IMAGE_LEN`]), which the caller checks before it starts.
    fn frame(&self, to: NodeId, m: &Message) -> Option<CanFrame> {
        let fd = self.fd && matches!(m, Message::UpdateDataFd { .. });
        encode(to, m, fd).ok()
    }

    /// The next frame the host may send now, if any.
    pub fn poll(&mut self, now_us: u64) -> Option<CanFrame> {
        if let Some(f) = self.take_control(now_us) {
            return Some(f);
        }
        if let Some(i) = self.granted_block() {
            let f = self.block_frame(i, self.node);
            self.sent_block(i);
            return f;
        }
        self.poll_silence(now_us)
    }

    /// A pending control frame (begin, commit), to be sent before any block; it also ends a
    /// session that stayed silent too long.
    pub fn take_control(&mut self, now_us: u64) -> Option<CanFrame> {
        if self.finished() {
            return None;
        }
        if now_us.saturating_sub(self.heard_us) > self.give_up_us {
            self.phase = HostPhase::Silent;
            return None;
        }
        let m = self.control.take()?;
        self.stats.frames_sent += 1;
        self.frame(self.node, &m)
    }

    /// The block the host would send next, if the node's window grants it now.
    pub fn granted_block(&self) -> Option<u32> {
        (self.phase == HostPhase::Streaming
            && self.control.is_none()
            && self.next < self.window_end)
            .then_some(self.next)
    }

    /// The block the host sends next once the node grants it (streaming only).
    pub fn wanted_block(&self) -> Option<u32> {
        (self.phase == HostPhase::Streaming && self.control.is_none()).then_some(self.next)
    }

    /// Records that block `index` (the [`Self::granted_block`]) was sent, to this node or
    /// broadcast.
    pub fn sent_block(&mut self, index: u32) {
        if self.granted_block() == Some(index) {
            self.next += 1;
            self.stats.frames_sent += 1;
            self.stats.blocks_sent += 1;
        }
    }

    /// A resend after a silence of [`Self::timeout_us`]: what provokes an answer (the begin,
    /// the commit, or the window's last block).
    pub fn poll_silence(&mut self, now_us: u64) -> Option<CanFrame> {
        if self.finished() || now_us.saturating_sub(self.last_rx_us) <= self.timeout_us {
            return None;
        }
        // A lost acknowledgement or a lost last block: resend what provokes an answer.
        self.stats.timeouts += 1;
        self.last_rx_us = now_us;
        // A node that does not answer a resume (older firmware, which drops the unknown
        // message) gets the begin.
        self.resuming = false;
        let m = match self.phase {
            HostPhase::Begin => self.opening(),
            HostPhase::Committing => Message::UpdateCommit {
                image_crc: self.image_crc,
            },
            _ => self.block_msg(self.window_end.saturating_sub(1)),
        };
        self.stats.frames_sent += 1;
        self.frame(self.node, &m)
    }

    /// Block `index` as a frame to `to` (this node, or [`NodeId::BROADCAST`] for every node
    /// of a shared stream: the transfer bytes are the same for every node of one image).
    pub fn block_frame(&self, index: u32, to: NodeId) -> Option<CanFrame> {
        self.frame(to, &self.block_msg(index))
    }

    fn block_msg(&self, index: u32) -> Message {
        let at = index as usize * self.block;
        let chunk = self
            .stream
            .get(at..(at + self.block).min(self.stream.len()));
        let chunk = chunk.unwrap_or(&[]);
        let seq = index as u16;
        if self.fd {
            let mut data = [0u8; FD_BLOCK_LEN];
            data[..chunk.len()].copy_from_slice(chunk);
            Message::UpdateDataFd { seq, data }
        } else {
            let mut data = [0u8; CLASSIC_BLOCK_LEN];
            data[..chunk.len()].copy_from_slice(chunk);
            Message::UpdateData { seq, data }
        }
    }

    fn full_index(&self, seq: u16) -> u32 {
        let d = seq.wrapping_sub(self.acked as u16) as i16;
        (i64::from(self.acked) + i64::from(d)).clamp(0, i64::from(self.total_blocks)) as u32
    }

    /// A frame from the bus (the node's answers; anything else is ignored).
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame) {
        let Ok((from, msg)) = decode(frame) else {
            return;
        };
        if from != self.node || self.finished() {
            return;
        }
        match msg {
            Message::UpdateAck {
                next_seq,
                window,
                status,
            } => {
                self.last_rx_us = now_us;
                self.heard_us = now_us;
                let mut idx = self.full_index(next_seq);
                if self.phase == HostPhase::Begin && self.resuming {
                    match status {
                        UpdateStatus::Ok => match self.resume_index(next_seq) {
                            Some(at) => {
                                self.resuming = false;
                                self.resumed_from = at;
                                self.next = at;
                                self.acked = at;
                                idx = at;
                            }
                            None => return self.fall_back_to_begin(now_us),
                        },
                        UpdateStatus::NotResumable => return self.fall_back_to_begin(now_us),
                        // The answers to an earlier session's blocks still in flight.
                        UpdateStatus::StaleSequence
                        | UpdateStatus::SequenceGap
                        | UpdateStatus::WindowOverflow => return,
                        _ => {}
                    }
                }
                match status {
                    UpdateStatus::Ok
                    | UpdateStatus::StaleSequence
                    | UpdateStatus::SequenceGap
                    | UpdateStatus::WindowOverflow => {
                        if status != UpdateStatus::Ok {
                            self.stats.naks += 1;
                        }
                        if self.phase == HostPhase::Begin {
                            self.phase = HostPhase::Streaming;
                        }
                        let recent_rewind =
                            now_us.saturating_sub(self.rewound_at_us) < REWIND_HOLDOFF_US;
                        match status {
                            // A lost block: go back to it, unless this answers blocks that
                            // were in flight before the last rewind.
                            UpdateStatus::SequenceGap | UpdateStatus::WindowOverflow
                                if !(recent_rewind && idx >= self.rewound_to) =>
                            {
                                self.next = idx;
                                self.rewound_to = idx;
                                self.rewound_at_us = now_us;
                            }
                            // Otherwise never back: blocks after `idx` may be in flight.
                            _ => self.next = self.next.max(idx),
                        }
                        self.acked = self.acked.max(idx);
                        self.window_end = idx + u32::from(window);
                        if status == UpdateStatus::Ok && idx >= self.total_blocks && window == 0 {
                            self.phase = HostPhase::Committing;
                            self.control = Some(Message::UpdateCommit {
                                image_crc: self.image_crc,
                            });
                        }
                    }
                    UpdateStatus::FlashError if self.stats.restarts < self.max_restarts => {
                        self.restart(now_us)
                    }
                    other => self.phase = HostPhase::Failed(other),
                }
            }
            Message::UpdateReport { status, phase, .. } => {
                self.last_rx_us = now_us;
                self.heard_us = now_us;
                match (self.phase, status) {
                    (HostPhase::Committing, UpdateStatus::Ok) if phase == UpdatePhase::Marked => {
                        self.phase = HostPhase::Done
                    }
                    // Still writing: the commit is resent after the timeout.
                    (HostPhase::Committing, UpdateStatus::Busy) => {}
                    (_, UpdateStatus::CrcMismatch | UpdateStatus::Aborted)
                        if self.stats.restarts < self.max_restarts =>
                    {
                        self.restart(now_us)
                    }
                    (HostPhase::Committing, s) => self.phase = HostPhase::Failed(s),
                    _ => {}
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> NodeId {
        NodeId::actuator(1).unwrap()
    }

    fn sent(h: &mut HostUpdate, now_us: u64) -> Option<Message> {
        h.poll(now_us).map(|f| decode(&f).unwrap().1)
    }

    fn ack(next_seq: u16, window: u16, status: UpdateStatus) -> CanFrame {
        let m = Message::UpdateAck {
            next_seq,
            window,
            status,
        };
        encode(node(), &m, false).unwrap()
    }

    fn resuming(image: &[u8]) -> HostUpdate {
        let mut h = HostUpdate::new(node(), image, 1, 0xABCD, &[7; 64], false);
        h.set_resume(true);
        h
    }

    #[test]
    fn a_resume_goes_first_and_its_grant_starts_the_stream_there() {
        let image = [0u8; 9000];
        let mut h = resuming(&image);
        assert_eq!(
            sent(&mut h, 0),
            Some(Message::UpdateResume {
                image_len: 9000,
                image_crc: 0xABCD
            })
        );
        h.on_frame(1_000, &ack(693, 342, UpdateStatus::Ok));
        assert_eq!(h.phase(), HostPhase::Streaming);
        assert_eq!(h.resumed_from(), 693);
        assert!(matches!(
            sent(&mut h, 1_000),
            Some(Message::UpdateData { seq: 693, .. })
        ));
    }

    #[test]
    fn not_resumable_or_a_silence_falls_back_to_the_begin() {
        let image = [0u8; 9000];
        let mut h = resuming(&image);
        sent(&mut h, 0);
        h.on_frame(1_000, &ack(0, 0, UpdateStatus::NotResumable));
        assert!(matches!(
            sent(&mut h, 1_000),
            Some(Message::UpdateBegin {
                image_len: 9000,
                ..
            })
        ));
        assert_eq!(h.phase(), HostPhase::Begin);
        // A node that never answers the resume (firmware without it).
        let mut h = resuming(&image);
        sent(&mut h, 0);
        assert_eq!(sent(&mut h, 50_000), None);
        assert!(matches!(
            sent(&mut h, 100_001),
            Some(Message::UpdateBegin { .. })
        ));
        h.on_frame(101_000, &ack(0, 35, UpdateStatus::Ok));
        assert_eq!(h.resumed_from(), 0);
        assert_eq!(h.phase(), HostPhase::Streaming);
    }

    #[test]
    fn a_resumed_block_number_must_be_unambiguous() {
        // A classic transfer of more than 65536 blocks: seq 5 is block 5 or block 65541.
        let image = std::vec![0u8; 400_000];
        let mut h = resuming(&image);
        assert!(h.total_blocks() > 65_541);
        sent(&mut h, 0);
        h.on_frame(1_000, &ack(5, 342, UpdateStatus::Ok));
        assert!(matches!(
            sent(&mut h, 1_000),
            Some(Message::UpdateBegin { .. })
        ));
        // Within 65536 blocks the number is the block.
        let image = [0u8; 9000];
        let h = resuming(&image);
        assert_eq!(h.resume_index(693), Some(693));
        assert_eq!(h.resume_index(60_000), None);
    }
}
