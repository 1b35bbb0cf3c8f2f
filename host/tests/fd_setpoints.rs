//! A host session on a CAN FD bus sends the setpoints' CAN FD forms with a sequence counter,
//! and the simulated node (the real firmware core) follows them (docs/protocol.md, "End-to-end
//! protection"): in-process, a served simulator and a session on one iceoryx2 virtual bus.
#![cfg(feature = "sim")]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vlca_host::serve::{build, serve, ServeOptions, SimKind, SimSetup};
use vlca_host::session::Session;
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::transport::{Transport, TransportError};
use vlca_protocol::e2e::counter_slot;
use vlca_protocol::{decode, CanFrame, FaultCode, Message, NmtCommand, NodeId, NodeState};

/// The session's bus, keeping a copy of every frame sent.
struct Tap {
    inner: IceoryxBus,
    sent: Arc<Mutex<Vec<CanFrame>>>,
}

impl Transport for Tap {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.sent.lock().unwrap().push(*frame);
        self.inner.send(frame)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        self.inner.try_recv()
    }
    fn supports_fd(&self) -> bool {
        self.inner.supports_fd()
    }
    fn fd_setpoints(&self) -> bool {
        self.inner.fd_setpoints()
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// Sends `msg` to `node` every millisecond for `ms`, the enable with the first one and again
/// every 50 ms while the node is not enabled yet.
fn stream(s: &mut Session, node: NodeId, msg: &Message, ms: u64, enable: bool) {
    let start = Instant::now();
    for k in 0..ms {
        s.send(node, msg).unwrap();
        if enable && k % 50 == 0 && s.state_of(node).map(|st| st.state) != Some(NodeState::Enabled)
        {
            s.send(node, &Message::Nmt(NmtCommand::Enable)).unwrap();
        }
        let due = start + Duration::from_millis(k + 1);
        while Instant::now() < due {
            s.poll().unwrap();
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}

#[test]
fn a_session_on_an_fd_virtual_bus_drives_a_node_with_the_fd_forms() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let name = format!("fdsp-{}-{nanos:x}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (name, stop) = (name.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut sim = build(&SimSetup {
                kind: SimKind::Actuator { node_id: 1 },
                cooling: true,
                material: None,
                seed: 5,
                ideal: true,
                instance_seed: None,
                update_key: None,
            })
            .unwrap();
            let mut bus = IceoryxBus::open_serving(&name).unwrap();
            let opts = ServeOptions {
                duration_s: Some(20.0),
                ..ServeOptions::default()
            };
            serve(sim.as_mut(), &mut bus, &opts, &stop, |_| {}).unwrap()
        })
    };
    let sent = Arc::new(Mutex::new(Vec::new()));
    let tap = Tap {
        inner: IceoryxBus::open(&name).unwrap(),
        sent: sent.clone(),
    };
    assert!(tap.fd_setpoints(), "the virtual bus runs CAN FD");
    let mut s = Session::new(Box::new(tap), None);
    assert!(s.fd_setpoints);
    let node = NodeId::actuator(1).unwrap();
    s.wait_for_telemetry(&[node], Duration::from_secs(5))
        .unwrap();

    // Streaming: the node enables and stays enabled on the FD forms alone (they feed its
    // 50 ms command watchdog), and follows the force.
    let sp = Message::ForceSetpoint {
        force_n: 150.0,
        ff_n: 0.0,
    };
    stream(&mut s, node, &sp, 600, true);
    let st = s.state_of(node).unwrap();
    let force = s.book.nodes.get(&1).map_or(f32::NAN, |t| t.force_n);
    let setpoints: Vec<(Message, bool)> = sent
        .lock()
        .unwrap()
        .iter()
        .filter_map(|f| decode(f).ok().map(|(_, m)| (m, f.is_fd())))
        .filter(|(m, _)| !matches!(m, Message::Nmt(_)))
        .collect();
    assert_eq!(setpoints.len(), 600);
    for (k, (m, fd)) in setpoints.iter().enumerate() {
        assert!(*fd, "frame {k} not in FD framing");
        assert!(
            matches!(m, Message::ForceSetpointFd { force_n, .. } if *force_n == 150.0),
            "frame {k}: {m:?}"
        );
        assert_eq!(counter_slot(m).map(|c| c.1), Some(k as u8), "frame {k}");
    }
    assert_eq!(st.state, NodeState::Enabled, "{st:?}");
    assert!((force - 150.0).abs() < 30.0, "force {force} N");
    assert!(s.faults.is_empty(), "{:?}", s.faults);

    // A stuck host: the last frame again and again. The node refuses every repeat, so its
    // watchdog runs out although frames keep coming.
    let last = *sent.lock().unwrap().last().unwrap();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(400) {
        s.send_frame(&last).unwrap();
        let due = Instant::now() + Duration::from_millis(1);
        while Instant::now() < due {
            s.poll().unwrap();
            std::thread::sleep(Duration::from_micros(100));
        }
    }
    let codes: Vec<FaultCode> = s.faults.iter().map(|f| f.code).collect();
    assert_eq!(codes, vec![FaultCode::CommandTimeout]);
    assert_ne!(
        s.state_of(node).map(|st| st.state),
        Some(NodeState::Enabled)
    );

    s.send(node, &Message::Nmt(NmtCommand::Disable)).unwrap();
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
}
