//! [`LegSim`]: the two-DOF leg with an actuator and a firmware node at each joint (ankle = node
//! 1, knee = node 2), one shared CAN bus and DC supply, and optionally the host-side OSC
//! loop ([`vlca_leg::osc_loop`]) closing the loop through the real protocol at the force-loop
//! rate.
//!
//! The host loop reads only what the nodes report (joint position and velocity from their
//! classic or CAN FD telemetry frames) and sends the loop's screw forces as `ForceSetpoint`
//! frames. The true state is available for assertions.

use crate::actuator::{ActuatorParams, ActuatorPlant, ActuatorState, Output};
use crate::actuator_sim::ElastomerChoice;
use crate::bus::{BusConfig, CanBus};
use crate::drivetrain::DrivetrainParams;
use crate::inverter::{BusParams, DcBus, InverterParams};
use crate::leg::{JointLimits, LegModel, LegParams, Linkage, UP_DOWN_CENTER_M};
use crate::motor::MotorParams;
use crate::osc::{HipRef, OscGains, OscLoop, OscLoopState, Trajectory};
use crate::scheduler::{firmware_config, HostPort, NodeSlot, Rates, SimError};
use crate::sensors::{SensorParams, Snapshot};
use crate::spread::Spread;
use crate::thermal::{Cooling, ThermalParams};
use crate::world::{World, WorldSim};
use nalgebra::Vector2;
use std::collections::VecDeque;
use vlca_firmware::config::{MomentArm, MOMENT_ARM_POINTS};
use vlca_firmware::{Config, Node, PhaseDuties};
use vlca_protocol::{encode, CanFrame, Message, NmtCommand, NodeId};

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

/// The host-side OSC loop (the one [`OscLoop`] of `vlca-leg`; the name kept for callers).
pub type HostOsc = OscLoop;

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
    /// Motor (both actuators; default `MotorParams::default()`, the paper's motor).
    pub motor: MotorParams,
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
    /// Seeded deviations of each actuator's thermal network and current sense from `thermal`
    /// and `sensors` (`crate::spread`; each actuator draws its own).
    pub spread: Spread,
    /// Relative half-width of the host OSC model's error: each link mass and inertia and the
    /// payload of the model the host loop computes with is the plant's times a seeded factor
    /// in `1 ± this` (0.10 by default; 0 = the host knows the plant exactly).
    pub host_model_error: f64,
    /// Force periods between the host loop computing a setpoint and putting it on the bus (1 by
    /// default: `vlca demo`'s host runs its own 1 kHz cycle beside the nodes', docs/host.md, so
    /// a setpoint from one telemetry frame leaves a period later; 0 = inside the same tick).
    pub host_latency_periods: u32,
    /// Seed of the boards' heartbeat instance nonces; `None` = `seed` (see
    /// [`crate::ActuatorSimConfig::instance_seed`]).
    pub instance_seed: Option<u64>,
}

impl LegSimConfig {
    /// The ideal leg: no spread, the host OSC on the plant's exact model, no transport latency.
    pub fn ideal() -> Self {
        Self {
            spread: Spread::IDEAL,
            host_model_error: 0.0,
            host_latency_periods: 0,
            ..Self::default()
        }
    }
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
            motor: MotorParams::default(),
            thermal: ThermalParams::default(),
            inverter: InverterParams::default(),
            power: BusParams::default(),
            leg: LegParams::default(),
            limits: JointLimits::default(),
            initial_hip: Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]),
            host_osc: None,
            firmware: None,
            spread: Spread::TYPICAL,
            host_model_error: 0.10,
            host_latency_periods: 1,
            instance_seed: None,
        }
    }
}

/// A node's firmware configuration for a leg joint: [`firmware_config`] with the joint range
/// and the moment-arm table sampled from the linkage, marked as a leg joint (`leg_joint`: the
/// node refuses the bench configuration, whose missing sensors the leg's control needs).
pub fn leg_firmware_config(node_id: u8, rates: Rates, link: &Linkage, range: (f64, f64)) -> Config {
    let mut c = firmware_config(node_id, rates);
    c.leg_joint = true;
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

/// The leg's world: the two-DOF multibody model with an actuator at each joint (slot 0 = ankle,
/// 1 = knee), their shared DC supply, and the host-side OSC loop that listens and talks on the
/// bus.
#[derive(Clone, Debug)]
pub struct LegWorld {
    model: LegModel,
    limits: JointLimits,
    links: [Linkage; 2],
    l0: [f64; 2],
    plants: [ActuatorPlant; 2],
    power: DcBus,
    q: Vector2<f64>,
    qd: Vector2<f64>,
    tau: Vector2<f64>,
    /// Moment arms at the start of the tick, m.
    arms: [f64; 2],
    /// External force on the hip, N (push, hammer); see [`LegSim::apply_hip_force`].
    pub external_force: Vector2<f64>,
    external_until_tick: Option<u64>,
    host_osc: Option<HostOsc>,
    osc_state: OscLoopState,
    sensed: Sensed,
    last_ref: Option<HipRef>,
    tau_cmd: Vector2<f64>,
    /// The nodes' joint-velocity low-pass cutoffs (ankle, knee), Hz.
    node_vel_cutoff_hz: [f64; 2],
    /// The host loop's rate, Hz (the nodes' force-loop rate).
    force_hz: u32,
    /// The model the host OSC computes with (the plant's, with `host_model_error`).
    host_model: LegModel,
    /// Setpoint frames the host computed, oldest first, waiting out `host_latency`.
    host_queue: VecDeque<[Option<CanFrame>; 2]>,
    /// Force periods a host setpoint waits before it is sent.
    host_latency: usize,
}

/// The simulated leg.
pub type LegSim = WorldSim<LegWorld>;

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
            motor: cfg.motor,
            elastomer: cfg.material.params(),
            thermal: cfg.thermal,
            output: Output::External,
        };
        if !(cfg.host_model_error >= 0.0 && cfg.host_model_error < 0.5) {
            return Err(SimError::InvalidConfig(format!(
                "host model error {} outside 0..0.5",
                cfg.host_model_error
            )));
        }
        // Each actuator draws its own deviations (its node id in the seed).
        let drawn = [ANKLE_NODE_ID, KNEE_NODE_ID].map(|id| {
            cfg.spread
                .apply(cfg.seed ^ (u64::from(id) << 32), cfg.thermal, cfg.sensors)
        });
        let elastomers = [ANKLE_NODE_ID, KNEE_NODE_ID].map(|id| {
            cfg.spread
                .elastomer(cfg.seed ^ (u64::from(id) << 32), params.elastomer)
        });
        let mut plants = [0, 1].map(|i| {
            ActuatorPlant::new(
                ActuatorParams {
                    thermal: drawn[i].0,
                    elastomer: elastomers[i],
                    ..params
                },
                cfg.cooling,
            )
        });
        let host_model = LegModel::new(host_model_params(
            &LegParams {
                payload_kg: cfg.payload_kg,
                ..cfg.leg
            },
            cfg.host_model_error,
            cfg.seed,
        ));
        // Static preload: the elastomers carry gravity.
        let g = model.gravity(q);
        for i in 0..2 {
            let f = g[i] / links[i].moment_arm_m(q[i]);
            plants[i].set_deflection(f / elastomers[i].k0_n_per_m);
        }
        let fw = cfg.firmware.unwrap_or_else(|| {
            [
                leg_firmware_config(ANKLE_NODE_ID, cfg.rates, &links[0], TABLE_RANGE_RAD[0]),
                leg_firmware_config(KNEE_NODE_ID, cfg.rates, &links[1], TABLE_RANGE_RAD[1]),
            ]
        });
        let mut nodes = vec![
            NodeSlot::new(fw[0], drawn[0].1, cfg.seed, 1),
            NodeSlot::new(fw[1], drawn[1].1, cfg.seed, 2),
        ];
        if let Some(id_seed) = cfg.instance_seed {
            for slot in nodes.iter_mut() {
                let id = crate::scheduler::sim_instance_id(id_seed, slot.endpoint);
                slot.node.set_instance_id(id);
            }
        }
        let world = LegWorld {
            model,
            limits: cfg.limits,
            links,
            l0,
            plants,
            power: DcBus::new(cfg.power),
            q,
            qd: Vector2::zeros(),
            tau: Vector2::zeros(),
            arms: [0.0; 2],
            external_force: Vector2::zeros(),
            external_until_tick: None,
            host_osc: cfg.host_osc,
            osc_state: OscLoopState::default(),
            sensed: Sensed::default(),
            last_ref: None,
            tau_cmd: Vector2::zeros(),
            node_vel_cutoff_hz: fw.map(|c| f64::from(c.joint.velocity_cutoff_hz)),
            force_hz: cfg.rates.force_hz,
            host_model,
            host_queue: VecDeque::new(),
            host_latency: cfg.host_latency_periods.min(100) as usize,
        };
        Self::from_parts(
            world,
            nodes,
            CanBus::new(cfg.bus, 3),
            HostPort::default(),
            cfg.rates,
        )
    }

    /// Applies `force_n` at the hip for `duration_s` from now (a push, or a hammer blow as a
    /// short pulse: e.g. 2000 N for 2 ms is a 4 N·s impulse).
    pub fn apply_hip_force(&mut self, force_n: Vector2<f64>, duration_s: f64) {
        self.world.external_force = force_n;
        let ticks = (duration_s.max(0.0) * 1e9 / self.clock.tick_ns as f64).round() as u64;
        self.world.external_until_tick = Some(self.clock.tick + ticks.max(1));
    }

    /// How a leg run starts, at time 0: the host OSC loop holds the hip at `hip_m` with
    /// `gains`, 20 ms pass so that the loop has heard both nodes and sends setpoints, then both
    /// nodes are enabled.
    pub fn hold_and_enable(
        &mut self,
        hip_m: Vector2<f64>,
        gains: OscGains,
    ) -> Result<(), SimError> {
        let hold = self.osc_for(Trajectory::Hold(hip_m), gains);
        self.set_host_osc(Some(hold));
        self.step_until(0.02);
        self.enable_nodes()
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
            self.world.links[0].moment_arm_m(self.world.q[0]),
            self.world.links[1].moment_arm_m(self.world.q[1]),
        );
        LegState {
            q_rad: self.world.q,
            qd_rad_s: self.world.qd,
            hip_m: self.world.model.hip(self.world.q),
            tau_nm: self.world.tau,
            joint_power_w: self.world.tau.component_mul(&self.world.qd),
            arm_m: arm,
            hip_ref_m: self.world.last_ref.map(|r| r.pos),
            tau_cmd_nm: self.world.tau_cmd,
        }
    }

    /// True state of actuator `i` (0 = ankle, 1 = knee).
    pub fn actuator(&self, i: usize) -> Option<ActuatorState> {
        self.world.plants.get(i).map(ActuatorPlant::state)
    }

    /// Actuator plant `i`, mutable (pump failure, elastomer change).
    pub fn plant_mut(&mut self, i: usize) -> Option<&mut ActuatorPlant> {
        self.world.plants.get_mut(i)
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
        &self.world.model
    }

    /// The linkages (ankle, knee).
    pub fn linkages(&self) -> [Linkage; 2] {
        self.world.links
    }

    /// DC bus voltage, V.
    pub fn bus_voltage_v(&self) -> f64 {
        self.world.power.bus_v
    }

    /// Starts (or replaces) the host OSC loop; its trajectory time starts at the next cycle.
    pub fn set_host_osc(&mut self, h: Option<HostOsc>) {
        if h.is_none() {
            // A stopped host sends nothing more, not even what it had computed.
            self.world.host_queue.clear();
        }
        self.world.host_osc = h;
        self.world.osc_state.restart();
    }

    /// A host OSC loop on the host's model of this leg (the plant's with
    /// [`LegSimConfig::host_model_error`]), its linkages, force-loop rate and nodes' velocity
    /// filters, with the given trajectory and gains and the defaults of [`OscLoop::new`] (a
    /// 5900 N force limit, a 30 Hz low-pass on the telemetry joint velocity and the reference
    /// velocity passed through the same filters; docs/sim.md "OSC").
    pub fn osc_for(&self, trajectory: Trajectory, gains: OscGains) -> HostOsc {
        OscLoop::new(
            self.world.host_model,
            self.world.links,
            trajectory,
            gains,
            f64::from(self.world.force_hz),
            self.world.node_vel_cutoff_hz,
        )
    }
}

impl World for LegWorld {
    fn snapshot(&mut self, i: usize, _tick: u64) -> Snapshot {
        let (Some(link), Some(plant), Some(arm)) = (
            self.links.get(i),
            self.plants.get_mut(i),
            self.arms.get_mut(i),
        ) else {
            return Snapshot::default();
        };
        let (len, r) = link.length_and_arm(self.q[i]);
        *arm = r;
        let x_o = len - self.l0.get(i).copied().unwrap_or_default();
        plant.set_output(x_o, r * self.qd[i]);
        plant.snapshot(self.power.bus_v, Some(self.q[i]))
    }

    fn set_duties(&mut self, i: usize, duties: PhaseDuties) {
        if let Some(p) = self.plants.get_mut(i) {
            p.set_duties(duties);
        }
    }

    fn host_step(&mut self, t_ns: u64, force_tick: bool, host: &mut HostPort, bus: &mut CanBus) {
        if force_tick && self.host_osc.is_some() {
            self.host_osc_step(t_ns as f64 * 1e-9, host, bus);
        }
    }

    #[allow(clippy::needless_range_loop)] // i indexes three parallel arrays
    fn advance(&mut self, dt_s: f64, tick: u64) {
        let bus_v = self.power.bus_v;
        let mut load_a = 0.0;
        for i in 0..2 {
            self.plants[i].step(dt_s, bus_v);
            load_a += self.plants[i].bus_current_a();
            self.tau[i] = self.arms[i] * self.plants[i].elastomer_force_n();
        }
        if let Some(end) = self.external_until_tick {
            if tick >= end {
                self.external_force = Vector2::zeros();
                self.external_until_tick = None;
            }
        }
        let tau = self.tau + self.limits.torque(self.q, self.qd);
        let (mut q, mut qd) = (self.q, self.qd);
        self.model
            .rk4_step(&mut q, &mut qd, tau, self.external_force, dt_s);
        self.q = q;
        self.qd = qd;
        self.power.step(dt_s, load_a);
    }
}

impl LegWorld {
    fn host_osc_step(&mut self, t_s: f64, host: &mut HostPort, bus: &mut CanBus) {
        // Telemetry the host heard since the last cycle updates the sensed joint state.
        for (_, f) in host.tap.drain(..) {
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
        let q = Vector2::new(q0, q1);
        let qd = Vector2::new(self.sensed.qd[0], self.sensed.qd[1]);
        let cmd = h.step(&mut self.osc_state, t_s, q, qd);
        self.last_ref = Some(cmd.reference);
        self.tau_cmd = cmd.tau_nm;
        let mut frames: [Option<CanFrame>; 2] = [None; 2];
        for (k, (f, id)) in cmd
            .force_n
            .into_iter()
            .zip([ANKLE_NODE_ID, KNEE_NODE_ID])
            .enumerate()
        {
            let msg = Message::ForceSetpoint {
                force_n: f as f32,
                ff_n: 0.0,
            };
            if let (Some(node), Some(slot)) = (NodeId::actuator(id), frames.get_mut(k)) {
                *slot = encode(node, &msg, false).ok();
            }
        }
        // The transport: a setpoint leaves `host_latency` periods after it was computed.
        self.host_queue.push_back(frames);
        while self.host_queue.len() > self.host_latency {
            let Some(out) = self.host_queue.pop_front() else {
                break;
            };
            for frame in out.into_iter().flatten() {
                let _ = bus.send(0, frame);
            }
        }
    }
}

/// The host's model of the leg: `p` with each link mass and inertia and the payload scaled by
/// its own seeded factor in `1 ± error` (link lengths and centres of mass are the drawing's,
/// known well; masses and inertias are what a user estimates).
fn host_model_params(p: &LegParams, error: f64, seed: u64) -> LegParams {
    if error == 0.0 {
        return *p;
    }
    let mut rng = crate::rng::SimRng::new(seed, 0x4f53_4321);
    let mut f = || 1.0 + error * (2.0 * rng.uniform() - 1.0);
    LegParams {
        m1_kg: p.m1_kg * f(),
        m2_kg: p.m2_kg * f(),
        i1_kg_m2: p.i1_kg_m2 * f(),
        i2_kg_m2: p.i2_kg_m2 * f(),
        payload_kg: p.payload_kg * f(),
        ..*p
    }
}
