//! Boots the QEMU image and talks to it over the emulated UART (a TCP socket on the host).
//!
//! QEMU runs with `-icount shift=0`: the virtual clock advances exactly one nanosecond per
//! executed instruction, independent of the host's speed, which is what makes the in-emulator
//! instruction counts exact. The closed-loop results do not depend on it: the host owns time and
//! passes it in every tick, so the run is deterministic however fast the emulator goes.

use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant as WallInstant};
use vlca_firmware::{CurrentSample, ForceSample, Instant, PhaseDuties};
use vlca_link::{HostLine, TargetLine};
use vlca_protocol::CanFrame;

/// Errors talking to the emulator.
#[derive(Debug, thiserror::Error)]
pub enum QemuError {
    /// `qemu-system-arm` could not be started.
    #[error("cannot start qemu-system-arm (install the Debian package qemu-system-arm): {0}")]
    Spawn(std::io::Error),
    /// The UART socket did not come up.
    #[error("cannot connect to the emulated UART on port {port}: {source}")]
    Connect {
        /// TCP port.
        port: u16,
        /// Last connection error.
        source: std::io::Error,
    },
    /// Socket I/O failed (the emulator exited?).
    #[error("UART I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The target sent a line that does not decode.
    #[error("bad line from target {line:?}: {error}")]
    BadLine {
        /// The raw line.
        line: String,
        /// Why.
        error: vlca_link::WireError,
    },
    /// The target answered with something other than what the lockstep expects.
    #[error("unexpected answer from target: {0:?}")]
    Unexpected(TargetLine),
    /// The emulator exited with a failure.
    #[error("qemu exited with {0}")]
    Exit(std::process::ExitStatus),
    /// The link cannot report a fault the board's drivers detect (such as CAN bus-off).
    #[error("the UART link cannot report {0:?} to the emulated node")]
    Unsupported(vlca_protocol::FaultCode),
}

/// The `qemu-system-arm` arguments for an image (without `-serial`).
pub fn qemu_args(elf: &Path) -> Vec<String> {
    [
        "-machine",
        "mps2-an386",
        "-cpu",
        "cortex-m4",
        "-nographic",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0",
        "-kernel",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(std::iter::once(elf.display().to_string()))
    .collect()
}

/// A running emulator with its UART connected.
pub struct QemuTarget {
    child: Child,
    reader: BufReader<TcpStream>,
    writer: BufWriter<TcpStream>,
    line: Vec<u8>,
    /// Lines exchanged, for throughput reports.
    pub lines: u64,
}

impl QemuTarget {
    /// Boots `elf` and connects to its UART.
    pub fn boot(elf: &Path) -> Result<Self, QemuError> {
        let mut t = Self::spawn(qemu_args(elf))?;
        t.send(&HostLine::Open)?;
        t.expect_ack()?;
        Ok(t)
    }

    /// Starts `qemu-system-arm` with `args` (all but `-serial`) and connects to its UART.
    pub fn spawn(args: Vec<String>) -> Result<Self, QemuError> {
        let port = {
            let l = TcpListener::bind("127.0.0.1:0")?;
            l.local_addr()?.port()
        };
        let child = Command::new("qemu-system-arm")
            .args(args)
            .arg("-serial")
            .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(QemuError::Spawn)?;
        let mut child = child;
        let start = WallInstant::now();
        let stream = loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => break s,
                Err(e) => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(QemuError::Exit(status));
                    }
                    if start.elapsed() > Duration::from_secs(20) {
                        let _ = child.kill();
                        return Err(QemuError::Connect { port, source: e });
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        };
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(Duration::from_secs(30)))?;
        let reader = BufReader::new(stream.try_clone()?);
        let writer = BufWriter::new(stream);
        Ok(Self {
            child,
            reader,
            writer,
            line: Vec::with_capacity(vlca_link::MAX_LINE),
            lines: 0,
        })
    }

    /// Sends one line.
    pub fn send(&mut self, line: &HostLine) -> Result<(), QemuError> {
        self.writer
            .write_all(vlca_link::encode_host(line).as_bytes())?;
        self.writer.flush()?;
        self.lines += 1;
        Ok(())
    }

    /// Receives one line (blocking, up to the socket's 30 s timeout).
    pub fn recv(&mut self) -> Result<TargetLine, QemuError> {
        self.line.clear();
        loop {
            let buf = self.reader.fill_buf()?;
            if buf.is_empty() {
                return Err(QemuError::Io(std::io::ErrorKind::UnexpectedEof.into()));
            }
            let stop = buf.iter().position(|&b| b == b'\r' || b == 0x07);
            match stop {
                Some(i) => {
                    let is_bell = buf.get(i) == Some(&0x07);
                    self.line.extend_from_slice(buf.get(..i).unwrap_or(&[]));
                    if is_bell {
                        self.line.push(0x07);
                    }
                    self.reader.consume(i + 1);
                    break;
                }
                None => {
                    let n = buf.len();
                    self.line.extend_from_slice(buf);
                    self.reader.consume(n);
                }
            }
        }
        self.lines += 1;
        vlca_link::decode_target(&self.line).map_err(|error| QemuError::BadLine {
            line: String::from_utf8_lossy(&self.line).into_owned(),
            error,
        })
    }

    /// Receives one line, which must be an SLCAN acknowledgement.
    pub fn expect_ack(&mut self) -> Result<(), QemuError> {
        match self.recv()? {
            TargetLine::Ack => Ok(()),
            other => Err(QemuError::Unexpected(other)),
        }
    }

    /// Runs one current-loop step in the emulator.
    pub fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, QemuError> {
        self.send(&HostLine::Current(now, *sample))?;
        loop {
            match self.recv()? {
                TargetLine::Frame(f) => tx.push(f),
                TargetLine::Duties(d) => return Ok(d),
                other => return Err(QemuError::Unexpected(other)),
            }
        }
    }

    /// Runs one force-loop step in the emulator.
    pub fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), QemuError> {
        self.send(&HostLine::Force(now, *sample))?;
        loop {
            match self.recv()? {
                TargetLine::Frame(f) => tx.push(f),
                TargetLine::ForceDone => return Ok(()),
                other => return Err(QemuError::Unexpected(other)),
            }
        }
    }

    /// Hands a frame to the emulated node.
    pub fn frame(&mut self, frame: &CanFrame, tx: &mut Vec<CanFrame>) -> Result<(), QemuError> {
        self.send(&HostLine::Frame(*frame))?;
        self.expect_ack()?;
        // The frames the node queued follow the `z`; a version query marks their end.
        self.send(&HostLine::Version)?;
        loop {
            match self.recv()? {
                TargetLine::Frame(f) => tx.push(f),
                TargetLine::Ack => return Ok(()),
                other => return Err(QemuError::Unexpected(other)),
            }
        }
    }

    /// Times `n` steps of `kind` (0 current, 1 force, 2 the empty loop) in SysTick ticks,
    /// together with the calibration block of [`CALIBRATION_INSTRUCTIONS`] and the longest
    /// single call of `kind` since boot (for kind 2, the timing of an empty call).
    pub fn bench(&mut self, kind: u8, n: u16) -> Result<(u32, u32, u32), QemuError> {
        self.send(&HostLine::Bench { kind, n })?;
        match self.recv()? {
            TargetLine::Bench {
                steps,
                calibration,
                worst,
            } => Ok((steps, calibration, worst)),
            other => Err(QemuError::Unexpected(other)),
        }
    }

    /// Asks the image to exit and waits for QEMU; returns what the image printed (semihosting).
    pub fn quit(mut self) -> Result<String, QemuError> {
        self.send(&HostLine::Quit(0))?;
        self.wait_exit()
    }

    /// Waits for QEMU to exit; returns what the images printed (semihosting).
    pub fn wait_exit(mut self) -> Result<String, QemuError> {
        let status = self.child.wait()?;
        let mut out = String::new();
        if let Some(mut o) = self.child.stdout.take() {
            o.read_to_string(&mut out)?;
        }
        if status.success() {
            Ok(out)
        } else {
            Err(QemuError::Exit(status))
        }
    }
}

impl Drop for QemuTarget {
    fn drop(&mut self) {
        // Only reached on error paths or after `quit` (then the child has exited already).
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Instructions executed by the image's calibration block (see `firmware/boards/qemu`).
pub const CALIBRATION_INSTRUCTIONS: u32 = 1 + 1000 * 102;

/// Where `firmware/boards/build-all.sh` (and [`build_image`]) leave the sealed QEMU image.
pub fn default_image() -> PathBuf {
    boards_dir().join("qemu/vlca-board-qemu.elf")
}

/// `firmware/boards/` (this crate sits at `tests/pil`).
pub fn boards_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../firmware/boards")
}

/// The `--config` value that `firmware/boards/build-all.sh` passes too: it remaps the checkout
/// and the cargo home out of the images' source paths, so that an image's size depends only on
/// its sources, and the two builds share one set of fingerprints.
pub fn remap_config() -> anyhow::Result<String> {
    let root = boards_dir().join("../..").canonicalize()?;
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .ok_or_else(|| anyhow::anyhow!("neither CARGO_HOME nor HOME is set"))?;
    Ok(format!(
        "target.thumbv7em-none-eabihf.rustflags=[\"--remap-path-prefix={}=.\", \"--remap-path-prefix={}=/cargo\"]",
        root.display(),
        cargo_home.display()
    ))
}

/// Builds the QEMU image (`cargo build --release` in its own workspace, with its own target
/// directory), seals a copy and returns the copy's path.
pub fn build_image() -> anyhow::Result<PathBuf> {
    let target_dir = std::env::var_os("VLCA_QEMU_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| boards_dir().join("qemu/target"));
    let built = build_board("qemu", &target_dir)?.join("vlca-board-qemu");
    let mut elf = std::fs::read(&built)?;
    let map = vlca_image::ChipId::Mps2An386.memory_map();
    vlca_image::elf::seal_elf(&mut elf, map.flash_origin, map.flash_len, map.fill)
        .map_err(|e| anyhow::anyhow!("sealing {}: {e}", built.display()))?;
    let out = default_image();
    std::fs::write(&out, elf)?;
    Ok(out)
}

/// Builds the board crate `firmware/boards/<crate_name>` (`cargo build --release` in its own
/// workspace, in `target_dir`) and returns the directory that holds its release binaries.
pub fn build_board(crate_name: &str, target_dir: &Path) -> anyhow::Result<PathBuf> {
    let crate_dir = boards_dir().join(crate_name);
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(&crate_dir)
        .args(["build", "--release", "--config", &remap_config()?])
        .env("CARGO_TARGET_DIR", target_dir)
        // The outer cargo's settings must not leak into the inner, different-target build.
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .status()?;
    anyhow::ensure!(
        status.success(),
        "building firmware/boards/{crate_name} failed"
    );
    Ok(target_dir.join("thumbv7em-none-eabihf/release"))
}
