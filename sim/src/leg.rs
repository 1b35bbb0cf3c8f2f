//! The two-DOF leg's model, from `vlca-leg` (re-exported so that `vlca_sim::leg` paths keep
//! working); [`crate::LegSim`] integrates it as the plant.

pub use vlca_leg::model::*;
