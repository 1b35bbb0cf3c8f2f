//! `vlca calibrate`: commission a node's motor and encoder (docs/firmware.md "Commissioning").
//!
//! Sends `NmtCommand::Commission`, follows the node's `CommissionStatus` frames with a progress
//! bar, then reads the results from the parameter table and prints them against their
//! plausible ranges. `--save` persists them with the unlocked `ParamSave`.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use vlca_host::client;
use vlca_host::error::exit;
use vlca_host::HostError;
use vlca_protocol::{CommissionStep, FaultCode, Message, NmtCommand, NodeState, ParamId};

use super::{print_json, Ctx};

/// Longest run the host waits for, s (the firmware's own timeout is 8 s by default).
const RUN_TIMEOUT: Duration = Duration::from_secs(20);

/// Arguments of `vlca calibrate`.
#[derive(Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// Node id.
    #[arg(long, short, default_value_t = 1)]
    pub node: u8,
    /// Persist the results in the node's storage afterwards.
    #[arg(long)]
    pub save: bool,
}

/// The results the run writes, in the order they are printed: (parameter, expected range
/// text). The ranges are the firmware's default plausibility bounds (EC-max 40, docs/paper.md
/// §1).
const RESULTS: [(ParamId, &str); 7] = [
    (
        ParamId::MotorResistanceOhm,
        "0.515..2.06 Ohm (data sheet 1.03)",
    ),
    (
        ParamId::MotorInductanceH,
        "0.102..0.408 mH (data sheet 0.204)",
    ),
    (ParamId::EncoderReversed, "0 or 1"),
    (ParamId::ElectricalOffsetRad, "-pi..pi"),
    (ParamId::CurrentKp, "L w_c"),
    (ParamId::CurrentKi, "R w_c"),
    (ParamId::Commissioned, "1"),
];

/// Runs `vlca calibrate`.
pub fn run(ctx: &Ctx, a: CalibrateArgs) -> Result<i32> {
    let node = client::node_id(a.node)?;
    let mut bus = ctx.open()?;
    // The node's state first: an enabled node is refused, the motor must be still.
    let state = client::wait_for(
        bus.as_mut(),
        Duration::from_millis(1500),
        |n, m| match m {
            Message::Heartbeat { status, .. } if n == node => Some(status.state),
            _ => None,
        },
        |_| {},
    )?
    .ok_or(HostError::NoResponse {
        node: a.node,
        timeout_ms: 1500,
    })?;
    if matches!(state, NodeState::Enabled | NodeState::Stopping) {
        return Err(HostError::Check(format!(
            "node {} is {state}: disable it first (the motor must be still)",
            a.node
        ))
        .into());
    }
    if !ctx.json {
        eprintln!(
            "warning: node {}'s motor will turn 2.25 electrical turns forward and 1.25 back; keep the \
             output free and unloaded",
            a.node
        );
    }
    if state == NodeState::Fault {
        client::nmt(bus.as_mut(), node, NmtCommand::ClearFaults)?;
        std::thread::sleep(Duration::from_millis(30));
    }
    client::nmt(bus.as_mut(), node, NmtCommand::Commission)?;
    let bar = (!ctx.json).then(|| {
        let b = indicatif::ProgressBar::new(100);
        b.set_style(
            indicatif::ProgressStyle::with_template("{msg:12} [{bar:40}] {pos:>3}%")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let start = Instant::now();
    let mut seen = false;
    let outcome = loop {
        if ctx.stopped() {
            client::nmt(bus.as_mut(), node, NmtCommand::Disable)?;
            break Err(HostError::Check(
                "interrupted: commissioning aborted".into(),
            ));
        }
        if start.elapsed() > RUN_TIMEOUT {
            break Err(HostError::NoResponse {
                node: a.node,
                timeout_ms: RUN_TIMEOUT.as_millis() as u64,
            });
        }
        let st = client::wait_for(
            bus.as_mut(),
            Duration::from_millis(200),
            |n, m| match *m {
                Message::CommissionStatus {
                    step,
                    progress_pct,
                    fault,
                } if n == node => Some((step, progress_pct, fault)),
                Message::Fault { code, .. } if n == node && !seen => {
                    Some((CommissionStep::Failed, 0, code))
                }
                _ => None,
            },
            |_| {},
        )?;
        let Some((step, pct, fault)) = st else {
            continue;
        };
        seen = true;
        if let Some(b) = &bar {
            b.set_message(step.name());
            b.set_position(u64::from(pct));
        }
        match step {
            CommissionStep::Done => break Ok(()),
            CommissionStep::Failed => {
                break Err(HostError::Rejected {
                    node: a.node,
                    what: "commissioning".into(),
                    reason: fault.to_string(),
                })
            }
            CommissionStep::Aborted => {
                break Err(HostError::Check(
                    "commissioning aborted (a disable, or the bus voltage left its range)".into(),
                ))
            }
            _ => {}
        }
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if let Err(e) = outcome {
        if ctx.json {
            print_json(&serde_json::json!({"node": a.node, "ok": false, "error": e.to_string()}));
        }
        return Err(e.into());
    }
    let mut values = serde_json::Map::new();
    for (id, range) in RESULTS {
        let v = client::param_read(bus.as_mut(), node, id)?.value;
        values.insert(id.name().into(), v.into());
        if !ctx.json {
            let unit = id.info().unit;
            println!("{:24} {v:>12.6} {unit:8} expected {range}", id.name());
        }
    }
    let saved = if a.save {
        client::param_save(bus.as_mut(), node)?;
        true
    } else {
        false
    };
    if ctx.json {
        print_json(&serde_json::json!({
            "node": a.node, "ok": true, "saved": saved, "results": values,
            "fault": FaultCode::None.name(),
        }));
    } else if saved {
        println!("saved to the node's storage");
    } else {
        println!("not saved (--save persists them)");
    }
    Ok(exit::OK)
}
