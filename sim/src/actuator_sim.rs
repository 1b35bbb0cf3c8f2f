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
use crate::bus::{BusConfig, BusStats, CanBus, Delivery};
use crate::drivetrain::DrivetrainParams;
use crate::elastomer::{ElastomerParams, Material};
use crate::inverter::{BusParams, DcBus, InverterParams};
use crate::scheduler::{
    deliver_bus, firmware_config, host_side, HostPort, NodeSlot, Rates, SimError,
};
use crate::sensors::SensorParams;
use crate::thermal::{Cooling, ThermalParams};
use vlca_firmware::{Config, Instant, Node};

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
    /// Thermal network.
    pub thermal: ThermalParams,
    /// Bridge.
    pub inverter: InverterParams,
    /// DC bus and supply.
    pub power: BusParams,
    /// Firmware configuration; `None` = [`firmware_config`] of `node_id` and `rates`.
    pub firmware: Option<Config>,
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
            thermal: ThermalParams::default(),
            inverter: InverterParams::default(),
            power: BusParams::default(),
            firmware: None,
        }
    }
}

/// One actuator with its firmware node on a bus with the host.
#[derive(Clone, Debug)]
pub struct ActuatorSim {
    plant: ActuatorPlant,
    power: DcBus,
    nodes: Vec<NodeSlot>,
    bus: CanBus,
    host: HostPort,
    rates: Rates,
    tick: u64,
    tick_ns: u64,
    dt_s: f64,
    force_div: u64,
    scratch: Vec<Delivery>,
}

impl ActuatorSim {
    /// Builds the simulation; a bad value gives [`SimError::InvalidConfig`].
    pub fn new(cfg: ActuatorSimConfig) -> Result<Self, SimError> {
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
        let e = cfg.material.params();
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
            elastomer: e,
            thermal: cfg.thermal,
            output: cfg.output,
            ..ActuatorParams::default()
        };
        let fw = cfg
            .firmware
            .unwrap_or_else(|| firmware_config(cfg.node_id, cfg.rates));
        let slot = NodeSlot::new(fw, cfg.sensors, cfg.seed, 1);
        Ok(Self {
            plant: ActuatorPlant::new(params, cfg.cooling),
            power: DcBus::new(cfg.power),
            nodes: vec![slot],
            bus: CanBus::new(cfg.bus, 2),
            host: HostPort::without_tap(),
            rates: cfg.rates,
            tick: 0,
            tick_ns: cfg.rates.tick_ns(),
            dt_s: cfg.rates.tick_ns() as f64 * 1e-9,
            force_div: cfg.rates.force_divider(),
            scratch: Vec::with_capacity(64),
        })
    }

    /// One current-loop tick.
    pub fn tick(&mut self) {
        let t_ns = self.tick * self.tick_ns;
        let now = Instant::from_micros(t_ns / 1000);
        let bus_v = self.power.bus_v;
        let snap = self.plant.snapshot(bus_v, None);
        let slot = &mut self.nodes[0];
        let duties = slot.current_isr(now, snap);
        self.plant.set_duties(duties);
        if self.tick % self.force_div == 0 {
            slot.force_isr(now, &mut self.bus);
        }
        deliver_bus(
            &mut self.bus,
            t_ns + self.tick_ns,
            &mut self.nodes,
            &mut self.host,
            &mut self.scratch,
        );
        self.plant.step(self.dt_s, bus_v);
        self.power.step(self.dt_s, self.plant.bus_current_a());
        self.tick += 1;
    }

    /// True plant state.
    pub fn state(&self) -> ActuatorState {
        self.plant.state()
    }

    /// DC bus voltage, V.
    pub fn bus_voltage_v(&self) -> f64 {
        self.power.bus_v
    }

    /// The DC bus and supply (fault injection: sag, brake).
    pub fn power_mut(&mut self) -> &mut DcBus {
        &mut self.power
    }

    /// The firmware node.
    pub fn node(&self) -> &Node {
        &self.nodes[0].node
    }

    /// The firmware node, mutable (tests that reconfigure it directly).
    pub fn node_mut(&mut self) -> &mut Node {
        &mut self.nodes[0].node
    }

    /// The node slot: the last samples the node saw, overflow counters.
    pub fn slot(&self) -> &NodeSlot {
        &self.nodes[0]
    }

    /// The node's sensors (fault injection: encoder loss, deflection glitch).
    pub fn sensors_mut(&mut self) -> &mut crate::sensors::Sensors {
        &mut self.nodes[0].sensors
    }

    /// The plant (cooling changes, external force, initial conditions).
    pub fn plant_mut(&mut self) -> &mut ActuatorPlant {
        &mut self.plant
    }

    /// The bus (fault probabilities, bus-off).
    pub fn bus_mut(&mut self) -> &mut CanBus {
        &mut self.bus
    }

    /// Bus counters.
    pub fn bus_stats(&self) -> BusStats {
        self.bus.stats()
    }

    /// Loop rates.
    pub fn rates(&self) -> Rates {
        self.rates
    }

    /// Drops a hammer on the screw end now (`docs/paper.md` §5): `mass_kg` at `speed_m_s`, contact
    /// stiffness `contact_n_per_m`; the load cell then reads the contact force and
    /// `state().ground_force_n` the force on the ground link.
    pub fn strike_hammer(&mut self, mass_kg: f64, speed_m_s: f64, contact_n_per_m: f64) {
        let x_m = self.plant.state().motor_pos_rad / self.plant.params.drivetrain.n_m_rad_per_m();
        self.plant.hammer = Some(crate::actuator::Hammer::strike(
            mass_kg,
            speed_m_s,
            contact_n_per_m,
            x_m,
        ));
    }

    /// Sets the external force on a free-mass output, N (push; a hammer is a short pulse).
    pub fn set_external_force_n(&mut self, f_n: f64) {
        self.plant.external_force_n = f_n;
    }
}

host_side!(ActuatorSim);

/// N actuators, each with its own firmware node, plant and supply, on one shared CAN bus with
/// the host (bus-load studies, several actuators at 1 kHz, duplicate node ids).
#[derive(Clone, Debug)]
pub struct MultiActuatorSim {
    plants: Vec<ActuatorPlant>,
    power: Vec<DcBus>,
    nodes: Vec<NodeSlot>,
    bus: CanBus,
    host: HostPort,
    tick: u64,
    tick_ns: u64,
    dt_s: f64,
    force_div: u64,
    scratch: Vec<Delivery>,
}

impl MultiActuatorSim {
    /// One actuator per entry of `node_ids` (ids may repeat, to test a misconfigured bus), all
    /// built from `cfg` (its `node_id` and `firmware` are replaced per actuator).
    pub fn new(cfg: ActuatorSimConfig, node_ids: &[u8]) -> Result<Self, SimError> {
        if node_ids.is_empty() || node_ids.len() > 15 {
            return Err(SimError::InvalidConfig(format!(
                "{} actuators: 1..=15 fit on one bus",
                node_ids.len()
            )));
        }
        let mut plants = Vec::with_capacity(node_ids.len());
        let mut power = Vec::with_capacity(node_ids.len());
        let mut nodes = Vec::with_capacity(node_ids.len());
        let mut bus_cfg = cfg.bus;
        for (k, &id) in node_ids.iter().enumerate() {
            let one = ActuatorSim::new(ActuatorSimConfig {
                node_id: id,
                firmware: None,
                seed: cfg.seed.wrapping_add(k as u64),
                ..cfg.clone()
            })?;
            bus_cfg = one.bus.config;
            plants.push(one.plant);
            power.push(one.power);
            let mut slot = one
                .nodes
                .into_iter()
                .next()
                .ok_or_else(|| SimError::InvalidConfig("actuator without a node".into()))?;
            slot.endpoint = k + 1;
            // One board per endpoint: its own instance nonce (no frame was sent yet).
            slot.node
                .set_instance_id(crate::scheduler::sim_instance_id(cfg.seed, k + 1));
            nodes.push(slot);
        }
        Ok(Self {
            plants,
            power,
            nodes,
            bus: CanBus::new(bus_cfg, node_ids.len() + 1),
            host: HostPort::without_tap(),
            tick: 0,
            tick_ns: cfg.rates.tick_ns(),
            dt_s: cfg.rates.tick_ns() as f64 * 1e-9,
            force_div: cfg.rates.force_divider(),
            scratch: Vec::with_capacity(64),
        })
    }

    /// One current-loop tick of every node and plant.
    pub fn tick(&mut self) {
        let t_ns = self.tick * self.tick_ns;
        let now = Instant::from_micros(t_ns / 1000);
        let force_tick = self.tick % self.force_div == 0;
        for (i, slot) in self.nodes.iter_mut().enumerate() {
            let bus_v = self.power[i].bus_v;
            let duties = slot.current_isr(now, self.plants[i].snapshot(bus_v, None));
            self.plants[i].set_duties(duties);
            if force_tick {
                slot.force_isr(now, &mut self.bus);
            }
        }
        deliver_bus(
            &mut self.bus,
            t_ns + self.tick_ns,
            &mut self.nodes,
            &mut self.host,
            &mut self.scratch,
        );
        for (plant, power) in self.plants.iter_mut().zip(self.power.iter_mut()) {
            plant.step(self.dt_s, power.bus_v);
            power.step(self.dt_s, plant.bus_current_a());
        }
        self.tick += 1;
    }

    /// Number of actuators.
    pub fn len(&self) -> usize {
        self.plants.len()
    }

    /// True when there is no actuator (never: `new` refuses it).
    pub fn is_empty(&self) -> bool {
        self.plants.is_empty()
    }

    /// True state of actuator `i`.
    pub fn state(&self, i: usize) -> Option<ActuatorState> {
        self.plants.get(i).map(ActuatorPlant::state)
    }

    /// Node `i`.
    pub fn node(&self, i: usize) -> Option<&Node> {
        self.nodes.get(i).map(|s| &s.node)
    }

    /// The shared bus (load, faults).
    pub fn bus_mut(&mut self) -> &mut CanBus {
        &mut self.bus
    }

    /// Bus counters.
    pub fn bus_stats(&self) -> BusStats {
        self.bus.stats()
    }
}

host_side!(MultiActuatorSim);
