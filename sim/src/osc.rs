//! The operational-space controller and its loop, from `vlca-leg` (re-exported so that
//! `vlca_sim::osc` paths keep working); [`crate::LegSim`] runs the loop on its bus.

pub use vlca_leg::osc::*;
pub use vlca_leg::osc_loop::*;
