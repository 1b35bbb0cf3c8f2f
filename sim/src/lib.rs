//! # vlca-sim
//!
//! The deterministic world the firmware core runs against: a std library, f64 throughout,
//! fixed-step and seeded, so the same seed gives bit-identical runs.
//!
//! - Plant: [`motor`] (dq-frame BLDC), [`inverter`] (bridge and DC bus), [`drivetrain`] (belt and
//!   ball screw), [`elastomer`] (material library), [`thermal`] (winding/housing/coolant),
//!   [`sensors`] (seeded noise, resolution, latency), [`actuator`] (the assembled VLCA).
//! - [`testbed`]: the paper's virtual material testbed (linearity, relaxation, compression set,
//!   frequency response).
//! - [`leg`], [`osc`]: the two-DOF leg's model and the host's operational-space controller,
//!   re-exported from `vlca-leg`; [`LegSim`] integrates the model as the plant and runs the
//!   controller's loop on the simulated bus.
//! - [`bus`]: a CAN bus with arbitration, bit timing, load accounting and fault injection.
//! - [`flash`]: an STM32G4 flash with page-erase and double-word program times that can lose
//!   power at any write; [`update`]: firmware update in the loop (host session, embassy-boot's
//!   bootloader over that flash, the node's update logic).
//! - [`scheduler`]: calls each `vlca_firmware::Node` as its interrupts would; [`world`]: the one
//!   generic simulation ([`WorldSim`]) over a world (plants, supply, leg, bus) and a control
//!   core. High-level entry points: [`ActuatorSim`], [`MultiActuatorSim`] and [`LegSim`].
//!
//! Models, equations, parameters and their sources are in `docs/sim.md`.
//!
//! ```
//! use nalgebra::Vector2;
//! use vlca_leg::osc::{OscGains, Trajectory};
//! use vlca_sim::{LegSim, LegSimConfig};
//!
//! // The leg with 10 kg, the host OSC loop holding the hip, both firmware nodes enabled.
//! let mut leg = LegSim::new(LegSimConfig { payload_kg: 10.0, seed: 1, ..LegSimConfig::default() })?;
//! let hold = leg.osc_for(Trajectory::Hold(Vector2::new(0.0, 0.62)), OscGains::tracking());
//! leg.set_host_osc(Some(hold));
//! leg.enable_nodes()?;
//! leg.step_until(0.05);
//! assert!(leg.state().hip_m[1] > 0.5);
//! while let Some(_telemetry) = leg.recv() {}
//! # Ok::<(), vlca_sim::SimError>(())
//! ```

pub mod actuator;
pub mod actuator_sim;
pub mod bringup;
pub mod bus;
pub mod drivetrain;
pub mod elastomer;
pub mod flash;
pub mod inverter;
pub mod leg;
pub mod leg_sim;
pub mod motor;
pub mod osc;
pub mod plant_params;
pub mod rng;
pub mod scheduler;
pub mod sensors;
pub mod spread;
pub mod testbed;
pub mod thermal;
pub mod update;
pub mod world;

pub use actuator::{ActuatorParams, ActuatorPlant, ActuatorState, Output};
pub use actuator_sim::{
    ActuatorBank, ActuatorSim, ActuatorSimConfig, ElastomerChoice, MultiActuatorSim, OneActuator,
};
pub use bringup::BringUp;
pub use bus::{BusConfig, CanBus, ErrorState};
pub use elastomer::{ElastomerParams, Material};
pub use leg_sim::{HostOsc, LegSim, LegSimConfig, LegState, LegWorld, ANKLE_NODE_ID, KNEE_NODE_ID};
pub use plant_params::{PlantParam, PLANT_PARAMS};
pub use scheduler::{Pacer, Rates, SimError, Simulation};
pub use thermal::Cooling;
pub use world::{Clock, ControlCore, Plant, World, WorldSim};
