//! Firmware update in the loop: the real core (`vlca_firmware::Node` with its update logic over
//! `EmbassyBootStorage`) takes an image from a host over the simulated bus into a
//! [`SimFlash`], and embassy-boot's `BootLoader::prepare_boot` boots it, as the board's
//! bootloader would (docs/flashing.md, "Update over the bus").
//!
//! - [`Layout`]: the state, active and update (DFU) partitions of the flash;
//! - [`sealed_image`], [`Signer`]: test images with a vlca header, signed with Ed25519 over
//!   their SHA-512 (what embassy-boot's `verify_and_mark_updated` checks);
//! - [`HostUpdate`]: the host side of a session (begin, windows of blocks, go-back on a
//!   refusal, a resend on a silence, commit);
//! - [`UpdateRig`]: boots the flash and runs an application node against a host, over a direct
//!   link (fast, for the power-cut sweep) or over a [`CanBus`] (timed, for the figures).

use crate::bus::{BusConfig, CanBus};
use crate::flash::{SimFlash, SimFlashError, SimPartition, PAGE_BYTES};
use ed25519_dalek::{Signer as _, SigningKey};
use embassy_boot::{AlignedBuffer, BootLoader, BootLoaderConfig, State};
use embedded_storage::nor_flash::{ErrorType, NorFlash, ReadNorFlash};
use sha2::{Digest, Sha512};
use std::cell::RefCell;
use std::rc::Rc;
use vlca_firmware::update::embassy::{EmbassyBootStorage, StateGuard};
use vlca_firmware::update::UpdateConfig;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::update::{CLASSIC_BLOCK_LEN, FD_BLOCK_LEN};
use vlca_protocol::{
    decode, encode, CanFrame, Message, NodeId, UpdateCommand, UpdatePhase, UpdateStatus,
    PROTOCOL_HASH,
};

/// The partitions, in pages, in flash order: state, active, update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// embassy-boot's state partition (at least `2 + 4 N` double words for N active pages).
    pub state_pages: u32,
    /// The active partition (the booted image).
    pub active_pages: u32,
    /// The update partition: at least one page more than the active one (embassy-boot's swap
    /// uses it as scratch).
    pub dfu_pages: u32,
}

impl Layout {
    /// An STM32G431 (128 KiB) split for A/B: a 16 KiB bootloader (not simulated), a 2 KiB state
    /// page, a 54 KiB active partition and a 56 KiB update partition (16 + 2 + 54 + 56 = 128).
    pub const G431: Layout = Layout {
        state_pages: 1,
        active_pages: 27,
        dfu_pages: 28,
    };

    /// A small layout for fast tests: 16 KiB active.
    pub const SMALL: Layout = Layout {
        state_pages: 1,
        active_pages: 8,
        dfu_pages: 9,
    };

    /// Pages of the simulated flash.
    pub const fn pages(&self) -> u32 {
        self.state_pages + self.active_pages + self.dfu_pages
    }

    /// Active partition size, bytes.
    pub const fn active_bytes(&self) -> u32 {
        self.active_pages * PAGE_BYTES as u32
    }

    /// The three partitions of `flash`.
    pub fn partitions(&self, flash: &Rc<RefCell<SimFlash>>) -> Partitions {
        let p = PAGE_BYTES as u32;
        Partitions {
            state: SimPartition::new(flash, 0, self.state_pages * p),
            active: SimPartition::new(flash, self.state_pages * p, self.active_pages * p),
            dfu: SimPartition::new(
                flash,
                (self.state_pages + self.active_pages) * p,
                self.dfu_pages * p,
            ),
        }
    }
}

/// The three partitions.
#[derive(Clone, Debug)]
pub struct Partitions {
    /// embassy-boot's state.
    pub state: SimPartition,
    /// The booted image.
    pub active: SimPartition,
    /// The update partition.
    pub dfu: SimPartition,
}

/// The state partition as both the bootloader and the application see it: behind the
/// firmware's [`StateGuard`] (what the boards use), or bare (to show what the guard prevents).
#[derive(Clone, Debug)]
pub enum StatePartition {
    /// Behind [`StateGuard`].
    Guarded(StateGuard<SimPartition>),
    /// embassy-boot on the bare partition.
    Bare(SimPartition),
}

impl StatePartition {
    fn new(p: SimPartition, guard: bool) -> Self {
        if guard {
            StatePartition::Guarded(StateGuard::new(p))
        } else {
            StatePartition::Bare(p)
        }
    }
}

impl ErrorType for StatePartition {
    type Error = SimFlashError;
}

impl ReadNorFlash for StatePartition {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimFlashError> {
        match self {
            StatePartition::Guarded(p) => p.read(offset, bytes),
            StatePartition::Bare(p) => p.read(offset, bytes),
        }
    }

    fn capacity(&self) -> usize {
        match self {
            StatePartition::Guarded(p) => p.capacity(),
            StatePartition::Bare(p) => p.capacity(),
        }
    }
}

impl NorFlash for StatePartition {
    const WRITE_SIZE: usize = SimPartition::WRITE_SIZE;
    const ERASE_SIZE: usize = SimPartition::ERASE_SIZE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimFlashError> {
        match self {
            StatePartition::Guarded(p) => p.erase(from, to),
            StatePartition::Bare(p) => p.erase(from, to),
        }
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimFlashError> {
        match self {
            StatePartition::Guarded(p) => p.write(offset, bytes),
            StatePartition::Bare(p) => p.write(offset, bytes),
        }
    }
}

/// A sealed image of `len` bytes: a vlca header for `chip` and this protocol with `version`,
/// the rest pseudo-random from `seed`.
pub fn sealed_image(len: usize, chip: ChipId, version: [u8; 3], seed: u64) -> Vec<u8> {
    let mut s = seed | 1;
    let mut img: Vec<u8> = (0..len)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 32) as u8
        })
        .collect();
    let h = Header::unsealed(chip, u64::from(PROTOCOL_HASH), version);
    img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(&h.to_bytes());
    vlca_image::seal(&mut img, len).expect("a test image longer than its header");
    img
}

/// An Ed25519 key pair that signs images the way embassy-boot verifies them: the signature is
/// over the 64-byte SHA-512 digest of the image.
pub struct Signer {
    key: SigningKey,
}

impl Signer {
    /// The key from a 32-byte seed (deterministic tests).
    pub fn from_seed(seed: [u8; 32]) -> Self {
        Self {
            key: SigningKey::from_bytes(&seed),
        }
    }

    /// The public key a board builds in.
    pub fn public_key(&self) -> [u8; 32] {
        self.key.verifying_key().to_bytes()
    }

    /// The signature of `image`.
    pub fn sign(&self, image: &[u8]) -> [u8; 64] {
        let digest = Sha512::digest(image);
        self.key.sign(&digest).to_bytes()
    }
}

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
    /// The last rewind (time, block), to ignore the refusals of the blocks that were in flight.
    rewound_at_us: u64,
    rewound_to: u32,
    /// Silence after which the host resends, µs: longer than the node's longest flash job.
    pub timeout_us: u64,
    /// Restarts allowed after a CRC mismatch or an abort.
    pub max_restarts: u64,
    stats: HostStats,
}

impl HostUpdate {
    /// A session sending `image` signed with `signature` to `node`, in CAN FD blocks if `fd`.
    pub fn new(node: NodeId, image: &[u8], signature: &[u8; 64], fd: bool) -> Self {
        let header = vlca_image::header_of(image).expect("a sealed vlca image");
        let block = if fd { FD_BLOCK_LEN } else { CLASSIC_BLOCK_LEN };
        let stream: Vec<u8> = signature.iter().chain(image.iter()).copied().collect();
        let total_blocks = stream.len().div_ceil(block) as u32;
        let mut h = Self {
            node,
            fd,
            image_len: image.len() as u32,
            chip: header.chip as u8,
            image_crc: header.crc32,
            stream,
            block,
            total_blocks,
            next: 0,
            acked: 0,
            window_end: 0,
            phase: HostPhase::Begin,
            control: None,
            last_rx_us: 0,
            rewound_at_us: 0,
            rewound_to: 0,
            timeout_us: 100_000,
            max_restarts: 3,
            stats: HostStats::default(),
        };
        h.restart(0);
        h.stats.restarts = 0;
        h
    }

    fn restart(&mut self, now_us: u64) {
        self.next = 0;
        self.acked = 0;
        self.window_end = 0;
        self.phase = HostPhase::Begin;
        self.control = Some(Message::UpdateBegin {
            image_len: self.image_len,
            chip: self.chip,
            protocol_hash: PROTOCOL_HASH,
        });
        self.last_rx_us = now_us;
        self.stats.restarts += 1;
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

    /// True once the node marked the image or refused it.
    pub fn finished(&self) -> bool {
        matches!(self.phase, HostPhase::Done | HostPhase::Failed(_))
    }

    fn frame(&self, m: &Message) -> CanFrame {
        let fd = self.fd && matches!(m, Message::UpdateDataFd { .. });
        encode(self.node, m, fd).expect("update messages encode")
    }

    /// The next frame the host may send now, if any.
    pub fn poll(&mut self, now_us: u64) -> Option<CanFrame> {
        if self.finished() {
            return None;
        }
        if let Some(m) = self.control.take() {
            self.stats.frames_sent += 1;
            return Some(self.frame(&m));
        }
        let silent = now_us.saturating_sub(self.last_rx_us) > self.timeout_us;
        match self.phase {
            HostPhase::Streaming if self.next < self.window_end => {
                let m = self.block_msg(self.next);
                self.next += 1;
                self.stats.frames_sent += 1;
                self.stats.blocks_sent += 1;
                Some(self.frame(&m))
            }
            _ if silent => {
                // A lost acknowledgement or a lost last block: resend what provokes an answer.
                self.stats.timeouts += 1;
                self.last_rx_us = now_us;
                let m = match self.phase {
                    HostPhase::Begin => Message::UpdateBegin {
                        image_len: self.image_len,
                        chip: self.chip,
                        protocol_hash: PROTOCOL_HASH,
                    },
                    HostPhase::Committing => Message::UpdateCommit {
                        image_crc: self.image_crc,
                    },
                    _ => self.block_msg(self.window_end.saturating_sub(1)),
                };
                self.stats.frames_sent += 1;
                Some(self.frame(&m))
            }
            _ => None,
        }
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
                let idx = self.full_index(next_seq);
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

/// How a boot went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BootOutcome {
    /// The bootloader prepared the active partition and it holds a valid image.
    Image {
        /// The image's version (its header's).
        version: [u8; 3],
        /// embassy-boot's state after `prepare_boot`: `Swap` is a trial boot.
        trial: bool,
    },
    /// The power failed during `prepare_boot`.
    PowerLost,
    /// The active partition holds no valid image: a bricked node.
    Invalid,
}

/// Why an application run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunEnd {
    /// The node asked for a reset (a marked update, or a failed trial).
    Reset,
    /// The power failed during a flash operation.
    PowerLost,
    /// The host finished (the node marked or refused) and the run's time ran out.
    HostFinished,
    /// The run's time ran out.
    TimedOut,
}

/// Timing of a run over the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunTiming {
    /// Simulated time from the begin to the end of the run, s.
    pub elapsed_s: f64,
    /// Time the flash kept the core stalled, s.
    pub flash_s: f64,
    /// Time the bus was busy, s.
    pub bus_busy_s: f64,
    /// Frames on the bus.
    pub frames: u64,
}

/// A simulated board's flash with the update layout, and the node that runs on it.
pub struct UpdateRig {
    /// The flash (shared with the partitions).
    pub flash: Rc<RefCell<SimFlash>>,
    /// The partitions.
    pub layout: Layout,
    /// The board's chip.
    pub chip: ChipId,
    /// The public key the board builds in.
    pub public_key: [u8; 32],
    /// The state partition behind [`StateGuard`] (true unless a test shows why it is there).
    pub guard: bool,
}

/// One application run: the node on the rig's flash.
pub struct App {
    /// The control core.
    pub node: Node,
    /// Its update storage.
    pub storage: EmbassyBootStorage<SimPartition, StatePartition>,
    /// Time since this boot, µs.
    pub t_us: u64,
}

/// The node id of the simulated board.
pub const RIG_NODE: u8 = 1;

impl App {
    /// One millisecond: 20 current steps, a force step, the frames out, and the update
    /// service; the flash's busy time stalls the whole node (the clock jumps by it).
    fn tick_ms(&mut self, flash: &Rc<RefCell<SimFlash>>, out: &mut Vec<CanFrame>) -> u64 {
        let current = CurrentSample {
            bus_v: 48.0,
            ..CurrentSample::default()
        };
        for _ in 0..20 {
            self.t_us += 50;
            self.node
                .current_step(Instant::from_micros(self.t_us), &current);
        }
        let force = ForceSample {
            bus_v: 48.0,
            housing_temp_c: 25.0,
            ..ForceSample::default()
        };
        self.node
            .force_step(Instant::from_micros(self.t_us), &force);
        self.node
            .update_service(Instant::from_micros(self.t_us), &mut self.storage);
        while let Some(f) = self.node.poll_tx() {
            out.push(f);
        }
        let busy_us = flash.borrow_mut().take_busy_ns() / 1000;
        self.t_us += busy_us;
        busy_us
    }
}

impl UpdateRig {
    /// An erased flash of `layout` with `image` in the active partition (what a probe flashes
    /// at the factory), for `chip`, trusting `public_key`.
    pub fn new(
        layout: Layout,
        chip: ChipId,
        public_key: [u8; 32],
        image: &[u8],
        seed: u64,
    ) -> Self {
        let mut flash = SimFlash::new(layout.pages() as usize, seed);
        flash.load(layout.state_pages as usize * PAGE_BYTES, image);
        Self {
            flash: Rc::new(RefCell::new(flash)),
            layout,
            chip,
            public_key,
            guard: true,
        }
    }

    /// The partitions.
    pub fn partitions(&self) -> Partitions {
        self.layout.partitions(&self.flash)
    }

    /// Boots: embassy-boot's `prepare_boot` (swap, revert, or nothing), then the image check a
    /// board's startup does (vlca-image `verify`: header, chip, protocol, length, CRC).
    pub fn boot(&self) -> BootOutcome {
        let p = self.partitions();
        let mut boot = BootLoader::new(BootLoaderConfig {
            active: p.active.clone(),
            dfu: p.dfu.clone(),
            state: StatePartition::new(p.state.clone(), self.guard),
        });
        let mut buf = AlignedBuffer([0u8; PAGE_BYTES]);
        // `prepare_boot` returns the state it found (`Swap` also when it reverted); the state
        // after it tells a trial boot (`Swap`) from a rollback (`Revert`).
        if boot.prepare_boot(&mut buf.0).is_err() {
            return BootOutcome::PowerLost;
        }
        let state = match boot.read_state(&mut buf.0) {
            Ok(s) => s,
            Err(_) => return BootOutcome::PowerLost,
        };
        let active = p.active.contents();
        match vlca_image::verify(&active, Some(self.chip), u64::from(PROTOCOL_HASH)) {
            Ok(h) => BootOutcome::Image {
                version: h.fw_version,
                trial: state == State::Swap,
            },
            Err(_) => BootOutcome::Invalid,
        }
    }

    /// The application after a boot: a fresh node (RAM is lost at a reset) configured for
    /// updates.
    pub fn app(&self) -> App {
        let p = self.partitions();
        let mut node = Node::new(Config {
            node_id: RIG_NODE,
            ..Config::default()
        });
        node.set_update_config(UpdateConfig {
            chip: self.chip,
            public_key: self.public_key,
            max_image_len: self.layout.active_bytes(),
        });
        App {
            node,
            storage: EmbassyBootStorage::new(p.dfu, StatePartition::new(p.state, self.guard)),
            t_us: 0,
        }
    }

    /// Runs `app` against `host` over a direct link (every frame delivered at once, in
    /// order) for at most `max_ms`, also after the host finished, until the node asks for a
    /// reset or the power fails. `host` may be `None` (an application with nobody updating).
    pub fn run_direct(
        &self,
        app: &mut App,
        mut host: Option<&mut HostUpdate>,
        max_ms: u64,
    ) -> RunEnd {
        let mut out = Vec::new();
        for _ in 0..max_ms {
            if let Some(h) = host.as_deref_mut() {
                // Everything the window allows, at once: a direct link has no bus time.
                while let Some(f) = h.poll(app.t_us) {
                    app.node.handle_frame(Instant::from_micros(app.t_us), &f);
                }
            }
            out.clear();
            app.tick_ms(&self.flash, &mut out);
            if !self.flash.borrow().powered() {
                return RunEnd::PowerLost;
            }
            if let Some(h) = host.as_deref_mut() {
                for f in &out {
                    h.on_frame(app.t_us, f);
                }
            }
            if app.node.take_reset_request() {
                return RunEnd::Reset;
            }
        }
        if host.is_some_and(|h| h.finished()) {
            RunEnd::HostFinished
        } else {
            RunEnd::TimedOut
        }
    }

    /// Runs `app` against `host` over a simulated CAN bus (`bus`: its bit rates and faults;
    /// `fd`: the host's blocks in CAN FD frames) until the node asks for a reset or `max_ms`
    /// pass. Returns how the run ended and its timing.
    pub fn run_bus(
        &self,
        app: &mut App,
        host: &mut HostUpdate,
        bus: BusConfig,
        max_ms: u64,
    ) -> (RunEnd, RunTiming) {
        let mut can = CanBus::new(bus, 2);
        let mut out = Vec::new();
        let mut to_node = Vec::new();
        let mut flash_us = 0u64;
        let start_us = app.t_us;
        let mut end = RunEnd::TimedOut;
        // The bus and the host run in 100 µs steps; the node in 1 ms ticks, and a flash job's
        // stall (the clock jumps) keeps the bus running: the host's frames wait in the node's
        // receive FIFO, the node's frames go out when the stall ends.
        let run_bus_to = |can: &mut CanBus,
                          host: &mut HostUpdate,
                          to_node: &mut Vec<CanFrame>,
                          until_us: u64| {
            while can.now_ns() < until_us * 1000 {
                while can.pending(0) < 4 {
                    match host.poll(start_us + can.now_ns() / 1000) {
                        Some(f) => {
                            let _ = can.send(0, f);
                        }
                        None => break,
                    }
                }
                let step = (can.now_ns() + 100_000).min(until_us * 1000);
                can.advance(step, |d| {
                    if d.reaches(1) {
                        to_node.push(d.frame);
                    }
                    if d.reaches(0) {
                        host.on_frame(start_us + d.at_ns / 1000, &d.frame);
                    }
                });
            }
        };
        while app.t_us - start_us < max_ms * 1000 {
            run_bus_to(&mut can, host, &mut to_node, app.t_us - start_us + 1000);
            for f in to_node.drain(..) {
                app.node.handle_frame(Instant::from_micros(app.t_us), &f);
            }
            out.clear();
            flash_us += app.tick_ms(&self.flash, &mut out);
            run_bus_to(&mut can, host, &mut to_node, app.t_us - start_us);
            for f in out.drain(..) {
                let _ = can.send(1, f);
            }
            if !self.flash.borrow().powered() {
                end = RunEnd::PowerLost;
                break;
            }
            if app.node.take_reset_request() {
                end = RunEnd::Reset;
                break;
            }
        }
        // Let the last frames (the report) reach the host.
        let until = can.now_ns() + 2_000_000;
        can.advance(until, |d| {
            if d.reaches(0) {
                host.on_frame(start_us + d.at_ns / 1000, &d.frame);
            }
        });
        let stats = can.stats();
        let timing = RunTiming {
            elapsed_s: (app.t_us - start_us) as f64 * 1e-6,
            flash_s: flash_us as f64 * 1e-6,
            bus_busy_s: stats.busy_ns as f64 * 1e-9,
            frames: stats.frames,
        };
        (end, timing)
    }

    /// Sends `UpdateControl confirm` to the application's node and runs it for `ms`.
    pub fn confirm(&self, app: &mut App, ms: u64) -> Vec<Message> {
        let f = encode(
            NodeId::actuator(RIG_NODE).unwrap_or(NodeId::BROADCAST),
            &Message::UpdateControl(UpdateCommand::Confirm),
            false,
        )
        .expect("encodes");
        let mut seen = Vec::new();
        let mut out = Vec::new();
        for i in 0..ms {
            if i == 1 {
                app.node.handle_frame(Instant::from_micros(app.t_us), &f);
            }
            out.clear();
            app.tick_ms(&self.flash, &mut out);
            seen.extend(
                out.iter()
                    .filter_map(|f| decode(f).ok())
                    .map(|(_, m)| m)
                    .filter(|m| matches!(m, Message::UpdateReport { .. })),
            );
            if !self.flash.borrow().powered() {
                break;
            }
        }
        seen
    }
}
