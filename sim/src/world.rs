//! The generic simulation: a [`World`] (the plants and everything else the boards sit in), one
//! [`ControlCore`] per actuator on the shared CAN bus, the host on that bus, and the clock.
//!
//! [`WorldSim`] owns the schedule of `scheduler.rs` once, for every world: the single actuator
//! ([`crate::ActuatorSim`]), N actuators on one bus ([`crate::MultiActuatorSim`]) and the leg
//! ([`crate::LegSim`]) are `WorldSim`s over their own world. The control core is a type parameter
//! too: the native [`Node`] by default, or any other implementation of the four firmware calls,
//! such as the unchanged core running in QEMU behind its UART link (`tests/pil`), which can so
//! run on the full simulated bus, plant and leg.
//!
//! ```
//! use vlca_sim::{ActuatorSim, ActuatorSimConfig, ControlCore, World, WorldSim};
//!
//! /// Any world with any core: runs 0.2 s and counts the frames the host heard.
//! fn heard<W: World, C: ControlCore>(sim: &mut WorldSim<W, C>) -> usize {
//!     sim.step_until(sim.time_s() + 0.2);
//!     std::iter::from_fn(|| sim.recv()).count()
//! }
//! let mut sim = ActuatorSim::new(ActuatorSimConfig::default())?;
//! assert!(heard(&mut sim) > 0, "the node's heartbeats");
//! # Ok::<(), vlca_sim::SimError>(())
//! ```

use crate::actuator::ActuatorPlant;
use crate::bus::{BusStats, CanBus, Delivery};
use crate::scheduler::{
    deliver_bus, HostPort, NodeSlot, Rates, SimError, Simulation, MAX_TX_BURST,
};
use crate::sensors::Snapshot;
use vlca_firmware::{CurrentSample, ForceSample, Instant, Node, PhaseDuties};
use vlca_protocol::{CanFrame, FaultCode};

/// The calls of the firmware seam (`firmware/src/io.rs`, `Node`), each with the frames it made.
///
/// The native [`Node`] implements it; so does the emulated core of `tests/pil`, whose calls
/// cross a UART and can fail, hence [`ControlCore::Error`].
pub trait ControlCore {
    /// Why a call failed ([`core::convert::Infallible`] for the native core).
    type Error: core::fmt::Display;
    /// `Node::current_step`, then the transmit queue drained into `tx`.
    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Self::Error>;
    /// `Node::force_step`, then the transmit queue drained into `tx`.
    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error>;
    /// `Node::handle_frame` of a received frame at `now`, then the transmit queue drained into
    /// `tx`. (A core that keeps its own notion of time may use its last tick's time instead.)
    fn frame(
        &mut self,
        now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error>;
    /// `Node::report_fault`, for faults the board's drivers detect (CAN bus-off), then the
    /// transmit queue drained into `tx`.
    fn driver_fault(
        &mut self,
        now: Instant,
        code: FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error>;
}

fn drain(node: &mut Node, tx: &mut Vec<CanFrame>) {
    for _ in 0..MAX_TX_BURST {
        match node.poll_tx() {
            Some(f) => tx.push(f),
            None => break,
        }
    }
}

impl ControlCore for Node {
    type Error = core::convert::Infallible;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Self::Error> {
        let d = self.current_step(now, sample);
        drain(self, tx);
        Ok(d)
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        self.force_step(now, sample);
        drain(self, tx);
        Ok(())
    }

    fn frame(
        &mut self,
        now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        self.handle_frame(now, frame);
        drain(self, tx);
        Ok(())
    }

    fn driver_fault(
        &mut self,
        now: Instant,
        code: FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        self.report_fault(now, code);
        drain(self, tx);
        Ok(())
    }
}

/// A borrowed core is a core, so a caller can lend one to a simulation and keep it afterwards
/// (the PIL harness quits its emulator after the run).
impl<C: ControlCore + ?Sized> ControlCore for &mut C {
    type Error = C::Error;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Self::Error> {
        (**self).current(now, sample, tx)
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        (**self).force(now, sample, tx)
    }

    fn frame(
        &mut self,
        now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        (**self).frame(now, frame, tx)
    }

    fn driver_fault(
        &mut self,
        now: Instant,
        code: FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        (**self).driver_fault(now, code, tx)
    }
}

/// One actuator's physics as a world integrates it: the true state its board's sensors latch,
/// and the bridge the board drives. [`ActuatorPlant`] is the full model; `tests/pil` keeps a
/// one-page blocked-output model behind the same trait.
pub trait Plant {
    /// The true state the sensors latch at the start of a tick (`joint_rad`: the joint angle
    /// when the actuator drives a joint).
    fn snapshot(&self, bus_v: f64, joint_rad: Option<f64>) -> Snapshot;
    /// Duties the bridge holds from now on.
    fn set_duties(&mut self, duties: PhaseDuties);
    /// Integrates over `dt_s` at the bus voltage `bus_v`.
    fn step(&mut self, dt_s: f64, bus_v: f64);
    /// Current drawn from the DC bus, A (for the supply model).
    fn bus_current_a(&self) -> f64;
    /// True elastomer force, N.
    fn force_n(&self) -> f64;
    /// True q-axis current, A.
    fn i_q_a(&self) -> f64;
}

impl Plant for ActuatorPlant {
    fn snapshot(&self, bus_v: f64, joint_rad: Option<f64>) -> Snapshot {
        ActuatorPlant::snapshot(self, bus_v, joint_rad)
    }

    fn set_duties(&mut self, duties: PhaseDuties) {
        ActuatorPlant::set_duties(self, duties);
    }

    fn step(&mut self, dt_s: f64, bus_v: f64) {
        ActuatorPlant::step(self, dt_s, bus_v);
    }

    fn bus_current_a(&self) -> f64 {
        ActuatorPlant::bus_current_a(self)
    }

    fn force_n(&self) -> f64 {
        self.elastomer_force_n()
    }

    fn i_q_a(&self) -> f64 {
        self.state().i_q_a
    }
}

/// What the boards sit in: their plants and whatever couples them (a supply, a leg), plus any
/// host-side controller that listens and talks on the bus. Actuator `i` is the one of node slot
/// `i`.
pub trait World {
    /// The true state actuator `i`'s sensors latch at the start of tick `tick` (a leg first
    /// moves the actuator's output with its joint).
    fn snapshot(&mut self, i: usize, tick: u64) -> Snapshot;
    /// The duties node `i` applies this period.
    fn set_duties(&mut self, i: usize, duties: PhaseDuties);
    /// After the bus delivered this tick's frames (to the nodes and to `host`): a host-side
    /// controller may read `host` and send on `bus` (endpoint 0). `t_ns` is the tick's start.
    fn host_step(&mut self, t_ns: u64, force_tick: bool, host: &mut HostPort, bus: &mut CanBus) {
        let _ = (t_ns, force_tick, host, bus);
    }
    /// Integrates everything over `[t_k, t_k + dt_s]`; `tick` is `k`.
    fn advance(&mut self, dt_s: f64, tick: u64);
}

/// The simulation clock: current-loop ticks of `tick_ns`, a force step every `force_div` ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Clock {
    /// Ticks run so far.
    pub tick: u64,
    /// Tick length, ns.
    pub tick_ns: u64,
    /// Ticks per force step.
    pub force_div: u64,
}

impl Clock {
    /// A clock at zero for `rates` (validated by the caller).
    pub fn new(rates: Rates) -> Self {
        Self {
            tick: 0,
            tick_ns: rates.tick_ns(),
            force_div: rates.force_divider().max(1),
        }
    }

    /// Start of the current tick, ns.
    pub fn now_ns(&self) -> u64 {
        self.tick * self.tick_ns
    }

    /// Start of the current tick as the firmware's time.
    pub fn now(&self) -> Instant {
        Instant::from_micros(self.now_ns() / 1000)
    }

    /// Whether the current tick runs a force step.
    pub fn is_force_tick(&self) -> bool {
        self.tick % self.force_div == 0
    }

    /// Tick length, s.
    pub fn dt_s(&self) -> f64 {
        self.tick_ns as f64 * 1e-9
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.now_ns() as f64 * 1e-9
    }
}

/// A world, its nodes on one CAN bus with the host (endpoint 0), and the clock: the
/// `scheduler.rs` schedule written once. See the module docs.
#[derive(Clone, Debug)]
pub struct WorldSim<W, C: ControlCore = Node> {
    pub(crate) world: W,
    pub(crate) nodes: Vec<NodeSlot<C>>,
    pub(crate) bus: CanBus,
    pub(crate) host: HostPort,
    pub(crate) rates: Rates,
    pub(crate) clock: Clock,
    scratch: Vec<Delivery>,
}

impl<W: World, C: ControlCore> WorldSim<W, C> {
    /// Assembles a simulation; node slot `i` is actuator `i` of `world`. Fails on bad `rates`.
    pub fn from_parts(
        world: W,
        nodes: Vec<NodeSlot<C>>,
        bus: CanBus,
        host: HostPort,
        rates: Rates,
    ) -> Result<Self, SimError> {
        rates.validate()?;
        let mut nodes = nodes;
        for slot in &mut nodes {
            slot.sensors.set_tick_s(1.0 / f64::from(rates.current_hz));
        }
        Ok(Self {
            world,
            nodes,
            bus,
            host,
            rates,
            clock: Clock::new(rates),
            scratch: Vec::with_capacity(64),
        })
    }

    /// One current-loop tick: every node's current ISR on its actuator's snapshot, on force
    /// ticks every force ISR, the bus to the end of the tick (frames to nodes and host, then the
    /// CAN status interrupts), the host-side controller, and the world's integration.
    pub fn tick(&mut self) {
        let t_ns = self.clock.now_ns();
        let now = self.clock.now();
        let force_tick = self.clock.is_force_tick();
        let tick = self.clock.tick;
        for (i, slot) in self.nodes.iter_mut().enumerate() {
            let snap = self.world.snapshot(i, tick);
            let duties = slot.current_isr(now, snap);
            self.world.set_duties(i, duties);
        }
        if force_tick {
            for slot in self.nodes.iter_mut() {
                slot.force_isr(now, &mut self.bus);
            }
        }
        deliver_bus(
            &mut self.bus,
            t_ns + self.clock.tick_ns,
            &mut self.nodes,
            &mut self.host,
            &mut self.scratch,
        );
        self.world
            .host_step(t_ns, force_tick, &mut self.host, &mut self.bus);
        self.world.advance(self.clock.dt_s(), tick);
        self.clock.tick += 1;
    }

    /// Runs ticks until the simulated time reaches `t_s`.
    pub fn step_until(&mut self, t_s: f64) {
        let target = (t_s * 1e9).max(0.0) as u64;
        while self.clock.now_ns() < target {
            self.tick();
        }
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.clock.time_s()
    }

    /// Queues a frame from the host.
    pub fn send(&mut self, frame: CanFrame) -> Result<(), SimError> {
        Ok(self.bus.send(0, frame)?)
    }

    /// Frames waiting in the host endpoint's transmit queue (the one on the wire included).
    pub fn host_pending(&self) -> usize {
        self.bus.pending(0)
    }

    /// Next frame the host received, if any.
    pub fn recv(&mut self) -> Option<CanFrame> {
        self.host.pop()
    }

    /// Next frame the host received with its arrival time (simulated ns), if any.
    pub fn recv_timed(&mut self) -> Option<(u64, CanFrame)> {
        self.host.pop_timed()
    }

    /// Frames the host port dropped, oldest first, because the host did not read them before
    /// [`crate::scheduler::HOST_RX_DEPTH`] were waiting.
    pub fn host_rx_overflows(&self) -> u64 {
        self.host.rx_overflows
    }

    /// The world (plants, supply, leg).
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The world, mutable.
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The node slots (cores, sensors, counters), in actuator order.
    pub fn slots(&self) -> &[NodeSlot<C>] {
        &self.nodes
    }

    /// The clock.
    pub fn clock(&self) -> Clock {
        self.clock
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
}

/// A simulation reads as its world, so the world's public fields are the simulation's (the
/// leg's `external_force`).
impl<W, C: ControlCore> core::ops::Deref for WorldSim<W, C> {
    type Target = W;

    fn deref(&self) -> &W {
        &self.world
    }
}

impl<W, C: ControlCore> core::ops::DerefMut for WorldSim<W, C> {
    fn deref_mut(&mut self) -> &mut W {
        &mut self.world
    }
}

impl<W: World, C: ControlCore> Simulation for WorldSim<W, C> {
    fn time_s(&self) -> f64 {
        WorldSim::time_s(self)
    }

    fn step_until(&mut self, t_s: f64) {
        WorldSim::step_until(self, t_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_counts_ticks_and_force_steps() {
        let mut c = Clock::new(Rates::default());
        assert_eq!((c.tick_ns, c.force_div), (50_000, 20));
        assert!(c.is_force_tick());
        c.tick = 19;
        assert!(!c.is_force_tick());
        c.tick = 40;
        assert!(c.is_force_tick());
        assert_eq!(c.now(), Instant::from_micros(2000));
        assert!((c.time_s() - 2e-3).abs() < 1e-15);
    }

    #[test]
    fn a_borrowed_node_is_the_same_core() {
        let cfg = vlca_firmware::Config::default();
        let (mut a, mut b) = (Node::new(cfg), Node::new(cfg));
        let (mut ta, mut tb) = (Vec::new(), Vec::new());
        let s = CurrentSample::default();
        for k in 0..100u64 {
            let now = Instant::from_micros(k * 50);
            let da = ControlCore::current(&mut a, now, &s, &mut ta).unwrap();
            let db = ControlCore::current(&mut &mut b, now, &s, &mut tb).unwrap();
            assert_eq!(da, db);
            if k % 20 == 0 {
                let f = ForceSample::default();
                ControlCore::force(&mut a, now, &f, &mut ta).unwrap();
                ControlCore::force(&mut &mut b, now, &f, &mut tb).unwrap();
            }
        }
        assert!(!ta.is_empty(), "the node sent its heartbeat");
        assert_eq!(ta, tb);
    }
}
