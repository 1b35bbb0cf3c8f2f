//! # vlca-firmware
//!
//! The actuator's control core: `no_std`, no heap, no unsafe, f32 throughout, no chip or HAL
//! dependency. The same code runs on the STM32G4 boards, on the emulated Cortex-M4 (QEMU) and
//! inside `vlca-sim`.
//!
//! - [`foc`]: field-oriented current control (Clarke/Park, d/q PI, decoupling, SVM, offsets);
//! - [`force`]: the paper's PD_f, PD_m, PID_m and PD_m + DOB force controllers;
//! - [`sensing`]: elastomer force from two deflection sensors, stiffness calibration, creep
//!   compensation, the load-cell cross-check;
//! - [`thermal`]: the two-node winding observer, derating and time-to-derate;
//! - [`commission`]: measuring R, L, the encoder's direction and the electrical offset;
//! - [`safety`]: the CiA 402-style state machine, the command watchdog and the fault checks;
//! - [`modes`]: joint position, motor position, joint impedance and the moment-arm map;
//! - [`node`]: the [`Node`] that ties them to CAN frames; the driver seam is in [`io`];
//! - `update` (feature `update`): firmware update over the bus (the session, its checks, the
//!   trial boot's self-check) over a board's update partition.
//!
//! ```
//! use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
//! let mut node = Node::new(Config::default());
//! let duties = node.current_step(Instant::from_micros(50), &CurrentSample { bus_v: 48.0, ..Default::default() });
//! assert!(!duties.enabled); // a fresh node is disabled: the bridge stays open
//! node.force_step(Instant::from_micros(1000), &ForceSample { bus_v: 48.0, housing_temp_c: 25.0, ..Default::default() });
//! while let Some(_frame) = node.poll_tx() {}
//! ```
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::panic
)]
// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::indexing_slicing,
        clippy::panic
    )
)]

pub mod commission;
pub mod config;
pub mod fastmath;
pub mod filter;
pub mod foc;
pub mod force;
pub mod io;
pub mod modes;
pub mod node;
pub mod safety;
pub mod sensing;
pub mod thermal;
#[cfg(feature = "update")]
pub mod update;

pub use config::Config;
pub use io::{CurrentSample, ForceSample, Instant, PhaseDuties};
pub use node::{instance_id_from_uid, Node};
