//! Linux SocketCAN, classic CAN 2.0 and CAN FD, through the `socketcan` crate.
//!
//! The socket is opened in FD mode when the kernel and interface allow it, otherwise as a classic
//! socket (then FD frames are refused with [`TransportError::BadFrame`]). Extended (29-bit) ids,
//! remote frames and error frames are not part of the vlca protocol and are skipped on receive.

use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, CanFrame as ScFrame, CanSocket,
    EmbeddedFrame, Id, Socket, StandardId,
};
use vlca_protocol::CanFrame;

use super::{Transport, TransportError};

/// Converts a vlca frame into a SocketCAN frame (classic data frame or FD frame).
pub fn to_socketcan(frame: &CanFrame) -> Result<CanAnyFrame, String> {
    let id = StandardId::new(frame.id().raw()).ok_or("id does not fit in 11 bits")?;
    if frame.is_fd() {
        CanFdFrame::new(id, frame.data())
            .map(CanAnyFrame::Fd)
            .ok_or_else(|| format!("{} bytes is not a CAN FD length", frame.len()))
    } else {
        CanDataFrame::new(id, frame.data())
            .map(CanAnyFrame::Normal)
            .ok_or_else(|| format!("{} bytes is too long for classic CAN", frame.len()))
    }
}

/// Converts a received SocketCAN frame; `Ok(None)` for frames vlca ignores (remote, error,
/// extended id).
pub fn from_socketcan(frame: &CanAnyFrame) -> Result<Option<CanFrame>, String> {
    let (id, data, fd) = match frame {
        CanAnyFrame::Normal(f) => (f.id(), f.data(), false),
        CanAnyFrame::Fd(f) => (f.id(), f.data(), true),
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => return Ok(None),
    };
    let Id::Standard(sid) = id else {
        return Ok(None);
    };
    CanFrame::from_parts(sid.as_raw(), data, fd)
        .map(Some)
        .map_err(|e| e.to_string())
}

enum Sock {
    Fd(CanFdSocket),
    Classic(CanSocket),
}

/// An open SocketCAN interface.
pub struct SocketCanBus {
    spec: String,
    sock: Sock,
    /// The interface is configured for CAN FD ([`Transport::fd_setpoints`]).
    fd_bus: bool,
}

/// The MTU of a CAN interface configured for CAN FD (`CANFD_MTU`, linux/can.h); a classic one
/// has 16 (`CAN_MTU`).
const CANFD_MTU: u32 = 72;

/// Whether interface `iface` has the CAN FD MTU (read from sysfs; false when unreadable).
fn fd_configured(iface: &str) -> bool {
    std::fs::read_to_string(format!("/sys/class/net/{iface}/mtu"))
        .ok()
        .and_then(|s| s.trim().parse::<u32>().ok())
        == Some(CANFD_MTU)
}

impl SocketCanBus {
    /// Opens `iface` (for example `can0` or `vcan0`), in FD mode when possible, non-blocking.
    pub fn open(iface: &str) -> Result<Self, TransportError> {
        let spec = format!("socketcan:{iface}");
        let open_err = |e: std::io::Error| TransportError::Open {
            bus: spec.clone(),
            reason: if e.raw_os_error() == Some(libc_eafnosupport()) {
                format!("{e}: this kernel has no AF_CAN (SocketCAN) support")
            } else {
                e.to_string()
            },
        };
        let sock = match CanFdSocket::open(iface) {
            Ok(s) => Sock::Fd(s),
            Err(fd_err) => match CanSocket::open(iface) {
                Ok(s) => Sock::Classic(s),
                Err(_) => return Err(open_err(fd_err)),
            },
        };
        let nb = match &sock {
            Sock::Fd(s) => s.set_nonblocking(true),
            Sock::Classic(s) => s.set_nonblocking(true),
        };
        nb.map_err(open_err)?;
        let fd_bus = matches!(sock, Sock::Fd(_)) && fd_configured(iface);
        Ok(Self { spec, sock, fd_bus })
    }
}

/// `EAFNOSUPPORT` on Linux: the address family (AF_CAN) is not supported.
const fn libc_eafnosupport() -> i32 {
    97
}

fn would_block(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::WouldBlock
}

impl Transport for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let bad = |reason: String| TransportError::BadFrame {
            bus: self.spec.clone(),
            reason,
        };
        let any = to_socketcan(frame).map_err(bad)?;
        let res = match (&self.sock, any) {
            (Sock::Fd(s), f) => s.write_frame(&f),
            (Sock::Classic(s), CanAnyFrame::Normal(f)) => s.write_frame(&ScFrame::Data(f)),
            (Sock::Classic(_), _) => {
                return Err(bad("interface is not in CAN FD mode".to_string()));
            }
        };
        res.map_err(|e| TransportError::Send {
            bus: self.spec.clone(),
            reason: e.to_string(),
        })
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        loop {
            let any = match &self.sock {
                Sock::Fd(s) => s.read_frame(),
                Sock::Classic(s) => s.read_frame().map(|f| match f {
                    ScFrame::Data(d) => CanAnyFrame::Normal(d),
                    ScFrame::Remote(r) => CanAnyFrame::Remote(r),
                    ScFrame::Error(e) => CanAnyFrame::Error(e),
                }),
            };
            let any = match any {
                Ok(f) => f,
                Err(e) if would_block(&e) => return Ok(None),
                Err(e) => {
                    return Err(TransportError::Recv {
                        bus: self.spec.clone(),
                        reason: e.to_string(),
                    })
                }
            };
            match from_socketcan(&any) {
                Ok(Some(f)) => return Ok(Some(f)),
                Ok(None) => continue,
                Err(reason) => {
                    return Err(TransportError::BadFrame {
                        bus: self.spec.clone(),
                        reason,
                    })
                }
            }
        }
    }

    fn supports_fd(&self) -> bool {
        matches!(self.sock, Sock::Fd(_))
    }

    /// Only on an interface configured for CAN FD (`ip link set IFACE type can ... dbitrate
    /// ... fd on`, which makes its MTU 72): the bus is then FD, and so are its nodes. An FD
    /// socket on a classic interface (MTU 16) keeps to classic setpoints.
    fn fd_setpoints(&self) -> bool {
        self.fd_bus
    }

    fn describe(&self) -> String {
        self.spec.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::ExtendedId;

    #[test]
    fn classic_and_fd_frames_convert_both_ways() {
        for (data, fd) in [
            (&[][..], false),
            (&[1, 2, 3, 4, 5, 6, 7, 8][..], false),
            (&[7; 12][..], true),
            (&[0xAA; 64][..], true),
            (&[5; 3][..], true),
        ] {
            let f = CanFrame::from_parts(0x5A5, data, fd).unwrap();
            let sc = to_socketcan(&f).unwrap();
            assert_eq!(matches!(sc, CanAnyFrame::Fd(_)), fd);
            assert_eq!(from_socketcan(&sc).unwrap(), Some(f));
        }
    }

    #[test]
    fn ignores_extended_ids_and_remote_frames() {
        let ext = CanDataFrame::new(ExtendedId::new(0x1234_5678).unwrap(), &[1]).unwrap();
        assert_eq!(from_socketcan(&CanAnyFrame::Normal(ext)).unwrap(), None);
        let rtr = socketcan::CanRemoteFrame::new_remote(StandardId::new(1).unwrap(), 0).unwrap();
        assert_eq!(from_socketcan(&CanAnyFrame::Remote(rtr)).unwrap(), None);
    }

    #[test]
    fn runtime_loopback_or_skip() {
        // These machines have no AF_CAN; on one with `vcan0` this exercises the real socket.
        let mut a = match SocketCanBus::open("vcan0") {
            Ok(b) => b,
            Err(e) => {
                println!("SKIPPED socketcan runtime test: {e}");
                return;
            }
        };
        let mut b = SocketCanBus::open("vcan0").expect("second socket");
        let f = CanFrame::from_parts(0x10, &[1, 2], false).unwrap();
        a.send(&f).unwrap();
        let got = b.recv_timeout(std::time::Duration::from_secs(1)).unwrap();
        assert_eq!(got, Some(f));
    }
}
