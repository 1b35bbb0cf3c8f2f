//! The simulator for notebooks and scripts: `vlca_sim::ActuatorSim` (one actuator, its real
//! firmware node and the host on one simulated CAN bus) and `vlca_sim::LegSim` (the two-DOF leg,
//! ankle node 1 and knee node 2) behind the Python class `vlca._vlca.Sim`.
//!
//! Frames go in with `send` and come out with `recv`, exactly as on a real bus. While the
//! simulation runs, the frames the host receives are queued for `recv` and, at the same time,
//! their telemetry is decoded (`vlca_protocol::decode`) and recorded; `telemetry()` returns it
//! as numpy arrays. `run()` also samples the true plant state into numpy arrays.

use std::collections::{HashMap, VecDeque};

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vlca_leg::model::Linkage;
use vlca_protocol::{CanFrame, Message, NodeId, TelemetrySnapshot};
use vlca_sim::leg_sim::{leg_firmware_config, TABLE_RANGE_RAD};
use vlca_sim::plant_params::{set_param, PlantConfig};
use vlca_sim::scheduler::{firmware_config, process_instance_seed};
use vlca_sim::spread::Spread;
use vlca_sim::{
    ActuatorSim, ActuatorSimConfig, ActuatorState, Cooling, ElastomerChoice, LegSim, LegSimConfig,
    LegState, Output, Rates, ANKLE_NODE_ID, KNEE_NODE_ID,
};

use crate::codec::{message_from_fields, snapshot_fields, Input, Value};
use crate::errors::SimError;
use crate::frame::{frame_from_parts, frame_to_tuple, FrameTuple};

/// Received frames kept for `recv` before the oldest are dropped, by default (about 8 minutes
/// of one node's 1 kHz telemetry; the count of dropped frames is `dropped_frames`). The
/// constructors' `rx_queue_depth` sets it.
const DEFAULT_QUEUE_DEPTH: usize = 500_000;
/// Largest `rx_queue_depth`: a queued frame takes about 80 bytes, so 10^7 frames are 800 MB.
const MAX_QUEUE_DEPTH: usize = 10_000_000;
/// Simulated time between two looks at Python's signals (Ctrl-C) during `step` and `run`, s.
/// Each slice also drains the simulated host port, which holds `HOST_RX_DEPTH` (65 536)
/// frames: a 50 ms slice brings about a hundred.
const SLICE_S: f64 = 0.05;
/// Most samples one `run` returns: each is a row of 20 (actuator) to 54 (leg) float64 columns,
/// so 10^6 samples are 160 to 430 MB.
const MAX_RUN_SAMPLES: f64 = 1.0e6;
/// Most periods one `stream` sends: 10^6 periods bring up to 10^6 telemetry rows per node, the
/// same bound as `run` (1000 s at 1 kHz).
const MAX_STREAM_PERIODS: usize = 1_000_000;
/// Highest `stream` rate, Hz: the nodes' force loop runs at most at the current-loop rate.
const MAX_STREAM_HZ: f64 = 100_000.0;

/// The fields of `ActuatorState`, in order, as `(name, getter)`.
type StateField = (&'static str, fn(&ActuatorState) -> f64);
const STATE_FIELDS: [StateField; 18] = [
    ("motor_pos_rad", |s| s.motor_pos_rad),
    ("motor_vel_rad_s", |s| s.motor_vel_rad_s),
    ("i_d_a", |s| s.i_d_a),
    ("i_q_a", |s| s.i_q_a),
    ("motor_torque_nm", |s| s.motor_torque_nm),
    ("deflection_m", |s| s.deflection_m),
    ("elastomer_force_n", |s| s.elastomer_force_n),
    ("load_cell_n", |s| s.load_cell_n),
    ("output_pos_m", |s| s.output_pos_m),
    ("output_vel_m_s", |s| s.output_vel_m_s),
    ("winding_c", |s| s.winding_c),
    ("housing_c", |s| s.housing_c),
    ("coolant_c", |s| s.coolant_c),
    ("peak_winding_c", |s| s.peak_winding_c),
    ("copper_loss_w", |s| s.copper_loss_w),
    ("electrical_power_w", |s| s.electrical_power_w),
    ("output_power_w", |s| s.output_power_w),
    ("bus_current_a", |s| s.bus_current_a),
];

fn sim_err(e: impl std::fmt::Display) -> PyErr {
    SimError::new_err(e.to_string())
}

/// Columns of f64 samples, by name.
#[derive(Default)]
struct Columns {
    names: Vec<&'static str>,
    data: Vec<Vec<f64>>,
}

impl Columns {
    fn push(&mut self, row: &[(&'static str, f64)]) {
        if self.names.is_empty() {
            self.names = row.iter().map(|(n, _)| *n).collect();
            self.data = vec![Vec::new(); row.len()];
        }
        for (col, (_, v)) in self.data.iter_mut().zip(row) {
            col.push(*v);
        }
    }

    /// Appends one row of `names.len()` values (the names fix the columns on the first row).
    fn push_values(&mut self, names: &[&'static str], values: &[f64]) {
        if self.names.is_empty() {
            self.names = names.to_vec();
            self.data = vec![Vec::new(); names.len()];
        }
        for (col, v) in self.data.iter_mut().zip(values) {
            col.push(*v);
        }
    }

    fn take_into<'py>(
        &mut self,
        py: Python<'py>,
        names: &[&'static str],
    ) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let data = std::mem::take(&mut self.data);
        let have = std::mem::take(&mut self.names);
        if have.is_empty() {
            for n in names {
                d.set_item(*n, PyArray1::<f64>::zeros(py, 0, false))?;
            }
        }
        for (n, col) in have.into_iter().zip(data) {
            d.set_item(n, PyArray1::from_vec(py, col))?;
        }
        Ok(d)
    }
}

/// Telemetry as a row of numbers in `TELEMETRY_COLUMNS` order, read from the snapshot's fields
/// directly: the schema walk of [`telemetry_row`] costs about a fifth of a streamed simulation's
/// time, and `fast_row_is_the_schema_row` pins the two together.
fn telemetry_values(t_s: f64, node: u8, s: &TelemetrySnapshot) -> [f64; 19] {
    let st = s.status;
    [
        t_s,
        f64::from(node),
        f64::from(s.force_n),
        f64::from(s.load_cell_n),
        f64::from(s.motor_pos_rad),
        f64::from(s.motor_vel_rad_s),
        f64::from(s.joint_pos_rad),
        f64::from(s.joint_vel_rad_s),
        f64::from(s.i_q_a),
        f64::from(s.bus_v),
        f64::from(s.winding_temp_c),
        f64::from(s.housing_temp_c),
        f64::from(s.time_to_derate_s),
        f64::from(s.command_age_s),
        f64::from(s.sequence),
        f64::from(st.state.number()),
        f64::from(st.mode.number()),
        f64::from(st.controller.number()),
        f64::from(st.fault.code()),
    ]
}

/// Telemetry as rows of numbers: the arrival time, the node, then every snapshot field.
#[cfg_attr(not(test), allow(dead_code))]
fn telemetry_row(t_s: f64, node: u8, snap: &TelemetrySnapshot) -> Vec<(&'static str, f64)> {
    let mut row = vec![("time_s", t_s), ("node", f64::from(node))];
    for (name, v) in snapshot_fields(snap) {
        row.push((
            name,
            match v {
                Value::Float(x) => f64::from(x),
                Value::Int(i) => i as f64,
                Value::Enum(_, n) => f64::from(n),
            },
        ));
    }
    row
}

const TELEMETRY_COLUMNS: [&str; 19] = [
    "time_s",
    "node",
    "force_n",
    "load_cell_n",
    "motor_pos_rad",
    "motor_vel_rad_s",
    "joint_pos_rad",
    "joint_vel_rad_s",
    "i_q_a",
    "bus_v",
    "winding_temp_c",
    "housing_temp_c",
    "time_to_derate_s",
    "command_age_s",
    "sequence",
    "state",
    "mode",
    "controller",
    "fault",
];

/// The two simulations behind one Python class.
enum Backend {
    Actuator(Box<ActuatorSim>),
    Leg(Box<LegSim>),
}

impl Backend {
    fn time_s(&self) -> f64 {
        match self {
            Backend::Actuator(s) => s.time_s(),
            Backend::Leg(s) => s.time_s(),
        }
    }

    fn step_until(&mut self, t_s: f64) {
        match self {
            Backend::Actuator(s) => s.step_until(t_s),
            Backend::Leg(s) => s.step_until(t_s),
        }
    }

    fn send(&mut self, f: CanFrame) -> Result<(), vlca_sim::SimError> {
        match self {
            Backend::Actuator(s) => s.send(f),
            Backend::Leg(s) => s.send(f),
        }
    }

    /// Next received frame with its arrival time, ns (the leg reports no arrival time: the time
    /// of collection is used, at most one `step` late).
    fn recv_timed(&mut self) -> Option<(u64, CanFrame)> {
        match self {
            Backend::Actuator(s) => s.recv_timed(),
            Backend::Leg(s) => {
                let t = (s.time_s() * 1e9).round() as u64;
                s.recv().map(|f| (t, f))
            }
        }
    }

    fn bus_stats(&self) -> vlca_sim::bus::BusStats {
        match self {
            Backend::Actuator(s) => s.bus_stats(),
            Backend::Leg(s) => s.bus_stats(),
        }
    }

    fn host_rx_overflows(&self) -> u64 {
        match self {
            Backend::Actuator(s) => s.host_rx_overflows(),
            Backend::Leg(s) => s.host_rx_overflows(),
        }
    }

    fn bus_voltage_v(&self) -> f64 {
        match self {
            Backend::Actuator(s) => s.bus_voltage_v(),
            Backend::Leg(s) => s.bus_voltage_v(),
        }
    }

    fn node_ids(&self) -> Vec<u8> {
        match self {
            Backend::Actuator(s) => vec![s.node().config().node_id],
            Backend::Leg(_) => vec![ANKLE_NODE_ID, KNEE_NODE_ID],
        }
    }

    /// The true state as `(name, value)` pairs: `time_s`, the plant fields, `bus_v`.
    fn state_row(&self) -> Vec<(&'static str, f64)> {
        let mut row = vec![("time_s", self.time_s())];
        match self {
            Backend::Actuator(s) => {
                let st = s.state();
                row.extend(STATE_FIELDS.iter().map(|(n, get)| (*n, get(&st))));
            }
            Backend::Leg(s) => {
                row.extend(leg_row(&s.state()));
                for (i, names) in [ANKLE_STATE_NAMES, KNEE_STATE_NAMES].iter().enumerate() {
                    let st = s.actuator(i).unwrap_or_default();
                    row.extend(
                        names
                            .iter()
                            .zip(STATE_FIELDS.iter())
                            .map(|(n, (_, get))| (*n, get(&st))),
                    );
                }
            }
        }
        row.push(("bus_v", self.bus_voltage_v()));
        row
    }
}

/// Prefixes every `ActuatorState` field name at compile time.
macro_rules! prefixed {
    ($p:literal) => {
        [
            concat!($p, "motor_pos_rad"),
            concat!($p, "motor_vel_rad_s"),
            concat!($p, "i_d_a"),
            concat!($p, "i_q_a"),
            concat!($p, "motor_torque_nm"),
            concat!($p, "deflection_m"),
            concat!($p, "elastomer_force_n"),
            concat!($p, "load_cell_n"),
            concat!($p, "output_pos_m"),
            concat!($p, "output_vel_m_s"),
            concat!($p, "winding_c"),
            concat!($p, "housing_c"),
            concat!($p, "coolant_c"),
            concat!($p, "peak_winding_c"),
            concat!($p, "copper_loss_w"),
            concat!($p, "electrical_power_w"),
            concat!($p, "output_power_w"),
            concat!($p, "bus_current_a"),
        ]
    };
}
const ANKLE_STATE_NAMES: [&str; 18] = prefixed!("ankle_");
const KNEE_STATE_NAMES: [&str; 18] = prefixed!("knee_");

/// The leg's joint-space and hip state (`LegState`); `hip_ref_*` are NaN without a reference.
fn leg_row(l: &LegState) -> [(&'static str, f64); 16] {
    let (rx, ry) = l.hip_ref_m.map_or((f64::NAN, f64::NAN), |r| (r[0], r[1]));
    [
        ("ankle_q_rad", l.q_rad[0]),
        ("knee_q_rad", l.q_rad[1]),
        ("ankle_qd_rad_s", l.qd_rad_s[0]),
        ("knee_qd_rad_s", l.qd_rad_s[1]),
        ("hip_x_m", l.hip_m[0]),
        ("hip_y_m", l.hip_m[1]),
        ("ankle_tau_nm", l.tau_nm[0]),
        ("knee_tau_nm", l.tau_nm[1]),
        ("ankle_power_w", l.joint_power_w[0]),
        ("knee_power_w", l.joint_power_w[1]),
        ("ankle_arm_m", l.arm_m[0]),
        ("knee_arm_m", l.arm_m[1]),
        ("hip_ref_x_m", rx),
        ("hip_ref_y_m", ry),
        ("ankle_tau_cmd_nm", l.tau_cmd_nm[0]),
        ("knee_tau_cmd_nm", l.tau_cmd_nm[1]),
    ]
}

fn rates_of(current_hz: u32, force_hz: u32) -> PyResult<Rates> {
    let rates = Rates {
        current_hz,
        force_hz,
    };
    rates.validate().map_err(sim_err)?;
    Ok(rates)
}

fn cooling_of(cooling: bool, ambient_c: f64) -> PyResult<Cooling> {
    if !ambient_c.is_finite() {
        return Err(SimError::new_err("ambient temperature must be finite"));
    }
    Ok(Cooling {
        ambient_c,
        ..if cooling {
            Cooling::on()
        } else {
            Cooling::off()
        }
    })
}

/// A simulation (one actuator, or the two-DOF leg) with its real firmware nodes, a simulated CAN
/// bus and the host's port on it; deterministic for a given seed. Build it with
/// `Sim.actuator(...)` or `Sim.leg(...)`.
///
/// Time advances only in `step`/`run`; frames sent with `send` reach the nodes through the
/// simulated bus with its timing. The GIL is released while the simulation runs.
#[pyclass(module = "vlca._vlca", name = "Sim")]
pub struct PySim {
    sim: Backend,
    queue: VecDeque<(u64, CanFrame)>,
    /// Most frames `queue` holds.
    depth: usize,
    dropped: u64,
    /// Per-node telemetry assembled from classic frames (`TelemetrySnapshot::merge`).
    merged: HashMap<u8, TelemetrySnapshot>,
    telemetry: Columns,
    record: bool,
    /// The boards' heartbeat instance seed this simulation was built with.
    instance_seed: u64,
}

impl PySim {
    fn wrap(sim: Backend, depth: usize, instance_seed: u64) -> Self {
        Self {
            instance_seed,
            sim,
            queue: VecDeque::new(),
            depth,
            dropped: 0,
            merged: HashMap::new(),
            telemetry: Columns::default(),
            record: true,
        }
    }

    /// Moves what the host port received into the queue and the telemetry record.
    fn collect(&mut self) {
        while let Some((t_ns, frame)) = self.sim.recv_timed() {
            if let Ok((node, msg)) = vlca_protocol::decode(&frame) {
                let snap = match msg {
                    Message::TelemetryFd(s) => Some(s),
                    Message::Telemetry(t) => {
                        let s = self.merged.entry(node.raw()).or_default();
                        s.merge(&t);
                        Some(*s)
                    }
                    _ => None,
                };
                if let (Some(s), true) = (snap, self.record) {
                    self.telemetry.push_values(
                        &TELEMETRY_COLUMNS,
                        &telemetry_values(t_ns as f64 * 1e-9, node.raw(), &s),
                    );
                }
            }
            if self.queue.len() >= self.depth {
                self.queue.pop_front();
                self.dropped += 1;
            }
            self.queue.push_back((t_ns, frame));
        }
    }
}

/// The material by the names `vlca sim --material` takes (`ElastomerChoice::from_name`, the
/// one table; older Python names such as `paper_linear` and `steel` are aliases).
fn parse_material(name: &str) -> PyResult<ElastomerChoice> {
    ElastomerChoice::from_name(name).ok_or_else(|| {
        SimError::new_err(format!(
            "unknown material `{name}` ({})",
            ElastomerChoice::names()
        ))
    })
}

/// `rx_queue_depth` checked: 1..=MAX_QUEUE_DEPTH.
fn queue_depth(depth: usize) -> PyResult<usize> {
    if (1..=MAX_QUEUE_DEPTH).contains(&depth) {
        Ok(depth)
    } else {
        Err(PyValueError::new_err(format!(
            "rx_queue_depth {depth}: must be within 1..={MAX_QUEUE_DEPTH} frames"
        )))
    }
}

/// The boards' instance seed: the caller's, else the process's own draw (two processes serving
/// one seed on one bus then differ; one process stays reproducible).
fn instance_seed_of(seed: Option<u64>) -> u64 {
    seed.unwrap_or_else(process_instance_seed)
}

/// Writes the `plant` argument (`{path: value}`, `vlca_sim::plant_params`) into `cfg`, in the
/// dict's order; an unknown path, a non-number or a value out of range raises `ValueError`
/// naming the path.
fn apply_plant(cfg: &mut impl PlantConfig, plant: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    let Some(plant) = plant else { return Ok(()) };
    for (k, v) in plant.iter() {
        let path: String = k
            .extract()
            .map_err(|_| PyValueError::new_err("plant: keys must be parameter paths (str)"))?;
        let x: f64 = v.extract().map_err(|_| {
            PyValueError::new_err(format!("plant parameter {path}: expected a number"))
        })?;
        set_param(cfg, &path, x).map_err(|e| PyValueError::new_err(e.to_string()))?;
    }
    Ok(())
}

fn check_duration(duration_s: f64) -> PyResult<()> {
    if duration_s.is_finite() && duration_s >= 0.0 {
        Ok(())
    } else {
        Err(SimError::new_err(format!(
            "duration must be a finite non-negative number of seconds, got {duration_s}"
        )))
    }
}

#[pymethods]
impl PySim {
    /// One actuator (`vlca_sim::ActuatorSim`).
    ///
    /// - `output`: `"blocked"` (output fixed, as in the paper's identification) or
    ///   `"free_mass"` (a mass `mass_kg` >= 1 kg with viscous damping `damping_ns_per_m`; the
    ///   joint encoder reads `x_o / arm_m` when `arm_m` > 0, else 0);
    /// - `material`: `"paper"` (the paper's identified elastomer) or a material name, the same as
    ///   `vlca sim --material` (`"pu90a"`, `"spring-steel"`, `"buna-n90a"`, ...; the older
    ///   `"paper_linear"`, `"steel"`, ... are accepted too);
    /// - `cooling`: liquid cooling on or off; `ambient_c` the ambient temperature;
    /// - `seed`: every random stream; `node_id`: the actuator's CAN node id (1..=15);
    /// - `current_hz`, `force_hz`: loop rates; `telemetry_fd`: the node sends its telemetry as
    ///   one CAN FD frame (`TelemetryFd`) instead of the classic multiplexed `Telemetry` frame;
    /// - `ideal`: the plant is the nominal model the firmware assumes; by default it differs by
    ///   the seed's draw of the simulator's spread (thermal network, current sense; docs/sim.md
    ///   "Spread");
    /// - `instance_seed`: seed of the heartbeat instance nonce; `None` = drawn once per process,
    ///   so two processes with the same `seed` on one bus are told apart (`vlca scan`);
    /// - `rx_queue_depth`: received frames kept for `recv` (oldest dropped beyond it and
    ///   counted in `dropped_frames`), 1..=10^7, default 500 000;
    /// - `plant`: `{path: value}` of `vlca_sim::plant_params::PLANT_PARAMS` (the nominal plant;
    ///   written after `material`, so `elastomer.*` changes that material's numbers);
    /// - `bring_up`: `commissioned` (default: the factory's board) or `raw` (a random power-up
    ///   angle, encoder direction, R and L, and no commissioning data: commission it with
    ///   `Simulator.calibrate` before it enables; docs/sim.md "Bring-up").
    ///
    /// Raises `SimError` for a bad value (`ValueError` for a bad `rx_queue_depth` or `plant`).
    #[staticmethod]
    #[pyo3(signature = (*, output="blocked", mass_kg=10.0, damping_ns_per_m=0.0, arm_m=0.0,
        material="paper", cooling=true, ambient_c=25.0, seed=0, node_id=1,
        current_hz=20_000, force_hz=1_000, telemetry_fd=false, ideal=false, instance_seed=None,
        rx_queue_depth=DEFAULT_QUEUE_DEPTH, plant=None, bring_up="commissioned"))]
    #[allow(clippy::too_many_arguments)]
    fn actuator(
        output: &str,
        mass_kg: f64,
        damping_ns_per_m: f64,
        arm_m: f64,
        material: &str,
        cooling: bool,
        ambient_c: f64,
        seed: u64,
        node_id: u8,
        current_hz: u32,
        force_hz: u32,
        telemetry_fd: bool,
        ideal: bool,
        instance_seed: Option<u64>,
        rx_queue_depth: usize,
        plant: Option<&Bound<'_, PyDict>>,
        bring_up: &str,
    ) -> PyResult<Self> {
        let depth = queue_depth(rx_queue_depth)?;
        let id_seed = instance_seed_of(instance_seed);
        let bring_up = match bring_up {
            "commissioned" => vlca_sim::BringUp::Commissioned,
            "raw" => vlca_sim::BringUp::Raw,
            other => {
                return Err(SimError::new_err(format!(
                    "unknown bring_up `{other}` (commissioned or raw)"
                )))
            }
        };
        let output = match output {
            "blocked" => Output::Blocked,
            "free_mass" => Output::FreeMass {
                mass_kg,
                damping_ns_per_m,
                arm_m,
            },
            other => {
                return Err(SimError::new_err(format!(
                    "unknown output `{other}` (blocked or free_mass)"
                )))
            }
        };
        if !(1..=15).contains(&node_id) {
            return Err(SimError::new_err(format!(
                "node id {node_id} is not an actuator id (1..=15)"
            )));
        }
        let rates = rates_of(current_hz, force_hz)?;
        let mut fw = bring_up.shipped_firmware(
            firmware_config(node_id, rates),
            vlca_sim::sensors::SensorParams::default().hall.present,
        );
        fw.rates.telemetry_fd = telemetry_fd;
        let mut cfg = ActuatorSimConfig {
            output,
            material: parse_material(material)?,
            cooling: cooling_of(cooling, ambient_c)?,
            seed,
            node_id,
            rates,
            firmware: Some(fw),
            spread: if ideal {
                Spread::IDEAL
            } else {
                Spread::TYPICAL
            },
            instance_seed: Some(id_seed),
            bring_up,
            ..ActuatorSimConfig::default()
        };
        apply_plant(&mut cfg, plant)?;
        let sim = ActuatorSim::new(cfg).map_err(sim_err)?;
        Ok(Self::wrap(Backend::Actuator(Box::new(sim)), depth, id_seed))
    }

    /// The two-DOF leg (`vlca_sim::LegSim`): ankle = node 1, knee = node 2, one bus and supply,
    /// `payload_kg` at the hip, at rest at the default hip height. The host (you) sends every
    /// frame; no host controller runs inside. Other arguments as for `actuator`.
    #[staticmethod]
    #[pyo3(signature = (*, payload_kg=10.0, material="paper", cooling=true,
        ambient_c=25.0, seed=0, current_hz=20_000, force_hz=1_000, telemetry_fd=false,
        ideal=false, instance_seed=None, rx_queue_depth=DEFAULT_QUEUE_DEPTH, plant=None))]
    #[allow(clippy::too_many_arguments)]
    fn leg(
        payload_kg: f64,
        material: &str,
        cooling: bool,
        ambient_c: f64,
        seed: u64,
        current_hz: u32,
        force_hz: u32,
        telemetry_fd: bool,
        ideal: bool,
        instance_seed: Option<u64>,
        rx_queue_depth: usize,
        plant: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let depth = queue_depth(rx_queue_depth)?;
        let id_seed = instance_seed_of(instance_seed);
        if !(payload_kg.is_finite() && payload_kg >= 0.0) {
            return Err(SimError::new_err(format!(
                "payload {payload_kg} kg: must be finite and non-negative"
            )));
        }
        let rates = rates_of(current_hz, force_hz)?;
        let links = [Linkage::ankle(), Linkage::knee()];
        let mut fw = [
            leg_firmware_config(ANKLE_NODE_ID, rates, &links[0], TABLE_RANGE_RAD[0]),
            leg_firmware_config(KNEE_NODE_ID, rates, &links[1], TABLE_RANGE_RAD[1]),
        ];
        for c in fw.iter_mut() {
            c.rates.telemetry_fd = telemetry_fd;
        }
        let mut cfg = LegSimConfig {
            payload_kg,
            material: parse_material(material)?,
            cooling: cooling_of(cooling, ambient_c)?,
            seed,
            rates,
            firmware: Some(fw),
            instance_seed: Some(id_seed),
            ..if ideal {
                LegSimConfig::ideal()
            } else {
                LegSimConfig::default()
            }
        };
        apply_plant(&mut cfg, plant)?;
        let sim = LegSim::new(cfg).map_err(sim_err)?;
        Ok(Self::wrap(Backend::Leg(Box::new(sim)), depth, id_seed))
    }

    /// `"actuator"` or `"leg"`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.sim {
            Backend::Actuator(_) => "actuator",
            Backend::Leg(_) => "leg",
        }
    }

    /// The boards' heartbeat instance seed the simulation was built with (the constructor's
    /// `instance_seed`, or the process's draw): a copy built with it is identical.
    #[getter]
    fn instance_seed(&self) -> u64 {
        self.instance_seed
    }

    /// Simulated time, s.
    #[getter]
    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    /// The CAN node ids of the simulated actuators.
    #[getter]
    fn node_ids(&self) -> Vec<u8> {
        self.sim.node_ids()
    }

    /// Whether received telemetry is recorded for `telemetry()` (default true; a long-running
    /// server turns it off so that memory stays bounded).
    #[getter]
    fn record_telemetry(&self) -> bool {
        self.record
    }

    /// Turns the telemetry record on or off (off also discards what was recorded).
    #[setter]
    fn set_record_telemetry(&mut self, on: bool) {
        self.record = on;
        if !on {
            self.telemetry = Columns::default();
        }
    }

    /// Received frames dropped, oldest first, because `recv` was not called: beyond
    /// `rx_queue_depth` (default 500 000) and, should the simulated host port ever fill, there.
    #[getter]
    fn dropped_frames(&self) -> u64 {
        self.dropped + self.sim.host_rx_overflows()
    }

    /// The most frames kept for `recv` (the constructors' `rx_queue_depth`).
    #[getter]
    fn rx_queue_depth(&self) -> usize {
        self.depth
    }

    /// Advances the simulation by `duration_s` seconds, in slices of 50 ms of simulated time
    /// with the GIL released; between slices the received frames are collected and Ctrl-C
    /// raises `KeyboardInterrupt` (the simulation stays where the slice ended).
    fn step(&mut self, py: Python<'_>, duration_s: f64) -> PyResult<()> {
        check_duration(duration_s)?;
        let target = self.sim.time_s() + duration_s;
        loop {
            let until = (self.sim.time_s() + SLICE_S).min(target);
            let sim = &mut self.sim;
            py.detach(|| sim.step_until(until));
            self.collect();
            if until >= target {
                return Ok(());
            }
            py.check_signals()?;
        }
    }

    /// Advances the simulation by `duration_s`, sampling the true state every `1 / sample_hz`
    /// seconds. Returns float64 numpy arrays by name: `time_s`, every `vlca_sim::ActuatorState`
    /// field (for the leg: the `LegState` fields and every actuator field prefixed `ankle_` /
    /// `knee_`), and `bus_v`. At most 10^6 samples per call (`ValueError` beyond: the arrays
    /// would not fit in memory); Ctrl-C raises `KeyboardInterrupt` between 50 ms slices.
    #[pyo3(signature = (duration_s, sample_hz=1000.0))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        duration_s: f64,
        sample_hz: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_duration(duration_s)?;
        if !(sample_hz.is_finite() && sample_hz > 0.0 && sample_hz <= 1.0e6) {
            return Err(SimError::new_err("sample_hz must be in (0, 1e6]"));
        }
        let samples = (duration_s * sample_hz).round();
        if samples > MAX_RUN_SAMPLES {
            return Err(PyValueError::new_err(format!(
                "run({duration_s}, sample_hz={sample_hz}) would return {samples:e} samples; at \
                 most {MAX_RUN_SAMPLES:e} per call: lower sample_hz, or call run() (or step()) \
                 several times"
            )));
        }
        let t0 = self.sim.time_s();
        let n = samples as usize;
        // Samples per slice: about SLICE_S of simulated time, at least one.
        let per_slice = ((SLICE_S * sample_hz).floor() as usize).max(1);
        let mut cols = Columns::default();
        let mut k = 1;
        while k <= n {
            let last = (k + per_slice - 1).min(n);
            let sim = &mut self.sim;
            py.detach(|| {
                for j in k..=last {
                    sim.step_until(t0 + j as f64 / sample_hz);
                    cols.push(&sim.state_row());
                }
            });
            self.collect();
            k = last + 1;
            if k <= n {
                py.check_signals()?;
            }
        }
        let names: Vec<&'static str> = self.sim.state_row().iter().map(|(n, _)| *n).collect();
        cols.take_into(py, &names)
    }

    /// Streams a setpoint profile from the host at `rate_hz` without a Python round trip per
    /// period (`vlca.Simulator.stream` broadcasts and checks the arguments).
    ///
    /// - `kind`: the message of every period (a `Message` variant name); `nodes`: its
    ///   addressees; `names`, `columns`: per node, per field, the `n` values, in
    ///   `columns[node_index * len(names) + field_index]`; `fixed`: fields with one value
    ///   (enumeration names, integers);
    /// - `writes`: `(t_s, arbitration_id, data, is_fd)` frames (parameter writes) sent, in time
    ///   order, before the setpoint of the first period at or after `t_s` from the start;
    /// - `enable`: before anything else, the first setpoint then `Nmt enable` to each node.
    ///
    /// Period `k` sends at `t0 + k / rate_hz` and the simulation ends at `t0 + n / rate_hz`.
    /// Returns the telemetry received (as `telemetry()`). Ctrl-C raises `KeyboardInterrupt`
    /// between 50 ms slices (the simulation stays where the slice ended and the telemetry so
    /// far waits for `telemetry()`). Bad lengths and rates raise `ValueError`, values that do
    /// not encode `EncodeError` (before anything is sent).
    #[pyo3(signature = (kind, nodes, names, columns, n, rate_hz, fixed=None, writes=Vec::new(),
        enable=true, is_fd=false))]
    #[allow(clippy::too_many_arguments)]
    fn stream_native<'py>(
        &mut self,
        py: Python<'py>,
        kind: &str,
        nodes: Vec<u8>,
        names: Vec<String>,
        columns: Vec<PyReadonlyArray1<'py, f64>>,
        n: usize,
        rate_hz: f64,
        fixed: Option<&Bound<'py, PyDict>>,
        writes: Vec<(f64, u32, Vec<u8>, bool)>,
        enable: bool,
        is_fd: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_STREAM_HZ) {
            return Err(PyValueError::new_err(format!(
                "rate_hz {rate_hz}: must be in (0, {MAX_STREAM_HZ}]"
            )));
        }
        if n == 0 || n > MAX_STREAM_PERIODS {
            return Err(PyValueError::new_err(format!(
                "stream of {n} periods: must be 1..={MAX_STREAM_PERIODS} per call (split a \
                 longer profile into several calls)"
            )));
        }
        if nodes.is_empty() || columns.len() != nodes.len() * names.len() {
            return Err(PyValueError::new_err(format!(
                "{} columns for {} node(s) and {} field(s)",
                columns.len(),
                nodes.len(),
                names.len()
            )));
        }
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(columns.len());
        for (c, a) in columns.iter().enumerate() {
            let v = a.as_slice()?;
            let name = &names[c % names.len().max(1)];
            if v.len() != n {
                return Err(PyValueError::new_err(format!(
                    "field {name}: {} values for {n} periods",
                    v.len()
                )));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(crate::errors::EncodeError::new_err(format!(
                    "{kind}: field `{name}` period {k} is {}",
                    v[k]
                )));
            }
            cols.push(v.to_vec());
        }
        let mut base: HashMap<String, Input> = HashMap::new();
        if let Some(fixed) = fixed {
            for (k, v) in fixed.iter() {
                let name: String = k.extract()?;
                let input = crate::input_of(&name, &v)?;
                base.insert(name, input);
            }
        }
        let mut addrs = Vec::with_capacity(nodes.len());
        for &node in &nodes {
            addrs.push(NodeId::new(node).ok_or_else(|| {
                crate::errors::EncodeError::new_err(format!("node {node} is not 0..=15"))
            })?);
        }
        let mut frames = Vec::with_capacity(writes.len());
        let period_s = 1.0 / rate_hz;
        for (t_s, id, data, fd) in writes {
            // A write due after the last period would never be sent.
            if !(t_s.is_finite() && t_s >= 0.0 && t_s < n as f64 * period_s) {
                return Err(PyValueError::new_err(format!(
                    "parameter write at {t_s} s: outside the stream's 0..{} s",
                    n as f64 * period_s
                )));
            }
            frames.push((t_s, frame_from_parts(id, &data, fd)?));
        }
        frames.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut maps: Vec<HashMap<String, Input>> = nodes.iter().map(|_| base.clone()).collect();
        let enable_frames = nodes
            .iter()
            .zip(&addrs)
            .map(|(_, a)| {
                vlca_protocol::encode(*a, &Message::Nmt(vlca_protocol::NmtCommand::Enable), false)
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| crate::errors::EncodeError::new_err(e.to_string()))?;
        let nf = names.len();
        // Encodes period `k` of node `i` (the maps keep their keys, only values change).
        let encode_at = move |maps: &mut [HashMap<String, Input>],
                              cols: &[Vec<f64>],
                              i: usize,
                              k: usize|
              -> Result<CanFrame, String> {
            let map = &mut maps[i];
            for (j, name) in names.iter().enumerate() {
                let x = cols[i * nf + j][k];
                match map.get_mut(name) {
                    Some(slot) => *slot = Input::Float(x),
                    None => {
                        map.insert(name.clone(), Input::Float(x));
                    }
                }
            }
            let msg = message_from_fields(kind, map).map_err(|e| e.to_string())?;
            vlca_protocol::encode(addrs[i], &msg, is_fd)
                .map_err(|e| format!("{kind} to node {}: {e}", addrs[i].raw()))
        };
        // Period 0 encodes before anything is sent, so a bad kind or field changes nothing.
        for i in 0..nodes.len() {
            encode_at(&mut maps, &cols, i, 0).map_err(crate::errors::EncodeError::new_err)?;
        }
        let t0 = self.sim.time_s();
        let per_slice = ((SLICE_S * rate_hz).floor() as usize).max(1);
        let mut k = 0;
        let mut w = 0;
        while k < n {
            let end = (k + per_slice).min(n);
            let sim = &mut self.sim;
            let (maps_ref, cols_ref, frames_ref) = (&mut maps, &cols, &frames);
            let enc = &encode_at;
            let en = &enable_frames;
            let res: Result<(), String> = py.detach(|| {
                for j in k..end {
                    let rel = j as f64 * period_s;
                    // The tolerance keeps a write at exactly k / rate_hz in period k.
                    while w < frames_ref.len() && frames_ref[w].0 <= rel + 1e-9 * period_s {
                        sim.send(frames_ref[w].1).map_err(|e| e.to_string())?;
                        w += 1;
                    }
                    for i in 0..maps_ref.len() {
                        let f = enc(maps_ref, cols_ref, i, j)?;
                        sim.send(f).map_err(|e| e.to_string())?;
                    }
                    if j == 0 && enable {
                        for f in en {
                            sim.send(*f).map_err(|e| e.to_string())?;
                        }
                    }
                    sim.step_until(t0 + (j + 1) as f64 * period_s);
                }
                Ok(())
            });
            self.collect();
            res.map_err(SimError::new_err)?;
            k = end;
            if k < n {
                py.check_signals()?;
            }
        }
        self.telemetry.take_into(py, &TELEMETRY_COLUMNS)
    }

    /// Sends a frame from the host: `(arbitration_id, data, is_fd)`. It reaches the nodes
    /// through the simulated bus on the next steps. Raises `FrameError` or `SimError` (the bus
    /// refused it: its transmit queue is full).
    fn send(&mut self, arbitration_id: u32, data: &[u8], is_fd: bool) -> PyResult<()> {
        let f = frame_from_parts(arbitration_id, data, is_fd)?;
        self.sim.send(f).map_err(sim_err)
    }

    /// The next frame the host received, as `(arbitration_id, data, is_fd, time_s)`, or `None`.
    #[allow(clippy::type_complexity)]
    fn recv<'py>(
        &mut self,
        py: Python<'py>,
    ) -> Option<(u16, Bound<'py, pyo3::types::PyBytes>, bool, f64)> {
        self.collect();
        self.queue.pop_front().map(|(t, f)| {
            let (id, data, fd): FrameTuple<'py> = frame_to_tuple(py, &f);
            (id, data, fd, t as f64 * 1e-9)
        })
    }

    /// The node telemetry received since the last call, as float64 numpy arrays:
    /// `time_s` (arrival), `node`, and every `TelemetrySnapshot` field (`force_n`,
    /// `load_cell_n`, ..., `state`, `mode`, `controller`, `fault` as numbers). Classic frames
    /// are merged per node as a host would (`TelemetrySnapshot::merge`): one row per frame, slow
    /// fields holding their last value.
    fn telemetry<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.collect();
        self.telemetry.take_into(py, &TELEMETRY_COLUMNS)
    }

    /// The true state now, `{field: float}` (the same names as `run`).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, v) in self.sim.state_row() {
            d.set_item(name, v)?;
        }
        Ok(d)
    }

    /// Sets the external force on a free-mass actuator output, N (a push; a hammer is a short
    /// pulse). For the leg: the force on the hip, `(fx_n, fy_n)`.
    #[pyo3(signature = (force_n, fy_n=None))]
    fn set_external_force_n(&mut self, force_n: f64, fy_n: Option<f64>) -> PyResult<()> {
        let fy = fy_n.unwrap_or(0.0);
        if !(force_n.is_finite() && fy.is_finite()) {
            return Err(SimError::new_err("force must be finite"));
        }
        match &mut self.sim {
            Backend::Actuator(s) if fy_n.is_none() => s.set_external_force_n(force_n),
            Backend::Actuator(_) => {
                return Err(SimError::new_err("an actuator output takes one force"))
            }
            Backend::Leg(s) => {
                s.external_force[0] = force_n;
                s.external_force[1] = fy;
            }
        }
        Ok(())
    }

    /// Bus counters: frames, bits, busy_ns, dropped, error_frames, retransmissions,
    /// undetected_corrupted, duplicated, reordered, queue_overflows, peak_tec, peak_rec,
    /// bus_off_events, recoveries.
    fn bus_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.sim.bus_stats();
        let d = PyDict::new(py);
        d.set_item("frames", s.frames)?;
        d.set_item("bits", s.bits)?;
        d.set_item("busy_ns", s.busy_ns)?;
        d.set_item("dropped", s.dropped)?;
        d.set_item("error_frames", s.error_frames)?;
        d.set_item("retransmissions", s.retransmissions)?;
        d.set_item("undetected_corrupted", s.undetected_corrupted)?;
        d.set_item("duplicated", s.duplicated)?;
        d.set_item("reordered", s.reordered)?;
        d.set_item("queue_overflows", s.queue_overflows)?;
        d.set_item("peak_tec", s.peak_tec)?;
        d.set_item("peak_rec", s.peak_rec)?;
        d.set_item("bus_off_events", s.bus_off_events)?;
        d.set_item("recoveries", s.recoveries)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Sim({}, nodes={:?}, time_s={:.6})",
            self.kind(),
            self.sim.node_ids(),
            self.sim.time_s()
        )
    }
}

/// The Rust side of the sweep bench's comparison (`host/python/bench/sweep_bench.py`): the loop
/// of `cargo bench -p vlca-sim --bench throughput` for the same simulator `vlca.Simulator(seed,
/// ideal=False)` builds: Enable, then a `force_n` setpoint every 1 ms for `duration_s`, received
/// frames drained, timed in Rust with the GIL released. Returns simulated seconds per wall
/// second.
#[pyfunction]
#[pyo3(signature = (duration_s, force_n=500.0, seed=0))]
pub fn rust_stream_rate(py: Python<'_>, duration_s: f64, force_n: f32, seed: u64) -> PyResult<f64> {
    check_duration(duration_s)?;
    if duration_s > 1.0e4 {
        return Err(PyValueError::new_err("duration_s: at most 1e4 s"));
    }
    let node = NodeId::actuator(1).ok_or_else(|| SimError::new_err("node 1"))?;
    let rates = Rates::default();
    let cfg = ActuatorSimConfig {
        seed,
        firmware: Some(firmware_config(1, rates)),
        instance_seed: Some(instance_seed_of(None)),
        ..ActuatorSimConfig::default()
    };
    let mut sim = ActuatorSim::new(cfg).map_err(sim_err)?;
    let set = vlca_protocol::encode(node, &Message::ForceSetpoint { force_n, ff_n: 0.0 }, false)
        .map_err(sim_err)?;
    let enable = vlca_protocol::encode(
        node,
        &Message::Nmt(vlca_protocol::NmtCommand::Enable),
        false,
    )
    .map_err(sim_err)?;
    py.detach(|| -> Result<f64, vlca_sim::SimError> {
        let start = std::time::Instant::now();
        let n = (duration_s * 1e3).round() as u64;
        sim.send(set)?;
        sim.send(enable)?;
        for k in 1..=n {
            sim.step_until(k as f64 * 1e-3);
            sim.send(set)?;
            while sim.recv().is_some() {}
        }
        Ok(duration_s / start.elapsed().as_secs_f64())
    })
    .map_err(sim_err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_protocol::{ControlMode, FaultCode, ForceController, NodeState, NodeStatus};

    #[test]
    fn fast_row_is_the_schema_row() {
        let mut snaps = vec![TelemetrySnapshot::default()];
        // Every enumeration member and values of both signs, through the wire (so they are
        // what a decoded frame holds).
        for k in 0..40u16 {
            let x = f32::from(k) * 13.7 - 250.0;
            let s = TelemetrySnapshot {
                force_n: x,
                load_cell_n: -x,
                motor_pos_rad: x * 0.01,
                motor_vel_rad_s: x * 0.3,
                joint_pos_rad: x * 0.001,
                joint_vel_rad_s: -x * 0.002,
                i_q_a: x * 0.02,
                bus_v: 48.0 + x * 0.01,
                winding_temp_c: 25.0 + x * 0.1,
                housing_temp_c: 25.0 - x * 0.05,
                time_to_derate_s: f32::from(k),
                command_age_s: f32::from(k) * 1e-3,
                sequence: k * 1000,
                status: NodeStatus {
                    state: NodeState::ALL[usize::from(k) % NodeState::ALL.len()],
                    mode: ControlMode::ALL[usize::from(k) % ControlMode::ALL.len()],
                    controller: ForceController::ALL[usize::from(k) % ForceController::ALL.len()],
                    fault: FaultCode::ALL[usize::from(k) % FaultCode::ALL.len()],
                },
            };
            let node = NodeId::actuator(1).unwrap();
            let f = vlca_protocol::encode(node, &Message::TelemetryFd(s), true).unwrap();
            match vlca_protocol::decode(&f).unwrap().1 {
                Message::TelemetryFd(d) => snaps.push(d),
                other => panic!("{other:?}"),
            }
        }
        for s in &snaps {
            let slow = telemetry_row(1.5, 3, s);
            let fast = telemetry_values(1.5, 3, s);
            let names: Vec<&str> = slow.iter().map(|(n, _)| *n).collect();
            assert_eq!(names, TELEMETRY_COLUMNS);
            for ((n, a), b) in slow.iter().zip(fast) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n}");
            }
        }
    }
}
