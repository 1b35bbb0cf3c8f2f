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
    MultiActuatorSim,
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
    /// Frames waiting in the simulated host endpoint's transmit queue (the one on the wire
    /// included).
    fn host_pending(&self) -> usize;
    /// True winding temperatures of the simulated actuators, °C.
    fn winding_temps_c(&self) -> Vec<f64>;
    /// Node ids served.
    fn node_ids(&self) -> Vec<u8>;
}

/// A simulator's answer to a sent frame: taken (true), refused by a full host queue (false, a
/// sender that outran the bus), or an error.
fn accepted(r: std::result::Result<(), SimError>) -> Result<bool> {
    match r {
        Ok(()) => Ok(true),
        Err(SimError::Bus(BusError::QueueFull(_))) => Ok(false),
        Err(e) => Err(HostError::Sim(e.to_string())),
    }
}

impl ServedSim for ActuatorSim {
    fn time_s(&self) -> f64 {
        ActuatorSim::time_s(self)
    }
    fn step_until(&mut self, t_s: f64) {
        ActuatorSim::step_until(self, t_s);
    }
    fn send(&mut self, frame: CanFrame) -> Result<bool> {
        accepted(ActuatorSim::send(self, frame))
    }
    fn recv(&mut self) -> Option<CanFrame> {
        ActuatorSim::recv(self)
    }
    fn host_pending(&self) -> usize {
        ActuatorSim::host_pending(self)
    }
    fn winding_temps_c(&self) -> Vec<f64> {
        vec![self.state().winding_c]
    }
    fn node_ids(&self) -> Vec<u8> {
        vec![self.node().config().node_id]
    }
}

impl ServedSim for vlca_sim::update::UpdatableActuators {
    fn time_s(&self) -> f64 {
        vlca_sim::WorldSim::time_s(self)
    }
    fn step_until(&mut self, t_s: f64) {
        vlca_sim::WorldSim::step_until(self, t_s);
    }
    fn send(&mut self, frame: CanFrame) -> Result<bool> {
        accepted(vlca_sim::WorldSim::send(self, frame))
    }
    fn recv(&mut self) -> Option<CanFrame> {
        vlca_sim::WorldSim::recv(self)
    }
    fn host_pending(&self) -> usize {
        vlca_sim::WorldSim::host_pending(self)
    }
    fn winding_temps_c(&self) -> Vec<f64> {
        (0..self.len())
            .filter_map(|i| self.state(i).map(|s| s.winding_c))
            .collect()
    }
    fn node_ids(&self) -> Vec<u8> {
        (0..self.len())
            .filter_map(|i| self.core(i).map(|n| n.node().config().node_id))
            .collect()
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
        accepted(LegSim::send(self, frame))
    }
    fn recv(&mut self) -> Option<CanFrame> {
        LegSim::recv(self)
    }
    fn host_pending(&self) -> usize {
        LegSim::host_pending(self)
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

impl ServedSim for MultiActuatorSim {
    fn time_s(&self) -> f64 {
        MultiActuatorSim::time_s(self)
    }
    fn step_until(&mut self, t_s: f64) {
        MultiActuatorSim::step_until(self, t_s);
    }
    fn send(&mut self, frame: CanFrame) -> Result<bool> {
        accepted(MultiActuatorSim::send(self, frame))
    }
    fn recv(&mut self) -> Option<CanFrame> {
        MultiActuatorSim::recv(self)
    }
    fn host_pending(&self) -> usize {
        MultiActuatorSim::host_pending(self)
    }
    fn winding_temps_c(&self) -> Vec<f64> {
        (0..self.len())
            .filter_map(|i| self.state(i).map(|s| s.winding_c))
            .collect()
    }
    fn node_ids(&self) -> Vec<u8> {
        (0..self.len())
            .filter_map(|i| self.node(i).map(|n| n.config().node_id))
            .collect()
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
    /// One raw actuator as the assembly line ships it (docs/sim.md "Bring-up"): its output
    /// free, a random power-up angle, encoder direction, R and L, and no commissioning data,
    /// so it must be commissioned (`vlca calibrate`) before it enables.
    Bringup {
        /// Node id.
        node_id: u8,
    },
    /// Several actuators with their outputs blocked on one shared bus
    /// ([`vlca_sim::MultiActuatorSim`]): one bus of a robot.
    Actuators {
        /// Their node ids (1..=15 of them).
        node_ids: Vec<u8>,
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
    /// Seed of the nodes' heartbeat instance nonces; `None` = from `seed`. A simulator that
    /// shares a bus with others takes [`vlca_sim::scheduler::process_instance_seed`], so that
    /// two with one physics seed still show up as two (the seed decides the physics, not the
    /// identity).
    pub instance_seed: Option<u64>,
    /// Boards that take firmware updates over the bus, trusting this Ed25519 public key
    /// ([`updatable_factory`]); actuators only.
    pub update_key: Option<[u8; 32]>,
}

/// What an updatable served board carries: the small flash layout (16 KiB active), an
/// STM32G431, and a sealed 4 KiB image of version 1.0.0 (docs/flashing.md, "Update over the
/// bus").
pub fn updatable_factory(public_key: [u8; 32]) -> vlca_sim::update::FactoryImage {
    vlca_sim::update::FactoryImage {
        layout: vlca_sim::update::Layout::SMALL,
        chip: vlca_image::ChipId::Stm32g431cb,
        public_key,
        image_len: 4096,
        version: [1, 0, 0],
    }
}

/// Parses a material name: `paper` (the identified linear model) or a
/// [`vlca_sim::Material::name`], the one table the CLI and the Python package share.
pub fn parse_material(name: &str) -> Result<Option<Material>> {
    match ElastomerChoice::from_name(name) {
        Some(ElastomerChoice::PaperLinear) => Ok(None),
        Some(ElastomerChoice::Installed(m)) => Ok(Some(m)),
        // `from_name` names no custom model; the arm keeps the match total.
        Some(ElastomerChoice::Custom(_)) | None => Err(HostError::Input(format!(
            "unknown material `{name}` ({})",
            ElastomerChoice::names()
        ))),
    }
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
    // What every served actuator shares; each kind below sets its node id or bring-up.
    let actuator = ActuatorSimConfig {
        cooling,
        material,
        seed: setup.seed,
        instance_seed: setup.instance_seed,
        spread: if setup.ideal {
            Spread::IDEAL
        } else {
            Spread::TYPICAL
        },
        ..ActuatorSimConfig::default()
    };
    if let Some(key) = setup.update_key {
        let node_ids = match setup.kind {
            SimKind::Actuator { node_id } => vec![node_id],
            SimKind::Actuators { ref node_ids } => node_ids.clone(),
            _ => {
                return Err(HostError::Input(
                    "--update-key serves updatable actuators (--model actuator or --nodes N)"
                        .into(),
                ))
            }
        };
        return Ok(Box::new(
            vlca_sim::update::updatable_actuators(actuator, &node_ids, updatable_factory(key))
                .map_err(sim_err)?,
        ));
    }
    Ok(match setup.kind {
        SimKind::Actuator { node_id } => Box::new(
            ActuatorSim::new(ActuatorSimConfig {
                node_id,
                ..actuator
            })
            .map_err(sim_err)?,
        ),
        SimKind::Bringup { node_id } => Box::new(
            ActuatorSim::new(ActuatorSimConfig {
                node_id,
                bring_up: vlca_sim::BringUp::Raw,
                output: vlca_sim::Output::FreeMass {
                    mass_kg: 5.0,
                    damping_ns_per_m: 200.0,
                    arm_m: 0.0458,
                },
                ..actuator
            })
            .map_err(sim_err)?,
        ),
        SimKind::Actuators { ref node_ids } => {
            Box::new(MultiActuatorSim::new(actuator, node_ids).map_err(sim_err)?)
        }
        SimKind::Leg { payload_kg } => Box::new(
            LegSim::new(LegSimConfig {
                payload_kg,
                cooling,
                material,
                seed: setup.seed,
                instance_seed: setup.instance_seed,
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
    /// Frames from the host side dropped because their sender's queue was full: the sender
    /// outran the simulated bus, as a flooding CAN controller overflows its own transmit buffer.
    pub frames_dropped: u64,
    /// Emergency stops that came on the virtual bus's emergency lane.
    pub estops_on_lane: u64,
    /// Most host-side frames waiting at once, over every sender.
    pub max_queued: usize,
    /// Largest lag behind the wall clock, s.
    pub max_lag_s: f64,
    /// Peak true winding temperature per actuator, °C.
    pub peak_winding_c: Vec<f64>,
}

/// Frames one sender may have waiting: a CAN controller's transmit FIFO, generous enough for a
/// tool's burst (`vlca param list` reads every parameter at once).
pub const STATION_DEPTH: usize = 256;
/// Senders tracked at once: every participant the virtual bus admits, the emergency lane, and
/// room for senders that left.
pub const MAX_STATIONS: usize = 64;
/// Frames kept in the simulated host endpoint's own FIFO. Host-side frames wait in their
/// sender's queue and enter it in arbitration order, so a frame that wins arbitration waits
/// behind at most this many.
pub const HOST_MAILBOX: usize = 2;
/// Simulated time between refills of the host endpoint while frames wait, s: a classic frame
/// takes 47 to 135 us at 1 Mbit/s, so the mailbox rarely runs dry and never blocks a winner long.
pub const REFILL_S: f64 = 5e-5;
/// Frames taken from the transport per slice at most: a receive loop that a flood can never
/// end would stop the simulation (the transport's own buffer holds the rest).
pub const MAX_RX_PER_SLICE: usize = 16_384;

/// The host side of the simulated bus: every sender on the transport as its own station, with
/// its own bounded FIFO, and arbitration between the stations' head frames by identifier, as on
/// a CAN wire. A flood from one sender fills only that sender's queue (and is dropped there,
/// counted), so another sender's emergency stop or disable goes out next.
#[derive(Debug, Default)]
pub struct Stations {
    queues: Vec<(u64, VecDeque<CanFrame>)>,
    queued: usize,
    /// Frames dropped because their station's queue was full, or no station was free.
    pub dropped: u64,
    /// Most frames waiting at once.
    pub max_queued: usize,
}

impl Stations {
    /// Queues `frame` from sender `origin`; false when it was dropped.
    pub fn push(&mut self, origin: u64, frame: CanFrame) -> bool {
        let i = match self.queues.iter().position(|(o, _)| *o == origin) {
            Some(i) => i,
            None => {
                if self.queues.len() >= MAX_STATIONS {
                    // Forget a sender with nothing waiting; with none, the bus is saturated
                    // by more senders than it admits.
                    match self.queues.iter().position(|(_, q)| q.is_empty()) {
                        Some(j) => {
                            self.queues.swap_remove(j);
                        }
                        None => {
                            self.dropped += 1;
                            return false;
                        }
                    }
                }
                self.queues.push((origin, VecDeque::new()));
                self.queues.len() - 1
            }
        };
        let Some((_, q)) = self.queues.get_mut(i) else {
            self.dropped += 1;
            return false;
        };
        if q.len() >= STATION_DEPTH {
            self.dropped += 1;
            return false;
        }
        q.push_back(frame);
        self.queued += 1;
        self.max_queued = self.max_queued.max(self.queued);
        true
    }

    /// The arbitration winner: the lowest identifier among the stations' head frames (ties go
    /// to the station that joined first).
    pub fn peek(&self) -> Option<CanFrame> {
        self.queues
            .iter()
            .filter_map(|(_, q)| q.front())
            .min_by_key(|f| f.id().raw())
            .copied()
    }

    /// Removes the arbitration winner.
    pub fn pop(&mut self) -> Option<CanFrame> {
        let (_, q) = self
            .queues
            .iter_mut()
            .filter(|(_, q)| !q.is_empty())
            .min_by_key(|(_, q)| q.front().map_or(u16::MAX, |f| f.id().raw()))?;
        let f = q.pop_front()?;
        self.queued -= 1;
        Some(f)
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        self.queued
    }

    /// True when no frame waits.
    pub fn is_empty(&self) -> bool {
        self.queued == 0
    }
}

/// Busy-waits for the last part of a wait (sleep wake-ups cost ~80 us on these VMs).
const SPIN: Duration = Duration::from_micros(150);

/// Takes one frame from the transport into the stations; false when none waits. Frames of the
/// emergency lane are also repeated on the bus, so that recorders and monitors see them.
fn take_one(
    bus: &mut dyn Transport,
    stations: &mut Stations,
    stats: &mut ServeStats,
) -> Result<bool> {
    let Some((origin, f)) = bus.try_recv_from()? else {
        return Ok(false);
    };
    if origin == crate::transport::ESTOP_LANE_ORIGIN {
        stats.estops_on_lane += 1;
        bus.send(&f)?;
    }
    stations.push(origin, f);
    Ok(true)
}

/// Moves arbitration winners into the simulated host endpoint until it holds [`HOST_MAILBOX`].
fn refill(sim: &mut dyn ServedSim, stations: &mut Stations, stats: &mut ServeStats) -> Result<()> {
    while sim.host_pending() < HOST_MAILBOX {
        let Some(f) = stations.peek() else {
            break;
        };
        if !sim.send(f)? {
            break;
        }
        stations.pop();
        stats.frames_in += 1;
    }
    Ok(())
}

/// Serves `sim` on `bus` until `stop` is set or the duration is reached.
///
/// Every slice takes the frames the transport holds into [`Stations`], steps the simulation,
/// refilling the host endpoint in arbitration order every [`REFILL_S`] while frames wait, then
/// forwards what the nodes sent, and waits for the wall clock (`speed`).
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
    let speed = if opts.speed > 0.0 && opts.speed.is_finite() {
        opts.speed
    } else {
        1.0
    };
    let slice = if opts.slice_s.is_finite() {
        opts.slice_s.max(1e-4)
    } else {
        5e-4
    };
    let mut k: u64 = 0;
    let mut stations = Stations::default();
    while !stop.load(Ordering::Relaxed) {
        k += 1;
        let target = t0 + slice * k as f64;
        if let Some(d) = opts.duration_s {
            if target - t0 > d + 1e-9 {
                break;
            }
        }
        for _ in 0..MAX_RX_PER_SLICE {
            if !take_one(bus, &mut stations, &mut stats)? {
                break;
            }
        }
        loop {
            refill(sim, &mut stations, &mut stats)?;
            let now = sim.time_s();
            if now >= target - 1e-12 {
                break;
            }
            let next = if stations.is_empty() {
                target
            } else {
                (now + REFILL_S).min(target)
            };
            sim.step_until(next);
        }
        while let Some(f) = sim.recv() {
            bus.send(&f)?;
            stats.frames_out += 1;
        }
        for (p, t) in stats.peak_winding_c.iter_mut().zip(sim.winding_temps_c()) {
            *p = p.max(t);
        }
        stats.frames_dropped = stations.dropped;
        stats.max_queued = stations.max_queued;
        stats.sim_time_s = target - t0;
        on_slice(&stats);
        let due = wall0 + Duration::from_secs_f64((target - t0) / speed);
        let now = Instant::now();
        if now > due {
            stats.max_lag_s = stats.max_lag_s.max((now - due).as_secs_f64());
            continue;
        }
        // Sleep most of the wait, taking frames as they come; spin the rest.
        let mut taken = 0usize;
        loop {
            let now = Instant::now();
            if now >= due {
                break;
            }
            if taken < MAX_RX_PER_SLICE && take_one(bus, &mut stations, &mut stats)? {
                taken += 1;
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
    stats.frames_dropped = stations.dropped;
    stats.max_queued = stations.max_queued;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;
    use std::sync::Arc;
    use vlca_protocol::{decode, encode, FaultCode, Message, NodeId};

    use crate::transport::TransportError;

    fn frame(id: u16) -> CanFrame {
        CanFrame::from_parts(id, &[0xAA; 8], false).unwrap()
    }

    #[test]
    fn stations_keep_each_senders_order_and_arbitrate_between_them() {
        let mut s = Stations::default();
        assert!(s.push(1, frame(0x300)));
        assert!(s.push(1, frame(0x100)));
        assert!(s.push(2, frame(0x200)));
        let ids: Vec<u16> = std::iter::from_fn(|| s.pop())
            .map(|f| f.id().raw())
            .collect();
        // 0x200 beats sender 1's head (0x300); sender 1's 0x100 never overtakes its own 0x300.
        assert_eq!(ids, [0x200, 0x300, 0x100]);
        assert!(s.is_empty());
    }

    #[test]
    fn a_full_station_drops_its_own_frames_only() {
        let mut s = Stations::default();
        for _ in 0..STATION_DEPTH + 10 {
            s.push(7, frame(0x7FF));
        }
        assert_eq!(s.dropped, 10);
        assert!(s.push(8, frame(0x001)), "another sender still gets in");
        assert_eq!(s.pop().map(|f| f.id().raw()), Some(0x001));
        assert_eq!(s.len(), STATION_DEPTH);
        // More senders than the bus admits: the newest is refused, the count says so.
        for o in 100..100 + MAX_STATIONS as u64 {
            s.push(o, frame(0x500));
        }
        assert!(s.dropped > 10);
    }

    /// A transport that floods: an endless run of 8-byte id-0x7FF frames from one sender, and,
    /// once the simulated time passes `estop_at_s`, one emergency stop from another sender
    /// queued behind `behind` more flood frames. It records when the node's fault frame came.
    struct FloodBus {
        sim_time_ns: Arc<AtomicU64>,
        estop_at_s: f64,
        behind: u64,
        flood_sent_after_due: u64,
        estop_taken_at_s: Option<f64>,
        fault_seen_at_s: Option<f64>,
        estop: CanFrame,
        flood: CanFrame,
    }

    impl FloodBus {
        fn now_s(&self) -> f64 {
            self.sim_time_ns.load(Ordering::Relaxed) as f64 * 1e-9
        }
    }

    impl Transport for FloodBus {
        fn send(&mut self, f: &CanFrame) -> std::result::Result<(), TransportError> {
            if let Ok((_, Message::Fault { code, .. })) = decode(f) {
                if code == FaultCode::EmergencyStop && self.fault_seen_at_s.is_none() {
                    self.fault_seen_at_s = Some(self.now_s());
                }
            }
            Ok(())
        }
        fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
            Ok(self.try_recv_from()?.map(|(_, f)| f))
        }
        fn try_recv_from(
            &mut self,
        ) -> std::result::Result<Option<(u64, CanFrame)>, TransportError> {
            if self.estop_taken_at_s.is_none() && self.now_s() >= self.estop_at_s {
                if self.flood_sent_after_due >= self.behind {
                    self.estop_taken_at_s = Some(self.now_s());
                    return Ok(Some((2, self.estop)));
                }
                self.flood_sent_after_due += 1;
            }
            Ok(Some((1, self.flood)))
        }
        fn supports_fd(&self) -> bool {
            false
        }
        fn describe(&self) -> String {
            "flood".into()
        }
    }

    #[test]
    fn an_estop_reaches_the_node_within_2_ms_under_a_saturating_flood() {
        let mut sim = build(&SimSetup {
            kind: SimKind::Actuator { node_id: 1 },
            cooling: true,
            material: None,
            seed: 1,
            ideal: true,
            instance_seed: None,
            update_key: None,
        })
        .unwrap();
        let clock = Arc::new(AtomicU64::new(0));
        let mut bus = FloodBus {
            sim_time_ns: clock.clone(),
            estop_at_s: 0.2,
            behind: 5000,
            flood_sent_after_due: 0,
            estop_taken_at_s: None,
            fault_seen_at_s: None,
            estop: encode(NodeId::BROADCAST, &Message::EmergencyStop, false).unwrap(),
            flood: frame(0x7FF),
        };
        let opts = ServeOptions {
            speed: 1e9,
            duration_s: Some(0.25),
            ..ServeOptions::default()
        };
        let stop = AtomicBool::new(false);
        let stats = serve(sim.as_mut(), &mut bus, &opts, &stop, |st| {
            clock.store((st.sim_time_s * 1e9) as u64, Ordering::Relaxed);
        })
        .unwrap();
        let taken = bus.estop_taken_at_s.expect("the estop was never read");
        let seen = bus.fault_seen_at_s.expect("the node never faulted");
        // The fault frame left the simulation in the slice after the one stamped `seen`.
        let latency_s = seen + opts.slice_s - taken;
        println!(
            "estop behind {} flood frames: reached the node within {:.2} ms of simulated time; \
             {} flood frames dropped, at most {} queued",
            bus.behind,
            latency_s * 1e3,
            stats.frames_dropped,
            stats.max_queued
        );
        assert!(
            latency_s <= 2e-3,
            "estop took {:.2} ms of simulated time under the flood",
            latency_s * 1e3
        );
        // The flood is bounded and counted, not queued without end.
        assert!(stats.frames_dropped > 100_000, "{stats:?}");
        assert!(stats.max_queued <= STATION_DEPTH + 1, "{stats:?}");
        // The bus stayed saturated by the flood, so arbitration (not an idle bus) let it through.
        assert!(stats.frames_in > 1000, "{stats:?}");
    }
}
