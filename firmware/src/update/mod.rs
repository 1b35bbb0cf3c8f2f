//! Firmware update over the bus: the node's side of the update messages (docs/protocol.md,
//! "Firmware update"), the checks that refuse a wrong image before the update partition is
//! touched, and the trial boot's self-check.
//!
//! The [`Updater`] is a state machine over RAM only. Frames reach it through
//! [`crate::Node::handle_frame`], which never touches flash: a received block is copied into a
//! one-page buffer, and the flash jobs (write a page, verify and mark, mark the boot good) wait
//! for the board's [`crate::Node::update_service`], one job per call, each bounded (one page
//! erase and program, or one signature check). The flash itself is behind [`UpdateStorage`];
//! [`embassy::EmbassyBootStorage`] (feature `embassy-boot`) puts it on embassy-boot's
//! blocking updater, whose bootloader does the power-fail-safe swap and the rollback: this
//! module has no swap logic.
//!
//! What is refused, and when (every refusal an [`UpdateStatus`]):
//! - at `UpdateBegin`, before anything is buffered: a node that is not disabled or ready, a
//!   trial boot not yet confirmed, another chip, another protocol hash, an image larger than
//!   the active partition;
//! - when the transfer's first 64 bytes (the signature) are in: an all-zero signature
//!   (`unsigned`);
//! - when the image header (bytes 0x400..0x440) is in, before the first page is written: a bad
//!   header, and a header whose chip, protocol hash or length disagrees;
//! - at `UpdateCommit`: a CRC-32 over the received bytes that differs from the header's or the
//!   commit's, then a signature that does not verify (`bad_signature`): the swap is marked
//!   only after both pass.
//!
//! Resume ([`Updater::resume`], `UpdateResume`): a session that ends without a commit (the
//! [`SESSION_TIMEOUT_US`] silence, or `UpdateControl abort`, which a host's Ctrl-C sends) leaves
//! a fixed-size record in RAM (`Retained`): the begin's length, the block kind, the signature,
//! the checked header, how many image bytes `update_service` wrote to the update partition
//! (whole pages: the RAM page buffer is dropped) and the CRC-32 over exactly those bytes. An
//! `UpdateResume` with the same length and header CRC continues from the first block after
//! them, so the commit still checks the CRC of the whole image and verifies the signature over
//! the partition. A begin, a marked update or a reset (RAM is lost) discards the record.
//!
//! The trial boot ([`BootState::Trial`]): after a swap the bootloader boots the new image
//! once; it stays only if it is marked good before the next reset. The core marks it (through
//! [`UpdateStorage::mark_booted`], in `update_service`) when its self-check passes: the node
//! stays enabled for [`TRIAL_ENABLED_US`] without a fault, or the host sends
//! `UpdateControl confirm` while the sensors are plausible (the node has been ready) and no
//! fault is latched. A fault during the trial fails it: the node reports `self_check_failed`
//! and asks for a reset ([`crate::Node::take_reset_request`]), at which the bootloader rolls
//! back.

pub mod storage;

#[cfg(feature = "embassy-boot")]
pub mod embassy;

#[cfg(test)]
mod tests;

pub use storage::{BootState, StorageError, UpdateStorage};

use crate::safety::state::State;
use vlca_image::crc::Crc32;
use vlca_image::{ChipId, Header, CRC_FIELD, HEADER_LEN, HEADER_OFFSET, MIN_IMAGE_LEN};
use vlca_protocol::update::{CLASSIC_BLOCK_LEN, FD_BLOCK_LEN, MAX_IMAGE_LEN, SIGNATURE_LEN};
use vlca_protocol::{FaultCode, Message, UpdateCommand, UpdatePhase, UpdateStatus, PROTOCOL_HASH};

/// Bytes the node buffers before it writes them: one STM32G4 flash page (2 KiB, RM0440
/// section 3.3 "FLASH functional description", "Flash memory organization"; 2 KiB pages in
/// single-bank mode on the G431 and in dual-bank mode on the G474). The update partition's
/// erase size must divide it.
pub const PAGE_LEN: usize = 2048;

/// The buffer: a page, plus the tail of the block that completes it.
const BUF_LEN: usize = PAGE_LEN + FD_BLOCK_LEN;

/// A session with no update frame for this long is closed (`aborted`), so that a host that
/// went away does not leave the node refusing `Enable` forever.
pub const SESSION_TIMEOUT_US: u64 = 5_000_000;

/// How long a trial boot must stay enabled without a fault to pass its self-check: the
/// requirement's "no fault within the first seconds after enable".
pub const TRIAL_ENABLED_US: u64 = 2_000_000;

/// A refusal is repeated for the same expected block only after this long: longer than a
/// window's blocks take to drain from a host's transmit queue (a few frames, under 1 ms at
/// 1 Mbit/s), shorter than a host's resend timeout.
pub const NAK_HOLDOFF_US: u64 = 20_000;

/// Where the header ends in the image.
const HEADER_END: u32 = (HEADER_OFFSET + HEADER_LEN) as u32;

/// The header's CRC field, which the image CRC reads as zero.
const CRC_AT: u32 = (HEADER_OFFSET + CRC_FIELD) as u32;

/// What a board gives the core so that it can take updates ([`crate::Node::set_update_config`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UpdateConfig {
    /// The chip this board is: an image for another is refused.
    pub chip: ChipId,
    /// The owner's Ed25519 public key (`vlca image keygen`); only images it verifies are marked.
    pub public_key: [u8; 32],
    /// Size of the active partition, bytes: the largest image that can be swapped in.
    pub max_image_len: u32,
}

/// The framing of a session's blocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    /// `UpdateData`, 6 bytes a block.
    Classic,
    /// `UpdateDataFd`, 62 bytes a block.
    Fd,
}

impl BlockKind {
    /// Transfer bytes a block carries.
    pub const fn bytes(self) -> u32 {
        match self {
            BlockKind::Classic => CLASSIC_BLOCK_LEN as u32,
            BlockKind::Fd => FD_BLOCK_LEN as u32,
        }
    }
}

/// What the update logic reads of the node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NodeView {
    /// The node's state.
    pub state: State,
    /// The latched fault.
    pub fault: FaultCode,
    /// Sensors plausible: a force sample has been seen and the bus voltage is within limits.
    pub sensors_ok: bool,
    /// The bridge may drive (enabled, stopping, calibrating, or damping after a fault): no
    /// flash job runs then, since an erase stalls the CPU (or, on a board that runs the jobs
    /// in its current-loop interrupt, the current loop) for tens of milliseconds.
    pub energized: bool,
}

/// What an interrupted session leaves for [`Updater::resume`]: everything the checks of its
/// first bytes established, and the running CRC at the end of the written pages.
#[derive(Clone, Copy, Debug)]
struct Retained {
    image_len: u32,
    kind: BlockKind,
    /// The signature is checked at the commit, over the partition, but it arrives first.
    signature: [u8; SIGNATURE_LEN],
    header: Header,
    /// Image bytes in the update partition (written by `update_service`, never the buffer).
    written: u32,
    /// The image CRC over those `written` bytes.
    crc: Crc32,
}

/// One open session.
#[derive(Clone, Debug)]
struct Session {
    image_len: u32,
    /// Set by the first block.
    kind: Option<BlockKind>,
    next_index: u32,
    signature: [u8; SIGNATURE_LEN],
    /// Image bytes not yet written; `buf[0]` is image byte `buf_offset`.
    buf: [u8; BUF_LEN],
    buf_len: usize,
    buf_offset: u32,
    written: u32,
    /// The header, once received and checked.
    header: Option<Header>,
    /// The image CRC over the `written` bytes (fed at each page write, so that an interrupted
    /// session's CRC is exactly that of its written pages).
    crc: Crc32,
    /// The `next_index` a refusal was last sent for, and when: one per value in a burst.
    nak_for: Option<(u32, u64)>,
    commit: bool,
    last_frame_us: u64,
}

impl Session {
    fn new(image_len: u32, now_us: u64) -> Self {
        Self {
            image_len,
            kind: None,
            next_index: 0,
            signature: [0; SIGNATURE_LEN],
            buf: [0; BUF_LEN],
            buf_len: 0,
            buf_offset: 0,
            written: 0,
            header: None,
            crc: Crc32::new(),
            nak_for: None,
            commit: false,
            last_frame_us: now_us,
        }
    }

    /// The session `r` left, continued from the first block that reaches past its written
    /// bytes; [`Session::take`] skips that block's bytes the partition already holds.
    fn resumed(r: &Retained, now_us: u64) -> Self {
        let mut s = Self::new(r.image_len, now_us);
        s.kind = Some(r.kind);
        s.signature = r.signature;
        s.header = Some(r.header);
        s.crc = r.crc;
        s.written = r.written;
        s.buf_offset = r.written;
        s.next_index = (SIGNATURE_LEN as u32).saturating_add(r.written) / r.kind.bytes();
        s
    }

    /// What this session leaves if it ends now: only once a page is written (the header,
    /// which is in the first page, was checked), and never while committing.
    fn retained(&self) -> Option<Retained> {
        if self.commit || self.written == 0 {
            return None;
        }
        Some(Retained {
            image_len: self.image_len,
            kind: self.kind?,
            signature: self.signature,
            header: self.header?,
            written: self.written,
            crc: self.crc,
        })
    }

    fn total(&self) -> u32 {
        SIGNATURE_LEN as u32 + self.image_len
    }

    /// Until the first block says which, the larger block: the window granted at the begin
    /// then fits either kind (a classic session gets its full window with its first block).
    fn block_len(&self) -> u32 {
        self.kind.map_or(FD_BLOCK_LEN as u32, BlockKind::bytes)
    }

    fn received(&self) -> u32 {
        self.next_index
            .saturating_mul(self.block_len())
            .min(self.total())
    }

    fn all_received(&self) -> bool {
        self.received() >= self.total()
    }

    /// A page (or the last part of the image) waits for `update_service`.
    fn flush_pending(&self) -> bool {
        self.buf_len >= PAGE_LEN || (self.all_received() && self.buf_len > 0)
    }

    /// Blocks the host may send from `next_index` on: up to the one that completes the
    /// buffered page, none while a page waits to be written.
    fn window(&self) -> u32 {
        if self.flush_pending() || self.commit {
            return 0;
        }
        let b = self.block_len();
        let boundary = (SIGNATURE_LEN as u32 + self.buf_offset + PAGE_LEN as u32).min(self.total());
        let next = self.next_index.saturating_mul(b);
        let blocks = boundary.saturating_sub(next).div_ceil(b);
        let left = self.total().div_ceil(b).saturating_sub(self.next_index);
        blocks.min(left).min(u32::from(u16::MAX))
    }

    /// Takes one accepted block's bytes.
    fn take(&mut self, data: &[u8]) {
        let start = self.next_index.saturating_mul(self.block_len());
        for (t, &b) in (start..self.total()).zip(data.iter()) {
            if let Some(s) = self.signature.get_mut(t as usize) {
                *s = b;
                continue;
            }
            let at = t - SIGNATURE_LEN as u32;
            // The first block of a resumed session starts before the written pages' end.
            if at < self.buf_offset.saturating_add(self.buf_len as u32) {
                continue;
            }
            if let Some(slot) = self.buf.get_mut(self.buf_len) {
                *slot = b;
                self.buf_len += 1;
            }
        }
        self.next_index = self.next_index.saturating_add(1);
        self.nak_for = None;
    }

    /// Checks the header once it is buffered.
    fn check_header(&mut self, chip: ChipId) -> Result<(), UpdateStatus> {
        if self.header.is_some() || self.buf_offset != 0 || (self.buf_len as u32) < HEADER_END {
            return Ok(());
        }
        let bytes = self
            .buf
            .get(HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN)
            .ok_or(UpdateStatus::BadHeader)?;
        let h = Header::parse(bytes).map_err(|_| UpdateStatus::BadHeader)?;
        if h.chip != chip {
            return Err(UpdateStatus::WrongChip);
        }
        if h.protocol_hash != u64::from(PROTOCOL_HASH) {
            return Err(UpdateStatus::WrongProtocol);
        }
        if !h.is_sealed() || h.image_len != self.image_len {
            return Err(UpdateStatus::BadHeader);
        }
        self.header = Some(h);
        Ok(())
    }
}

/// Feeds image bytes `bytes`, which start at image byte `offset`, to the image CRC, which
/// reads the header's CRC field as zero (vlca-image `image_crc`).
fn crc_image_bytes(crc: &mut Crc32, offset: u32, bytes: &[u8]) {
    let end = offset.saturating_add(bytes.len() as u32);
    let field_start = (CRC_AT.clamp(offset, end) - offset) as usize;
    let field_end = ((CRC_AT + 4).clamp(offset, end) - offset) as usize;
    crc.update(bytes.get(..field_start).unwrap_or(&[]));
    crc.update([0u8; 4].get(..field_end - field_start).unwrap_or(&[]));
    crc.update(bytes.get(field_end..).unwrap_or(&[]));
}

/// The trial boot's self-check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Trial {
    /// When the node entered `Enabled` (the present stretch).
    enabled_since_us: Option<u64>,
    /// The host asked to confirm and the check allowed it.
    confirm: bool,
    failed: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Boot {
    /// Not asked yet (before the first `update_service`).
    Unknown,
    Confirmed,
    Trial(Trial),
}

/// The node's update logic (see the module docs). It lives at the end of the [`crate::Node`].
#[derive(Clone, Debug)]
pub struct Updater {
    config: Option<UpdateConfig>,
    boot: Boot,
    session: Option<Session>,
    /// What the last session that ended without a commit left for a resume.
    retained: Option<Retained>,
    /// The verified image is marked: the next reset swaps it in.
    marked: bool,
    reset_wanted: bool,
    /// Motion commands and enables refused during sessions.
    refused: u32,
}

impl Default for Updater {
    fn default() -> Self {
        Self::new()
    }
}

fn ack(s: &Session, status: UpdateStatus) -> Message {
    Message::UpdateAck {
        next_seq: s.next_index as u16,
        window: s.window() as u16,
        status,
    }
}

impl Updater {
    /// No configuration: every begin is refused with `not_supported`.
    pub const fn new() -> Self {
        Self {
            config: None,
            boot: Boot::Unknown,
            session: None,
            retained: None,
            marked: false,
            reset_wanted: false,
            refused: 0,
        }
    }

    /// Sets what the board's update partition takes.
    pub fn configure(&mut self, config: UpdateConfig) {
        self.config = Some(config);
    }

    /// True while a session is open: `Enable` and motion commands are refused.
    pub fn is_open(&self) -> bool {
        self.session.is_some()
    }

    /// Motion commands and enables refused because a session was open.
    pub fn refused(&self) -> u32 {
        self.refused
    }

    /// Where the update logic stands.
    pub fn phase(&self) -> UpdatePhase {
        match (&self.session, self.boot) {
            (Some(s), _) if s.commit => UpdatePhase::Committing,
            (Some(_), _) => UpdatePhase::Receiving,
            (None, _) if self.marked => UpdatePhase::Marked,
            (None, Boot::Trial(_)) => UpdatePhase::Trial,
            (None, _) => UpdatePhase::Idle,
        }
    }

    /// The report of the present phase with `status`.
    pub fn report(&self, status: UpdateStatus) -> Message {
        let (next_seq, written) = self
            .session
            .as_ref()
            .map_or((0, 0), |s| (s.next_index as u16, s.written));
        Message::UpdateReport {
            status,
            phase: self.phase(),
            next_seq,
            written,
        }
    }

    /// Counts a refused enable or motion command and answers an enable with `busy`.
    pub fn refuse(&mut self) -> Message {
        self.refused = self.refused.saturating_add(1);
        self.report(UpdateStatus::Busy)
    }

    /// True once after a commit marked the swap or a trial boot failed: the board resets
    /// (the bootloader then swaps or rolls back).
    pub fn take_reset_request(&mut self) -> bool {
        core::mem::take(&mut self.reset_wanted)
    }

    /// `UpdateBegin`: opens a session (restarting an open one) or refuses it.
    pub fn begin(
        &mut self,
        now_us: u64,
        view: &NodeView,
        image_len: u32,
        chip: u8,
        protocol_hash: u32,
    ) -> Message {
        let refuse = |status| Message::UpdateAck {
            next_seq: 0,
            window: 0,
            status,
        };
        let Some(cfg) = self.config else {
            return refuse(UpdateStatus::NotSupported);
        };
        // A begin always starts over: what an earlier session left is of no use any more.
        self.retained = None;
        if self.marked {
            return refuse(UpdateStatus::Busy);
        }
        if matches!(self.boot, Boot::Trial(_)) {
            return refuse(UpdateStatus::TrialPending);
        }
        if !matches!(view.state, State::Disabled | State::Ready) {
            return refuse(UpdateStatus::NotDisabled);
        }
        if u32::from(chip) != cfg.chip as u32 {
            return refuse(UpdateStatus::WrongChip);
        }
        if protocol_hash != PROTOCOL_HASH {
            return refuse(UpdateStatus::WrongProtocol);
        }
        if image_len > cfg.max_image_len || image_len > MAX_IMAGE_LEN {
            return refuse(UpdateStatus::TooLarge);
        }
        if (image_len as usize) < MIN_IMAGE_LEN {
            return refuse(UpdateStatus::BadHeader);
        }
        let s = Session::new(image_len, now_us);
        let m = ack(&s, UpdateStatus::Ok);
        self.session = Some(s);
        m
    }

    /// `UpdateResume`: continues the session an interruption left (see the module docs) if its
    /// image length and header CRC are these, answering like a begin with the first block to
    /// send; else `not_resumable`. An open session of the same image (a host that was killed
    /// and restarted within the session timeout) is resumed the same way, from its last
    /// written page.
    pub fn resume(
        &mut self,
        now_us: u64,
        view: &NodeView,
        image_len: u32,
        image_crc: u32,
    ) -> Message {
        let refuse = |status| Message::UpdateAck {
            next_seq: 0,
            window: 0,
            status,
        };
        if self.config.is_none() {
            return refuse(UpdateStatus::NotSupported);
        }
        // A marked update left nothing to resume (`not_resumable` below); its begin would be
        // refused `busy` until the reset.
        if matches!(self.boot, Boot::Trial(_)) {
            return refuse(UpdateStatus::TrialPending);
        }
        if !matches!(view.state, State::Disabled | State::Ready) {
            return refuse(UpdateStatus::NotDisabled);
        }
        if self.session.as_ref().is_some_and(|s| s.commit) {
            return refuse(UpdateStatus::Busy);
        }
        if let Some(s) = self.session.take() {
            self.retained = s.retained();
        }
        // Taken when it matches: the resumed session leaves its own record if it is
        // interrupted in turn. A record of another image stays (a begin discards it).
        let r = match self.retained {
            Some(r) if r.image_len == image_len && r.header.crc32 == image_crc => r,
            _ => return refuse(UpdateStatus::NotResumable),
        };
        self.retained = None;
        let s = Session::resumed(&r, now_us);
        let m = ack(&s, UpdateStatus::Ok);
        self.session = Some(s);
        m
    }

    /// Ends the open session without a commit (timeout, abort), keeping what a resume needs.
    fn interrupt(&mut self) -> bool {
        match self.session.take() {
            Some(s) => {
                self.retained = s.retained();
                true
            }
            None => false,
        }
    }

    /// A refusal for the session's present `next_index`, once per value within
    /// [`NAK_HOLDOFF_US`]: the blocks in flight behind a lost one would each provoke the same
    /// answer, but a refusal that was itself lost must be repeated.
    fn nak(&mut self, now_us: u64, status: UpdateStatus) -> Option<Message> {
        let s = self.session.as_mut()?;
        if let Some((index, at)) = s.nak_for {
            if index == s.next_index && now_us.saturating_sub(at) < NAK_HOLDOFF_US {
                return None;
            }
        }
        s.nak_for = Some((s.next_index, now_us));
        Some(ack(s, status))
    }

    /// Closes the session with `status` and answers with an acknowledgement that grants
    /// nothing.
    fn close(&mut self, status: UpdateStatus) -> Message {
        let m = self.session.as_ref().map_or(
            Message::UpdateAck {
                next_seq: 0,
                window: 0,
                status,
            },
            |s| Message::UpdateAck {
                next_seq: s.next_index as u16,
                window: 0,
                status,
            },
        );
        self.session = None;
        m
    }

    /// `UpdateData` / `UpdateDataFd`: takes the block if it is the next one inside the window.
    /// Blocks without a session are ignored (a broadcast transfer reaches nodes that refused
    /// its begin).
    pub fn block(
        &mut self,
        now_us: u64,
        kind: BlockKind,
        seq: u16,
        data: &[u8],
    ) -> Option<Message> {
        let chip = self.config?.chip;
        let s = self.session.as_mut()?;
        s.last_frame_us = now_us;
        let first = s.kind.is_none();
        if *s.kind.get_or_insert(kind) != kind {
            return self.nak(now_us, UpdateStatus::WrongBlockKind);
        }
        let window = s.window();
        let ahead = seq.wrapping_sub(s.next_index as u16) as i16;
        let status = if ahead < 0 {
            UpdateStatus::StaleSequence
        } else if ahead as u32 >= window {
            // Also block `next_index` itself while a page waits (window 0).
            UpdateStatus::WindowOverflow
        } else if ahead > 0 {
            UpdateStatus::SequenceGap
        } else {
            UpdateStatus::Ok
        };
        if status == UpdateStatus::StaleSequence {
            // A block resent after a lost acknowledgement: always answered, since the answer
            // is what the host lost.
            return Some(ack(s, status));
        }
        if status != UpdateStatus::Ok {
            return self.nak(now_us, status);
        }
        let sig_done_before = s.received() >= SIGNATURE_LEN as u32;
        s.take(data);
        if !sig_done_before
            && s.received() >= SIGNATURE_LEN as u32
            && s.signature.iter().all(|&b| b == 0)
        {
            return Some(self.close(UpdateStatus::Unsigned));
        }
        if let Err(status) = s.check_header(chip) {
            return Some(self.close(status));
        }
        // The begin's window was counted in the larger blocks: a smaller first block widens it.
        // A resumed session whose pages were all written has nothing to write after its last
        // block: no page write will acknowledge it, so this answer does (window 0: commit).
        let done = s.all_received() && !s.flush_pending();
        ((first && kind != BlockKind::Fd) || done).then(|| ack(s, UpdateStatus::Ok))
    }

    /// `UpdateCommit`: checks the CRC and queues the signature check, or refuses.
    pub fn commit(&mut self, now_us: u64, image_crc: u32) -> Option<Message> {
        let Some(s) = self.session.as_mut() else {
            return Some(self.report(UpdateStatus::NoSession));
        };
        s.last_frame_us = now_us;
        if s.commit || s.flush_pending() {
            return Some(self.report(UpdateStatus::Busy));
        }
        if !s.all_received() {
            return Some(self.report(UpdateStatus::Incomplete));
        }
        let computed = s.crc.finish();
        let ok = s
            .header
            .is_some_and(|h| h.crc32 == computed && h.crc32 == image_crc);
        if !ok {
            self.session = None;
            return Some(self.report(UpdateStatus::CrcMismatch));
        }
        s.commit = true;
        None
    }

    /// `UpdateControl`.
    pub fn control(&mut self, view: &NodeView, cmd: UpdateCommand) -> Message {
        match cmd {
            UpdateCommand::Abort => {
                if self.interrupt() {
                    self.report(UpdateStatus::Aborted)
                } else {
                    self.report(UpdateStatus::NoSession)
                }
            }
            UpdateCommand::Report => self.report(UpdateStatus::Ok),
            UpdateCommand::Confirm => match &mut self.boot {
                Boot::Trial(t) if !t.failed && view.sensors_ok && view.fault == FaultCode::None => {
                    t.confirm = true;
                    self.report(UpdateStatus::Ok)
                }
                _ => self.report(UpdateStatus::NotConfirmable),
            },
        }
    }

    /// One bounded flash job, if one waits (a page write, the signature check and mark, the
    /// trial boot's mark), and the session timeout and the trial's self-check.
    pub fn service<S: UpdateStorage>(
        &mut self,
        now_us: u64,
        view: &NodeView,
        storage: &mut S,
    ) -> Option<Message> {
        if self.boot == Boot::Unknown {
            self.boot = match storage.boot_state() {
                Ok(BootState::Trial) => Boot::Trial(Trial {
                    enabled_since_us: None,
                    confirm: false,
                    failed: false,
                }),
                Ok(BootState::Confirmed) => Boot::Confirmed,
                // Asked again at the next call.
                Err(_) => Boot::Unknown,
            };
        }
        if let Boot::Trial(t) = &mut self.boot {
            // No session can open during a trial: the self-check is the only job.
            let outcome = self_check(t, now_us, view, storage, &mut self.reset_wanted);
            return outcome.map(|(status, confirmed)| {
                if confirmed {
                    self.boot = Boot::Confirmed;
                }
                self.report(status)
            });
        }
        // Sessions open only on a disabled node, and enables are refused while one is open;
        // this keeps the rule that no flash job runs with the bridge on should that change.
        if view.energized {
            return None;
        }
        let s = self.session.as_mut()?;
        if s.flush_pending() {
            return Some(self.flush(storage));
        }
        if s.commit {
            let (key, sig, len) = (self.config?.public_key, s.signature, s.image_len);
            let status = match storage.verify_and_mark(&key, &sig, len) {
                Ok(()) => UpdateStatus::Ok,
                Err(StorageError::BadSignature) => UpdateStatus::BadSignature,
                Err(StorageError::BadState) => UpdateStatus::TrialPending,
                Err(_) => UpdateStatus::FlashError,
            };
            let (next_seq, written) = (s.next_index as u16, s.written);
            self.session = None;
            if status == UpdateStatus::Ok {
                self.marked = true;
                self.reset_wanted = true;
            }
            // Verified or not, the transfer is over: nothing is left to resume.
            self.retained = None;
            // The closed session's counts, so that the host sees what was written.
            return Some(Message::UpdateReport {
                status,
                phase: self.phase(),
                next_seq,
                written,
            });
        }
        if now_us.saturating_sub(s.last_frame_us) > SESSION_TIMEOUT_US {
            self.interrupt();
            return Some(self.report(UpdateStatus::Aborted));
        }
        None
    }

    /// Writes the buffered page and grants the next window.
    fn flush<S: UpdateStorage>(&mut self, storage: &mut S) -> Message {
        let Some(s) = self.session.as_mut() else {
            return self.report(UpdateStatus::NoSession);
        };
        let len = s.buf_len.min(PAGE_LEN);
        // The last part of the image is padded to the double word with erased bytes; the
        // signature and the CRC cover only `image_len` bytes.
        let padded = len.next_multiple_of(8).min(BUF_LEN);
        if let Some(pad) = s.buf.get_mut(len..padded) {
            pad.fill(0xFF);
        }
        let result = match s.buf.get(..padded) {
            Some(page) => storage.write_page(s.buf_offset, page),
            None => Err(StorageError::Flash),
        };
        if result.is_err() {
            return self.close(UpdateStatus::FlashError);
        }
        crc_image_bytes(&mut s.crc, s.buf_offset, s.buf.get(..len).unwrap_or(&[]));
        s.written = s.written.saturating_add(len as u32);
        s.buf.copy_within(len..s.buf_len, 0);
        s.buf_len -= len;
        s.buf_offset = s.buf_offset.saturating_add(len as u32);
        ack(s, UpdateStatus::Ok)
    }
}

/// The trial boot's self-check: a fault fails it (and asks for the reset that rolls back);
/// a confirm, or [`TRIAL_ENABLED_US`] enabled without a fault, passes it and marks the boot
/// good. The mark erases the state page, so it waits until the bridge is off; a fault after
/// the pass does not undo it. Returns the status to report and whether the boot is now
/// confirmed.
fn self_check<S: UpdateStorage>(
    t: &mut Trial,
    now_us: u64,
    view: &NodeView,
    storage: &mut S,
    reset_wanted: &mut bool,
) -> Option<(UpdateStatus, bool)> {
    if t.failed {
        return None;
    }
    if !t.confirm {
        // A watchdog stop (`Stopping`, then `Disabled`) is the host's silence, not the image's.
        if view.state == State::Fault {
            t.failed = true;
            *reset_wanted = true;
            return Some((UpdateStatus::SelfCheckFailed, false));
        }
        if view.state == State::Enabled {
            let since = *t.enabled_since_us.get_or_insert(now_us);
            if now_us.saturating_sub(since) >= TRIAL_ENABLED_US {
                t.confirm = true;
            }
        } else {
            t.enabled_since_us = None;
        }
    }
    if !t.confirm || view.energized {
        return None;
    }
    match storage.mark_booted() {
        Ok(()) => Some((UpdateStatus::Ok, true)),
        Err(_) => {
            t.confirm = false;
            Some((UpdateStatus::FlashError, false))
        }
    }
}
