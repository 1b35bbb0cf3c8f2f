//! The QEMU update demo's host side (docs/flashing.md, "The QEMU demo"): builds the bootloader
//! (`firmware/boards/qemu-bootloader`) and the updatable image (`firmware/boards/qemu-update`),
//! makes the two versions of the image, boots the bootloader with version 1 in ACTIVE, and
//! drives the update over the emulated UART with the hosts' one update algorithm
//! ([`vlca_protocol::update_host::HostUpdate`]), in lockstep with the image's force ticks.

use crate::qemu::{boards_dir, build_board, qemu_args, QemuError, QemuTarget};
use std::path::{Path, PathBuf};
use std::time::Instant as WallInstant;
use vlca_firmware::{CurrentSample, ForceSample, Instant};
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};
use vlca_link::{HostLine, TargetLine};
use vlca_protocol::update_host::HostPhase;
use vlca_protocol::{
    decode, encode, CanFrame, FwVersion, Message, NodeId, UpdateCommand, UpdateStatus,
};
use vlca_sim::update::Signer;

/// The partition map the bootloader and the image are linked for.
#[allow(dead_code)]
#[path = "../../../firmware/boards/qemu-partitions.rs"]
pub mod partitions;

/// The secret half of the emulator's test key (`firmware/boards/keys/qemu-test-key.pub`).
/// Published on purpose, so that the demo can sign its version 2: QEMU only, never a board's
/// key (a board's image is signed with its owner's key, `vlca image keygen`).
pub const TEST_KEY_SEED: [u8; 32] = *b"vlca qemu demo key: never board!";

/// The `Quit` code that makes the update image reset instead of exiting (its `RESET_CODE`).
pub const RESET_CODE: u8 = 0xFE;

/// The emulated node's id (`Config::default()`).
pub const NODE: u8 = 1;

/// Host frames per millisecond: about what CAN FD at 1 / 5 Mbit/s carries with 64-byte frames,
/// so that the emulated time of a transfer is that of a real bus.
pub const FRAMES_PER_MS: usize = 6;

/// Where the built images go (`VLCA_QEMU_TARGET_DIR` is the default image's).
fn target_dir(crate_name: &str) -> PathBuf {
    match std::env::var_os("VLCA_QEMU_UPDATE_TARGET_PREFIX") {
        Some(prefix) => PathBuf::from(format!("{}{crate_name}", prefix.to_string_lossy())),
        None => boards_dir().join(crate_name).join("target"),
    }
}

/// The two builds of the demo: the bootloader ELF and the image ELF (unsealed).
#[derive(Clone, Debug)]
pub struct Builds {
    /// `firmware/boards/qemu-bootloader`.
    pub bootloader: PathBuf,
    /// `firmware/boards/qemu-update`, linked for ACTIVE.
    pub image: PathBuf,
}

/// Builds the bootloader and the updatable image.
pub fn build() -> anyhow::Result<Builds> {
    let boot = build_board("qemu-bootloader", &target_dir("qemu-bootloader"))?;
    let image = build_board("qemu-update", &target_dir("qemu-update"))?;
    Ok(Builds {
        bootloader: boot.join("vlca-boot-qemu"),
        image: image.join("vlca-board-qemu-update"),
    })
}

/// One version of the image: the sealed ELF, and its flat bytes (what is loaded into ACTIVE, and
/// what the host sends) with their signature.
#[derive(Clone, Debug)]
pub struct Version {
    /// The header's version.
    pub version: [u8; 3],
    /// The sealed ELF.
    pub elf: Vec<u8>,
    /// The flat image, from the ACTIVE origin to its end, as the header's CRC covers it.
    pub flat: Vec<u8>,
    /// Ed25519 signature of `flat` with the test key.
    pub signature: [u8; 64],
}

/// The image `elf` with its header's version set to `version`, sealed and signed. Both versions
/// of the demo are one build: only the header differs, and the signature covers it.
pub fn make_version(elf: &[u8], version: [u8; 3]) -> anyhow::Result<Version> {
    let (origin, len) = partitions::ACTIVE;
    let mut elf = elf.to_vec();
    let at = vlca_image::elf::file_offset_of(&elf, origin + HEADER_OFFSET as u32)?
        .ok_or_else(|| anyhow::anyhow!("the image has no header at ACTIVE + {HEADER_OFFSET:#x}"))?;
    let slot = elf
        .get_mut(at..at + HEADER_LEN)
        .ok_or_else(|| anyhow::anyhow!("truncated ELF"))?;
    let mut header = Header::parse(slot).map_err(|e| anyhow::anyhow!("image header: {e}"))?;
    header.fw_version = version;
    slot.copy_from_slice(&header.to_bytes());
    // QEMU zeroes unwritten memory, so the gaps between sections read 0 in ACTIVE after the
    // loader wrote version 1; the flat image of version 2 carries the same fill.
    vlca_image::elf::seal_elf(&mut elf, origin, len, 0x00)?;
    let flat = vlca_image::elf::flat_image(&elf, origin, len, 0x00)?;
    let signature = Signer::from_seed(TEST_KEY_SEED).sign(&flat);
    Ok(Version {
        version,
        elf,
        flat,
        signature,
    })
}

/// A force sample of a healthy, idle actuator on a 48 V bus.
pub fn idle_force_sample() -> ForceSample {
    ForceSample {
        housing_temp_c: 25.0,
        motor_ntc_c: 25.0,
        bus_v: 48.0,
        ..ForceSample::default()
    }
}

/// A current sample of the idle bridge on a 48 V bus.
pub fn idle_current_sample() -> CurrentSample {
    CurrentSample {
        bus_v: 48.0,
        ..CurrentSample::default()
    }
}

/// What a force tick led to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tick {
    /// The tick ran.
    Done,
    /// The node asked for a reset: the image jumped to the bootloader and the next image has
    /// announced itself.
    Reset,
}

/// The emulated node behind its bootloader, driven in 1 ms force ticks.
pub struct Demo {
    /// The emulator.
    pub target: QemuTarget,
    /// Emulated time, µs (the host's clock, passed with every tick).
    pub now_us: u64,
    /// Every frame the node sent, with the time it was received.
    pub frames: Vec<(u64, Message)>,
    /// Emulated resets so far.
    pub resets: u32,
}

impl Demo {
    /// Boots the bootloader with the flat image `active` written into ACTIVE (QEMU's generic
    /// loader, as a probe writes the flash; an ELF would not do: its RAM segments overlap the
    /// bootloader's) and waits for the image's boot banner.
    pub fn boot(bootloader: &Path, active: &Path) -> Result<Self, QemuError> {
        let mut args = qemu_args(bootloader);
        args.push("-device".into());
        args.push(format!(
            "loader,file={},addr={:#x},force-raw=on",
            active.display(),
            partitions::ACTIVE.0
        ));
        let mut target = QemuTarget::spawn(args)?;
        target.expect_ack()?;
        Ok(Self {
            target,
            now_us: 0,
            frames: Vec::new(),
            resets: 0,
        })
    }

    fn record(&mut self, tx: Vec<CanFrame>) -> Vec<CanFrame> {
        for f in &tx {
            if let Ok((_, m)) = decode(f) {
                self.frames.push((self.now_us, m));
            }
        }
        tx
    }

    /// Hands `frame` to the node; returns the frames it answered with.
    pub fn frame(&mut self, frame: &CanFrame) -> Result<Vec<CanFrame>, QemuError> {
        let mut tx = Vec::new();
        self.target.frame(frame, &mut tx)?;
        Ok(self.record(tx))
    }

    /// Sends `msg` to the node; returns the frames it answered with.
    pub fn send(&mut self, msg: &Message) -> anyhow::Result<Vec<CanFrame>> {
        let to = NodeId::actuator(NODE).ok_or_else(|| anyhow::anyhow!("node id"))?;
        let f = encode(to, msg, false).map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
        Ok(self.frame(&f)?)
    }

    /// Advances the clock by 1 ms and runs a current tick with `current`, then a force tick
    /// with `force` (the image runs its update job after the force step); the frames the node
    /// sent come back in `tx`.
    pub fn tick_with(
        &mut self,
        current: &CurrentSample,
        force: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<Tick, QemuError> {
        self.now_us += 1000;
        let now = Instant::from_micros(self.now_us);
        let mut out = Vec::new();
        self.target.current(now, current, &mut out)?;
        self.target.send(&HostLine::Force(now, *force))?;
        let tick = loop {
            match self.target.recv()? {
                TargetLine::Frame(f) => out.push(f),
                TargetLine::ForceDone => break Tick::Done,
                // The reset marker; the rebooted image's banner follows.
                TargetLine::Ack => {
                    self.target.expect_ack()?;
                    self.resets += 1;
                    break Tick::Reset;
                }
                other => return Err(QemuError::Unexpected(other)),
            }
        };
        tx.extend(self.record(out));
        Ok(tick)
    }

    /// A tick of the idle actuator.
    pub fn tick(&mut self, tx: &mut Vec<CanFrame>) -> Result<Tick, QemuError> {
        self.tick_with(&idle_current_sample(), &idle_force_sample(), tx)
    }

    /// Resets the node as a power cycle would (the image's emulated reset) and waits for the
    /// next boot.
    pub fn reset(&mut self) -> Result<(), QemuError> {
        self.target.send(&HostLine::Quit(RESET_CODE))?;
        self.target.expect_ack()?;
        self.resets += 1;
        Ok(())
    }

    /// The version the node reports to a `VersionQuery`.
    pub fn version(&mut self) -> anyhow::Result<FwVersion> {
        let tx = self.send(&Message::VersionQuery)?;
        tx.iter()
            .find_map(|f| match decode(f) {
                Ok((_, Message::VersionReply { firmware, .. })) => Some(firmware),
                _ => None,
            })
            .ok_or_else(|| anyhow::anyhow!("no VersionReply"))
    }

    /// The `UpdateReport` statuses the node sent, in order.
    pub fn reports(&self) -> Vec<UpdateStatus> {
        self.frames
            .iter()
            .filter_map(|(_, m)| match m {
                Message::UpdateReport { status, .. } => Some(*status),
                _ => None,
            })
            .collect()
    }

    /// Sends `UpdateControl confirm` and runs ticks until the node reports the boot marked
    /// good (at most `max_ms`).
    pub fn confirm(&mut self, max_ms: u64) -> anyhow::Result<()> {
        let before = self.reports().len();
        self.send(&Message::UpdateControl(UpdateCommand::Confirm))?;
        for _ in 0..max_ms {
            let mut tx = Vec::new();
            if self.tick(&mut tx)? == Tick::Reset {
                anyhow::bail!("the node reset while confirming");
            }
            if self.reports()[before..].contains(&UpdateStatus::Ok) {
                return Ok(());
            }
        }
        anyhow::bail!(
            "no confirmation within {max_ms} ms: {:?}",
            &self.reports()[before..]
        )
    }

    /// Stops the emulator; returns what the bootloader and the images printed.
    pub fn quit(self) -> Result<String, QemuError> {
        self.target.quit()
    }
}

/// How an update went.
#[derive(Clone, Debug)]
pub struct UpdateRun {
    /// The host session's end.
    pub phase: HostPhase,
    /// Emulated time from the begin to the reset into the new image, s.
    pub emulated_s: f64,
    /// Wall time of the same, s.
    pub wall_s: f64,
    /// Frames the host sent.
    pub frames_sent: u64,
    /// Whether the node reset (into the bootloader) at the end.
    pub reset: bool,
}

/// Sends `image` to the node with [`HostUpdate`] in CAN FD blocks, [`FRAMES_PER_MS`] frames per
/// millisecond between the node's ticks, until the node marked it and reset (or `max_ms`).
pub fn update(demo: &mut Demo, image: &Version, max_ms: u64) -> anyhow::Result<UpdateRun> {
    let node = NodeId::actuator(NODE).ok_or_else(|| anyhow::anyhow!("node id"))?;
    let mut host = vlca_sim::update::host_update(node, &image.flat, &image.signature, true)
        .ok_or_else(|| anyhow::anyhow!("the image has no header"))?;
    let wall = WallInstant::now();
    let start_us = demo.now_us;
    host.start_at(start_us);
    let mut reset = false;
    while demo.now_us - start_us < max_ms * 1000 {
        let now_us = demo.now_us;
        for _ in 0..FRAMES_PER_MS {
            let Some(f) = host.poll(now_us) else { break };
            for answer in demo.frame(&f)? {
                host.on_frame(now_us, &answer);
            }
        }
        let mut tx = Vec::new();
        let tick = demo.tick(&mut tx)?;
        for f in &tx {
            host.on_frame(demo.now_us, f);
        }
        if tick == Tick::Reset {
            reset = true;
            break;
        }
        if matches!(host.phase(), HostPhase::Failed(_) | HostPhase::Silent) {
            break;
        }
    }
    Ok(UpdateRun {
        phase: host.phase(),
        emulated_s: (demo.now_us - start_us) as f64 * 1e-6,
        wall_s: wall.elapsed().as_secs_f64(),
        frames_sent: host.stats().frames_sent,
        reset,
    })
}

/// Runs ticks of the idle actuator for `ms` (or until a reset).
pub fn idle(demo: &mut Demo, ms: u64) -> Result<Tick, QemuError> {
    for _ in 0..ms {
        let mut tx = Vec::new();
        if demo.tick(&mut tx)? == Tick::Reset {
            return Ok(Tick::Reset);
        }
    }
    Ok(Tick::Done)
}

/// Writes `v`'s flat image to `dir/name.bin` and its sealed ELF (for a debugger's symbols) to
/// `dir/name.elf`; returns the flat image's path.
pub fn write_image(v: &Version, dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join(format!("{name}.elf")), &v.elf)?;
    let p = dir.join(format!("{name}.bin"));
    std::fs::write(&p, &v.flat)?;
    Ok(p)
}

/// The chip the demo's images are for.
pub const CHIP: ChipId = ChipId::Mps2An386;

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed public key is the test seed's: the image checks what the harness signs.
    #[test]
    fn the_test_key_pair_matches() {
        let public = include_bytes!("../../../firmware/boards/keys/qemu-test-key.pub");
        assert_eq!(&Signer::from_seed(TEST_KEY_SEED).public_key(), public);
        // Not the boards' key.
        let board = include_bytes!("../../../firmware/boards/keys/update-key.pub");
        assert_ne!(public, board);
    }
}
