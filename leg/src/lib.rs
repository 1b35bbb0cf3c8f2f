//! # vlca-leg
//!
//! The two-DOF leg testbed as math, without a simulator or a transport: what both sides of
//! the bus need.
//!
//! - [`model`]: kinematics (hip position, Jacobian and its derivative, inverse kinematics),
//!   rigid-body dynamics (A, b, g, forward dynamics, RK4), the actuator linkages (length and
//!   moment arm) and the end stops. `vlca-sim` integrates it as the leg plant.
//! - [`osc`]: the operational-space control law and the hip trajectories.
//! - [`osc_loop`]: the one OSC loop, from reported joint states to screw-force setpoints, with
//!   its velocity filtering and reference lag matching. `vlca-sim`'s `LegSim` and `vlca demo`
//!   both run it.
//! - [`motor_traj`]: hip trajectories for the nodes' motor-position mode, with the inverse
//!   dynamics' current feed-forward.
//!
//! std and f64 (host side); the only dependency is nalgebra.
//!
//! ```
//! use nalgebra::Vector2;
//! use vlca_leg::model::{LegModel, LegParams, UP_DOWN_CENTER_M};
//!
//! let leg = LegModel::new(LegParams::default());
//! let hip = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
//! let q = leg.ik(hip).expect("reachable");
//! assert!((leg.hip(q) - hip).norm() < 1e-12);
//! ```

pub mod model;
pub mod motor_traj;
pub mod osc;
pub mod osc_loop;

pub use model::{LegModel, LegParams, Linkage};
pub use osc::{HipRef, Osc, OscGains, Trajectory};
pub use osc_loop::{OscCommand, OscLoop, OscLoopState};
