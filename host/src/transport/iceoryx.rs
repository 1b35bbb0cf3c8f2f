//! The virtual bus: iceoryx2 publish-subscribe over shared memory. Zero copy, no daemon, any
//! number of processes (up to [`MAX_PARTICIPANTS`]) attach to the same bus name.
//!
//! # Design
//! - One service `<prefix>/<name>/frames` per bus. Every participant (`vlca sim`, `vlca stream`,
//!   `vlca record`, the Python package, ...) publishes and subscribes on it, like stations on
//!   one CAN wire, and drops the samples that carry its own origin id.
//! - `<prefix>` comes from the environment variable [`PREFIX_ENV`] (default `vlca`), so that
//!   parallel test runs use disjoint services and cannot meet.
//! - No silent loss: overflow is *not* safe (the default overwrites the oldest sample), each
//!   subscriber holds [`SUBSCRIBER_BUFFER`] samples, the publisher discards (instead of blocking)
//!   only when a subscriber is that far behind, and every sample carries a per-origin sequence
//!   number so that a receiver counts any gap in [`Transport::lost_frames`].
//! - No history: a late joiner does not get stale commands.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::ipc_threadsafe;
use vlca_protocol::CanFrame;

use super::{Transport, TransportError};

/// Environment variable that sets the service-name prefix of the virtual bus.
pub const PREFIX_ENV: &str = "VLCA_BUS_PREFIX";
/// Prefix used when [`PREFIX_ENV`] is unset.
pub const DEFAULT_PREFIX: &str = "vlca";
/// Samples each subscriber can hold before the publisher discards: about 0.5 s of a two-node
/// leg at 1 kHz with telemetry, acknowledgements and commands (about 8000 frames/s).
pub const SUBSCRIBER_BUFFER: usize = 4096;
/// Largest number of processes (publishers, subscribers, nodes) on one bus.
pub const MAX_PARTICIPANTS: usize = 16;
/// Emergency stops that may be on their way at once on a bus's emergency lane.
///
/// The lane is a second service, `<prefix>/<name>/estop`, that only `vlca estop` publishes on
/// and only the serving simulator listens to, so that an emergency stop never needs one of the
/// [`MAX_PARTICIPANTS`] slots of the frame service.
pub const ESTOP_LANE_PUBLISHERS: usize = 32;
/// Samples the lane's listener holds; an emergency stop is idempotent, so a few suffice.
const ESTOP_LANE_BUFFER: usize = 16;

type Svc = ipc_threadsafe::Service;

/// One frame as it travels on the virtual bus (fixed size, `repr(C)`, shared memory safe).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("vlca::BusSample")]
pub struct BusSample {
    /// The sending participant (random per [`IceoryxBus`]), used to drop our own frames.
    pub origin: u64,
    /// Per-origin sequence number, to count lost samples.
    pub seq: u64,
    /// 11-bit CAN id.
    pub id: u16,
    /// Payload length in bytes.
    pub len: u8,
    /// Bit 0: CAN FD framing.
    pub flags: u8,
    /// Padding, zero.
    pub reserved: [u8; 4],
    /// Payload (first `len` bytes valid).
    pub data: [u8; 64],
}

impl BusSample {
    /// Wraps a frame.
    pub fn from_frame(origin: u64, seq: u64, frame: &CanFrame) -> Self {
        let mut data = [0u8; 64];
        data[..frame.len()].copy_from_slice(frame.data());
        Self {
            origin,
            seq,
            id: frame.id().raw(),
            len: frame.len() as u8,
            flags: u8::from(frame.is_fd()),
            reserved: [0; 4],
            data,
        }
    }

    /// The frame inside, or why it is not one.
    pub fn to_frame(&self) -> Result<CanFrame, vlca_protocol::FrameError> {
        let len = usize::from(self.len).min(64);
        CanFrame::from_parts(self.id, &self.data[..len], self.flags & 1 != 0)
    }
}

/// Longest iceoryx2 service name, bytes (`iceoryx2::constants::MAX_SERVICE_NAME_LENGTH`; a
/// test checks it against `ServiceName::max_len`).
pub const MAX_SERVICE_NAME_LEN: usize = 255;
/// What [`service_name`] adds around the prefix and the bus name: `/` and `/frames`.
const SERVICE_NAME_FRAME: usize = "//frames".len();

/// The prefix in use: [`PREFIX_ENV`], else [`DEFAULT_PREFIX`].
pub fn prefix() -> String {
    std::env::var(PREFIX_ENV).unwrap_or_else(|_| DEFAULT_PREFIX.to_string())
}

/// The service name for bus `name` under the current prefix.
pub fn service_name(name: &str) -> String {
    format!("{}/{name}/frames", prefix())
}

/// Why `text` is not a prefix or bus name (`what` names it in the message): it must be
/// non-empty ASCII letters, digits, `_`, `-` and `.`, so that one service name can never be
/// read as another prefix's (`a/b` under `x` against `b` under `x/a`).
pub fn check_name_part(what: &str, text: &str) -> Result<(), String> {
    if text.is_empty() {
        return Err(format!("{what} must not be empty"));
    }
    if let Some(c) = text
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
    {
        return Err(format!(
            "{what} `{text}` holds `{c}`: only letters, digits, `_`, `-` and `.` are allowed"
        ));
    }
    Ok(())
}

/// Checks that `prefix` and the bus `name` make a valid service name: each a
/// [`check_name_part`], and `<prefix>/<name>/frames` at most [`MAX_SERVICE_NAME_LEN`] bytes.
pub fn check_service_name(prefix: &str, name: &str) -> Result<(), String> {
    check_name_part("the bus prefix", prefix)?;
    check_name_part("the bus name", name)?;
    let len = prefix.len() + name.len() + SERVICE_NAME_FRAME;
    if len > MAX_SERVICE_NAME_LEN {
        return Err(format!(
            "the service name `<prefix>/<name>/frames` would be {len} bytes; iceoryx2 allows at \
             most {MAX_SERVICE_NAME_LEN}, so prefix and bus name together may have at most {} \
             (prefix {}, bus name {})",
            MAX_SERVICE_NAME_LEN - SERVICE_NAME_FRAME,
            prefix.len(),
            name.len()
        ));
    }
    Ok(())
}

/// The emergency lane's service name for bus `name` under the current prefix.
pub fn estop_lane_name(name: &str) -> String {
    format!("{}/{name}/estop", prefix())
}

fn open_err(spec: &str, what: &str, e: &dyn std::fmt::Display) -> TransportError {
    TransportError::Open {
        bus: spec.to_string(),
        reason: format!("{what}: {e}"),
    }
}

fn new_node(spec: &str) -> Result<Node<Svc>, TransportError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node = NodeBuilder::new()
        // vlca installs its own Ctrl-C handling (safe disable), iceoryx2 must not.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| open_err(spec, "node", &e))?;
    // Remove what crashed participants left behind (best effort).
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

type LanePort = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, BusSample, ()>;

/// Opens (or creates) bus `name`'s emergency lane; every participant asks for the same limits.
fn lane_service(node: &Node<Svc>, spec: &str, name: &str) -> Result<LanePort, TransportError> {
    let lane = estop_lane_name(name);
    let service_name: ServiceName = lane.as_str().try_into().map_err(
        |e: iceoryx2::service::service_name::ServiceNameError| open_err(spec, "lane name", &e),
    )?;
    node.service_builder(&service_name)
        .publish_subscribe::<BusSample>()
        .enable_safe_overflow(false)
        .history_size(0)
        .subscriber_max_buffer_size(ESTOP_LANE_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(ESTOP_LANE_PUBLISHERS)
        .max_subscribers(4)
        .max_nodes(ESTOP_LANE_PUBLISHERS + 4)
        .open_or_create()
        .map_err(|e| open_err(spec, "estop lane", &e))
}

/// Sends `frame` on bus `name`'s emergency lane and returns how many serving simulators it
/// reached (0: none is serving this bus, or it runs a vlca without the lane).
///
/// Used by `vlca estop`: it attaches only to the lane, so it works however many participants
/// hold the frame service.
pub fn send_on_estop_lane(name: &str, frame: &CanFrame) -> Result<usize, TransportError> {
    let spec = format!("iceoryx2:{name}");
    let node = new_node(&spec)?;
    let service = lane_service(&node, &spec, name)?;
    let publisher = service
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .max_loaned_samples(1)
        .create()
        .map_err(|e| open_err(&spec, "estop lane publisher", &e))?;
    let reached = publisher
        .send_copy(BusSample::from_frame(fresh_origin(), 1, frame))
        .map_err(|e| TransportError::Send {
            bus: spec.clone(),
            reason: e.to_string(),
        })?;
    // A subscriber loses what a publisher sent if the publisher is gone before it received
    // it (iceoryx2 drops the connection first), so stay until the listener, which polls every
    // 100 us or faster, has taken it.
    std::thread::sleep(LINGER);
    Ok(reached)
}

/// How long a short-lived sender (`vlca estop`) stays attached after its last frame: iceoryx2
/// discards delivered samples its subscribers have not received yet when the publisher leaves.
pub const LINGER: std::time::Duration = std::time::Duration::from_millis(50);

fn fresh_origin() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let pid = u64::from(std::process::id());
    // splitmix64 of (pid, counter, time): distinct per participant with overwhelming probability.
    let mut z = (pid << 40) ^ nanos ^ COUNTER.fetch_add(1, Ordering::Relaxed).wrapping_mul(0x9E37);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    match z ^ (z >> 31) {
        // Reserved tags of `Transport::try_recv_from`.
        super::UNKNOWN_ORIGIN | super::ESTOP_LANE_ORIGIN => 1,
        z => z,
    }
}

/// A participant on the iceoryx2 virtual bus.
pub struct IceoryxBus {
    spec: String,
    origin: u64,
    seq: u64,
    publisher: Publisher<Svc, BusSample, ()>,
    subscriber: Subscriber<Svc, BusSample, ()>,
    /// The emergency lane, when serving.
    lane: Option<Subscriber<Svc, BusSample, ()>>,
    last_seq: HashMap<u64, u64>,
    lost: u64,
    // Keeps the node alive as long as the ports.
    _node: Node<Svc>,
}

impl IceoryxBus {
    /// Attaches to bus `name` (creating it when this is the first participant).
    pub fn open(name: &str) -> Result<Self, TransportError> {
        Self::open_with(name, false)
    }

    /// Attaches to bus `name` as the simulator that serves it: also listens on the emergency
    /// lane ([`send_on_estop_lane`]), whose frames [`Transport::try_recv_from`] returns first,
    /// tagged [`super::ESTOP_LANE_ORIGIN`].
    pub fn open_serving(name: &str) -> Result<Self, TransportError> {
        Self::open_with(name, true)
    }

    fn open_with(name: &str, serving: bool) -> Result<Self, TransportError> {
        let spec = format!("iceoryx2:{name}");
        let node = new_node(&spec)?;
        let err = |what: &str, e: &dyn std::fmt::Display| open_err(&spec, what, e);
        check_service_name(&prefix(), name).map_err(|e| err("service name", &e))?;
        let svc_name = service_name(name);
        let service_name: ServiceName = svc_name.as_str().try_into().map_err(
            |e: iceoryx2::service::service_name::ServiceNameError| err("service name", &e),
        )?;
        let service = node
            .service_builder(&service_name)
            .publish_subscribe::<BusSample>()
            .enable_safe_overflow(false)
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(4)
            .max_publishers(MAX_PARTICIPANTS)
            .max_subscribers(MAX_PARTICIPANTS)
            .max_nodes(MAX_PARTICIPANTS)
            .open_or_create()
            .map_err(|e| err("service", &e))?;
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(4)
            .create()
            .map_err(|e| err("publisher", &e))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| err("subscriber", &e))?;
        let lane = if serving {
            let lane = lane_service(&node, &spec, name)?;
            Some(
                lane.subscriber_builder()
                    .buffer_size(ESTOP_LANE_BUFFER)
                    .create()
                    .map_err(|e| err("estop lane subscriber", &e))?,
            )
        } else {
            None
        };
        Ok(Self {
            spec,
            origin: fresh_origin(),
            seq: 0,
            publisher,
            subscriber,
            lane,
            last_seq: HashMap::new(),
            lost: 0,
            _node: node,
        })
    }

    /// The next frame of the main service with its sender.
    fn recv_main(&mut self) -> Result<Option<(u64, CanFrame)>, TransportError> {
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| TransportError::Recv {
                    bus: self.spec.clone(),
                    reason: e.to_string(),
                })?;
            let Some(sample) = sample else {
                return Ok(None);
            };
            let s: BusSample = *sample.payload();
            drop(sample);
            if s.origin == self.origin {
                continue;
            }
            if let Some(prev) = self.last_seq.insert(s.origin, s.seq) {
                if s.seq > prev + 1 {
                    self.lost += s.seq - prev - 1;
                }
            }
            return self.frame_of(&s).map(|f| Some((s.origin, f)));
        }
    }

    fn frame_of(&self, s: &BusSample) -> Result<CanFrame, TransportError> {
        s.to_frame().map_err(|e| TransportError::BadFrame {
            bus: self.spec.clone(),
            reason: e.to_string(),
        })
    }
}

impl Transport for IceoryxBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.seq += 1;
        let sample = BusSample::from_frame(self.origin, self.seq, frame);
        self.publisher
            .send_copy(sample)
            .map(|_| ())
            .map_err(|e| TransportError::Send {
                bus: self.spec.clone(),
                reason: e.to_string(),
            })
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        Ok(self.try_recv_from()?.map(|(_, f)| f))
    }

    fn try_recv_from(&mut self) -> Result<Option<(u64, CanFrame)>, TransportError> {
        if let Some(lane) = &self.lane {
            let sample = lane.receive().map_err(|e| TransportError::Recv {
                bus: self.spec.clone(),
                reason: e.to_string(),
            })?;
            if let Some(sample) = sample {
                let s: BusSample = *sample.payload();
                drop(sample);
                return self
                    .frame_of(&s)
                    .map(|f| Some((super::ESTOP_LANE_ORIGIN, f)));
            }
        }
        self.recv_main()
    }

    fn supports_fd(&self) -> bool {
        true
    }

    /// The virtual bus carries FD frames, and the simulator's nodes run the firmware core,
    /// which takes the setpoints' FD forms.
    fn fd_setpoints(&self) -> bool {
        true
    }

    fn lost_frames(&self) -> u64 {
        self.lost
    }

    fn describe(&self) -> String {
        self.spec.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn unique_bus(tag: &str) -> String {
        format!(
            "test-{tag}-{}-{:x}",
            std::process::id(),
            fresh_origin() & 0xFFFF
        )
    }

    #[test]
    fn the_service_name_limit_is_iceoryx2s() {
        assert_eq!(MAX_SERVICE_NAME_LEN, ServiceName::max_len());
        let longest = "x".repeat(MAX_SERVICE_NAME_LEN - SERVICE_NAME_FRAME - 4);
        assert!(check_service_name("vlca", &longest).is_ok());
        let name = format!("vlca/{longest}/frames");
        let parsed: Result<ServiceName, _> = name.as_str().try_into();
        assert!(parsed.is_ok());
        let e = check_service_name("vlca", &format!("{longest}x")).unwrap_err();
        assert!(e.contains("at most 255"), "{e}");
        for (p, n) in [("", "leg"), ("a/b", "leg"), ("vlca", "a b")] {
            assert!(check_service_name(p, n).is_err(), "{p:?} {n:?}");
        }
    }

    #[test]
    fn sample_round_trips_frames() {
        let f = CanFrame::from_parts(0x123, &[9; 12], true).unwrap();
        let s = BusSample::from_frame(7, 1, &f);
        assert_eq!(s.to_frame().unwrap(), f);
        let c = CanFrame::from_parts(0x7FF, &[1, 2], false).unwrap();
        assert_eq!(BusSample::from_frame(7, 2, &c).to_frame().unwrap(), c);
    }

    #[test]
    fn two_participants_exchange_frames_and_ignore_their_own() {
        let name = unique_bus("pair");
        let mut a = IceoryxBus::open(&name).unwrap();
        let mut b = IceoryxBus::open(&name).unwrap();
        let f = CanFrame::from_parts(0x42, &[1, 2, 3], false).unwrap();
        a.send(&f).unwrap();
        assert_eq!(b.recv_timeout(Duration::from_secs(1)).unwrap(), Some(f));
        assert_eq!(a.try_recv().unwrap(), None, "own frame must not come back");
    }

    #[test]
    fn burst_larger_than_default_buffer_is_lossless() {
        let name = unique_bus("burst");
        let mut a = IceoryxBus::open(&name).unwrap();
        let mut b = IceoryxBus::open(&name).unwrap();
        let n = 3000u16;
        for i in 0..n {
            let f = CanFrame::from_parts(i & 0x7FF, &i.to_le_bytes(), false).unwrap();
            a.send(&f).unwrap();
        }
        for i in 0..n {
            let f = b.try_recv().unwrap().expect("frame lost");
            assert_eq!(f.data(), &i.to_le_bytes());
        }
        assert_eq!(b.try_recv().unwrap(), None);
        assert_eq!(b.lost_frames(), 0);
    }

    #[test]
    fn different_prefixes_do_not_meet() {
        // Two bus names stand in for two prefixes: the service name differs either way.
        let mut a = IceoryxBus::open(&unique_bus("x")).unwrap();
        let mut b = IceoryxBus::open(&unique_bus("y")).unwrap();
        a.send(&CanFrame::from_parts(1, &[], false).unwrap())
            .unwrap();
        assert_eq!(b.recv_timeout(Duration::from_millis(20)).unwrap(), None);
    }
}
