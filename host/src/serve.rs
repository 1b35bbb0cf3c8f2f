//! Serving simulated actuators on a bus, paced to the wall clock: what `vlca sim` runs.
//!
//! The serve loop is written against the small [`ServedSim`] trait; [`vlca_sim::ActuatorSim`]
//! (one actuator) and [`vlca_sim::LegSim`] (the two-DOF leg) implement it here.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use std::collections::VecDeque;

use vlca_protocol::CanFrame;
use vlca_sim::bus::BusError;
use vlca_sim::spread::Spread;
use vlca_sim::SimError;
use vlca_sim::{
    ActuatorSim, ActuatorSimConfig, Cooling, ElastomerChoice, LegSim, LegSimConfig, Material,
};

use crate::error::{HostError, Result};
use crate::transport::Transport;

/// A simulation that exchanges frames with a host.
pub trait ServedSim: Send {
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Advances to at least `t_s`.
    fn step_until(&mut self, t_s: f64);
    /// Queues a frame from the host onto the simulated bus; `Ok(false)` when the host's
    /// transmit queue is full (try again after stepping), like a CAN controller's mailbox.
    fn send(&mut self, frame: CanFrame) -> Result<bool>;
    /// Next frame the simulated nodes sent to the host.
    fn recv(&mut self) -> Option<CanFrame>;
    /// True winding temperatures of the simulated actuators, °C.
    fn winding_temps_c(&self) -> Vec<f64>;
    /// Node ids served.
    fn node_ids(&self) -> Vec<u8>;
}

impl ServedSim for ActuatorSim {
    fn time_s(&self) -> f64 {
        ActuatorSim::time_s(self)
    }
    fn step_until(&mut self, t_s: f64) {
        ActuatorSim::step_until(self, t_s);
    }
    fn send(&mut self, frame: CanFrame) -> Result<bool> {
        match ActuatorSim::send(self, frame) {
            Ok(()) => Ok(true),
            Err(SimError::Bus(BusError::QueueFull(_))) => Ok(false),
            Err(e) => Err(HostError::Sim(e.to_string())),
        }
    }
    fn recv(&mut self) -> Option<CanFrame> {
        ActuatorSim::recv(self)
    }
    fn winding_temps_c(&self) -> Vec<f64> {
        vec![self.state().winding_c]
    }
    fn node_ids(&self) -> Vec<u8> {
        vec![self.node().config().node_id]
    }
}

impl ServedSim for LegSim {
    fn time_s(&self) -> f64 {
        LegSim::time_s(self)
    }
    fn step_until(&mut self, t_s: f64) {
        LegSim::step_until(self, t_s);
    }
    fn send(&mut self, frame: CanFrame) -> Result<bool> {
        match LegSim::send(self, frame) {
            Ok(()) => Ok(true),
            Err(SimError::Bus(BusError::QueueFull(_))) => Ok(false),
            Err(e) => Err(HostError::Sim(e.to_string())),
        }
    }
    fn recv(&mut self) -> Option<CanFrame> {
        LegSim::recv(self)
    }
    fn winding_temps_c(&self) -> Vec<f64> {
        (0..2)
            .filter_map(|i| self.actuator(i).map(|a| a.winding_c))
            .collect()
    }
    fn node_ids(&self) -> Vec<u8> {
        vec![vlca_sim::ANKLE_NODE_ID, vlca_sim::KNEE_NODE_ID]
    }
}

/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub enum SimKind {
    /// One actuator with its output blocked (identification, force control).
    Actuator {
        /// Node id.
        node_id: u8,
    },
    /// The two-DOF leg (ankle = node 1, knee = node 2) with a payload at the hip.
    Leg {
        /// Payload, kg.
        payload_kg: f64,
    },
}

/// Options of a simulated setup.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSetup {
    /// Actuator or leg.
    pub kind: SimKind,
    /// Liquid cooling on.
    pub cooling: bool,
    /// Elastomer material; `None` = the paper's identified linear model.
    pub material: Option<Material>,
    /// Seed (sensor noise, and the plant's draw of the simulator's spread).
    pub seed: u64,
    /// The nominal plant the firmware assumes, without the spread (docs/sim.md, "Spread").
    pub ideal: bool,
}

/// Material names accepted on the command line.
pub const MATERIALS: [(&str, Material); 8] = [
    ("spring-steel", Material::SpringSteel),
    ("pu90a", Material::Polyurethane90A),
    ("silicone70a-reinforced", Material::ReinforcedSilicone70A),
    ("buna-n90a", Material::BunaN90A),
    ("viton75a", Material::Viton75A),
    ("pu80a", Material::Polyurethane80A),
    ("epdm80a", Material::Epdm80A),
    ("silicone90a", Material::Silicone90A),
];

/// Parses a material name (`paper` = the identified linear model).
pub fn parse_material(name: &str) -> Result<Option<Material>> {
    if name == "paper" {
        return Ok(None);
    }
    MATERIALS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, m)| Some(*m))
        .ok_or_else(|| {
            let names: Vec<&str> = MATERIALS.iter().map(|(n, _)| *n).collect();
            HostError::Input(format!(
                "unknown material `{name}` (paper, {})",
                names.join(", ")
            ))
        })
}

/// Builds the simulation.
pub fn build(setup: &SimSetup) -> Result<Box<dyn ServedSim>> {
    let cooling = if setup.cooling {
        Cooling::on()
    } else {
        Cooling::off()
    };
    let material = match setup.material {
        None => ElastomerChoice::PaperLinear,
        Some(m) => ElastomerChoice::Installed(m),
    };
    let sim_err = |e: vlca_sim::SimError| HostError::Sim(e.to_string());
    Ok(match setup.kind {
        SimKind::Actuator { node_id } => Box::new(
            ActuatorSim::new(ActuatorSimConfig {
                node_id,
                cooling,
                material,
                seed: setup.seed,
                spread: if setup.ideal {
                    Spread::IDEAL
                } else {
                    Spread::TYPICAL
                },
                ..ActuatorSimConfig::default()
            })
            .map_err(sim_err)?,
        ),
        SimKind::Leg { payload_kg } => Box::new(
            LegSim::new(LegSimConfig {
                payload_kg,
                cooling,
                material,
                seed: setup.seed,
                ..if setup.ideal {
                    LegSimConfig::ideal()
                } else {
                    LegSimConfig::default()
                }
            })
            .map_err(sim_err)?,
        ),
    })
}

/// How the serve loop runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServeOptions {
    /// Simulated time advanced per slice, s (frames are exchanged between slices).
    pub slice_s: f64,
    /// Simulated seconds per wall second (1 = real time).
    pub speed: f64,
    /// Stop after this much simulated time; `None` = until `stop` is set.
    pub duration_s: Option<f64>,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            // 0.5 ms: two slices per 1 kHz control cycle keep the added latency below a cycle.
            slice_s: 5e-4,
            speed: 1.0,
            duration_s: None,
        }
    }
}

/// Counters of a serve run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ServeStats {
    /// Simulated time served, s.
    pub sim_time_s: f64,
    /// Frames from the host into the simulation.
    pub frames_in: u64,
    /// Frames from the simulation to the host.
    pub frames_out: u64,
    /// Largest lag behind the wall clock, s.
    pub max_lag_s: f64,
    /// Peak true winding temperature per actuator, °C.
    pub peak_winding_c: Vec<f64>,
}

/// Busy-waits for the last part of a wait (sleep wake-ups cost ~80 us on these VMs).
const SPIN: Duration = Duration::from_micros(150);

/// Serves `sim` on `bus` until `stop` is set or the duration is reached.
pub fn serve(
    sim: &mut dyn ServedSim,
    bus: &mut dyn Transport,
    opts: &ServeOptions,
    stop: &AtomicBool,
    mut on_slice: impl FnMut(&ServeStats),
) -> Result<ServeStats> {
    let mut stats = ServeStats {
        peak_winding_c: sim.winding_temps_c(),
        ..ServeStats::default()
    };
    let t0 = sim.time_s();
    let wall0 = Instant::now();
    let speed = if opts.speed > 0.0 { opts.speed } else { 1.0 };
    let slice = opts.slice_s.max(1e-4);
    let mut k: u64 = 0;
    // Frames from the host wait here while the simulated host mailbox is full.
    let mut pending: VecDeque<CanFrame> = VecDeque::new();
    while !stop.load(Ordering::Relaxed) {
        k += 1;
        let target = t0 + slice * k as f64;
        if let Some(d) = opts.duration_s {
            if target - t0 > d + 1e-9 {
                break;
            }
        }
        // Frames that arrived while we waited enter the simulated bus now.
        while let Some(f) = bus.try_recv()? {
            pending.push_back(f);
        }
        while let Some(f) = pending.front().copied() {
            if !sim.send(f)? {
                break;
            }
            pending.pop_front();
            stats.frames_in += 1;
        }
        sim.step_until(target);
        while let Some(f) = sim.recv() {
            bus.send(&f)?;
            stats.frames_out += 1;
        }
        for (p, t) in stats.peak_winding_c.iter_mut().zip(sim.winding_temps_c()) {
            *p = p.max(t);
        }
        stats.sim_time_s = target - t0;
        on_slice(&stats);
        let due = wall0 + Duration::from_secs_f64((target - t0) / speed);
        let now = Instant::now();
        if now > due {
            stats.max_lag_s = stats.max_lag_s.max((now - due).as_secs_f64());
            continue;
        }
        // Sleep most of the wait, polling the bus; spin the rest.
        loop {
            let now = Instant::now();
            if now >= due {
                break;
            }
            if let Some(f) = bus.try_recv()? {
                pending.push_back(f);
                continue;
            }
            let left = due - now;
            if left > SPIN {
                std::thread::sleep((left - SPIN).min(Duration::from_micros(100)));
            } else {
                std::hint::spin_loop();
            }
        }
    }
    Ok(stats)
}
