//! `vlca enable|disable|clear|estop`.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use vlca_host::error::exit;
use vlca_host::session::{Liveness, Session};
use vlca_host::HostError;
use vlca_protocol::{NmtCommand, NodeState};

use super::{node_ids, print_json, Ctx};

/// Which nodes.
#[derive(Args, Debug, Clone)]
pub struct NodesArgs {
    /// Node ids (repeat or comma-separate: --node 1,2).
    #[arg(long, short, value_delimiter = ',', default_value = "1")]
    pub node: Vec<u8>,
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

/// Runs one node-management command, waits for the state it should lead to, and reports each
/// node's state. Success means the state was reached: `enable` exits 9 for a node that is not
/// enabled (in fault, say), `clear` exits 7 for a node still in fault.
pub fn run(ctx: &Ctx, a: NodesArgs, action: Action) -> Result<i32> {
    let nodes = node_ids(&a.node)?;
    let mut s = Session::new(ctx.open()?, None);
    // Every node's current state first: a node that never answers is an error either way.
    s.wait_for_telemetry(&nodes, Duration::from_millis(1500))?;
    let outcome: Result<(), HostError> = match action {
        Action::Enable => {
            s.nmt_all(&nodes, NmtCommand::Enable)?;
            let liveness = Liveness::default();
            let mut sent_at = Instant::now();
            let deadline = sent_at + liveness.enable_timeout;
            loop {
                s.listen(Duration::from_millis(5))?;
                match s.confirm_enabled(&nodes, &mut sent_at, deadline) {
                    Ok(true) => break Ok(()),
                    Ok(false) => {}
                    Err(e) => break Err(e),
                }
            }
        }
        Action::Disable => s.disable_and_confirm(&nodes, Duration::from_millis(500)),
        Action::Clear => {
            s.nmt_all(&nodes, NmtCommand::ClearFaults)?;
            s.listen(Duration::from_millis(50))?;
            s.wait_for_telemetry(&nodes, Duration::from_millis(1500))?;
            match nodes
                .iter()
                .find(|n| s.state_of(**n).map(|t| t.state) == Some(NodeState::Fault))
            {
                Some(n) => Err(HostError::Check(format!(
                    "node {n} is still in fault ({}): its cause persists",
                    s.state_of(*n).unwrap_or_default().fault
                ))),
                None => Ok(()),
            }
        }
    };
    let mut out = Vec::new();
    for n in &nodes {
        let st = s.state_of(*n).unwrap_or_default();
        out.push(serde_json::json!({
            "node": n.raw(), "state": st.state.name(), "fault": st.fault.name(), "mode": st.mode.name()
        }));
        if !ctx.json {
            println!(
                "node {}: {} (fault {}, mode {})",
                n, st.state, st.fault, st.mode
            );
        }
    }
    if ctx.json {
        print_json(&serde_json::Value::Array(out));
    }
    outcome?;
    Ok(exit::OK)
}

/// Broadcasts an emergency stop: on the virtual bus first on its emergency lane (which needs no
/// participant slot), then on the bus itself when it admits one more participant; elsewhere on
/// the bus.
pub fn estop(ctx: &Ctx) -> Result<i32> {
    let frame = vlca_protocol::encode(
        vlca_protocol::NodeId::BROADCAST,
        &vlca_protocol::Message::EmergencyStop,
        false,
    )
    .map_err(|e| vlca_host::HostError::Protocol(e.to_string()))?;
    let mut lane: Option<usize> = None;
    if let vlca_host::transport::BusSpec::Iceoryx2 { name } = &ctx.bus {
        match vlca_host::transport::iceoryx::send_on_estop_lane(name, &frame) {
            Ok(n) => lane = Some(n),
            Err(e) => eprintln!("warning: emergency lane: {e}"),
        }
    }
    let direct = ctx.open().and_then(|mut bus| {
        bus.send(&frame)?;
        if matches!(ctx.bus, vlca_host::transport::BusSpec::Iceoryx2 { .. }) {
            std::thread::sleep(vlca_host::transport::iceoryx::LINGER);
        }
        Ok(bus.describe())
    });
    let sent = lane.is_some_and(|n| n > 0) || direct.is_ok();
    if let (Err(e), true) = (&direct, sent) {
        eprintln!("warning: the bus itself refused the estop ({e}); it went on the emergency lane");
    }
    if ctx.json {
        print_json(&serde_json::json!({
            "estop": if sent { "sent" } else { "not_sent" },
            "bus": ctx.bus.to_string(),
            "lane_listeners": lane,
            "direct": direct.is_ok(),
            "direct_error": direct.as_ref().err().map(|e| e.to_string()),
        }));
    } else if sent {
        println!(
            "emergency stop sent on {}{}",
            ctx.bus,
            match lane {
                Some(n) if n > 0 => format!(" (emergency lane: {n} simulator(s))"),
                _ => String::new(),
            }
        );
    }
    match direct {
        Ok(_) => Ok(exit::OK),
        Err(_) if sent => Ok(exit::OK),
        Err(e) => Err(e.into()),
    }
}
