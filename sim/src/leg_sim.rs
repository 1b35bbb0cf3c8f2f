//! [`LegSim`]: the two-DOF leg with an actuator and a firmware node at each joint (ankle = node
//! 1, knee = node 2), one shared CAN bus and DC supply, and optionally the host-side OSC
//! controller closing the loop through the real protocol at the force-loop rate.
//!
//! The host controller reads only what the nodes report (joint position and velocity from
//! their classic or CAN FD telemetry frames), computes the OSC torques, divides by the moment arm at the sensed
//! angle and sends `ForceSetpoint` frames. The true state is available for assertions.

use crate::actuator::{ActuatorParams, ActuatorPlant, ActuatorState, Output};
use crate::actuator_sim::ElastomerChoice;
use crate::bus::{BusConfig, BusStats, CanBus, Delivery};
use crate::drivetrain::DrivetrainParams;
use crate::inverter::{BusParams, DcBus, InverterParams};
use crate::leg::{JointLimits, LegModel, LegParams, Linkage, UP_DOWN_CENTER_M};
use crate::osc::{HipRef, Osc, OscGains, Trajectory};
use crate::scheduler::{
    deliver_bus, firmware_config, host_side, HostPort, NodeSlot, Rates, SimError,
};
use crate::sensors::SensorParams;
use crate::thermal::{Cooling, ThermalParams};
use nalgebra::Vector2;
use vlca_firmware::config::{MomentArm, MOMENT_ARM_POINTS};
use vlca_firmware::{Config, Instant, Node};
use vlca_protocol::{encode, Message, NmtCommand, NodeId};

/// CAN node id of the ankle actuator (project convention).
pub const ANKLE_NODE_ID: u8 = 1;
/// CAN node id of the knee actuator (project convention).
pub const KNEE_NODE_ID: u8 = 2;

/// Joint range the moment-arm tables cover, rad: ankle 90°..195°, knee -152°..-30° (where
/// |r| ≥ 5 mm, as the firmware's table requires; `Config::validate` checks it at start).
pub const TABLE_RANGE_RAD: [(f64, f64); 2] = [
    (std::f64::consts::FRAC_PI_2, 3.403_392),
    (-2.652_900, -std::f64::consts::FRAC_PI_6),
];

/// The host-side OSC loop.
#[derive(Clone, Debug, PartialEq)]
pub struct HostOsc {
    /// Controller (its model may differ from the plant).
    pub osc: Osc,
    /// Hip trajectory, time measured from when the loop starts.
    pub trajectory: Trajectory,
    /// Largest screw force the host commands, N (5900, `docs/paper.md` §4).
    pub force_limit_n: f64,
    /// Cutoff of a first-order low-pass on the commanded joint velocity used by the OSC, Hz
    /// (`None` = the telemetry velocity as is).
    pub velocity_filter_hz: Option<f64>,
    /// Pass the reference velocity through the same low-pass filters as the sensed velocity
    /// (the nodes' joint-velocity filter and `velocity_filter_hz`) before the velocity error.
    pub match_velocity_lag: bool,
}

/// Everything that defines the simulated leg.
#[derive(Clone, Debug)]
pub struct LegSimConfig {
    /// Payload at the hip, kg (10, 23 or 32.5 in the paper).
    pub payload_kg: f64,
    /// Elastomer of both actuators.
    pub material: ElastomerChoice,
    /// Cooling of both actuators.
    pub cooling: Cooling,
    /// Seed of every random stream.
    pub seed: u64,
    /// Loop rates of both nodes.
    pub rates: Rates,
    /// Bus timing and faults.
    pub bus: BusConfig,
    /// Sensor models (both actuators).
    pub sensors: SensorParams,
    /// Drivetrain (both actuators).
    pub drivetrain: DrivetrainParams,
    /// Thermal network (both actuators).
    pub thermal: ThermalParams,
    /// Bridges.
    pub inverter: InverterParams,
    /// Shared DC bus and supply.
    pub power: BusParams,
    /// Leg mass properties (the payload field is overridden by `payload_kg`).
    pub leg: LegParams,
    /// End stops.
    pub limits: JointLimits,
    /// Initial hip position, m (default [`UP_DOWN_CENTER_M`], mid-travel of the motions).
    pub initial_hip: Vector2<f64>,
    /// Host OSC loop (`None`: the user sends every frame).
    pub host_osc: Option<HostOsc>,
    /// Firmware configurations (ankle, knee); `None` = [`leg_firmware_config`].
    pub firmware: Option<[Config; 2]>,
}

impl Default for LegSimConfig {
    fn default() -> Self {
        Self {
            payload_kg: 10.0,
            material: ElastomerChoice::PaperLinear,
            cooling: Cooling::on(),
            seed: 0,
            rates: Rates::default(),
            bus: BusConfig::default(),
            sensors: SensorParams::default(),
            drivetrain: DrivetrainParams::default(),
            thermal: ThermalParams::default(),
            inverter: InverterParams::default(),
            power: BusParams::default(),
            leg: LegParams::default(),
            limits: JointLimits::default(),
            initial_hip: Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]),
            host_osc: None,
            firmware: None,
        }
    }
}

/// A node's firmware configuration for a leg joint: [`firmware_config`] with the joint range
/// and the moment-arm table sampled from the linkage.
pub fn leg_firmware_config(node_id: u8, rates: Rates, link: &Linkage, range: (f64, f64)) -> Config {
    let mut c = firmware_config(node_id, rates);
    let (lo, hi) = range;
    let step = (hi - lo) / (MOMENT_ARM_POINTS as f64 - 1.0);
    let mut arm = [0.0f32; MOMENT_ARM_POINTS];
    for (i, a) in arm.iter_mut().enumerate() {
        *a = link.moment_arm_m(lo + step * i as f64) as f32;
    }
    c.joint.min_rad = lo as f32;
    c.joint.max_rad = hi as f32;
    c.joint.moment_arm = MomentArm {
        q_start_rad: lo as f32,
        q_step_rad: step as f32,
        arm_m: arm,
    };
    c
}

/// True state of the leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegState {
    /// Joint angles (ankle, knee), rad.
    pub q_rad: Vector2<f64>,
    /// Joint speeds, rad/s.
    pub qd_rad_s: Vector2<f64>,
    /// Hip position, m.
    pub hip_m: Vector2<f64>,
    /// Joint torques from the actuators, N·m.
    pub tau_nm: Vector2<f64>,
    /// Joint mechanical power τ q̇, W.
    pub joint_power_w: Vector2<f64>,
    /// Moment arms, m.
    pub arm_m: Vector2<f64>,
    /// Hip reference of the host OSC loop (if running), m.
    pub hip_ref_m: Option<Vector2<f64>>,
    /// Torques the host OSC commanded last, N·m.
    pub tau_cmd_nm: Vector2<f64>,
}

#[derive(Clone, Copy, Debug, Default)]
struct Sensed {
    q: [Option<f64>; 2],
    qd: [f64; 2],
}

/// The simulated leg.
#[derive(Clone, Debug)]
pub struct LegSim {
    model: LegModel,
    limits: JointLimits,
    links: [Linkage; 2],
    l0: [f64; 2],
    plants: [ActuatorPlant; 2],
    power: DcBus,
    nodes: Vec<NodeSlot>,
    bus: CanBus,
    host: HostPort,
    q: Vector2<f64>,
    qd: Vector2<f64>,
    tau: Vector2<f64>,
    /// External force on the hip, N (push, hammer); see [`LegSim::apply_hip_force`].
    pub external_force: Vector2<f64>,
    external_until_tick: Option<u64>,
    host_osc: Option<HostOsc>,
    osc_t0_s: Option<f64>,
    sensed: Sensed,
    last_ref: Option<HipRef>,
    tau_cmd: Vector2<f64>,
    qd_filtered: Vector2<f64>,
    /// Reference velocity through the nodes' filter, then through the host's.
    ref_vel_filtered: [Option<Vector2<f64>>; 2],
    /// The nodes' joint-velocity low-pass cutoffs (ankle, knee), Hz.
    node_vel_cutoff_hz: [f64; 2],
    rates: Rates,
    tick: u64,
    tick_ns: u64,
    dt_s: f64,
    force_div: u64,
    scratch: Vec<Delivery>,
}

impl LegSim {
    /// Builds the leg at rest at `initial_hip` with the elastomers deflected to hold gravity.
    pub fn new(cfg: LegSimConfig) -> Result<Self, SimError> {
        cfg.rates.validate()?;
        if !(cfg.payload_kg >= 0.0 && cfg.payload_kg <= 100.0) {
            return Err(SimError::InvalidConfig(format!(
                "payload {} kg outside 0..100",
                cfg.payload_kg
            )));
        }
        let model = LegModel::new(LegParams {
            payload_kg: cfg.payload_kg,
            ..cfg.leg
        });
        let q = model.ik(cfg.initial_hip).ok_or_else(|| {
            SimError::InvalidConfig(format!("hip {:?} out of reach", cfg.initial_hip))
        })?;
        let links = [Linkage::ankle(), Linkage::knee()];
        let l0 = [links[0].length_m(q[0]), links[1].length_m(q[1])];
        let params = ActuatorParams {
            inverter: InverterParams {
                pwm_hz: f64::from(cfg.rates.current_hz),
                ..cfg.inverter
            },
            drivetrain: cfg.drivetrain,
            elastomer: cfg.material.params(),
            thermal: cfg.thermal,
            output: Output::External,
            ..ActuatorParams::default()
        };
        let mut plants = [
            ActuatorPlant::new(params, cfg.cooling),
            ActuatorPlant::new(params, cfg.cooling),
        ];
        // Static preload: the elastomers carry gravity.
        let g = model.gravity(q);
        for i in 0..2 {
            let f = g[i] / links[i].moment_arm_m(q[i]);
            plants[i].set_deflection(f / params.elastomer.k0_n_per_m);
        }
        let fw = cfg.firmware.unwrap_or_else(|| {
            [
                leg_firmware_config(ANKLE_NODE_ID, cfg.rates, &links[0], TABLE_RANGE_RAD[0]),
                leg_firmware_config(KNEE_NODE_ID, cfg.rates, &links[1], TABLE_RANGE_RAD[1]),
            ]
        });
        let nodes = vec![
            NodeSlot::new(fw[0], cfg.sensors, cfg.seed, 1),
            NodeSlot::new(fw[1], cfg.sensors, cfg.seed, 2),
        ];
        Ok(Self {
            model,
            limits: cfg.limits,
            links,
            l0,
            plants,
            power: DcBus::new(cfg.power),
            nodes,
            bus: CanBus::new(cfg.bus, 3),
            host: HostPort::default(),
            q,
            qd: Vector2::zeros(),
            tau: Vector2::zeros(),
            external_force: Vector2::zeros(),
            external_until_tick: None,
            host_osc: cfg.host_osc,
            osc_t0_s: None,
            sensed: Sensed::default(),
            last_ref: None,
            tau_cmd: Vector2::zeros(),
            qd_filtered: Vector2::zeros(),
            ref_vel_filtered: [None; 2],
            node_vel_cutoff_hz: fw.map(|c| f64::from(c.joint.velocity_cutoff_hz)),
            rates: cfg.rates,
            tick: 0,
            tick_ns: cfg.rates.tick_ns(),
            dt_s: cfg.rates.tick_ns() as f64 * 1e-9,
            force_div: cfg.rates.force_divider(),
            scratch: Vec::with_capacity(64),
        })
    }

    /// One current-loop tick of both nodes and the plant.
    #[allow(clippy::needless_range_loop)] // i indexes four parallel arrays
    pub fn tick(&mut self) {
        let t_ns = self.tick * self.tick_ns;
        let now = Instant::from_micros(t_ns / 1000);
        let bus_v = self.power.bus_v;
        let mut arms = [0.0; 2];
        for i in 0..2 {
            let (len, r) = self.links[i].length_and_arm(self.q[i]);
            arms[i] = r;
            let x_o = len - self.l0[i];
            self.plants[i].set_output(x_o, r * self.qd[i]);
            let snap = self.plants[i].snapshot(bus_v, Some(self.q[i]));
            let duties = self.nodes[i].current_isr(now, snap);
            self.plants[i].set_duties(duties);
        }
        let force_tick = self.tick % self.force_div == 0;
        if force_tick {
            for slot in self.nodes.iter_mut() {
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
        if force_tick && self.host_osc.is_some() {
            self.host_osc_step(t_ns as f64 * 1e-9);
        }
        let mut load_a = 0.0;
        for i in 0..2 {
            self.plants[i].step(self.dt_s, bus_v);
            load_a += self.plants[i].bus_current_a();
            self.tau[i] = arms[i] * self.plants[i].elastomer_force_n();
        }
        if let Some(end) = self.external_until_tick {
            if self.tick >= end {
                self.external_force = Vector2::zeros();
                self.external_until_tick = None;
            }
        }
        let tau = self.tau + self.limits.torque(self.q, self.qd);
        let (mut q, mut qd) = (self.q, self.qd);
        self.model
            .rk4_step(&mut q, &mut qd, tau, self.external_force, self.dt_s);
        self.q = q;
        self.qd = qd;
        self.power.step(self.dt_s, load_a);
        self.tick += 1;
    }

    fn host_osc_step(&mut self, t_s: f64) {
        // Telemetry the host heard since the last cycle updates the sensed joint state.
        for (_, f) in self.host.tap.drain(..) {
            let (node, q, qd) = match vlca_protocol::decode(&f) {
                Ok((node, Message::Telemetry(tm))) => (node, tm.joint_pos_rad, tm.joint_vel_rad_s),
                Ok((node, Message::TelemetryFd(tm))) => {
                    (node, tm.joint_pos_rad, tm.joint_vel_rad_s)
                }
                _ => continue,
            };
            let i = match node.raw() {
                ANKLE_NODE_ID => 0,
                KNEE_NODE_ID => 1,
                _ => continue,
            };
            self.sensed.q[i] = Some(f64::from(q));
            self.sensed.qd[i] = f64::from(qd);
        }
        let (Some(q0), Some(q1)) = (self.sensed.q[0], self.sensed.q[1]) else {
            return;
        };
        let Some(h) = self.host_osc.as_ref() else {
            return;
        };
        let t0 = *self.osc_t0_s.get_or_insert(t_s);
        let r = h.trajectory.sample(t_s - t0);
        let q = Vector2::new(q0, q1);
        let mut qd = Vector2::new(self.sensed.qd[0], self.sensed.qd[1]);
        let dt = 1.0 / f64::from(self.rates.force_hz);
        let alpha = |fc: f64| 1.0 - (-2.0 * std::f64::consts::PI * fc * dt).exp();
        if let Some(fc) = h.velocity_filter_hz {
            self.qd_filtered += (qd - self.qd_filtered) * alpha(fc);
            qd = self.qd_filtered;
        }
        let vel_ref = if h.match_velocity_lag {
            // The nodes filter each joint; at the hip the same first-order filter applies to
            // J q̇ up to the slow change of J over the filter's few milliseconds.
            let a_node = alpha(0.5 * (self.node_vel_cutoff_hz[0] + self.node_vel_cutoff_hz[1]));
            let v1 = match self.ref_vel_filtered[0] {
                Some(v) => v + (r.vel - v) * a_node,
                None => r.vel,
            };
            let v2 = match (self.ref_vel_filtered[1], h.velocity_filter_hz) {
                (Some(v), Some(fc)) => v + (v1 - v) * alpha(fc),
                _ => v1,
            };
            self.ref_vel_filtered = [Some(v1), Some(v2)];
            v2
        } else {
            r.vel
        };
        let out = h.osc.torques_with_velocity_ref(q, qd, &r, vel_ref);
        let limit = h.force_limit_n;
        self.last_ref = Some(r);
        self.tau_cmd = out.tau_nm;
        for (i, id) in [ANKLE_NODE_ID, KNEE_NODE_ID].into_iter().enumerate() {
            let arm = self.links[i].moment_arm_m(q[i]);
            let f = (out.tau_nm[i] / arm).clamp(-limit, limit);
            let msg = Message::ForceSetpoint {
                force_n: f as f32,
                ff_n: 0.0,
            };
            if let Some(node) = NodeId::actuator(id) {
                if let Ok(frame) = encode(node, &msg, false) {
                    let _ = self.bus.send(0, frame);
                }
            }
        }
    }

    /// Applies `force_n` at the hip for `duration_s` from now (a push, or a hammer blow as a
    /// short pulse: e.g. 2000 N for 2 ms is a 4 N·s impulse).
    pub fn apply_hip_force(&mut self, force_n: Vector2<f64>, duration_s: f64) {
        self.external_force = force_n;
        let ticks = (duration_s.max(0.0) * 1e9 / self.tick_ns as f64).round() as u64;
        self.external_until_tick = Some(self.tick + ticks.max(1));
    }

    /// Sends `Enable` to both nodes.
    pub fn enable_nodes(&mut self) -> Result<(), SimError> {
        for id in [ANKLE_NODE_ID, KNEE_NODE_ID] {
            self.send_message(id, &Message::Nmt(NmtCommand::Enable))?;
        }
        Ok(())
    }

    /// Encodes and queues one message from the host to node `id` (classic framing).
    pub fn send_message(&mut self, id: u8, msg: &Message) -> Result<(), SimError> {
        let node = NodeId::new(id)
            .ok_or_else(|| SimError::InvalidConfig(format!("node id {id} above 15")))?;
        let frame = encode(node, msg, false)
            .map_err(|e| SimError::InvalidConfig(format!("cannot encode {msg:?}: {e:?}")))?;
        self.send(frame)
    }

    /// True leg state.
    pub fn state(&self) -> LegState {
        let arm = Vector2::new(
            self.links[0].moment_arm_m(self.q[0]),
            self.links[1].moment_arm_m(self.q[1]),
        );
        LegState {
            q_rad: self.q,
            qd_rad_s: self.qd,
            hip_m: self.model.hip(self.q),
            tau_nm: self.tau,
            joint_power_w: self.tau.component_mul(&self.qd),
            arm_m: arm,
            hip_ref_m: self.last_ref.map(|r| r.pos),
            tau_cmd_nm: self.tau_cmd,
        }
    }

    /// True state of actuator `i` (0 = ankle, 1 = knee).
    pub fn actuator(&self, i: usize) -> Option<ActuatorState> {
        self.plants.get(i).map(ActuatorPlant::state)
    }

    /// Actuator plant `i`, mutable (pump failure, elastomer change).
    pub fn plant_mut(&mut self, i: usize) -> Option<&mut ActuatorPlant> {
        self.plants.get_mut(i)
    }

    /// Node `i` (0 = ankle, 1 = knee).
    pub fn node(&self, i: usize) -> Option<&Node> {
        self.nodes.get(i).map(|s| &s.node)
    }

    /// Node slot `i` (samples, sensors), mutable.
    pub fn slot_mut(&mut self, i: usize) -> Option<&mut NodeSlot> {
        self.nodes.get_mut(i)
    }

    /// The leg model of the plant.
    pub fn model(&self) -> &LegModel {
        &self.model
    }

    /// The linkages (ankle, knee).
    pub fn linkages(&self) -> [Linkage; 2] {
        self.links
    }

    /// The bus.
    pub fn bus_mut(&mut self) -> &mut CanBus {
        &mut self.bus
    }

    /// Bus counters.
    pub fn bus_stats(&self) -> BusStats {
        self.bus.stats()
    }

    /// DC bus voltage, V.
    pub fn bus_voltage_v(&self) -> f64 {
        self.power.bus_v
    }

    /// Loop rates.
    pub fn rates(&self) -> Rates {
        self.rates
    }

    /// Starts (or replaces) the host OSC loop; its trajectory time starts at the next cycle.
    pub fn set_host_osc(&mut self, h: Option<HostOsc>) {
        self.host_osc = h;
        self.osc_t0_s = None;
        self.ref_vel_filtered = [None; 2];
    }

    /// A host OSC loop on this leg's own model with the given trajectory and gains, a 5900 N
    /// force limit, a 30 Hz low-pass on the telemetry joint velocity and the reference velocity
    /// passed through the same filters (docs/sim.md "OSC").
    pub fn osc_for(&self, trajectory: Trajectory, gains: OscGains) -> HostOsc {
        HostOsc {
            osc: Osc::new(self.model, gains),
            trajectory,
            force_limit_n: 5900.0,
            // Chosen: without it the loop oscillates, with 50 Hz the encoder noise heats the
            // windings; 5 ms of lag on the 1.7 Hz motion, matched below (`leg_updown`).
            velocity_filter_hz: Some(30.0),
            // Chosen: `leg_updown` (docs/sim.md "OSC").
            match_velocity_lag: true,
        }
    }
}

host_side!(LegSim);
