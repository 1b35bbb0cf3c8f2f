//! Several buses from one host: one I/O thread per bus, and one paced cycle across them.
//!
//! - [`ThreadedBus`] moves a bus's transport onto a thread of its own. The thread sends what
//!   the cycle queued at once, and stamps every received frame with the host clock on receipt
//!   ([`Transport::rx_stamp`], [`crate::session::host_ns`]), so telemetry of every bus is on
//!   one clock however late the cycle takes it.
//! - [`MultiSession`] is one [`Session`] per bus of a [`BusMap`], driven from one thread: each
//!   cycle queues every bus's setpoints in one pass (each bus's thread is woken and sends at
//!   once), then the checks of a run (enable, liveness, disable) run bus by bus on what each
//!   bus received.
//!
//! With one bus no thread is started: the command's own thread does the I/O, as before.
//!
//! ```no_run
//! use vlca_host::multibus::MultiSession;
//! use vlca_host::robot::BusMap;
//! let map = BusMap::from_args(&["a=iceoryx2:a".into(), "b=iceoryx2:b".into()], None)?;
//! let nodes = map.resolve_all(&["a/1".into(), "b/1".into()])?;
//! let mut ms = MultiSession::open(&map, &nodes, None)?;
//! ms.wait_for_telemetry(std::time::Duration::from_secs(1))?;
//! # Ok::<(), vlca_host::HostError>(())
//! ```

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vlca_protocol::{CanFrame, Message, NmtCommand, NodeId};

use crate::error::{HostError, Result};
use crate::record::Recorder;
use crate::robot::BusMap;
use crate::session::{quantile, Liveness, PacingStats, Session};
use crate::transport::{self, Transport, TransportError, POLL_SLEEP, SPIN_BEFORE_SLEEP};

/// What a bus's thread hands back: a frame with its receipt stamp, or the error that ended it.
type Received = std::result::Result<(Instant, CanFrame), TransportError>;

/// How long a bus's thread stays after its last send before the transport closes: iceoryx2
/// drops samples delivered but not yet received once their publisher leaves.
const LINGER: Duration = crate::transport::iceoryx::LINGER;

/// A transport served by a thread of its own. Sends are queued to the thread (which wakes at
/// once), receptions come back stamped on receipt. Dropping it lets the thread send what is
/// queued, linger ([`LINGER`]) and close the transport.
pub struct ThreadedBus {
    tx: Option<Sender<CanFrame>>,
    rx: Receiver<Received>,
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    lost: Arc<AtomicU64>,
    fd: bool,
    fd_setpoints: bool,
    desc: String,
    last_rx: Option<Instant>,
    sends: Option<Arc<Mutex<Vec<Instant>>>>,
}

impl ThreadedBus {
    /// Moves `bus` onto a new thread named after `label`.
    pub fn spawn(bus: Box<dyn Transport>, label: &str) -> Result<Self> {
        Self::spawn_inner(bus, label, false)
    }

    /// Like [`ThreadedBus::spawn`], also keeping the instant of every frame the thread sent
    /// ([`ThreadedBus::send_log`]): what a benchmark needs to see when each bus's frames left.
    pub fn spawn_logged(bus: Box<dyn Transport>, label: &str) -> Result<Self> {
        Self::spawn_inner(bus, label, true)
    }

    fn spawn_inner(mut bus: Box<dyn Transport>, label: &str, log: bool) -> Result<Self> {
        let (tx, cmd_rx) = mpsc::channel::<CanFrame>();
        let (rx_tx, rx) = mpsc::channel::<Received>();
        let stop = Arc::new(AtomicBool::new(false));
        let lost = Arc::new(AtomicU64::new(0));
        let sends = log.then(|| Arc::new(Mutex::new(Vec::with_capacity(1 << 16))));
        let (fd, fd_setpoints, desc) = (bus.supports_fd(), bus.fd_setpoints(), bus.describe());
        let thread = {
            let (stop, lost, sends) = (stop.clone(), lost.clone(), sends.clone());
            std::thread::Builder::new()
                .name(format!("bus {label}"))
                .spawn(move || io_loop(bus.as_mut(), &cmd_rx, &rx_tx, &stop, &lost, sends))
                .map_err(|e| TransportError::Open {
                    bus: desc.clone(),
                    reason: format!("cannot start its I/O thread: {e}"),
                })?
        };
        Ok(Self {
            tx: Some(tx),
            rx,
            thread: Some(thread),
            stop,
            lost,
            fd,
            fd_setpoints,
            desc,
            last_rx: None,
            sends,
        })
    }

    /// When each frame was sent, in order ([`ThreadedBus::spawn_logged`] only).
    pub fn send_log(&self) -> Vec<Instant> {
        self.sends
            .as_ref()
            .map(|s| s.lock().unwrap_or_else(|p| p.into_inner()).clone())
            .unwrap_or_default()
    }

    fn ended(&self) -> TransportError {
        TransportError::Recv {
            bus: self.desc.clone(),
            reason: "its I/O thread ended".into(),
        }
    }
}

/// How long a bus's thread spins after its last frame before it parks. Shorter than a
/// command's own wait ([`SPIN_BEFORE_SLEEP`]): a robot's buses have a thread each, and on a
/// 2-core machine threads that spin through the gaps between telemetry frames (250 us with
/// four nodes at 1 kHz) take the cores the cycle and the simulators need.
pub const IO_SPIN: Duration = Duration::from_micros(20);

/// The bus thread: sends what is queued, receives and stamps, spins for [`IO_SPIN`] after the
/// last activity and then parks for [`POLL_SLEEP`] at a time (a send unparks it at once).
fn io_loop(
    bus: &mut dyn Transport,
    cmds: &Receiver<CanFrame>,
    out: &Sender<Received>,
    stop: &AtomicBool,
    lost: &AtomicU64,
    sends: Option<Arc<Mutex<Vec<Instant>>>>,
) {
    let mut active = Instant::now();
    let mut last_send: Option<Instant> = None;
    loop {
        let mut busy = false;
        loop {
            match cmds.try_recv() {
                Ok(f) => {
                    if let Err(e) = bus.send(&f) {
                        let _ = out.send(Err(e));
                        return;
                    }
                    let now = Instant::now();
                    if let Some(log) = &sends {
                        log.lock().unwrap_or_else(|p| p.into_inner()).push(now);
                    }
                    last_send = Some(now);
                    busy = true;
                }
                Err(TryRecvError::Empty) => break,
                // The handle is gone: nothing more will be queued.
                Err(TryRecvError::Disconnected) => {
                    stop.store(true, Ordering::Relaxed);
                    break;
                }
            }
        }
        loop {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    busy = true;
                    if out.send(Ok((Instant::now(), f))).is_err() {
                        break;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    let _ = out.send(Err(e));
                    return;
                }
            }
        }
        lost.store(bus.lost_frames(), Ordering::Relaxed);
        if stop.load(Ordering::Relaxed) {
            if let Some(t) = last_send {
                std::thread::sleep(LINGER.saturating_sub(t.elapsed()));
            }
            return;
        }
        if busy {
            active = Instant::now();
        } else if active.elapsed() < IO_SPIN {
            std::hint::spin_loop();
        } else {
            std::thread::park_timeout(POLL_SLEEP);
        }
    }
}

impl Transport for ThreadedBus {
    fn send(&mut self, frame: &CanFrame) -> std::result::Result<(), TransportError> {
        let queued = self.tx.as_ref().is_some_and(|tx| tx.send(*frame).is_ok());
        if !queued {
            // The thread ended: its error, if it left one, says why.
            return Err(match self.rx.try_recv() {
                Ok(Err(e)) => e,
                _ => self.ended(),
            });
        }
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
        Ok(())
    }

    fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
        match self.rx.try_recv() {
            Ok(Ok((at, f))) => {
                self.last_rx = Some(at);
                Ok(Some(f))
            }
            Ok(Err(e)) => Err(e),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => Err(self.ended()),
        }
    }

    fn supports_fd(&self) -> bool {
        self.fd
    }

    fn fd_setpoints(&self) -> bool {
        self.fd_setpoints
    }

    fn lost_frames(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }

    fn describe(&self) -> String {
        self.desc.clone()
    }

    fn rx_stamp(&self) -> Option<Instant> {
        self.last_rx
    }
}

impl Drop for ThreadedBus {
    fn drop(&mut self) {
        self.tx = None;
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// One bus of a [`MultiSession`].
pub struct BusSession {
    /// Its index in the map's [`BusMap::buses`].
    pub index: usize,
    /// The bus's name (`None`: the one unnamed bus).
    pub name: Option<String>,
    /// The nodes the command drives on it.
    pub nodes: Vec<NodeId>,
    /// Its session.
    pub session: Session,
}

impl BusSession {
    /// `node` as the user writes it: `left/2`, or `2` on the unnamed bus.
    pub fn address(&self, node: NodeId) -> String {
        match &self.name {
            Some(b) => format!("{b}/{node}"),
            None => node.to_string(),
        }
    }
}

/// One session per bus of a map, driven from one thread.
pub struct MultiSession {
    /// The buses, in the map's order.
    pub buses: Vec<BusSession>,
}

impl MultiSession {
    /// Opens the buses of `map` listed in `which` (bus index, its nodes), each recording to
    /// `recorder` under its own name when given. With more than one bus each gets a
    /// [`ThreadedBus`]; a bus that cannot be opened is an error on that bus.
    pub fn open(
        map: &BusMap,
        which: &[(usize, Vec<NodeId>)],
        recorder: Option<&Recorder>,
    ) -> Result<Self> {
        let threaded = which.len() > 1;
        let mut buses = Vec::with_capacity(which.len());
        for (i, nodes) in which {
            let entry = map
                .buses
                .get(*i)
                .ok_or_else(|| HostError::Input(format!("no bus {i} in the map")))?;
            let name = entry.name.clone();
            let raw = transport::open(&entry.spec)
                .map_err(|e| HostError::from(e).on_bus(name.as_deref()))?;
            let bus: Box<dyn Transport> = if threaded {
                Box::new(ThreadedBus::spawn(raw, map.label(*i))?)
            } else {
                raw
            };
            let rec = recorder.map(|r| r.on_bus(name.as_deref()));
            buses.push(BusSession {
                index: *i,
                name,
                nodes: nodes.clone(),
                session: Session::new(bus, rec),
            });
        }
        Ok(Self { buses })
    }

    /// Runs `f` on every bus in turn, naming the bus in its error.
    pub fn each(&mut self, mut f: impl FnMut(&mut BusSession) -> Result<()>) -> Result<()> {
        for b in &mut self.buses {
            let name = b.name.clone();
            f(b).map_err(|e| e.on_bus(name.as_deref()))?;
        }
        Ok(())
    }

    /// Takes every frame waiting on every bus; returns how many.
    pub fn poll(&mut self) -> Result<usize> {
        let mut n = 0;
        for b in &mut self.buses {
            n += b.session.poll().map_err(|e| e.on_bus(b.name.as_deref()))?;
        }
        Ok(n)
    }

    /// Receives on every bus for `d`.
    pub fn listen(&mut self, d: Duration) -> Result<()> {
        if let [one] = self.buses.as_mut_slice() {
            return one.session.listen(d);
        }
        let end = Instant::now() + d;
        let mut active = Instant::now();
        while Instant::now() < end {
            if self.poll()? > 0 {
                active = Instant::now();
            } else if active.elapsed() < SPIN_BEFORE_SLEEP {
                std::hint::spin_loop();
            } else {
                std::thread::sleep(POLL_SLEEP);
            }
        }
        Ok(())
    }

    /// Waits until every node of every bus sent telemetry, up to `timeout` (the buses' waits
    /// overlap: each bus's thread keeps receiving while another bus is checked).
    pub fn wait_for_telemetry(&mut self, timeout: Duration) -> Result<()> {
        self.each(|b| b.session.wait_for_telemetry(&b.nodes, timeout))
    }

    /// Sends `msg` to every node of every bus.
    pub fn send_all(&mut self, msg: &Message) -> Result<()> {
        self.each(|b| {
            for n in b.nodes.clone() {
                b.session.send(n, msg)?;
            }
            Ok(())
        })
    }

    /// Sends a node-management command to every node of every bus.
    pub fn nmt_all(&mut self, cmd: NmtCommand) -> Result<()> {
        self.each(|b| b.session.nmt_all(&b.nodes.clone(), cmd))
    }

    /// Fails when another host commands one of the nodes.
    pub fn check_no_foreign_commands(&mut self) -> Result<()> {
        self.each(|b| b.session.check_no_foreign_commands(&b.nodes))
    }

    /// [`Session::check_alive`] on every bus.
    pub fn check_alive(&mut self, l: &Liveness) -> Result<()> {
        self.each(|b| b.session.check_alive(&b.nodes, l.telemetry_timeout))
    }

    /// [`Session::check_following`] on every bus.
    pub fn check_following(&mut self, l: &Liveness) -> Result<()> {
        self.each(|b| b.session.check_following(&b.nodes, l.telemetry_timeout))
    }

    /// [`Session::confirm_enabled`] on every bus: true once every node of every bus is enabled.
    pub fn confirm_enabled(&mut self, sent_at: &mut [Instant], deadline: Instant) -> Result<bool> {
        let mut all = true;
        for (b, at) in self.buses.iter_mut().zip(sent_at.iter_mut()) {
            let nodes = b.nodes.clone();
            all &= b
                .session
                .confirm_enabled(&nodes, at, deadline)
                .map_err(|e| e.on_bus(b.name.as_deref()))?;
        }
        Ok(all)
    }

    /// Disables every node of every bus (all buses' disables out first) and waits until none
    /// reports enabled, up to `timeout` per bus.
    pub fn disable_and_confirm(&mut self, timeout: Duration) -> Result<()> {
        // With one bus its own disable below is the first; with several, every bus's goes out
        // before any bus is waited on.
        let sent = if self.buses.len() > 1 {
            self.nmt_all(NmtCommand::Disable)
        } else {
            Ok(())
        };
        let confirmed = self.each(|b| b.session.disable_and_confirm(&b.nodes.clone(), timeout));
        sent.and(confirmed)
    }

    /// Runs `cycle` every `period` for `duration` (or until `stop`), receiving on every bus in
    /// between (the pacer of [`Session::run_paced`], over every bus). All buses' setpoints of a
    /// cycle are queued by one call of `cycle`; each bus's thread sends them as soon as they are
    /// queued.
    pub fn run_paced(
        &mut self,
        period: Duration,
        duration: Duration,
        stop: &AtomicBool,
        mut cycle: impl FnMut(&mut MultiSession, u64, f64) -> Result<()>,
    ) -> Result<PacingStats> {
        let n = (duration.as_secs_f64() / period.as_secs_f64()).round() as u64;
        let mut late = Vec::with_capacity(n.min(1 << 20) as usize);
        let start = Instant::now() + period;
        let spin = Duration::from_micros(200);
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
                if self.poll()? > 0 {
                    continue;
                }
                let left = due - now;
                if left > spin {
                    std::thread::sleep((left - spin).min(Duration::from_micros(200)));
                } else {
                    std::hint::spin_loop();
                }
            }
            late.push(Instant::now().duration_since(due).as_secs_f64() * 1e6);
            // A late cycle skips the wait: take what arrived anyway, so that the liveness
            // checks see the receipt stamps and not a backlog.
            self.poll()?;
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

    /// Finishes the recording, if any (the last bus's handle closes the file).
    pub fn finish(self) -> Result<()> {
        let mut first = Ok(());
        for b in self.buses {
            let r = b.session.finish();
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// An in-memory bus: logs when each frame was sent, hands out what the test put in.
    #[derive(Clone, Default)]
    struct Mock {
        sent: Arc<Mutex<Vec<(Instant, CanFrame)>>>,
        inbox: Arc<Mutex<VecDeque<CanFrame>>>,
    }

    impl Transport for Mock {
        fn send(&mut self, f: &CanFrame) -> std::result::Result<(), TransportError> {
            self.sent.lock().unwrap().push((Instant::now(), *f));
            Ok(())
        }
        fn try_recv(&mut self) -> std::result::Result<Option<CanFrame>, TransportError> {
            Ok(self.inbox.lock().unwrap().pop_front())
        }
        fn supports_fd(&self) -> bool {
            false
        }
        fn describe(&self) -> String {
            "mock".into()
        }
    }

    fn frame(node: u8) -> CanFrame {
        let n = NodeId::actuator(node).unwrap();
        vlca_protocol::encode(n, &Message::Nmt(NmtCommand::Enable), false).unwrap()
    }

    #[test]
    fn a_frame_is_stamped_when_its_bus_thread_received_it() {
        let mock = Mock::default();
        let mut bus = ThreadedBus::spawn(Box::new(mock.clone()), "t").unwrap();
        let before = Instant::now();
        mock.inbox.lock().unwrap().push_back(frame(1));
        // The cycle takes it late: the stamp still says when it came.
        std::thread::sleep(Duration::from_millis(30));
        let taken = Instant::now();
        let f = bus.try_recv().unwrap().expect("the thread received it");
        assert_eq!(f, frame(1));
        let at = bus.rx_stamp().unwrap();
        assert!(at >= before, "stamped before it was put in");
        assert!(
            taken.duration_since(at) >= Duration::from_millis(25),
            "stamped on take, not on receipt: {:?} before the take",
            taken.duration_since(at)
        );
        // A send goes out on the thread, and dropping the handle lets it out first.
        bus.send(&frame(2)).unwrap();
        drop(bus);
        assert_eq!(mock.sent.lock().unwrap().len(), 1);
    }

    #[test]
    fn every_bus_gets_its_setpoint_in_the_same_cycle() {
        let mocks: Vec<Mock> = (0..3).map(|_| Mock::default()).collect();
        let mut ms = MultiSession {
            buses: mocks
                .iter()
                .enumerate()
                .map(|(i, m)| BusSession {
                    index: i,
                    name: Some(format!("b{i}")),
                    nodes: vec![NodeId::actuator(1).unwrap()],
                    session: Session::new(
                        Box::new(ThreadedBus::spawn(Box::new(m.clone()), "t").unwrap()),
                        None,
                    ),
                })
                .collect(),
        };
        let stop = AtomicBool::new(false);
        // The claim is the cycle's, not the machine's latency: a period well above the bus
        // threads' scheduling delay on a loaded 2-core machine (docs/performance.md, "Several
        // buses", has p99s of several ms), so that a late thread shows as a broken cycle only
        // when the session really splits one cycle's frames. The latencies are the bench's.
        let period = Duration::from_millis(20);
        let st = ms
            .run_paced(period, period * 30, &stop, |ms, _, _| {
                ms.send_all(&Message::ForceSetpoint {
                    force_n: 1.0,
                    ff_n: 0.0,
                })
            })
            .unwrap();
        drop(ms);
        assert_eq!(st.cycles, 30);
        let sent: Vec<Vec<Instant>> = mocks
            .iter()
            .map(|m| m.sent.lock().unwrap().iter().map(|(t, _)| *t).collect())
            .collect();
        for s in &sent {
            assert_eq!(s.len(), 30, "one setpoint per cycle on every bus");
        }
        // Cycle k's frames of the three buses all left before cycle k + 1 began.
        let mut in_cycle = 0;
        for k in 0..29 {
            let (lo, hi) = (
                sent.iter().map(|s| s[k]).min().unwrap(),
                sent.iter().map(|s| s[k]).max().unwrap(),
            );
            let next = sent.iter().map(|s| s[k + 1]).min().unwrap();
            if hi < next && hi.duration_since(lo) < period {
                in_cycle += 1;
            }
        }
        // A scheduler preemption on a loaded machine may stretch one cycle, never most.
        assert!(in_cycle >= 26, "only {in_cycle} of 29 cycles kept together");
    }
}
