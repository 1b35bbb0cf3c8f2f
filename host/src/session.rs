//! A host session on one bus: sends and receives frames, keeps the latest telemetry, records
//! everything to MCAP when asked, and runs fixed-rate command loops with a spin-then-sleep
//! pacer.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use vlca_protocol::{decode, encode, CanFrame, FaultCode, Message, NmtCommand, NodeId};

use crate::client::TelemetryBook;
use crate::error::{HostError, Result};
use crate::record::Recorder;
use crate::transport::Transport;

/// Unix time in nanoseconds (the MCAP log time).
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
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

/// A fault a node reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeenFault {
    /// Node id.
    pub node: u8,
    /// Code.
    pub code: FaultCode,
}

/// One bus with bookkeeping.
pub struct Session {
    /// The transport.
    pub bus: Box<dyn Transport>,
    /// Recorder, when recording.
    pub recorder: Option<Recorder>,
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
}

impl Session {
    /// A session on `bus`, recording to `recorder` if given.
    pub fn new(bus: Box<dyn Transport>, recorder: Option<Recorder>) -> Self {
        Self {
            bus,
            recorder,
            book: TelemetryBook::default(),
            faults: Vec::new(),
            rx_frames: 0,
            tx_frames: 0,
            duplicate_ids: BTreeSet::new(),
        }
    }

    /// Sends a frame (and records it).
    pub fn send_frame(&mut self, frame: &CanFrame) -> Result<()> {
        self.bus.send(frame)?;
        self.tx_frames += 1;
        if let Some(r) = self.recorder.as_mut() {
            r.record(unix_ns(), frame)?;
        }
        Ok(())
    }

    /// Encodes (classic framing) and sends a message.
    pub fn send(&mut self, node: NodeId, msg: &Message) -> Result<()> {
        let frame = encode(node, msg, false)
            .map_err(|e| HostError::Protocol(format!("cannot encode {}: {e}", msg.name())))?;
        self.send_frame(&frame)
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
        if let Some(n) = self.book.update(&frame) {
            if let Some((a, b)) = self.book.duplicate(n) {
                if self.duplicate_ids.insert(n) {
                    eprintln!(
                        "error: two nodes answer as node {n} (heartbeat instances 0x{a:04x} and \
                         0x{b:04x}); commands to it reach both"
                    );
                }
            }
        }
        if let Ok((n, Message::Fault { code, .. })) = decode(&frame) {
            self.faults.push(SeenFault {
                node: n.raw(),
                code,
            });
        }
        if let Some(r) = self.recorder.as_mut() {
            r.record(unix_ns(), &frame)?;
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
        let mut late = Vec::with_capacity(n as usize);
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
        let mut v = late.clone();
        Ok(PacingStats {
            cycles: n,
            period_us: period.as_secs_f64() * 1e6,
            jitter_p50_us: quantile(&mut v, 0.5),
            jitter_p99_us: quantile(&mut v, 0.99),
            jitter_max_us: v.last().copied().unwrap_or(0.0),
        })
    }

    /// Finishes the recording, if any.
    pub fn finish(self) -> Result<()> {
        if let Some(r) = self.recorder {
            r.finish()?;
        }
        Ok(())
    }
}
