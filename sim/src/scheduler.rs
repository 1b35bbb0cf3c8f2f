//! The scheduler: advances the plant and calls every firmware node exactly as its interrupts
//! would, with one shared CAN bus.
//!
//! Time runs in current-loop ticks (`dt = 1 / current_hz`, 50 µs by default). At tick `k`:
//!
//! 1. the sensors record the true plant state at `t_k` (each reading later returns the state
//!    its latency ago);
//! 2. **current ISR** — `Node::current_step(t_k, CurrentSample)`; the duties it returns reach the
//!    bridge at the next PWM period (one-period update delay, as on an ADC-synchronised board);
//! 3. **force ISR**, every `current_hz / force_hz` ticks — `Node::force_step(t_k, ForceSample)`,
//!    then `poll_tx` until `None`, into the node's transmit queue;
//! 4. **CAN** — the bus runs to `t_{k+1}`; every frame that finished in between goes to
//!    `Node::handle_frame` of every other node that received it (then `poll_tx` is drained) and
//!    to the host; then each node's CAN status interrupt ([`NodeSlot::can_status_isr`]) reports
//!    a bus-off to the node and starts the controller's recovery;
//! 5. the plant integrates over `[t_k, t_{k+1}]`.
//!
//! Everything is deterministic for a given seed: no wall clock, no threads, no hash-map order.
//! [`Pacer`] slows a run down to the wall clock for `vlca sim`.

use crate::bus::{BusError, CanBus};
use crate::rng::SimRng;
use crate::sensors::{SensorParams, Sensors, Snapshot};
use crate::world::ControlCore;
use std::collections::VecDeque;
use std::time::{Duration, Instant as WallInstant};
use vlca_firmware::{
    instance_id_from_uid, Config, CurrentSample, ForceSample, Instant, Node, PhaseDuties,
};
use vlca_protocol::{CanFrame, FaultCode};

/// Errors of the simulator's high-level API.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("invalid simulator configuration: {0}")]
    InvalidConfig(String),
    /// The bus refused a frame.
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// Loop rates the scheduler calls the nodes at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rates {
    /// Current-loop (and plant) rate, Hz (10 000..=40 000; default 20 kHz).
    pub current_hz: u32,
    /// Force-loop rate, Hz (must divide `current_hz`; default 1 kHz).
    pub force_hz: u32,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            current_hz: 20_000,
            force_hz: 1_000,
        }
    }
}

impl Rates {
    /// The rates a firmware configuration asks for.
    pub fn from_firmware(config: &Config) -> Self {
        Self {
            current_hz: config.rates.current_loop_hz,
            force_hz: config.rates.force_loop_hz,
        }
    }

    /// Checks the ranges and that the force rate divides the current rate.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(10_000..=40_000).contains(&self.current_hz) {
            return Err(SimError::InvalidConfig(format!(
                "current loop {} Hz outside 10..40 kHz",
                self.current_hz
            )));
        }
        if self.force_hz == 0 || self.force_hz > 4000 || self.current_hz % self.force_hz != 0 {
            return Err(SimError::InvalidConfig(format!(
                "force loop {} Hz must be 1..=4000 Hz and divide the current loop {} Hz",
                self.force_hz, self.current_hz
            )));
        }
        Ok(())
    }

    /// Tick length, ns.
    pub fn tick_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.current_hz)
    }

    /// Ticks per force step.
    pub fn force_divider(&self) -> u64 {
        u64::from(self.current_hz / self.force_hz)
    }
}

/// The firmware configuration a simulated node boots with: the firmware's defaults (whose
/// sensor resolutions are the ones [`SensorParams::default`] models) with the node id and the
/// loop rates set.
pub fn firmware_config(node_id: u8, rates: Rates) -> Config {
    let mut c = Config {
        node_id,
        ..Config::default()
    };
    c.rates.current_loop_hz = rates.current_hz;
    c.rates.force_loop_hz = rates.force_hz;
    c
}

/// The heartbeat instance nonce of a simulated board: [`instance_id_from_uid`] of a 96-bit
/// stand-in for the MCU unique id made of the run's seed and the node's bus endpoint, so two
/// simulated nodes (even with the same node id) carry different instances, as real boards do.
pub fn sim_instance_id(seed: u64, endpoint: usize) -> u16 {
    let mut uid = [0u8; 12];
    uid[..8].copy_from_slice(&seed.to_le_bytes());
    uid[8..].copy_from_slice(&(endpoint as u32).to_le_bytes());
    instance_id_from_uid(&uid)
}

/// A seed for [`sim_instance_id`] drawn once per process and then fixed: the simulated boards'
/// stand-in for a unique id that differs between processes.
///
/// `vlca sim` and the Python simulator use it, so two processes serving the same seed on one
/// bus still carry different heartbeat instances (and `vlca scan` reports the duplicate node
/// id), while every simulation inside one process, and every simulation that leaves
/// `instance_seed` at `None`, stays reproducible. The draw comes from the standard library's
/// randomly keyed hasher, mixed with the process id and the clock.
pub fn process_instance_seed() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    static SEED: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *SEED.get_or_init(|| {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u32(std::process::id());
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        h.write_u128(nanos);
        h.finish()
    })
}

/// One board on the bus: its control core (the native [`Node`] by default, any
/// [`ControlCore`] in general) with its sensors, as the scheduler drives it.
#[derive(Clone, Debug)]
pub struct NodeSlot<C: ControlCore = Node> {
    /// The control core.
    pub node: C,
    /// Its sensors.
    pub sensors: Sensors,
    /// Its bus endpoint.
    pub endpoint: usize,
    next_duties: PhaseDuties,
    /// The last current-loop sample handed to the node.
    pub last_current_sample: CurrentSample,
    /// The last force-loop sample handed to the node.
    pub last_force_sample: ForceSample,
    /// Frames the node produced that the bus refused (queue full).
    pub tx_overflows: u64,
    /// Bus-off entries reported to the node (`FaultCode::BusOff`).
    pub bus_off_reports: u64,
    bus_off_seen: bool,
    /// The first error of a fallible core (an emulated one whose link failed). From then on the
    /// slot calls the core no more and holds the bridge off, like a board that stopped.
    pub core_error: Option<String>,
    /// Frames the core made that wait for the next transmit drain (those of a current step go
    /// out with the next force step, frame or status interrupt, as from the node's own queue).
    pending_tx: Vec<CanFrame>,
}

/// Most frames drained from one `poll_tx` burst (guards against a node that never returns None).
pub const MAX_TX_BURST: usize = 64;

impl NodeSlot<Node> {
    /// A node booted with `config`, observing the plant through `sensors`, with the instance
    /// nonce [`sim_instance_id`]`(seed, endpoint)`.
    pub fn new(config: Config, sensors: SensorParams, seed: u64, endpoint: usize) -> Self {
        let mut node = Node::new(config);
        node.set_instance_id(sim_instance_id(seed, endpoint));
        Self::with_core(node, sensors, seed, endpoint)
    }
}

impl<C: ControlCore> NodeSlot<C> {
    /// A board with the given core (configured and given its instance nonce by the caller),
    /// observing the plant through `sensors` seeded from `seed` and `endpoint`.
    pub fn with_core(core: C, sensors: SensorParams, seed: u64, endpoint: usize) -> Self {
        Self {
            node: core,
            sensors: Sensors::new(sensors, seed, 0x5E45 + endpoint as u64),
            endpoint,
            next_duties: PhaseDuties::default(),
            last_current_sample: CurrentSample::default(),
            last_force_sample: ForceSample::default(),
            tx_overflows: 0,
            bus_off_reports: 0,
            bus_off_seen: false,
            core_error: None,
            pending_tx: Vec::with_capacity(MAX_TX_BURST),
        }
    }

    /// The duties the core computed at its last current step (applied from the next period).
    pub fn commanded_duties(&self) -> PhaseDuties {
        self.next_duties
    }

    fn failed(&mut self, e: C::Error) {
        if self.core_error.is_none() {
            self.core_error = Some(e.to_string());
        }
        self.next_duties = PhaseDuties::default();
    }

    /// Current ISR: returns the duties to apply this period (computed one period ago).
    pub fn current_isr(&mut self, now: Instant, snap: Snapshot) -> PhaseDuties {
        self.sensors.record(snap);
        let sample = self.sensors.current_sample();
        self.last_current_sample = sample;
        let applied = self.next_duties;
        if self.core_error.is_none() {
            match self.node.current(now, &sample, &mut self.pending_tx) {
                Ok(d) => self.next_duties = d,
                Err(e) => self.failed(e),
            }
        }
        applied
    }

    /// Force ISR, then drains the transmit frames into the bus.
    pub fn force_isr(&mut self, now: Instant, bus: &mut CanBus) {
        let sample = self.sensors.force_sample();
        self.last_force_sample = sample;
        if self.core_error.is_none() {
            if let Err(e) = self.node.force(now, &sample, &mut self.pending_tx) {
                self.failed(e);
            }
        }
        self.drain_tx(bus);
    }

    /// CAN receive interrupt.
    pub fn rx_isr(&mut self, now: Instant, frame: &CanFrame, bus: &mut CanBus) {
        if self.core_error.is_none() {
            if let Err(e) = self.node.frame(now, frame, &mut self.pending_tx) {
                self.failed(e);
            }
        }
        self.drain_tx(bus);
    }

    /// CAN status-change interrupt, as the board's FDCAN driver handles it (`IR.BO`, bus-off
    /// status changed). On entering bus-off it reports `FaultCode::BusOff` once (the
    /// documented reaction, `firmware::safety::reaction`: damped stop, then bridge off) and
    /// clears `CCCR.INIT` at once, which starts the controller's recovery sequence (128 × 11
    /// recessive bits; the FDCAN never recovers by itself, `BusConfig::auto_recovery` stays
    /// off). The recovery is started at once rather than at `ClearFaults` because the node can
    /// only receive its `ClearFaults` over the bus; the latched fault keeps the bridge off
    /// until the host clears it and enables again. Zephyr's M_CAN driver does the same by
    /// default (`CONFIG_CAN_AUTO_BUS_OFF_RECOVERY`). Polled once per current-loop tick here.
    pub fn can_status_isr(&mut self, now: Instant, bus: &mut CanBus) {
        let off = bus.is_bus_off(self.endpoint);
        if off && !self.bus_off_seen {
            self.bus_off_seen = true;
            self.bus_off_reports += 1;
            if self.core_error.is_none() {
                if let Err(e) = self
                    .node
                    .driver_fault(now, FaultCode::BusOff, &mut self.pending_tx)
                {
                    self.failed(e);
                }
            }
            self.drain_tx(bus);
            bus.request_recovery(self.endpoint);
        } else if !off {
            self.bus_off_seen = false;
        }
    }

    /// Moves the core's outgoing frames into its bus queue, oldest first.
    pub fn drain_tx(&mut self, bus: &mut CanBus) {
        for f in self.pending_tx.drain(..) {
            if bus.send(self.endpoint, f).is_err() {
                self.tx_overflows += 1;
            }
        }
    }
}

/// Depth of the host's receive queue, frames (oldest dropped beyond it).
pub const HOST_RX_DEPTH: usize = 1 << 16;

/// The host side of the bus: what `send` queues and `recv` returns.
#[derive(Clone, Debug)]
pub struct HostPort {
    rx: VecDeque<(u64, CanFrame)>,
    /// Copies of the frames received since the host-side controller last drained it (only
    /// filled while `tap_enabled`).
    pub tap: Vec<(u64, CanFrame)>,
    /// Fill `tap`.
    pub tap_enabled: bool,
    /// Frames dropped because the host did not read them.
    pub rx_overflows: u64,
}

impl Default for HostPort {
    fn default() -> Self {
        Self {
            rx: VecDeque::with_capacity(1024),
            tap: Vec::with_capacity(64),
            tap_enabled: true,
            rx_overflows: 0,
        }
    }
}

impl HostPort {
    /// A port that does not copy frames into `tap` (no host-side controller).
    pub fn without_tap() -> Self {
        Self {
            tap_enabled: false,
            ..Self::default()
        }
    }

    /// Stores a received frame with its time, ns.
    pub fn push(&mut self, at_ns: u64, f: CanFrame) {
        if self.tap_enabled && self.tap.len() < 4096 {
            self.tap.push((at_ns, f));
        }
        if self.rx.len() >= HOST_RX_DEPTH {
            self.rx.pop_front();
            self.rx_overflows += 1;
        }
        self.rx.push_back((at_ns, f));
    }

    /// Oldest unread frame.
    pub fn pop(&mut self) -> Option<CanFrame> {
        self.rx.pop_front().map(|(_, f)| f)
    }

    /// Oldest unread frame with its arrival time, ns.
    pub fn pop_timed(&mut self) -> Option<(u64, CanFrame)> {
        self.rx.pop_front()
    }
}

/// Runs the bus to `until_ns` and delivers to nodes (by endpoint) and the host (endpoint 0),
/// each only the frames it received (not its own, none while bus-off); then runs every node's
/// CAN status interrupt.
pub fn deliver_bus<C: ControlCore>(
    bus: &mut CanBus,
    until_ns: u64,
    nodes: &mut [NodeSlot<C>],
    host: &mut HostPort,
    scratch: &mut Vec<crate::bus::Delivery>,
) {
    scratch.clear();
    bus.advance(until_ns, |d| scratch.push(d));
    for d in scratch.iter() {
        let now = Instant::from_micros(d.at_ns / 1000);
        if d.reaches(0) {
            host.push(d.at_ns, d.frame);
        }
        for slot in nodes.iter_mut() {
            if d.reaches(slot.endpoint) {
                slot.rx_isr(now, &d.frame, bus);
            }
        }
    }
    let now = Instant::from_micros(until_ns / 1000);
    for slot in nodes.iter_mut() {
        slot.can_status_isr(now, bus);
    }
}

/// Something the scheduler can advance (for [`Pacer`] and generic drivers).
pub trait Simulation {
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Advances to at least `t_s`.
    fn step_until(&mut self, t_s: f64);
}

/// Paces a simulation to the wall clock: `speed` simulated seconds per wall second.
#[derive(Clone, Debug)]
pub struct Pacer {
    start: WallInstant,
    sim_start_s: f64,
    speed: f64,
}

impl Pacer {
    /// Starts pacing at simulated time `sim_now_s`.
    pub fn new(sim_now_s: f64, speed: f64) -> Self {
        Self {
            start: WallInstant::now(),
            sim_start_s: sim_now_s,
            speed: if speed > 0.0 { speed } else { 1.0 },
        }
    }

    /// Advances `sim` in `chunk_s` slices up to `t_s`, sleeping so that it never runs ahead of
    /// the wall clock. Returns how far behind the wall clock the run ended, s.
    pub fn run<S: Simulation>(&mut self, sim: &mut S, t_s: f64, chunk_s: f64) -> f64 {
        let chunk = chunk_s.max(1e-4);
        while sim.time_s() < t_s - 1e-12 {
            let next = (sim.time_s() + chunk).min(t_s);
            sim.step_until(next);
            let due = Duration::from_secs_f64(((next - self.sim_start_s) / self.speed).max(0.0));
            let el = self.start.elapsed();
            if due > el {
                std::thread::sleep(due - el);
            }
        }
        let due = (sim.time_s() - self.sim_start_s) / self.speed;
        (self.start.elapsed().as_secs_f64() - due).max(0.0)
    }
}

/// A seeded stream for scenario randomness (hammer times, disturbances) tied to the sim seed.
pub fn scenario_rng(seed: u64) -> SimRng {
    SimRng::new(seed, 0xA11)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_config_matches_the_sensor_models() {
        let c = firmware_config(2, Rates::default());
        let s = SensorParams::default();
        assert_eq!(c.node_id, 2);
        assert_eq!(c.motor.encoder_counts_per_rev, s.motor_counts_per_rev);
        assert_eq!(c.joint.encoder_counts_per_rev, s.joint_counts_per_rev);
        assert!((f64::from(c.elastomer.abs_m_per_count) - s.deflection_abs.lsb).abs() < 1e-12);
        assert!(
            (f64::from(c.elastomer.quad_m_per_count) - s.deflection_quad_m_per_count).abs() < 1e-12
        );
        // The sensor saturates beyond the valid range, so the firmware can see it leave.
        assert!(s.deflection_abs_saturation > c.elastomer.abs_range_counts);
        assert_eq!(Rates::from_firmware(&c), Rates::default());
    }

    #[test]
    fn the_process_instance_seed_is_drawn_once() {
        assert_eq!(process_instance_seed(), process_instance_seed());
    }

    #[test]
    fn simulated_boards_get_distinct_nonzero_instances() {
        // Endpoints 1..=15 for seeds 0..=200 (row 16 of the reliability matrix uses 118) and
        // two more: pairwise distinct, so two same-id simulated nodes carry different nonces.
        for seed in (0..=200u64).chain([0x5eed, 0xdead_beef]) {
            let ids: Vec<u16> = (1..=15).map(|e| sim_instance_id(seed, e)).collect();
            assert!(ids.iter().all(|&i| i != 0), "seed {seed}");
            let mut d = ids.clone();
            d.sort_unstable();
            d.dedup();
            assert_eq!(d.len(), ids.len(), "seed {seed}: {ids:?}");
        }
        let slot = NodeSlot::new(
            firmware_config(1, Rates::default()),
            SensorParams::default(),
            7,
            2,
        );
        assert_eq!(slot.node.instance_id(), sim_instance_id(7, 2));
    }

    #[test]
    fn a_bus_off_node_is_told_and_its_controller_recovers() {
        use crate::actuator_sim::{ActuatorSim, ActuatorSimConfig};
        use vlca_firmware::safety::state::State;
        use vlca_protocol::{decode, encode, Message, NmtCommand, NodeId};
        let mut sim = ActuatorSim::new(ActuatorSimConfig::default()).unwrap();
        sim.step_until(0.1);
        assert_eq!(sim.node().fault(), FaultCode::None);
        // The node's transmitter fails: its telemetry and heartbeats are destroyed, TEC +8 each.
        sim.bus_mut().set_tx_fault(1, 1.0).unwrap();
        let t0 = sim.time_s();
        while sim.node().fault() == FaultCode::None && sim.time_s() < t0 + 0.1 {
            sim.step_until(sim.time_s() + 50e-6);
        }
        let took_ms = (sim.time_s() - t0) * 1e3;
        assert_eq!(sim.node().fault(), FaultCode::BusOff);
        assert_eq!(sim.node().state(), State::Fault);
        // 32 error frames of at most 135 + 23 bits, at 1 Mbit/s, plus one tick.
        assert!(took_ms < 32.0 * 158e-3 + 0.05, "{took_ms} ms");
        assert_eq!(sim.slot().bus_off_reports, 1);
        let e = sim.bus_mut().errors(1).unwrap();
        assert_eq!(e.bus_off_count, 1);
        assert!(
            e.recovery_occurrences.is_some(),
            "the driver started the recovery"
        );
        // The fault goes on while the transmitter is broken: bus-off again after each recovery.
        sim.step_until(sim.time_s() + 0.05);
        let e = sim.bus_mut().errors(1).unwrap();
        assert!(e.bus_off_count > 1, "{e:?}");
        assert_eq!(sim.slot().bus_off_reports, u64::from(e.bus_off_count));
        // Repaired: recovered after 128 idle sequences, the fault frame reaches the host.
        sim.bus_mut().set_tx_fault(1, 0.0).unwrap();
        while sim.recv().is_some() {}
        sim.step_until(sim.time_s() + 0.01);
        assert!(!sim.bus_mut().is_bus_off(1));
        let mut fault_seen = false;
        while let Some(f) = sim.recv() {
            if let Ok((_, Message::Fault { code, .. })) = decode(&f) {
                fault_seen |= code == FaultCode::BusOff;
            }
        }
        assert!(fault_seen);
        let node = NodeId::actuator(1).unwrap();
        sim.send(encode(node, &Message::Nmt(NmtCommand::ClearFaults), false).unwrap())
            .unwrap();
        sim.step_until(sim.time_s() + 0.01);
        assert_eq!(sim.node().fault(), FaultCode::None);
        assert_ne!(sim.node().state(), State::Fault);
    }

    #[test]
    fn rates_are_validated() {
        assert!(Rates {
            current_hz: 20_000,
            force_hz: 3000
        }
        .validate()
        .is_err());
        assert!(Rates {
            current_hz: 50_000,
            force_hz: 1000
        }
        .validate()
        .is_err());
        assert!(Rates {
            current_hz: 40_000,
            force_hz: 4000
        }
        .validate()
        .is_ok());
    }
}
