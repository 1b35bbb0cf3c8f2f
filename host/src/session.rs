//! A host session on one bus: sends and receives frames, keeps the latest telemetry, records
//! everything to MCAP when asked, and runs fixed-rate command loops with a spin-then-sleep
//! pacer.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use vlca_protocol::{
    decode, e2e, encode, CanFrame, FaultCode, Message, MessageKind, NmtCommand, NodeId, NodeState,
};

use crate::client::TelemetryBook;
use crate::error::{HostError, Result};
use crate::record::Recorder;
use crate::transport::Transport;

/// The host clock's origin: one monotonic instant and the Unix time it was read at, taken once
/// per process, so that every stamp ([`unix_ns`], [`host_ns`]) of every bus's thread is on one
/// clock that never steps back.
fn clock_origin() -> (Instant, u64) {
    static ORIGIN: std::sync::OnceLock<(Instant, u64)> = std::sync::OnceLock::new();
    *ORIGIN.get_or_init(|| {
        let unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        (Instant::now(), unix)
    })
}

/// The host clock at `at`, in Unix nanoseconds (the MCAP log time).
pub fn host_ns(at: Instant) -> u64 {
    let (i0, u0) = clock_origin();
    match at.checked_duration_since(i0) {
        Some(d) => u0.saturating_add(d.as_nanos() as u64),
        None => u0.saturating_sub(i0.duration_since(at).as_nanos() as u64),
    }
}

/// The host clock now, in Unix nanoseconds (the MCAP log time).
pub fn unix_ns() -> u64 {
    host_ns(Instant::now())
}

/// Jitter statistics of a paced loop.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PacingStats {
    /// Cycles run.
    pub cycles: u64,
    /// Command period, us.
    pub period_us: f64,
    /// Median lateness of a cycle start behind its deadline, us.
    pub jitter_p50_us: f64,
    /// 99th percentile lateness, us.
    pub jitter_p99_us: f64,
    /// Largest lateness, us.
    pub jitter_max_us: f64,
}

/// The `q`-quantile (0..=1) of `v` (sorted in place); 0 for an empty slice.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v[i.min(v.len() - 1)]
}

/// Busy-wait window at the end of each wait (sleep wake-ups cost ~80 us on these VMs).
const SPIN: Duration = Duration::from_micros(200);

/// How long after an enable a node still disabled or ready gets the enable again.
const ENABLE_RESEND: Duration = Duration::from_millis(20);

/// A fault a node reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeenFault {
    /// Node id.
    pub node: u8,
    /// Code.
    pub code: FaultCode,
}

/// A copy of every frame a [`Session`] sends or takes, with its stamp (Unix ns, the one the
/// recorder writes): how a live view (`vlca stream --foxglove`) sees the session's traffic
/// without a second reader on the bus.
pub type FrameTap = Box<dyn FnMut(u64, &CanFrame) + Send>;

/// One bus with bookkeeping.
pub struct Session {
    /// The transport.
    pub bus: Box<dyn Transport>,
    /// Recorder, when recording.
    pub recorder: Option<Recorder>,
    /// Live-view feed, when one is attached ([`FrameTap`]).
    pub tap: Option<FrameTap>,
    /// Latest telemetry per node.
    pub book: TelemetryBook,
    /// Fault frames received.
    pub faults: Vec<SeenFault>,
    /// Frames received.
    pub rx_frames: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Node ids seen with two heartbeat instance nonces (reported once each on stderr).
    pub duplicate_ids: BTreeSet<u8>,
    /// When each node's last telemetry or heartbeat arrived.
    pub last_seen: BTreeMap<u8, Instant>,
    /// Commands (setpoints, enables) to each node from another host on the bus: a transport
    /// never returns our own frames, so every one of these came from someone else.
    pub foreign_commands: BTreeMap<u8, ForeignCommands>,
    /// Send setpoints in their CAN FD forms, with a sequence counter (docs/protocol.md,
    /// "End-to-end protection"): set when the bus runs CAN FD
    /// ([`crate::transport::Transport::fd_setpoints`]).
    pub fd_setpoints: bool,
    /// The next sequence counter of each CAN FD setpoint kind, per node (per group for group
    /// setpoints): +1 per frame sent, wrapping.
    pub fd_counters: BTreeMap<(MessageKind, u8), u8>,
}

/// Commands another host sent to one node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ForeignCommands {
    /// How many.
    pub frames: u64,
    /// The last one's message name.
    pub last: &'static str,
}

/// What [`Session::confirm_enabled`] and [`Session::check_following`] watch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Liveness {
    /// Longest silence of a node's telemetry before the run fails ([`HostError::Lost`]).
    pub telemetry_timeout: Duration,
    /// Longest wait for the enabled state after an enable, resending it while the node is
    /// still stopping from an earlier run.
    pub enable_timeout: Duration,
}

impl Default for Liveness {
    fn default() -> Self {
        Self {
            // 100 telemetry periods at the default 1 kHz, and 1.5 heartbeat periods.
            telemetry_timeout: Duration::from_millis(150),
            // A disable ramps down for 200 ms first (docs/firmware.md, "Safety").
            enable_timeout: Duration::from_millis(1000),
        }
    }
}

/// The setpoint and enable messages a second commanding host would send.
fn is_command(msg: &Message) -> bool {
    matches!(
        e2e::classic_form(msg),
        Message::CurrentSetpoint { .. }
            | Message::ForceSetpoint { .. }
            | Message::JointPositionSetpoint { .. }
            | Message::MotorPositionSetpoint { .. }
            | Message::JointImpedanceSetpoint { .. }
            | Message::Nmt(NmtCommand::Enable)
    )
}

impl Session {
    /// A session on `bus`, recording to `recorder` if given.
    pub fn new(bus: Box<dyn Transport>, recorder: Option<Recorder>) -> Self {
        Self {
            recorder,
            tap: None,
            book: TelemetryBook::default(),
            faults: Vec::new(),
            rx_frames: 0,
            tx_frames: 0,
            duplicate_ids: BTreeSet::new(),
            last_seen: BTreeMap::new(),
            foreign_commands: BTreeMap::new(),
            fd_setpoints: bus.fd_setpoints(),
            fd_counters: BTreeMap::new(),
            bus,
        }
    }

    /// Sends a frame (and records it).
    pub fn send_frame(&mut self, frame: &CanFrame) -> Result<()> {
        self.bus.send(frame)?;
        self.tx_frames += 1;
        if let Some(t) = self.tap.as_mut() {
            t(unix_ns(), frame);
        }
        if let Some(r) = self.recorder.as_mut() {
            r.record(unix_ns(), frame)?;
        }
        Ok(())
    }

    /// Encodes and sends a message: a setpoint on a CAN FD bus in its FD form with the next
    /// counter of its node (or group) and kind ([`Session::fd_setpoints`]), everything else
    /// in classic framing.
    pub fn send(&mut self, node: NodeId, msg: &Message) -> Result<()> {
        let fd = self.fd_setpoints.then(|| self.fd_form(node, msg)).flatten();
        let frame = match &fd {
            Some(m) => encode(node, m, true),
            None => encode(node, msg, false),
        }
        .map_err(|e| HostError::Protocol(format!("cannot encode {}: {e}", msg.name())))?;
        self.send_frame(&frame)
    }

    /// The CAN FD form of a setpoint with the next counter of its kind to `node` (or to its
    /// group), advancing that counter; `None` for every other message.
    fn fd_form(&mut self, node: NodeId, msg: &Message) -> Option<Message> {
        let to = match msg {
            Message::GroupSetpoint { group, .. } => *group,
            _ => node.raw(),
        };
        let probe = e2e::fd_form(msg, 0)?;
        let next = self.fd_counters.entry((probe.kind(), to)).or_insert(0);
        let counter = *next;
        *next = next.wrapping_add(1);
        e2e::fd_form(msg, counter)
    }

    /// Sends a node-management command to each node.
    pub fn nmt_all(&mut self, nodes: &[NodeId], cmd: NmtCommand) -> Result<()> {
        for n in nodes {
            self.send(*n, &Message::Nmt(cmd))?;
        }
        Ok(())
    }

    fn take(&mut self, frame: CanFrame) -> Result<()> {
        self.rx_frames += 1;
        // Stamped on receipt: a bus served by its own thread says when the frame came.
        let at = self.bus.rx_stamp().unwrap_or_else(Instant::now);
        if let Some(n) = self.book.update(&frame) {
            self.last_seen.insert(n, at);
            if let Some((a, b)) = self.book.duplicate(n) {
                if self.duplicate_ids.insert(n) {
                    eprintln!(
                        "error: two nodes answer as node {n} (heartbeat instances 0x{a:04x} and \
                         0x{b:04x}); commands to it reach both"
                    );
                }
            }
        }
        match decode(&frame) {
            Ok((n, Message::Fault { code, .. })) => self.faults.push(SeenFault {
                node: n.raw(),
                code,
            }),
            Ok((n, msg)) if !n.is_broadcast() && is_command(&msg) => {
                let e = self
                    .foreign_commands
                    .entry(n.raw())
                    .or_insert(ForeignCommands {
                        frames: 0,
                        last: msg.name(),
                    });
                e.frames += 1;
                e.last = msg.name();
            }
            _ => {}
        }
        if let Some(t) = self.tap.as_mut() {
            t(host_ns(at), &frame);
        }
        if let Some(r) = self.recorder.as_mut() {
            r.record(host_ns(at), &frame)?;
        }
        Ok(())
    }

    /// Takes every frame waiting now; returns how many.
    pub fn poll(&mut self) -> Result<usize> {
        let mut n = 0;
        while let Some(f) = self.bus.try_recv()? {
            self.take(f)?;
            n += 1;
        }
        Ok(n)
    }

    /// Takes the frames that arrived up to `end` (by their receipt stamps), and the first one
    /// after it: what a recording that ends at `end` still owes when it fell behind the bus.
    pub fn poll_until(&mut self, end: Instant) -> Result<()> {
        while let Some(f) = self.bus.try_recv()? {
            let at = self.bus.rx_stamp().unwrap_or_else(Instant::now);
            self.take(f)?;
            if at > end {
                break;
            }
        }
        Ok(())
    }

    /// Receives for `d`, taking every frame.
    pub fn listen(&mut self, d: Duration) -> Result<()> {
        let end = Instant::now() + d;
        loop {
            let now = Instant::now();
            if now >= end {
                return Ok(());
            }
            if let Some(f) = self.bus.recv_timeout(end - now)? {
                self.take(f)?;
            }
        }
    }

    /// Waits until every node in `nodes` has sent telemetry, up to `timeout`.
    pub fn wait_for_telemetry(&mut self, nodes: &[NodeId], timeout: Duration) -> Result<()> {
        let start = Instant::now();
        let base: Vec<u64> = nodes
            .iter()
            .map(|n| self.book.frames.get(&n.raw()).copied().unwrap_or(0))
            .collect();
        loop {
            self.listen(Duration::from_millis(5))?;
            let missing = nodes
                .iter()
                .zip(&base)
                .find(|(n, b)| self.book.frames.get(&n.raw()).copied().unwrap_or(0) <= **b);
            match missing {
                None => return Ok(()),
                Some((n, _)) if start.elapsed() >= timeout => {
                    return Err(HostError::NoResponse {
                        node: n.raw(),
                        timeout_ms: timeout.as_millis() as u64,
                    })
                }
                Some(_) => {}
            }
        }
    }

    /// Runs `cycle` every `period` for `duration` (or until `stop`), receiving in between.
    /// `cycle` gets the cycle index and the time since the start, s.
    pub fn run_paced(
        &mut self,
        period: Duration,
        duration: Duration,
        stop: &AtomicBool,
        mut cycle: impl FnMut(&mut Session, u64, f64) -> Result<()>,
    ) -> Result<PacingStats> {
        let n = (duration.as_secs_f64() / period.as_secs_f64()).round() as u64;
        // Reserve for up to ~17 min at 1 kHz; a longer run grows the vector as it goes.
        let mut late = Vec::with_capacity(n.min(1 << 20) as usize);
        let start = Instant::now() + period;
        for k in 0..n {
            if stop.load(Ordering::Relaxed) {
                return Err(HostError::Interrupted);
            }
            let due = start + period.mul_f64(k as f64);
            loop {
                let now = Instant::now();
                if now >= due {
                    break;
                }
                if let Some(f) = self.bus.try_recv()? {
                    self.take(f)?;
                    continue;
                }
                let left = due - now;
                if left > SPIN {
                    std::thread::sleep((left - SPIN).min(Duration::from_micros(200)));
                } else {
                    std::hint::spin_loop();
                }
            }
            late.push(Instant::now().duration_since(due).as_secs_f64() * 1e6);
            cycle(self, k, (k as f64) * period.as_secs_f64())?;
        }
        let mut v = late;
        Ok(PacingStats {
            cycles: n,
            period_us: period.as_secs_f64() * 1e6,
            jitter_p50_us: quantile(&mut v, 0.5),
            jitter_p99_us: quantile(&mut v, 0.99),
            jitter_max_us: v.last().copied().unwrap_or(0.0),
        })
    }

    /// The state of `node` in its latest telemetry or heartbeat.
    pub fn state_of(&self, node: NodeId) -> Option<vlca_protocol::NodeStatus> {
        self.book.nodes.get(&node.raw()).map(|t| t.status)
    }

    /// Fails when another host has sent commands to one of `nodes`.
    pub fn check_no_foreign_commands(&self, nodes: &[NodeId]) -> Result<()> {
        for n in nodes {
            if let Some(c) = self.foreign_commands.get(&n.raw()) {
                return Err(HostError::Check(format!(
                    "another host is commanding node {n} ({} frames, last {}); stop it first \
                     (two hosts streaming to one node fight over it)",
                    c.frames, c.last
                )));
            }
        }
        Ok(())
    }

    /// Fails when a node's telemetry is older than `timeout` ([`HostError::Lost`]), or another
    /// host commands one of `nodes`.
    pub fn check_alive(&self, nodes: &[NodeId], timeout: Duration) -> Result<()> {
        let now = Instant::now();
        for n in nodes {
            let silent = self
                .last_seen
                .get(&n.raw())
                .map_or(Duration::MAX, |t| now.saturating_duration_since(*t));
            if silent > timeout {
                return Err(HostError::Lost {
                    node: n.raw(),
                    silent_ms: silent.as_millis().min(u128::from(u64::MAX)) as u64,
                });
            }
        }
        self.check_no_foreign_commands(nodes)
    }

    /// [`Session::check_alive`], and every node enabled: what a run checks every cycle once its
    /// nodes are enabled.
    pub fn check_following(&self, nodes: &[NodeId], timeout: Duration) -> Result<()> {
        self.check_alive(nodes, timeout)?;
        for n in nodes {
            if let Some(st) = self.state_of(*n) {
                if st.state != NodeState::Enabled {
                    return Err(HostError::NotEnabled {
                        node: n.raw(),
                        state: st.state.name().to_string(),
                        fault: st.fault.name().to_string(),
                        why: "it left the enabled state during the run".into(),
                    });
                }
            }
        }
        Ok(())
    }

    /// After an enable: true once every node reports enabled; resends the enable to nodes that
    /// are disabled or ready again `resend` after `since` (an enable sent while a node was still
    /// stopping from an earlier run is ignored by it); fails for a node in fault, or when
    /// `deadline` passed.
    pub fn confirm_enabled(
        &mut self,
        nodes: &[NodeId],
        sent_at: &mut Instant,
        deadline: Instant,
    ) -> Result<bool> {
        let now = Instant::now();
        let mut all = true;
        let mut resend = Vec::new();
        for n in nodes {
            let st = self.state_of(*n);
            match st.map(|s| s.state) {
                Some(NodeState::Enabled) => continue,
                Some(NodeState::Fault) => {
                    let fault = st.map_or("none", |s| s.fault.name());
                    return Err(HostError::NotEnabled {
                        node: n.raw(),
                        state: "fault".into(),
                        fault: fault.to_string(),
                        why: "it cannot be enabled until the fault is cleared (`vlca clear`)"
                            .into(),
                    });
                }
                Some(NodeState::Disabled | NodeState::Ready)
                    if now.saturating_duration_since(*sent_at) >= ENABLE_RESEND =>
                {
                    resend.push(*n)
                }
                _ => {}
            }
            all = false;
        }
        if all {
            return Ok(true);
        }
        if now >= deadline {
            let n = nodes
                .iter()
                .find(|n| self.state_of(**n).map(|s| s.state) != Some(NodeState::Enabled))
                .copied()
                .unwrap_or(NodeId::BROADCAST);
            let st = self.state_of(n).unwrap_or_default();
            return Err(HostError::NotEnabled {
                node: n.raw(),
                state: st.state.name().to_string(),
                fault: st.fault.name().to_string(),
                why: "it did not reach the enabled state after the enable".into(),
            });
        }
        if !resend.is_empty() {
            self.nmt_all(&resend, NmtCommand::Enable)?;
            *sent_at = now;
        }
        Ok(false)
    }

    /// Disables `nodes` and waits until none is enabled or stopping (resending the disable every
    /// 100 ms), up to `timeout`: what must come before anything that needs a disabled node,
    /// such as restoring a parameter that may not change while enabled.
    pub fn disable_and_wait(&mut self, nodes: &[NodeId], timeout: Duration) -> Result<()> {
        self.disable_until(nodes, timeout, &[NodeState::Enabled, NodeState::Stopping])
    }

    /// Disables `nodes` and waits until none reports enabled (a stopping node ramps down on
    /// its own), up to `timeout`: the end of a run, before it reports the nodes disabled.
    pub fn disable_and_confirm(&mut self, nodes: &[NodeId], timeout: Duration) -> Result<()> {
        self.disable_until(nodes, timeout, &[NodeState::Enabled])
    }

    fn disable_until(
        &mut self,
        nodes: &[NodeId],
        timeout: Duration,
        busy_states: &[NodeState],
    ) -> Result<()> {
        let start = Instant::now();
        let mut last = start;
        self.nmt_all(nodes, NmtCommand::Disable)?;
        loop {
            self.listen(Duration::from_millis(5))?;
            let busy = nodes.iter().find(|n| {
                self.state_of(**n)
                    .is_some_and(|s| busy_states.contains(&s.state))
            });
            let Some(n) = busy.copied() else {
                return Ok(());
            };
            if start.elapsed() >= timeout {
                let st = self.state_of(n).unwrap_or_default();
                return Err(HostError::NotEnabled {
                    node: n.raw(),
                    state: st.state.name().to_string(),
                    fault: st.fault.name().to_string(),
                    why: format!(
                        "it did not stop within {} ms of the disable",
                        timeout.as_millis()
                    ),
                });
            }
            if last.elapsed() >= Duration::from_millis(100) {
                self.nmt_all(nodes, NmtCommand::Disable)?;
                last = Instant::now();
            }
        }
    }

    /// Finishes the recording, if any.
    pub fn finish(self) -> Result<()> {
        if let Some(r) = self.recorder {
            r.finish()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::TransportError;
    use std::sync::{Arc, Mutex};

    /// An FD-capable transport that keeps what is sent; `fd_bus`: whether the bus runs FD.
    struct Sink {
        sent: Arc<Mutex<Vec<CanFrame>>>,
        fd_bus: bool,
    }

    impl Transport for Sink {
        fn send(&mut self, f: &CanFrame) -> std::result::Result<(), TransportError> {
            self.sent.lock().unwrap().push(*f);
            Ok(())
        }
        fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
            Ok(None)
        }
        fn supports_fd(&self) -> bool {
            true
        }
        fn fd_setpoints(&self) -> bool {
            self.fd_bus
        }
        fn describe(&self) -> String {
            "sink".into()
        }
    }

    fn sent_by(fd_bus: bool, msgs: &[(u8, Message)]) -> Vec<(CanFrame, Message)> {
        let sent = Arc::new(Mutex::new(Vec::new()));
        let bus = Sink {
            sent: sent.clone(),
            fd_bus,
        };
        let mut s = Session::new(Box::new(bus), None);
        for (n, m) in msgs {
            s.send(NodeId::new(*n).unwrap(), m).unwrap();
        }
        let v = sent.lock().unwrap().clone();
        v.into_iter().map(|f| (f, decode(&f).unwrap().1)).collect()
    }

    #[test]
    fn setpoints_go_in_their_fd_forms_only_on_an_fd_bus_with_a_counter_per_node_and_kind() {
        let force = Message::ForceSetpoint {
            force_n: 10.0,
            ff_n: 0.0,
        };
        let current = Message::CurrentSetpoint { i_q_a: 1.0 };
        let group = Message::GroupSetpoint {
            group: 2,
            values: [1, 2, 3, 4],
        };
        let enable = Message::Nmt(NmtCommand::Enable);
        let msgs = [
            (1, force),
            (1, force),
            (2, force),
            (1, current),
            (1, enable),
            (1, force),
            (0, group),
            (0, group),
        ];
        // An FD-capable adapter on a classic bus: everything classic, as before.
        for (f, m) in sent_by(false, &msgs) {
            assert!(!f.is_fd(), "{m:?}");
            assert_eq!(e2e::counter_slot(&m), None);
        }
        let fd = sent_by(true, &msgs);
        let counters: Vec<Option<u8>> = fd
            .iter()
            .map(|(_, m)| e2e::counter_slot(m).map(|c| c.1))
            .collect();
        assert_eq!(
            counters,
            vec![
                Some(0),
                Some(1),
                Some(0),
                Some(0),
                None,
                Some(2),
                Some(0),
                Some(1)
            ]
        );
        for ((f, m), (_, orig)) in fd.iter().zip(&msgs) {
            assert_eq!(f.is_fd(), e2e::counter_slot(m).is_some());
            assert_eq!(e2e::classic_form(m), *orig);
        }
    }

    #[test]
    fn every_stamp_is_on_one_clock_in_unix_time() {
        let a = Instant::now();
        let b = a + Duration::from_millis(1500);
        // Differences are the monotonic clock's, to the nanosecond, before or after the origin.
        assert_eq!(host_ns(b) - host_ns(a), 1_500_000_000);
        let early = a - Duration::from_millis(3);
        assert_eq!(host_ns(a) - host_ns(early), 3_000_000);
        // And the clock reads Unix time.
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        assert!(unix_ns().abs_diff(wall) < 1_000_000_000);
    }
}
