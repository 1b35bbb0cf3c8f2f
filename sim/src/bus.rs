//! A CAN bus shared by N endpoints (the host and the nodes), with arbitration by identifier,
//! bit-time delays, bus-load accounting, CAN's error signalling and fault confinement, and
//! injectable faults.
//!
//! - **Arbitration.** When the bus goes idle, the head frames of all endpoints' transmit queues
//!   compete and the lowest identifier wins (CAN's dominant-bit arbitration). Each endpoint sends
//!   its own queue in order (a FIFO transmit buffer).
//! - **Timing.** A classic frame takes its exact bit count, stuff bits included (computed from the
//!   frame's bits with its CRC-15), plus the 3-bit intermission, at the nominal bit rate. A CAN FD
//!   frame sends the arbitration field and the ACK/EOF at the nominal rate and the data phase
//!   (with bit-rate switch) at the data rate; its stuff bits are counted on the payload bits with
//!   the fixed stuff bits of the CRC field.
//! - **Delivery.** A frame reaches every other endpoint that is not bus-off at the end of its
//!   transmission ([`Delivery::reaches`]).
//! - **Detected errors** (`BusConfig::corrupt_prob`, [`CanBus::set_tx_fault`]). A bit error that
//!   the receivers detect (CRC-15, stuffing, form and bit checks) destroys the frame: the bus
//!   carries the frame up to the bit where the error is detected (uniform over SOF..ACK
//!   delimiter), then an error frame of [`ERROR_FRAME_BITS`] (ISO 11898-1 / Bosch CAN 2.0 Part B
//!   §3.2.3: a 6-bit error flag, up to 6 more bits while the other nodes echo it, the 8-bit error
//!   delimiter; then the 3-bit intermission), all at the nominal rate. No endpoint receives the
//!   frame. It stays at the head of its queue and competes again in the next arbitration
//!   (automatic retransmission).
//! - **Fault confinement** (ISO 11898-1, Bosch CAN 2.0 Part B §8), per endpoint: the transmitter's
//!   TEC += 8 and every receiver's REC += 1 on an error frame; TEC −= 1 on a successful
//!   transmission, REC −= 1 on a successful reception (an REC above 127 is set back to 120, inside
//!   the spec's 119..127). [`ErrorState::Passive`] at TEC or REC ≥ 128: such a transmitter waits
//!   [`SUSPEND_TRANSMISSION_BITS`] after its frame before it may start another.
//!   [`ErrorState::BusOff`] at TEC > 255: the endpoint neither sends nor receives. It comes back
//!   (TEC = REC = 0, active) after [`RECOVERY_OCCURRENCES`] occurrences of 11 consecutive
//!   recessive bits, counted only once its driver asked for it ([`CanBus::request_recovery`], an
//!   STM32 FDCAN driver clearing `CCCR.INIT`) or at once with `BusConfig::auto_recovery` (a
//!   controller with automatic bus-off management, bxCAN's `ABOM`). Simplified: every receiver
//!   counts every error once (rule 2's +8 for the receiver that sees a dominant bit after its own
//!   flag is left out, so REC grows more slowly than on a real bus); the transmitter's exceptions
//!   for ACK errors when passive and for stuff errors in arbitration do not arise (no ACK or
//!   arbitration errors are modelled); passive error flags take the same bus time as active ones.
//! - **Other faults** (seeded): loss (the frame completes but no receiver keeps it: a receive
//!   overrun, not signalled, not retransmitted), undetected corruption (`undetected_corrupt_prob`:
//!   a payload bit flipped that the CRC missed, the residual case; real CAN's residual rate is
//!   about 4.7e-11 × the frame error rate, Bosch CAN 2.0 / ISO 11898-1), duplication and
//!   reordering (a frame held back behind the next one), and [`CanBus::force_bus_off`].

use crate::rng::SimRng;
use std::collections::VecDeque;
use vlca_protocol::CanFrame;

/// Depth of each endpoint's transmit queue, frames.
pub const TX_QUEUE_DEPTH: usize = 64;

/// Bits an error frame adds after the partial frame: 6-bit error flag, up to 6 bits while the
/// other nodes echo it (the superposition's worst case), 8-bit error delimiter, 3-bit
/// intermission (ISO 11898-1; Bosch CAN 2.0 Part B §3.2.3).
pub const ERROR_FRAME_BITS: u32 = 6 + 6 + 8 + 3;

/// TEC increment of a transmitter that sends an error flag (ISO 11898-1 fault confinement).
pub const TEC_ERROR_STEP: u16 = 8;

/// REC increment of a receiver that detects an error (ISO 11898-1 fault confinement).
pub const REC_ERROR_STEP: u16 = 1;

/// TEC or REC from which an endpoint is error-passive (ISO 11898-1: "greater than 127").
pub const ERROR_PASSIVE_LIMIT: u16 = 128;

/// TEC above which an endpoint is bus-off (ISO 11898-1: "greater than 255").
pub const BUS_OFF_LIMIT: u16 = 255;

/// Value an REC above 127 takes after a successful reception (ISO 11898-1: between 119 and 127).
pub const REC_PASSIVE_RESET: u16 = 120;

/// Occurrences of [`BUS_IDLE_BITS`] consecutive recessive bits a bus-off endpoint must see before
/// it is active again (ISO 11898-1).
pub const RECOVERY_OCCURRENCES: u32 = 128;

/// Consecutive recessive bits that make one recovery occurrence (bus idle).
pub const BUS_IDLE_BITS: u32 = 11;

/// Bits an error-passive transmitter waits after its frame before it may start another
/// ("suspend transmission", ISO 11898-1).
pub const SUSPEND_TRANSMISSION_BITS: u32 = 8;

/// Bus timing and fault-injection settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusConfig {
    /// Nominal (arbitration) bit rate, bit/s (1 Mbit/s classic CAN).
    pub nominal_bps: u32,
    /// CAN FD data-phase bit rate, bit/s (used by FD frames only).
    pub data_bps: u32,
    /// Probability that a frame is lost (completes, but no receiver keeps it; not signalled).
    pub drop_prob: f64,
    /// Probability that a transmission attempt is hit by a bit error the receivers detect: an
    /// error frame destroys it and it is retransmitted (see the module doc).
    pub corrupt_prob: f64,
    /// Probability that a frame arrives with one payload bit flipped that the CRC missed (the
    /// residual undetected error; every receiver gets the wrong frame).
    pub undetected_corrupt_prob: f64,
    /// Probability that a frame is delivered twice.
    pub duplicate_prob: f64,
    /// Probability that a frame is held back and delivered after the next one.
    pub reorder_prob: f64,
    /// A bus-off endpoint starts its recovery at once, without [`CanBus::request_recovery`]
    /// (automatic bus-off management, like bxCAN's `ABOM`; the STM32G4 FDCAN has none).
    pub auto_recovery: bool,
    /// Seed of the fault stream.
    pub seed: u64,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            nominal_bps: 1_000_000,
            data_bps: 5_000_000,
            drop_prob: 0.0,
            corrupt_prob: 0.0,
            undetected_corrupt_prob: 0.0,
            duplicate_prob: 0.0,
            reorder_prob: 0.0,
            auto_recovery: false,
            seed: 0,
        }
    }
}

/// Why a frame could not be queued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The endpoint index does not exist.
    #[error("no endpoint {0} on the bus")]
    NoEndpoint(usize),
    /// The endpoint's transmit queue is full; the frame was dropped.
    #[error("transmit queue of endpoint {0} is full")]
    QueueFull(usize),
}

/// Fault-confinement state of an endpoint (ISO 11898-1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ErrorState {
    /// TEC and REC below 128: sends active error flags.
    #[default]
    Active,
    /// TEC or REC at least 128: passive error flags, suspend transmission after each frame.
    Passive,
    /// TEC above 255: neither sends nor receives until recovered.
    BusOff,
}

/// One endpoint's fault-confinement counters, as a controller's error-counter register shows
/// them (FDCAN `ECR`, `PSR`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EndpointErrors {
    /// Error state.
    pub state: ErrorState,
    /// Transmit error counter.
    pub tec: u16,
    /// Receive error counter.
    pub rec: u16,
    /// Highest TEC since creation.
    pub peak_tec: u16,
    /// Highest REC since creation.
    pub peak_rec: u16,
    /// Times the endpoint went bus-off.
    pub bus_off_count: u32,
    /// While a recovery is under way: occurrences of 11 recessive bits seen so far.
    pub recovery_occurrences: Option<u32>,
}

/// Bus counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BusStats {
    /// Frames transmitted successfully.
    pub frames: u64,
    /// Bits on the bus (stuff bits, intermission, partial frames and error frames included).
    pub bits: u64,
    /// Time the bus was busy, ns.
    pub busy_ns: u64,
    /// Frames lost by injection.
    pub dropped: u64,
    /// Transmission attempts destroyed by an error frame (detected errors).
    pub error_frames: u64,
    /// Attempts that were retransmissions of a frame an error frame had destroyed.
    pub retransmissions: u64,
    /// Frames delivered with an undetected payload bit flip.
    pub undetected_corrupted: u64,
    /// Frames duplicated by injection.
    pub duplicated: u64,
    /// Frames reordered by injection.
    pub reordered: u64,
    /// Frames refused because a transmit queue was full.
    pub queue_overflows: u64,
    /// Highest TEC of any endpoint.
    pub peak_tec: u16,
    /// Highest REC of any endpoint.
    pub peak_rec: u16,
    /// Times an endpoint went bus-off (by errors or forced).
    pub bus_off_events: u64,
    /// Bus-off recoveries completed.
    pub recoveries: u64,
}

/// A delivered frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Delivery {
    /// Time the last bit was on the bus, ns.
    pub at_ns: u64,
    /// Sending endpoint.
    pub from: usize,
    /// The frame.
    pub frame: CanFrame,
    /// Endpoints that received it, one bit each (all but the sender and the bus-off ones).
    pub receivers: u64,
}

impl Delivery {
    /// True when endpoint `e` received the frame.
    pub fn reaches(&self, e: usize) -> bool {
        e < 64 && (self.receivers >> e) & 1 == 1
    }
}

/// Bus-off recovery progress of one endpoint.
#[derive(Clone, Copy, Debug, Default)]
struct Recovery {
    occurrences: u32,
    /// Recessive time since the last dominant bit, ns.
    run_ns: u64,
}

#[derive(Clone, Debug)]
struct Endpoint {
    queue: VecDeque<CanFrame>,
    err: EndpointErrors,
    recovery: Option<Recovery>,
    /// Probability that a frame this endpoint sends is destroyed (a fault local to it).
    tx_fault_prob: f64,
    /// The head frame was destroyed by an error frame: its next attempt is a retransmission.
    head_failed: bool,
    /// An error-passive transmitter may not start before this time, ns.
    suspend_until_ns: u64,
}

impl Endpoint {
    fn new() -> Self {
        Self {
            queue: VecDeque::with_capacity(TX_QUEUE_DEPTH),
            err: EndpointErrors::default(),
            recovery: None,
            tx_fault_prob: 0.0,
            head_failed: false,
            suspend_until_ns: 0,
        }
    }

    fn is_off(&self) -> bool {
        self.err.state == ErrorState::BusOff
    }
}

#[derive(Clone, Copy, Debug)]
struct InFlight {
    from: usize,
    frame: CanFrame,
    end_ns: u64,
    /// Destroyed by an error frame.
    error: bool,
}

/// The bus.
#[derive(Clone, Debug)]
pub struct CanBus {
    /// Settings (fault probabilities may change at run time).
    pub config: BusConfig,
    eps: Vec<Endpoint>,
    in_flight: Option<InFlight>,
    now_ns: u64,
    held: Option<(usize, CanFrame)>,
    rng: SimRng,
    stats: BusStats,
    window_start_ns: u64,
    window_busy_ns: u64,
}

/// Streams bits through CAN's CRC-15 and bit-stuffing rule without storing them.
#[derive(Clone, Copy, Debug, Default)]
struct BitStream {
    crc: u16,
    bits: u32,
    stuff: u32,
    run: u32,
    last: Option<bool>,
}

impl BitStream {
    fn bit(&mut self, b: bool, crc: bool) {
        if crc {
            let nxt = b ^ ((self.crc >> 14) & 1 == 1);
            self.crc = (self.crc << 1) & 0x7FFF;
            if nxt {
                self.crc ^= 0x4599;
            }
        }
        self.bits += 1;
        if Some(b) == self.last {
            self.run += 1;
        } else {
            self.run = 1;
            self.last = Some(b);
        }
        if self.run == 5 {
            // The stuff bit is the complement and starts a new run.
            self.stuff += 1;
            self.last = Some(!b);
            self.run = 1;
        }
    }

    fn push(&mut self, value: u32, n: u32, crc: bool) {
        for i in (0..n).rev() {
            self.bit((value >> i) & 1 == 1, crc);
        }
    }
}

fn fd_dlc(len: usize) -> u32 {
    vlca_protocol::frame::FD_LENGTHS
        .iter()
        .position(|&l| l >= len)
        .unwrap_or(15) as u32
}

/// Duration of `frame` on the bus, ns, and its bit count (stuff bits and 3-bit intermission
/// included).
pub fn frame_time_ns(frame: &CanFrame, nominal_bps: u32, data_bps: u32) -> (u64, u32) {
    let id = u32::from(frame.id().raw());
    let data = frame.data();
    if !frame.is_fd() {
        let mut s = BitStream::default();
        s.bit(false, true); // SOF
        s.push(id, 11, true);
        s.push(0, 3, true); // RTR, IDE, r0
        s.push(data.len() as u32, 4, true);
        for &b in data {
            s.push(u32::from(b), 8, true);
        }
        let crc = u32::from(s.crc);
        s.push(crc, 15, false);
        let total = s.bits + s.stuff + 1 + 2 + 7 + 3; // CRC delim, ACK, EOF, intermission
        let ns = u64::from(total) * 1_000_000_000 / u64::from(nominal_bps.max(1));
        (ns, total)
    } else {
        // Arbitration phase: SOF, id, RRS, IDE, FDF, res, BRS (nominal rate).
        let mut a = BitStream::default();
        a.bit(false, false);
        a.push(id, 11, false);
        a.push(0b00101, 5, false);
        let arb = a.bits + a.stuff;
        // Data phase: ESI, DLC, data (dynamic stuffing), stuff count + CRC (fixed stuffing).
        let mut d = BitStream::default();
        d.bit(false, false);
        d.push(fd_dlc(data.len()), 4, false);
        for &b in data {
            d.push(u32::from(b), 8, false);
        }
        let crc_len: u32 = if data.len() <= 16 { 17 } else { 21 };
        let fixed_field = 4 + crc_len; // stuff count (with parity) + CRC
        let fixed_stuff = fixed_field.div_ceil(4) + 1;
        let data_phase = d.bits + d.stuff + fixed_field + fixed_stuff;
        let tail = 1 + 2 + 7 + 3; // CRC delimiter (switches back), ACK, EOF, intermission
        let ns = u64::from(arb + tail) * 1_000_000_000 / u64::from(nominal_bps.max(1))
            + u64::from(data_phase) * 1_000_000_000 / u64::from(data_bps.max(1));
        (ns, arb + data_phase + tail)
    }
}

impl CanBus {
    /// A bus with `endpoints` endpoints (index 0 is the host by convention; at most 64).
    pub fn new(config: BusConfig, endpoints: usize) -> Self {
        Self {
            eps: (0..endpoints.min(64)).map(|_| Endpoint::new()).collect(),
            in_flight: None,
            now_ns: 0,
            held: None,
            rng: SimRng::new(config.seed, 0xB05),
            config,
            stats: BusStats::default(),
            window_start_ns: 0,
            window_busy_ns: 0,
        }
    }

    /// Number of endpoints.
    pub fn endpoints(&self) -> usize {
        self.eps.len()
    }

    /// Bus time now, ns.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    /// Queues a frame for transmission from endpoint `from` (also while it is bus-off: the
    /// frame waits in the controller's buffer, as in an FDCAN in `INIT`).
    pub fn send(&mut self, from: usize, frame: CanFrame) -> Result<(), BusError> {
        let q = &mut self
            .eps
            .get_mut(from)
            .ok_or(BusError::NoEndpoint(from))?
            .queue;
        if q.len() >= TX_QUEUE_DEPTH {
            self.stats.queue_overflows += 1;
            return Err(BusError::QueueFull(from));
        }
        q.push_back(frame);
        Ok(())
    }

    /// Frames waiting in endpoint `from`'s queue (the one on the bus included).
    pub fn pending(&self, from: usize) -> usize {
        self.eps.get(from).map_or(0, |e| e.queue.len())
    }

    /// Counters since creation.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Endpoint `e`'s error counters and state.
    pub fn errors(&self, e: usize) -> Option<EndpointErrors> {
        self.eps.get(e).map(|ep| ep.err)
    }

    /// Endpoint `e`'s error state.
    pub fn error_state(&self, e: usize) -> Option<ErrorState> {
        self.eps.get(e).map(|ep| ep.err.state)
    }

    /// True when endpoint `e` is bus-off.
    pub fn is_bus_off(&self, e: usize) -> bool {
        self.eps.get(e).is_some_and(Endpoint::is_off)
    }

    /// Probability that a frame endpoint `e` sends is destroyed by a detected error (a fault
    /// local to its transmitter: transceiver, stub, connector). Its TEC then rises by 8 per
    /// attempt, so a persistent fault (1.0) takes it bus-off after 32 attempts.
    pub fn set_tx_fault(&mut self, e: usize, prob: f64) -> Result<(), BusError> {
        self.eps
            .get_mut(e)
            .ok_or(BusError::NoEndpoint(e))?
            .tx_fault_prob = prob;
        Ok(())
    }

    /// Forces endpoint `e` bus-off now (TEC 256), as its controller would be after a burst of
    /// errors; a frame it is sending is cut off. It recovers by the usual rule.
    pub fn force_bus_off(&mut self, e: usize) -> Result<(), BusError> {
        let ep = self.eps.get_mut(e).ok_or(BusError::NoEndpoint(e))?;
        if ep.is_off() {
            return Ok(());
        }
        ep.err.tec = BUS_OFF_LIMIT + 1;
        ep.err.peak_tec = ep.err.peak_tec.max(ep.err.tec);
        self.stats.peak_tec = self.stats.peak_tec.max(ep.err.tec);
        self.enter_bus_off(e);
        Ok(())
    }

    /// Starts the bus-off recovery of endpoint `e` (what an STM32 FDCAN driver does by clearing
    /// `CCCR.INIT`): after [`RECOVERY_OCCURRENCES`] × [`BUS_IDLE_BITS`] recessive bits it is
    /// active again with both counters at 0. True when a recovery started now.
    pub fn request_recovery(&mut self, e: usize) -> bool {
        match self.eps.get_mut(e) {
            Some(ep) if ep.is_off() && ep.recovery.is_none() => {
                ep.recovery = Some(Recovery::default());
                ep.err.recovery_occurrences = Some(0);
                true
            }
            _ => false,
        }
    }

    /// Bus load (busy fraction) since the last call, and restarts the window.
    pub fn take_load(&mut self) -> f64 {
        let span = self.now_ns.saturating_sub(self.window_start_ns);
        let load = if span == 0 {
            0.0
        } else {
            self.window_busy_ns as f64 / span as f64
        };
        self.window_start_ns = self.now_ns;
        self.window_busy_ns = 0;
        load
    }

    fn bits_ns(&self, bits: u32) -> u64 {
        u64::from(bits) * 1_000_000_000 / u64::from(self.config.nominal_bps.max(1))
    }

    fn enter_bus_off(&mut self, e: usize) {
        let auto = self.config.auto_recovery;
        if let Some(ep) = self.eps.get_mut(e) {
            ep.err.state = ErrorState::BusOff;
            ep.err.bus_off_count += 1;
            ep.suspend_until_ns = 0;
            self.stats.bus_off_events += 1;
        }
        if auto {
            self.request_recovery(e);
        }
    }

    /// Error state from the counters, after a change of TEC or REC.
    fn update_state(&mut self, e: usize) {
        let Some(ep) = self.eps.get_mut(e) else {
            return;
        };
        if ep.is_off() {
            return;
        }
        ep.err.peak_tec = ep.err.peak_tec.max(ep.err.tec);
        ep.err.peak_rec = ep.err.peak_rec.max(ep.err.rec);
        self.stats.peak_tec = self.stats.peak_tec.max(ep.err.tec);
        self.stats.peak_rec = self.stats.peak_rec.max(ep.err.rec);
        if ep.err.tec > BUS_OFF_LIMIT {
            self.enter_bus_off(e);
            return;
        }
        if ep.err.tec >= ERROR_PASSIVE_LIMIT || ep.err.rec >= ERROR_PASSIVE_LIMIT {
            ep.err.state = ErrorState::Passive;
        } else {
            ep.err.state = ErrorState::Active;
        }
    }

    /// A dominant bit (start of frame): every recovering endpoint banks the complete idle
    /// sequences of its recessive run and starts a new run.
    fn dominant(&mut self) {
        let idle = self.bits_ns(BUS_IDLE_BITS).max(1);
        for ep in &mut self.eps {
            if let Some(r) = ep.recovery.as_mut() {
                r.occurrences += (r.run_ns / idle) as u32;
                r.run_ns = 0;
                ep.err.recovery_occurrences = Some(r.occurrences);
            }
        }
    }

    /// `ns` more of recessive bus for every recovering endpoint; completes recoveries.
    fn recessive(&mut self, ns: u64) {
        let idle = self.bits_ns(BUS_IDLE_BITS).max(1);
        for ep in &mut self.eps {
            let Some(r) = ep.recovery.as_mut() else {
                continue;
            };
            r.run_ns += ns;
            let seen = r.occurrences + (r.run_ns / idle) as u32;
            ep.err.recovery_occurrences = Some(seen.min(RECOVERY_OCCURRENCES));
            if seen >= RECOVERY_OCCURRENCES {
                ep.recovery = None;
                ep.err.recovery_occurrences = None;
                ep.err.state = ErrorState::Active;
                ep.err.tec = 0;
                ep.err.rec = 0;
                self.stats.recoveries += 1;
            }
        }
    }

    /// The next time, after now, at which something may change on an idle bus: a recovery
    /// completes or a suspended transmitter may start.
    fn next_event_ns(&self) -> Option<u64> {
        let idle = self.bits_ns(BUS_IDLE_BITS).max(1);
        let now = self.now_ns;
        let mut next: Option<u64> = None;
        let mut take = |t: u64| {
            if t > now {
                next = Some(next.map_or(t, |n| n.min(t)));
            }
        };
        for ep in &self.eps {
            if !ep.is_off() && !ep.queue.is_empty() {
                take(ep.suspend_until_ns);
            }
            if let Some(r) = ep.recovery {
                let need = u64::from(RECOVERY_OCCURRENCES.saturating_sub(r.occurrences)) * idle;
                take(now + need.saturating_sub(r.run_ns));
            }
        }
        next
    }

    /// Starts the next arbitration winner's attempt; false when no endpoint may send now.
    fn start_next(&mut self) -> bool {
        let now = self.now_ns;
        let mut best: Option<(usize, u16)> = None;
        for (i, ep) in self.eps.iter().enumerate() {
            if ep.is_off() || ep.suspend_until_ns > now {
                continue;
            }
            if let Some(f) = ep.queue.front() {
                let id = f.id().raw();
                if best.is_none_or(|(_, b)| id < b) {
                    best = Some((i, id));
                }
            }
        }
        let Some((i, _)) = best else {
            return false;
        };
        let Some(frame) = self.eps.get(i).and_then(|ep| ep.queue.front().copied()) else {
            return false;
        };
        self.dominant();
        let (ns, bits) = frame_time_ns(&frame, self.config.nominal_bps, self.config.data_bps);
        let c = self.config;
        let mut error = c.corrupt_prob > 0.0 && self.rng.uniform() < c.corrupt_prob;
        let fault = self.eps[i].tx_fault_prob;
        if !error && fault > 0.0 && self.rng.uniform() < fault {
            error = true;
        }
        if self.eps[i].head_failed {
            self.stats.retransmissions += 1;
        }
        let (dur, used) = if error {
            // Detected at a bit between SOF and the ACK delimiter (a CRC error is flagged after
            // the ACK delimiter): the last 10 bits (EOF, intermission) are never reached.
            let body = bits.saturating_sub(10).max(1);
            let k = self.rng.below(body) + 1;
            let body_ns = ns.saturating_sub(self.bits_ns(10));
            let partial = body_ns * u64::from(k) / u64::from(body);
            (
                partial + self.bits_ns(ERROR_FRAME_BITS),
                k + ERROR_FRAME_BITS,
            )
        } else {
            (ns, bits)
        };
        self.stats.bits += u64::from(used);
        self.stats.busy_ns += dur;
        self.window_busy_ns += dur;
        self.in_flight = Some(InFlight {
            from: i,
            frame,
            end_ns: now + dur,
            error,
        });
        true
    }

    /// Runs the bus up to `until_ns`, handing every delivered frame to `deliver`.
    pub fn advance(&mut self, until_ns: u64, mut deliver: impl FnMut(Delivery)) {
        loop {
            match self.in_flight {
                None => {
                    if self.start_next() {
                        continue;
                    }
                    let to = self
                        .next_event_ns()
                        .map_or(until_ns, |t| t.min(until_ns))
                        .max(self.now_ns);
                    self.recessive(to - self.now_ns);
                    self.now_ns = to;
                    if to >= until_ns {
                        return;
                    }
                }
                Some(f) => {
                    if f.end_ns > until_ns {
                        self.now_ns = self.now_ns.max(until_ns);
                        return;
                    }
                    self.in_flight = None;
                    self.now_ns = f.end_ns;
                    self.finish(f, &mut deliver);
                }
            }
        }
    }

    /// Endpoints that receive a frame from `from` now.
    fn receivers(&self, from: usize) -> u64 {
        self.eps
            .iter()
            .enumerate()
            .filter(|(i, ep)| *i != from && !ep.is_off())
            .fold(0, |m, (i, _)| m | 1 << i)
    }

    fn finish(&mut self, f: InFlight, deliver: &mut impl FnMut(Delivery)) {
        let from = f.from;
        let suspend = self.bits_ns(SUSPEND_TRANSMISSION_BITS);
        // Both a frame and an error frame end in 11 recessive bits (ACK delimiter, EOF and
        // intermission; error delimiter and intermission).
        let tail = self.bits_ns(BUS_IDLE_BITS);
        if self.eps.get(from).is_none_or(Endpoint::is_off) {
            // Forced bus-off while sending: cut off, nobody receives, the frame stays queued.
            self.recessive(tail);
            return;
        }
        let rx = self.receivers(from);
        if f.error {
            self.stats.error_frames += 1;
            let ep = &mut self.eps[from];
            ep.head_failed = true;
            ep.err.tec = ep.err.tec.saturating_add(TEC_ERROR_STEP);
            if ep.err.state == ErrorState::Passive {
                ep.suspend_until_ns = f.end_ns + suspend;
            }
            for (i, ep) in self.eps.iter_mut().enumerate() {
                if (rx >> i) & 1 == 1 {
                    ep.err.rec = ep.err.rec.saturating_add(REC_ERROR_STEP).min(255);
                }
            }
            for i in 0..self.eps.len() {
                if i == from || (rx >> i) & 1 == 1 {
                    self.update_state(i);
                }
            }
            self.recessive(tail);
            return;
        }
        let ep = &mut self.eps[from];
        ep.queue.pop_front();
        ep.head_failed = false;
        ep.err.tec = ep.err.tec.saturating_sub(1);
        if ep.err.state == ErrorState::Passive {
            ep.suspend_until_ns = f.end_ns + suspend;
        }
        for (i, ep) in self.eps.iter_mut().enumerate() {
            if (rx >> i) & 1 == 1 {
                ep.err.rec = if ep.err.rec >= ERROR_PASSIVE_LIMIT {
                    REC_PASSIVE_RESET
                } else {
                    ep.err.rec.saturating_sub(1)
                };
            }
        }
        for i in 0..self.eps.len() {
            if i == from || (rx >> i) & 1 == 1 {
                self.update_state(i);
            }
        }
        self.recessive(tail);
        self.stats.frames += 1;
        self.inject_and_deliver(f.end_ns, from, f.frame, rx, deliver);
    }

    fn inject_and_deliver(
        &mut self,
        at_ns: u64,
        from: usize,
        mut frame: CanFrame,
        receivers: u64,
        deliver: &mut impl FnMut(Delivery),
    ) {
        let c = self.config;
        if c.drop_prob > 0.0 && self.rng.uniform() < c.drop_prob {
            self.stats.dropped += 1;
            return;
        }
        if c.undetected_corrupt_prob > 0.0
            && self.rng.uniform() < c.undetected_corrupt_prob
            && !frame.is_empty()
        {
            let mut data = [0u8; 64];
            let n = frame.len();
            data[..n].copy_from_slice(frame.data());
            let bit = self.rng.below(n as u32 * 8) as usize;
            data[bit / 8] ^= 1 << (bit % 8);
            if let Ok(f) = CanFrame::from_parts(frame.id().raw(), &data[..n], frame.is_fd()) {
                frame = f;
                self.stats.undetected_corrupted += 1;
            }
        }
        if c.reorder_prob > 0.0 && self.held.is_none() && self.rng.uniform() < c.reorder_prob {
            self.held = Some((from, frame));
            self.stats.reordered += 1;
            return;
        }
        deliver(Delivery {
            at_ns,
            from,
            frame,
            receivers,
        });
        if c.duplicate_prob > 0.0 && self.rng.uniform() < c.duplicate_prob {
            self.stats.duplicated += 1;
            deliver(Delivery {
                at_ns,
                from,
                frame,
                receivers,
            });
        }
        if let Some((hf, hframe)) = self.held.take() {
            deliver(Delivery {
                at_ns,
                from: hf,
                frame: hframe,
                receivers: self.receivers(hf),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16, n: usize) -> CanFrame {
        CanFrame::from_parts(id, &[0x55; 8][..n], false).unwrap()
    }

    #[test]
    fn classic_frame_bit_counts() {
        // 8 data bytes: 108 bits + 3 intermission before stuffing; at most 24 stuff bits.
        let (ns, bits) = frame_time_ns(&frame(0x123, 8), 1_000_000, 1_000_000);
        assert!((111..=135).contains(&bits), "{bits}");
        assert_eq!(ns, u64::from(bits) * 1000);
        // All-zero payload with id 0 is close to the worst case.
        let z = CanFrame::from_parts(0, &[0; 8], false).unwrap();
        let (_, zbits) = frame_time_ns(&z, 1_000_000, 1_000_000);
        assert!(zbits > bits && zbits <= 135, "{zbits}");
    }

    #[test]
    fn lowest_id_wins_arbitration() {
        let mut bus = CanBus::new(BusConfig::default(), 3);
        bus.send(1, frame(0x300, 8)).unwrap();
        bus.send(2, frame(0x100, 8)).unwrap();
        let mut got = Vec::new();
        bus.advance(1_000_000, |d| {
            got.push((d.from, d.frame.id().raw(), d.at_ns))
        });
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].1, 0x100);
        assert_eq!(got[1].1, 0x300);
        assert!(got[1].2 > got[0].2);
    }

    #[test]
    fn fd_data_phase_is_faster() {
        let f = CanFrame::from_parts(0x10, &[0xA5; 64], true).unwrap();
        let (fast, _) = frame_time_ns(&f, 1_000_000, 5_000_000);
        let (slow, _) = frame_time_ns(&f, 1_000_000, 1_000_000);
        assert!(fast * 3 < slow);
    }

    #[test]
    fn injected_loss_is_seeded_and_counted() {
        let cfg = BusConfig {
            drop_prob: 0.1,
            seed: 7,
            ..BusConfig::default()
        };
        let run = || {
            let mut bus = CanBus::new(cfg, 2);
            let mut n = 0;
            for k in 0..1000u64 {
                bus.send(0, frame(0x200, 8)).unwrap();
                bus.advance((k + 1) * 200_000, |_| n += 1);
            }
            (n, bus.stats().dropped)
        };
        let (n, dropped) = run();
        assert_eq!(n + dropped as usize, 1000);
        assert!((60..140).contains(&dropped), "{dropped}");
        assert_eq!(run(), (n, dropped));
    }

    #[test]
    fn load_accounts_busy_time() {
        let mut bus = CanBus::new(BusConfig::default(), 2);
        for k in 0..100u64 {
            bus.send(0, frame(0x200, 8)).unwrap();
            bus.advance((k + 1) * 1_000_000, |_| {});
        }
        let load = bus.take_load();
        assert!(load > 0.1 && load < 0.14, "{load}");
    }

    #[test]
    fn duplication_and_reordering_are_injected() {
        let cfg = BusConfig {
            duplicate_prob: 0.2,
            reorder_prob: 0.2,
            seed: 3,
            ..BusConfig::default()
        };
        let mut bus = CanBus::new(cfg, 2);
        let mut got = Vec::new();
        for k in 0..200u16 {
            let f = CanFrame::from_parts(0x100 + (k % 200), &[k as u8], false).unwrap();
            bus.send(0, f).unwrap();
            bus.advance(u64::from(k + 1) * 200_000, |d| got.push(d.frame.data()[0]));
        }
        let st = bus.stats();
        assert!(st.duplicated > 10 && st.reordered > 10, "{st:?}");
        assert_eq!(
            got.len() as u64,
            200 + st.duplicated - u64::from(bus.held.is_some())
        );
        assert!(
            got.windows(2).any(|w| w[1] < w[0]),
            "some frame must arrive out of order"
        );
    }

    /// Advances in 10 µs steps, collecting (time, sender, first payload byte, receivers).
    fn run(bus: &mut CanBus, until_ns: u64, got: &mut Vec<(u64, usize, u8, u64)>) {
        let mut t = bus.now_ns();
        while t < until_ns {
            t = (t + 10_000).min(until_ns);
            bus.advance(t, |d| {
                got.push((d.at_ns, d.from, d.frame.data()[0], d.receivers));
            });
        }
    }

    /// Runs endpoint `e`'s attempts with a transmit fault until exactly `n` error frames have
    /// ended; the attempt after them (if any) starts fault-free.
    fn fail_n(bus: &mut CanBus, e: usize, n: u64) {
        bus.set_tx_fault(e, 1.0).unwrap();
        while bus.stats().error_frames < n {
            let t = bus.now_ns();
            bus.advance(t, |_| {});
            let Some(f) = bus.in_flight else {
                break;
            };
            if bus.stats().error_frames + 1 >= n {
                bus.set_tx_fault(e, 0.0).unwrap();
            }
            bus.advance(f.end_ns, |_| {});
        }
        bus.set_tx_fault(e, 0.0).unwrap();
    }

    fn tec(bus: &CanBus, e: usize) -> u16 {
        bus.errors(e).unwrap().tec
    }

    fn rec(bus: &CanBus, e: usize) -> u16 {
        bus.errors(e).unwrap().rec
    }

    #[test]
    fn detected_error_destroys_the_frame_and_it_is_retransmitted() {
        let mut bus = CanBus::new(BusConfig::default(), 3);
        let f = frame(0x200, 8);
        let (ns, bits) = frame_time_ns(&f, 1_000_000, 5_000_000);
        bus.set_tx_fault(1, 1.0).unwrap();
        bus.send(1, f).unwrap();
        let mut got = Vec::new();
        bus.advance(0, |d| got.push(d.at_ns));
        let attempt = bus.in_flight.unwrap();
        assert!(attempt.error);
        let err_ns = attempt.end_ns;
        assert_eq!(bus.stats().busy_ns, err_ns);
        // The retransmission, which starts when the error frame ends, is fault-free.
        bus.set_tx_fault(1, 0.0).unwrap();
        bus.advance(err_ns, |d| got.push(d.at_ns));
        // Partial frame (1 bit up to the ACK delimiter) plus the 23-bit error frame, 1 µs a bit.
        assert!(
            (u64::from(1 + ERROR_FRAME_BITS) * 1000
                ..=u64::from(bits - 10 + ERROR_FRAME_BITS) * 1000)
                .contains(&err_ns),
            "{err_ns}"
        );
        assert!(got.is_empty(), "no endpoint receives a destroyed frame");
        assert_eq!((tec(&bus, 1), rec(&bus, 0), rec(&bus, 2)), (8, 1, 1));
        assert_eq!(
            bus.pending(1),
            1,
            "the frame stays at the head of its queue"
        );
        bus.advance(10_000_000, |d| got.push(d.at_ns));
        // Retransmitted at once: arbitration right after the error frame's intermission.
        assert_eq!(got, vec![err_ns + ns]);
        let st = bus.stats();
        assert_eq!((st.frames, st.error_frames, st.retransmissions), (1, 1, 1));
        assert_eq!((tec(&bus, 1), rec(&bus, 0), rec(&bus, 2)), (7, 0, 0));
        assert_eq!(st.busy_ns, err_ns + ns);
        assert_eq!(bus.pending(1), 0);
    }

    #[test]
    fn counters_follow_the_fault_confinement_rules() {
        let mut bus = CanBus::new(BusConfig::default(), 3);
        bus.send(1, frame(0x200, 8)).unwrap();
        let mut got = Vec::new();
        fail_n(&mut bus, 1, 5);
        // 5 errors: TEC 40, each receiver REC 5; endpoint 2 never transmitted, TEC 0.
        assert_eq!(
            (tec(&bus, 1), rec(&bus, 0), rec(&bus, 2), tec(&bus, 2)),
            (40, 5, 5, 0)
        );
        for k in 0..3u8 {
            bus.send(1, CanFrame::from_parts(0x200, &[k], false).unwrap())
                .unwrap();
        }
        let t = bus.now_ns() + 2_000_000;
        run(&mut bus, t, &mut got);
        // 4 successes: TEC −1 each, REC −1 each.
        assert_eq!(got.len(), 4);
        assert_eq!((tec(&bus, 1), rec(&bus, 0), rec(&bus, 2)), (36, 1, 1));
        assert_eq!(bus.errors(1).unwrap().peak_tec, 40);
        assert_eq!(bus.stats().peak_tec, 40);
        assert_eq!(bus.error_state(1), Some(ErrorState::Active));
    }

    #[test]
    fn transmitter_is_error_passive_from_tec_128() {
        let mut bus = CanBus::new(BusConfig::default(), 2);
        bus.set_tx_fault(1, 1.0).unwrap();
        bus.send(1, frame(0x200, 8)).unwrap();
        let mut got = Vec::new();
        let mut seen = Vec::new();
        for k in 1..=16 {
            let t = bus.now_ns();
            bus.advance(t, |_| {});
            let f = bus.in_flight.unwrap();
            if k == 16 {
                bus.set_tx_fault(1, 0.0).unwrap();
            }
            bus.advance(f.end_ns, |_| {});
            seen.push((tec(&bus, 1), bus.error_state(1).unwrap()));
        }
        assert_eq!(seen[14], (120, ErrorState::Active));
        assert!(seen[..15].iter().all(|s| s.1 == ErrorState::Active));
        assert_eq!(seen[15], (128, ErrorState::Passive));
        let t = bus.now_ns() + 1_000_000;
        run(&mut bus, t, &mut got);
        // One success: 127, active again.
        assert_eq!((got.len(), tec(&bus, 1)), (1, 127));
        assert_eq!(bus.error_state(1), Some(ErrorState::Active));
    }

    #[test]
    fn passive_transmitter_suspends_transmission_for_8_bits() {
        let mut bus = CanBus::new(BusConfig::default(), 2);
        bus.send(1, frame(0x200, 8)).unwrap();
        fail_n(&mut bus, 1, 20);
        bus.send(1, frame(0x200, 8)).unwrap();
        let mut got = Vec::new();
        let t = bus.now_ns() + 2_000_000;
        run(&mut bus, t, &mut got);
        assert_eq!(got.len(), 2);
        let (ns, _) = frame_time_ns(&frame(0x200, 8), 1_000_000, 5_000_000);
        // TEC 160 − 1: still passive, so the second frame starts 8 bits after the first.
        assert_eq!(got[1].0 - got[0].0, ns + 8_000);
        assert_eq!(bus.error_state(1), Some(ErrorState::Passive));
    }

    #[test]
    fn receiver_is_error_passive_from_rec_128_and_drops_back_to_120() {
        // Four faulty transmitters, 32 errors each before they are bus-off: the healthy
        // endpoint 0 counts all 128.
        let mut bus = CanBus::new(BusConfig::default(), 6);
        for e in 1..=4usize {
            bus.set_tx_fault(e, 1.0).unwrap();
            bus.send(e, frame(0x100 + e as u16, 8)).unwrap();
        }
        let mut got = Vec::new();
        run(&mut bus, 50_000_000, &mut got);
        assert!(got.is_empty());
        assert_eq!(bus.stats().error_frames, 128);
        assert_eq!(rec(&bus, 0), 128);
        assert_eq!(bus.error_state(0), Some(ErrorState::Passive));
        // Endpoint 5 also saw all 128, but is only a receiver: TEC 0, passive by REC alone.
        assert_eq!((tec(&bus, 5), rec(&bus, 5)), (0, 128));
        for e in 1..=4 {
            assert!(bus.is_bus_off(e), "endpoint {e}");
        }
        bus.send(5, frame(0x300, 8)).unwrap();
        let t = bus.now_ns() + 1_000_000;
        run(&mut bus, t, &mut got);
        assert_eq!(got.len(), 1);
        assert_eq!(rec(&bus, 0), REC_PASSIVE_RESET);
        assert_eq!(bus.error_state(0), Some(ErrorState::Active));
    }

    #[test]
    fn bus_off_above_255_neither_sends_nor_receives() {
        let mut bus = CanBus::new(BusConfig::default(), 3);
        bus.set_tx_fault(1, 1.0).unwrap();
        bus.send(1, frame(0x200, 8)).unwrap();
        bus.send(1, frame(0x201, 8)).unwrap();
        while bus.stats().error_frames < 31 {
            let t = bus.now_ns() + 1000;
            bus.advance(t, |_| {});
        }
        assert_eq!(tec(&bus, 1), 248);
        assert_eq!(bus.error_state(1), Some(ErrorState::Passive));
        while bus.stats().error_frames < 32 {
            let t = bus.now_ns() + 1000;
            bus.advance(t, |_| {});
        }
        assert_eq!(tec(&bus, 1), 256);
        assert_eq!(bus.error_state(1), Some(ErrorState::BusOff));
        assert_eq!(bus.stats().bus_off_events, 1);
        // Bus-off: no more attempts, its frames wait, and it does not receive.
        let mut got = Vec::new();
        bus.send(2, frame(0x300, 8)).unwrap();
        let t = bus.now_ns() + 10_000_000;
        run(&mut bus, t, &mut got);
        assert_eq!(bus.stats().error_frames, 32);
        assert_eq!(bus.pending(1), 2);
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].1, got[0].3), (2, 0b001));
        assert!(bus.is_bus_off(1), "no recovery without a request");
    }

    /// Endpoint 1 bus-off by errors, the bus idle afterwards; returns the bus.
    fn bus_off_bus(cfg: BusConfig) -> CanBus {
        let mut bus = CanBus::new(cfg, 3);
        bus.set_tx_fault(1, 1.0).unwrap();
        bus.send(1, frame(0x200, 8)).unwrap();
        while bus.errors(1).unwrap().bus_off_count == 0 {
            let t = bus.now_ns() + 1000;
            bus.advance(t, |_| {});
        }
        bus.set_tx_fault(1, 0.0).unwrap();
        bus
    }

    #[test]
    fn recovery_takes_128_times_11_recessive_bits_after_the_request() {
        let mut bus = bus_off_bus(BusConfig::default());
        let t0 = bus.now_ns() + 5_000_000;
        bus.advance(t0, |_| {});
        assert!(bus.is_bus_off(1));
        assert!(bus.request_recovery(1));
        assert!(!bus.request_recovery(1), "already under way");
        // 128 × 11 bits at 1 Mbit/s = 1.408 ms of idle bus.
        let mut got = Vec::new();
        bus.advance(t0 + 1_407_000, |d| got.push(d.at_ns));
        assert!(bus.is_bus_off(1));
        assert_eq!(bus.errors(1).unwrap().recovery_occurrences, Some(127));
        bus.advance(t0 + 1_408_000, |d| got.push(d.at_ns));
        let e = bus.errors(1).unwrap();
        assert_eq!((e.state, e.tec, e.rec), (ErrorState::Active, 0, 0));
        assert_eq!(bus.stats().recoveries, 1);
        // Its waiting frame goes out at once.
        bus.advance(t0 + 3_000_000, |d| got.push(d.at_ns));
        let (ns, _) = frame_time_ns(&frame(0x200, 8), 1_000_000, 5_000_000);
        assert_eq!(got, vec![t0 + 1_408_000 + ns]);
    }

    #[test]
    fn recovery_on_a_busy_bus_counts_one_occurrence_per_frame() {
        let mut bus = bus_off_bus(BusConfig::default());
        // Back-to-back frames from endpoint 2: only each frame's 11-bit tail is recessive.
        for k in 0..60u8 {
            bus.send(2, CanFrame::from_parts(0x300, &[k; 8], false).unwrap())
                .unwrap();
        }
        assert!(bus.request_recovery(1));
        let mut n = 0;
        while bus.pending(2) > 0 {
            let t = bus.now_ns() + 1000;
            bus.advance(t, |_| n += 1);
        }
        // 60 frames: 60 occurrences (the first frame may start before the request's first idle
        // sequence completes).
        let occ = bus.errors(1).unwrap().recovery_occurrences.unwrap();
        assert!((60..=61).contains(&occ), "{occ}");
        assert!(bus.is_bus_off(1));
        // The rest on the idle bus: 67 more sequences at most.
        let t = bus.now_ns();
        bus.advance(t + (128 - 60) * 11_000, |_| {});
        assert!(!bus.is_bus_off(1));
    }

    #[test]
    fn auto_recovery_needs_no_request() {
        let mut bus = bus_off_bus(BusConfig {
            auto_recovery: true,
            ..BusConfig::default()
        });
        let t0 = bus.now_ns();
        assert!(bus.is_bus_off(1));
        assert!(!bus.request_recovery(1), "already recovering");
        bus.advance(t0 + 1_408_000 + 11_000, |_| {});
        assert_eq!(bus.error_state(1), Some(ErrorState::Active));
        // It then sends its frame.
        let mut n = 0;
        bus.advance(t0 + 3_000_000, |_| n += 1);
        assert_eq!(n, 1);
    }

    #[test]
    fn forced_bus_off_neither_sends_nor_wins_and_recovers() {
        let mut bus = CanBus::new(BusConfig::default(), 3);
        bus.force_bus_off(1).unwrap();
        bus.send(1, frame(0x001, 8)).unwrap();
        bus.send(2, frame(0x300, 8)).unwrap();
        let mut got = Vec::new();
        run(&mut bus, 1_000_000, &mut got);
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].1, got[0].3), (2, 0b001));
        assert_eq!(bus.pending(1), 1);
        assert_eq!(tec(&bus, 1), 256);
        assert!(bus.request_recovery(1));
        run(&mut bus, 3_000_000, &mut got);
        assert_eq!(got.len(), 2);
        assert_eq!(got[1].1, 1);
        assert_eq!(bus.pending(1), 0);
    }

    #[test]
    fn detected_corruption_delivers_every_frame_once_and_intact() {
        let cfg = BusConfig {
            corrupt_prob: 0.1,
            seed: 5,
            ..BusConfig::default()
        };
        let mut bus = CanBus::new(cfg, 2);
        let mut got = Vec::new();
        for k in 0..1000u64 {
            bus.send(
                0,
                CanFrame::from_parts(0x200, &[k as u8; 8], false).unwrap(),
            )
            .unwrap();
            bus.advance((k + 1) * 500_000, |d| got.push(d.frame.data()[0]));
        }
        let st = bus.stats();
        assert_eq!(got.len(), 1000);
        assert!(got.iter().enumerate().all(|(k, &b)| b == k as u8));
        assert!((60..140).contains(&st.error_frames), "{st:?}");
        assert_eq!(st.retransmissions, st.error_frames);
        assert_eq!(st.undetected_corrupted, 0);
        // 8 up per error, 1 down per success: drifts to zero at 10 %, never near 128 here.
        assert!(st.peak_tec > 8 && st.peak_tec < 128, "{st:?}");
    }

    #[test]
    fn undetected_corruption_delivers_a_wrong_frame() {
        let cfg = BusConfig {
            undetected_corrupt_prob: 0.2,
            seed: 9,
            ..BusConfig::default()
        };
        let mut bus = CanBus::new(cfg, 2);
        let mut wrong = 0u64;
        for k in 0..500u64 {
            bus.send(0, frame(0x200, 8)).unwrap();
            bus.advance((k + 1) * 200_000, |d| {
                wrong += u64::from(d.frame.data() != [0x55; 8]);
            });
        }
        let st = bus.stats();
        assert_eq!(wrong, st.undetected_corrupted);
        assert!((60..140).contains(&wrong), "{wrong}");
        assert_eq!((st.error_frames, st.frames), (0, 500));
    }
}
