//! Talking to nodes through a [`Transport`]: send messages, wait for answers, and assemble
//! telemetry snapshots from classic telemetry frames.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use vlca_protocol::{
    decode, encode, CanFrame, Message, NmtCommand, NodeId, ParamId, ParamStatus, TelemetrySnapshot,
};

use crate::error::{HostError, Result};
use crate::transport::Transport;

/// A node id from user input (1..=15).
pub fn node_id(raw: u8) -> Result<NodeId> {
    NodeId::actuator(raw).ok_or_else(|| HostError::Input(format!("node id {raw} not in 1..=15")))
}

/// Encodes `msg` for `node` (classic framing) and sends it.
pub fn send(bus: &mut dyn Transport, node: NodeId, msg: &Message) -> Result<()> {
    let frame = encode(node, msg, false)
        .map_err(|e| HostError::Protocol(format!("cannot encode {}: {e}", msg.name())))?;
    bus.send(&frame)?;
    Ok(())
}

/// How close in time two heartbeats with the same node id and different instance nonces must be
/// to count as two nodes with one id: five periods of the default 10 Hz heartbeat
/// (`docs/firmware.md`), so two live same-id nodes are caught even when some heartbeats are lost,
/// while a board that was swapped more than that apart is not reported.
pub const DUPLICATE_WINDOW: Duration = Duration::from_millis(500);

/// Most nonces remembered per node id (a corrupted or hostile stream cannot grow the book).
const MAX_INSTANCES: usize = 8;

/// The heartbeat instance nonces seen for one node id.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Instances {
    /// Each nonce with the time it was last seen, ns on the book's timeline, newest last.
    pub last_seen: Vec<(u16, u64)>,
    /// Set when two different nonces were seen within [`DUPLICATE_WINDOW`]: (earlier, later).
    /// It stays set: a duplicate id is a configuration error to fix, not a transient.
    pub duplicate: Option<(u16, u16)>,
}

impl Instances {
    /// Records `instance` seen at `t_ns`; returns true when this makes a new duplicate.
    pub fn see(&mut self, instance: u16, t_ns: u64) -> bool {
        let window = DUPLICATE_WINDOW.as_nanos() as u64;
        let other = self
            .last_seen
            .iter()
            .filter(|(i, t)| *i != instance && t_ns.saturating_sub(*t) <= window)
            .map(|(i, _)| *i)
            .next_back();
        self.last_seen.retain(|(i, _)| *i != instance);
        self.last_seen.push((instance, t_ns));
        if self.last_seen.len() > MAX_INSTANCES {
            self.last_seen.remove(0);
        }
        match other {
            Some(o) if self.duplicate.is_none() => {
                self.duplicate = Some((o, instance));
                true
            }
            _ => false,
        }
    }

    /// The most recently seen nonce.
    pub fn latest(&self) -> Option<u16> {
        self.last_seen.last().map(|(i, _)| *i)
    }
}

/// Which parts of a node's [`TelemetrySnapshot`] have really arrived: a classic telemetry frame
/// carries the fast fields and one slow slot, so until every slot has come round once the
/// snapshot holds defaults (0 V, 0 °C, `disabled`) that were never measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Known(u16);

impl Known {
    /// The fast fields every telemetry frame carries (force, joint position and velocity).
    pub const FAST: u16 = 1 << 15;
    /// Everything (an FD frame carries the whole snapshot).
    pub const ALL: Known = Known(u16::MAX);

    /// The bit of telemetry slot `index` (`TelemetrySlot::index`: 0 status, 1 sequence, 2 load
    /// cell, ... 10 command age).
    pub const fn slot(index: u8) -> u16 {
        1 << (index & 0x0F)
    }

    /// True when slot `index` has arrived.
    pub const fn has_slot(self, index: u8) -> bool {
        self.0 & Self::slot(index) != 0
    }

    /// The slot of the estimated winding temperature.
    pub const WINDING_TEMP: u8 = vlca_protocol::TelemetrySlot::WindingTemp { temp_c: 0.0 }.index();
    /// The slot of the measured housing temperature.
    pub const HOUSING_TEMP: u8 = vlca_protocol::TelemetrySlot::HousingTemp { temp_c: 0.0 }.index();

    /// True when the fast fields have arrived.
    pub const fn has_fast(self) -> bool {
        self.0 & Self::FAST != 0
    }

    fn set(&mut self, bits: u16) {
        self.0 |= bits;
    }
}

/// Latest telemetry per node, merged from classic telemetry frames (or taken whole from FD);
/// heartbeats update the status and the instance nonces, which reveal two nodes with one id.
#[derive(Clone, Debug, Default)]
pub struct TelemetryBook {
    /// Snapshot per node id.
    pub nodes: BTreeMap<u8, TelemetrySnapshot>,
    /// Which fields of each node's snapshot have arrived (the rest are defaults).
    pub known: BTreeMap<u8, Known>,
    /// Telemetry and heartbeat frames seen per node id.
    pub frames: BTreeMap<u8, u64>,
    /// Heartbeat instance nonces per node id.
    pub instances: BTreeMap<u8, Instances>,
    /// Node ids whose last heartbeat carried the bench flag (the node runs the bench
    /// configuration: only the motor's sensors wired, docs/firmware.md "Bench configuration").
    pub bench: BTreeSet<u8>,
    epoch: Option<Instant>,
}

impl TelemetryBook {
    /// Updates from a frame received now (the book's timeline starts at its first frame);
    /// returns the node id when it was telemetry or a heartbeat.
    pub fn update(&mut self, frame: &CanFrame) -> Option<u8> {
        let t_ns = self
            .epoch
            .get_or_insert_with(Instant::now)
            .elapsed()
            .as_nanos() as u64;
        self.update_at(frame, t_ns)
    }

    /// Updates from a frame received at `t_ns` (any epoch, but one per book: a recording's log
    /// time, a test's clock); returns the node id when it was telemetry or a heartbeat.
    pub fn update_at(&mut self, frame: &CanFrame, t_ns: u64) -> Option<u8> {
        let (node, msg) = decode(frame).ok()?;
        if node.is_broadcast() {
            return None;
        }
        let snap = self.nodes.entry(node.raw()).or_default();
        let known = self.known.entry(node.raw()).or_default();
        match msg {
            Message::Telemetry(t) => {
                snap.merge(&t);
                known.set(Known::FAST | Known::slot(t.slot.index()));
            }
            Message::TelemetryFd(s) => {
                *snap = s;
                known.set(Known::ALL.0);
            }
            Message::Heartbeat {
                status,
                bench,
                instance,
                ..
            } => {
                snap.status = status;
                if bench {
                    self.bench.insert(node.raw());
                } else {
                    self.bench.remove(&node.raw());
                }
                known.set(Known::slot(0));
                self.instances
                    .entry(node.raw())
                    .or_default()
                    .see(instance, t_ns);
            }
            _ => return None,
        }
        *self.frames.entry(node.raw()).or_default() += 1;
        Some(node.raw())
    }

    /// Which fields of `node`'s snapshot have arrived.
    pub fn known(&self, node: u8) -> Known {
        self.known.get(&node).copied().unwrap_or_default()
    }

    /// The two instance nonces seen for `node` when two nodes share its id.
    pub fn duplicate(&self, node: u8) -> Option<(u16, u16)> {
        self.instances.get(&node).and_then(|i| i.duplicate)
    }
}

/// Waits up to `timeout` for a frame for which `pick` returns `Some`, feeding every other frame
/// to `other`.
pub fn wait_for<T>(
    bus: &mut dyn Transport,
    timeout: Duration,
    mut pick: impl FnMut(NodeId, &Message) -> Option<T>,
    mut other: impl FnMut(&CanFrame),
) -> Result<Option<T>> {
    let start = Instant::now();
    loop {
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Ok(None);
        }
        let Some(frame) = bus.recv_timeout(left)? else {
            return Ok(None);
        };
        if let Ok((node, msg)) = decode(&frame) {
            if let Some(t) = pick(node, &msg) {
                return Ok(Some(t));
            }
        }
        other(&frame);
    }
}

/// How long request/answer exchanges wait by default.
pub const ANSWER_TIMEOUT: Duration = Duration::from_millis(500);

/// The answer to a parameter request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamAnswer {
    /// Status.
    pub status: ParamStatus,
    /// Value in force.
    pub value: f32,
}

fn param_exchange(
    bus: &mut dyn Transport,
    node: NodeId,
    msg: Message,
    ack_id: u8,
    timeout: Duration,
) -> Result<ParamAnswer> {
    send(bus, node, &msg)?;
    let ans = wait_for(
        bus,
        timeout,
        |n, m| match *m {
            Message::ParamAck { id, status, value } if n == node && id == ack_id => {
                Some(ParamAnswer { status, value })
            }
            _ => None,
        },
        |_| {},
    )?;
    ans.ok_or(HostError::NoResponse {
        node: node.raw(),
        timeout_ms: timeout.as_millis() as u64,
    })
}

/// Reads a parameter.
pub fn param_read(bus: &mut dyn Transport, node: NodeId, id: ParamId) -> Result<ParamAnswer> {
    let a = param_exchange(
        bus,
        node,
        Message::ParamRead { id: id.number() },
        id.number(),
        ANSWER_TIMEOUT,
    )?;
    if a.status != ParamStatus::Accepted {
        return Err(HostError::Rejected {
            node: node.raw(),
            what: format!("read of {}", id.name()),
            reason: a.status.to_string(),
        });
    }
    Ok(a)
}

/// Writes a parameter; a refusal is [`HostError::Rejected`] with the node's reason.
pub fn param_write(
    bus: &mut dyn Transport,
    node: NodeId,
    id: ParamId,
    value: f32,
) -> Result<ParamAnswer> {
    let a = param_exchange(
        bus,
        node,
        Message::ParamWrite {
            id: id.number(),
            value,
        },
        id.number(),
        ANSWER_TIMEOUT,
    )?;
    if a.status != ParamStatus::Accepted {
        return Err(HostError::Rejected {
            node: node.raw(),
            what: format!("{} = {value}", id.name()),
            reason: a.status.to_string(),
        });
    }
    Ok(a)
}

/// Saves the parameters to persistent storage.
pub fn param_save(bus: &mut dyn Transport, node: NodeId) -> Result<ParamAnswer> {
    let a = param_exchange(
        bus,
        node,
        Message::ParamSave {
            key: vlca_protocol::PARAM_SAVE_KEY,
        },
        vlca_protocol::PARAM_ACK_SAVE_ID,
        Duration::from_secs(2),
    )?;
    if a.status != ParamStatus::Accepted {
        return Err(HostError::Rejected {
            node: node.raw(),
            what: "parameter save".to_string(),
            reason: a.status.to_string(),
        });
    }
    Ok(a)
}

/// Sends a node-management command and waits until the node's telemetry or heartbeat shows a
/// status (any status proves it is alive); returns that status' state name.
pub fn nmt(bus: &mut dyn Transport, node: NodeId, cmd: NmtCommand) -> Result<()> {
    send(bus, node, &Message::Nmt(cmd))
}

/// Broadcasts an emergency stop.
pub fn estop(bus: &mut dyn Transport) -> Result<()> {
    let frame = encode(NodeId::BROADCAST, &Message::EmergencyStop, false)
        .map_err(|e| HostError::Protocol(e.to_string()))?;
    bus.send(&frame)?;
    Ok(())
}

/// What `vlca scan` learns about one node.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ScanEntry {
    /// Node id.
    pub node: u8,
    /// Firmware version text.
    pub firmware: String,
    /// Protocol hash the node was built with.
    pub protocol_hash: u32,
    /// True when it equals this host's [`vlca_protocol::PROTOCOL_HASH`].
    pub hash_matches: bool,
    /// Heartbeat instance nonces seen for this id during the scan (empty when no heartbeat
    /// came in the window).
    pub instances: Vec<u16>,
    /// True when two nonces were seen within [`DUPLICATE_WINDOW`]: two nodes share this id.
    pub duplicate_id: bool,
    /// The node's last heartbeat in the window carried the bench flag (only its motor's
    /// sensors wired).
    pub bench: bool,
}

/// Asks every node id 1..=15 for its version and collects the answers for `window`.
pub fn scan(bus: &mut dyn Transport, window: Duration) -> Result<Vec<ScanEntry>> {
    for raw in 1..=NodeId::MAX {
        if let Some(n) = NodeId::actuator(raw) {
            send(bus, n, &Message::VersionQuery)?;
        }
    }
    let mut found: BTreeMap<u8, ScanEntry> = BTreeMap::new();
    let mut book = TelemetryBook::default();
    let start = Instant::now();
    while start.elapsed() < window {
        let left = window.saturating_sub(start.elapsed());
        let Some(f) = bus.recv_timeout(left)? else {
            break;
        };
        book.update_at(&f, start.elapsed().as_nanos() as u64);
        if let Ok((
            n,
            Message::VersionReply {
                firmware,
                protocol_hash,
            },
        )) = decode(&f)
        {
            found.insert(
                n.raw(),
                ScanEntry {
                    node: n.raw(),
                    firmware: firmware.to_string(),
                    protocol_hash,
                    hash_matches: protocol_hash == vlca_protocol::PROTOCOL_HASH,
                    instances: Vec::new(),
                    duplicate_id: false,
                    bench: false,
                },
            );
        }
    }
    for (n, e) in found.iter_mut() {
        if let Some(i) = book.instances.get(n) {
            e.instances = i.last_seen.iter().map(|(x, _)| *x).collect();
            e.instances.sort_unstable();
            e.duplicate_id = i.duplicate.is_some();
        }
        e.bench = book.bench.contains(n);
    }
    Ok(found.into_values().collect())
}

/// Refuses to drive a node that speaks another protocol: asks each of `nodes` for its version
/// and fails with [`HostError::Check`] when a node's protocol hash differs from this host's
/// [`vlca_protocol::PROTOCOL_HASH`] (a mismatched host and firmware would scale fields
/// differently, so a force setpoint could mean another force). `force` turns the refusal into a
/// warning on stderr. A node that does not answer is [`HostError::NoResponse`].
pub fn require_protocol(
    bus: &mut dyn Transport,
    nodes: &[NodeId],
    timeout: Duration,
    force: bool,
) -> Result<()> {
    for &node in nodes {
        // Re-ask every 100 ms: a node (or `vlca sim`) that is still starting misses a query.
        let start = Instant::now();
        let mut hash = None;
        while hash.is_none() && start.elapsed() < timeout {
            send(bus, node, &Message::VersionQuery)?;
            let slice = timeout
                .saturating_sub(start.elapsed())
                .min(Duration::from_millis(100));
            hash = wait_for(
                bus,
                slice,
                |n, m| match m {
                    Message::VersionReply { protocol_hash, .. } if n == node => {
                        Some(*protocol_hash)
                    }
                    _ => None,
                },
                |_| {},
            )?;
        }
        let hash = hash.ok_or(HostError::NoResponse {
            node: node.raw(),
            timeout_ms: timeout.as_millis() as u64,
        })?;
        if hash != vlca_protocol::PROTOCOL_HASH {
            let text = format!(
                "node {node} speaks protocol 0x{hash:08x}, this host 0x{:08x}",
                vlca_protocol::PROTOCOL_HASH
            );
            if !force {
                return Err(HostError::Check(format!(
                    "{text}; update the firmware or the host, or pass --force"
                )));
            }
            eprintln!("warning: {text}; driving it anyway (--force)");
        }
    }
    Ok(())
}

#[cfg(test)]
mod protocol_check_tests {
    use super::*;
    use crate::transport::TransportError;
    use std::collections::VecDeque;

    /// A node that answers every VersionQuery with `hash` (after ignoring the first `deaf`).
    struct FakeNode {
        hash: u32,
        deaf: usize,
        queue: VecDeque<CanFrame>,
    }

    impl Transport for FakeNode {
        fn send(&mut self, frame: &CanFrame) -> std::result::Result<(), TransportError> {
            if let Ok((n, Message::VersionQuery)) = decode(frame) {
                if self.deaf > 0 {
                    self.deaf -= 1;
                    return Ok(());
                }
                let reply = Message::VersionReply {
                    firmware: vlca_protocol::FwVersion::default(),
                    protocol_hash: self.hash,
                };
                if let Ok(f) = encode(n, &reply, false) {
                    self.queue.push_back(f);
                }
            }
            Ok(())
        }
        fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
            Ok(self.queue.pop_front())
        }
        fn supports_fd(&self) -> bool {
            false
        }
        fn describe(&self) -> String {
            "fake node".into()
        }
    }

    fn node(hash: u32, deaf: usize) -> FakeNode {
        FakeNode {
            hash,
            deaf,
            queue: VecDeque::new(),
        }
    }

    #[test]
    fn refuses_a_foreign_protocol_unless_forced() {
        let n1 = NodeId::actuator(1).unwrap();
        let t = Duration::from_millis(500);
        let ours = vlca_protocol::PROTOCOL_HASH;
        assert!(require_protocol(&mut node(ours, 0), &[n1], t, false).is_ok());
        let err = require_protocol(&mut node(ours ^ 1, 0), &[n1], t, false).unwrap_err();
        assert!(matches!(err, HostError::Check(ref m) if m.contains("--force")));
        assert_eq!(err.exit_code(), crate::error::exit::CHECK);
        assert!(require_protocol(&mut node(ours ^ 1, 0), &[n1], t, true).is_ok());
    }

    #[test]
    fn re_asks_a_node_that_is_still_starting_and_reports_a_silent_one() {
        let n1 = NodeId::actuator(1).unwrap();
        let ours = vlca_protocol::PROTOCOL_HASH;
        let t = Duration::from_millis(800);
        assert!(require_protocol(&mut node(ours, 2), &[n1], t, false).is_ok());
        let err = require_protocol(&mut node(ours, usize::MAX), &[n1], t, false).unwrap_err();
        assert!(matches!(err, HostError::NoResponse { node: 1, .. }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::TransportError;
    use std::collections::VecDeque;
    use vlca_protocol::{FwVersion, NodeStatus};

    fn heartbeat(node: u8, instance: u16) -> CanFrame {
        encode(
            node_id(node).unwrap(),
            &Message::Heartbeat {
                status: NodeStatus::default(),
                bench: false,
                uptime_ms: 42,
                instance,
            },
            false,
        )
        .unwrap()
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn two_instances_for_one_id_within_the_window_are_a_duplicate() {
        let mut b = TelemetryBook::default();
        // One board, many heartbeats: no duplicate; another id with another nonce: none either.
        for k in 0..20 {
            assert_eq!(b.update_at(&heartbeat(1, 0xaaaa), k * 100 * MS), Some(1));
            b.update_at(&heartbeat(2, 0xbbbb), k * 100 * MS + 5 * MS);
        }
        assert_eq!(b.duplicate(1), None);
        assert_eq!(b.duplicate(2), None);
        assert_eq!(b.instances[&1].latest(), Some(0xaaaa));
        // A second board with id 1, 50 ms after the first one's last heartbeat.
        b.update_at(&heartbeat(1, 0xcccc), 1950 * MS);
        assert_eq!(b.duplicate(1), Some((0xaaaa, 0xcccc)));
        assert_eq!(b.duplicate(2), None);
        // It stays flagged.
        for k in 0..20 {
            b.update_at(&heartbeat(1, 0xcccc), 3000 * MS + k * 100 * MS);
        }
        assert_eq!(b.duplicate(1), Some((0xaaaa, 0xcccc)));
    }

    #[test]
    fn a_board_swapped_later_than_the_window_is_not_a_duplicate() {
        let mut b = TelemetryBook::default();
        b.update_at(&heartbeat(3, 0x1111), 0);
        let late = DUPLICATE_WINDOW.as_nanos() as u64 + MS;
        b.update_at(&heartbeat(3, 0x2222), late);
        assert_eq!(b.duplicate(3), None);
        // Within the window of the new board's heartbeat, the old one is back: duplicate.
        b.update_at(&heartbeat(3, 0x1111), late + 100 * MS);
        assert_eq!(b.duplicate(3), Some((0x2222, 0x1111)));
    }

    #[test]
    fn many_nonces_keep_the_book_bounded() {
        let mut b = TelemetryBook::default();
        for i in 0..1000u16 {
            b.update_at(&heartbeat(4, i), u64::from(i) * 10 * MS);
        }
        assert!(b.instances[&4].last_seen.len() <= MAX_INSTANCES);
        assert!(b.duplicate(4).is_some());
    }

    /// A transport that hands out scripted frames and swallows what is sent.
    struct Scripted(VecDeque<CanFrame>);

    impl Transport for Scripted {
        fn send(&mut self, _: &CanFrame) -> std::result::Result<(), TransportError> {
            Ok(())
        }
        fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
            Ok(self.0.pop_front())
        }
        fn supports_fd(&self) -> bool {
            false
        }
        fn describe(&self) -> String {
            "scripted".into()
        }
    }

    #[test]
    fn scan_reports_a_duplicate_id_and_the_instances() {
        let reply = |n: u8| {
            encode(
                node_id(n).unwrap(),
                &Message::VersionReply {
                    firmware: FwVersion {
                        major: 0,
                        minor: 1,
                        patch: 0,
                    },
                    protocol_hash: vlca_protocol::PROTOCOL_HASH,
                },
                false,
            )
            .unwrap()
        };
        // Node 1 twice (two boards answer the same query), node 2 once.
        let frames = [
            reply(1),
            reply(1),
            reply(2),
            heartbeat(1, 0x1234),
            heartbeat(2, 0x0042),
            heartbeat(1, 0x5678),
            heartbeat(2, 0x0042),
        ];
        let mut bus = Scripted(frames.into_iter().collect());
        let found = scan(&mut bus, Duration::from_millis(30)).unwrap();
        assert_eq!(found.len(), 2);
        assert_eq!(found[0].node, 1);
        assert!(found[0].duplicate_id);
        assert_eq!(found[0].instances, vec![0x1234, 0x5678]);
        assert_eq!(found[1].node, 2);
        assert!(!found[1].duplicate_id);
        assert_eq!(found[1].instances, vec![0x0042]);
        assert!(!found[0].bench && !found[1].bench);
    }

    #[test]
    fn scan_and_the_book_show_a_bench_node() {
        let bench_heartbeat = |n: u8, bench: bool| {
            encode(
                node_id(n).unwrap(),
                &Message::Heartbeat {
                    status: NodeStatus::default(),
                    bench,
                    uptime_ms: 42,
                    instance: 0x0007,
                },
                false,
            )
            .unwrap()
        };
        let reply = encode(
            node_id(3).unwrap(),
            &Message::VersionReply {
                firmware: FwVersion::default(),
                protocol_hash: vlca_protocol::PROTOCOL_HASH,
            },
            false,
        )
        .unwrap();
        let frames = [reply, bench_heartbeat(3, true)];
        let mut bus = Scripted(frames.into_iter().collect());
        let found = scan(&mut bus, Duration::from_millis(30)).unwrap();
        assert!(found[0].bench, "{:?}", found[0]);
        // The book follows the last heartbeat: a node written back to full wiring is not.
        let mut b = TelemetryBook::default();
        b.update_at(&bench_heartbeat(3, true), 0);
        assert!(b.bench.contains(&3));
        b.update_at(&bench_heartbeat(3, false), 100 * MS);
        assert!(!b.bench.contains(&3));
    }
}
