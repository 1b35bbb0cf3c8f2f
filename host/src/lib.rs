//! # vlca-host
//!
//! The host side of vlca: what the `vlca` command-line tool is made of.
//!
//! - [`transport`]: the [`transport::Transport`] trait over raw CAN frames, with the iceoryx2
//!   virtual bus (what `vlca sim` serves), SocketCAN and python-can (embedded CPython).
//! - [`client`]: requests and answers (parameters, scan, node management), telemetry assembly.
//! - [`record`]: MCAP recording with one JSON-Schema channel per message type, and reading.
//! - [`multibus`]: one I/O thread per bus and one paced cycle across the buses of a map.
//! - [`robot`]: the bus map (`--bus NAME=SPEC`, `BUS/NODE`) and the robot file naming joints.
//! - `bridge` (feature `zenoh`): the nodes in ROS 2 through Zenoh, in rmw_zenoh's wire format.
//! - [`error`]: [`error::HostError`] and the exit codes of `vlca`.
#![deny(unsafe_code)]

// `vlca bridge zenoh` (docs/ros2.md): feature `zenoh`.
#[cfg(feature = "zenoh")]
pub mod bridge;
pub mod client;
pub mod error;
pub mod flash;
// The live Foxglove view (`--foxglove ADDR`): feature `foxglove`.
#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod image_sign;
pub mod multibus;
pub mod record;
pub mod robot;
pub mod transport;
pub mod update;

pub use error::{HostError, Result};
pub mod plot;
// Needs the simulator: feature `sim`.
#[cfg(feature = "sim")]
pub mod serve;
pub mod session;
pub mod sysid;
pub mod waveform;
