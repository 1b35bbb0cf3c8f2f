//! `vlca enable|disable|clear|estop`.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use vlca_host::error::exit;
use vlca_host::multibus::MultiSession;
use vlca_host::session::Liveness;
use vlca_host::transport::BusSpec;
use vlca_host::HostError;
use vlca_protocol::{NmtCommand, NodeState};

use super::{print_json, Ctx};

/// Which nodes.
#[derive(Args, Debug, Clone)]
pub struct NodesArgs {
    /// Nodes (repeat or comma-separate: --node 1,2): node ids on one bus, BUS/NODE on several,
    /// or joint names of the --robot file. Default: node 1 on one bus, every joint with a
    /// robot file.
    #[arg(long, short, value_delimiter = ',')]
    pub node: Vec<String>,
}

/// The command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Enable.
    Enable,
    /// Disable.
    Disable,
    /// Clear faults.
    Clear,
}

/// Runs one node-management command on every node of every bus, waits for the state it should
/// lead to, and reports each node's state. Success means the state was reached: `enable` exits
/// 9 for a node that is not enabled (in fault, say), `clear` exits 7 for a node still in fault.
pub fn run(ctx: &Ctx, a: NodesArgs, action: Action) -> Result<i32> {
    let which = ctx.buses.resolve_all(&a.node)?;
    let mut ms = MultiSession::open(&ctx.buses, &which, None)?;
    // Every node's current state first: a node that never answers is an error either way.
    ms.wait_for_telemetry(Duration::from_millis(1500))?;
    let outcome: Result<(), HostError> =
        match action {
            Action::Enable => {
                ms.nmt_all(NmtCommand::Enable)?;
                let liveness = Liveness::default();
                let mut sent_at = vec![Instant::now(); ms.buses.len()];
                let deadline = Instant::now() + liveness.enable_timeout;
                loop {
                    ms.listen(Duration::from_millis(5))?;
                    match ms.confirm_enabled(&mut sent_at, deadline) {
                        Ok(true) => break Ok(()),
                        Ok(false) => {}
                        Err(e) => break Err(e),
                    }
                }
            }
            Action::Disable => ms.disable_and_confirm(Duration::from_millis(500)),
            Action::Clear => {
                ms.nmt_all(NmtCommand::ClearFaults)?;
                ms.listen(Duration::from_millis(50))?;
                ms.wait_for_telemetry(Duration::from_millis(1500))?;
                ms.each(|b| {
                    match b.nodes.iter().find(|n| {
                        b.session.state_of(**n).map(|t| t.state) == Some(NodeState::Fault)
                    }) {
                        Some(n) => Err(HostError::Check(format!(
                            "node {n} is still in fault ({}): its cause persists",
                            b.session.state_of(*n).unwrap_or_default().fault
                        ))),
                        None => Ok(()),
                    }
                })
            }
        };
    let mut out = Vec::new();
    for b in &ms.buses {
        for n in &b.nodes {
            let st = b.session.state_of(*n).unwrap_or_default();
            let mut v = serde_json::json!({
                "node": n.raw(), "state": st.state.name(), "fault": st.fault.name(), "mode": st.mode.name()
            });
            if let (Some(name), Some(o)) = (&b.name, v.as_object_mut()) {
                o.insert("bus".into(), name.clone().into());
            }
            out.push(v);
            if !ctx.json {
                println!(
                    "node {}: {} (fault {}, mode {})",
                    b.address(*n),
                    st.state,
                    st.fault,
                    st.mode
                );
            }
        }
    }
    if ctx.json {
        print_json(&serde_json::Value::Array(out));
    }
    outcome?;
    Ok(exit::OK)
}

/// What an emergency stop did on one bus.
struct EstopOnBus {
    lane: Option<usize>,
    direct: Result<String, vlca_host::HostError>,
}

impl EstopOnBus {
    fn sent(&self) -> bool {
        self.lane.is_some_and(|n| n > 0) || self.direct.is_ok()
    }
}

/// The emergency stop on one bus: on the virtual bus first on its emergency lane (which needs
/// no participant slot), then on the bus itself when it admits one more participant; elsewhere
/// on the bus.
fn estop_on(spec: &BusSpec, label: &str, frame: &vlca_protocol::CanFrame) -> EstopOnBus {
    let mut lane: Option<usize> = None;
    if let BusSpec::Iceoryx2 { name } = spec {
        match vlca_host::transport::iceoryx::send_on_estop_lane(name, frame) {
            Ok(n) => lane = Some(n),
            Err(e) => eprintln!("warning: emergency lane of {label}: {e}"),
        }
    }
    let direct = vlca_host::transport::open(spec)
        .and_then(|mut bus| {
            bus.send(frame)?;
            if matches!(spec, BusSpec::Iceoryx2 { .. }) {
                std::thread::sleep(vlca_host::transport::iceoryx::LINGER);
            }
            Ok(bus.describe())
        })
        .map_err(vlca_host::HostError::from);
    EstopOnBus { lane, direct }
}

/// Broadcasts an emergency stop on every bus of the map at once (one thread per bus).
pub fn estop(ctx: &Ctx) -> Result<i32> {
    let frame = vlca_protocol::encode(
        vlca_protocol::NodeId::BROADCAST,
        &vlca_protocol::Message::EmergencyStop,
        false,
    )
    .map_err(|e| vlca_host::HostError::Protocol(e.to_string()))?;
    let map = &ctx.buses;
    let results: Vec<EstopOnBus> = std::thread::scope(|sc| {
        let handles: Vec<_> = map
            .buses
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let label = map.label(i).to_string();
                sc.spawn(move || estop_on(&b.spec, &label, &frame))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or(EstopOnBus {
                    lane: None,
                    direct: Err(vlca_host::HostError::Check(
                        "the bus's estop thread failed".into(),
                    )),
                })
            })
            .collect()
    });
    for (i, r) in results.iter().enumerate() {
        if let (Err(e), true) = (&r.direct, r.sent()) {
            eprintln!(
                "warning: {} refused the estop ({e}); it went on the emergency lane",
                map.buses[i].spec
            );
        }
    }
    let all_sent = results.iter().all(EstopOnBus::sent);
    if ctx.json {
        let one = |i: usize, r: &EstopOnBus| {
            serde_json::json!({
                "estop": if r.sent() { "sent" } else { "not_sent" },
                "bus": map.buses[i].spec.to_string(),
                "lane_listeners": r.lane,
                "direct": r.direct.is_ok(),
                "direct_error": r.direct.as_ref().err().map(|e| e.to_string()),
            })
        };
        if map.is_single_unnamed() {
            print_json(&one(0, &results[0]));
        } else {
            let buses: Vec<serde_json::Value> = results
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    let mut v = one(i, r);
                    if let Some(o) = v.as_object_mut() {
                        o.insert("name".into(), map.label(i).into());
                    }
                    v
                })
                .collect();
            print_json(&serde_json::json!({
                "estop": if all_sent { "sent" } else { "not_sent" },
                "buses": buses,
            }));
        }
    } else {
        for (i, r) in results.iter().enumerate().filter(|(_, r)| r.sent()) {
            println!(
                "emergency stop sent on {}{}{}",
                if map.is_single_unnamed() {
                    String::new()
                } else {
                    format!("{} = ", map.label(i))
                },
                map.buses[i].spec,
                match r.lane {
                    Some(n) if n > 0 => format!(" (emergency lane: {n} simulator(s))"),
                    _ => String::new(),
                }
            );
        }
    }
    // A bus the estop did not reach fails the command with that bus's error.
    for (i, r) in results.into_iter().enumerate() {
        if !r.sent() {
            if let Err(e) = r.direct {
                return Err(e.on_bus(map.buses[i].name.as_deref()).into());
            }
        }
    }
    Ok(exit::OK)
}
