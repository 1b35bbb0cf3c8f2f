//! # vlca-link
//!
//! The processor-in-the-loop line protocol between a host and the QEMU target: SLCAN (LAWICEL)
//! for CAN frames, plus three lockstep lines of our own for sensor samples and duties. The QEMU
//! image (`firmware/boards/qemu`) serves it on the emulated UART; the harness `vlca-pil`
//! (`tests/pil`) drives it. One crate, so both ends always agree on the bytes.
//!
//! Every line ends in `\r`. Hex digits are upper case on output and either case on input.
//! Floats travel as their IEEE-754 bits, so samples and duties cross bit-exact.
//!
//! The two tick lines from the host carry their payload as raw little-endian bytes of a fixed
//! length ([`raw_len`]) instead of hex: the emulated CMSDK UART has no receive FIFO, so every
//! received byte costs a round trip through QEMU's main loop, and host-to-target bytes are
//! what limits the lockstep rate. Halving them doubles the speed of a PIL run. A reader that
//! sees `j` or `k` at the start of a line takes the next [`raw_len`] bytes verbatim, then
//! expects the `\r`.
//!
//! | direction | line | meaning |
//! |---|---|---|
//! | host → target | `O`, `L`, `C`, `S<n>`, `V`, `F` | SLCAN open / listen / close / bit rate / version / status |
//! | host → target | `t<id:3><dlc:1><data>` | classic frame into `Node::handle_frame` |
//! | host → target | `d<id:3><dlc:1><data>` | CAN FD frame into `Node::handle_frame` |
//! | host → target | `j` + 26 raw bytes: `t:u48 ia ib ic bus:f32 counts:i32` | current-loop tick |
//! | host → target | `k` + 35 raw bytes: `t:u48 counts:i32 idx:u8 abs quad joint:i32 load temp bus:f32` | force-loop tick |
//! | host → target | `b<kind:1><n:4>` | bench: `n` steps of kind 0 (current) or 1 (force) |
//! | host → target | `q<code:2>` | quit QEMU (semihosting exit; 0 is success) |
//! | target → host | `t...` / `d...` | a frame from `Node::poll_tx` |
//! | target → host | `J<a><b><c><en:1>` | duties of the current tick (after its frames); `en` 0 open, 1 switching, 2 the active short |
//! | target → host | `K` | the force tick is done (after its frames) |
//! | target → host | `B<ticks:8><cal:8>` | bench: SysTick ticks for the steps and for the calibration loop |
//! | target → host | `z` / `\r` / `\x07` | SLCAN transmit ack / ok / error |
//!
//! The lockstep letters (`j k b q J K B`) are ones python-can's `slcan` reader ignores (it only
//! parses `t T r R x`), so a python-can client can share the line.
//!
//! `no_std`, no heap, and no panics: every decode returns a [`WireError`].
//!
//! ```
//! use vlca_link::{decode_host, encode_host, HostLine};
//! let line = encode_host(&HostLine::Bitrate(8));
//! assert_eq!(line.as_bytes(), b"S8\r");
//! let text = line.as_bytes().strip_suffix(b"\r").unwrap_or(&[]);
//! assert_eq!(decode_host(text), Ok(HostLine::Bitrate(8)));
//! ```
#![no_std]
#![forbid(unsafe_code)]

use vlca_firmware::{CurrentSample, ForceSample, Instant, PhaseDuties};
use vlca_protocol::CanFrame;

/// Longest line either side writes, including the terminating `\r`.
pub const MAX_LINE: usize = 160;

/// A line the host sends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HostLine {
    /// SLCAN `O` or `L`: open the channel.
    Open,
    /// SLCAN `C`: close the channel.
    Close,
    /// SLCAN `S<n>` bit-rate code; accepted and ignored (the emulated bus has no bit time).
    Bitrate(u8),
    /// SLCAN `V`: version query.
    Version,
    /// SLCAN `F`: status flags query.
    Status,
    /// A frame for the node.
    Frame(CanFrame),
    /// Current-loop tick.
    Current(Instant, CurrentSample),
    /// Force-loop tick.
    Force(Instant, ForceSample),
    /// Bench request: `n` steps of `kind` (0 current, 1 force).
    Bench {
        /// 0 for `current_step`, 1 for `force_step`.
        kind: u8,
        /// Steps to time.
        n: u16,
    },
    /// Stop the emulator with this exit code.
    Quit(u8),
}

/// A line the target sends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetLine {
    /// A frame from the node.
    Frame(CanFrame),
    /// Duties of a current tick.
    Duties(PhaseDuties),
    /// A force tick is done.
    ForceDone,
    /// Bench result: SysTick ticks for the steps and for the calibration loop.
    Bench {
        /// Ticks spent in the timed steps (loop included).
        steps: u32,
        /// Ticks spent in the calibration loop.
        calibration: u32,
        /// The longest single call of this kind since boot, ticks, timing included (for the
        /// empty kind: the timing of an empty call, to subtract).
        worst: u32,
    },
    /// SLCAN acknowledgement (`z`, `\r`, version or status answers).
    Ack,
    /// SLCAN error (`\x07`).
    Error,
}

/// Why a line could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireError {
    /// Empty line.
    Empty,
    /// Unknown first letter.
    UnknownCommand(u8),
    /// Wrong number of characters for the command.
    BadLength,
    /// A character that is not a hex digit.
    BadHex,
    /// The frame id or length is invalid.
    BadFrame,
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WireError::Empty => write!(f, "empty line"),
            WireError::UnknownCommand(c) => write!(f, "unknown command byte {c:#04x}"),
            WireError::BadLength => write!(f, "wrong line length"),
            WireError::BadHex => write!(f, "bad hex digit"),
            WireError::BadFrame => write!(f, "invalid CAN frame"),
        }
    }
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Raw payload bytes that follow the command letter of a binary tick line, `None` for the
/// text lines.
pub const fn raw_len(command: u8) -> Option<usize> {
    match command {
        b'j' => Some(RAW_CURRENT),
        b'k' => Some(RAW_FORCE),
        _ => None,
    }
}

const RAW_CURRENT: usize = 6 + 5 * 4;
const RAW_FORCE: usize = 6 + 4 + 1 + 4 + 3 * 4 + 3 * 4;

fn le_u32(s: &[u8], at: usize) -> Result<u32, WireError> {
    let b = s.get(at..at + 4).ok_or(WireError::BadLength)?;
    Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn le_u48(s: &[u8], at: usize) -> Result<u64, WireError> {
    let b = s.get(at..at + 6).ok_or(WireError::BadLength)?;
    let mut v = [0u8; 8];
    v[..6].copy_from_slice(b);
    Ok(u64::from_le_bytes(v))
}

fn hex_val(c: u8) -> Result<u32, WireError> {
    match c {
        b'0'..=b'9' => Ok((c - b'0') as u32),
        b'a'..=b'f' => Ok((c - b'a' + 10) as u32),
        b'A'..=b'F' => Ok((c - b'A' + 10) as u32),
        _ => Err(WireError::BadHex),
    }
}

fn hex_n(s: &[u8], at: usize, n: usize) -> Result<u64, WireError> {
    let digits = s.get(at..at + n).ok_or(WireError::BadLength)?;
    let mut v = 0u64;
    for &c in digits {
        v = (v << 4) | hex_val(c)? as u64;
    }
    Ok(v)
}

fn f32_at(s: &[u8], at: usize) -> Result<f32, WireError> {
    Ok(f32::from_bits(hex_n(s, at, 8)? as u32))
}

/// A bounded line writer; writes past the end are dropped and reported by [`LineBuf::ok`].
pub struct LineBuf {
    buf: [u8; MAX_LINE],
    len: usize,
    overflow: bool,
}

impl Default for LineBuf {
    fn default() -> Self {
        Self::new()
    }
}

impl LineBuf {
    /// An empty line.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            overflow: false,
        }
    }

    fn byte(&mut self, b: u8) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = b;
                self.len += 1;
            }
            None => self.overflow = true,
        }
    }

    fn hex(&mut self, v: u64, digits: usize) {
        for i in (0..digits).rev() {
            let nibble = ((v >> (4 * i)) & 0xF) as usize;
            self.byte(HEX.get(nibble).copied().unwrap_or(b'0'));
        }
    }

    fn f32(&mut self, v: f32) {
        self.hex(v.to_bits() as u64, 8);
    }

    fn raw(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.byte(b);
        }
    }

    fn raw_u48(&mut self, v: u64) {
        let b = v.to_le_bytes();
        self.raw(b.get(..6).unwrap_or(&[]));
    }

    /// The bytes written, `\r` included.
    pub fn as_bytes(&self) -> &[u8] {
        self.buf.get(..self.len).unwrap_or(&[])
    }

    /// False if anything was dropped.
    pub const fn ok(&self) -> bool {
        !self.overflow
    }
}

/// The SLCAN DLC digit for a payload length (FD lengths map onto 9..=15).
fn dlc_code(len: usize) -> u8 {
    match len {
        0..=8 => len as u8,
        9..=12 => 9,
        13..=16 => 10,
        17..=20 => 11,
        21..=24 => 12,
        25..=32 => 13,
        33..=48 => 14,
        _ => 15,
    }
}

fn encode_frame(out: &mut LineBuf, frame: &CanFrame) {
    out.byte(if frame.is_fd() { b'd' } else { b't' });
    out.hex(frame.id().raw() as u64, 3);
    out.byte(
        HEX.get(dlc_code(frame.len()) as usize)
            .copied()
            .unwrap_or(b'0'),
    );
    for &b in frame.data() {
        out.hex(b as u64, 2);
    }
}

fn decode_frame(s: &[u8], fd: bool) -> Result<CanFrame, WireError> {
    let id = hex_n(s, 1, 3)? as u16;
    let code = hex_n(s, 4, 1)? as usize;
    let len = if fd {
        vlca_protocol::frame::FD_LENGTHS
            .get(code)
            .copied()
            .ok_or(WireError::BadFrame)?
    } else if code <= 8 {
        code
    } else {
        return Err(WireError::BadFrame);
    };
    if s.len() != 5 + 2 * len {
        return Err(WireError::BadLength);
    }
    let mut data = [0u8; vlca_protocol::frame::MAX_FD_LEN];
    for (i, slot) in data.iter_mut().take(len).enumerate() {
        *slot = hex_n(s, 5 + 2 * i, 2)? as u8;
    }
    CanFrame::from_parts(id, data.get(..len).unwrap_or(&[]), fd).map_err(|_| WireError::BadFrame)
}

/// Encodes a host line (with its `\r`).
pub fn encode_host(line: &HostLine) -> LineBuf {
    let mut out = LineBuf::new();
    match line {
        HostLine::Open => out.byte(b'O'),
        HostLine::Close => out.byte(b'C'),
        HostLine::Bitrate(n) => {
            out.byte(b'S');
            out.hex(*n as u64, 1);
        }
        HostLine::Version => out.byte(b'V'),
        HostLine::Status => out.byte(b'F'),
        HostLine::Frame(f) => encode_frame(&mut out, f),
        HostLine::Current(now, s) => {
            out.byte(b'j');
            out.raw_u48(now.micros);
            out.raw(&s.i_a_a.to_le_bytes());
            out.raw(&s.i_b_a.to_le_bytes());
            out.raw(&s.i_c_a.to_le_bytes());
            out.raw(&s.bus_v.to_le_bytes());
            out.raw(&s.motor_counts.to_le_bytes());
        }
        HostLine::Force(now, s) => {
            out.byte(b'k');
            out.raw_u48(now.micros);
            out.raw(&s.motor_counts.to_le_bytes());
            // The index count: a presence byte, then the count (0 without one).
            out.byte(s.motor_index_counts.is_some() as u8);
            out.raw(&s.motor_index_counts.unwrap_or(0).to_le_bytes());
            out.raw(&s.deflection_abs_counts.to_le_bytes());
            out.raw(&s.deflection_quad_counts.to_le_bytes());
            out.raw(&s.joint_abs_counts.to_le_bytes());
            out.raw(&s.load_cell_n.to_le_bytes());
            out.raw(&s.housing_temp_c.to_le_bytes());
            out.raw(&s.bus_v.to_le_bytes());
        }
        HostLine::Bench { kind, n } => {
            out.byte(b'b');
            out.hex(*kind as u64, 1);
            out.hex(*n as u64, 4);
        }
        HostLine::Quit(code) => {
            out.byte(b'q');
            out.hex(*code as u64, 2);
        }
    }
    out.byte(b'\r');
    out
}

/// Decodes a host line (without its `\r`).
pub fn decode_host(s: &[u8]) -> Result<HostLine, WireError> {
    let first = *s.first().ok_or(WireError::Empty)?;
    let exact = |n: usize| {
        if s.len() == n {
            Ok(())
        } else {
            Err(WireError::BadLength)
        }
    };
    match first {
        b'O' | b'L' => exact(1).map(|_| HostLine::Open),
        b'C' => exact(1).map(|_| HostLine::Close),
        b'S' => {
            exact(2)?;
            Ok(HostLine::Bitrate(hex_n(s, 1, 1)? as u8))
        }
        b'V' => exact(1).map(|_| HostLine::Version),
        b'F' => exact(1).map(|_| HostLine::Status),
        b't' => decode_frame(s, false).map(HostLine::Frame),
        b'd' => decode_frame(s, true).map(HostLine::Frame),
        b'j' => {
            exact(1 + RAW_CURRENT)?;
            let f = |at| le_u32(s, at).map(f32::from_bits);
            Ok(HostLine::Current(
                Instant::from_micros(le_u48(s, 1)?),
                CurrentSample {
                    i_a_a: f(7)?,
                    i_b_a: f(11)?,
                    i_c_a: f(15)?,
                    bus_v: f(19)?,
                    motor_counts: le_u32(s, 23)? as i32,
                    // The link carries no Halls: the processor-in-the-loop boards read none.
                    hall: 0,
                },
            ))
        }
        b'k' => {
            exact(1 + RAW_FORCE)?;
            let f = |at| le_u32(s, at).map(f32::from_bits);
            let i = |at| le_u32(s, at).map(|v| v as i32);
            Ok(HostLine::Force(
                Instant::from_micros(le_u48(s, 1)?),
                ForceSample {
                    motor_counts: i(7)?,
                    motor_index_counts: match s.get(11).copied().unwrap_or(0) {
                        0 => None,
                        _ => Some(i(12)?),
                    },
                    deflection_abs_counts: i(16)?,
                    deflection_quad_counts: i(20)?,
                    joint_abs_counts: i(24)?,
                    load_cell_n: f(28)?,
                    housing_temp_c: f(32)?,
                    bus_v: f(36)?,
                    // The link's force line has no thermistor field (its boards have none, their
                    // Config says not fitted): the default, so that a line round-trips.
                    motor_ntc_c: 0.0,
                },
            ))
        }
        b'b' => {
            exact(6)?;
            Ok(HostLine::Bench {
                kind: hex_n(s, 1, 1)? as u8,
                n: hex_n(s, 2, 4)? as u16,
            })
        }
        b'q' => {
            exact(3)?;
            Ok(HostLine::Quit(hex_n(s, 1, 2)? as u8))
        }
        other => Err(WireError::UnknownCommand(other)),
    }
}

/// Encodes a target line (with its `\r`).
pub fn encode_target(line: &TargetLine) -> LineBuf {
    let mut out = LineBuf::new();
    match line {
        TargetLine::Frame(f) => encode_frame(&mut out, f),
        TargetLine::Duties(d) => {
            out.byte(b'J');
            out.f32(d.a);
            out.f32(d.b);
            out.f32(d.c);
            // 0 open, 1 switching, 2 the active short (all low sides on).
            out.byte(match (d.enabled, d.active_short) {
                (_, true) => b'2',
                (true, false) => b'1',
                (false, false) => b'0',
            });
        }
        TargetLine::ForceDone => out.byte(b'K'),
        TargetLine::Bench {
            steps,
            calibration,
            worst,
        } => {
            out.byte(b'B');
            out.hex(*steps as u64, 8);
            out.hex(*calibration as u64, 8);
            out.hex(*worst as u64, 8);
        }
        TargetLine::Ack => {}
        TargetLine::Error => {
            out.byte(0x07);
            return out;
        }
    }
    out.byte(b'\r');
    out
}

/// Decodes a target line (without its terminator; `\x07` alone is an error line).
pub fn decode_target(s: &[u8]) -> Result<TargetLine, WireError> {
    let Some(&first) = s.first() else {
        return Ok(TargetLine::Ack);
    };
    let exact = |n: usize| {
        if s.len() == n {
            Ok(())
        } else {
            Err(WireError::BadLength)
        }
    };
    match first {
        b't' => decode_frame(s, false).map(TargetLine::Frame),
        b'd' => decode_frame(s, true).map(TargetLine::Frame),
        b'J' => {
            exact(1 + 3 * 8 + 1)?;
            Ok(TargetLine::Duties(PhaseDuties {
                a: f32_at(s, 1)?,
                b: f32_at(s, 9)?,
                c: f32_at(s, 17)?,
                enabled: hex_n(s, 25, 1)? != 0,
                active_short: hex_n(s, 25, 1)? == 2,
            }))
        }
        b'K' => exact(1).map(|_| TargetLine::ForceDone),
        b'B' => {
            exact(25)?;
            Ok(TargetLine::Bench {
                steps: hex_n(s, 1, 8)? as u32,
                calibration: hex_n(s, 9, 8)? as u32,
                worst: hex_n(s, 17, 8)? as u32,
            })
        }
        b'z' | b'Z' | b'V' | b'F' => Ok(TargetLine::Ack),
        0x07 => Ok(TargetLine::Error),
        other => Err(WireError::UnknownCommand(other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strip(l: &LineBuf) -> &[u8] {
        let b = l.as_bytes();
        b.get(..b.len() - 1).unwrap_or(&[])
    }

    #[test]
    fn host_lines_round_trip_bit_exact() {
        let frame = CanFrame::from_parts(0x123, &[1, 2, 0xFE], false).unwrap();
        let fd = CanFrame::from_parts(0x7FF, &[7; 12], true).unwrap();
        let lines = [
            HostLine::Open,
            HostLine::Close,
            HostLine::Bitrate(8),
            HostLine::Version,
            HostLine::Status,
            HostLine::Frame(frame),
            HostLine::Frame(fd),
            HostLine::Current(
                Instant::from_micros(0x0000_BEEF_CAFE),
                CurrentSample {
                    i_a_a: -1.5e-7,
                    i_b_a: f32::MIN_POSITIVE / 2.0, // a subnormal crosses unchanged
                    i_c_a: 13.25,
                    bus_v: 48.0,
                    motor_counts: -123_456,
                    hall: 0,
                },
            ),
            HostLine::Force(
                Instant::from_micros(1_000),
                ForceSample {
                    motor_counts: i32::MIN,
                    motor_index_counts: Some(-2047),
                    deflection_abs_counts: -2000,
                    deflection_quad_counts: 13, // 0x0D = '\r' inside a raw payload
                    joint_abs_counts: 16383,
                    load_cell_n: 860.5,
                    housing_temp_c: 25.0,
                    bus_v: 47.9,
                    motor_ntc_c: 0.0,
                },
            ),
            HostLine::Bench { kind: 1, n: 800 },
            HostLine::Quit(0),
        ];
        for line in lines {
            let enc = encode_host(&line);
            assert!(enc.ok());
            assert_eq!(enc.as_bytes().last(), Some(&b'\r'));
            if let Some(n) = raw_len(enc.as_bytes()[0]) {
                assert_eq!(enc.as_bytes().len(), 1 + n + 1);
            }
            let dec = decode_host(strip(&enc)).unwrap();
            match (line, dec) {
                (HostLine::Current(t, a), HostLine::Current(u, b)) => {
                    assert_eq!(t, u);
                    assert_eq!(a.i_b_a.to_bits(), b.i_b_a.to_bits());
                    assert_eq!(a, b);
                }
                (a, b) => assert_eq!(a, b),
            }
        }
    }

    #[test]
    fn target_lines_round_trip() {
        let lines = [
            TargetLine::Frame(CanFrame::from_parts(0x0A1, &[9; 8], false).unwrap()),
            TargetLine::Duties(PhaseDuties {
                a: 0.5,
                b: 0.25,
                c: 1.0,
                enabled: true,
                active_short: false,
            }),
            TargetLine::Duties(PhaseDuties::ACTIVE_SHORT),
            TargetLine::ForceDone,
            TargetLine::Bench {
                steps: 123,
                calibration: 2550,
                worst: 17,
            },
        ];
        for line in lines {
            let enc = encode_target(&line);
            assert_eq!(decode_target(strip(&enc)), Ok(line));
        }
        assert_eq!(decode_target(b""), Ok(TargetLine::Ack));
        assert_eq!(decode_target(b"z"), Ok(TargetLine::Ack));
    }

    #[test]
    fn python_can_style_frames_decode() {
        // What python-can's slcan interface writes for a classic frame.
        assert_eq!(
            decode_host(b"t1232AABB"),
            Ok(HostLine::Frame(
                CanFrame::from_parts(0x123, &[0xAA, 0xBB], false).unwrap()
            ))
        );
        assert_eq!(decode_host(b"t12329AABB"), Err(WireError::BadLength));
        assert_eq!(decode_host(b"t1239"), Err(WireError::BadFrame));
        assert_eq!(decode_host(b"tXYZ0"), Err(WireError::BadHex));
        assert_eq!(decode_host(b""), Err(WireError::Empty));
        assert!(matches!(
            decode_host(b"?"),
            Err(WireError::UnknownCommand(b'?'))
        ));
    }

    #[test]
    fn garbage_never_panics() {
        let mut x: u32 = 0x9E37_79B9;
        let mut buf = [0u8; MAX_LINE];
        for _ in 0..2000 {
            for b in buf.iter_mut() {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                *b = b"tdjkbqOCSVFJKBz0123456789ABCDEF"[(x as usize) % 31];
            }
            let n = (x as usize) % MAX_LINE;
            let _ = decode_host(&buf[..n]);
            let _ = decode_target(&buf[..n]);
        }
    }
}
