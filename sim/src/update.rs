//! Firmware update in the loop: the real core (`vlca_firmware::Node` with its update logic over
//! `EmbassyBootStorage`) takes an image from a host over the simulated bus into a
//! [`SimFlash`], and embassy-boot's `BootLoader::prepare_boot` boots it, as the board's
//! bootloader would (docs/flashing.md, "Update over the bus").
//!
//! - [`Layout`]: the state, active and update (DFU) partitions of the flash;
//! - [`sealed_image`], [`Signer`]: test images with a vlca header, signed with Ed25519 over
//!   their SHA-512 (what embassy-boot's `verify_and_mark_updated` checks);
//! - [`HostUpdate`]: the host side of a session (begin, windows of blocks, go-back on a
//!   refusal, a resend on a silence, commit), `vlca_protocol::update_host`'s, which
//!   `vlca flash --bus` drives too;
//! - [`UpdateRig`]: boots the flash and runs an application node against a host, over a direct
//!   link (fast, for the power-cut sweep) or over a [`CanBus`] (timed, for the figures).

use crate::bus::{BusConfig, CanBus};
use crate::flash::{SharedFlash, SimFlash, SimFlashError, SimPartition, PAGE_BYTES};
use ed25519_dalek::{Signer as _, SigningKey};
use embassy_boot::{AlignedBuffer, BootLoader, BootLoaderConfig, State};
use embedded_storage::nor_flash::{ErrorType, NorFlash, ReadNorFlash};
use sha2::{Digest, Sha512};
use vlca_firmware::update::embassy::{EmbassyBootStorage, StateGuard};
use vlca_firmware::update::UpdateConfig;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node, PhaseDuties};
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{decode, encode, CanFrame, Message, NodeId, UpdateCommand, PROTOCOL_HASH};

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

    /// The simulated layout of a chip's partition map ([`ChipId::partitions`]): its state,
    /// active and update partitions, in pages of the simulated 2 KiB. `None` for a chip
    /// without a map or with another page size. The bootloader and the banks are not
    /// simulated: the simulated board stalls for every flash job, as the images' current
    /// loop does wherever its flash lies.
    pub const fn of_chip(chip: ChipId) -> Option<Layout> {
        let Some(p) = chip.partitions() else {
            return None;
        };
        if p.page as usize != PAGE_BYTES {
            return None;
        }
        Some(Layout {
            state_pages: p.state.len / p.page,
            active_pages: p.active.len / p.page,
            dfu_pages: p.dfu.len / p.page,
        })
    }

    /// Pages of the simulated flash.
    pub const fn pages(&self) -> u32 {
        self.state_pages + self.active_pages + self.dfu_pages
    }

    /// Active partition size, bytes.
    pub const fn active_bytes(&self) -> u32 {
        self.active_pages * PAGE_BYTES as u32
    }

    /// The three partitions of `flash`.
    pub fn partitions(&self, flash: &SharedFlash) -> Partitions {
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

pub use vlca_protocol::update_host::{HostPhase, HostStats, HostUpdate};

/// A host session for the sealed `image` (its header gives the chip and the CRC-32), signed with
/// `signature`, to `node`, in CAN FD blocks if `fd`; `None` for an image without a vlca header.
pub fn host_update(
    node: NodeId,
    image: &[u8],
    signature: &[u8; 64],
    fd: bool,
) -> Option<HostUpdate> {
    let header = vlca_image::header_of(image).ok()?;
    Some(HostUpdate::new(
        node,
        image,
        header.chip as u8,
        header.crc32,
        signature,
        fd,
    ))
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
    pub flash: SharedFlash,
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
    fn tick_ms(&mut self, flash: &SharedFlash, out: &mut Vec<CanFrame>) -> u64 {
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
            flash: SharedFlash::new(flash),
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
        self.app_with(Config {
            node_id: RIG_NODE,
            ..Config::default()
        })
    }

    /// The application after a boot with the node configuration `config` (a served
    /// actuator's).
    pub fn app_with(&self, config: Config) -> App {
        let p = self.partitions();
        let mut node = Node::new(config);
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

/// Frames a stalled node keeps for after the stall. The board's FDCAN FIFO holds 3 of the
/// kinds its filters pass; this one keeps more and filters nothing, which only matters for a
/// host that sends while every window is closed (none of the update hosts does).
const STALL_RX_DEPTH: usize = 16;

/// A served actuator's control core with a simulated flash (docs/flashing.md, "Update over
/// the bus"): the real [`Node`] with its update logic over embassy-boot on a [`SimFlash`] of
/// [`Layout`], behind the [`ControlCore`](crate::ControlCore) calls the scheduler makes.
///
/// - Each force step runs [`Node::update_service`]; a flash job stalls the whole node for the
///   flash's time, as on the single-bank STM32G431: no current or force step, the frames it
///   sent wait, received frames queue up.
/// - When the node asks for a reset (a marked update, a failed trial), the board "reboots":
///   embassy-boot's `prepare_boot` ([`UpdateRig::boot`]), whose swap stalls the node too, and
///   a fresh node (RAM lost) on the booted image. A trial nobody confirmed rolls back at the
///   reset after ([`Self::reset`]).
/// - The node answers `VersionQuery` with the booted image's header version: the simulated
///   image is data with a header, the code that runs is this build's, so the header stands in
///   for what a board's image would report as its own version.
pub struct UpdatableNode {
    rig: UpdateRig,
    app: App,
    config: Config,
    version: [u8; 3],
    instance_seed: u64,
    endpoint: usize,
    boots: u32,
    bricked: bool,
    stalled_until_us: u64,
    held_tx: Vec<CanFrame>,
    held_rx: std::collections::VecDeque<CanFrame>,
    /// Frames dropped while the node was stalled (its receive queue full).
    pub rx_dropped: u64,
}

impl UpdatableNode {
    /// A board with `rig`'s flash (its active partition holding a sealed image) that boots it
    /// with the node configuration `config`, taking heartbeat nonces from `instance_seed` and
    /// `endpoint` (one per boot). A flash whose image does not boot gives a bricked board,
    /// silent on the bus.
    pub fn new(rig: UpdateRig, config: Config, instance_seed: u64, endpoint: usize) -> Self {
        let app = rig.app_with(config);
        let mut n = Self {
            rig,
            app,
            config,
            version: [0; 3],
            instance_seed,
            endpoint,
            boots: 0,
            bricked: false,
            stalled_until_us: 0,
            held_tx: Vec::new(),
            held_rx: std::collections::VecDeque::new(),
            rx_dropped: 0,
        };
        n.reset(Instant::from_micros(0));
        n
    }

    /// The running node.
    pub fn node(&self) -> &Node {
        &self.app.node
    }

    /// The booted image's version (its header's).
    pub fn version(&self) -> [u8; 3] {
        self.version
    }

    /// Boots since the board was built (the first included).
    pub fn boots(&self) -> u32 {
        self.boots
    }

    /// True when the last boot found no valid image: the board stays off the bus.
    pub fn bricked(&self) -> bool {
        self.bricked
    }

    /// The board's flash.
    pub fn rig(&self) -> &UpdateRig {
        &self.rig
    }

    /// A reset at `now` (a power cycle or the node's own request): the bootloader's
    /// `prepare_boot` (a pending swap, or the rollback of an unconfirmed trial), then a fresh
    /// node on the booted image. The bootloader's flash time stalls the node.
    pub fn reset(&mut self, now: Instant) {
        self.boots += 1;
        self.held_tx.clear();
        self.held_rx.clear();
        let outcome = self.rig.boot();
        let busy_us = self.rig.flash.borrow_mut().take_busy_ns() / 1000;
        self.stalled_until_us = now.micros + busy_us;
        match outcome {
            BootOutcome::Image { version, .. } => {
                self.version = version;
                self.bricked = false;
                let mut app = self.rig.app_with(self.config);
                let k = self.endpoint + 16 * self.boots as usize;
                app.node
                    .set_instance_id(crate::scheduler::sim_instance_id(self.instance_seed, k));
                self.app = app;
            }
            BootOutcome::PowerLost | BootOutcome::Invalid => self.bricked = true,
        }
    }

    fn stalled(&self, now: Instant) -> bool {
        self.bricked || now.micros < self.stalled_until_us
    }

    /// The node's frames, the version reply carrying the image's version.
    fn drain(&mut self, tx: &mut Vec<CanFrame>) {
        for _ in 0..crate::scheduler::MAX_TX_BURST {
            let Some(f) = self.app.node.poll_tx() else {
                break;
            };
            let f = match decode(&f) {
                Ok((from, Message::VersionReply { protocol_hash, .. })) => encode(
                    from,
                    &Message::VersionReply {
                        firmware: vlca_protocol::FwVersion {
                            major: self.version[0],
                            minor: self.version[1],
                            patch: self.version[2],
                        },
                        protocol_hash,
                    },
                    false,
                )
                .unwrap_or(f),
                _ => f,
            };
            tx.push(f);
        }
    }
}

impl crate::ControlCore for UpdatableNode {
    type Error = core::convert::Infallible;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Self::Error> {
        if self.stalled(now) {
            return Ok(PhaseDuties::default());
        }
        let d = self.app.node.current_step(now, sample);
        self.drain(tx);
        Ok(d)
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        if self.stalled(now) {
            return Ok(());
        }
        // The stall is over: what the node sent before it goes out, what came in is handled.
        tx.append(&mut self.held_tx);
        while let Some(f) = self.held_rx.pop_front() {
            self.app.node.handle_frame(now, &f);
        }
        self.app.node.force_step(now, sample);
        self.app.node.update_service(now, &mut self.app.storage);
        let busy_us = self.rig.flash.borrow_mut().take_busy_ns() / 1000;
        if busy_us > 0 {
            let mut held = std::mem::take(&mut self.held_tx);
            self.drain(&mut held);
            self.held_tx = held;
            self.stalled_until_us = now.micros + busy_us;
        } else {
            self.drain(tx);
        }
        if self.app.node.take_reset_request() {
            // The board drains its queue (the report) and resets.
            tx.append(&mut self.held_tx);
            self.drain(tx);
            self.reset(Instant::from_micros(now.micros.max(self.stalled_until_us)));
        }
        Ok(())
    }

    fn frame(
        &mut self,
        now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        if self.bricked {
            return Ok(());
        }
        if self.stalled(now) {
            if self.held_rx.len() < STALL_RX_DEPTH {
                self.held_rx.push_back(*frame);
            } else {
                self.rx_dropped += 1;
            }
            return Ok(());
        }
        self.app.node.handle_frame(now, frame);
        self.drain(tx);
        Ok(())
    }

    fn driver_fault(
        &mut self,
        now: Instant,
        code: vlca_protocol::FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        if self.stalled(now) {
            return Ok(());
        }
        self.app.node.report_fault(now, code);
        self.drain(tx);
        Ok(())
    }
}

/// N actuators on one bus whose boards take updates ([`UpdatableNode`]), what
/// `vlca sim --update-key` serves.
pub type UpdatableActuators = crate::WorldSim<crate::ActuatorBank, UpdatableNode>;

/// What an updatable board carries at the factory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FactoryImage {
    /// The flash layout.
    pub layout: Layout,
    /// The board's chip (images for another are refused).
    pub chip: ChipId,
    /// The public key the board trusts.
    pub public_key: [u8; 32],
    /// Length of the sealed image in the active partition, bytes.
    pub image_len: usize,
    /// Its version.
    pub version: [u8; 3],
}

/// `node_ids.len()` actuators built from `cfg` (as [`crate::MultiActuatorSim::new`]), each
/// board with its own flash holding `factory`'s sealed image.
pub fn updatable_actuators(
    cfg: crate::ActuatorSimConfig,
    node_ids: &[u8],
    factory: FactoryImage,
) -> Result<UpdatableActuators, crate::SimError> {
    let active = factory.layout.active_bytes() as usize;
    if !(HEADER_OFFSET + HEADER_LEN < factory.image_len && factory.image_len <= active) {
        return Err(crate::SimError::InvalidConfig(format!(
            "factory image of {} bytes: must hold its header and fit the {active}-byte active \
             partition",
            factory.image_len
        )));
    }
    let seed = cfg.seed;
    let instance_seed = cfg.instance_seed.unwrap_or(cfg.seed);
    crate::WorldSim::with_cores(cfg, node_ids, |fw, endpoint| {
        let image = sealed_image(factory.image_len, factory.chip, factory.version, seed);
        let rig = UpdateRig::new(
            factory.layout,
            factory.chip,
            factory.public_key,
            &image,
            seed.wrapping_add(endpoint as u64),
        );
        Ok(UpdatableNode::new(rig, fw, instance_seed, endpoint))
    })
}

pub use vlca_protocol::update_share::{next_shared_frame, Sharing};

/// One board of a [`FleetRig`]: its flash, the running application, and its frames on either
/// side of a flash stall.
struct FleetBoard {
    rig: UpdateRig,
    app: App,
    start_us: u64,
    /// Frames received, handled at the node's next tick (its receive FIFO).
    inbox: Vec<CanFrame>,
    /// Frames the node sent and when they may go on the bus (µs from the start): after the
    /// stall of the tick that sent them.
    outbox: Vec<(u64, CanFrame)>,
    flash_us: u64,
    reset_at_us: Option<u64>,
}

/// Timing of a several-node update over one bus.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FleetTiming {
    /// Simulated time from the begin to the last node's reset request (or to the end of the
    /// run), s.
    pub elapsed_s: f64,
    /// The longest time one node's flash kept it stalled, s.
    pub flash_s: f64,
    /// Time the bus was busy, s.
    pub bus_busy_s: f64,
    /// Frames on the bus.
    pub frames: u64,
}

impl FleetTiming {
    /// The fraction of the bus's time it was busy during the update.
    pub fn bus_load(&self) -> f64 {
        if self.elapsed_s > 0.0 {
            self.bus_busy_s / self.elapsed_s
        } else {
            0.0
        }
    }
}

/// Several boards (node ids 1..=N) on one simulated [`CanBus`] updated at once by one host,
/// with the stream `vlca flash --bus` sends ([`next_shared_frame`]: broadcast blocks, a node
/// that fell behind served alone): the several-node figures of docs/flashing.md. Stepped a
/// millisecond at a time ([`Self::step_ms`]), so that several rigs (several buses, one host
/// thread each) can run side by side in simulated time.
pub struct FleetRig {
    boards: Vec<FleetBoard>,
    sessions: Vec<HostUpdate>,
    can: CanBus,
    sharing: Sharing,
    held_since: Option<u64>,
    now_us: u64,
    tokens: f64,
    last_token_us: u64,
    /// Frames the host sends per second at most (`vlca flash --rate`, default 4000): a host
    /// that keeps the bus saturated starves the nodes whose identifiers lose the arbitration
    /// to its blocks, so that their acknowledgements never get out.
    pub frames_per_s: f64,
}

/// Frames the host may send at once after a pause, as `vlca flash` does.
const HOST_BURST: f64 = 8.0;

impl FleetRig {
    /// The boards of `rigs` (freshly booted: node `i + 1` on `rigs[i]`) on a bus of `bus`,
    /// and a host session per node sending the sealed `image` signed with `signature`, in CAN
    /// FD blocks if `fd`, shared as `sharing` says. 1..=15 boards; the image needs its vlca
    /// header.
    pub fn new(
        rigs: Vec<UpdateRig>,
        image: &[u8],
        signature: &[u8; 64],
        fd: bool,
        sharing: Sharing,
        bus: BusConfig,
    ) -> Result<Self, crate::SimError> {
        if rigs.is_empty() || rigs.len() > usize::from(NodeId::MAX) {
            return Err(crate::SimError::InvalidConfig(format!(
                "{} boards on one bus: node ids 1..={} take 1 to {} of them",
                rigs.len(),
                NodeId::MAX,
                NodeId::MAX
            )));
        }
        let mut boards = Vec::new();
        let mut sessions = Vec::new();
        for (i, rig) in rigs.into_iter().enumerate() {
            let id = i as u8 + 1;
            let node = NodeId::actuator(id).ok_or_else(|| {
                crate::SimError::InvalidConfig(format!("node id {id}: not an actuator"))
            })?;
            let host = host_update(node, image, signature, fd).ok_or_else(|| {
                crate::SimError::InvalidConfig("the image has no vlca header".into())
            })?;
            sessions.push(host);
            let app = rig.app_with(Config {
                node_id: id,
                ..Config::default()
            });
            boards.push(FleetBoard {
                start_us: app.t_us,
                rig,
                app,
                inbox: Vec::new(),
                outbox: Vec::new(),
                flash_us: 0,
                reset_at_us: None,
            });
        }
        let n = boards.len();
        Ok(Self {
            boards,
            sessions,
            can: CanBus::new(bus, n + 1),
            sharing,
            held_since: None,
            now_us: 0,
            tokens: 0.0,
            last_token_us: 0,
            frames_per_s: 4000.0,
        })
    }

    /// One millisecond: the bus and the host in 100 µs steps (the host sends at most
    /// [`Self::frames_per_s`], up to four frames queued), then every node that is not
    /// stalled handles what it received and runs its tick; a flash job's stall holds the
    /// node's frames until it ends, as [`UpdateRig::run_bus`] does for one node.
    pub fn step_ms(&mut self) {
        let until_us = self.now_us + 1000;
        while self.can.now_ns() < until_us * 1000 {
            let now_us = self.can.now_ns() / 1000;
            for (i, b) in self.boards.iter_mut().enumerate() {
                let mut k = 0;
                while k < b.outbox.len() {
                    if b.outbox[k].0 <= now_us {
                        let (_, f) = b.outbox.remove(k);
                        let _ = self.can.send(i + 1, f);
                    } else {
                        k += 1;
                    }
                }
            }
            self.tokens = (self.tokens
                + (now_us - self.last_token_us) as f64 * 1e-6 * self.frames_per_s)
                .min(HOST_BURST);
            self.last_token_us = now_us;
            while self.can.pending(0) < 4 && self.tokens >= 1.0 {
                self.tokens -= 1.0;
                match next_shared_frame(
                    &mut self.sessions,
                    now_us,
                    &mut self.held_since,
                    self.sharing,
                ) {
                    Some(f) => {
                        let _ = self.can.send(0, f);
                    }
                    None => {
                        self.tokens += 1.0;
                        break;
                    }
                }
            }
            let step = (self.can.now_ns() + 100_000).min(until_us * 1000);
            let (boards, sessions) = (&mut self.boards, &mut self.sessions);
            self.can.advance(step, |d| {
                for (i, b) in boards.iter_mut().enumerate() {
                    if d.reaches(i + 1) && b.reset_at_us.is_none() {
                        b.inbox.push(d.frame);
                    }
                }
                if d.reaches(0) {
                    for s in sessions.iter_mut() {
                        s.on_frame(d.at_ns / 1000, &d.frame);
                    }
                }
            });
        }
        for b in &mut self.boards {
            if b.reset_at_us.is_some() || b.app.t_us - b.start_us > self.now_us {
                continue; // reset, or stalled by its flash
            }
            for f in b.inbox.drain(..) {
                b.app
                    .node
                    .handle_frame(Instant::from_micros(b.app.t_us), &f);
            }
            let mut out = Vec::new();
            b.flash_us += b.app.tick_ms(&b.rig.flash, &mut out);
            let at = b.app.t_us - b.start_us;
            b.outbox.extend(out.into_iter().map(|f| (at, f)));
            if b.app.node.take_reset_request() {
                b.reset_at_us = Some(at);
            }
        }
        self.now_us = until_us;
    }

    /// True once every session ended and every node whose session marked the image asked
    /// for its reset.
    pub fn finished(&self) -> bool {
        self.sessions
            .iter()
            .zip(&self.boards)
            .all(|(s, b)| s.finished() && (s.phase() != HostPhase::Done || b.reset_at_us.is_some()))
    }

    /// Steps until [`Self::finished`] or `max_ms` simulated milliseconds; returns the timing.
    pub fn run(&mut self, max_ms: u64) -> FleetTiming {
        while !self.finished() && self.now_us < max_ms * 1000 {
            self.step_ms();
        }
        self.timing()
    }

    /// The timing so far: to the last reset request once every node asked for one.
    pub fn timing(&self) -> FleetTiming {
        let end_us = if self.boards.iter().all(|b| b.reset_at_us.is_some()) {
            self.boards
                .iter()
                .filter_map(|b| b.reset_at_us)
                .max()
                .unwrap_or(0)
        } else {
            self.now_us
        };
        let stats = self.can.stats();
        FleetTiming {
            elapsed_s: end_us as f64 * 1e-6,
            flash_s: self.boards.iter().map(|b| b.flash_us).max().unwrap_or(0) as f64 * 1e-6,
            bus_busy_s: stats.busy_ns as f64 * 1e-9,
            frames: stats.frames,
        }
    }

    /// The host's sessions, node `i + 1`'s at `i`.
    pub fn sessions(&self) -> &[HostUpdate] {
        &self.sessions
    }

    /// The boards' flashes, node `i + 1`'s at `i`.
    pub fn rigs(&self) -> impl Iterator<Item = &UpdateRig> {
        self.boards.iter().map(|b| &b.rig)
    }

    /// Boots every board (after the run: embassy-boot's swap of a marked update); each
    /// board's outcome and its swap's flash time, s. The boards swap at the same time.
    pub fn boot_all(&self) -> Vec<(BootOutcome, f64)> {
        self.boards
            .iter()
            .map(|b| {
                b.rig.flash.borrow_mut().take_busy_ns();
                let o = b.rig.boot();
                (o, b.rig.flash.borrow_mut().take_busy_ns() as f64 * 1e-9)
            })
            .collect()
    }
}
