//! [`ActuatorSim`]: one actuator, its firmware node and the host on one CAN bus — the high-level
//! API the validation tests, the CLI and the Python bindings use.
//!
//! ```
//! use vlca_sim::{ActuatorSim, ActuatorSimConfig, Output};
//! let mut sim = ActuatorSim::new(ActuatorSimConfig {
//!     output: Output::Blocked,
//!     seed: 7,
//!     ..ActuatorSimConfig::default()
//! })
//! .unwrap();
//! sim.step_until(0.01);
//! assert!(sim.state().winding_c < 30.0);
//! while let Some(_frame) = sim.recv() {}
//! ```

use crate::actuator::{ActuatorParams, ActuatorPlant, ActuatorState, Output};
use crate::bringup::{BoardDraw, BringUp};
use crate::bus::{BusConfig, CanBus};
use crate::drivetrain::DrivetrainParams;
use crate::elastomer::{ElastomerParams, Material};
use crate::inverter::{BusParams, DcBus, InverterParams};
use crate::motor::MotorParams;
use crate::scheduler::{firmware_config, HostPort, NodeSlot, Rates, SimError};
use crate::sensors::SensorParams;
use crate::sensors::Snapshot;
use crate::spread::Spread;
use crate::thermal::{Cooling, ThermalParams};
use crate::world::{ControlCore, Plant, World, WorldSim};
use vlca_firmware::{Config, Node, PhaseDuties};

/// Which elastomer model the actuator carries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ElastomerChoice {
    /// The paper's identified linear model (k_r 5.5e6 N/m, b_r 2.0e4 N·s/m, `docs/paper.md` §1).
    PaperLinear,
    /// A material of the library as installed in the actuator (nonlinearity, relaxation, set).
    Installed(Material),
    /// Explicit parameters (e.g. the steel-spring SEA of `docs/paper.md` §3).
    Custom(ElastomerParams),
}

impl ElastomerChoice {
    /// The parameters.
    pub fn params(&self) -> ElastomerParams {
        match *self {
            ElastomerChoice::PaperLinear => ElastomerParams::paper_linear(),
            ElastomerChoice::Installed(m) => ElastomerParams::installed(m),
            ElastomerChoice::Custom(p) => p,
        }
    }

    /// The name of [`ElastomerChoice::PaperLinear`] wherever a material is chosen by name.
    pub const PAPER_NAME: &'static str = "paper";

    /// The elastomer named `name`: [`ElastomerChoice::PAPER_NAME`] (or its aliases
    /// `paper_linear`, `linear`) or a [`Material::from_name`] name.
    pub fn from_name(name: &str) -> Option<ElastomerChoice> {
        match name.to_ascii_lowercase().as_str() {
            Self::PAPER_NAME | "paper_linear" | "paper-linear" | "linear" => {
                Some(ElastomerChoice::PaperLinear)
            }
            _ => Material::from_name(name).map(ElastomerChoice::Installed),
        }
    }

    /// Every accepted canonical name, comma-separated (`paper`, then [`Material::names`]).
    pub fn names() -> String {
        format!("{}, {}", Self::PAPER_NAME, Material::names())
    }
}

/// Everything that defines one simulated actuator.
#[derive(Clone, Debug)]
pub struct ActuatorSimConfig {
    /// Output attachment (blocked, free mass). `Output::External` is reserved for the leg.
    pub output: Output,
    /// Elastomer.
    pub material: ElastomerChoice,
    /// Cooling and ambient.
    pub cooling: Cooling,
    /// Seed of every random stream (sensor noise, bus faults).
    pub seed: u64,
    /// CAN node id of the actuator (1 = ankle by the project's convention).
    pub node_id: u8,
    /// Loop rates.
    pub rates: Rates,
    /// Bus timing and faults.
    pub bus: BusConfig,
    /// Sensor models.
    pub sensors: SensorParams,
    /// Drivetrain.
    pub drivetrain: DrivetrainParams,
    /// Motor (default: `MotorParams::default()`, the paper's motor; `crate::plant_params`
    /// varies it).
    pub motor: MotorParams,
    /// Thermal network.
    pub thermal: ThermalParams,
    /// Bridge.
    pub inverter: InverterParams,
    /// DC bus and supply.
    pub power: BusParams,
    /// Firmware configuration; `None` = [`firmware_config`] of `node_id` and `rates`.
    pub firmware: Option<Config>,
    /// Seeded deviations of the plant's thermal network and current sense from `thermal` and
    /// `sensors`, drawn from `seed` ([`Spread::TYPICAL`] by default; [`Spread::IDEAL`] builds
    /// the nominal plant the firmware assumes).
    pub spread: Spread,
    /// Seed of the board's heartbeat instance nonce ([`crate::scheduler::sim_instance_id`]);
    /// `None` = `seed`, so that a run is reproducible. A process that serves the simulation on
    /// a shared bus gives [`crate::scheduler::process_instance_seed`]: the seed decides the
    /// physics, not the board's identity.
    pub instance_seed: Option<u64>,
    /// How the board comes out of the box ([`BringUp::Commissioned`] by default; a
    /// [`BringUp::Raw`] board must commission before it can enable).
    pub bring_up: BringUp,
    /// Which power-up of the board this is (0 = the first): a raw board keeps its direction,
    /// R, L and Hall placement across cycles, and its rotor stops at a new angle for each.
    pub power_cycle: u64,
}

impl ActuatorSimConfig {
    /// The thermal network and sensor parameters of this actuator: `thermal` and `sensors` with
    /// the deviations `spread` draws from `seed`.
    /// Each node id draws its own (the same as that node of a [`crate::leg_sim::LegSim`] with
    /// the same seed).
    pub fn drawn(&self) -> (ThermalParams, SensorParams) {
        let (t, mut s) = self
            .spread
            .apply(self.board_seed(), self.thermal, self.sensors);
        s.motor_reversed ^= self.board().encoder_reversed;
        (t, s)
    }

    /// The bring-up draw of this actuator ([`BringUp::draw`] of its own seed).
    pub fn board(&self) -> BoardDraw {
        self.bring_up
            .draw_cycle(self.board_seed(), self.power_cycle)
    }

    /// The plant's motor: `motor` with the bring-up's resistance and inductance.
    pub fn drawn_motor(&self) -> MotorParams {
        let b = self.board();
        MotorParams {
            r_phase_ohm: self.motor.r_phase_ohm * b.resistance_factor,
            l_phase_h: self.motor.l_phase_h * b.inductance_factor,
            ..self.motor
        }
    }

    /// The plant's elastomer: the material's parameters with the stiffness the spread draws
    /// from this actuator's seed and, in a world with hysteresis, the material's slip elements
    /// ([`Spread::elastomer`]).
    pub fn drawn_elastomer(&self) -> ElastomerParams {
        self.spread
            .elastomer(self.board_seed(), self.material.params())
    }

    fn board_seed(&self) -> u64 {
        self.seed ^ (u64::from(self.node_id) << 32)
    }
}

impl Default for ActuatorSimConfig {
    fn default() -> Self {
        Self {
            output: Output::Blocked,
            material: ElastomerChoice::PaperLinear,
            cooling: Cooling::on(),
            seed: 0,
            node_id: 1,
            rates: Rates::default(),
            bus: BusConfig::default(),
            sensors: SensorParams::default(),
            drivetrain: DrivetrainParams::default(),
            motor: MotorParams::default(),
            thermal: ThermalParams::default(),
            inverter: InverterParams::default(),
            power: BusParams::default(),
            firmware: None,
            spread: Spread::default(),
            instance_seed: None,
            bring_up: BringUp::default(),
            power_cycle: 0,
        }
    }
}

/// The world of one actuator: its plant (the full [`ActuatorPlant`] by default) and its own
/// DC supply.
#[derive(Clone, Debug)]
pub struct OneActuator<P = ActuatorPlant> {
    /// The plant.
    pub plant: P,
    /// Its DC bus and supply.
    pub power: DcBus,
}

impl<P: Plant> World for OneActuator<P> {
    fn snapshot(&mut self, _i: usize, _tick: u64) -> Snapshot {
        self.plant.snapshot(self.power.bus_v, None)
    }

    fn set_duties(&mut self, _i: usize, duties: PhaseDuties) {
        self.plant.set_duties(duties);
    }

    fn advance(&mut self, dt_s: f64, _tick: u64) {
        self.plant.step(dt_s, self.power.bus_v);
        self.power.step(dt_s, self.plant.bus_current_a());
    }
}

/// One actuator with its firmware node on a bus with the host.
pub type ActuatorSim = WorldSim<OneActuator>;

/// Checks `cfg` and builds the plant, its supply and the node's firmware configuration.
fn actuator_parts(cfg: &ActuatorSimConfig) -> Result<(ActuatorPlant, DcBus, Config), SimError> {
    cfg.rates.validate()?;
    match cfg.output {
        Output::FreeMass { mass_kg, .. } if !(mass_kg >= 1.0 && mass_kg.is_finite()) => {
            return Err(SimError::InvalidConfig(format!(
                "free output mass {mass_kg} kg: must be at least 1 kg"
            )))
        }
        Output::External => {
            return Err(SimError::InvalidConfig(
                "Output::External is driven by LegSim".into(),
            ))
        }
        _ => {}
    }
    let e = cfg.drawn_elastomer();
    if !(e.k0_n_per_m > 0.0 && e.k0_n_per_m.is_finite() && e.damping_ns_per_m >= 0.0) {
        return Err(SimError::InvalidConfig(
            "elastomer stiffness/damping".into(),
        ));
    }
    if !(cfg.power.supply_v > 0.0 && cfg.power.capacitance_f > 0.0) {
        return Err(SimError::InvalidConfig("bus supply/capacitance".into()));
    }
    let inverter = InverterParams {
        pwm_hz: f64::from(cfg.rates.current_hz),
        ..cfg.inverter
    };
    let params = ActuatorParams {
        inverter,
        drivetrain: cfg.drivetrain,
        motor: cfg.drawn_motor(),
        elastomer: e,
        thermal: cfg.drawn().0,
        output: cfg.output,
    };
    let mut fw = cfg
        .firmware
        .unwrap_or_else(|| firmware_config(cfg.node_id, cfg.rates));
    if cfg.firmware.is_none() {
        // The board data says whether the motor's thermistor is wired.
        fw.thermal.motor_ntc_fitted = cfg.sensors.motor_ntc.is_some();
    }
    let mut plant = ActuatorPlant::new(params, cfg.cooling);
    if cfg.bring_up == BringUp::Raw {
        plant.set_electrical_phase(cfg.board().electrical_phase_rad);
        // The board's own firmware configuration, unless the caller gives one (parameters
        // saved after a commissioning, say).
        if cfg.firmware.is_none() {
            fw = cfg.bring_up.shipped_firmware(fw, cfg.sensors.hall.present);
        }
    }
    Ok((plant, DcBus::new(cfg.power), fw))
}

impl ActuatorSim {
    /// Builds the simulation; a bad value gives [`SimError::InvalidConfig`].
    pub fn new(cfg: ActuatorSimConfig) -> Result<Self, SimError> {
        let (plant, power, fw) = actuator_parts(&cfg)?;
        let mut slot = NodeSlot::new(fw, cfg.drawn().1, cfg.seed, 1);
        if let Some(id_seed) = cfg.instance_seed {
            slot.node
                .set_instance_id(crate::scheduler::sim_instance_id(id_seed, 1));
        }
        Self::from_parts(
            OneActuator { plant, power },
            vec![slot],
            CanBus::new(cfg.bus, 2),
            HostPort::without_tap(),
            cfg.rates,
        )
    }
}

impl<P: Plant, C: ControlCore> WorldSim<OneActuator<P>, C> {
    /// One actuator of any plant with any control core, on the bus with the host: `cfg` gives
    /// the supply, the rates, the bus, the sensors and their seed (its plant fields, node id and
    /// firmware configuration are the caller's, in `plant` and `core`). The processor-in-the-loop
    /// harness runs the core in QEMU this way.
    pub fn with_core(cfg: &ActuatorSimConfig, plant: P, core: C) -> Result<Self, SimError> {
        if !(cfg.power.supply_v > 0.0 && cfg.power.capacitance_f > 0.0) {
            return Err(SimError::InvalidConfig("bus supply/capacitance".into()));
        }
        let slot = NodeSlot::with_core(core, cfg.drawn().1, cfg.seed, 1);
        Self::from_parts(
            OneActuator {
                plant,
                power: DcBus::new(cfg.power),
            },
            vec![slot],
            CanBus::new(cfg.bus, 2),
            HostPort::without_tap(),
            cfg.rates,
        )
    }

    /// The control core.
    pub fn node(&self) -> &C {
        &self.nodes[0].node
    }

    /// The control core, mutable (tests that reconfigure it directly).
    pub fn node_mut(&mut self) -> &mut C {
        &mut self.nodes[0].node
    }

    /// The node slot: the last samples the node saw, overflow counters.
    pub fn slot(&self) -> &NodeSlot<C> {
        &self.nodes[0]
    }

    /// The node's sensors (fault injection: encoder loss, deflection glitch).
    pub fn sensors_mut(&mut self) -> &mut crate::sensors::Sensors {
        &mut self.nodes[0].sensors
    }

    /// DC bus voltage, V.
    pub fn bus_voltage_v(&self) -> f64 {
        self.world.power.bus_v
    }

    /// The DC bus and supply (fault injection: sag, brake).
    pub fn power_mut(&mut self) -> &mut DcBus {
        &mut self.world.power
    }

    /// The plant (cooling changes, external force, initial conditions).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.world.plant
    }
}

impl<C: ControlCore> WorldSim<OneActuator, C> {
    /// True plant state.
    pub fn state(&self) -> ActuatorState {
        self.world.plant.state()
    }

    /// Drops a hammer on the screw end now (`docs/paper.md` §5): `mass_kg` at `speed_m_s`, contact
    /// stiffness `contact_n_per_m`; the load cell then reads the contact force and
    /// `state().ground_force_n` the force on the ground link.
    pub fn strike_hammer(&mut self, mass_kg: f64, speed_m_s: f64, contact_n_per_m: f64) {
        let plant = &mut self.world.plant;
        let x_m = plant.state().motor_pos_rad / plant.params.drivetrain.n_m_rad_per_m();
        plant.hammer = Some(crate::actuator::Hammer::strike(
            mass_kg,
            speed_m_s,
            contact_n_per_m,
            x_m,
        ));
    }

    /// Sets the external force on a free-mass output, N (push; a hammer is a short pulse).
    pub fn set_external_force_n(&mut self, f_n: f64) {
        self.world.plant.external_force_n = f_n;
    }
}

/// The world of N actuators, each with its own plant and supply (their nodes share one bus).
#[derive(Clone, Debug)]
pub struct ActuatorBank {
    /// The plants, in node-slot order.
    pub plants: Vec<ActuatorPlant>,
    /// Their supplies.
    pub power: Vec<DcBus>,
}

impl World for ActuatorBank {
    fn snapshot(&mut self, i: usize, _tick: u64) -> Snapshot {
        match (self.plants.get(i), self.power.get(i)) {
            (Some(p), Some(s)) => p.snapshot(s.bus_v, None),
            _ => Snapshot::default(),
        }
    }

    fn set_duties(&mut self, i: usize, duties: PhaseDuties) {
        if let Some(p) = self.plants.get_mut(i) {
            p.set_duties(duties);
        }
    }

    fn advance(&mut self, dt_s: f64, _tick: u64) {
        for (plant, power) in self.plants.iter_mut().zip(self.power.iter_mut()) {
            plant.step(dt_s, power.bus_v);
            power.step(dt_s, plant.bus_current_a());
        }
    }
}

/// N actuators, each with its own firmware node, plant and supply, on one shared CAN bus with
/// the host (bus-load studies, several actuators at 1 kHz, duplicate node ids).
pub type MultiActuatorSim = WorldSim<ActuatorBank>;

impl MultiActuatorSim {
    /// One actuator per entry of `node_ids` (ids may repeat, to test a misconfigured bus), all
    /// built from `cfg` (its `node_id` and `firmware` are replaced per actuator).
    pub fn new(cfg: ActuatorSimConfig, node_ids: &[u8]) -> Result<Self, SimError> {
        let instance_seed = cfg.instance_seed.unwrap_or(cfg.seed);
        Self::with_cores(cfg, node_ids, |fw, endpoint| {
            // One board per endpoint: its own instance nonce (no frame was sent yet).
            let mut node = Node::new(fw);
            node.set_instance_id(crate::scheduler::sim_instance_id(instance_seed, endpoint));
            Ok(node)
        })
    }
}

impl<C: ControlCore> WorldSim<ActuatorBank, C> {
    /// N actuators as [`MultiActuatorSim::new`] builds them, each with the core that
    /// `core(firmware configuration, bus endpoint)` makes (an updatable board's, say:
    /// [`crate::update::UpdatableNode`]).
    pub fn with_cores(
        cfg: ActuatorSimConfig,
        node_ids: &[u8],
        mut core: impl FnMut(Config, usize) -> Result<C, SimError>,
    ) -> Result<Self, SimError> {
        if node_ids.is_empty() || node_ids.len() > 15 {
            return Err(SimError::InvalidConfig(format!(
                "{} actuators: 1..=15 fit on one bus",
                node_ids.len()
            )));
        }
        let mut plants = Vec::with_capacity(node_ids.len());
        let mut power = Vec::with_capacity(node_ids.len());
        let mut nodes = Vec::with_capacity(node_ids.len());
        for (k, &id) in node_ids.iter().enumerate() {
            let one = ActuatorSimConfig {
                node_id: id,
                firmware: None,
                seed: cfg.seed.wrapping_add(k as u64),
                ..cfg.clone()
            };
            let (plant, supply, fw) = actuator_parts(&one)?;
            plants.push(plant);
            power.push(supply);
            // The sensors' noise seeded as for endpoint 1 (what the runs so far drew).
            let mut slot = NodeSlot::with_core(core(fw, k + 1)?, one.sensors, one.seed, 1);
            slot.endpoint = k + 1;
            nodes.push(slot);
        }
        Self::from_parts(
            ActuatorBank { plants, power },
            nodes,
            CanBus::new(cfg.bus, node_ids.len() + 1),
            HostPort::without_tap(),
            cfg.rates,
        )
    }

    /// The control core of actuator `i`.
    pub fn core(&self, i: usize) -> Option<&C> {
        self.nodes.get(i).map(|s| &s.node)
    }

    /// The control core of actuator `i`, mutable (a reset of an updatable board).
    pub fn core_mut(&mut self, i: usize) -> Option<&mut C> {
        self.nodes.get_mut(i).map(|s| &mut s.node)
    }

    /// The current simulated time as the firmware's clock.
    pub fn now(&self) -> vlca_firmware::Instant {
        self.clock.now()
    }

    /// Number of actuators.
    pub fn len(&self) -> usize {
        self.world.plants.len()
    }

    /// True when there is no actuator (never: `new` refuses it).
    pub fn is_empty(&self) -> bool {
        self.world.plants.is_empty()
    }

    /// True state of actuator `i`.
    pub fn state(&self, i: usize) -> Option<ActuatorState> {
        self.world.plants.get(i).map(ActuatorPlant::state)
    }
}

impl MultiActuatorSim {
    /// Node `i`.
    pub fn node(&self, i: usize) -> Option<&Node> {
        self.nodes.get(i).map(|s| &s.node)
    }
}
