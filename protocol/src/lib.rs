//! # vlca-protocol
//!
//! The CAN protocol of vlca, shared byte for byte by the firmware core (`vlca-firmware`), the
//! simulator (`vlca-sim`) and the host tools (`vlca-host`). `no_std`, no heap, no unsafe.
//!
//! - [`frame`]: raw classic/FD frames and validated 11-bit ids.
//! - [`fault`]: the one [`FaultCode`] enumeration with stable numbers.
//! - [`types`]: [`NodeId`], [`NodeState`], [`ControlMode`], [`ForceController`], ...
//! - [`message`]: the [`Message`] representation and the [`encode`] / [`decode`] entry points.
//! - [`param`]: typed parameter ids ([`ParamId`]) with ranges and the write check.
//! - [`scale`]: fixed-point scaling constants (SI units per count) of every field.
//! - [`table`]: the message table, one entry per message (kind, schema row, field constants,
//!   the [`Message`] variant, how it writes and reads its fields, golden bytes).
//! - [`schema`]: the protocol definition as data (drives the codec, the DBC, the docs and
//!   [`PROTOCOL_HASH`]).
//! - [`update`]: the firmware-update messages' enumerations ([`UpdateStatus`] and others)
//!   and the transfer's constants.
//! - [`e2e`]: the sequence counter of the setpoints' CAN FD forms (the receiver's verdict,
//!   the conversion between classic and FD forms).
//! - [`busload`]: worst-case frame lengths with bit stuffing, classic and CAN FD.
//! - [`fnv`]: the FNV-1a hash behind [`PROTOCOL_HASH`] (and the firmware's instance nonce).
//!
//! The wire layout is documented in `docs/protocol.md`.
//!
//! ```
//! use vlca_protocol::{decode, encode, Message, NodeId, NmtCommand};
//! let ankle = NodeId::actuator(1).unwrap();
//! let frame = encode(ankle, &Message::Nmt(NmtCommand::Enable), false).unwrap();
//! assert_eq!((frame.id().raw(), frame.data()), (0x021, &[1u8][..]));
//! assert_eq!(decode(&frame), Ok((ankle, Message::Nmt(NmtCommand::Enable))));
//! ```
#![no_std]
#![forbid(unsafe_code)]

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod busload;
pub mod e2e;
pub mod fault;
pub mod fnv;
pub mod frame;
#[cfg(any(test, feature = "std"))]
pub mod gen;
pub mod message;
pub mod param;
pub mod scale;
pub mod schema;
pub mod table;
pub mod types;
pub mod update;
#[cfg(feature = "std")]
pub mod update_host;
#[cfg(feature = "std")]
pub mod update_share;
mod version;

pub use fault::FaultCode;
pub use frame::{CanFrame, CanId, FrameError};
pub use message::{
    decode, encode, group_slot_from_si, group_slot_to_si, DecodeError, EncodeError, Message,
    Telemetry, TelemetrySlot, TelemetrySnapshot, TELEMETRY_SLOT_COUNT,
};
pub use param::{ParamId, ParamInfo, WhileEnabled, PARAMS, PARAM_ACK_SAVE_ID, PARAM_SAVE_KEY};
pub use schema::{MessageKind, PROTOCOL_HASH};
pub use types::{
    CommissionStep, ControlMode, ForceController, FwVersion, NmtCommand, NodeId, NodeState,
    NodeStatus, ParamStatus,
};
pub use update::{UpdateCommand, UpdatePhase, UpdateStatus};
