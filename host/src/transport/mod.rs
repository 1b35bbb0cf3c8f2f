//! The one seam between the host tools and a CAN bus: the [`Transport`] trait and its three
//! implementations, chosen by a [`BusSpec`] such as `iceoryx2:leg`, `socketcan:can0` or
//! `python-can:pcan:PCAN_USBBUS1`.
//!
//! Every transport moves raw [`vlca_protocol::CanFrame`]s; message encoding stays in
//! `vlca-protocol`. A transport never returns the frames it sent itself (like a SocketCAN socket
//! without `CAN_RAW_RECV_OWN_MSGS`, or python-can's default `receive_own_messages=False`).

pub mod iceoryx;
#[cfg(feature = "python")]
pub mod python_can;
pub mod socketcan;

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use vlca_protocol::CanFrame;

/// Default bus name of `vlca sim` (the virtual bus every command uses unless told otherwise).
pub const DEFAULT_BUS_NAME: &str = "vlca";

/// How long [`Transport::recv_timeout`]'s default implementation busy-polls before it starts to
/// sleep between polls.
///
/// Measured on the project's 2-core VMs: a busy poll of the iceoryx2 bus answers in about 2 us
/// p99, a sleep-and-wake costs about 80 us, so the first 200 us of a wait spin (docs/host.md).
pub const SPIN_BEFORE_SLEEP: Duration = Duration::from_micros(200);

/// Sleep between polls once the spin phase of a wait is over.
pub const POLL_SLEEP: Duration = Duration::from_micros(50);

/// The sender of a frame whose transport cannot name its sender (see [`Transport::try_recv_from`]).
pub const UNKNOWN_ORIGIN: u64 = 0;

/// The sender of a frame that came on the virtual bus's emergency lane
/// ([`iceoryx::send_on_estop_lane`]).
pub const ESTOP_LANE_ORIGIN: u64 = u64::MAX;

/// Errors of every transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The `--bus` text could not be parsed.
    #[error("bad bus spec `{spec}`: {reason} (expected iceoryx2:NAME, socketcan:IFACE or python-can:INTERFACE:CHANNEL)")]
    BadSpec {
        /// What was given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The bus could not be opened (no such interface, no AF_CAN, no python-can, ...).
    #[error("cannot open bus {bus}: {reason}")]
    Open {
        /// The bus spec.
        bus: String,
        /// Why not.
        reason: String,
    },
    /// Sending failed.
    #[error("send on {bus} failed: {reason}")]
    Send {
        /// The bus spec.
        bus: String,
        /// Why not.
        reason: String,
    },
    /// Receiving failed.
    #[error("receive on {bus} failed: {reason}")]
    Recv {
        /// The bus spec.
        bus: String,
        /// Why not.
        reason: String,
    },
    /// A frame does not fit this bus (an FD frame on a classic bus, a bad id or length).
    #[error("frame not valid on {bus}: {reason}")]
    BadFrame {
        /// The bus spec.
        bus: String,
        /// Why not.
        reason: String,
    },
    /// The transport was built without support for this kind of bus.
    #[error("bus kind `{0}` is not compiled in (enable the cargo feature `python`)")]
    NotCompiled(&'static str),
}

/// A CAN bus as seen by the host: send and receive raw frames.
///
/// Implementations must never block in [`Transport::try_recv`], and must return only frames sent
/// by other participants.
pub trait Transport: Send {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;

    /// Returns the next received frame, or `None` at once when there is none.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError>;

    /// Waits up to `timeout` for a frame: spins for [`SPIN_BEFORE_SLEEP`], then polls every
    /// [`POLL_SLEEP`]. Returns `None` on timeout.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let start = Instant::now();
        loop {
            if let Some(f) = self.try_recv()? {
                return Ok(Some(f));
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Ok(None);
            }
            if waited < SPIN_BEFORE_SLEEP {
                std::hint::spin_loop();
            } else {
                std::thread::sleep(POLL_SLEEP.min(timeout - waited));
            }
        }
    }

    /// Like [`Transport::try_recv`], with the sending participant: what the serve loop needs to
    /// arbitrate between senders the way a CAN wire does (each station's frames in its own
    /// order, stations by identifier). Transports that cannot tell senders apart return
    /// [`UNKNOWN_ORIGIN`] (their frames already went through a real bus's arbitration), and
    /// frames from the emergency lane carry [`ESTOP_LANE_ORIGIN`].
    fn try_recv_from(&mut self) -> Result<Option<(u64, CanFrame)>, TransportError> {
        Ok(self.try_recv()?.map(|f| (UNKNOWN_ORIGIN, f)))
    }

    /// True when the transport can carry CAN FD frames (up to 64 data bytes).
    fn supports_fd(&self) -> bool;

    /// True when the bus runs CAN FD, so that every node on it takes FD frames: then a
    /// [`crate::session::Session`] sends the setpoints' CAN FD forms, with their sequence
    /// counter (docs/protocol.md, "End-to-end protection"). Stricter than
    /// [`Transport::supports_fd`]: an FD-capable adapter on a bus of classic-only nodes (the
    /// boards' FDCAN runs classic CAN) must keep to classic frames. Default: false.
    fn fd_setpoints(&self) -> bool {
        false
    }

    /// Frames the transport knows it lost (for example a full receive buffer); 0 when it cannot
    /// tell.
    fn lost_frames(&self) -> u64 {
        0
    }

    /// The bus spec this transport was opened with, for messages.
    fn describe(&self) -> String;

    /// When the frame the last [`Transport::try_recv`] returned arrived, for a transport that
    /// receives on a thread of its own ([`crate::multibus::ThreadedBus`]): the receipt stamp,
    /// not the later moment the frame was taken. `None` (the default): it arrived just now.
    fn rx_stamp(&self) -> Option<Instant> {
        None
    }
}

/// Which bus to open, parsed from `--bus`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSpec {
    /// The iceoryx2 shared-memory bus `NAME` (what `vlca sim` serves).
    Iceoryx2 {
        /// Bus name.
        name: String,
    },
    /// A Linux SocketCAN interface such as `can0`.
    SocketCan {
        /// Interface name.
        iface: String,
    },
    /// A python-can bus: `interface` as python-can names it (`pcan`, `virtual`, `slcan`, ...)
    /// and its `channel`.
    PythonCan {
        /// python-can interface name.
        interface: String,
        /// Channel (for `slcan` a serial port, for `virtual` any name).
        channel: String,
    },
}

impl Default for BusSpec {
    fn default() -> Self {
        BusSpec::Iceoryx2 {
            name: DEFAULT_BUS_NAME.to_string(),
        }
    }
}

impl fmt::Display for BusSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusSpec::Iceoryx2 { name } => write!(f, "iceoryx2:{name}"),
            BusSpec::SocketCan { iface } => write!(f, "socketcan:{iface}"),
            BusSpec::PythonCan { interface, channel } => {
                write!(f, "python-can:{interface}:{channel}")
            }
        }
    }
}

impl FromStr for BusSpec {
    type Err = TransportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason: &str| TransportError::BadSpec {
            spec: s.to_string(),
            reason: reason.to_string(),
        };
        let (kind, rest) = s.split_once(':').ok_or_else(|| bad("missing `:`"))?;
        if rest.is_empty() {
            return Err(bad("empty name after `:`"));
        }
        match kind {
            "iceoryx2" => {
                if !rest
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
                {
                    return Err(bad("bus name may hold only letters, digits, `_`, `-`, `.`"));
                }
                Ok(BusSpec::Iceoryx2 {
                    name: rest.to_string(),
                })
            }
            "socketcan" => Ok(BusSpec::SocketCan {
                iface: rest.to_string(),
            }),
            "python-can" => {
                let (interface, channel) = rest
                    .split_once(':')
                    .ok_or_else(|| bad("python-can needs INTERFACE:CHANNEL"))?;
                if interface.is_empty() || channel.is_empty() {
                    return Err(bad("python-can needs INTERFACE:CHANNEL"));
                }
                Ok(BusSpec::PythonCan {
                    interface: interface.to_string(),
                    channel: channel.to_string(),
                })
            }
            other => Err(bad(&format!("unknown bus kind `{other}`"))),
        }
    }
}

/// Opens the bus named by `spec` to serve simulated nodes on it: on the virtual bus this also
/// listens on the emergency lane, which an emergency stop reaches even when every participant
/// slot of the bus is taken ([`iceoryx::send_on_estop_lane`]).
pub fn open_serving(spec: &BusSpec) -> Result<Box<dyn Transport>, TransportError> {
    match spec {
        BusSpec::Iceoryx2 { name } => Ok(Box::new(iceoryx::IceoryxBus::open_serving(name)?)),
        other => open(other),
    }
}

/// Opens the bus named by `spec`.
pub fn open(spec: &BusSpec) -> Result<Box<dyn Transport>, TransportError> {
    match spec {
        BusSpec::Iceoryx2 { name } => Ok(Box::new(iceoryx::IceoryxBus::open(name)?)),
        BusSpec::SocketCan { iface } => Ok(Box::new(socketcan::SocketCanBus::open(iface)?)),
        #[cfg(feature = "python")]
        BusSpec::PythonCan { interface, channel } => Ok(Box::new(python_can::PythonCanBus::open(
            interface, channel,
        )?)),
        #[cfg(not(feature = "python"))]
        BusSpec::PythonCan { .. } => Err(TransportError::NotCompiled("python-can")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind() {
        assert_eq!(
            "iceoryx2:leg".parse::<BusSpec>().unwrap(),
            BusSpec::Iceoryx2 { name: "leg".into() }
        );
        assert_eq!(
            "socketcan:can0".parse::<BusSpec>().unwrap(),
            BusSpec::SocketCan {
                iface: "can0".into()
            }
        );
        assert_eq!(
            "python-can:slcan:/dev/ttyACM0".parse::<BusSpec>().unwrap(),
            BusSpec::PythonCan {
                interface: "slcan".into(),
                channel: "/dev/ttyACM0".into()
            }
        );
        for s in ["iceoryx2:leg", "socketcan:can0", "python-can:virtual:x"] {
            assert_eq!(s.parse::<BusSpec>().unwrap().to_string(), s);
        }
    }

    #[test]
    fn rejects_bad_specs() {
        for s in [
            "",
            "leg",
            "iceoryx2:",
            "iceoryx2:a/b",
            "python-can:virtual",
            "python-can::x",
            "usb:1",
        ] {
            let e = s.parse::<BusSpec>().unwrap_err();
            assert!(matches!(e, TransportError::BadSpec { .. }), "{s}: {e}");
        }
    }
}
